"""Reference generator: Eq 4 (ISO form), Eq 5 saturation, Eq 7, the k_us rule, Eq 63."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from vsc.params import (
    DesiredSpeedParams,
    NominalVehicle,
    ParameterError,
    ReferenceParams,
    data_path,
    load,
)
from vsc.reference import (
    DesiredSpeed,
    ReferenceGenerator,
    UndersteerAdaptation,
    YawReference,
    beta_max,
    beta_max_kernel,
    eq4_coefficients,
)

VEH = load(NominalVehicle)
REF = load(ReferenceParams)
SPD = load(DesiredSpeedParams)


def run(y: YawReference, delta: float, vx: float, mu: float, n: int, k_us=None):
    out = None
    for _ in range(n):
        out = y.step(delta, vx, mu, k_us)
    return out


@pytest.mark.parametrize("mode", ["eq4", "first_order", "static"])
def test_left_steer_gives_positive_yaw_rate(mode):
    y = YawReference(dataclasses.replace(REF, mode=mode), VEH)
    r, _ = run(y, 0.01, 20.0, 1.0, 2000)
    assert r > 0
    y.reset()
    r, _ = run(y, -0.01, 20.0, 1.0, 2000)
    assert r < 0


@pytest.mark.parametrize("mode", ["eq4", "first_order", "static"])
@pytest.mark.parametrize("k_us", [0.0, 0.0025, 0.01])
def test_steady_state_gain(mode, k_us):
    y = YawReference(dataclasses.replace(REF, mode=mode), VEH)
    v, delta = 22.0, 0.004
    l = VEH.a + VEH.b
    r, rdot = run(y, delta, v, 1.0, 4000, k_us)
    expected = v / (l + k_us * v * v) * delta  # Eq 4 at s = 0
    assert r == pytest.approx(expected, rel=1e-6)
    assert abs(rdot) < 1e-6
    assert y.steady_state_gain(v, k_us) == pytest.approx(v / (l + k_us * v * v))
    if k_us == 0.0:
        assert r == pytest.approx(v / l * delta, rel=1e-6)  # kinematic (neutral) value


def test_eq4_matches_state_space_bicycle_at_natural_understeer():
    """Eq 4 with k_us = the bicycle's own gradient is Eq 2: compare with Eq A.9 (ISO)."""
    m, iz, a, b = VEH.m0, VEH.izz0, VEH.a, VEH.b
    cf, cr = REF.c_f, REF.c_r
    l = a + b
    y = YawReference(REF, VEH)
    for v in (8.0, 25.0, 40.0):
        k_nat = m / l * (b / (2 * cf) - a / (2 * cr))
        A = np.array([
            [-2 * (cf + cr) / (m * v), -2 * (a * cf - b * cr) / (m * v) - v],
            [-2 * (a * cf - b * cr) / (iz * v), -2 * (a * a * cf + b * b * cr) / (iz * v)],
        ])
        B = np.array([2 * cf / m, 2 * a * cf / iz])
        b1, b0, a2, a1, a0 = eq4_coefficients(y._p, v, k_nat)
        for w in (0.0, 0.5, 3.0, 15.0):
            s = 1j * w
            h_ss = np.linalg.solve(s * np.eye(2) - A, B)[1]
            h_eq4 = (b1 * s + b0) / (a2 * s * s + a1 * s + a0)
            assert abs(h_eq4 - h_ss) < 1e-9 * abs(h_ss)


def test_eq4_time_response_matches_transfer_function():
    y = YawReference(REF, VEH)
    v, delta, n = 25.0, 0.002, 1500
    b1, b0, a2, a1, a0 = eq4_coefficients(y._p, v, REF.k_us)
    t = np.arange(1, n + 1) * 1e-3
    _, yout, _ = signal.lsim(([b1, b0], [a2, a1, a0]), np.full(n + 1, delta),
                             np.concatenate([[0.0], t]))
    r = np.array([y.step(delta, v, 1.0)[0] for _ in range(n)])
    assert np.max(np.abs(r - yout[1:])) < 0.01 * abs(yout[-1])


def test_saturation_eq5():
    for mode in ("eq4", "first_order", "static"):
        y = YawReference(dataclasses.replace(REF, mode=mode), VEH)
        for mu in (1.0, 0.5, 0.2):
            for v in (10.0, 25.0):
                y.reset()
                r, _ = run(y, 0.5, v, mu, 2000)
                assert abs(r) <= mu * VEH.g / v + 1e-12
                assert r == pytest.approx(mu * VEH.g / v)
                y.reset()
                r, _ = run(y, -0.5, v, mu, 2000)
                assert r == pytest.approx(-mu * VEH.g / v)


def test_standstill_is_regular():
    y = YawReference(REF, VEH)
    for _ in range(100):
        r, rdot = y.step(0.3, 0.0, 1.0)
        assert math.isfinite(r) and math.isfinite(rdot)
    assert abs(r) < 1e-9


def test_rdot_is_derivative_of_output():
    y = YawReference(REF, VEH)
    prev = 0.0
    for k in range(300):
        d = 0.01 * math.sin(2 * math.pi * k * 1e-3)
        r, rdot = y.step(d, 20.0, 1.0)
        assert rdot == pytest.approx((r - prev) / 1e-3)
        prev = r


def test_reset_to_steady_state():
    y = YawReference(REF, VEH)
    y.reset(delta=0.01, vx=20.0, mu=1.0)
    r0 = y.state[0]
    r, rdot = y.step(0.01, 20.0, 1.0)
    assert r == pytest.approx(r0, rel=1e-9)
    assert abs(rdot) < 1e-6


