"""The closed loop: every maneuver with every controller, signs, determinism, MIL, variations."""

import dataclasses
import math

import numpy as np
import pytest

from experiments.sim.loop import SimulationError, simulate
from experiments.sim.maneuvers import builtin_maneuvers
from experiments.sim.spec import CONTROLLERS, RunSpec, Variation

SPEC_COLUMNS = (
    "t x y psi vx vy r beta ax ay phi delta_sw delta r_des vx_des beta_max vsc_active "
    "T_em_f T_em_r I_batt soc twist_f twist_r alloc_call_ns alloc_iter alloc_flops alloc_status "
    "alloc_gap alloc_viol"
).split() + [f"{p}_{w}" for p in ("s", "s_des", "Fx", "Fy", "Fz", "omega", "T_ehb", "p")
             for w in ("fl", "fr", "rl", "rr")]


@pytest.mark.parametrize("maneuver", builtin_maneuvers())
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_maneuver_every_controller_runs(maneuver, controller):
    from experiments.harness import impossible

    spec = RunSpec(maneuver, controller, "active_set" if controller == "proposed" else None,
                   "hybrid", exact_gap=False)
    if impossible(spec):  # a fault study of the hub car's wheel motors
        spec = dataclasses.replace(spec, powertrain="hub")
        assert impossible(spec) is None
    res = simulate(spec)
    ts = res.timeseries
    for col in SPEC_COLUMNS:
        assert col in ts, col
    n = ts["t"].size
    assert n > 1000
    for name, col in ts.items():
        if col.dtype.kind == "f" and not name.startswith(("alloc_", "s_des", "slip_bound",
                                                          "Fx_des", "Mz_des")):
            assert np.isfinite(col).all(), f"{name} has NaN"
    assert ts["kpi_window"].any()


def test_conventional_powertrain_runs():
    res = simulate(RunSpec("j_turn_wet", "fuzzy2", None, "conventional", exact_gap=False))
    assert np.isfinite(res.timeseries["e_fuel"]).all() and res.timeseries["e_fuel"][-1] > 0


def test_left_turn_positive_yaw_rate():
    res = simulate(RunSpec("j_turn_dry", "none", None, "hybrid"))
    ts = res.timeseries
    k = np.searchsorted(ts["t"], 2.0)
    assert ts["delta_sw"][k] > 0 and ts["r"][k] > 0 and ts["ay"][k] > 0 and ts["r_des"][k] > 0


def test_deterministic_bit_identical():
    a = simulate(RunSpec("lane_change_wet", "proposed", "active_set"))
    b = simulate(RunSpec("lane_change_wet", "proposed", "active_set"))
    for c in ("vx", "r", "beta", "s_des_fl", "T_ehb_fr"):
        assert np.array_equal(a.timeseries[c], b.timeseries[c])


def test_proposed_tracks_speed_and_yaw():
    # the wet lane change (190 deg/s of steering): on the one-lane dry lane change (530 deg/s)
    # the r rms is 2.25 deg/s (docs/reproduction.md)
    ts = simulate(RunSpec("lane_change_wet", "proposed", "active_set")).timeseries
    w = ts["kpi_window"]
    assert np.max(np.abs(ts["vx_des"] - ts["vx"])[w]) * 3.6 < 3.0
    assert np.degrees(np.sqrt(np.mean((ts["r_des"] - ts["r"])[w] ** 2))) < 2.0
    # every allocation call was logged, and exact allocators have zero gap
    calls = np.isfinite(ts["alloc_iter"])
    assert calls.all() and np.nanmax(ts["alloc_gap"]) <= 1e-9
    assert set(np.unique(ts["alloc_status"])) <= {"optimal", "max_iter"}


def test_mil_agrees_with_sil_within_bus_resolution():
    sil = simulate(RunSpec("lane_change_wet", "proposed", "active_set")).timeseries
    from experiments.mil.sil_vs_mil import simulate_mil

    res = simulate_mil(RunSpec("lane_change_wet", "proposed", "active_set", mil=True))
    mil = res.timeseries
    assert np.max(np.abs(sil["vx"] - mil["vx"])) < 0.2  # m/s
    assert np.degrees(np.max(np.abs(sil["r"] - mil["r"]))) < 2.0  # deg/s
    assert np.degrees(np.max(np.abs(sil["beta"] - mil["beta"]))) < 0.5  # deg
    assert "bus_ns" in mil and np.all(mil["bus_ns"] > 0)


