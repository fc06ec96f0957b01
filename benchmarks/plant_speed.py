"""Speed of one 1 ms plant step (all sub-steps) called from Python.

    .venv/bin/python benchmarks/plant_speed.py [--batches N] [--powertrain hybrid] [--scheme etd]

Target: <= 6 us per step (issue 14; SPEC issue 4 had 20 us). The operating point is a
VSC-like one: 25 m/s, steering, both motors driving, two calipers pressurised. By default both
schemes are measured in the same run, their batches interleaved: "etd" (the default, one 1 ms
step) and "rk4" with two 0.5 ms sub-steps (the scheme before issue 14), for comparison.

The machine is shared, so times are the CPU time of this thread (``time.thread_time_ns``,
blind to preemption) per step over batches of 200 steps: the median batch and the best batch.
Three figures per row: ``Vehicle.step_array`` from Python (what the target is about),
``plant_step`` inside one njit loop (what a compiled closed loop pays), ``Vehicle.step`` (the
convenience API: builds the command vector and a Measurements object).
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import time

import numpy as np
from numba import njit

from plant.vehicle import Vehicle, command_array, plant_step

TARGET_US = 6.0
BATCH = 200


@njit(cache=True)
def _loop(P: np.ndarray, S: np.ndarray, cmd: np.ndarray, y: np.ndarray, n: int) -> None:
    for k in range(n):
        plant_step(k * 1e-3, P, S, cmd, y)


def _vehicle(powertrain: str, scheme: str, substeps: int) -> tuple[Vehicle, np.ndarray]:
    v = Vehicle(powertrain=powertrain, substeps=substeps, scheme=scheme)
    v.reset(speed=25.0)
    cmd = command_array(delta_sw=0.5, T_em_f=50.0, T_em_r=60.0, T_ehb=[300.0, 0.0, 200.0, 0.0],
                        T_eng=100.0, T_drive=[0.0, 0.0, 200.0, 200.0])
    for _ in range(1000):  # compile (or load the cache) and settle
        v.step_array(cmd)
    return v, cmd


def _batch(v: Vehicle, cmd: np.ndarray, kind: str) -> float:
    """CPU time per step [us] of one batch."""
    tt = time.thread_time_ns
    if kind == "step_array":
        t0 = tt()
        for _ in range(BATCH):
            v.step_array(cmd)
    elif kind == "njit":
        P, S = v.kernel_arrays()
        y = np.zeros_like(v._out)
        t0 = tt()
        _loop(P, S, cmd, y, BATCH)
    else:
        t0 = tt()
        for _ in range(BATCH):
            v.step(cmd)
    return (tt() - t0) / BATCH / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=60)
    ap.add_argument("--powertrain", default="all")
    ap.add_argument("--scheme", default="all", choices=("all", "etd", "etd3", "rk4"))
    a = ap.parse_args()
    pts = ("hybrid", "conventional", "ideal") if a.powertrain == "all" else (a.powertrain,)
    schemes = (("etd3", 1), ("etd", 1), ("rk4", 2)) if a.scheme == "all" else (
        (a.scheme, 2 if a.scheme == "rk4" else 1),)
    kinds = ("step_array", "njit", "step")
    print(f"one 1 ms plant step: CPU time per step, {a.batches} batches of {BATCH} "
          f"(median / best batch); target {TARGET_US:.0f} us for step_array")
    print(f"{'scheme':<9}{'powertrain':<14}{'step_array':>16}{'plant_step in njit':>22}"
          f"{'step()':>16}{'target':>9}")
    for pt in pts:
        vs = {s: _vehicle(pt, s, n) for s, n in schemes}
        res: dict[tuple[str, str], list[float]] = {}
        for _ in range(a.batches):  # interleaved: both schemes see the same machine
            for s, _n in schemes:
                for kind in kinds:
                    res.setdefault((s, kind), []).append(_batch(*vs[s], kind))
        for s, n in schemes:
            cells = []
            for kind in kinds:
                t = np.array(res[(s, kind)])
                cells.append(f"{np.median(t):6.2f} / {t.min():5.2f}")
            med = float(np.median(res[(s, "step_array")]))
            ok = "ok" if med <= TARGET_US else "over"
            print(f"{s + f' x{n}':<9}{pt:<14}{cells[0]:>16}{cells[1]:>22}{cells[2]:>16}"
                  f"{TARGET_US:>6.0f} us {ok}")


if __name__ == "__main__":
    main()
