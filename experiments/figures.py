"""Regenerate the comparison figures from stored runs (SPEC CLI ``figures``).

``make_figures(results_dir, out_dir)`` scans ``<results>/<maneuver>/<controller>[-<solver>]
[@<powertrain>]/`` for complete runs (``timeseries.parquet`` + ``kpis.json``) and writes PNG and
PDF files (matplotlib, no pyplot state: each figure is a ``matplotlib.figure.Figure`` rendered by
the Agg/PDF canvases) in one style, in the seed's units (kph, deg, deg/s):

* ``fig13_14_<maneuver>``: fuzzy1 vs fuzzy2 vs none (conventional): speed with desired,
  sideslip with the Eq 7 limit, yaw rate with desired, trajectory; per-wheel brake torques per
  controller and the engine torque (the seed's Fig 13-14).
* ``fig41_<maneuver>``: stock VSC with the conventional vs the hybrid powertrain (Fig 41).
* ``fig55_58_<maneuver>``: proposed vs stock (conventional) (Fig 55-58 a), and
  ``fig55_58_<maneuver>_wheels``: per wheel net torque (half-shaft minus brake), normal load,
  desired and actual slip with the allocation bound (Fig 55-58 b).
* ``fig59_twist``, ``fig60_battery``, ``fig70_roll``: half-shaft twist, battery current and SOC,
  roll angle of the proposed VSC on every maneuver found.
* ``fig50_slip_bound``: the allocation slip bound u_thr against mu and |alpha|
  (``vsc.allocation_step.slip_bound_table`` with the rule of ``vsc/data/vsc.toml`` unless a
  callable is given), and every selectable rule at 0 and 5 deg beside the seed's 1 % on snow.
* ``solvers_<maneuver>``: allocators of the proposed VSC: solve-time distribution (log),
  iterations along the maneuver, objective gap against solve time (log-log Pareto view); and
  ``solvers_pareto``: median solve time vs max gap per allocator and maneuver (from kpis.json).

Per-maneuver comparison figures are drawn when every run they compare exists, otherwise skipped
(the result's ``skipped`` list says which and why). The multi-maneuver figures are drawn from
whatever proposed runs exist. :func:`missing_runs` lists the runs the seed's figures need
(on the four asphalt maneuvers) that the directory lacks, as ``(maneuver, controller, solver,
powertrain)`` tuples for the CLI to run.

A run directory without ``@<powertrain>`` takes the powertrain recorded in ``kpis.json``
(``powertrain``, or the harness's ``run.spec.powertrain`` / ``run.meta.powertrain``) or in the
Parquet metadata, else fuzzy1/fuzzy2 -> conventional and everything else -> hybrid (the harness
leaves ``@hybrid`` out of the directory name).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.outputs import (
    KPIS_NAME,
    TIMESERIES_NAME,
    atomic_path,
    is_complete,
    read_json,
    read_parquet,
    read_parquet_metadata,
)

__all__ = ["FigureFiles", "Run", "make_figures", "missing_runs", "scan_runs"]

log = logging.getLogger(__name__)

WHEELS = ("fl", "fr", "rl", "rr")
ASPHALT = ("lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet")
DEFAULT_SOLVER = "active_set"  # the CLI's default for ``run``
IMPLIED_POWERTRAIN = {"fuzzy1": "conventional", "fuzzy2": "conventional", "proposed": "hybrid"}
GAP_FLOOR = 1e-16  # log axes: gaps of exactly 0 are drawn at this floor
MAX_SCATTER = 3000  # per allocator per panel
STYLE = {
    "font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7,
    "xtick.labelsize": 7, "ytick.labelsize": 7, "lines.linewidth": 1.1, "axes.grid": True,
    "grid.alpha": 0.3, "grid.linewidth": 0.5, "savefig.bbox": "tight", "figure.dpi": 100,
    "axes.spines.top": False, "axes.spines.right": False, "pdf.fonttype": 42,
}
DESIRED = {"color": "k", "linestyle": "--", "linewidth": 0.9}
LIMIT = {"color": "tab:red", "linestyle": ":", "linewidth": 1.0}
COLORS = {"none": "0.55", "fuzzy1": "tab:blue", "fuzzy2": "tab:orange",
          "stock@conventional": "tab:red", "stock@hybrid": "tab:green", "proposed": "tab:purple"}
WHEEL_COLORS = dict(zip(WHEELS, ("tab:blue", "tab:orange", "tab:green", "tab:red"), strict=True))


@dataclass
class Run:
    """One stored run; ``ts`` and ``kpis`` are read on first use."""

    maneuver: str
    controller: str
    solver: str | None
    powertrain: str | None
    path: Path
    _ts: dict[str, np.ndarray] | None = field(default=None, repr=False)
    _kpis: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def ts(self) -> dict[str, np.ndarray]:
        if self._ts is None:
            self._ts = read_parquet(self.path / TIMESERIES_NAME)
        return self._ts

    @property
    def kpis(self) -> dict[str, Any]:
        if self._kpis is None:
            k = read_json(self.path / KPIS_NAME)
            self._kpis = k if isinstance(k, dict) else {}
        return self._kpis

    @property
    def label(self) -> str:
        s = self.controller + (f"-{self.solver}" if self.solver else "")
        return s + (f"@{self.powertrain}" if self.powertrain else "")

    def color(self) -> str:
        if self.controller == "stock":
            return COLORS.get(f"stock@{self.powertrain}", "tab:brown")
        return COLORS.get(self.controller, "tab:brown")


class FigureFiles(list):
    """The files written (a list of Paths) plus ``skipped``: ``[(figure, reason), ...]``."""

    def __init__(self) -> None:
        super().__init__()
        self.skipped: list[tuple[str, str]] = []


# --------------------------------------------------------------------------- discovery

def _parse_dir(name: str) -> tuple[str, str | None, str | None]:
    base, _, pt = name.partition("@")
    ctl, _, solver = base.partition("-")
    return ctl, (solver or None), (pt or None)


def _stored_powertrain(run: Run) -> str | None:
    """The powertrain recorded in ``kpis.json`` (top level, or the harness's ``run.spec`` /
    ``run.meta``) or in the Parquet metadata; None when not recorded."""
    k = run.kpis
    cands = [k.get("powertrain")]
    rr = k.get("run")
    if isinstance(rr, dict):
        for sub in ("spec", "meta"):
            if isinstance(rr.get(sub), dict):
                cands.append(rr[sub].get("powertrain"))
    for c in cands:
        if isinstance(c, str) and c:
            return c
    try:
        return read_parquet_metadata(run.path / TIMESERIES_NAME).get("powertrain") or None
    except Exception:  # noqa: BLE001 - metadata is optional
        return None


def scan_runs(results_dir: str | Path) -> list[Run]:
    """Every complete run under ``results_dir`` (two levels: maneuver / run), sorted."""
    root = Path(results_dir)
    runs: list[Run] = []
    if not root.is_dir():
        return runs
    for mdir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for rdir in sorted(p for p in mdir.iterdir() if p.is_dir()):
            if not is_complete(rdir):
                continue
            ctl, solver, pt = _parse_dir(rdir.name)
            run = Run(mdir.name, ctl, solver, pt, rdir)
            if pt is None:
                run.powertrain = _stored_powertrain(run) or IMPLIED_POWERTRAIN.get(ctl, "hybrid")
            runs.append(run)
    return runs


def _pick(runs: Sequence[Run], maneuver: str, controller: str,
          powertrain: str | None = None, solver: str | None = None) -> Run | None:
    cands = [r for r in runs if r.maneuver == maneuver and r.controller == controller
             and (powertrain is None or r.powertrain in (powertrain, None))
             and (solver is None or r.solver == solver)]
    if not cands:
        return None
    exact = [r for r in cands if r.powertrain == powertrain] or cands
    pref = [r for r in exact if r.solver == DEFAULT_SOLVER] or exact
    return pref[0]


Need = tuple[str, str, str | None, str | None]  # (maneuver, controller, solver, powertrain)


def _figure_needs(runs: Sequence[Run]) -> dict[str, list[Need]]:
    """Figure name -> the runs it compares (per-maneuver figures)."""
    proposed_solver: dict[str, str] = {}
    for r in runs:
        if r.controller == "proposed" and r.solver:
            proposed_solver.setdefault(r.maneuver, r.solver)
    mans = list(ASPHALT) + sorted({r.maneuver for r in runs} - set(ASPHALT))
    needs: dict[str, list[Need]] = {}
    for m in mans:
        ps = proposed_solver.get(m, DEFAULT_SOLVER)
        needs[f"fig13_14_{m}"] = [(m, "fuzzy1", None, "conventional"),
                                  (m, "fuzzy2", None, "conventional"), (m, "none", None, None)]
        needs[f"fig41_{m}"] = [(m, "stock", None, "conventional"), (m, "stock", None, "hybrid")]
        needs[f"fig55_58_{m}"] = [(m, "proposed", ps, "hybrid"),
                                  (m, "stock", None, "conventional")]
        needs[f"fig55_58_{m}_wheels"] = [(m, "proposed", ps, "hybrid")]
    return needs


def _find_need(runs: Sequence[Run], need: Need) -> Run | None:
    m, c, s, p = need
    r = _pick(runs, m, c, p, s)
    if r is None and c == "proposed":
        r = _pick(runs, m, c, p)  # any solver will do
    return r


def missing_runs(results_dir: str | Path) -> list[Need]:
    """Runs the seed's figures (Fig 13-14, 41, 55-60, 70 on the asphalt maneuvers) need and
    ``results_dir`` lacks: ``(maneuver, controller, solver, powertrain)``, sorted, unique."""
    runs = scan_runs(results_dir)
    out: set[Need] = set()
    for needs in _figure_needs(runs).values():
        if needs[0][0] not in ASPHALT:
            continue
        for need in needs:
            if _find_need(runs, need) is None:
                out.add(need)
    return sorted(out, key=lambda n: tuple(x or "" for x in n))


# --------------------------------------------------------------------------- drawing helpers

def _new_figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _save(fig, out: Path, name: str, formats: Sequence[str], dpi: int,
          files: FigureFiles) -> None:
    for fmt in formats:
        p = out / f"{name}.{fmt}"
        with atomic_path(p) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi)
        files.append(p)


def _col(ts: dict[str, np.ndarray], name: str) -> np.ndarray | None:
    c = ts.get(name)
    if c is None:
        return None
    try:
        return np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        return None


def _plot(ax, ts, x: str, y: str, scale: float = 1.0, **kw) -> bool:
    xv, yv = _col(ts, x), _col(ts, y)
    if xv is None or yv is None:
        return False
    ax.plot(xv, yv * scale, **kw)
    return True


def _dynamics_panels(axs, runs: Sequence[Run]) -> None:
    """Speed, sideslip (with Eq 7), yaw rate, trajectory; desired from the first run."""
    a_v, a_b, a_r, a_xy = axs
    ref = runs[0].ts
    for r in runs:
        kw = {"color": r.color(), "label": r.label}
        _plot(a_v, r.ts, "t", "vx", 3.6, **kw)
        _plot(a_b, r.ts, "t", "beta", 180 / math.pi, **kw)
        _plot(a_r, r.ts, "t", "r", 180 / math.pi, **kw)
        _plot(a_xy, r.ts, "x", "y", **kw)
    _plot(a_v, ref, "t", "vx_des", 3.6, label="desired", **DESIRED)
    _plot(a_r, ref, "t", "r_des", 180 / math.pi, label="desired", **DESIRED)
    if _plot(a_b, ref, "t", "beta_max", 180 / math.pi, label="Eq 7 limit", **LIMIT):
        _plot(a_b, ref, "t", "beta_max", -180 / math.pi, **LIMIT)
    if "y_des" in ref:
        _plot(a_xy, ref, "x", "y_des", label="desired", **DESIRED)
    a_v.set(xlabel="t [s]", ylabel="Vx [kph]", title="longitudinal speed")
    a_b.set(xlabel="t [s]", ylabel="beta [deg]", title="sideslip angle")
    a_r.set(xlabel="t [s]", ylabel="r [deg/s]", title="yaw rate")
    a_xy.set(xlabel="X [m]", ylabel="Y [m]", title="trajectory")
    for a in axs:
        a.legend(loc="best")


def _brake_col(ts, w: str) -> str:
    return f"T_b_{w}" if f"T_b_{w}" in ts else f"T_ehb_{w}"


def _comparison_figure(runs: Sequence[Run], title: str):
    n_t = len(runs) + 1
    n_rows = 2 + math.ceil(n_t / 2)
    fig = _new_figure(8.0, 2.3 * n_rows)
    axs = fig.subplots(n_rows, 2, squeeze=False)
    _dynamics_panels([axs[0, 0], axs[0, 1], axs[1, 0], axs[1, 1]], runs)
    flat = [axs[i, j] for i in range(2, n_rows) for j in range(2)]
    for ax, r in zip(flat, runs, strict=False):
        for w in WHEELS:
            _plot(ax, r.ts, "t", _brake_col(r.ts, w), color=WHEEL_COLORS[w], label=w)
        ax.set(xlabel="t [s]", ylabel="brake torque [Nm]", title=f"brakes: {r.label}")
        ax.legend(loc="best")
    ax = flat[len(runs)]
    for r in runs:
        if r.powertrain == "conventional" or "T_em_f" not in r.ts:
            _plot(ax, r.ts, "t", "T_eng", color=r.color(), label=f"engine: {r.label}")
        else:
            _plot(ax, r.ts, "t", "T_em_f", color=r.color(), label=f"front motor: {r.label}")
            _plot(ax, r.ts, "t", "T_em_r", color=r.color(), linestyle="-.",
                  label=f"rear motor: {r.label}")
    ax.set(xlabel="t [s]", ylabel="torque [Nm]", title="engine / motor torque")
    ax.legend(loc="best")
    for extra in flat[n_t:]:
        extra.set_visible(False)
    fig.suptitle(title)
    return fig


def _wheels_figure(run: Run, title: str):
    fig = _new_figure(10.0, 6.5)
    axs = fig.subplots(3, 4, squeeze=False, sharex=True)
    ts = run.ts
    t = _col(ts, "t")
    for j, w in enumerate(WHEELS):
        ths, tb = _col(ts, f"T_hs_{w}"), _col(ts, _brake_col(ts, w))
        if ths is not None and tb is not None:
            axs[0, j].plot(t, ths - np.abs(tb), color=WHEEL_COLORS[w])
        elif tb is not None:
            axs[0, j].plot(t, -np.abs(tb), color=WHEEL_COLORS[w])
        _plot(axs[1, j], ts, "t", f"Fz_{w}", 1e-3, color=WHEEL_COLORS[w])
        _plot(axs[2, j], ts, "t", f"s_{w}", color=WHEEL_COLORS[w], label="actual")
        _plot(axs[2, j], ts, "t", f"s_des_{w}", label="desired", **DESIRED)
        b = _col(ts, f"slip_bound_{w}")
        if b is not None and np.any(np.isfinite(b)):
            axs[2, j].plot(t, b, label="bound", **LIMIT)
            axs[2, j].plot(t, -b, **LIMIT)
        axs[0, j].set(title=w, ylabel="net torque [Nm]" if j == 0 else None)
        axs[1, j].set(ylabel="Fz [kN]" if j == 0 else None)
        axs[2, j].set(xlabel="t [s]", ylabel="slip [-]" if j == 0 else None)
    axs[2, 0].legend(loc="best")
    fig.suptitle(title)
    return fig


def _per_maneuver_lines(runs: Sequence[Run], panels: Sequence[tuple[str, Callable]],
                        title: str):
    fig = _new_figure(4.0 * len(panels), 3.0)
    axs = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (ylabel, draw) in zip(axs, panels, strict=True):
        for i, r in enumerate(runs):
            draw(ax, r, f"C{i % 10}")
        ax.set(xlabel="t [s]", ylabel=ylabel)
        ax.legend(loc="best")
    fig.suptitle(title)
    return fig


def _twist_draw(ax, r: Run, c: str) -> None:
    cols = [f"twist_{w}" for w in WHEELS if f"twist_{w}" in r.ts] or \
        [n for n in ("twist_f", "twist_r") if n in r.ts]
    styles = ("-", "--", "-.", ":")
    for k, name in enumerate(cols):
        _plot(ax, r.ts, "t", name, 180 / math.pi, color=c, linestyle=styles[k % 4],
              label=f"{r.maneuver} {name[6:]}")


def _alloc_calls(run: Run) -> dict[str, np.ndarray] | None:
    ns = _col(run.ts, "alloc_ns")
    if ns is None:
        return None
    m = np.isfinite(ns)
    if not np.any(m):
        return None
    out = {"ns": ns[m], "t": _col(run.ts, "t")[m]}
    for k in ("alloc_iter", "alloc_gap"):
        c = _col(run.ts, k)
        out[k] = c[m] if c is not None else np.full(m.sum(), np.nan)
    return out


def _thin(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_SCATTER else np.linspace(0, n - 1, MAX_SCATTER).astype(int)


def _solvers_figure(runs: Sequence[Run], maneuver: str):
    data = [(r, d) for r in runs if (d := _alloc_calls(r)) is not None]
    fig = _new_figure(12.0, 3.6)
    a_box, a_it, a_gap = fig.subplots(1, 3, squeeze=False)[0]
    names = [r.solver or r.label for r, _ in data]
    a_box.boxplot([d["ns"] / 1e3 for _, d in data], tick_labels=names, whis=(1, 99),
                  showfliers=True, flierprops={"markersize": 1.5})
    a_box.set_yscale("log")
    a_box.set(ylabel="solve time [us]", title="solve time (whiskers: p1-p99)")
    a_box.tick_params(axis="x", rotation=30)
    for i, (_, d) in enumerate(data):
        c = f"C{i % 10}"
        a_it.step(d["t"], d["alloc_iter"], where="post", color=c, label=names[i], linewidth=0.8)
        g = np.maximum(d["alloc_gap"], GAP_FLOOR)
        ok = np.isfinite(g)
        if np.any(ok):
            idx = _thin(int(ok.sum()))
            a_gap.scatter(d["ns"][ok][idx] / 1e3, g[ok][idx], s=2, alpha=0.25, color=c)
            a_gap.scatter([np.median(d["ns"][ok]) / 1e3], [np.median(g[ok])], s=40, color=c,
                          edgecolor="k", label=f"{names[i]} (median)", zorder=3)
    a_it.set(xlabel="t [s]", ylabel="iterations", title="iterations along the maneuver")
    a_it.legend(loc="best")
    a_gap.set_xscale("log")
    a_gap.set_yscale("log")
    a_gap.set(xlabel="solve time [us]", ylabel=f"objective gap (floor {GAP_FLOOR:g})",
              title="gap to exact vs time (Pareto)")
    if a_gap.collections:
        a_gap.legend(loc="best")
    fig.suptitle(f"Allocators on {maneuver} (proposed VSC)")
    return fig


def _pareto_all(runs: Sequence[Run]):
    pts: dict[str, list[tuple[float, float, str]]] = {}
    for r in runs:
        ns, gap = r.kpis.get("alloc_ns_median"), r.kpis.get("alloc_gap_max")
        if isinstance(ns, int | float) and isinstance(gap, int | float) and ns > 0:
            pts.setdefault(r.solver or r.label, []).append((ns / 1e3, max(gap, GAP_FLOOR),
                                                            r.maneuver))
    if not pts:
        return None
    fig = _new_figure(6.0, 4.5)
    ax = fig.subplots()
    markers = "osD^v<>pPX*h"
    mans = sorted({m for v in pts.values() for _, _, m in v})
    for i, (s, v) in enumerate(sorted(pts.items())):
        for x, y, m in v:
            ax.scatter([x], [y], color=f"C{i % 10}", marker=markers[mans.index(m) % 12], s=30)
        ax.scatter([], [], color=f"C{i % 10}", label=s)
    for j, m in enumerate(mans):
        ax.scatter([], [], color="0.4", marker=markers[j % 12], label=m)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel="median solve time [us]", ylabel=f"max objective gap (floor {GAP_FLOOR:g})",
           title="Allocators: cost vs optimality, every maneuver")
    ax.legend(loc="best", ncol=2)
    return fig


def _slip_bound_figure(slip_bound: Callable[[np.ndarray, np.ndarray], np.ndarray],
                       rule: str = "Eq 92 rule",
                       others: Sequence[tuple[str, Callable[[np.ndarray, np.ndarray],
                                                             np.ndarray]]] = ()):
    """Fig 50 analogue: u_thr against |alpha| per surface and over (mu, |alpha|) for the rule in
    use; with ``others`` (label, callable) a third panel compares the rules at 0 and 5 deg."""
    mu_lines = np.array([0.1, 0.2, 0.5, 1.0])
    alpha = np.radians(np.linspace(0.0, 12.0, 49))
    mu_grid = np.linspace(0.1, 1.0, 19)
    lines = np.asarray(slip_bound(mu_lines, alpha), dtype=float)
    grid = np.asarray(slip_bound(mu_grid, alpha), dtype=float)
    ncol = 3 if others else 2
    fig = _new_figure(4.5 * ncol, 3.5)
    axs = fig.subplots(1, ncol, squeeze=False)[0]
    a1, a2 = axs[0], axs[1]
    for i, (mu, lab) in enumerate(zip(mu_lines, ("ice", "snow", "wet", "dry"), strict=True)):
        a1.plot(np.degrees(alpha), lines[i], color=f"C{i}", label=f"mu = {mu:g} ({lab})")
    a1.set(xlabel="|alpha| [deg]", ylabel="u_thr [-]", title=f"slip bound u_thr ({rule})")
    a1.legend(loc="best")
    im = a2.pcolormesh(np.degrees(alpha), mu_grid, grid, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=a2, label="u_thr [-]")
    a2.set(xlabel="|alpha| [deg]", ylabel="mu [-]", title="u_thr(mu, alpha)")
    a2.grid(False)
    if others:
        a3 = axs[2]
        x = np.arange(mu_lines.size)
        width = 0.8 / len(others)
        two = np.radians([0.0, 5.0])
        for k, (lab, fn) in enumerate(others):
            v = np.asarray(fn(mu_lines, two), dtype=float)
            a3.bar(x + k * width, v[:, 0], width, color=f"C{k}", label=lab)
            a3.scatter(x + k * width, v[:, 1], color="k", marker="_", s=120, zorder=3)
        a3.set_xticks(x + 0.4 - width / 2, ["ice", "snow", "wet", "dry"])
        a3.set_yscale("log")
        a3.axhline(0.01, color="0.4", ls=":", lw=1.0)
        a3.set(ylabel="u_thr [-] (bar: 0 deg, dash: 5 deg)",
               title="rules (dotted: the seed's 1 % on snow)")
        a3.legend(loc="best", fontsize="small")
    return fig


def _default_slip_bound(fraction: float, rule: str | None = None
                        ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    from vsc.allocation_step import slip_bound_table  # lazy: numba compile

    kw = {} if rule is None else {"rule": rule}
    return lambda mu, alpha: slip_bound_table(np.asarray(mu, float), np.asarray(alpha, float),
                                              fraction, **kw)


def _slip_bound_rules() -> tuple[str, float, list[tuple[str, Callable]]]:
    """The rule of ``vsc/data/vsc.toml`` and every selectable rule, for Fig 50."""
    from vsc.allocation_step import BOUND_RULES, load_allocation_params

    ap = load_allocation_params()
    others = []
    for r in BOUND_RULES:
        f = ap.bound_fraction if r != "linear_range" else 0.9
        others.append((f"{r} ({f:g})", _default_slip_bound(f, r)))
    return ap.bound_rule, ap.bound_fraction, others


# --------------------------------------------------------------------------- entry point

def make_figures(results_dir: str | Path, out_dir: str | Path = "paper_figs", *,
                 formats: Sequence[str] = ("png", "pdf"),
                 slip_bound: Callable[[np.ndarray, np.ndarray], np.ndarray] | bool | None = None,
                 slip_bound_fraction: float = 0.95, dpi: int = 150) -> FigureFiles:
    """Write every figure the stored runs allow; returns the files (``.skipped`` lists the
    figures not drawn, with the reason). ``slip_bound``: callable ``(mu[], alpha[]) ->
    u_thr[mu, alpha]`` for Fig 50; None uses ``vsc.allocation_step.slip_bound_table`` at
    ``slip_bound_fraction``; False skips Fig 50."""
    from matplotlib import rc_context

    runs = scan_runs(results_dir)
    out = Path(out_dir)
    files = FigureFiles()

    def skip(name: str, why: str) -> None:
        files.skipped.append((name, why))
        log.info("figure %s skipped: %s", name, why)

    def emit(name: str, build: Callable[[], Any]) -> None:
        try:
            fig = build()
        except KeyError as exc:
            skip(name, f"column {exc} missing")
            return
        if fig is None:
            skip(name, "no data")
            return
        _save(fig, out, name, formats, dpi, files)

    with rc_context(STYLE):
        # per-maneuver comparisons
        titles = {"fig13_14": "Fuzzy VSC, conventional powertrain (cf. seed Fig 13-14)",
                  "fig41": "Stock VSC, conventional vs hybrid (cf. seed Fig 41)",
                  "fig55_58": "Proposed vs stock VSC (cf. seed Fig 55-58 a)"}
        present = {r.maneuver for r in runs}
        for name, needs in _figure_needs(runs).items():
            m = needs[0][0]
            found = [_find_need(runs, n) for n in needs]
            lacking = [n for n, f in zip(needs, found, strict=True) if f is None]
            if lacking:
                if m in ASPHALT or m in present:
                    skip(name, "missing runs: " + ", ".join(
                        "/".join(x for x in n[1:] if x) for n in lacking))
                continue
            chosen = [f for f in found if f is not None]
            if name.endswith("_wheels"):
                emit(name, lambda r=chosen[0], m=m: _wheels_figure(
                    r, f"{m}: {r.label} per wheel (cf. seed Fig 55-58 b)"))
                continue
            if name.startswith("fig41_"):
                extra = _pick(runs, m, "none")
                if extra is not None:
                    chosen.append(extra)
            key = name.rsplit("_" + m, 1)[0]
            emit(name, lambda c=chosen, m=m, k=key: _comparison_figure(
                c, f"{m}: {titles.get(k, k)}"))

        # multi-maneuver figures of the proposed VSC
        prop = [r for m in sorted(present) if (r := _pick(runs, m, "proposed")) is not None]
        if prop:
            emit("fig59_twist", lambda: _per_maneuver_lines(
                prop, [("half-shaft twist [deg]", _twist_draw)],
                "Half-shaft twist, proposed VSC (cf. seed Fig 59)"))
            emit("fig60_battery", lambda: _per_maneuver_lines(prop, [
                ("battery current [A] (+ discharge)",
                 lambda ax, r, c: _plot(ax, r.ts, "t", "I_batt", color=c, label=r.maneuver)),
                ("SOC [%]",
                 lambda ax, r, c: _plot(ax, r.ts, "t", "soc", 100.0, color=c, label=r.maneuver)),
            ], "Battery current and SOC, proposed VSC (cf. seed Fig 60)"))
            emit("fig70_roll", lambda: _per_maneuver_lines(prop, [
                ("roll angle [deg]",
                 lambda ax, r, c: _plot(ax, r.ts, "t", "phi", 180 / math.pi, color=c,
                                        label=r.maneuver)),
            ], "Roll angle, proposed VSC (cf. seed Fig 70)"))
        else:
            for n in ("fig59_twist", "fig60_battery", "fig70_roll"):
                skip(n, "no proposed runs")

        # slip bound (Fig 50)
        if slip_bound is False:
            skip("fig50_slip_bound", "disabled")
        else:
            try:
                if callable(slip_bound):
                    fn, rule, others = slip_bound, "given rule", []
                else:
                    rname, _frac, others = _slip_bound_rules()
                    fn = _default_slip_bound(slip_bound_fraction, rname)
                    rule = f"{rname}, {slip_bound_fraction:g}"
                emit("fig50_slip_bound", lambda: _slip_bound_figure(fn, rule, others))
            except Exception as exc:  # noqa: BLE001 - a figure must not stop the others
                skip("fig50_slip_bound", f"slip bound unavailable: {exc}")

        # allocator comparisons
        any_alloc = False
        for m in sorted(present):
            pr = [r for r in runs if r.maneuver == m and r.controller == "proposed"]
            if not any(_alloc_calls(r) is not None for r in pr):
                continue
            any_alloc = True
            emit(f"solvers_{m}", lambda pr=pr, m=m: _solvers_figure(pr, m))
        if any_alloc:
            emit("solvers_pareto", lambda: _pareto_all(
                [r for r in runs if r.controller == "proposed"]))
        else:
            skip("solvers", "no runs with allocation calls")
    return files