def test_variation_is_deterministic_and_changes_the_plant():
    var = Variation(mass_scale=1.15, noise=(("r", 0.002, 0.001), ("ay", 0.05, 0.0)), seed=7,
                    mu_scale=(1.0, 1.0, 0.9, 0.9), speed_kph=80.0, steer_scale=0.9)
    a = simulate(RunSpec("lane_change_wet", "proposed", "active_set", variation=var))
    b = simulate(RunSpec("lane_change_wet", "proposed", "active_set", variation=var))
    c = simulate(RunSpec("lane_change_wet", "proposed", "active_set"))
    assert np.array_equal(a.timeseries["r"], b.timeseries["r"])
    assert not np.array_equal(a.timeseries["r"], c.timeseries["r"])
    assert a.meta["mass"] == pytest.approx(2200 * 1.15)
    assert a.timeseries["vx"][0] == pytest.approx(80 / 3.6, abs=0.1)


def test_bad_specs():
    with pytest.raises(ValueError, match="controller"):
        simulate(RunSpec("lane_change_dry", "magic"))
    with pytest.raises(ValueError, match="powertrain"):
        simulate(RunSpec("lane_change_dry", "none", powertrain="steam"))
    with pytest.raises(ValueError, match="noise"):
        simulate(RunSpec("lane_change_dry", "none", variation=Variation(noise=(("nope", 1, 0),))))
    with pytest.raises(ValueError, match="std of 'r' must be >= 0"):
        simulate(RunSpec("lane_change_dry", "none", variation=Variation(noise=(("r", -1, 0),))))


def test_non_finite_state_raises_simulation_error(monkeypatch):
    """A plant state that turns NaN stops the run with SimulationError naming the time and
    the states (replaces an assertion that SimulationError subclasses RuntimeError). Both
    paths of the Python driver: the plant stepped through ``Vehicle.step_array`` (with a bus
    or pacing: here pacing) and the fused compiled call ``plant_and_log`` (neither), which
    steps the plant's kernel arrays; the compiled driver: test_drivers."""
    from plant.state import KS_X, MI, STATE_NAMES
    from plant.vehicle import Vehicle

    real = Vehicle.step_array

    def poisoned(self, cmd):
        y = real(self, cmd)
        y[MI["vx"]] = math.nan
        return y

    with monkeypatch.context() as mp:
        mp.setattr(Vehicle, "step_array", poisoned)
        with pytest.raises(SimulationError, match=r"non-finite state at t = 0.001 s \(vx\)"):
            simulate(RunSpec("lane_change_dry", "none", driver="python", realtime=True))
    real_arrays = Vehicle.kernel_arrays

    def poisoned_arrays(self):
        P, S = real_arrays(self)
        S[KS_X + STATE_NAMES.index("vx")] = math.nan
        return P, S

    monkeypatch.setattr(Vehicle, "kernel_arrays", poisoned_arrays)
    with pytest.raises(SimulationError, match=r"non-finite state at t = 0.001 s \(.*vx"):
        simulate(RunSpec("lane_change_dry", "none", driver="python"))


def test_tire_scatter_reaches_the_plant_only():
    soft_front = Variation(tire_by_scale=(0.8, 0.8, 1.2, 1.2))
    a = simulate(RunSpec("lane_change_wet", "none", variation=soft_front)).timeseries
    b = simulate(RunSpec("lane_change_wet", "none")).timeseries
    # less front cornering stiffness: more understeer, less sideslip
    assert np.max(np.abs(a["beta"])) < np.max(np.abs(b["beta"]))


