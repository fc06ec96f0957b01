"""The notebook API: one maneuver in a call, a campaign folder as one DataFrame.

>>> import experiments as ab
>>> res = ab.simulate("lane_change_dry", controller="proposed", solver="active_set")
>>> res.timeseries[["t", "vx", "r"]]            # pandas DataFrame, SI units
>>> res.timeseries.attrs["units"]["r"]          # 'rad/s'
>>> res.kpis["vx_err_max_kph"]
>>> df = ab.load_results("results/reference")   # one row per run, tidy

``simulate`` takes every :class:`experiments.sim.spec.RunSpec` field as a keyword (``powertrain``,
``mu_source``, ``dt``, ``exact_gap``, ``alloc_deadline_s``, ``variation``) and ``fast=True``
for the compiled loop where it covers the run (bit-identical results). A result draws with
the public functions of :mod:`experiments.reporting.figures` (``result.run`` is what they take).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from experiments.reporting import outputs

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

    from experiments.reporting.figures import Run

__all__ = ["Result", "load_results", "load_run", "simulate"]

ID_COLUMNS = ("maneuver", "controller", "powertrain", "solver")


def _frame(ts: dict[str, np.ndarray]) -> pd.DataFrame:
    """The time series as a DataFrame; ``.attrs["units"]`` and ``.attrs["descriptions"]``
    per column (``experiments.sim.columns``)."""
    import pandas as pd

    from experiments.sim.columns import describe

    df = pd.DataFrame({k: np.asarray(v) for k, v in ts.items()})
    units, desc = {}, {}
    for c in df.columns:
        try:
            units[c], desc[c] = describe(c)
        except (KeyError, ValueError):
            units[c], desc[c] = "", ""
    df.attrs["units"] = units
    df.attrs["descriptions"] = desc
    return df


@dataclass
class Result:
    """One run: ``timeseries`` (DataFrame, one row per control step, SI units in
    ``.attrs["units"]``), ``kpis`` (dict), ``meta`` (what the loop recorded), ``spec``."""

    maneuver: str
    controller: str
    solver: str | None
    powertrain: str
    timeseries: pd.DataFrame
    kpis: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    spec: Any = None
    wall_s: float = 0.0

    @property
    def run(self) -> Run:
        """This result as the figure functions take it (``experiments.reporting.figures``)."""
        from experiments.reporting.figures import Run

        ts = {c: self.timeseries[c].to_numpy() for c in self.timeseries.columns}
        return Run(self.maneuver, self.controller, self.solver, self.powertrain, Path("."),
                   _ts=ts, _kpis=dict(self.kpis))

    def __repr__(self) -> str:
        s = f"{self.maneuver}/{self.controller}" + (f"-{self.solver}" if self.solver else "")
        return f"<Result {s}@{self.powertrain}: {len(self.timeseries)} steps, {len(self.kpis)} KPIs>"


def simulate(maneuver: str | Path, controller: str = "proposed", solver: str | None = "active_set",
             *, fast: bool = True, **options: Any) -> Result:
    """Run one maneuver (a built-in name or a ``.toml`` path) closed loop and compute its KPIs.
    ``solver`` is the proposed VSC's allocator (ignored by the other controllers); ``options``
    are :class:`~experiments.sim.spec.RunSpec` fields. Bad arguments raise ``ValueError``."""
    from experiments.harness import impossible
    from experiments.sim.kpis import compute_kpis
    from experiments.sim.loop import simulate as _simulate
    from experiments.sim.spec import RunSpec

    names = {f.name for f in dataclasses.fields(RunSpec)} - {"maneuver", "controller", "solver"}
    bad = sorted(set(options) - names)
    if bad:
        raise ValueError(f"simulate: unknown option(s) {', '.join(bad)}; known: {', '.join(sorted(names))}")
    if controller == "proposed" and solver:
        from allocators import get

        get(solver)  # RegistryError (a ValueError) naming the known ones
    from experiments.sim.variants import resolve

    for key, kind in (("vehicle_file", "vehicle"), ("vsc_file", "vsc")):
        if options.get(key):  # a file, a built-in variant name (e.g. "roll_row") or "default"
            options[key] = resolve(kind, str(options[key]))
    sp = RunSpec(str(maneuver), controller, solver if controller == "proposed" else None, **options)
    why = impossible(sp)
    if why:
        raise ValueError(f"simulate: {controller} with {sp.powertrain}"
                         + (f" and {solver}" if sp.solver else "") + f": {why}")
    if not fast and "driver" not in options:  # fast: the compiled driver where it runs
        sp = dataclasses.replace(sp, driver="python")
    res = _simulate(sp)
    kpis = compute_kpis(res.timeseries, res.meta)
    return Result(res.meta.get("maneuver", str(maneuver)), controller, sp.solver, sp.powertrain,
                  _frame(res.timeseries), kpis, dict(res.meta), sp, res.wall_s)


def load_run(path: str | Path) -> Result:
    """A stored run (``<results>/<maneuver>/<run>/``) as a :class:`Result`."""
    from experiments.reporting.figures import scan_runs

    d = Path(path)
    if not outputs.is_complete(d):
        raise ValueError(f"{d}: not a complete run (timeseries.parquet and kpis.json)")
    run = next((r for r in scan_runs(d.parent.parent) if r.path.resolve() == d.resolve()), None)
    if run is None:  # pragma: no cover - a complete run is always found by the scan
        raise ValueError(f"{d}: not under <results>/<maneuver>/")
    kpis = {k: v for k, v in run.kpis.items() if k not in ("run", "row", "run_inputs")}
    return Result(run.maneuver, run.controller, run.solver, run.powertrain or "hybrid",
                  _frame(run.ts), kpis)


def load_results(path: str | Path) -> pd.DataFrame:
    """A results folder as one tidy DataFrame, a row per run: ``maneuver, controller,
    powertrain, solver`` then every scalar KPI, and ``path`` (the run's folder). A Monte Carlo
    campaign folder (``campaign.json``) gives its KPI rows, a row per run id."""
    import pandas as pd

    d = Path(path)
    if not d.is_dir():
        raise ValueError(f"{d}: no such results folder")
    if (d / "campaign.json").exists():
        from experiments.campaign import read_results

        return pd.DataFrame(read_results(d))
    from experiments.reporting.figures import scan_runs

    rows = []
    for r in scan_runs(d):
        k = r.kpis
        row = dict(k["row"]) if isinstance(k.get("row"), dict) else {
            n: v for n, v in k.items() if isinstance(v, int | float | str | bool) or v is None}
        row.setdefault("maneuver", r.maneuver)
        row.setdefault("controller", r.controller)
        row.setdefault("solver", r.solver or "")
        row.setdefault("variant", r.variant or "")
        row["powertrain"] = row.get("powertrain") or r.powertrain
        row["path"] = str(r.path)
        rows.append({n: v for n, v in row.items() if not isinstance(v, dict | list)})
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    first = [c for c in (*ID_COLUMNS, "path") if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]