def test_beta_max_eq7():
    deg = math.pi / 180
    assert beta_max(1.0, 0.0) == pytest.approx(10 * deg)
    assert beta_max(1.0, 40.0) == pytest.approx(3 * deg)
    assert beta_max(0.5, 25.0) == pytest.approx(0.5 * (10 - 7 * (25 / 40) ** 2) * deg)
    assert beta_max(1.0, 60.0) == 0.0
    assert beta_max_kernel(0.2, 13.9) == pytest.approx(beta_max(0.2, 13.9))


def test_understeer_rule_rate_cap_and_relax():
    u = UndersteerAdaptation(REF, dt=1e-3)
    assert u.k_us == REF.k_us
    for _ in range(100):
        k = u.step(0.2, 0.1)
    assert k == pytest.approx(REF.k_us + 100 * 1e-3 * REF.k_us_rate)
    for _ in range(100000):
        k = u.step(-0.2, 0.1)
    assert k == pytest.approx(REF.k_us_max)
    for _ in range(200):
        k = u.step(0.0, 0.1)
    assert k == pytest.approx(REF.k_us_max - 200 * 1e-3 * REF.k_us_relax_rate)
    for _ in range(100000):
        k = u.step(0.0, 0.1)
    assert k == pytest.approx(REF.k_us)
    u2 = UndersteerAdaptation(dataclasses.replace(REF, k_us_relax_rate=0.0))
    for _ in range(50):
        u2.step(1.0, 0.1)
    hi = u2.k_us
    for _ in range(50):
        u2.step(0.0, 0.1)
    assert u2.k_us == hi


def test_raised_k_us_lowers_yaw_reference():
    g = ReferenceGenerator(REF, SPD, VEH, v0=25.0)
    rs = []
    for _ in range(3000):
        r, _, _, bmax, k = g.step(0.01, 25.0, 1.0, beta=-0.5, accel=0.0, brake=0.0)
        rs.append(r)
    assert k > REF.k_us
    assert rs[-1] < 0.5 * max(rs)


def test_desired_speed_maps():
    d = DesiredSpeed(SPD, VEH.m0, v0=20.0)
    assert d.tractive_force(0.0, 1.0) == pytest.approx(SPD.f_trac_max)
    assert d.tractive_force(40.0, 1.0) == pytest.approx(SPD.p_trac_max / 40.0)
    assert d.tractive_force(40.0, 0.5) == pytest.approx(0.5 * SPD.p_trac_max / 40.0)
    assert d.braking_force(1.0) == pytest.approx(SPD.f_brake_max)
    assert d.braking_force(0.0) == 0.0
    # progressive: low sensitivity early, steeper late
    assert d.braking_force(0.25) < 0.25 * SPD.f_brake_max
    late = d.braking_force(0.75) - d.braking_force(0.5)
    assert late > d.braking_force(0.25) - d.braking_force(0.0)


def test_desired_speed_integrates_eq63():
    p = dataclasses.replace(SPD, road_load=False)
    d = DesiredSpeed(p, VEH.m0, v0=20.0)
    for _ in range(1000):
        v = d.step(0.0, 0.0)
    assert v == 20.0
    for _ in range(1000):
        v = d.step(0.0, 1.0)
    assert v == pytest.approx(20.0 - SPD.f_brake_max / VEH.m0 * 1.0)
    d.reset(5.0)
    for _ in range(10000):
        v = d.step(0.0, 1.0)
    assert v == 0.0
    d.reset()
    assert d.v_des == 5.0
    # with road load, coasting slows down
    d2 = DesiredSpeed(SPD, VEH.m0, v0=25.0)
    for _ in range(1000):
        v2 = d2.step(0.0, 0.0)
    assert v2 < 25.0
    assert v2 == pytest.approx(25.0 - d2.road_load(25.0) / VEH.m0, rel=1e-2)


def test_bad_mode_is_a_parameter_error(tmp_path):
    text = data_path().read_text()
    bad = tmp_path / "vsc.toml"
    bad.write_text(text.replace('mode = "eq4"', 'mode = "magic"'))
    with pytest.raises(ParameterError, match="mode"):
        load(ReferenceParams, bad)


def test_reference_without_adaptation_keeps_the_nominal_k_us():
    """Section 5.3.2's k_us rise belongs to the proposed VSC; the stock and no-VSC cars (and
    every controller's KPIs) use the nominal Eq 4/5 target."""
    from vsc import params as vp
    from vsc.reference import ReferenceGenerator

    b = vp.load_all()
    nom = vp.load(vp.NominalVehicle)
    ad = ReferenceGenerator(b["reference"], b["desired_speed"], nom, v0=25.0)
    fixed = ReferenceGenerator(b["reference"], b["desired_speed"], nom, v0=25.0, adapt=False)
    for _ in range(500):  # |beta| far over Eq 7
        r_a = ad.step(0.05, 25.0, 1.0, 0.3, 0.0, 0.0)
        r_n = fixed.step(0.05, 25.0, 1.0, 0.3, 0.0, 0.0)
    assert r_a[4] > b["reference"].k_us and r_n[4] == b["reference"].k_us
    assert abs(r_a[0]) < abs(r_n[0])


def test_only_the_proposed_vsc_adapts_its_reference():
    from allocators import get
    from vsc import owners as vo
    from vsc import params as vp

    b = vp.load_all()
    nom = vp.load(vp.NominalVehicle)
    assert not vo.NoVSC(nom, b, "hybrid").ref.adapt
    assert not vo.StockVSC("fuzzy1", get("wheel_select")(), nom, b, "hybrid").ref.adapt
    assert vo.ProposedVSC(get("active_set")(), nom, b).ref.adapt
