"""Stock supervisory logic: Eq 60, Table 1 wheel selection, torque intervention (Section 2.4)."""

import numpy as np
import pytest

from vsc.params import NominalVehicle, StockParams, load
from vsc.stock import TorqueIntervention, brake_wheel_selection, hybrid_motor_torque

VEH = load(NominalVehicle)
SP = load(StockParams)
FL, FR, RL, RR = range(4)


def yaw_moment_of_brakes(tb):
    """Mz = sum(-y_i Fx_i), Fx_i = -T_i / r_w, y = +t/2 (left), -t/2 (right); steer ignored."""
    y = np.array([1, -1, 1, -1]) * VEH.track / 2
    return float(np.sum(-y * (-tb / VEH.r_w)))


def test_eq60():
    assert hybrid_motor_torque(1.0, 0.0, 250.0, -200.0) == 250.0
    assert hybrid_motor_torque(0.0, 0.5, 250.0, -200.0) == -100.0
    assert hybrid_motor_torque(0.4, 0.2, 250.0, -200.0) == pytest.approx(0.4 * 250 - 0.2 * 200)
    assert hybrid_motor_torque(1.5, -1.0, 250.0, -200.0) == 250.0  # pedals clipped to 0..1


@pytest.mark.parametrize(
    "m_corr, turn, wheel",
    [(-1000.0, 1.0, FR),   # left turn, oversteer: outer front
     (1000.0, 1.0, RL),    # left turn, understeer: inner rear
     (1000.0, -1.0, FL),   # right turn, oversteer: outer front
     (-1000.0, -1.0, RR),  # right turn, understeer: inner rear
     (500.0, 0.0, FL), (-500.0, 0.0, FR)],
)
def test_wheel_selection_table1(m_corr, turn, wheel):
    tb = brake_wheel_selection(m_corr, turn, VEH.track, VEH.r_w)
    assert np.count_nonzero(tb) == 1 and tb[wheel] > 0
    assert yaw_moment_of_brakes(tb) == pytest.approx(m_corr)
    assert np.all(brake_wheel_selection(0.0, 1.0, VEH.track, VEH.r_w) == 0.0)


def test_braking_left_wheels_gives_positive_yaw_moment():
    assert yaw_moment_of_brakes(np.array([100.0, 0, 100.0, 0])) > 0


def test_torque_intervention_cuts_and_recovers():
    ti = TorqueIntervention(SP, dt=1e-3)
    assert ti.step(200.0, 0.01, 0.1) == 200.0 and not ti.active
    n_cut = int(round(SP.cut_time / 1e-3))
    for _ in range(n_cut):
        t = ti.step(200.0, -0.2, 0.1)
    assert t == pytest.approx(0.0, abs=1e-9) and ti.active
    assert ti.step(-150.0, -0.2, 0.1) == -150.0  # braking torque is never cut
    for _ in range(int(SP.recover_time / 1e-3 / 2)):
        t = ti.step(200.0, 0.0, 0.1)
    assert t == pytest.approx(100.0, rel=0.02)
    for _ in range(int(SP.recover_time / 1e-3)):
        t = ti.step(200.0, 0.0, 0.1)
    assert t == 200.0 and ti.gain == 1.0
    ti.step(200.0, 1.0, 0.1)
    ti.reset()
    assert ti.gain == 1.0


def _hybrid_inputs(brake: float, t_em_min: float = -200.0):
    from vsc import controllers as vc

    inp = np.zeros(vc.N_IN)
    inp[vc.I_VX] = 25.0
    inp[vc.I_MU:vc.I_MU + 4] = 1.0
    inp[vc.I_FZ:vc.I_FZ + 4] = 5000.0
    inp[vc.I_V:vc.I_V + 4] = 25.0
    inp[vc.I_TMINF] = inp[vc.I_TMINR] = t_em_min
    inp[vc.I_TMAXF] = inp[vc.I_TMAXR] = 250.0
    inp[vc.I_BRK] = brake
    inp[vc.I_VTGT] = 25.0
    return inp


def _none(blend: str = "envelope"):
    import dataclasses

    from vsc import owners as vo
    from vsc import params as vp

    blocks = vp.load_all()
    blocks["stock"] = dataclasses.replace(blocks["stock"], brake_blend=blend)
    return vo.NoVSC(load(NominalVehicle), blocks, "hybrid")


