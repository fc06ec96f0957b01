"""Per-call cost of the vsc building blocks (Python wrapper calls; njit kernels underneath).

Run: /work/venv/bin/python benchmarks/bench_vsc_blocks.py
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import time

import numpy as np

from vsc.distributor import TorqueDistributor
from vsc.fuzzy import Fuzzy1, Fuzzy2
from vsc.observer import ForceObserver
from vsc.params import load_all
from vsc.reference import ReferenceGenerator
from vsc.sliding_mode import SpeedSMC, YawSMC
from vsc.slip_control import SlipController
from vsc.stock import TorqueIntervention, brake_wheel_selection


def bench(name: str, fn, n: int = 20000) -> None:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    print(f"{name:28s} {(time.perf_counter() - t0) / n * 1e6:7.2f} us/call")


def main() -> None:
    p = load_all()
    veh = p["nominal"]
    ref = ReferenceGenerator(p["reference"], p["desired_speed"], veh, v0=25.0)
    spd, yaw = SpeedSMC(p["speed_smc"], veh), YawSMC(p["yaw_smc"], veh)
    slip = SlipController(p["slip_smc"], veh)
    obs = ForceObserver(p["observer"], veh)
    dist = TorqueDistributor(p["distributor"])
    f1, f2 = Fuzzy1(p["fuzzy"]), Fuzzy2(p["fuzzy"])
    ti = TorqueIntervention(p["stock"])
    v = np.full(4, 25.0)
    om = v / veh.r_w
    z = np.zeros(4)
    out = np.empty(4)
    td = np.array([300.0, -100.0, 200.0, 250.0])
    tb = np.zeros(4)
    bench("ReferenceGenerator.step", lambda: ref.step(0.01, 25.0, 1.0, -0.01, 0.2, 0.0))
    bench("SpeedSMC.step", lambda: spd.step(24.0, 25.0))
    bench("YawSMC.step", lambda: yaw.step(0.1, 0.2))
    bench("SlipController.step (4)", lambda: slip.step(z, om, v, z, out))
    bench("ForceObserver.step (4)", lambda: obs.step(om, z, z, out))
    bench("TorqueDistributor.step", lambda: dist.step(td, -300, 300, -300, 300, 500, 500))
    bench("Fuzzy1.step", lambda: f1.step(0.01, 0.1))
    bench("Fuzzy2.step", lambda: f2.step(0.01, -0.02))
    bench("TorqueIntervention.step", lambda: ti.step(200.0, 0.01, 0.1))
    bench("brake_wheel_selection", lambda: brake_wheel_selection(-500.0, 1.0, 1.57, 0.35, tb))


if __name__ == "__main__":
    main()
