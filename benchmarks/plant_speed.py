"""Speed of one 1 ms plant step (all sub-steps) called from Python.

    /work/venv/bin/python benchmarks/plant_speed.py [--steps N] [--powertrain hybrid]

Target: <= 20 us median for the hybrid plant (SPEC issue 4). The operating point is a
VSC-like one: 25 m/s, steering, both motors driving, two calipers pressurised.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import time

import numpy as np

from plant.vehicle import Vehicle, command_array


def measure(powertrain: str, steps: int, substeps: int) -> dict[str, float]:
    v = Vehicle(powertrain=powertrain, substeps=substeps)
    v.reset(speed=25.0)
    cmd = command_array(delta_sw=0.5, T_em_f=50.0, T_em_r=60.0, T_ehb=[300.0, 0.0, 200.0, 0.0],
                        T_eng=100.0, T_drive=[0.0, 0.0, 200.0, 200.0])
    for _ in range(1000):  # compile (or load the cache) and settle
        v.step_array(cmd)
    ts = np.empty(steps)
    pc = time.perf_counter_ns
    for k in range(steps):
        t0 = pc()
        v.step_array(cmd)
        ts[k] = pc() - t0
    t0 = pc()
    for _ in range(steps):
        v.step(cmd)
    t_step = (pc() - t0) / steps
    return {"median_us": float(np.median(ts)) / 1e3, "p99_us": float(np.percentile(ts, 99)) / 1e3,
            "step_us": t_step / 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--powertrain", default="all")
    ap.add_argument("--substeps", type=int, default=2)
    a = ap.parse_args()
    pts = ("hybrid", "conventional", "ideal") if a.powertrain == "all" else (a.powertrain,)
    print(f"one 1 ms plant step ({a.substeps} RK4 sub-steps), {a.steps} steps")
    print(f"{'powertrain':<14}{'step_array median':>18}{'p99':>10}{'step() mean':>14}")
    for pt in pts:
        r = measure(pt, a.steps, a.substeps)
        print(f"{pt:<14}{r['median_us']:>15.1f} us{r['p99_us']:>7.1f} us{r['step_us']:>11.1f} us")


if __name__ == "__main__":
    main()
