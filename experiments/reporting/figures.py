"""Regenerate the comparison figures from stored runs (SPEC CLI ``figures``).

``make_figures(results_dir, out_dir)`` scans ``<results>/<maneuver>/<controller>[-<solver>]
[@<powertrain>]/`` for complete runs (``timeseries.parquet`` + ``kpis.json``) and writes PNG and
PDF files (matplotlib, no pyplot state: each figure is a ``matplotlib.figure.Figure`` rendered by
the Agg/PDF canvases) in one style, in the seed's units (kph, deg, deg/s):

* ``fig13_14_<maneuver>``: fuzzy1 vs fuzzy2 vs none (conventional): speed with desired,
  sideslip with the Eq 7 limit, yaw rate with desired, trajectory; per-wheel brake torques per
  controller and the engine torque (the seed's Fig 13-14).
* ``fig41_<maneuver>``: stock VSC with the conventional vs the hybrid powertrain (Fig 41).
* ``hub_vs_hybrid_<maneuver>``: the proposed VSC on the four hub motors vs the hybrid (issue 17),
  and ``hub_vectoring_<maneuver>``: the hub car's four motor torques, the yaw moment and net
  force they make together, and its brakes (:func:`vectoring_figure`).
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

from experiments.reporting.figure_style import (  # noqa: F401 - the style names are public here too
    ALLOCATOR_NAMES,
    COL1_IN,
    COL2_IN,
    COLORS,
    CONTROLLER_NAMES,
    DEG,
    DESIRED,
    KPH,
    LIMIT,
    STYLE,
    WHEEL_COLORS,
    WHEELS,
    _legend_outside,
    _letters,
    _no_minor_labels,
    allocator_color,
    allocator_name,
    maneuver_name,
    subplots,
)
from experiments.reporting.outputs import (
    KPIS_NAME,
    TIMESERIES_NAME,
    atomic_path,
    is_complete,
    read_json,
    read_parquet,
    read_parquet_metadata,
)

__all__ = ["COL1_IN", "COL2_IN", "FigureFiles", "Run", "allocator_color", "battery_figure",
           "comparison_figure", "display_name", "make_figures", "missing_runs", "pareto_figure",
           "roll_figure", "scan_runs", "solvers_figure", "subplots", "twist_figure",
           "vectoring_figure", "wheels_figure"]

log = logging.getLogger(__name__)

ASPHALT = ("lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet")
DEFAULT_SOLVER = "active_set"  # the CLI's default for ``run``
IMPLIED_POWERTRAIN = {"fuzzy1": "conventional", "fuzzy2": "conventional", "proposed": "hybrid"}
GAP_FLOOR = 1e-16  # log axes: gaps of exactly 0 are drawn at this floor
MAX_SCATTER = 3000  # per allocator per panel
def display_name(run: Run) -> str:
    """"Proposed, active set", "Stock, conventional", "No VSC" (the legend name of a run),
    with ", <variant>" for a run of non-default parameter files."""
    name = CONTROLLER_NAMES.get(run.controller, run.controller)
    var = f", {run.variant}" if getattr(run, "variant", None) else ""
    if run.controller == "proposed":
        hub = ", hub motors" if run.powertrain == "hub" else ""
        return f"{name}, {allocator_name(run.solver or DEFAULT_SOLVER)}{hub}{var}"
    if run.controller in ("stock", "fuzzy1", "fuzzy2") and run.powertrain:
        return f"{name}, {run.powertrain}{var}"
    return name + var

@dataclass
class Run:
    """One stored run; ``ts`` and ``kpis`` are read on first use."""

    maneuver: str
    controller: str
    solver: str | None
    powertrain: str | None
    path: Path
    variant: str | None = None  # the label of non-default parameter files (sim/variants.py)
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
        s += f"@{self.powertrain}" if self.powertrain else ""
        return s + (f"+{self.variant}" if self.variant else "")

    @property
    def name(self) -> str:
        return display_name(self)

    def color(self):
        if self.controller == "proposed":
            return allocator_color(self.solver or DEFAULT_SOLVER, light=self.powertrain == "hub")
        if self.controller == "stock":
            return COLORS.get(f"stock@{self.powertrain}", "tab:brown")
        return COLORS.get(self.controller, "tab:brown")


class FigureFiles(list):
    """The files written (a list of Paths) plus ``skipped``: ``[(figure, reason), ...]``."""

    def __init__(self) -> None:
        super().__init__()
        self.skipped: list[tuple[str, str]] = []


# --------------------------------------------------------------------------- discovery

def _parse_dir(name: str) -> tuple[str, str | None, str | None, str | None]:
    """(controller, solver, powertrain, variant) of ``<controller>[-<solver>][@<powertrain>]
    [+<variant>]``."""
    name, _, variant = name.partition("+")
    base, _, pt = name.partition("@")
    ctl, _, solver = base.partition("-")
    return ctl, (solver or None), (pt or None), (variant or None)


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
            ctl, solver, pt, variant = _parse_dir(rdir.name)
            run = Run(mdir.name, ctl, solver, pt, rdir, variant=variant)
            if pt is None:
                run.powertrain = _stored_powertrain(run) or IMPLIED_POWERTRAIN.get(ctl, "hybrid")
            runs.append(run)
    return runs


def _pick(runs: Sequence[Run], maneuver: str, controller: str,
          powertrain: str | None = None, solver: str | None = None) -> Run | None:
    cands = [r for r in runs if r.maneuver == maneuver and r.controller == controller
             and (powertrain is None or r.powertrain in (powertrain, None))
             and (solver is None or r.solver == solver)]
    # the seed's figures show the default parameter files; a variant only where none is held
    cands = [r for r in cands if r.variant is None] or cands
    if not cands:
        return None
    exact = [r for r in cands if r.powertrain == powertrain]
    if not exact:  # no powertrain asked: the seed's (hybrid for proposed) before hub
        exact = [r for r in cands if r.powertrain != "hub"] or cands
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
        # issue 17: the four hub motors beside the hybrid, and their torque vectoring
        needs[f"hub_vs_hybrid_{m}"] = [(m, "proposed", ps, "hub"), (m, "proposed", ps, "hybrid")]
        needs[f"hub_vectoring_{m}"] = [(m, "proposed", ps, "hub")]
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
        kw = {"color": r.color(), "label": r.name}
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
    a_v.set(xlabel="t [s]", ylabel=f"$V_x$ [{KPH}]", title="longitudinal speed")
    a_b.set(xlabel="t [s]", ylabel=r"$\beta$ [deg]", title="sideslip angle")
    a_r.set(xlabel="t [s]", ylabel="r [deg/s]", title="yaw rate")
    a_xy.set(xlabel="X [m]", ylabel="Y [m]", title="trajectory")


def _brake_col(ts, w: str) -> str:
    return f"T_b_{w}" if f"T_b_{w}" in ts else f"T_ehb_{w}"


def comparison_figure(runs: Sequence[Any], title: str = ""):
    """Dynamics of several runs (speed, sideslip, yaw rate, path), the brake torques of each
    and the engine or motor torques; two columns wide. ``runs``: :class:`Run` or
    :class:`experiments.api.Result` objects."""
    runs = _as_runs(runs)
    n_t = len(runs) + 1
    n_rows = 2 + math.ceil(n_t / 2)
    fig = _new_figure(COL2_IN, 1.75 * n_rows + 0.5)
    axs = fig.subplots(n_rows, 2, squeeze=False)
    _dynamics_panels([axs[0, 0], axs[0, 1], axs[1, 0], axs[1, 1]], runs)
    flat = [axs[i, j] for i in range(2, n_rows) for j in range(2)]
    for ax, r in zip(flat, runs, strict=False):
        for w in WHEELS:
            _plot(ax, r.ts, "t", _brake_col(r.ts, w), color=WHEEL_COLORS[w], label=f"brake {w}")
        ax.set(xlabel="t [s]", ylabel="brake torque [N m]", title=f"brakes: {r.name}")
    ax = flat[len(runs)]
    for r in runs:
        if r.powertrain == "conventional" or "T_em_f" not in r.ts:
            _plot(ax, r.ts, "t", "T_eng", color=r.color(), label="_eng")
        else:
            _plot(ax, r.ts, "t", "T_em_f", color=r.color(), label="_f")
            _plot(ax, r.ts, "t", "T_em_r", color=r.color(), linestyle="-.", label="_r")
    ax.set(xlabel="t [s]", ylabel="torque [N m]",
           title="engine (solid) / front (solid), rear (dash-dot) motors"
           + (" (hub: axle sums at the wheels)" if any(r.powertrain == "hub" for r in runs) else ""))
    for extra in flat[n_t:]:
        extra.set_visible(False)
    vis = [a for a in axs.flat if a.get_visible()]
    _letters(vis)
    _legend_outside(fig, vis, ncol=4)
    if title:
        fig.suptitle(title)
    return fig


_comparison_figure = comparison_figure


def vectoring_figure(run: Any, title: str = ""):
    """The hub car's torque vectoring (issue 17): (a) the four wheel motors' torques, (b) what
    they make together: the yaw moment ``sum(-y_i T_i / r_w)`` and the net longitudinal force
    ``sum(T_i / r_w)`` of the motors alone (wheel frame, steer angle neglected), beside the
    demanded ``Mz_des`` and ``Fx_des``, (c) the brakes; one column wide."""
    run = _as_runs([run])[0]
    ts = run.ts
    t = _col(ts, "t")
    tm = [_col(ts, f"T_em_{w}") for w in WHEELS]
    if t is None or any(c is None for c in tm):
        raise KeyError("T_em_fl")
    fig = _new_figure(COL1_IN, 5.2)
    a_m, a_f, a_b = fig.subplots(3, 1, sharex=True)
    for w, c in zip(WHEELS, tm, strict=True):
        a_m.plot(t, c, color=WHEEL_COLORS[w], label=f"motor {w}")
    from plant.params import load_vehicle

    vp = load_vehicle()  # the built-in car's rolling radius and track
    rw, half = vp.wheel.r_w, 0.5 * vp.chassis.track
    mz = (-tm[0] + tm[1] - tm[2] + tm[3]) * half / rw  # left wheels at y = +t/2: M = -y Fx
    fx = (tm[0] + tm[1] + tm[2] + tm[3]) / rw
    a_f.plot(t, mz * 1e-3, color="tab:purple", label="motors' yaw moment [kN m]")
    a_f.plot(t, fx * 1e-3, color="tab:olive", label="motors' net force [kN]")
    _plot(a_f, ts, "t", "Mz_des", 1e-3, color="tab:purple", linestyle=":",
          label="demanded yaw moment [kN m]")
    for w in WHEELS:
        _plot(a_b, ts, "t", _brake_col(ts, w), color=WHEEL_COLORS[w], label=f"brake {w}")
    a_m.set(ylabel="motor torque [N m]", title="wheel motors")
    a_f.set(ylabel="kN m, kN", title="what the motors make together")
    a_b.set(xlabel="t [s]", ylabel="brake torque [N m]", title="friction brakes")
    axs = [a_m, a_f, a_b]
    _letters(axs)
    _legend_outside(fig, axs, ncol=2)
    fig.suptitle(title or f"{maneuver_name(run.maneuver)}: {run.name}, torque vectoring")
    return fig


def wheels_figure(run: Any, title: str = ""):
    """Per wheel: net torque (half-shaft minus brake), normal load, desired and actual slip
    with the allocation bound (cf. seed Fig 55-58 b); two columns wide."""
    run = _as_runs([run])[0]
    fig = _new_figure(COL2_IN, 4.6)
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
        _plot(axs[2, j], ts, "t", f"s_{w}", color=WHEEL_COLORS[w], label="actual slip")
        _plot(axs[2, j], ts, "t", f"s_des_{w}", label="desired slip", **DESIRED)
        b = _col(ts, f"slip_bound_{w}")
        if b is not None and np.any(np.isfinite(b)):
            axs[2, j].plot(t, b, label=r"bound $\pm u_{thr}$", **LIMIT)
            axs[2, j].plot(t, -b, **LIMIT)
        axs[0, j].set(title=w, ylabel="net torque [N m]" if j == 0 else None)
        axs[1, j].set(ylabel="$F_z$ [kN]" if j == 0 else None)
        axs[2, j].set(xlabel="t [s]", ylabel="slip [-]" if j == 0 else None)
    _letters(list(axs.flat))
    _legend_outside(fig, [axs[2, 0]], ncol=3)
    fig.suptitle(title or f"{maneuver_name(run.maneuver)}: {run.name}, per wheel")
    return fig


_wheels_figure = wheels_figure


def _as_runs(items: Sequence[Any]) -> list[Run]:
    """Runs from :class:`Run` or :class:`experiments.api.Result` objects."""
    out = []
    for it in items:
        out.append(it.run if hasattr(it, "timeseries") and hasattr(it, "run") else it)
    return out


def _small_multiples(runs: Sequence[Run], draw: Callable, ylabel: str, title: str,
                     ncol: int = 3, twin: tuple[str, Callable] | None = None):
    """One panel per maneuver (shared axes), two columns wide; ``draw(ax, run)``."""
    n = len(runs)
    nc = min(ncol, n)
    nr = math.ceil(n / nc)
    fig = _new_figure(COL2_IN, 1.45 * nr + 0.7)
    axs = fig.subplots(nr, nc, squeeze=False, sharex=True, sharey=True)
    flat = list(axs.flat)
    twins = []
    for ax, r in zip(flat, runs, strict=False):
        draw(ax, r)
        ax.set_title(maneuver_name(r.maneuver))
        if twin is not None:
            tx = ax.twinx()
            twin[1](tx, r)
            tx.grid(False)
            twins.append(tx)
    for i, ax in enumerate(flat):
        if i >= n:
            ax.set_visible(False)
            continue
        if i % nc == 0:
            ax.set_ylabel(ylabel)
        if i >= n - nc:
            ax.set_xlabel("t [s]")
            ax.xaxis.set_tick_params(labelbottom=True)
    if twins:
        lo = min(t.get_ylim()[0] for t in twins)
        hi = max(t.get_ylim()[1] for t in twins)
        for i, tx in enumerate(twins):
            tx.set_ylim(lo, hi)
            if (i % nc) != nc - 1 and i != len(twins) - 1:
                tx.tick_params(labelright=False)
            else:
                tx.set_ylabel(twin[0])
    _letters(flat)
    _legend_outside(fig, flat[:1] + twins[:1], ncol=4)
    fig.suptitle(title)
    return fig


def twist_figure(runs: Sequence[Any]):
    """Half-shaft twist per maneuver, one panel each, a line per shaft (cf. seed Fig 59)."""
    runs = _as_runs(runs)
    return _small_multiples(runs, _twist_draw, "twist [deg]",
                            "Half-shaft twist, proposed VSC (cf. seed Fig 59)")


def battery_figure(runs: Sequence[Any]):
    """Battery current (left axis) and SOC (right axis) per maneuver (cf. seed Fig 60)."""
    runs = _as_runs(runs)

    def cur(ax, r):
        _plot(ax, r.ts, "t", "I_batt", color="C0", label="current (+ discharge)")

    def soc(ax, r):
        _plot(ax, r.ts, "t", "soc", 100.0, color="C3", linestyle="--", label="SOC")

    return _small_multiples(runs, cur, "$I_{batt}$ [A]",
                            "Battery current and SOC, proposed VSC (cf. seed Fig 60)",
                            twin=("SOC [%]", soc))


def roll_figure(runs: Sequence[Any]):
    """Roll angle of every maneuver on one axis, one column wide (cf. seed Fig 70)."""
    runs = _as_runs(runs)
    fig = _new_figure(COL1_IN, 3.4)
    ax = fig.subplots()
    for i, r in enumerate(runs):
        _plot(ax, r.ts, "t", "phi", 180 / math.pi, color=f"C{i % 10}",
              linestyle=("-", "--", "-.")[(i // 10) % 3], label=maneuver_name(r.maneuver))
    ax.set(xlabel="t [s]", ylabel=r"roll angle $\varphi$ [deg]",
           title="Roll angle, proposed VSC (cf. seed Fig 70)")
    _legend_outside(fig, [ax], ncol=3)
    return fig


def _twist_draw(ax, r: Run) -> None:
    cols = [f"twist_{w}" for w in WHEELS if f"twist_{w}" in r.ts] or \
        [n for n in ("twist_f", "twist_r") if n in r.ts]
    axle = {"f": "tab:blue", "r": "tab:red"}
    for name in cols:
        k = name[6:]
        _plot(ax, r.ts, "t", name, 180 / math.pi, color=WHEEL_COLORS.get(k, axle.get(k, "k")),
              label=f"shaft {k}")


def _alloc_calls(run: Run) -> dict[str, np.ndarray] | None:
    """The calls with an own compute time (``alloc_compute_ns``, the clock every driver and
    the reporting external solvers share; the Python call time is not pooled with it)."""
    ns = _col(run.ts, "alloc_compute_ns")
    if ns is None:
        return None
    m = np.isfinite(ns) & (ns >= 0)
    if not np.any(m):
        return None
    out = {"ns": ns[m], "t": _col(run.ts, "t")[m]}
    for k in ("alloc_iter", "alloc_gap"):
        c = _col(run.ts, k)
        out[k] = c[m] if c is not None else np.full(m.sum(), np.nan)
    return out


def _thin(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_SCATTER else np.linspace(0, n - 1, MAX_SCATTER).astype(int)


def solvers_figure(runs: Sequence[Any], maneuver: str | None = None):
    """Allocators of the proposed VSC on one maneuver: solve-time distribution (log),
    iterations along the maneuver, objective gap against solve time (where the gap is
    defined); one colour per allocator, two columns wide."""
    runs = _as_runs(runs)
    data = [(r, d) for r in runs if (d := _alloc_calls(r)) is not None]
    maneuver = maneuver or (runs[0].maneuver if runs else "")
    fig = _new_figure(COL2_IN, 2.9)
    a_box, a_it, a_gap = fig.subplots(1, 3, squeeze=False)[0]
    names = [allocator_name(r.solver) if r.solver else r.name for r, _ in data]
    colors = [allocator_color(r.solver or r.label) for r, _ in data]
    bp = a_box.boxplot([d["ns"] / 1e3 for _, d in data], whis=(1, 99), patch_artist=True,
                       showfliers=True, flierprops={"markersize": 1.0},
                       medianprops={"color": "k"})
    for patch, c in zip(bp["boxes"], colors, strict=True):
        patch.set_facecolor(c)
    a_box.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right")
    a_box.set_yscale("log")
    a_box.set(ylabel=r"compute time [$\mu$s]", title="compute time (whiskers p1-p99)")
    for i, (_, d) in enumerate(data):
        c = colors[i]
        a_it.step(d["t"], d["alloc_iter"], where="post", color=c, label=names[i], linewidth=0.8)
        g = np.maximum(d["alloc_gap"], GAP_FLOOR)
        ok = np.isfinite(g)
        if np.any(ok):
            idx = _thin(int(ok.sum()))
            a_gap.scatter(d["ns"][ok][idx] / 1e3, g[ok][idx], s=1.5, alpha=0.25, color=c,
                          rasterized=True)
            a_gap.scatter([np.median(d["ns"][ok]) / 1e3], [np.median(g[ok])], s=30, color=c,
                          edgecolor="k", zorder=3)
    a_it.set(xlabel="t [s]", ylabel="iterations", title="iterations")
    a_gap.set_xscale("log")
    a_gap.set_yscale("log")
    _no_minor_labels(a_gap)
    a_gap.set(xlabel=r"compute time [$\mu$s]", ylabel=f"gap to exact (floor {GAP_FLOOR:g})",
              title="gap vs time (dot: median)")
    _letters([a_box, a_it, a_gap])
    _legend_outside(fig, [a_it], ncol=min(len(names), 5))
    fig.suptitle(f"Allocators of the proposed VSC, {maneuver_name(maneuver)}")
    return fig


_solvers_figure = solvers_figure


def pareto_figure(runs: Sequence[Any]):
    """Median solve time vs max gap per allocator (colour) and maneuver (marker), from
    kpis.json; one column wide. Allocators without a defined gap are left out (named in the
    title)."""
    runs = _as_runs(runs)
    pts: dict[str, list[tuple[float, float, str]]] = {}
    for r in runs:
        ns, gap = r.kpis.get("alloc_compute_ns_median"), r.kpis.get("alloc_gap_max")
        if isinstance(ns, int | float) and isinstance(gap, int | float) and ns > 0:
            pts.setdefault(r.solver or r.label, []).append((ns / 1e3, max(gap, GAP_FLOOR),
                                                            r.maneuver))
    if not pts:
        return None
    fig = _new_figure(COL1_IN, 3.9)
    ax = fig.subplots()
    markers = "osD^v<>pPX*h"
    mans = sorted({m for v in pts.values() for _, _, m in v})
    for s_, v in sorted(pts.items()):
        c = allocator_color(s_)
        for x, y, m in v:
            ax.scatter([x], [y], color=c, marker=markers[mans.index(m) % 12], s=18)
        ax.scatter([], [], color=c, marker="s", label=allocator_name(s_))
    for j, m in enumerate(mans):
        ax.scatter([], [], color="0.4", marker=markers[j % 12], label=maneuver_name(m))
    ax.set_xscale("log")
    ax.set_yscale("log")
    _no_minor_labels(ax)
    ax.set(xlabel=r"median compute time [$\mu$s]", ylabel=f"max gap to exact (floor {GAP_FLOOR:g})",
           title="cost vs optimality, every maneuver")
    _legend_outside(fig, [ax], ncol=2)
    return fig


_pareto_all = pareto_figure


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
                  "fig55_58": "Proposed vs stock VSC (cf. seed Fig 55-58 a)",
                  "hub_vs_hybrid": "Proposed VSC, four hub motors vs the hybrid's two axle motors"}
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
            if name.startswith("hub_vectoring_"):
                emit(name, lambda r=chosen[0]: vectoring_figure(r))
                continue
            if name.endswith("_wheels"):
                emit(name, lambda r=chosen[0], m=m: wheels_figure(
                    r, f"{maneuver_name(m)}: {r.name}, per wheel (cf. seed Fig 55-58 b)"))
                continue
            if name.startswith("fig41_"):
                extra = _pick(runs, m, "none")
                if extra is not None:
                    chosen.append(extra)
            key = name.rsplit("_" + m, 1)[0]
            emit(name, lambda c=chosen, m=m, k=key: comparison_figure(
                c, f"{maneuver_name(m)}: {titles.get(k, k)}"))

        # multi-maneuver figures of the proposed VSC
        prop = [r for m in sorted(present) if (r := _pick(runs, m, "proposed")) is not None]
        if prop:
            emit("fig59_twist", lambda: twist_figure(prop))
            emit("fig60_battery", lambda: battery_figure(prop))
            emit("fig70_roll", lambda: roll_figure(prop))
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
            emit(f"solvers_{m}", lambda pr=pr, m=m: solvers_figure(pr, m))
        if any_alloc:
            emit("solvers_pareto", lambda: pareto_figure(
                [r for r in runs if r.controller == "proposed"]))
        else:
            skip("solvers", "no runs with allocation calls")
    return files
