"""The hub powertrain (issue 17): four in-wheel motors on the battery, no differential.

Physics of the plant (plant/hub.py, plant/vehicle.py's MODE_HUB), the distributor's per-wheel
mapping (vsc/distributor.py), torque vectoring, and the closed loop with every allocator.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant import motor as mot
from plant.hub import hub_clip, hub_vehicle_params, load_hub
from plant.params import load_vehicle, pack
from plant.state import C_TDRV, MI, N_CMD
from plant.vehicle import Vehicle

WHEELS = ("fl", "fr", "rl", "rr")


@pytest.fixture(scope="module")
def hub():
    return load_hub()


def test_hub_rating_and_body(hub):
    r, mp = hub
    assert (r.t_max, r.p_max, r.mass) == (1250.0, 80000.0, 36.0)  # Protean Pd18 ([hub])
    assert mp.t_max == r.t_max and mp.omega_max == r.omega_max and mp.tau == r.tau
    base = load_vehicle()
    vp = hub_vehicle_params(base, r)
    assert vp.chassis.unsprung_mass == pytest.approx(base.chassis.unsprung_mass + 4 * r.mass)
    assert vp.wheel.I_w == pytest.approx(base.wheel.I_w + r.I_rotor)
    assert vp.chassis.mass == pytest.approx(base.chassis.mass - r.m_removed + 4 * r.mass)
    veh = Vehicle(powertrain="hub")
    assert veh.params.wheel.I_w == vp.wheel.I_w  # the plant runs the hub car's body
    assert "drive_f" not in veh.components and "hub" in veh.components


def _run(veh: Vehicle, torques: np.ndarray, n: int) -> np.ndarray:
    cmd = np.zeros((n, N_CMD))
    cmd[:, C_TDRV:C_TDRV + 4] = torques
    return veh.run(cmd)


@pytest.mark.parametrize("wheel", range(4))
def test_a_motor_torque_reaches_only_its_wheel(wheel):
    """No differential: a torque on one motor drives that wheel (the whole torque reaches it
    after the Eq 18 lag) and no other; compared with the same run without torque."""
    n = 200
    base = Vehicle(powertrain="hub")
    base.reset(speed=15.0)
    y0 = _run(base, np.zeros(4), n)
    veh = Vehicle(powertrain="hub")
    veh.reset(speed=15.0)
    t = np.zeros(4)
    t[wheel] = 600.0
    y = _run(veh, t, n)
    last = y[-1]
    assert last[MI[f"T_em_{WHEELS[wheel]}"]] == pytest.approx(600.0, rel=1e-6)
    assert last[MI[f"T_hs_{WHEELS[wheel]}"]] == pytest.approx(600.0, rel=1e-6)  # on the wheel
    # the driven wheel spins faster than the road (drive slip); the others roll free (the car
    # they roll with speeds up: their slip, not their speed, tells)
    ds = [last[MI[f"s_{w}"]] - y0[-1][MI[f"s_{w}"]] for w in WHEELS]
    for j in range(4):
        if j == wheel:
            continue
        assert last[MI[f"T_em_{WHEELS[j]}"]] == 0.0 and last[MI[f"T_hs_{WHEELS[j]}"]] == 0.0
        assert abs(ds[j]) < 0.02 * ds[wheel], (j, ds)
    assert ds[wheel] > 0.005
    # one motor driving one side makes a yaw moment: left wheels (fl, rl) turn the car right
    r = last[MI["r"]]
    assert (r < 0) if wheel in (0, 2) else (r > 0)


def test_energy_balance_four_motors():
    """Four motors driving then regenerating (front and rear different), drag and rolling
    resistance off, no brakes: (1) the battery's terminal energy e_batt is the sum of the four
    inverters' power plus the accessories, step by step (Eq 14-17); (2) each motor's losses
    (electrical minus mechanical power) are >= 0, regenerating too; (3) the motors' mechanical
    work goes into the kinetic energy of the car and its wheels (with the rotors) and the
    tire slip losses: residual < 0.1 % of the work."""
    vp = load_vehicle().replace(chassis={"drag_on": 0.0, "rr_on": 0.0})
    veh = Vehicle(vp, powertrain="hub")
    veh.reset(speed=20.0, soc=0.6)
    dt = veh.dt
    prof = np.zeros((3000, 4))
    prof[:1500] = (500.0, 500.0, 900.0, 900.0)
    prof[1500:] = (-700.0, -700.0, -300.0, -300.0)
    y = _run(veh, prof, prof.shape[0])
    col = {n: y[:, MI[n]] for n in MI}
    vb = col["V_batt"]
    p_inv = sum(col[f"I_inv_{w}"] for w in WHEELS) * vb
    p_acc = veh.components["battery"].p_acc
    assert np.allclose(col["P_batt"], p_inv + p_acc, rtol=1e-9, atol=1e-6)
    # e_batt: the trapezoidal rule of P_batt over the steps (the first step from the reset state)
    e = np.cumsum(0.5 * dt * (np.concatenate(([col["P_batt"][0]], col["P_batt"][:-1]))
                              + col["P_batt"]))
    assert np.allclose(col["e_batt"][1:] - col["e_batt"][0], e[1:] - e[0], rtol=1e-3, atol=50.0)
    # motor losses >= 0 in both directions
    mp = pack(veh.components["motor_f"])
    mech = np.zeros_like(vb)
    for w in WHEELS:
        t, om = col[f"T_em_{w}"], col[f"omega_{w}"]
        pm = t * om
        pe = col[f"I_inv_{w}"] * vb
        assert np.all(pe - pm >= -1e-6 * np.maximum(1.0, np.abs(pm)))
        assert abs(pe[-1] - mot.motor_electrical_power(om[-1], t[-1], mp)) < 1e-6 * max(1.0, abs(pe[-1]))
        mech += pm
    assert np.any(mech > 1e4) and np.any(mech < -1e4)  # drove and regenerated
    w_m = np.sum(mech) * dt  # rectangle rule on 1 ms steps; the torques move slowly
    M = veh.params.chassis.mass
    iw = veh.params.wheel.I_w
    izz = veh.params.chassis.Izz

    def ke(k: int) -> float:
        om = np.array([col[f"omega_{w}"][k] for w in WHEELS])
        return (0.5 * M * (col["vx"][k] ** 2 + col["vy"][k] ** 2) + 0.5 * izz * col["r"][k] ** 2
                + 0.5 * iw * float(om @ om))

    d_ke = ke(len(vb) - 1) - ke(0)
    d_tire = col["e_tire"][-1] - col["e_tire"][0]
    assert col["e_brake"][-1] < 1.0
    work = np.sum(np.abs(mech)) * dt
    assert abs(w_m - d_ke - d_tire) < 1e-3 * work, (w_m, d_ke, d_tire)


def test_hub_clip_battery_window_keeps_the_vectoring_split(hub):
    _r, mp = hub
    pk = pack(mp)
    om = np.full(4, 50.0)
    out = np.zeros(4)
    req = np.array([1250.0, 1250.0, 1250.0, 1250.0])
    hub_clip(req, om, -1e5, 1e5, pk, pk, out)  # 4 x 62.5 kW mechanical > 100 kW
    pe = sum(mot.motor_electrical_power(om[i], out[i], pk) for i in range(4))
    assert pe <= 1e5 + 1.0 and pe > 0.99e5
    assert np.allclose(out, out[0])
    # one side regenerating, the other driving: only the drawing side is scaled
    req = np.array([-600.0, 1250.0, -600.0, 1250.0])  # ~ +132 kW and -55 kW electrical
    hub_clip(req, om, -1e5, 5e4, pk, pk, out)
    assert out[0] == -600.0 and out[2] == -600.0 and 0 < out[1] < 1250.0


# --- torque vectoring -----------------------------------------------------------------------

def test_distributor_maps_each_wheel_to_its_own_motor():
    from vsc import params as vp
    from vsc.distributor import TorqueDistributor

    d = TorqueDistributor(vp.load_all()["distributor"], 1e-3)
    demand = np.array([-400.0, 400.0, -300.0, 300.0])  # a pure yaw moment, zero net force
    for _ in range(50):  # past the rate limit
        tm, tb = d.step_hub(demand, -1250.0, 1250.0, -1250.0, 1250.0, np.full(4, 60.0))
    assert np.allclose(tm, demand) and np.all(tb == 0.0)  # the motors alone, opposite signs
    assert abs(tm.sum()) < 1e-9
    # beyond the regenerative envelope the brake makes the rest
    for _ in range(200):
        tm, tb = d.step_hub(np.array([-2000.0, 0.0, 0.0, 0.0]), -1250.0, 1250.0, -1250.0,
                            1250.0, np.full(4, 60.0))
    assert tm[0] == -1250.0 and tb[0] == pytest.approx(750.0) and np.all(tb[1:] == 0.0)


def test_pure_yaw_moment_demand_gives_opposite_motor_torques():
    """The proposed VSC's allocation of a pure yaw moment (Fx = 0) asks opposite slips left and
    right; on the hub car each wheel's torque goes to its own motor, so the motors vector
    torque (one side driving, the other regenerating, no brake) and the net force stays ~0."""
    from allocators import AllocationProblem, get
    from plant import tire
    from vsc.allocation_step import allocation_terms, load_allocation_params

    ap = load_allocation_params()
    from vsc.allocation_step import AllocationStep

    vpar = load_vehicle()
    sa = AllocationStep(ap, vpar.chassis.a, vpar.chassis.wheelbase - vpar.chassis.a,
                        vpar.chassis.track)
    coef = tire.coefficients_nb(np.ones(4), tire.surface_table())
    fz = np.full(4, 5400.0)
    B = np.zeros((2, 4))
    v0 = np.zeros(2)
    allocation_terms(np.zeros(4), np.zeros(4), fz, coef, 0.0, sa.xw, sa.yw, B, v0)
    p = AllocationProblem(B, np.array([0.0, 3000.0]), sa.Wv, sa.Wu, -np.full(4, 0.1),
                          np.full(4, 0.1))
    u = get("active_set")().allocate(p).u
    assert u[0] < 0 < u[1] and u[2] < 0 < u[3]  # left braking, right driving (ISO: +Mz left)
    assert abs(B[0] @ u) < 1e-6 * np.abs(B[0] * u).sum() + 1.0
    # the plant: those opposite motor torques yaw the car and leave its speed alone
    veh = Vehicle(powertrain="hub")
    veh.reset(speed=20.0)
    coast = _run(veh, np.zeros(4), 500)[-1]  # drag and rolling resistance alone
    veh.reset(speed=20.0)
    t = np.array([-500.0, 500.0, -500.0, 500.0])
    y = _run(veh, t, 500)
    fx = sum(y[-1][MI[f"Fx_{w}"]] for w in WHEELS)
    assert abs(fx) < 0.05 * sum(abs(y[-1][MI[f"Fx_{w}"]]) for w in WHEELS)
    assert y[-1][MI["r"]] > math.radians(1.0)  # turning left
    # the speed: what coasting loses, and the turn's share (vx' = sum Fx / M + vy r): 0.03 m/s
    assert abs(y[-1][MI["vx"]] - coast[MI["vx"]]) < 0.05
    assert y[-1][MI["e_brake"]] == 0.0


def test_default_comparison_has_proposed_at_hub_beside_hybrid():
    from experiments.harness import default_specs, impossible
    from experiments.sim.spec import RunSpec

    specs = default_specs(["lane_change_dry"], ["active_set", "fixed_point"], None, None)
    hub = [s for s in specs if s.powertrain == "hub"]
    assert {(s.controller, s.solver) for s in hub} == {("proposed", "active_set"),
                                                       ("proposed", "fixed_point")}
    assert all(impossible(s) is None for s in hub)
    assert impossible(RunSpec("lane_change_dry", "stock", None, "hub")) is None
    assert "electric powertrain" in impossible(RunSpec("lane_change_dry", "proposed", None,
                                                       "conventional"))


# --- the closed loop -------------------------------------------------------------------------

def _kernel_allocators() -> list[str]:
    from allocators.kernels import KERNEL_CODES

    return sorted(set(KERNEL_CODES) - {"wheel_select"})


@pytest.mark.parametrize("solver", _kernel_allocators())
def test_every_in_house_allocator_drives_the_hub_car_through_the_dry_lane_change(solver):
    from experiments.sim.kpis import compute_kpis
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    r = simulate(RunSpec("lane_change_dry", "proposed", solver, powertrain="hub"))
    ts = r.timeseries
    k = compute_kpis(ts, r.meta)
    assert k["completed"] if "completed" in k else True
    assert np.isfinite(ts["r"]).all() and (ts["alloc_status"] != "").all()
    tm = np.stack([ts[f"T_em_{w}"] for w in WHEELS])
    assert np.abs(tm).max() > 100.0  # the motors work
    # torque vectoring: some step drives one side's motor and regenerates the other's
    left, right = tm[0] + tm[2], tm[1] + tm[3]
    assert np.any((left * right < 0) & (np.minimum(abs(left), abs(right)) > 50.0))
    assert abs(k["beta_max_deg"]) < 10.0


SHORT_DRY = """
name = "short_dry_lane_change"
surface = "dry"
speed_kph = 90.0       # chosen: as the built-in dry lane change
duration_s = 0.8       # chosen: through the first steer (a short run per external allocator)
steering_ratio = 18.0
[steering]
kind = "table"         # the built-in's steer, 2 s earlier
t   = [0.0, 0.1, 0.27, 0.44, 0.77, 0.8]
deg = [0.0, 0.0, 90.0, 90.0, -90.0, -90.0]
"""


def _external_allocators() -> list:
    from allocators import available

    names = sorted(set(available()) - set(_kernel_allocators()) - {"wheel_select"})
    # the cvxpygen ones generate and compile C code first (the suite's "slow" marker)
    return [pytest.param(n, marks=pytest.mark.slow) if n.startswith("cvxpygen") else n
            for n in names]


@pytest.mark.parametrize("solver", _external_allocators())
def test_every_other_allocator_drives_the_hub_car(tmp_path, solver):
    """The allocators outside the compiled kernels (external solvers, C builds) on the hub car,
    Python driver, the first steer of a dry lane change: the allocation problem is the
    hybrid's (the powertrain changes only what the distributor does with the slips)."""
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    f = tmp_path / "short_dry.toml"
    f.write_text(SHORT_DRY)
    r = simulate(RunSpec(str(f), "proposed", solver, powertrain="hub", exact_gap=False))
    ts = r.timeseries
    assert np.isfinite(ts["r"]).all()
    assert (ts["alloc_status"] != "").all() and not ts["alloc_fallback"].all()
    assert np.abs(np.stack([ts[f"T_em_{w}"] for w in WHEELS])).max() > 50.0


