"""Per-call cost of the vsc building blocks (Python wrapper calls; njit kernels underneath).

The last block compares, for the blocks that became compiled kernels in issue 14 (speed and
path driver, friction estimator, Fuzzy1/Fuzzy2), the former pure-Python class (the references
kept in tests/), the new class and a bare kernel call from Python. There is no target for
these figures: the loop's budget is the whole step (benchmarks/loop_speed.py); inside the
compiled driver a kernel call costs no dispatch at all.

Run: .venv/bin/python benchmarks/bench_vsc_blocks.py
"""

from __future__ import annotations

import sys

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import time
from pathlib import Path

import numpy as np

from vsc.distributor import TorqueDistributor
from vsc.fuzzy import Fuzzy1, Fuzzy2
from vsc.observer import ForceObserver
from vsc.params import load_all
from vsc.reference import ReferenceGenerator
from vsc.sliding_mode import SpeedSMC, YawSMC
from vsc.slip_control import SlipController
from vsc.stock import TorqueIntervention, brake_wheel_selection


def bench(name: str, fn, n: int = 20000, repeat: int = 3) -> float:
    """Least of ``repeat`` timings of ``n`` calls (the machine is shared: the least is the
    least disturbed) [us per call]."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    print(f"{name:28s} {best:7.2f} us/call")
    return best


def _references():  # type: ignore[no-untyped-def]
    """The pure-Python classes before the kernels (kept in tests/ as the bit-identity
    references), or None when tests/ is not importable (pytest missing)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    try:
        import test_driver
        import test_vsc_fuzzy
        import test_vsc_observer
    except ImportError:
        return None
    return test_driver, test_vsc_observer, test_vsc_fuzzy


def _compiled_loops():  # type: ignore[no-untyped-def]
    """One njit loop per kernel: the cost of a call inside compiled code (the compiled driver)."""
    from numba import njit

    from plant.driver import path_driver_kernel, speed_driver_kernel
    from vsc.fuzzy import fuzzy1_kernel, fuzzy2_kernel
    from vsc.observer import mu_estimator_kernel

    @njit(cache=False)
    def speed(p, x, n):  # type: ignore[no-untyped-def]
        a = 0.0
        for k in range(n):
            a += speed_driver_kernel(p, x, 20.0, 19.5 + 1e-6 * k, 1e-3)[0]
        return a

    @njit(cache=False)
    def path(p, x, pa, fifo, n):  # type: ignore[no-untyped-def]
        a = 0.0
        for k in range(n):
            a += path_driver_kernel(p, x, pa, fifo, 10.0 + 1e-6 * k, 0.3, 0.01, 20.0, 0.1, 1e-3)
        return a

    @njit(cache=False)
    def mu(p, x, g, t, fx, s, al, fz, v, out, n):  # type: ignore[no-untyped-def]
        for _k in range(n):
            mu_estimator_kernel(p, x, g, t, fx, s, al, fz, v, 0.02, out)
        return out[0]

    @njit(cache=False)
    def fz1(p, z, n):  # type: ignore[no-untyped-def]
        a = 0.0
        for k in range(n):
            a += fuzzy1_kernel(p, z, 0.01 + 1e-9 * k, 0.1)
        return a

    @njit(cache=False)
    def fz2(p, z, n):  # type: ignore[no-untyped-def]
        a = 0.0
        for k in range(n):
            a += fuzzy2_kernel(p, z, 0.01 + 1e-9 * k, -0.02, 1.0)
        return a

    return speed, path, mu, fz1, fz2