def test_estimated_friction_runs_and_kpis_keep_the_true_limit():
    t = simulate(RunSpec("lane_change_snow", "proposed", "active_set")).timeseries
    e = simulate(RunSpec("lane_change_snow", "proposed", "active_set",
                         mu_source="estimated")).timeseries
    assert np.isfinite(e["beta"]).all()
    assert not np.array_equal(t["r_des"], e["r_des"])  # the controller saw another mu
    # the KPI limit (Eq 7) is the true road's in both runs
    k = np.searchsorted(t["t"], 2.0)
    assert e["beta_max"][k] == pytest.approx(t["beta_max"][k], rel=0.05)
    assert np.max(e["beta_max_ctrl"]) > np.max(e["beta_max"])  # it believed the road was grippier
    with pytest.raises(ValueError, match="mu_source"):
        simulate(RunSpec("lane_change_snow", "proposed", "active_set", mu_source="guess"))


# --- the loop never trusts an allocator (experiments/sim/alloc_guard.py) -----------------------

TINY = """
name = "tiny_step"
surface = "wet"
speed_kph = 60.0
duration_s = 0.6
[steering]
kind = "step"
amplitude_deg = 60.0
t_start = 0.1
rise_s = 0.1
"""


def _hostile(name, solve):
    from allocators import Allocator, available, register

    if name not in available():
        cls = type(name, (Allocator,), {"description": "test", "_solve": solve,
                                         "finite_by_construction": True})
        register(name)(cls)
    return name


def _oob(self, p):
    from allocators import AllocationResult, Status

    return AllocationResult(u=p.ub + 1.02, status=Status.OPTIMAL)  # "optimal", out of bounds


def _nan(self, p):
    from allocators import AllocationResult, Status

    return AllocationResult(u=np.full(p.n, np.nan), status=Status.MAX_ITER)


def _exit(self, p):
    import sys

    sys.exit(3)


def _shape(self, p):
    from allocators import AllocationResult, Status

    return AllocationResult(u=np.zeros(p.n + 1), status=Status.OPTIMAL)


@pytest.fixture
def tiny(tmp_path):
    f = tmp_path / "tiny_step.toml"
    f.write_text(TINY)
    return str(f)


def test_out_of_bounds_optimal_is_clipped_counted_and_logged(tiny):
    res = simulate(RunSpec(tiny, "proposed", _hostile("t_oob", _oob), exact_gap=False))
    ts, g = res.timeseries, res.meta["alloc_guard"]
    assert g["clipped"] == g["calls"] and g["failed"] == 0
    bound = np.stack([ts[f"slip_bound_{w}"] for w in ("fl", "fr", "rl", "rr")])
    used = np.stack([ts[f"s_des_{w}"] for w in ("fl", "fr", "rl", "rr")])
    assert np.all(np.abs(used) <= bound + 1e-12)  # the slip controller never saw 1.02 over
    assert np.nanmin(ts["alloc_viol"]) == pytest.approx(1.02)  # what the allocator returned
    assert "clipped" in res.meta["alloc_warning"]


@pytest.mark.parametrize("solve, words", [
    (_nan, "non-finite u (status 'max_iter')"),
    (_exit, "SystemExit(3) raised by the allocator"),
    (_shape, "u has shape (5,), expected (4,)"),
])
def test_failing_allocator_falls_back_every_call(tiny, solve, words):
    name = _hostile(f"t_{solve.__name__.strip('_')}", solve)
    res = simulate(RunSpec(tiny, "proposed", name, exact_gap=False))
    ts, g = res.timeseries, res.meta["alloc_guard"]
    assert g["failed"] == g["calls"] == 601 and words in g["reasons"][0]["reason"]
    assert ts["alloc_fallback"][1:].all() and set(ts["alloc_status"]) == {"failed"}
    assert np.isfinite(ts["s_des_fl"]).all()
    assert words in res.meta["alloc_warning"] and f"'{name}'" in res.meta["alloc_warning"]


def test_hopelessly_slow_allocator_stops_the_run(tiny):
    import time

    def slow(self, p):
        from allocators import AllocationResult, Status

        time.sleep(3e-3)
        return AllocationResult(u=np.zeros(p.n), status=Status.OPTIMAL)

    name = _hostile("t_slow", slow)
    with pytest.raises(SimulationError, match=r"'t_slow' is too slow: 20 of 20 calls over the "
                                              r"1 ms deadline"):
        simulate(RunSpec(tiny, "proposed", name, exact_gap=False, alloc_deadline_s=1e-3))


