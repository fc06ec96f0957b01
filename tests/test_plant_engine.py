"""Stock 3.6 L V6 of the conventional car (seed Section 2.4, Eq 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.engine import (
    RPM,
    engine_axle_torque,
    engine_efficiency,
    engine_fuel_power,
    engine_ratio,
    engine_speed,
    engine_speed_in_gear,
    engine_torque_limits,
    engine_torque_rate,
    gear_ratio,
    load_engine,
    schedule_gear,
    shift,
)
from plant.params import ParameterError, data_path, pack

MPH = 0.44704


@pytest.fixture(scope="module")
def eg():
    return load_engine()


@pytest.fixture(scope="module")
def pk(eg):
    return pack(eg)


def test_rating_of_the_2008_vue_v6(pk):
    """257 hp at 6500 rpm, 248 lb-ft at 2100 rpm (public rating)."""
    t_peak = engine_torque_limits(2100 * RPM, pk)[1]
    assert t_peak == pytest.approx(248 * 1.35582, rel=0.01)
    p_peak = engine_torque_limits(6500 * RPM, pk)[1] * 6500 * RPM
    assert p_peak == pytest.approx(257 * 745.7, rel=0.01)
    assert engine_torque_limits(7000 * RPM, pk)[1] == 0.0  # rev limit
    assert engine_torque_limits(2000 * RPM, pk)[0] < 0.0  # closed-throttle drag


def test_efficiency_map(pk):
    best = max(engine_efficiency(r * RPM, t, pk) for r in range(1000, 6500, 250)
               for t in range(20, 341, 20))
    assert 0.32 < best < 0.36  # 240-260 g/kWh
    # 90 kph cruise: ~24 kW at the wheels; the seed's "around 27 % on average"
    w_cage = 25.0 / 0.35
    T = 80.0
    for _ in range(50):  # engine torque for 24 kW at the schedule's speed (6th)
        we = engine_speed_in_gear(T, w_cage, 6, pk)
        T = 24e3 / 0.88 / we
    eta = engine_efficiency(we, T, pk)
    assert 0.22 < eta < 0.31


def test_fuel_power_eq8(pk):
    w, T = 300.0, 150.0
    assert engine_fuel_power(w, T, pk) == pytest.approx(w * T / engine_efficiency(w, T, pk))
    assert engine_fuel_power(w, 0.0, pk) == 0.0  # overrun fuel cut
    assert engine_fuel_power(w, -30.0, pk) == 0.0
    # light load still burns the friction fuel (Willans): fuel(1 Nm) ~ fuel(20 Nm)
    assert engine_fuel_power(w, 1.0, pk) > 0.5 * engine_fuel_power(w, 20.0, pk)


def test_six_speed_ratios_and_converter(eg, pk):
    """GM 6T70: 4.48 ... 0.74 with a 2.77 final drive; converter slips below its slip speed."""
    assert [gear_ratio(g, pk) for g in range(1, 7)] == pytest.approx(
        [r * 2.77 for r in (4.48, 2.87, 1.84, 1.41, 1.00, 0.74)])
    # standstill in 1st: engine at the converter's slip speed, torque x ratio, no multiplication
    we = engine_speed_in_gear(300.0, 0.0, 1, pk)
    assert we == pytest.approx((eg.conv_lo_rpm + 300 / eg.t_conv_ref
                                * (eg.conv_stall_rpm - eg.conv_lo_rpm)) * RPM)
    assert engine_axle_torque(300.0, 0.0, 1, pk) == pytest.approx(eg.eta_trans * 300 * 4.48 * 2.77)
    r, slip = engine_ratio(we, 0.0, 1, pk)
    assert slip == 0.0
    assert engine_axle_torque(-40.0, 0.0, 1, pk) == 0.0  # no engine braking through a slipping converter
    # cruising: locked, power conserved up to eta_trans
    wc = 70.0
    for g in (4, 5, 6):
        we = engine_speed_in_gear(100.0, wc, g, pk)
        assert we == pytest.approx(gear_ratio(g, pk) * wc)
        assert engine_ratio(we, wc, g, pk)[1] == 1.0
        assert engine_axle_torque(100.0, wc, g, pk) * wc == pytest.approx(eg.eta_trans * 100.0 * we)


def test_shift_schedule_and_kickdown(eg, pk):
    """Issue 11 item 6: a stepped automatic, not an ideal CVT. At 90 kph a light pedal holds
    6th (about 1400 rpm), full pedal kicks down straight to 3rd (about 3480 rpm), and an
    upshift never lands below the downshift line (no hunting)."""
    wc = 25.0 / 0.35  # 90 kph
    t_full6 = engine_torque_limits(gear_ratio(6, pk) * wc, pk)[1]
    assert schedule_gear(0.3, wc, pk) == 6
    assert shift(6, 10.0, 0.3 * t_full6, 0.3 * t_full6, wc, pk) == 6
    assert gear_ratio(6, pk) * wc / RPM == pytest.approx(1400, abs=15)
    g = shift(6, 10.0, 1e4, 0.3 * t_full6, wc, pk)  # kickdown
    assert g == 3 and gear_ratio(3, pk) * wc / RPM == pytest.approx(3480, abs=20)
    assert shift(6, 0.1, 1e4, 0.3 * t_full6, wc, pk) == 6  # within the dwell: no shift
    # part pedal in 5th at 90 kph (1890 rpm): the economy map upshifts to 6th
    t_full5 = engine_torque_limits(gear_ratio(5, pk) * wc, pk)[1]
    assert shift(5, 10.0, 0.3 * t_full5, 0.3 * t_full5, wc, pk) == 6
    # at full pedal in 3rd, upshift only near the 6200 rpm line (about 160 kph)
    assert shift(3, 10.0, 1e4, 300.0, 5000 * RPM / gear_ratio(3, pk), pk) == 3
    assert shift(3, 10.0, 1e4, 300.0, 6300 * RPM / gear_ratio(3, pk), pk) == 4
    # no hunting: after any upshift the engine speed is above the downshift line
    for p in np.linspace(0.0, 1.0, 41):
        for g in range(1, 6):
            wc_up = eg.up_rpm(p) * RPM / gear_ratio(g, pk) * 1.001
            assert gear_ratio(g + 1, pk) * wc_up > eg.dn_rpm(p) * RPM
    # the stateless estimate (for the loop's full-load lookup) is one of the gears' speeds
    we = engine_speed(100.0, wc, pk)
    assert any(we == pytest.approx(gear_ratio(g, pk) * wc) for g in range(1, 7))


def test_torque_lag(eg, pk):
    h = eg.tau / 100
    T = 0.0
    for _ in range(100):
        k1 = engine_torque_rate(T, 100.0, 70.0, 5, pk)
        k2 = engine_torque_rate(T + 0.5 * h * k1, 100.0, 70.0, 5, pk)
        k3 = engine_torque_rate(T + 0.5 * h * k2, 100.0, 70.0, 5, pk)
        k4 = engine_torque_rate(T + h * k3, 100.0, 70.0, 5, pk)
        T += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert T == pytest.approx(100.0 * (1 - math.exp(-1.0)), rel=1e-8)
    # requests are clipped to the full-load torque
    assert engine_torque_rate(0.0, 1e4, 70.0, 5, pk) * eg.tau < 340.0


def _accel_time(pk, v0, v1):
    """Point-mass conventional car (2200 kg, Cd 0.35, Af 2.5, f_rr 0.012, r 0.35 m) at wide
    open throttle through the 6-speed's schedule, front-axle traction capped at mu = 1 with
    the load transfer."""
    M, rw, g, h, l = 2200.0, 0.35, 9.81, 0.58, 2.708
    ieq = 4 * 1.2 + 0.31
    v, t, dt, a = v0, 0.0, 1e-3, 0.0
    T = 300.0
    gear = schedule_gear(1.0, v0 / rw, pk)
    since = 10.0
    while v < v1:
        wc = v / rw
        g1 = shift(gear, since, 1e4, T, wc, pk)
        since = 0.0 if g1 != gear else since + dt
        gear = g1
        T = engine_torque_limits(engine_speed_in_gear(T, wc, gear, pk), pk)[1]
        F = engine_axle_torque(T, wc, gear, pk) / rw
        F = min(F, 0.54 * M * g - M * a * h / l)
        F -= 0.5 * 1.225 * 0.35 * 2.5 * v * v + 0.012 * M * g
        a = F / (M + ieq / rw ** 2)
        v += a * dt
        t += dt
    return t


def test_wide_open_throttle_performance(pk):
    """With the stepped automatic shifting near 6200 rpm the 192 kW V6 is quicker than Table
    2's stock column (0-60 mph 10.6 s, 50-70 mph 7.2 s; the first session's CVT schedule was
    tuned to those): about 7.8 s and 5.7 s at 2200 kg, as a 1.8 t Vue XR's ~7.5 s scales."""
    t060 = _accel_time(pk, 0.0, 60 * MPH)
    t5070 = _accel_time(pk, 50 * MPH, 70 * MPH)
    assert 7.0 < t060 < 10.0, t060
    assert 3.5 < t5070 < 6.5, t5070


