"""Vehicle assembly: API, determinism, sub-step independence, powertrains, split-mu."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import Commands, PlantError, Vehicle, command_array
from plant.state import COMMAND_NAMES, MEASUREMENT_NAMES, MI, N_CMD

SPEC_COLUMNS = (
    "t x y psi vx vy r beta ax ay phi delta_sw delta T_em_f T_em_r I_batt soc twist_f twist_r"
).split() + [f"{p}_{w}" for p in ("s", "Fx", "Fy", "Fz", "omega", "T_ehb", "p")
             for w in ("fl", "fr", "rl", "rr")]
CONTROLLER_INPUTS = [f"{p}_{w}" for p in ("alpha", "V", "Fz", "mu")
                     for w in ("fl", "fr", "rl", "rr")]


@pytest.fixture(scope="module")
def hybrid() -> Vehicle:
    return Vehicle(powertrain="hybrid")


def _maneuver(n: int = 5000) -> np.ndarray:
    """Lane-change-like sine steer at 25 m/s with motor torque, then hard braking."""
    t = np.arange(n) * 1e-3
    c = np.zeros((n, N_CMD))
    on = (t > 0.3) & (t < 2.8)
    c[:, 0] = np.where(on, math.radians(90) * np.sin(2 * np.pi * (t - 0.3) / 2.5), 0.0)
    c[:, 1], c[:, 2] = 60.0, 90.0
    br = t > 3.0
    c[br, 1:3] = -40.0
    c[br, 3:5], c[br, 5:7] = 2000.0, 900.0
    return c


def test_measurement_names_cover_the_spec_columns() -> None:
    for n in SPEC_COLUMNS + CONTROLLER_INPUTS:
        assert n in MEASUREMENT_NAMES, n
    assert len(set(MEASUREMENT_NAMES)) == len(MEASUREMENT_NAMES)


def test_step_api_forms_agree(hybrid: Vehicle) -> None:
    outs = []
    for form in ("obj", "dict", "kw", "arr"):
        hybrid.reset(speed=20.0)
        for _ in range(50):
            if form == "obj":
                m = hybrid.step(Commands(delta_sw=0.2, T_em_r=80.0, T_ehb=(100.0, 0, 0, 0)))
            elif form == "dict":
                m = hybrid.step({"delta_sw": 0.2, "T_em_r": 80.0, "T_ehb_fl": 100.0})
            elif form == "kw":
                m = hybrid.step(delta_sw=0.2, T_em_r=80.0, T_ehb=[100.0, 0, 0, 0])
            else:
                m = hybrid.step(command_array(delta_sw=0.2, T_em_r=80.0, T_ehb_fl=100.0))
        outs.append(m.values.copy())
    for o in outs[1:]:
        np.testing.assert_array_equal(o, outs[0])
    assert m["t"] == pytest.approx(0.05)
    assert set(m) == set(MEASUREMENT_NAMES)
    np.testing.assert_array_equal(m.wheel("Fz"), m.values[MI["Fz_fl"]:MI["Fz_fl"] + 4])
    assert m.as_dict()["vx"] == m["vx"]
    assert len(COMMAND_NAMES) == N_CMD


def test_bad_input_is_a_one_line_plant_error(hybrid: Vehicle) -> None:
    with pytest.raises(PlantError, match="unknown name 'T_em_x'"):
        hybrid.step({"T_em_x": 1.0})
    with pytest.raises(PlantError, match="non-finite value for T_em_f"):
        hybrid.step(T_em_f=math.nan)
    with pytest.raises(PlantError, match="powertrain: unknown 'diesel'"):
        Vehicle(powertrain="diesel")
    with pytest.raises(PlantError, match="mu"):
        hybrid.reset(speed=10.0, mu=[1.0, 0.5])
    with pytest.raises(PlantError, match="speed"):
        hybrid.reset(speed=-1.0)
    with pytest.raises(PlantError, match="T_ehb"):
        hybrid.step(T_ehb=[1.0, 2.0])


def test_deterministic_and_step_equals_run(hybrid: Vehicle) -> None:
    cmds = _maneuver(1500)
    hybrid.reset(speed=25.0)
    a = hybrid.run(cmds)
    hybrid.reset(speed=25.0)
    b = hybrid.run(cmds)
    np.testing.assert_array_equal(a, b)
    hybrid.reset(speed=25.0)
    c = np.array([hybrid.step_array(row).copy() for row in cmds])
    np.testing.assert_array_equal(a, c)


HALVING_TOL = {"vx": 1e-3, "vy": 1e-3, "r": 1e-3, "x": 1e-3, "y": 1e-3, "phi": 1e-4,
               "ax": 0.02, "s_fl": 1e-3, "twist_rl": 1e-5, "p_fl": 0.05e5, "Fx_fl": 20.0,
               "Fy_fl": 20.0, "soc": 1e-7, "I_batt": 0.5}


def _assert_close_runs(a: np.ndarray, b: np.ndarray) -> None:
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    for k, t in HALVING_TOL.items():
        assert np.max(np.abs(a[:, MI[k]] - b[:, MI[k]])) < t, k


def test_halving_the_substep_changes_nothing_material() -> None:
    """Default integration (scheme "etd3": one 1 ms step, one EHB step) vs half of each; the
    tolerances are those the 0.5 ms RK4 scheme met before issue 14."""
    cmds = _maneuver()
    res = {}
    for nsub, nehb in ((1, 1), (2, 2)):
        v = Vehicle(powertrain="hybrid", substeps=nsub, ehb_substeps=nehb)
        assert v.scheme == "etd3"
        v.reset(speed=25.0)
        res[nsub] = v.run(cmds)
    a, b = res[1], res[2]
    _assert_close_runs(a, b)
    # and the run actually did something
    assert np.max(np.abs(a[:, MI["r"]])) > 0.3 and a[-1, MI["vx"]] < 15.0


@pytest.mark.parametrize("scheme", ["etd3", "etd"])
def test_etd_step_agrees_with_fine_rk4(scheme: str) -> None:
    """The 1 ms exponential steps against classical RK4 at 0.25 ms (the old scheme, halved
    twice), same tolerances: the shaft treatment changes the numerics, not the model."""
    cmds = _maneuver()
    v = Vehicle(powertrain="hybrid", scheme=scheme)
    v.reset(speed=25.0)
    a = v.run(cmds)
    w = Vehicle(powertrain="hybrid", scheme="rk4", substeps=4, ehb_substeps=1)
    w.reset(speed=25.0)
    _assert_close_runs(a, w.run(cmds))


def test_one_plain_rk4_step_is_unstable_where_etd_is_not() -> None:
    """Why one 1 ms step needs the etd schemes: plain RK4 in one step amplifies the side-gear
    mode (wheels free: lambda h = -2.46 +- 1.47j, |R(lambda h)| = 1.05 per step) and cannot
    hold a locked wheel (brake rate T_b / (I_w omega_brake) ~ 1.7e3 1/s at 2000 Nm, plus the
    contact damper); on the test manoeuvre (two wheels lock in the braking) it diverges, etd
    (with its RK4 fallback near lock) stays within the halving tolerances of fine RK4
    (test_etd_step_agrees_with_fine_rk4)."""
    cmds = _maneuver()
    bad = Vehicle(powertrain="hybrid", scheme="rk4", substeps=1)
    bad.reset(speed=25.0)
    with np.errstate(all="ignore"):
        o = bad.run(cmds)
    assert not np.all(np.abs(o[:, MI["twist_rl"]]) < 0.1)  # NaN or huge
    good = Vehicle(powertrain="hybrid")
    good.reset(speed=25.0)
    o = good.run(cmds)
    assert np.all(np.isfinite(o)) and np.max(np.abs(o[:, MI["twist_rl"]])) < 0.01


def test_kernel_arrays_are_the_live_state() -> None:
    """plant_step on kernel_arrays() advances what step_array advances; set_mu writes into P."""
    from plant.state import N_OUT
    from plant.vehicle import plant_step

    cmds = _maneuver(300)
    v = Vehicle(powertrain="hybrid")
    v.reset(speed=25.0)
    ref = np.array([v.step_array(c).copy() for c in cmds])
    v.reset(speed=25.0)
    P, S = v.kernel_arrays()
    y = np.zeros(N_OUT)
    out = []
    for k, c in enumerate(cmds):
        if k % 2:
            plant_step(k * v.dt, P, S, c, y)
            out.append(y.copy())
        else:
            v._k = k
            out.append(v.step_array(c).copy())
    np.testing.assert_array_equal(np.array(out), ref)
    assert v.kernel_arrays()[0] is P and v.kernel_arrays()[1] is S
    assert np.shares_memory(v.x, S)
    v.set_mu(0.3)
    plant_step(0.0, P, S, cmds[0], y)
    assert y[MI["mu_fl"]] == pytest.approx(0.3)


def test_copies_keep_their_views_on_their_own_arrays() -> None:
    """A deep copy (experiments copy a prototype vehicle) or a pickle has its state views on
    its own P and S: reset on the copy is what its plant_step advances."""
    import copy
    import pickle

    v = Vehicle(powertrain="hybrid")
    for w in (copy.deepcopy(v), pickle.loads(pickle.dumps(v))):
        w.reset(speed=20.0)
        P, S = w.kernel_arrays()
        assert P is not v.kernel_arrays()[0] and S is not v.kernel_arrays()[1]
        assert np.shares_memory(w.x, S) and np.shares_memory(w._coef, P)
        assert w.step_array(np.zeros(N_CMD))[MI["vx"]] == pytest.approx(20.0, rel=1e-3)


def test_hybrid_battery_and_motor_signs(hybrid: Vehicle) -> None:
    hybrid.reset(speed=20.0, soc=0.6)
    o = hybrid.run(np.tile(command_array(T_em_f=100.0, T_em_r=100.0), (500, 1)))[-1]
    assert o[MI["I_batt"]] > 0 and o[MI["soc"]] < 0.6 and o[MI["e_batt"]] > 0
    assert o[MI["T_em_f"]] == pytest.approx(100.0, rel=1e-3)  # Eq 18 lag settled
    assert o[MI["twist_f"]] > 0 and o[MI["T_hs_fl"]] > 0
    hybrid.reset(speed=20.0, soc=0.6)
    o = hybrid.run(np.tile(command_array(T_em_f=-100.0, T_em_r=-100.0), (500, 1)))[-1]
    assert o[MI["I_batt"]] < 0 and o[MI["soc"]] > 0.6  # regeneration charges
    assert o[MI["s_fl"]] < 0


def test_brake_pressures_and_torques_are_measured(hybrid: Vehicle) -> None:
    hybrid.reset(speed=20.0)
    o = hybrid.run(np.tile(command_array(T_ehb=[1000.0, 0, 500.0, 0]), (300, 1)))[-1]
    assert o[MI["p_fl"]] > 30e5 and o[MI["p_fr"]] == pytest.approx(0.0, abs=1e3)
    assert o[MI["T_ehb_fl"]] == pytest.approx(1000.0, rel=0.05)
    assert o[MI["T_b_fl"]] == pytest.approx(o[MI["T_ehb_fl"]])  # acting on a spinning wheel
    assert o[MI["e_brake"]] > 0


def test_conventional_drives_the_front_wheels_only() -> None:
    v = Vehicle(powertrain="conventional")
    v.reset(speed=15.0)
    o = v.run(np.tile(command_array(T_eng=200.0, T_em_r=500.0), (800, 1)))[-1]
    assert o[MI["s_fl"]] > 0.005 and o[MI["s_rl"]] < 0.001
    assert o[MI["T_em_r"]] == 0.0 and o[MI["I_batt"]] == 0.0
    assert o[MI["T_eng"]] > 150 and o[MI["e_fuel"]] > 0


def test_split_mu_braking_yaws_to_the_high_mu_side() -> None:
    v = Vehicle(powertrain="ideal", mu=[1.0, 0.1, 1.0, 0.1])  # left dry, right ice
    m = v.reset(speed=20.0)
    np.testing.assert_array_equal(m.wheel("mu"), [1.0, 0.1, 1.0, 0.1])
    o = v.run(np.tile(command_array(T_ehb=[1500.0] * 4), (600, 1)))[-1]
    assert o[MI["r"]] > 0.05  # the grip is on the left: the car turns left
    assert np.allclose(v.coefficients[:, 0], [1.0, 0.1, 1.0, 0.1])
    v.set_mu(0.5)
    assert np.all(v.mu == 0.5)


def test_etd_falls_back_to_rk4_only_near_wheel_lock() -> None:
    """Stopped and held by 4000 Nm per front brake (its friction rate 3.3e3 1/s, too stiff for
    one explicit 1 ms step): the fallback (2 x 0.5 ms RK4) holds the wheels still; at speed
    with moderate braking the step is the exponential one."""
    from plant.state import SC_IMP

    v = Vehicle(powertrain="hybrid")
    v.reset(speed=25.0)
    v.run(np.tile(command_array(T_ehb=[300.0, 300.0, 200.0, 200.0]), (200, 1)))
    assert v._sc[SC_IMP] == 0.0
    v.reset(speed=0.0)
    o = v.run(np.tile(command_array(T_ehb=[4000.0, 4000.0, 1800.0, 1800.0], T_em_r=50.0),
                      (2000, 1)))
    assert v._sc[SC_IMP] == 1.0
    w = o[-500:, MI["omega_fl"]]
    # held: the regularised friction lets it creep (0.03 rad/s against the rear motor's push),
    # steadily, without chatter
    assert np.all(np.isfinite(o)) and np.max(np.abs(w)) < 0.05 and np.ptp(w) < 1e-6
    assert o[-1, MI["T_ehb_fl"]] == pytest.approx(4000.0, rel=0.05)
