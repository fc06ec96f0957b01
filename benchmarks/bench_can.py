"""Cost of the MIL bus per 1 ms step (issue 7): ``CanCodec.through_bus`` for the sensor and the
command direction, and the same frames carried over python-can's virtual bus.

    python benchmarks/bench_can.py [--steps 20000] [--repeat 5]

Times are per step from Python (the best of ``--repeat`` passes, median and p99 over the
steps of that pass); a step is one sensor and one command crossing, i.e. what the MIL loop
adds to every control step. Compare ratios, not absolute numbers, across machines.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.mil import CanCodec, VirtualBusLink  # noqa: E402

WHEELS = ("fl", "fr", "rl", "rr")


def _values(i: int) -> tuple[dict[str, float], dict[str, float]]:
    t = 1e-3 * i
    sen = {f"omega_{w}": 70.0 + 0.1 * math.sin(t + j) for j, w in enumerate(WHEELS)}
    sen |= {"ax": -1.0 * math.sin(t), "ay": 5.0 * math.sin(2 * t), "r": 0.3 * math.sin(2 * t),
            "p": 0.02 * math.sin(2 * t), "delta_sw": 1.5 * math.sin(2 * t), "accelerator": 0.2,
            "brake": 0.0}
    cmd = {"T_em_f": 100.0 * math.sin(t), "T_em_r": 150.0 * math.cos(t)}
    cmd |= {f"T_ehb_{w}": 300.0 * (1 + math.sin(t + j)) for j, w in enumerate(WHEELS)}
    return sen, cmd


def _stats(ns: np.ndarray) -> str:
    us = ns / 1e3
    return (f"median {np.median(us):6.1f} us  p99 {np.percentile(us, 99):6.1f} us  "
            f"max {us.max():7.1f} us")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    codec = CanCodec()
    data = [_values(i) for i in range(a.steps)]
    clock = time.perf_counter_ns

    def codec_pass() -> np.ndarray:
        out = np.empty(a.steps)
        for i, (sen, cmd) in enumerate(data):
            t0 = clock()
            codec.through_bus(sen, "sensors")
            codec.through_bus(cmd, "commands")
            out[i] = clock() - t0
        return out

    def bus_pass() -> np.ndarray:
        out = np.empty(a.steps)
        with (VirtualBusLink("plant", "bench") as plant,
              VirtualBusLink("controller", "bench") as ctl):
            for i, (sen, cmd) in enumerate(data):
                t0 = clock()
                plant.send(sen)
                ctl.receive(timeout=1.0)
                ctl.send(cmd)
                plant.receive(timeout=1.0)
                out[i] = clock() - t0
        return out

    for label, fn in (("through_bus (sensors + commands)", codec_pass),
                      ("virtual bus, one thread (send + receive both ways)", bus_pass)):
        best = min((fn() for _ in range(a.repeat)), key=np.median)
        print(f"{label:52s} {_stats(best)}")
    print(f"worst-case bus load at 1 Mbit/s: {100 * codec.bus_load(1e6):.1f} %; "
          f"at 500 kbit/s: {100 * codec.bus_load(5e5):.1f} %")


if __name__ == "__main__":
    main()
