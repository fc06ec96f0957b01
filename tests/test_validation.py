"""plant.validation: every SPEC check runs, passes, and prints as the CLI expects."""

from __future__ import annotations

import math

import pytest

from plant.params import load_vehicle
from plant.validation import (
    CheckRow,
    bicycle_understeer,
    bicycle_yaw_gain,
    run_checks,
    understeer_gradient,
    with_handling,
)

EXPECTED = {
    "tire_partials_vs_fd", "yaw_gain_15mps_vs_bicycle", "yaw_gain_25mps_vs_bicycle", "iso_signs",
    "energy_coast_5s", "energy_balance_braking", "energy_balance_lane_change", "accel_0_60mph",
    "accel_50_70mph", "brake_60_0mph_peak_slip", "brake_60_0mph_locked",
    "roll_gradient_vs_stiffness", "rollover_ay_eq116_6deg", "halfshaft_static_twist",
    "ehb_80bar_after_180bar_step", "battery_energy_vs_int_VI",
    "understeer_gradient_80kph", "characteristic_speed", "understeer_gradient_80kph_suv_option",
    "characteristic_speed_suv_option",
}


@pytest.fixture(scope="module")
def rows() -> list[CheckRow]:
    return run_checks()


def test_all_checks_present_and_passing(rows: list[CheckRow]) -> None:
    names = [r.name for r in rows]
    assert len(names) == len(set(names))
    assert set(names) == EXPECTED
    failed = [(r.name, r.value, r.limit) for r in rows if not r.passed]
    assert not failed, failed


def test_rows_are_printable(rows: list[CheckRow]) -> None:
    for r in rows:
        assert isinstance(r.value, float) and math.isfinite(r.value)
        assert isinstance(r.limit, str) and isinstance(r.unit, str)
        assert set(r.as_dict()) >= {"name", "value", "limit", "unit", "passed"}
        f"{r.name:<32} {r.value:>12.6g}  {r.limit:<22} {r.unit:<8}"


def test_bicycle_gain_is_neutral_steer_for_this_tire() -> None:
    """Eq 31 makes Fy proportional to Fz with the same tire front and rear, so the linear
    bicycle model of this plant is neutral steer: r/delta = V/l whatever the CG position."""
    p = load_vehicle()
    assert bicycle_yaw_gain(p, 20.0) == pytest.approx(20.0 / p.chassis.wheelbase)


def test_handling_is_a_measured_property(rows: list[CheckRow]) -> None:
    """Issue 11 item 9: validate reports the understeer gradient (ISO 4138, constant speed
    80 km/h, slowly increasing steer) and the characteristic speed, for the configured plant
    (App. B: neutral, about 0.1 deg/g) and for the SUV option (2-5 deg/g, 60-110 kph)."""
    by = {r.name: r for r in rows}
    assert abs(by["understeer_gradient_80kph"].value) < 0.5
    assert 2.0 <= by["understeer_gradient_80kph_suv_option"].value <= 5.0
    assert 60.0 <= by["characteristic_speed_suv_option"].value <= 110.0
    assert by["characteristic_speed"].value > 300.0


def test_measured_gradient_matches_the_bicycle_model() -> None:
    """The ramp measurement and Eq 2 with the plant's stiffnesses agree within 0.3 deg/g, and
    the SUV option's gradient comes from both the load sensitivity and the compliance."""
    p = load_vehicle()
    suv = with_handling(p, "suv")
    r = understeer_gradient(suv)
    kb = bicycle_understeer(suv)
    assert math.degrees(abs(r["K"] - kb) * 9.81) < 0.3
    ls_only = suv.replace(chassis={"steer_compliance": 0.0})
    k_ls = math.degrees(bicycle_understeer(ls_only) * 9.81)
    assert 0.2 < k_ls < 0.6  # the degressive cornering stiffness alone: a few tenths of a deg/g