def _per_call(fn, args: tuple, n: int) -> float:  # type: ignore[no-untyped-def]
    fn(*args, 10)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        fn(*args, n)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def bench_kernels(p: dict) -> None:
    """Old pure-Python class vs new class vs bare kernel, per call from Python."""
    from plant.driver import PathDriver, SpeedDriver, path_driver_kernel, speed_driver_kernel
    from vsc.fuzzy import fuzzy1_kernel, fuzzy2_kernel
    from vsc.observer import FrictionEstimator, mu_estimator_kernel

    refs = _references()
    px = np.linspace(0.0, 400.0, 401)
    py = 2.0 * np.sin(px / 40.0)
    sd, pd = SpeedDriver(), PathDriver(px, py, delay=0.1)
    est = FrictionEstimator(p["mu_estimator"])
    f1, f2 = Fuzzy1(p["fuzzy"]), Fuzzy2(p["fuzzy"])
    fx = np.array([3000.0, -2500.0, 800.0, 1200.0])
    s = np.array([0.2, -0.15, 0.02, 0.05])
    al = np.array([0.02, -0.01, 0.03, 0.0])
    fz = np.full(4, 4500.0)
    v = np.full(4, 20.0)
    out = np.empty(4)
    print("\nblocks that became kernels (issue 14): old class / new class / bare kernel [us/call]")
    pose = (10.0, 0.3, 0.01, 20.0, 0.1)
    new = [bench("SpeedDriver.update", lambda: sd.update(20.0, 19.5)),
           bench("PathDriver.update", lambda: pd.update(*pose)),
           bench("FrictionEstimator.update", lambda: est.update(fx, s, al, fz, v, 0.02), 5000),
           bench("Fuzzy1.step (kernel)", lambda: f1.step(0.01, 0.1)),
           bench("Fuzzy2.step (kernel)", lambda: f2.step(0.01, -0.02))]
    bare = [bench("speed_driver_kernel", lambda: speed_driver_kernel(sd.p, sd.x, 20.0, 19.5,
                                                                      1e-3)),
            bench("path_driver_kernel", lambda: path_driver_kernel(pd.p, pd.x, pd.path, pd.fifo,
                                                                   *pose, 1e-3)),
            bench("mu_estimator_kernel", lambda: mu_estimator_kernel(
                est.p, est.x, est.mu_grid, est.tire_table, fx, s, al, fz, v, 0.02, out), 5000),
            bench("fuzzy1_kernel", lambda: fuzzy1_kernel(f1.p, f1.z, 0.01, 0.1)),
            bench("fuzzy2_kernel", lambda: fuzzy2_kernel(f2.p, f2.z, 0.01, -0.02, 1.0))]
    speed, path, mu, fz1, fz2 = _compiled_loops()
    inside = [_per_call(speed, (sd.p, sd.x), 200000),
              _per_call(path, (pd.p, pd.x, pd.path, pd.fifo), 20000),
              _per_call(mu, (est.p, est.x, est.mu_grid, est.tire_table, fx, s, al, fz, v, out),
                        2000),
              _per_call(fz1, (f1.p, f1.z), 200000),
              _per_call(fz2, (f2.p, f2.z), 200000)]
    if refs is None:
        print("(old classes: tests/ not importable, skipped)")
        return
    td, to, tf = refs
    osd, opd = td.RefSpeedDriver(), td.RefPathDriver(px, py, delay=0.1)
    oest = to.RefFrictionEstimator(p["mu_estimator"], to.ref_tire_force_fn())
    of1, of2 = tf.RefFuzzy1(p["fuzzy"]), tf.RefFuzzy2(p["fuzzy"])
    old = [bench("old SpeedDriver.update", lambda: osd.update(20.0, 19.5)),
           bench("old PathDriver.update", lambda: opd.update(*pose), 300),
           bench("old FrictionEstimator.update",
                 lambda: oest.update(fx, s, al, fz, v, 0.02), 1000),
           bench("old Fuzzy1.step", lambda: of1.step(0.01, 0.1)),
           bench("old Fuzzy2.step", lambda: of2.step(0.01, -0.02))]
    names = ("SpeedDriver", "PathDriver", "FrictionEstimator", "Fuzzy1", "Fuzzy2")
    print("\nus per call: the old pure-Python class, the new class, the bare kernel from Python, the"
          "\nkernel inside compiled code (the compiled driver). No target: the loop's budget is the"
          "\nwhole step (benchmarks/loop_speed.py).")
    print(f"{'block':20s} {'old':>9s} {'class':>8s} {'kernel':>8s} {'compiled':>9s}  old/class")
    for nm, o, c, k, i in zip(names, old, new, bare, inside, strict=True):
        print(f"{nm:20s} {o:9.2f} {c:8.2f} {k:8.2f} {i:9.3f}  {o / c:8.1f}x")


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
    bench_kernels(p)


if __name__ == "__main__":
    main()
