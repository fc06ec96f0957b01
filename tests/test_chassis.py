"""Chassis (Eq 41-56): ISO signs, load transfer, drag, roll, roll-over threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import chassis as ch
from plant.params import ParameterError, data_path, load_vehicle, pack
from plant.state import MI
from plant.vehicle import Vehicle, command_array

P = load_vehicle()
PC = pack(P.chassis)


@pytest.fixture(scope="module")
def ideal() -> Vehicle:
    return Vehicle(powertrain="ideal")


def _run(v: Vehicle, n: int, **cmd) -> np.ndarray:
    c = command_array(**cmd)
    return v.run(np.tile(c, (n, 1)))


def test_left_steer_gives_positive_yaw_rate_and_ay(ideal: Vehicle) -> None:
    ideal.reset(speed=20.0)
    out = _run(ideal, 1500, delta_sw=math.radians(20))
    last = out[-1]
    assert last[MI["r"]] > 0.05
    assert last[MI["ay"]] > 0.5
    assert last[MI["delta"]] == pytest.approx(math.radians(20) / 18)
    # the body rolls to the outside of a left turn: right side down, phi > 0 in ISO
    assert last[MI["phi"]] > 0
    # ... and the right (outer) wheels carry more load
    assert last[MI["Fz_fr"]] > last[MI["Fz_fl"]]
    assert last[MI["Fz_rr"]] > last[MI["Fz_rl"]]
    # heading grows, the path bends to +y
    assert last[MI["psi"]] > 0 and last[MI["y"]] > 0
    # right steer mirrors it exactly
    ideal.reset(speed=20.0)
    mirror = _run(ideal, 1500, delta_sw=-math.radians(20))[-1]
    for name in ("r", "ay", "phi", "vy", "y", "psi"):
        assert mirror[MI[name]] == pytest.approx(-last[MI[name]], rel=1e-9, abs=1e-12)
    assert mirror[MI["vx"]] == pytest.approx(last[MI["vx"]], rel=1e-12)


def test_left_braking_gives_positive_yaw_moment() -> None:
    a, b, t = P.chassis.a, P.chassis.b, P.chassis.track
    fx = np.array([-1000.0, 0.0, -1000.0, 0.0])
    fy = np.zeros(4)
    sfx, sfy, smz = ch.body_forces(fx, fy, 0.0, a, b, t)
    assert sfx == -2000.0 and sfy == 0.0
    assert smz == pytest.approx(1000.0 * t)  # 2 x 1000 N x t/2, positive (turning left)
    # traction on the right wheels turns left too
    _, _, smz_r = ch.body_forces(np.array([0.0, 500.0, 0.0, 500.0]), fy, 0.0, a, b, t)
    assert smz_r > 0
    # lateral force at the front turns left, at the rear turns right
    assert ch.body_forces(np.zeros(4), np.array([1.0, 1.0, 0, 0]), 0.0, a, b, t)[2] > 0
    assert ch.body_forces(np.zeros(4), np.array([0, 0, 1.0, 1.0]), 0.0, a, b, t)[2] < 0


def test_braking_left_wheels_in_the_simulation_yaws_left(ideal: Vehicle) -> None:
    ideal.reset(speed=20.0)
    out = _run(ideal, 500, T_ehb=[800.0, 0.0, 800.0, 0.0])
    assert out[-1][MI["r"]] > 0.01
    assert out[-1][MI["ax"]] < -0.5


def test_longitudinal_load_transfer_and_static_loads() -> None:
    fz = np.zeros(4)
    ch.normal_loads(PC, 0.0, 0.0, 0.0, 0.0, fz)
    m, g, a, b, l = P.chassis.mass, P.chassis.g, P.chassis.a, P.chassis.b, P.chassis.wheelbase
    assert fz.sum() == pytest.approx(m * g)
    assert fz[0] == pytest.approx(m * g * b / (2 * l)) and fz[0] == fz[1]
    assert fz[2] == pytest.approx(m * g * a / (2 * l)) and fz[2] == fz[3]
    ch.normal_loads(PC, 0.0, 0.0, -5.0, 0.0, fz)  # braking: load moves forward (Eq 53-56)
    assert fz[0] > fz[2] and fz.sum() == pytest.approx(m * g)
    d = m * 5.0 * P.chassis.h_cg / l
    assert fz[0] + fz[1] == pytest.approx(m * g * b / l + d)


def test_lateral_transfer_totals_rigid_body_moment() -> None:
    """h_s is chosen so Eq 53-56 with the roll moments give M ay h in steady state."""
    ay = 4.0
    phi = ay * ch.roll_gradient(P.chassis)  # linear steady roll
    fz = np.zeros(4)
    ch.normal_loads(PC, phi, 0.0, 0.0, ay, fz)
    t = P.chassis.track
    moment = (fz[1] - fz[0] + fz[3] - fz[2]) * t / 2
    ms_hs = (P.chassis.mass - P.chassis.unsprung_mass) * P.chassis.h_s
    expected = P.chassis.mass * ay * P.chassis.h_cg + ms_hs * P.chassis.g * phi
    assert moment == pytest.approx(expected, rel=2e-3)


def test_drag_matches_seed_kph_form() -> None:
    for v_kph in (30.0, 90.0, 150.0):
        v = v_kph / 3.6
        si = ch.aero_drag(PC, v)
        seed = 0.047 * P.chassis.Cd * P.chassis.Af * v_kph**2  # Eq 42
        assert si == pytest.approx(seed, rel=0.01)
    assert ch.aero_drag(PC, -10.0) == -ch.aero_drag(PC, 10.0)


def test_steady_roll_per_g_matches_roll_stiffness(ideal: Vehicle) -> None:
    ideal.reset(speed=20.0)
    out = _run(ideal, 3000, delta_sw=math.radians(25))
    phi, ay = out[-1][MI["phi"]], out[-1][MI["ay"]]
    grad = ch.roll_gradient(P.chassis)
    assert phi / ay == pytest.approx(grad, rel=0.03)
    # about 6 deg/g, the seed's ~6 deg at ~9.5 m/s^2 (Section 5.6)
    assert 5.0 < math.degrees(grad * P.chassis.g) < 7.0


def test_rollover_threshold_eq116() -> None:
    ay = ch.rollover_ay(P.chassis, math.radians(6.0))
    # seed Section 5.6: 12.2 m/s^2 with its parameters at 6 deg of roll
    assert ay == pytest.approx(12.2, abs=0.3)
    assert ch.rollover_ay(P.chassis, 0.0) == pytest.approx(
        P.chassis.g * P.chassis.track / (2 * P.chassis.h_cg))


def test_vehicle_file_errors_name_file_and_field(tmp_path) -> None:
    text = data_path("vehicle.toml").read_text()
    bad = tmp_path / "vehicle.toml"
    bad.write_text(text.replace("mass = 2200.0", "mass = -2200.0"))
    with pytest.raises(ParameterError, match=r"vehicle.toml \[chassis\]\.mass: must be > 0"):
        load_vehicle(bad)
    bad.write_text(text.replace("Izz = 3000.0", "# Izz gone"))
    with pytest.raises(ParameterError, match=r"vehicle.toml \[chassis\]\.Izz: missing field"):
        load_vehicle(bad)
    bad.write_text(text.replace("r_w = 0.35", 'r_w = "big"'))
    with pytest.raises(ParameterError, match=r"\[wheel\]\.r_w: expected a number"):
        load_vehicle(bad)
    bad.write_text(text + "\n[extra]\nx = 1\n")
    with pytest.raises(ParameterError, match="unknown table"):
        load_vehicle(bad)
    bad.write_text(text.replace("a = 1.25 ", "a = 3.0 "))
    with pytest.raises(ParameterError, match=r"\[chassis\]\.a"):
        load_vehicle(bad)
    # the message is one line
    try:
        load_vehicle(tmp_path / "missing.toml")
    except ParameterError as exc:
        assert "\n" not in str(exc) and "missing.toml" in str(exc)


def test_read_toml_memo_hands_out_copies_and_sees_an_edited_file(tmp_path):
    from plant.params import read_toml

    f = tmp_path / "x.toml"
    f.write_text("[a]\nb = [1, 2]\n")
    d = read_toml(f)
    d["a"]["b"].append(3)  # the caller's copy
    assert read_toml(f) == {"a": {"b": [1, 2]}}
    f.write_text("[a]\nb = [5]\n")
    assert read_toml(f) == {"a": {"b": [5]}}
    f.write_bytes(b"\xff\xfe = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        read_toml(f)
    with pytest.raises(ParameterError, match="folder"):
        read_toml(tmp_path)


def test_shaft_etd_matrices_memo_hands_out_copies():
    from plant.driveline import load_driveline, shaft_etd_matrices

    p = load_driveline("front")
    a = shaft_etd_matrices(p, 1.2, 1e-3)
    a[:] = 0.0
    b = shaft_etd_matrices(p, 1.2, 1e-3)
    assert np.abs(b).max() > 0
    assert not np.array_equal(b, shaft_etd_matrices(p, 1.2, 5e-4))
