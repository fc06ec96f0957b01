"""The worker: one case -> :class:`~experiments.sim.spec.RunSpec` -> ``experiments.sim.loop.simulate``
-> one KPI row. The only place of the campaign engine that calls the simulation.

:func:`run_case` never raises for a failed run: the row says ``status = "failed"`` and
``error`` (one line). The store's :meth:`write_run` writes the run's own files (the per-run
folder of the default comparison, or a Monte Carlo time series) here, in the worker, so the
parent only collects rows.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["choose_driver", "compiled_supported", "guard_kpis", "run_case", "spec_of"]


def compiled_supported(spec: Any) -> bool:
    """Whether the compiled driver runs ``spec`` (``experiments.sim.loop.compiled_supported``)."""
    from experiments.sim.loop import compiled_supported as supported

    return bool(supported(dataclasses.replace(spec, driver="auto")))


def choose_driver(spec: Any, fast: bool) -> str:
    """The loop driver of a run: ``"compiled"`` when the case asks for fast and the compiled
    driver supports the spec, else ``"python"``. The one place this is decided."""
    if not fast:
        return "python"
    return "compiled" if compiled_supported(spec) else "python"


def spec_of(case: Mapping[str, Any]) -> Any:
    """The RunSpec of a case (the comparison's own, or built from a Monte Carlo variation),
    with its driver chosen by :func:`choose_driver`."""
    from experiments.sim.spec import RunSpec, Variation

    sp = case.get("spec")
    if sp is None:
        v = dict(case["variation"])
        v["noise"] = tuple(tuple(x) for x in v["noise"])
        sp = RunSpec(case["maneuver"], case["controller"], case["solver"] or None,
                     case["powertrain"], mu_source=case["mu_source"],
                     exact_gap=bool(case["exact_gap"]), variation=Variation(**v))
    return dataclasses.replace(sp, driver=choose_driver(sp, bool(case.get("fast", False))))


def driver_used(meta: Mapping[str, Any]) -> str:
    """``meta["driver"]`` ("python" | "compiled"); older results say ``fast_path``."""
    d = meta.get("driver")
    if d in ("python", "compiled"):
        return str(d)
    return "compiled" if meta.get("fast_path") else "python"


def guard_kpis(g: Mapping[str, Any]) -> dict[str, Any]:
    """The loop's checks of every allocator call (experiments/sim/alloc_guard.py) as KPI fields."""
    from experiments.sim.alloc_guard import FAILED_SHARE_FLAG

    calls = int(g.get("calls", 0))
    failed = int(g.get("failed", 0))
    reasons = g.get("reasons") or []
    return {"alloc_failed": failed, "alloc_clipped": int(g.get("clipped", 0)),
            "alloc_deadline_misses": int(g.get("deadline_misses", 0)),
            "alloc_suspect": bool(calls and failed > FAILED_SHARE_FLAG * calls),
            "alloc_first_failure": reasons[0]["reason"] if reasons else ""}


def _inject_fault(fault: Any) -> None:
    """Test hook: ``{"kind": "exit" | "exit_once" | "raise", "marker": path}``."""
    if not fault:
        return
    kind = fault.get("kind")
    if kind == "raise":
        raise RuntimeError("injected fault")
    if kind == "exit_once":
        marker = Path(fault["marker"])
        if marker.exists():
            return
        marker.write_text("killed once\n")
        os._exit(17)
    if kind == "exit":
        os._exit(17)


def _base_row(case: Mapping[str, Any]) -> dict[str, Any]:
    if case.get("spec") is not None:  # the default comparison: the summary.csv columns
        return {"maneuver": case["maneuver_name"], "controller": case["controller"],
                "controller_used": "", "powertrain": case["powertrain"],
                "solver": case["solver"], "variant": case.get("variant") or "",
                "mu_source": case["mu_source"]}
    return {"run_id": case["run_id"], "sample": int(case["sample"]),
            "maneuver": case["maneuver_name"], "controller": case["controller"],
            "solver": case["solver"], "powertrain": case["powertrain"], **case["params"],
            "controller_used": ""}


def run_case(case: Mapping[str, Any], store: Any = None) -> dict[str, Any]:
    """Simulate one case; the KPI row: ids (and sampled parameters), every KPI, ``driver``,
    ``wall_s`` (the simulation alone), ``sim_cpu_s`` (its CPU time), ``case_s`` (the whole case: set-up, KPIs, writing),
    ``worker_pid``, ``status`` (``ok``/``failed``) and ``error`` (one line). With a
    ``store``, ``store.write_run(case, result, row)`` writes the run's files first."""
    t0 = time.perf_counter()
    row = _base_row(case)
    row.update(status="failed", error="", wall_s=math.nan, worker_pid=os.getpid())
    try:
        _inject_fault(case.get("fault"))
        from allocators import load_plugin
        from experiments.sim.kpis import compute_kpis
        from experiments.sim.loop import simulate

        for pl in case.get("plugins", ()):
            load_plugin(pl)
        spec = spec_of(case)
        c0 = time.process_time()
        res = simulate(spec)  # the one call of the simulation in the campaign engine
        sim_cpu = time.process_time() - c0
        kpis = compute_kpis(res.timeseries, res.meta)
        kpis["wall_s"] = res.wall_s
        kpis["sim_cpu_s"] = sim_cpu
        kpis.update(guard_kpis(res.meta.get("alloc_guard") or {}))
        row["controller_used"] = res.meta.get("controller_used", case["controller"])
        row["driver"] = driver_used(res.meta)
        row.update(kpis)
        if case.get("run_hash"):
            row["run_hash"] = case["run_hash"]
        if store is not None:
            store.write_run(case, res, row)
        del res
        row["status"] = "ok"
    except (Exception, SystemExit) as exc:  # a failed run is recorded; the campaign goes on
        row["error"] = one_line(exc)
    row["case_s"] = time.perf_counter() - t0
    return row


def one_line(exc: BaseException) -> str:
    """``Type: message at file:line`` (the place only for an unexpected exception)."""
    from experiments.sim.loop import SimulationError

    msg = str(exc).splitlines()[0] if str(exc) else ""
    if isinstance(exc, (SimulationError, ValueError)):
        return f"{type(exc).__name__}: {msg}"[:500]
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {msg}{where}"[:500]


def failed_row(case: Mapping[str, Any], exc: BaseException) -> dict[str, Any]:
    """The row of a case whose worker died under it (Dask's KilledWorker)."""
    row = _base_row(case)
    row.update(status="failed", error=one_line(exc), wall_s=math.nan)
    return row
