"""Speed of one 1 ms plant step (all sub-steps) called from Python.

    .venv/bin/python benchmarks/plant_speed.py [--steps N] [--powertrain hybrid] [--scheme etd]

Target: <= 6 us median per step (issue 14; SPEC issue 4 had 20 us). The operating point is a
VSC-like one: 25 m/s, steering, both motors driving, two calipers pressurised. By default both
schemes are measured in the same run: "etd" (the default, one 1 ms step) and "rk4" with two
0.5 ms sub-steps (the scheme before issue 14), for comparison.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from plant.vehicle import Vehicle, command_array

TARGET_US = 6.0


def measure(powertrain: str, steps: int, scheme: str, substeps: int) -> dict[str, float]:
    v = Vehicle(powertrain=powertrain, substeps=substeps, scheme=scheme)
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
    ap.add_argument("--scheme", default="both", choices=("both", "etd", "rk4"))
    a = ap.parse_args()
    pts = ("hybrid", "conventional", "ideal") if a.powertrain == "all" else (a.powertrain,)
    schemes = (("etd", 1), ("rk4", 2)) if a.scheme == "both" else (
        (a.scheme, 1 if a.scheme == "etd" else 2),)
    print(f"one 1 ms plant step, {a.steps} steps; target {TARGET_US:.0f} us (step_array median)")
    print(f"{'scheme':<12}{'powertrain':<14}{'step_array median':>18}{'p99':>10}"
          f"{'step() mean':>14}{'target':>10}")
    for sch, nsub in schemes:
        for pt in pts:
            r = measure(pt, a.steps, sch, nsub)
            ok = "ok" if r["median_us"] <= TARGET_US else "over"
            print(f"{sch + f' x{nsub}':<12}{pt:<14}{r['median_us']:>15.1f} us"
                  f"{r['p99_us']:>7.1f} us{r['step_us']:>11.1f} us{TARGET_US:>7.0f} us {ok}")


if __name__ == "__main__":
    main()