def test_path_maneuver_runs(tmp_path):
    """kind = "path" used to crash (ratio= passed to PathDriver); look_ahead_m and delay_s
    now reach the driver."""
    f = tmp_path / "path.toml"
    xs = [0.0, 20.0, 40.0, 60.0, 80.0]
    f.write_text(f"""
name = "path_test"
surface = "dry"
speed_kph = 50.0
duration_s = 1.5
[steering]
kind = "path"
x = {xs}
y = [0.0, 0.0, 1.0, 2.0, 2.0]
look_ahead_m = 8.0
delay_s = 0.05
""")
    res = simulate(RunSpec(str(f), "none"))
    ts = res.timeseries
    assert np.isfinite(ts["delta_sw"]).all() and ts["delta_sw"].max() > 0  # steers left
    g = tmp_path / "path2.toml"
    g.write_text(f.read_text().replace("look_ahead_m = 8.0", "look_ahead_m = 20.0"))
    assert not np.array_equal(simulate(RunSpec(str(g), "none")).timeseries["delta_sw"],
                              ts["delta_sw"])


def test_kpis_use_one_nominal_reference_for_every_controller(tmp_path):
    """The logged r_des (what the KPIs use) is the nominal Eq 4/5 target for every controller;
    the proposed VSC's adapted target is r_des_ctrl, lower while |beta| > Eq 7."""
    from experiments.sim.kpis import compute_kpis

    m = tmp_path / "jw.toml"
    m.write_text('surface = "wet"\nspeed_kph = 90.0\nduration_s = 3.0\n[steering]\n'
                 'kind = "table"\nt = [0.0, 0.5, 1.0, 3.0]\ndeg = [0.0, 0.0, 60.0, 60.0]\n')
    prop = simulate(RunSpec(str(m), "proposed", "active_set"))
    ts = prop.timeseries
    over = np.abs(ts["beta"]) > ts["beta_max"]
    assert over.any()  # the adaptation acts
    assert np.max(np.abs(ts["r_des"]) - np.abs(ts["r_des_ctrl"])) > 0.01  # rad/s
    # r_des is the nominal target: the same Eq 4/5 model a `none` run logs for its own motion
    none = simulate(RunSpec(str(m), "none"))
    np.testing.assert_array_equal(none.timeseries["r_des"], none.timeseries["r_des_ctrl"])
    k = compute_kpis(ts, prop.meta)
    w = ts["kpi_window"]
    err = np.degrees(ts["r_des"][w] - ts["r"][w])
    assert k["r_err_max_degs"] == pytest.approx(np.abs(err).max())


def test_speed_profile_driver_eases_the_pedal_while_the_stock_vsc_brakes(tmp_path):
    """The J-turn driver (Eq 10 PID on a desired-speed profile): the speed error of the stock
    car stays small although its VSC brakes a wheel through the turn, as in the seed's J-turn
    tables (1-2 kph); the open-loop pedal of the former files left it far behind."""
    from experiments.sim.kpis import compute_kpis

    head = ('surface = "dry"\nspeed_kph = 90.0\nduration_s = 4.0\n[steering]\nkind = "table"\n'
            't = [0.0, 1.0, 1.5, 4.0]\ndeg = [0.0, 0.0, 90.0, 90.0]\n')
    prof = tmp_path / "prof.toml"
    prof.write_text(head + "[speed]\nt = [0.0, 1.0, 3.0]\nkph = [90.0, 90.0, 70.0]\n")
    pedal = tmp_path / "pedal.toml"
    pedal.write_text(head + '[pedals]\nt = [1.0, 1.2, 3.0, 3.2]\nbrake = [0.0, 0.45, 0.45, 0.0]\n'
                     'speed_driver = "both"\n')
    k = {}
    for name, f in (("prof", prof), ("pedal", pedal)):
        r = simulate(RunSpec(str(f), "stock", powertrain="hybrid"))
        k[name] = compute_kpis(r.timeseries, r.meta)
        if name == "prof":
            ts = r.timeseries
            np.testing.assert_allclose(ts["vx_des"][2000], 80.0 / 3.6, atol=0.02)
            assert ts["brake"].max() > 0.1  # the PID brakes
    assert k["prof"]["vx_err_max_kph"] < 4.0
    assert k["pedal"]["vx_err_max_kph"] > 2 * k["prof"]["vx_err_max_kph"]