def test_vectoring_figure_and_labels():
    """The torque-vectoring figure of a hub run, and the hub run's legend name and colour
    beside the same allocator on the hybrid."""
    from experiments.api import simulate
    from experiments.reporting.figures import Run, display_name, vectoring_figure

    res = simulate("lane_change_dry", "proposed", "active_set", powertrain="hub")
    fig = vectoring_figure(res)
    axes = fig.get_axes()
    assert len(axes) == 3
    left = np.asarray(res.timeseries["T_em_fl"]) + np.asarray(res.timeseries["T_em_rl"])
    right = np.asarray(res.timeseries["T_em_fr"]) + np.asarray(res.timeseries["T_em_rr"])
    assert np.any(left * right < -1e4)  # one side drives while the other regenerates
    hub = Run("lane_change_dry", "proposed", "active_set", "hub", res.run.path)
    hyb = Run("lane_change_dry", "proposed", "active_set", "hybrid", res.run.path)
    assert display_name(hub) == "Proposed, active set, hub motors"
    assert display_name(hyb) == "Proposed, active set"
    assert hub.color() != hyb.color()


def test_tcs_cuts_the_spinning_wheels_own_motor():
    """none on the hub car, full accelerator, the front-left wheel spinning (slip 0.3) and the
    others gripping: the TCS's brake torque on that wheel comes off its own motor first (the
    friction brake only for what is left), so it gets less motor torque than its axle partner;
    the rear motors are untouched."""
    from vsc import controllers as vc
    from vsc import owners as vo
    from vsc import params as vp

    blocks = vp.load_all()
    nominal = vo.nominal_from({"r_w": 0.35})
    ctrl = vo.NoVSC(nominal, blocks, "hub")
    inp = np.zeros(vc.N_IN)
    inp[vc.I_VX] = 20.0
    for i in range(4):
        inp[vc.I_V + i] = 20.0
        inp[vc.I_OM + i] = 20.0 / 0.35
        inp[vc.I_MU + i] = 1.0
        inp[vc.I_FZ + i] = 5000.0
        inp[vc.I_THS + i] = 1000.0
    inp[vc.I_S] = 0.3
    inp[vc.I_OM] *= 1.3
    inp[vc.I_TMINF] = inp[vc.I_TMINR] = -1250.0
    inp[vc.I_TMAXF] = inp[vc.I_TMAXR] = 1250.0
    inp[vc.I_ACC] = 1.0
    inp[vc.I_VTGT] = np.nan
    ctrl.reset(inp)
    for _ in range(20):
        o = ctrl.step(inp)
    assert o.T_hub[0] < o.T_hub[1] - 100.0  # the spinning wheel's motor is cut harder
    assert o.T_hub[2] == o.T_hub[3] == pytest.approx(1250.0)  # rear: full accelerator
    # the motor is cut first; the friction brake only takes what is left past zero motor torque
    assert o.T_hub[0] == 0.0 or o.T_ehb[0] == 0.0
    assert o.T_ehb[2] == o.T_ehb[3] == 0.0 and o.T_em_f == 0.0 and o.T_em_r == 0.0
