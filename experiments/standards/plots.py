"""The standards' figures in their own form (matplotlib's object API, no pyplot state).

- FMVSS 126: yaw-rate ratio at 1.00 s and 1.75 s after COS against the steer amplitude with
  the 35 % / 20 % limit lines; lateral displacement at 1.07 s after BOS against the amplitude
  with the 1.83 m line from 5A on.
- ISO 7401: the yaw-rate step response (normalised by its steady state) against time from the
  50 % steer instant, with the 90 % level; response and peak response times marked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.standards.procedure import Evaluation


def _label(e: Evaluation) -> str:
    c = e.config
    s = c.get("controller", "?") + (f"-{c['solver']}" if c.get("solver") else "")
    return s + ("" if e.passed is None else (" (pass)" if e.passed else " (FAIL)"))


def config_label(e: Evaluation) -> str:
    """A configuration's legend label: its non-empty config values joined by ``/`` (the
    procedure's name when there are none)."""
    return "/".join(v for v in e.config.values() if v) or e.procedure


def pyplot_subplots(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """``pyplot.subplots`` on the Agg backend (the ISO 4138, ISO 3888-2 and ISO 7975 figures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def save_pyplot(fig: Any, path: Path) -> Path:
    """Lay out a :func:`pyplot_subplots` figure, write it to ``path`` (PNG, 110 dpi) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:  # noqa: ANN001
    from experiments.reporting import outputs

    with outputs.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return Path(path)


def fmvss126_figure(evals: Sequence[Evaluation], path: Path, title: str) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    a1, a2, a3 = fig.subplots(1, 3)
    markers = {"left": "o", "right": "s"}
    for i, e in enumerate(evals):
        col = f"C{i}"
        for d, mk in markers.items():
            rows = [r for r in e.data.get("rows", []) if r["direction"] == d]
            if not rows:
                continue
            amp = [r["amplitude_deg"] for r in rows]
            lab = _label(e) if d == "left" else None
            a1.plot(amp, [100 * r["yrr_1"] for r in rows], marker=mk, color=col, ms=4, lw=1, label=lab)
            a2.plot(amp, [100 * r["yrr_2"] for r in rows], marker=mk, color=col, ms=4, lw=1)
            a3.plot(amp, [r["lateral_m"] for r in rows], marker=mk, color=col, ms=4, lw=1)
    ref = evals[0].data if evals else {}
    lim = ref.get("yrr_max", [0.35, 0.20])
    at = ref.get("yrr_at_s", [1.0, 1.75])
    for ax, lv, t in ((a1, lim[0], at[0]), (a2, lim[1], at[1])):
        ax.axhline(100 * lv, color="k", ls="--", lw=1)
        ax.set_title(f"yaw-rate ratio {t:.2f} s after COS (limit {100 * lv:.0f} %)", fontsize=9)
        ax.set_xlabel("handwheel amplitude [deg]")
        ax.set_ylabel("YRR [%]")
        ax.grid(alpha=0.3)
    a3.axhline(ref.get("lat_min_m", 1.83), color="k", ls="--", lw=1)
    x5 = ref.get("lat_from_deg")
    if x5 is not None and math.isfinite(x5):
        a3.axvline(x5, color="grey", ls=":", lw=1)
    a3.set_title(f"lateral displacement {ref.get('lat_after_s', 1.07):.2f} s after BOS\n"
                 f"(limit {ref.get('lat_min_m', 1.83):.2f} m from 5A, dotted)", fontsize=9)
    a3.set_xlabel("handwheel amplitude [deg]")
    a3.set_ylabel("lateral displacement [m]")
    a3.grid(alpha=0.3)
    a1.legend(fontsize=7, title="o left first, s right first", title_fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def iso7401_figure(evals: Sequence[Evaluation], path: Path, title: str) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4.2), layout="constrained")
    a1, a2 = fig.subplots(1, 2)
    for i, e in enumerate(evals):
        col = f"C{i}"
        for j, tr in enumerate(e.data.get("traces", [])):
            lab = _label(e) if j == 0 else None
            ls = "-" if tr.get("direction") == "left" else "--"
            a1.plot(tr["t"], tr["r_norm"], color=col, ls=ls, lw=1, label=lab)
            a2.plot(tr["t"], tr["ay_norm"], color=col, ls=ls, lw=1)
    for ax, what in ((a1, "yaw rate"), (a2, "lateral acceleration")):
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhline(0.9, color="k", ls=":", lw=0.8)
        ax.axvline(0.0, color="grey", lw=0.8)
        ax.set_xlabel("time from 50 % steer [s]")
        ax.set_ylabel(f"{what} / steady state")
        ax.set_title(f"{what} step response (90 % dotted)", fontsize=9)
        ax.grid(alpha=0.3)
    a1.legend(fontsize=7, title="solid left, dashed right", title_fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)