def test_hybrid_brake_pedal_is_blended_not_doubled():
    """Section 4.2: the driver's braking command is met by the motors *instead of* another
    actuator: motor regeneration plus friction equals the pedal's demand (formerly Eq 60's
    regeneration came on top of the full friction pedal)."""
    from vsc.pedals import pedal_brakes_kernel

    ctl = _none()
    i_f, i_r = ctl.bp.i_f, ctl.bp.i_r
    for brake, tmin in ((0.2, -200.0), (0.6, -200.0), (0.6, -40.0)):
        inp = _hybrid_inputs(brake, tmin)
        ctl.reset(inp)
        out = ctl.step(inp)
        demand = np.zeros(4)
        pedal_brakes_kernel(brake, ctl._bp, inp[6:10], inp[6:10], demand)
        wheel_regen = -(out.T_em_f * i_f + out.T_em_r * i_r)
        assert wheel_regen + out.T_ehb.sum() == pytest.approx(demand.sum(), rel=1e-12)
        # the motors take what their envelope allows, friction the rest
        assert wheel_regen == pytest.approx(min(demand[:2].sum(), -tmin * i_f)
                                            + min(demand[2:].sum(), -tmin * i_r))
        assert np.all(out.T_ehb >= 0.0)
    # a light pedal is met by regeneration alone
    inp = _hybrid_inputs(0.2)
    ctl.reset(inp)
    assert np.all(ctl.step(inp).T_ehb == 0.0)


def test_brake_blend_readings():
    from vsc.pedals import pedal_brakes_kernel

    inp = _hybrid_inputs(0.4)
    demand = np.zeros(4)
    old = _none("none")
    pedal_brakes_kernel(0.4, old._bp, inp[6:10], inp[6:10], demand)
    old.reset(inp)
    out = old.step(inp)  # the former double braking: full friction and Eq 60 on top
    np.testing.assert_allclose(out.T_ehb, demand)
    assert out.T_em_f == pytest.approx(0.4 * -200.0)
    eq60 = _none("eq60")
    eq60.reset(inp)
    out = eq60.step(inp)  # Eq 60 motors, friction the rest
    assert out.T_em_f == pytest.approx(0.4 * -200.0)
    assert out.T_ehb[:2].sum() == pytest.approx(demand[:2].sum() - 0.4 * 200.0 * eq60.bp.i_f)


def test_regeneration_blends_out_while_the_abs_acts():
    ctl = _none()
    inp = _hybrid_inputs(0.6)
    ctl.reset(inp)
    ctl.slip_limits.x_abs[4] = 1.0  # fl under ABS control: no regeneration on the front axle
    ctl.slip_limits.x_abs[0] = 1e4
    out = ctl.step(inp)
    assert out.T_em_f == 0.0 and out.T_em_r < 0.0
    # a rear wheel near lock on regeneration alone (no friction demand, so no ABS cycle yet):
    # the rear motor stops regenerating, and stays off until the pedal is released
    inp = _hybrid_inputs(0.2)
    ctl.reset(inp)
    assert ctl.step(inp).T_em_r < 0.0
    inp[vc_I_S() + 3] = -0.3
    assert ctl.step(inp).T_em_r == 0.0
    inp[vc_I_S() + 3] = 0.0
    assert ctl.step(inp).T_em_r == 0.0  # latched
    inp[vc_I_BRK()] = 0.0
    ctl.step(inp)
    inp[vc_I_BRK()] = 0.2
    assert ctl.step(inp).T_em_r < 0.0


def vc_I_S():
    from vsc import controllers as vc

    return vc.I_S


def vc_I_BRK():
    from vsc import controllers as vc

    return vc.I_BRK


def test_stock_first_call_is_warmed_up_not_a_deadline_miss(tmp_path, monkeypatch):
    """On a cold numba cache the stock VSC's first wheel_select call compiled inside the run
    and showed as a deadline miss in a fresh install's first campaign; the controller now makes
    one untimed warm-up call in reset, as the proposed VSC does."""
    import time

    from allocators.wheel_select import WheelSelect
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    inner = WheelSelect.allocate
    seen: set[int] = set()

    def slow_first(self, p):  # stands in for compilation on the instance's first call
        if id(self) not in seen:
            seen.add(id(self))
            time.sleep(0.08)
        return inner(self, p)

    monkeypatch.setattr(WheelSelect, "allocate", slow_first)
    f = tmp_path / "turn.toml"
    f.write_text('name = "turn"\nsurface = "wet"\nspeed_kph = 90.0\nduration_s = 2.0\n'
                 '[steering]\nkind = "table"\nt = [0.0, 0.5, 0.7, 2.0]\ndeg = [0.0, 0.0, 60.0, 60.0]\n')
    res = simulate(RunSpec(str(f), "fuzzy1", None, "conventional", exact_gap=False))
    g = res.meta["alloc_guard"]
    assert g["calls"] > 10  # the VSC did act
    assert g["deadline_misses"] == 0
