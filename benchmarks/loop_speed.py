"""Wall time of one 10 s closed-loop maneuver: ``simulate`` vs the compiled ``simulate_fast``.

    /work/venv/bin/python benchmarks/loop_speed.py [--maneuver j_turn_dry] [--repeat 3]
        [--solvers active_set,fixed_point_seed,osqp,cvxpy_wls] [--no-gap]

Target (issue 5): <= 0.2 s per 10 s maneuver (50x real time) for the proposed VSC with
``active_set``. Each row is the best of ``--repeat`` runs after one warm-up run (numba cache
warm, solver imports done); the time is the whole call, setup included (``RunResult.wall_s``).
``plant only`` is the open-loop plant over the same number of steps (``Vehicle.run``), the
floor of any closed loop on this plant. The machine is shared: the load average is printed.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import os
import time

import numpy as np

from experiments.fastloop import simulate_fast
from experiments.loop import RunSpec, simulate
from experiments.maneuvers import load_maneuver
from plant.vehicle import N_CMD, Vehicle


def best_of(fn, spec: RunSpec, repeat: int) -> float:
    fn(spec)  # warm-up: numba cache, solver imports
    return min(fn(spec).wall_s for _ in range(repeat))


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
    ap.add_argument("--solvers", default="active_set,fixed_point_seed,osqp,cvxpy_wls")
    ap.add_argument("--no-gap", action="store_true", help="exact_gap=False (no exact solve)")
    a = ap.parse_args()
    dur = load_maneuver(a.maneuver).duration_s
    gap = not a.no_gap
    print(f"maneuver {a.maneuver} ({dur:g} s), exact_gap={gap}, best of {a.repeat}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'loop':<16} {'allocator':<18} {'wall [s]':>9} {'x real time':>12}")
    rows = []
    for solver in a.solvers.split(","):
        rows.append(("simulate", solver, best_of(simulate, RunSpec(a.maneuver, "proposed", solver,
                                                                   exact_gap=gap), a.repeat)))
    rows.append(("simulate_fast", "active_set",
                 best_of(simulate_fast, RunSpec(a.maneuver, "proposed", "active_set",
                                                exact_gap=gap), a.repeat)))
    rows.append(("simulate_fast", "(none: no VSC)",
                 best_of(simulate_fast, RunSpec(a.maneuver, "none"), a.repeat)))
    rows.append(("plant only", "-", plant_only(dur, a.repeat)))
    for loop, solver, w in rows:
        print(f"{loop:<16} {solver:<18} {w:9.3f} {dur / w:11.1f}x")


if __name__ == "__main__":
    main()
