"""Wheel kinematics (Eq 32-40, ISO axes), transient slip (Eq 36), spin (Eq 29), standstill."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import wheel as wh
from plant.params import load_vehicle
from plant.state import MI, N_CMD
from plant.vehicle import Vehicle, command_array

P = load_vehicle()
A, B, T = P.chassis.a, P.chassis.b, P.chassis.track


def _kin(vx, vy, r, delta):
    vp = np.zeros(4)
    vl = np.zeros(4)
    wh.kinematics(vx, vy, r, delta, A, B, T, vp, vl)
    return vp, vl


def test_kinematics_is_the_contact_point_velocity_in_iso_axes() -> None:
    vx, vy, r, d = 20.0, 0.7, 0.4, 0.05
    vp, vl = _kin(vx, vy, r, d)
    pos = [(A, T / 2), (A, -T / 2), (-B, T / 2), (-B, -T / 2)]
    for i, (xi, yi) in enumerate(pos):
        v = np.array([vx - r * yi, vy + r * xi])  # v + omega x rho, omega = r e_z
        di = d if i < 2 else 0.0
        e_x = np.array([math.cos(di), math.sin(di)])
        e_y = np.array([-math.sin(di), math.cos(di)])
        assert vp[i] == pytest.approx(v @ e_x)  # Eq 37-40
        assert vl[i] == pytest.approx(v @ e_y)
        # Eq 32-35: alpha = delta - atan(v_y/v_x) at the wheel
        assert wh.alpha_kinematic(vp[i], vl[i], 0.5) == pytest.approx(di - math.atan(v[1] / v[0]))
    # turning left (r > 0) the left wheels roll slower than the right ones (ISO axes)
    assert vp[0] < vp[1] and vp[2] < vp[3]


def test_slip_relaxation_is_eq36_above_v_relax() -> None:
    w = P.wheel
    r_w, sig, vlow, vrel = w.r_w, w.sigma_x, w.v_low, w.v_relax
    for v, om in ((20.0, 20.0 * 1.05 / r_w), (20.0, 20.0 * 0.9 / r_w), (5.0, 5.5 / r_w)):
        s_ss = (r_w * om - v) / v
        assert wh.slip_rate(s_ss, om, v, r_w, sig, vlow, vrel) == pytest.approx(0.0, abs=1e-12)
        # exactly Eq 36: sigma ds/dt = (r_w omega - V) - V s
        for s in (-0.3, 0.0, 0.2):
            assert wh.slip_rate(s, om, v, r_w, sig, vlow, vrel) == pytest.approx(
                ((r_w * om - v) - v * s) / sig)
    # at standstill: finite, decays to rest within sigma/v_relax
    assert math.isfinite(wh.slip_rate(0.3, 0.0, 0.0, r_w, sig, vlow, vrel))
    assert wh.slip_rate(0.3, 0.0, 0.0, r_w, sig, vlow, vrel) == pytest.approx(-0.3 * vrel / sig)
    assert wh.alpha_rate(0.0, 0.0, 0.0, w.sigma_y, vlow, vrel) == 0.0
    assert math.isfinite(wh.slip_kinematic(1.0, 0.0, r_w, vlow))


def test_spin_rate_signs_eq29() -> None:
    r_w, i_w, omb = P.wheel.r_w, P.wheel.I_w, P.wheel.omega_brake
    assert wh.spin_rate(50.0, 500.0, 0.0, 0.0, 0.0, r_w, i_w, omb) > 0  # drive torque
    assert wh.spin_rate(50.0, 0.0, 500.0, 0.0, 0.0, r_w, i_w, omb) < 0  # brake opposes spin
    assert wh.spin_rate(-50.0, 0.0, 500.0, 0.0, 0.0, r_w, i_w, omb) > 0
    assert wh.spin_rate(50.0, 0.0, 0.0, 1000.0, 0.0, r_w, i_w, omb) < 0  # traction force
    assert wh.spin_rate(0.0, 0.0, 900.0, 0.0, 0.0, r_w, i_w, omb) == 0.0  # held wheel
    assert abs(wh.friction_sign(1e-3, omb)) < 1.0


def test_driving_torque_gives_positive_slip() -> None:
    v = Vehicle(powertrain="ideal")
    v.reset(speed=15.0)
    out = v.run(np.tile(command_array(T_drive=[0.0, 0.0, 600.0, 600.0]), (300, 1)))[-1]
    assert out[MI["s_rl"]] > 0 and out[MI["s_rr"]] > 0
    assert out[MI["Fx_rl"]] > 0 and out[MI["ax"]] > 0
    out = v.run(np.tile(command_array(T_ehb=[0.0, 0.0, 600.0, 600.0]), (300, 1)))[-1]
    assert out[MI["s_rl"]] < 0 and out[MI["Fx_rl"]] < 0


@pytest.mark.parametrize("powertrain", ["ideal", "hybrid", "conventional"])
def test_standstill_start_and_stop_are_finite(powertrain: str) -> None:
    v = Vehicle(powertrain=powertrain)
    v.reset(speed=0.0)
    rest = v.run(np.zeros((200, N_CMD)))
    assert np.all(np.isfinite(rest))
    assert np.max(np.abs(rest[:, MI["vx"]])) < 1e-9  # stays at rest
    # steering at rest does not push the car sideways
    rest = v.run(np.tile(command_array(delta_sw=3.0), (300, 1)))
    assert np.max(np.abs(rest[:, MI["vy"]])) < 1e-9
    # launch from rest
    drive = {"ideal": command_array(T_drive=[300.0] * 4), "hybrid": command_array(T_em_r=200.0),
             "conventional": command_array(T_eng=150.0)}[powertrain]
    go = v.run(np.tile(drive, (1500, 1)))
    assert np.all(np.isfinite(go)) and go[-1, MI["vx"]] > 1.0
    # brake to a stop and hold: no NaN, no reversing, wheels still
    stop = v.run(np.tile(command_array(T_ehb=[2500.0, 2500.0, 1200.0, 1200.0]), (3000, 1)))
    assert np.all(np.isfinite(stop))
    assert stop[-1, MI["vx"]] == pytest.approx(0.0, abs=1e-3)
    assert stop[:, MI["vx"]].min() > -0.05  # at most a small rock-back (tire spring, Eq 36)
    assert np.max(np.abs(stop[-500:, MI["omega_fl"]:MI["omega_fl"] + 4])) < 1e-2
