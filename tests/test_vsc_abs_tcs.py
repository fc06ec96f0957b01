"""Production ABS and TCS of the stock car and of ``none`` (vsc/abs_tcs.py)."""

import numpy as np
import pytest

from experiments.sim.loop import simulate
from experiments.sim.spec import RunSpec
from vsc.abs_tcs import AbsTcs, abs_kernel, tcs_kernel
from vsc.params import AbsTcsParams, ParameterError, load

P = load(AbsTcsParams)


def _abs(slip, demand=2000.0, t_meas=1500.0, v=20.0, at=None):
    at = at or AbsTcs(P)
    out = np.zeros(4)
    abs_kernel(at.p, at.x_abs, np.full(4, demand), np.full(4, slip), np.full(4, t_meas),
               np.full(4, v), out)
    return at, out


def test_abs_three_phases_with_hysteresis():
    at, out = _abs(-0.05)  # below the threshold: the demand passes
    assert np.all(out == 2000.0) and not at.abs_active.any()
    at, out = _abs(-(P.abs_slip_on + 0.01), at=at)  # incipient lock: from the measured torque, down
    assert at.abs_active.all()
    assert out[0] == pytest.approx(1500.0 - P.abs_rate_dec * 1e-3)
    c = out[0]
    at, out = _abs(-0.5 * (P.abs_slip_on + P.abs_slip_off), at=at)  # inside the band: hold
    assert out[0] == c
    at, out = _abs(-0.5 * P.abs_slip_off, at=at)  # recovered: re-apply, slower than the dump
    assert out[0] == pytest.approx(c + P.abs_rate_inc * 1e-3)
    assert P.abs_rate_inc < P.abs_rate_dec
    at, out = _abs(-0.01, demand=100.0, at=at)  # the driver asks less than the ceiling: ABS ends
    assert np.all(out == 100.0) and not at.abs_active.any()
    at, out = _abs(-0.5, v=0.5 * P.v_min)  # below v_min the slip is not measured
    assert np.all(out == 2000.0)


def test_abs_rear_axle_is_select_low():
    at = AbsTcs(P)
    out = np.zeros(4)
    slip = np.array([0.0, 0.0, -0.01, -(P.abs_slip_on + 0.05)])  # rr (low mu) near lock
    abs_kernel(at.p, at.x_abs, np.full(4, 1000.0), slip, np.array([1000.0, 1000.0, 1000.0, 400.0]),
               np.full(4, 20.0), out)
    assert out[3] < 400.0 and out[2] == out[3] and out[0] == out[1] == 1000.0
    # a VSC brake on one rear wheel alone is not cut by select-low
    at = AbsTcs(P)
    abs_kernel(at.p, at.x_abs, np.array([0.0, 0.0, 800.0, 0.0]),
               np.array([0.0, 0.0, -0.05, -(P.abs_slip_on + 0.05)]), np.full(4, 0.0),
               np.full(4, 20.0), out)
    assert out[2] == 800.0 and out[3] == 0.0


def test_tcs_cuts_and_restores_the_axle_with_the_spinning_wheel():
    """The ceiling starts from the torque the half-shafts carry, falls at tcs_rate_cut while
    the slip exceeds s_on, rises at tcs_rate_rec below s_off, all in N m at the wheels; the
    excess over the ceiling is braked while the wheel spins."""
    at = AbsTcs(P)
    gain, brake = np.ones(2), np.zeros(2)
    spin = np.array([P.tcs_slip_on + 0.05, 0.0, 0.0, 0.0])
    demand, measured = np.array([3000.0, 0.0]), np.array([1500.0, 0.0])
    for _ in range(20):
        tcs_kernel(at.p, at.x_tcs, spin, np.full(4, 10.0), demand, measured, gain, brake)
    c = 1500.0 - 20 * 1e-3 * P.tcs_rate_cut
    assert at.x_tcs[0] == pytest.approx(c)
    assert gain[0] == pytest.approx(c / 3000.0)
    assert brake[0] == pytest.approx(0.5 * (1500.0 - c))
    assert at.x_tcs[1] == np.inf and gain[1] == 1.0 and brake[1] == 0.0
    tcs_kernel(at.p, at.x_tcs, np.zeros(4), np.full(4, 10.0), demand, measured, gain, brake)
    assert at.x_tcs[0] == pytest.approx(c + 1e-3 * P.tcs_rate_rec)
    assert brake[0] == 0.0


