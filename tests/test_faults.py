"""Actuator faults (issue 17): the maneuver field, the plant's physics, the controller's reaction."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experiments.sim.maneuvers import ManeuverError, load_maneuver, parse_maneuver
from plant import faults as pf
from plant.state import C_TEHB, C_TEMR, N_CMD
from plant.vehicle import PlantError, Vehicle
from vsc import faults as vf

BASE = {"surface": "dry", "speed_kph": 60.0, "duration_s": 3.0,
        "steering": {"kind": "table", "t": [0.0, 3.0], "deg": [0.0, 0.0]}}


def _parse(faults):
    return parse_maneuver(dict(BASE, faults=faults), "m.toml")


def test_actuator_names_agree():
    assert vf.ACTUATORS == pf.ACTUATORS
    assert vf.K_STUCK == pf.K_STUCK and vf.K_LOST == pf.K_LOST and vf.K_LIMITED == pf.K_LIMITED


def test_faults_parse():
    m = _parse([{"at_s": 1.0, "actuator": "motor_r", "kind": "lost"},
                {"at_s": 0.5, "actuator": "brake_fl", "kind": "stuck", "until_s": 2.0},
                {"at_s": 0.0, "actuator": "motor_f", "kind": "limited", "value": 50}])
    assert [f.actuator for f in m.faults] == ["motor_r", "brake_fl", "motor_f"]
    assert m.faults[1].value is None and m.faults[1].until_s == 2.0
    assert m.faults[2].value == 50.0
    assert load_maneuver("lane_change_dry").faults == ()


@pytest.mark.parametrize("fault, field", [
    ({"actuator": "motor_r", "kind": "lost"}, "faults[0].at_s"),
    ({"at_s": 1.0, "actuator": "motor_x", "kind": "lost"}, "faults[0].actuator"),
    ({"at_s": 1.0, "actuator": "motor_r", "kind": "broken"}, "faults[0].kind"),
    ({"at_s": 5.0, "actuator": "motor_r", "kind": "lost"}, "faults[0].at_s"),
    ({"at_s": 1.0, "actuator": "motor_r", "kind": "lost", "until_s": 0.5}, "faults[0].until_s"),
    ({"at_s": 1.0, "actuator": "motor_r", "kind": "lost", "value": 1.0}, "faults[0].value"),
    ({"at_s": 1.0, "actuator": "motor_r", "kind": "limited"}, "faults[0].value"),
    ({"at_s": 1.0, "actuator": "brake_rr", "kind": "stuck", "value": -5.0}, "faults[0].value"),
    ({"at_s": 1.0, "actuator": "brake_rr", "kind": "stuck", "colour": 1}, "faults[0].colour"),
])
def test_bad_faults_name_the_field(fault, field):
    with pytest.raises(ManeuverError) as exc:
        _parse([fault])
    msg = str(exc.value)
    assert field in msg and "\n" not in msg


def _run(veh, cmd, n):
    out = np.empty((n, len(veh.step_array(cmd))))
    for k in range(n):
        out[k] = veh.step_array(cmd)
    return out


def test_stuck_motor_torque_reaches_the_wheels():
    """A rear motor stuck at 100 N m with a zero request drives the rear wheels as a healthy
    motor asked 100 N m does: the stuck torque reaches the wheels' torque balance (Eq 20-22, 29:
    the half-shafts carry 0.5 i_main T each at steady state)."""
    from plant.state import MI

    cmd0 = np.zeros(N_CMD)
    stuck = Vehicle(powertrain="hybrid")
    stuck.set_faults([{"actuator": "motor_r", "kind": "stuck", "at_s": 0.0, "value": 100.0}])
    stuck.reset(speed=20.0)
    a = _run(stuck, cmd0, 600)
    healthy = Vehicle(powertrain="hybrid")
    healthy.reset(speed=20.0)
    cmd = cmd0.copy()
    cmd[C_TEMR] = 100.0
    b = _run(healthy, cmd, 600)
    assert np.all(a[:, MI["T_em_r"]] == 100.0)  # the actuator's output, from the first step
    ths = a[-1, MI["T_hs_rl"]] + a[-1, MI["T_hs_rr"]]
    i_main = stuck.components["drive_r"].i_main
    assert ths == pytest.approx(i_main * 100.0, rel=0.02)
    assert ths == pytest.approx(b[-1, MI["T_hs_rl"]] + b[-1, MI["T_hs_rr"]], rel=1e-3)
    # it accelerates the car like the healthy motor, a little more: no Eq 18 lag to rise through
    gain_a, gain_b = a[-1, MI["vx"]] - 20.0, b[-1, MI["vx"]] - 20.0
    assert gain_b < gain_a < 1.1 * gain_b
    # the wheel's torque balance (Eq 29): I_w domega/dt = T_hs - T_b - Fx r_w (no brake here)
    iw, rw = stuck.params.wheel.I_w, stuck.params.wheel.r_w
    k = 400
    dom = (a[k + 1, MI["omega_rl"]] - a[k - 1, MI["omega_rl"]]) / (2 * stuck.dt)
    bal = a[k, MI["T_hs_rl"]] - a[k, MI["Fx_rl"]] * rw
    assert iw * dom == pytest.approx(bal, abs=0.05 * abs(a[k, MI["T_hs_rl"]]))


def test_lost_brake_gives_no_disc_torque_after_at_s():
    from plant.state import MI

    veh = Vehicle(powertrain="hybrid")
    veh.set_faults([{"actuator": "brake_fl", "kind": "lost", "at_s": 0.2}])
    veh.reset(speed=20.0)
    cmd = np.zeros(N_CMD)
    cmd[C_TEHB:C_TEHB + 4] = 800.0
    y = _run(veh, cmd, 400)
    t = y[:, MI["t"]]
    before, after = t <= 0.2, t > 0.2 + 1e-9
    assert y[before, MI["T_ehb_fl"]].max() > 100.0  # it was braking
    assert np.all(y[after, MI["T_ehb_fl"]] == 0.0)
    assert np.all(y[after, MI["T_ehb_fr"]] > 100.0)  # the others go on
    assert y[-1, MI["p_fl"]] > 1e5  # the hydraulics as commanded: the fault is at the disc


def test_stuck_brake_holds_its_torque_and_recovers():
    from plant.state import MI

    veh = Vehicle(powertrain="hybrid")
    veh.set_faults([{"actuator": "brake_rr", "kind": "stuck", "at_s": 0.15, "until_s": 0.3}])
    veh.reset(speed=20.0)
    cmd = np.zeros(N_CMD)
    cmd[C_TEHB + 3] = 600.0
    y = _run(veh, cmd[:], 150)
    held = y[-1, MI["T_ehb_rr"]]
    cmd[C_TEHB + 3] = 0.0
    y2 = _run(veh, cmd, 300)
    t2 = y2[:, MI["t"]]
    during = t2 < 0.3 - 1e-9
    assert np.allclose(y2[during, MI["T_ehb_rr"]], held, rtol=0, atol=1e-9)
    assert y2[-1, MI["T_ehb_rr"]] < 0.1 * held  # released after until_s


def test_limited_motor_and_bad_fault():
    from plant.state import MI

    veh = Vehicle(powertrain="hybrid")
    veh.set_faults([{"actuator": "motor_r", "kind": "limited", "at_s": 0.0, "value": 30.0}])
    veh.reset(speed=20.0)
    cmd = np.zeros(N_CMD)
    cmd[C_TEMR] = 150.0
    y = _run(veh, cmd, 300)
    assert np.all(np.abs(y[:, MI["T_em_r"]]) <= 30.0) and y[-1, MI["T_em_r"]] > 29.0
    with pytest.raises(PlantError, match="actuator"):
        veh.set_faults([{"actuator": "motor_q", "kind": "lost", "at_s": 0.0}])


def test_slip_for_torque_inverts_the_tire():
    from plant import tire

    c = tire.coefficients(np.array([1.0]))[0]
    for tq in (-900.0, -50.0, 0.0, 300.0, 1200.0):
        s = vf.slip_for_torque(tq, 0.35, 0.03, 5000.0, c, -0.15, 0.15)
        fx, _ = tire.fx_fy(s, 0.03, 5000.0, c)
        assert fx * 0.35 == pytest.approx(tq, abs=1e-6)
    assert vf.slip_for_torque(1e6, 0.35, 0.0, 5000.0, c, -0.1, 0.1) == 0.1


SHORT_STEER = """
name = "{name}"
surface = "dry"
speed_kph = 80.0
duration_s = 1.6
[steering]
kind = "table"
t = [0.0, 0.3, 0.5, 1.6]
deg = [0.0, 0.0, 60.0, 60.0]
"""
SHORT_LOST = SHORT_STEER.format(name="short_lost") + """[[faults]]
at_s = 0.4
actuator = "motor_r"
kind = "lost"
"""


def _cost(x, B, v, Wv, Wu, ud):
    r = B @ x - v
    return 0.5 * r @ Wv @ r + 0.5 * (x - ud) @ Wu @ (x - ud)


@pytest.mark.parametrize("solver", ["active_set", "fixed_point"])
def test_lost_motor_matches_the_exact_reduced_problem(tmp_path, solver):
    """Once the flag is up the allocator solves the reduced problem: the rear wheels of a lost
    rear motor can brake but not drive (slip <= the freely rolling slip, 0). Rebuild that problem
    independently (B, v of the logged call, the Eq 92 box, the rear upper bounds at 0), solve it
    with ``exact``, and compare: the allocation error |Bu - v| and u (an exact allocator), or
    (``fixed_point``, which stops at its iteration cap on most calls of this maneuver, faults
    or not) the bounds and that no answer beats the optimum."""
    from allocators import AllocationProblem, get
    from allocators.layout import unpack
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    f = tmp_path / "lost.toml"
    f.write_text(SHORT_LOST)
    res = simulate(RunSpec(str(f), "proposed", solver, driver="python", record_problems=True))
    ts = res.timeseries
    delay = vf.load_fault_params().detection_delay_s
    exact = get("exact")()
    checked = 0
    for k, data in res.problems:
        t = ts["t"][k] - 1e-3  # the controller's step time (it sees step k-1's measurement)
        m, n, B, v, Wv, Wu, ud, lb, ub = (x.copy() if hasattr(x, "copy") else x
                                          for x in unpack(data))
        sb = np.array([ts[f"slip_bound_{w}"][k] for w in ("fl", "fr", "rl", "rr")])
        if t < 0.4 + delay + 2e-3:
            if t < 0.4 + delay - 2e-3:
                assert np.allclose(ub, sb)  # no flag yet: the Eq 92 box
            continue
        lb_r, ub_r = -sb.copy(), sb.copy()
        ub_r[2:] = 0.0  # the reduced problem: rear wheels cannot drive
        assert np.allclose(lb, lb_r, atol=1e-12) and np.allclose(ub, ub_r, atol=1e-12)
        p = AllocationProblem(B, v, Wv, Wu, lb_r, ub_r, ud)
        ue = exact.allocate(p).u
        u = np.array([ts[f"s_des_{w}"][k] for w in ("fl", "fr", "rl", "rr")])
        assert np.all(u[2:] <= 1e-9)
        err_e = np.linalg.norm(B @ ue - v)
        if solver == "active_set":
            assert ts["alloc_err"][k] == pytest.approx(err_e, rel=1e-5, abs=1e-6)
            assert np.allclose(u, ue, atol=1e-6)
        else:
            assert _cost(u, B, v, Wv, Wu, ud) >= _cost(ue, B, v, Wv, Wu, ud) * (1 - 1e-9)
        checked += 1
    assert checked > 500
    assert res.meta["faults"][0]["actuator"] == "motor_r"


def test_fault_kpis():
    from experiments.sim.fault_kpis import fault_kpis

    n = 100
    t = np.arange(n) * 1e-3
    z = np.zeros(n)
    ts = {"t": t, "delta": z, "Fx_des": np.full(n, 100.0), "Mz_des": np.full(n, 20.0),
          "alloc_err": np.full(n, 3.0)}
    for w in ("fl", "fr", "rl", "rr"):
        ts[f"Fx_{w}"] = np.full(n, 10.0)
        ts[f"Fy_{w}"] = z
    meta = {"a": 1.2, "b": 1.5, "track": 1.6,
            "faults": [{"at_s": 0.05, "actuator": "brake_fl", "kind": "lost", "value": None,
                        "until_s": None}]}
    k = fault_kpis(ts, meta)
    assert k["fault_fx_err_rms"] == pytest.approx(60.0)  # 100 - 4 x 10
    assert k["fault_mz_err_rms"] == pytest.approx(20.0)  # equal Fx left and right: Mz = 0
    assert k["fault_alloc_err_rms"] == pytest.approx(3.0)
    assert all(v is None for v in fault_kpis(ts, dict(meta, faults=[])).values())


def test_builtin_fault_maneuvers_stay_out_of_the_default_campaign():
    from experiments.sim.maneuvers import builtin_maneuvers, default_maneuvers

    d = default_maneuvers()
    for name in ("lane_change_dry_motor_r_lost", "j_turn_wet_brake_fl_stuck", "fishhook_dry",
                 "lane_change_dry_hub_motor_rl_stuck"):
        assert name in builtin_maneuvers() and name not in d
    assert load_maneuver("lane_change_dry_motor_r_lost").faults[0].kind == "lost"
    jf = load_maneuver("j_turn_wet_brake_fl_stuck").faults[0]
    assert (jf.actuator, jf.kind, jf.value) == ("brake_fl", "stuck", 0.0)
    assert len(d) == 9


def test_dataclass_fault_is_plain():
    f = load_maneuver("lane_change_dry_motor_r_lost").faults[0]
    assert dataclasses.asdict(f)["actuator"] == "motor_r"


SHORT_HUB_STUCK = SHORT_STEER.format(name="short_hub_stuck") + """[[faults]]
at_s = 0.4
actuator = "motor_rl"
kind = "stuck"
value = 1250.0
[[faults]]
at_s = 0.4
actuator = "motor_fr"
kind = "limited"
value = 100.0
"""


def test_hub_motor_faults_change_their_own_wheel_only(tmp_path):
    """The hub car (no differential), vsc/faults.py item 3. The front-right motor limited to
    100 N m leaves its wheel the torques [-100 - Tb_max, 100], so once the flag is up that
    wheel's upper slip bound is the tire's steady slip of 100 N m (Fx r_w = T), far inside the
    Eq 92 box, the lower one unchanged (the brake). The rear-left motor stuck at 1250 N m (the
    Pd18's peak) soon exceeds what the unloading inner rear tire can hold, so its upper bound
    returns to the Eq 92 box's, and its own brake takes the excess over the demand. The other wheels keep their
    box, and the car tracks its yaw rate where the uncontrolled one spins."""
    from allocators.layout import unpack
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    f = tmp_path / "hub.toml"
    f.write_text(SHORT_HUB_STUCK)
    res = simulate(RunSpec(str(f), "proposed", "active_set", driver="python", record_problems=True,
                           powertrain="hub"))
    ts = res.timeseries
    delay = vf.load_fault_params().detection_delay_s
    checked = 0
    for k, data in res.problems:
        t = ts["t"][k] - 1e-3
        if t < 0.4 + delay + 2e-3:
            continue
        _, _, _, _, _, _, _, lb, ub = unpack(data)
        sb = np.array([ts[f"slip_bound_{w}"][k] for w in ("fl", "fr", "rl", "rr")])
        keep = [0, 3]
        assert np.allclose(ub[keep], sb[keep]) and np.allclose(lb[keep], -sb[keep])
        assert 0.0 < ub[1] < 0.2 * sb[1] and lb[1] == pytest.approx(-sb[1])
        # the stuck wheel: at most the slip of 1250 N m, the box's end once the tire cannot
        # hold it; its brake keeps the low end
        assert 0.0 < ub[2] <= sb[2] and lb[2] == pytest.approx(-sb[2])
        checked += 1
    assert checked > 500
    late = ts["t"] > 0.405
    assert np.all(ts["T_em_rl"][late] == 1250.0)
    assert np.all(np.abs(ts["T_em_fr"][late]) <= 100.0)
    assert np.median(ts["T_ehb_rl"][ts["t"] > 0.6]) > 500.0  # the brake takes the stuck torque
    blind = simulate(RunSpec(str(f), "none", powertrain="hub")).timeseries
    err = np.abs(ts["r"] - ts["r_des"])[ts["t"] > 0.5].max()
    err_none = np.abs(blind["r"] - blind["r_des"])[blind["t"] > 0.5].max()
    assert err < 0.7 * err_none  # 0.058 against 0.104 rad/s (1.6 s: before the blind car spins)


def _every_allocator() -> list:
    from allocators import available

    return [pytest.param(n, marks=pytest.mark.slow) if n.startswith("cvxpygen") else n
            for n in sorted(set(available()) - {"wheel_select"})]


@pytest.mark.parametrize("solver", _every_allocator())
def test_every_allocator_under_a_lost_motor_with_the_roll_row(tmp_path, solver):
    """Issue 17's studies for every registered allocator (plugins register the same way): the
    rear motor lost (its wheels' upper slip bounds collapse to 0 once the flag is up) with the
    roll row on (m = 3; ltr_max low so the row acts on this short run). Every answer the loop
    uses keeps the collapsed box, and the fault KPIs are defined."""
    from pathlib import Path

    import vsc
    from experiments.sim.kpis import compute_kpis
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    src = (Path(vsc.__file__).parent / "data" / "vsc.toml").read_text()
    vf_ = tmp_path / "vsc.toml"
    vf_.write_text(src.replace("roll_row = false", "roll_row = true").replace(
        "ltr_max = 0.8 ", "ltr_max = 0.3 "))
    f = tmp_path / "lost.toml"
    f.write_text(SHORT_LOST)
    r = simulate(RunSpec(str(f), "proposed", solver, vsc_file=str(vf_), exact_gap=False))
    ts = r.timeseries
    assert np.isfinite(ts["r"]).all() and (ts["alloc_status"] != "").all()
    assert not ts["alloc_fallback"].all()
    after = ts["t"] > 0.4 + vf.load_fault_params().detection_delay_s + 2e-3
    for w in ("rl", "rr"):
        assert np.all(ts[f"s_des_{w}"][after] <= 1e-6)
    k = compute_kpis(ts, r.meta)
    assert k["fault_mz_err_rms"] is not None and np.isfinite(k["fault_mz_err_rms"])


def test_fallback_keeps_the_box_a_fault_collapsed(tmp_path):
    """The fallback rule (a failed allocation: the last slips, clipped into the box) clips to
    the problem's box, the one a flagged fault collapsed, not the symmetric Eq 92 box: before,
    a hub motor limited to 100 N m kept the slip asked before the flag (the box's top) on every
    failed call after it. A plugin answers with the top of the box until the flag is up, then
    fails on every call."""
    from allocators import AllocationError, AllocationResult, Allocator, Status, register
    from allocators.layout import unpack
    from allocators.registry import REGISTRY
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    class TopThenFail(Allocator):
        description = "test: the box's top until the box collapses, then failures"
        top: float | None = None

        def _solve(self, p):
            if self.top is not None and p.ub[1] < 0.5 * self.top:
                raise AllocationError("test_top_then_fail: rejected")
            self.top = float(p.ub[1])
            return AllocationResult(u=p.ub.copy(), status=Status.OPTIMAL)

    register("test_top_then_fail")(TopThenFail)
    f = tmp_path / "hub.toml"
    f.write_text(SHORT_HUB_STUCK)
    try:
        res = simulate(RunSpec(str(f), "proposed", "test_top_then_fail", driver="python",
                               record_problems=True, powertrain="hub", exact_gap=False))
    finally:
        REGISTRY.entries.pop("test_top_then_fail", None)
    ts = res.timeseries
    checked = 0
    for k, data in res.problems:
        if not ts["alloc_fallback"][k]:
            continue
        _, _, _, _, _, _, _, lb, ub = unpack(data)
        u = np.array([ts[f"s_des_{w}"][k] for w in ("fl", "fr", "rl", "rr")])
        assert np.all(u >= lb - 1e-12) and np.all(u <= ub + 1e-12)
        checked += 1
    assert checked > 500  # every call after the flag fell back


def _dist_params():
    from vsc.distributor import TorqueDistributor
    from vsc.params import DistributorParams, load

    return TorqueDistributor(load(DistributorParams))._p


def test_fault_redistribution_keeps_the_healthy_brakes_rate_limit():
    """The rear motor lost with the rear wheels asked to brake: the brakes take over, but a
    healthy brake's command still moves at most rate_ehb dt a step (Section 5.3.5); before, the
    redistribution jumped them to the full trim in one step."""
    from vsc.distributor import distributor_kernel

    p, dt = _dist_params(), 1e-3
    inp = np.zeros(2 * vf.N_ACT)
    inp[vf.A_MOTOR_R] = vf.K_LOST
    prev = np.zeros(10)
    x = prev.copy()
    t_des = np.array([0.0, 0.0, -1500.0, -1500.0])
    lim = np.array([-300.0, 300.0, -300.0, 300.0])
    w_em = np.array([300.0, 300.0])
    out = np.zeros(6)
    distributor_kernel(p, x, t_des, lim, w_em, dt, out)
    vf.fault_distribute_kernel(inp, 0, p, t_des, lim, w_em, dt, prev, out, x)
    db = p[9] * dt
    assert out[1] == 0.0  # the lost motor
    assert np.all(np.abs(out[2:] - prev[2:6]) <= db + 1e-9)
    assert out[4] == pytest.approx(db) and out[5] == pytest.approx(db)  # ramping up
    assert np.array_equal(x[:6], out)


def test_fault_redistribution_keeps_the_battery_window():
    """A lost front-left brake: the front motor gives the faulty wheel its tractive demand
    itself, and that torque stays inside the battery's discharge limit at a high motor speed."""
    p, dt = _dist_params(), 1e-3
    inp = np.zeros(2 * vf.N_ACT)
    inp[vf.A_BRAKE0 + 0] = vf.K_LOST
    t_des = np.array([1200.0, 0.0, 0.0, 0.0])  # 281 N m at the shaft (i 9, eta 0.95)
    lim = np.array([-300.0, 300.0, -300.0, 300.0])
    w_em = np.array([900.0, 0.0])  # rad/s: 300 N m would draw about 290 kW
    prev = np.zeros(10)
    prev[0] = 225.0  # near the answer: the rate limit (10 N m a step) is not what binds
    out = np.array([300.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    vf.fault_distribute_kernel(inp, 0, p, t_des, lim, w_em, dt, prev, out, np.zeros(10))
    p_drawn = out[0] * w_em[0] / p[4]
    assert p_drawn == pytest.approx(p[5], rel=1e-12)  # at the window's edge, not beyond
    assert out[2] == 0.0  # the lost brake
