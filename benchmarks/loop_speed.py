"""Wall time of one 10 s closed-loop maneuver on each driver, beside the issue-14 targets.

    python benchmarks/loop_speed.py [--maneuver j_turn_dry] [--repeat 3]
        [--solvers active_set,fixed_point_newton,osqp] [--no-gap]

Targets (issue 14, this 2-core machine): the compiled driver with ``active_set`` at least 100x
real time, the Python driver with ``osqp`` at least 25x. Each row is the best of ``--repeat``
runs after one warm-up run (numba cache warm, solver imports done). With ``osqp`` a row
``osqp (pybind11)`` runs the same backend through the pybind11 wrappers instead of OSQP's C
API (``Osqp.c_api = False``: the issue-14 code before the C API path), for the ratio in one run. ``wall`` is the whole
call, setup included (``RunResult.wall_s``); ``steps`` the time of the steps alone (the
run's ``ctrl_ns`` and plant are inside it; the setup is what start-up measures,
benchmarks/startup.py). ``plant only`` is the open-loop plant over the same number of steps
(``Vehicle.run``), the floor of any closed loop. The machine is shared: the load average is
printed; compare rows of one run.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import os
import time

import numpy as np

from experiments.sim.loop import simulate
from experiments.sim.maneuvers import load_maneuver
from experiments.sim.spec import RunSpec
from plant.state import N_CMD
from plant.vehicle import Vehicle

TARGETS = {("compiled", "active_set"): 100.0, ("python", "osqp"): 25.0}


def best_of(spec: RunSpec, repeat: int) -> tuple[float, float]:
    """(wall of the whole call, wall of the steps alone), best of ``repeat``."""
    simulate(spec)  # warm-up: numba cache, solver imports
    best = (np.inf, np.inf)
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate(spec)
        wall = time.perf_counter() - t0
        steps = wall - float(res.meta.get("setup_s", 0.0))
        best = min(best, (wall, steps))
    return best


def plant_only(duration_s: float, repeat: int) -> float:
    v = Vehicle()
    n = int(round(duration_s / 1e-3))
    cmds = np.zeros((n, N_CMD))
    v.reset(speed=25.0)
    v.run(cmds[:10])
    best = np.inf
    for _ in range(repeat):
        v.reset(speed=25.0)
        t0 = time.perf_counter()
        v.run(cmds)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maneuver", default="j_turn_dry")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--solvers", default="active_set,fixed_point_newton,osqp")
    ap.add_argument("--no-gap", action="store_true", help="exact_gap=False (no exact solve)")
    a = ap.parse_args()
    dur = load_maneuver(a.maneuver).duration_s
    gap = not a.no_gap
    print(f"maneuver {a.maneuver} ({dur:g} s), exact_gap={gap}, best of {a.repeat}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'driver':<10} {'allocator':<20} {'wall [s]':>9} {'steps [s]':>10} "
          f"{'x real time':>12} {'(steps)':>9}  target")
    rows = []
    for solver in a.solvers.split(","):
        for driver in ("compiled", "python"):
            spec = RunSpec(a.maneuver, "proposed", solver, exact_gap=gap, driver=driver)
            if driver == "compiled":
                from experiments.sim.loop import compiled_supported

                if not compiled_supported(spec):
                    continue
            rows.append((driver, solver, *best_of(spec, a.repeat)))
            if solver == "osqp" and driver == "python":
                from allocators.osqp_ import Osqp

                Osqp.c_api = False
                try:
                    rows.append((driver, "osqp (pybind11)", *best_of(spec, a.repeat)))
                finally:
                    Osqp.c_api = True
    for ctrl in ("stock", "none"):
        rows.append(("compiled", f"({ctrl})", *best_of(RunSpec(a.maneuver, ctrl), a.repeat)))
    w = plant_only(dur, a.repeat)
    rows.append(("plant only", "-", w, w))
    for driver, solver, wall, steps in rows:
        tgt = TARGETS.get((driver, solver))
        mark = "" if tgt is None else f">= {tgt:g}x {'ok' if dur / steps >= tgt else 'MISSED'}"
        print(f"{driver:<10} {solver:<20} {wall:9.3f} {steps:10.3f} {dur / wall:11.1f}x "
              f"{dur / steps:8.1f}x  {mark}")


if __name__ == "__main__":
    main()