def test_tcs_cut_is_a_wheel_torque_in_every_gear():
    """Issue 11 (integration): the TCS acts in the wheel's frame. The same spin in 1st and in
    3rd asks the same wheel torque of the engine (the engine request times the gear's torque
    ratio); the former gain on the engine request gave 2.4x the wheel torque in 1st."""
    from plant.engine import drive_torque_ratio, load_engine, pack_engine
    from vsc.inputs import I_ERAT, I_S, I_TENGMAX, I_THS, I_V, N_IN
    from vsc.pedals import BrakePedal, driver_kernel

    pk = pack_engine(load_engine())
    wheel = {}
    for gear in (1, 3):
        at = AbsTcs(P)
        inp = np.zeros(N_IN)
        inp[I_V:I_V + 4] = 10.0
        inp[I_S:I_S + 2] = P.tcs_slip_on + 0.1
        inp[I_TENGMAX] = 300.0
        inp[I_ERAT] = drive_torque_ratio(float(gear), pk)
        inp[I_THS:I_THS + 2] = 400.0  # the half-shafts carry 800 N m
        fric, out3 = np.zeros(4), np.zeros(3)
        bp = BrakePedal(f_max=10000.0, linear=0.5, r_w=0.35).packed()
        for _ in range(10):
            driver_kernel(1.0, 0.0, 1.0, False, bp, at.p, at.x_abs, at.x_tcs, inp, fric, out3)
        wheel[gear] = out3[2] * inp[I_ERAT]
    assert wheel[1] == pytest.approx(800.0 - 10e-3 * P.tcs_rate_cut)
    assert wheel[3] == pytest.approx(wheel[1])


def test_hysteresis_is_checked():
    t = {f: getattr(P, f) for f in P.__dataclass_fields__}
    t["abs_slip_off"] = P.abs_slip_on
    with pytest.raises(ParameterError, match="hysteresis"):
        load(AbsTcsParams, table={"abs_tcs": t})


def _maneuver(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("powertrain", ["hybrid", "conventional"])
def test_full_braking_in_a_turn_keeps_the_slip_below_0p2(tmp_path, powertrain):
    """Full pedal while steering 90 deg at 90 kph on dry asphalt: the former ideal cap
    (mu Fz r_w per wheel) locked the unloaded wheels; the ABS keeps every slip under 0.2."""
    m = _maneuver(tmp_path, """
surface = "dry"
speed_kph = 90.0
duration_s = 3.0
[steering]
kind = "table"
t = [0.0, 0.5, 0.8, 3.0]
deg = [0.0, 0.0, 90.0, 90.0]
[pedals]
t = [0.0, 0.5, 0.6, 3.0]
brake = [0.0, 0.0, 1.0, 1.0]
""")
    r = simulate(RunSpec(m, "none", powertrain=powertrain))
    ts = r.timeseries
    s = np.array([ts[f"s_{w}"] for w in ("fl", "fr", "rl", "rr")])
    assert np.abs(s).max() < 0.2
    assert ts["vx"][-1] < ts["vx"][0] - 12.0  # it does brake hard (0.5 g or more, while turning)


def test_tcs_stops_a_floored_launch_from_spinning_on_snow(tmp_path):
    m = _maneuver(tmp_path, """
surface = "snow"
speed_kph = 20.0
duration_s = 3.0
[steering]
kind = "table"
t = [0.0, 3.0]
deg = [0.0, 0.0]
[pedals]
t = [0.0, 0.5, 0.6, 3.0]
accelerator = [0.0, 0.0, 1.0, 1.0]
""")
    for pt in ("hybrid", "conventional"):
        ts = simulate(RunSpec(m, "none", powertrain=pt)).timeseries
        s = np.array([ts[f"s_{w}"] for w in ("fl", "fr", "rl", "rr")])
        # after the first spin-up of the pedal step (peak 0.3-0.5, a wheel gains slip faster
        # than an engine's torque falls), regulated near the threshold
        assert s.max() < 0.6, pt
        assert 0.1 < s[:, 1000:].max() < 0.25, pt
        # and it still accelerates: the AWD hybrid at ~0.12 g; the FWD conventional car, whose
        # front axle alone can give at most ~0.1 g on snow, at >= 0.04 g (measured 0.05 g)
        assert ts["vx"][-1] > ts["vx"][0] + (1.5 if pt == "hybrid" else 1.0), pt
        # the gear column shows the kickdown (2nd while coasting, 1st once floored); 0 = no box
        g = ts["gear"]
        if pt == "conventional":
            assert g[400] == 2.0 and g[700] == 1.0
        else:
            assert not g.any()


def test_without_abs_and_tcs_the_same_car_locks_and_spins(tmp_path, monkeypatch):
    """The test above is not vacuous: with [abs_tcs] off the wheels lock and spin."""
    import dataclasses

    from vsc import params as vp

    real = vp.load_all

    def off(path=None):
        b = real(path)
        b["abs_tcs"] = dataclasses.replace(b["abs_tcs"], abs_on=False, tcs_on=False)
        return b

    monkeypatch.setattr(vp, "load_all", off)
    m = _maneuver(tmp_path, """
surface = "snow"
speed_kph = 20.0
duration_s = 2.0
[steering]
kind = "table"
t = [0.0, 2.0]
deg = [0.0, 0.0]
[pedals]
t = [0.0, 0.5, 0.6, 2.0]
accelerator = [0.0, 0.0, 1.0, 1.0]
""")
    ts = simulate(RunSpec(m, "none")).timeseries
    assert max(ts[f"s_{w}"].max() for w in ("fl", "fr", "rl", "rr")) > 0.5