def test_bad_value_names_file_and_field(tmp_path):
    text = data_path("powertrain.toml").read_text()
    f = tmp_path / "pt.toml"
    f.write_text(text.replace("gear_ratios = [4.48, 2.87", "gear_ratios = [2.0, 2.87", 1))
    with pytest.raises(ParameterError, match=r"pt\.toml \[engine\]\.gear_ratios: must decrease"):
        load_engine(f)
    f.write_text(text.replace("dn_lo_rpm = 950.0", "dn_lo_rpm = 1500.0", 1))
    with pytest.raises(ParameterError, match=r"\[engine\]\.dn_lo_rpm: .* would hunt"):
        load_engine(f)
    f.write_text(text.replace("eta_trans = 0.88", "eta_trans = 1.88", 1))
    with pytest.raises(ParameterError, match=r"\[engine\]\.eta_trans"):
        load_engine(f)


def test_conventional_plant_shifts_and_kicks_down():
    """The plant holds a gear: light pedal at 90 kph runs in 6th, a floored pedal kicks down
    to 3rd (engine ~3480 rpm); the ideal CVT ran at 3300 rpm whatever the road speed."""
    from plant.state import MI, S_GEAR
    from plant.vehicle import Vehicle, command_array

    v = Vehicle(powertrain="conventional")
    v.reset(speed=25.0)
    o = v.run(np.tile(command_array(T_eng=100.0), (300, 1)))[-1]
    assert v.state[S_GEAR] == 6
    assert o[MI["omega_em_f"]] / RPM == pytest.approx(1400, abs=40)
    o = v.run(np.tile(command_array(T_eng=1e4), (300, 1)))[-1]
    assert v.state[S_GEAR] == 3
    assert o[MI["omega_em_f"]] / RPM == pytest.approx(3550, abs=100)  # 3480 rpm, then accelerating
