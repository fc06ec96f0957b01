"""Open differential (Eq 19-21) and half-shafts (Eq 22, second Eq 114)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.driveline import (
    AXLES,
    diff_inertia,
    driveline_deriv,
    driveline_eigenvalues,
    driveline_initial_state,
    driveline_input_speed,
    driveline_shaft_torques,
    load_driveline,
    shaft_stress,
    shaft_torque,
    static_twist,
)
from plant.params import ParameterError, data_path, pack

I_WHEEL = 1.2  # plant/data/vehicle.toml [wheel].I_w (Plant A's)


@pytest.fixture(scope="module", params=AXLES)
def dp(request):
    return load_driveline(request.param)


def test_inertia_matrix_from_kinetic_energy(dp):
    """Eq 21 = the Hessian of the kinetic energy of cage, motor, spider and side gears."""
    i11, i12 = diff_inertia(pack(dp))
    assert (i11, i12) == pytest.approx(dp.inertia_matrix)

    def ke(wl, wr):
        wc = 0.5 * (wl + wr)
        ws = 0.5 * dp.i_in * (wl - wr)
        return 0.5 * ((dp.I_em + dp.I_input) * (dp.i_main * wc) ** 2 + dp.I_cage * wc ** 2
                      + dp.I_in * ws ** 2 + dp.I_side * (wl ** 2 + wr ** 2))

    rng = np.random.default_rng(1)
    for _ in range(5):
        wl, wr = rng.normal(0, 50, 2)
        assert ke(wl, wr) == pytest.approx(0.5 * (i11 * (wl * wl + wr * wr) + 2 * i12 * wl * wr))


def test_input_speed_eq19(dp):
    x = np.array([60.0, 40.0, 0.0, 0.0])
    assert driveline_input_speed(x, pack(dp)) == pytest.approx(0.5 * dp.i_main * 100.0)


def test_static_twist_equals_torque_over_stiffness(dp):
    """Wheels held, constant motor torque: the shafts settle at T/k (and the Eq 22 torque is
    half the axle torque on each side)."""
    pk = pack(dp)
    T_em = 150.0
    x = np.zeros(4)
    dx = np.empty(4)
    h = 1e-4
    k1, k2, k3, k4, xt = (np.empty(4) for _ in range(5))
    for _ in range(20000):  # 2 s, RK4
        driveline_deriv(x, T_em, 0.0, 0.0, pk, k1)
        xt[:] = x + 0.5 * h * k1
        driveline_deriv(xt, T_em, 0.0, 0.0, pk, k2)
        xt[:] = x + 0.5 * h * k2
        driveline_deriv(xt, T_em, 0.0, 0.0, pk, k3)
        xt[:] = x + h * k3
        driveline_deriv(xt, T_em, 0.0, 0.0, pk, k4)
        x += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    t_side = 0.5 * dp.i_main * T_em
    assert x[2] == pytest.approx(static_twist(t_side, dp), rel=1e-6)
    assert x[3] == pytest.approx(t_side / dp.k_hs, rel=1e-6)
    out = np.empty(2)
    driveline_shaft_torques(x, 0.0, 0.0, pk, out)
    assert out == pytest.approx([t_side, t_side], rel=1e-6)
    driveline_deriv(x, T_em, 0.0, 0.0, pk, dx)
    assert np.abs(dx[:2]).max() < 1e-6


def test_initial_state_is_steady(dp):
    pk = pack(dp)
    x = np.empty(4)
    driveline_initial_state(70.0, 70.0, 100.0, pk, x)
    dx = np.empty(4)
    driveline_deriv(x, 100.0, 70.0, 70.0, pk, dx)
    assert np.abs(dx).max() < 1e-9


def test_energy_conserved_without_damping():
    """c_hs = 0, free wheels: kinetic + elastic energy stays constant (RK4, 20 us steps)."""
    import dataclasses
    dp = dataclasses.replace(load_driveline("rear"), c_hs=0.0)
    pk = pack(dp)
    i11, i12 = dp.inertia_matrix
    x = np.array([10.0, -5.0, 0.002, -0.001])
    w = np.array([3.0, 1.0])
    out = np.empty(2)

    def energy():
        ke = 0.5 * (i11 * (x[0] ** 2 + x[1] ** 2) + 2 * i12 * x[0] * x[1])
        return ke + 0.5 * I_WHEEL * (w ** 2).sum() + 0.5 * dp.k_hs * (x[2] ** 2 + x[3] ** 2)

    def f(xs, ws):
        d = np.empty(4)
        driveline_deriv(xs, 0.0, ws[0], ws[1], pk, d)
        driveline_shaft_torques(xs, ws[0], ws[1], pk, out)
        return d, out / I_WHEEL

    e0 = energy()
    h = 2e-5
    for _ in range(5000):
        a1, b1 = f(x, w)
        a2, b2 = f(x + 0.5 * h * a1, w + 0.5 * h * b1)
        a3, b3 = f(x + 0.5 * h * a2, w + 0.5 * h * b2)
        a4, b4 = f(x + h * a3, w + h * b3)
        x = x + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        w = w + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
    assert energy() == pytest.approx(e0, rel=1e-6)


def test_shaft_torque_eq22(dp):
    pk = pack(dp)
    assert shaft_torque(0.01, 2.0, pk) == pytest.approx(dp.k_hs * 0.01 + dp.c_hs * 2.0)


def test_shear_stress_second_eq114(dp):
    """tau = r phi G / l with l = G J / k  ==  T r / J with T = k phi."""
    pk = pack(dp)
    phi = 0.004
    r = dp.d_hs / 2
    assert shaft_stress(phi, pk) == pytest.approx(r * phi * dp.G / dp.length_eff)
    assert shaft_stress(phi, pk) == pytest.approx(dp.k_hs * phi * r / dp.J_polar)


def test_seed_claims_at_90kph_power_limited_torque():
    """At 90 kph the rear machine is power-bound: 103 kW at 571 rad/s -> ~720 Nm per shaft:
    twist under half a degree and stress under 144.8 MPa (seed 5.4, Fig 59)."""
    dp = load_driveline("rear")
    t_shaft = 0.5 * dp.i_main * 103e3 / (25.0 / 0.35 * dp.i_main)
    phi = static_twist(t_shaft, dp)
    assert math.degrees(phi) < 0.5
    assert shaft_stress(phi, pack(dp)) < dp.tau_yield


def test_recommended_substep_is_stable(dp):
    """The stiffest mode (side gear on the shaft, wheel free) is resolved by the 0.25 ms
    RK4 sub-step: |lambda h| < 1 (RK4's stability limit is about 2.8)."""
    ev = driveline_eigenvalues(dp, I_WHEEL)
    assert np.all(ev.real <= 1e-9)
    lam = np.abs(ev).max()
    assert lam * 0.25e-3 < 1.0
    assert 1.0 / lam > 2e-4  # documented: stiffest time constant ~0.35 ms


def test_bad_inputs(tmp_path):
    with pytest.raises(ParameterError, match="driveline axle"):
        load_driveline("middle")
    text = data_path("powertrain.toml").read_text()
    f = tmp_path / "pt.toml"
    f.write_text(text.replace("k_hs = 1.0e5 ", "k_hs = -1.0e5", 1))
    with pytest.raises(ParameterError, match=r"\[driveline_front\]\.k_hs: must be > 0"):
        load_driveline("front", f)


# ------------------------------------------------------------ the plant's exponential integrator

def _etd_run(dp, wheel_inertia, h, n, z0, forcing, stages=4):
    """ETDRK4 or ETD3RK (plant.integrators._etd / _etd3's shaft part, the same kernels) on one
    axle alone: ``z' = L z + N`` with a constant ``N`` (8-vector: side gears, twists, wheels,
    2 unused)."""
    from plant.driveline import shaft_etd_final, shaft_etd_matrices, shaft_matvec2

    M = shaft_etd_matrices(dp, wheel_inertia, h).ravel()
    x = np.array(list(z0) + [0.0, 0.0])  # layout: sd = 0 (4 values), om0 = 4 (2 values)
    k = np.array(list(forcing) + [0.0, 0.0])
    xa, xt = np.zeros(8), np.zeros(8)
    out = [x[:6].copy()]
    for _ in range(n):
        if stages == 4:
            shaft_matvec2(xa, 0, 4, M, 0, x, 36, k, 1.0, k, 0.0)
            shaft_matvec2(xt, 0, 4, M, 0, xa, 36, k, 2.0, k, -1.0)
        else:
            shaft_matvec2(xt, 0, 4, M, 72, x, 216, k, 2.0, k, -1.0)
        shaft_etd_final(xt, 0, 4, M, x, k, k, k, k)
        x[:6] = xt[:6]
        out.append(x[:6].copy())
    return np.array(out)


@pytest.mark.parametrize("stages", [3, 4])
def test_etd_shaft_free_oscillation_matches_the_closed_form(stages):
    """Wheels held (huge inertia), both shafts twisted by th0, side gears at rest: the
    symmetric side-gear mode is the damped oscillator ``I_s th'' + c th' + k th = 0`` with
    ``I_s = I11 + I12`` (Eq 20-22); one 1 ms step per sample, |lambda h| ~ 1 and more."""
    dp = load_driveline("front")
    i11, i12 = dp.inertia_matrix
    i_s = i11 + i12
    k, c = dp.k_hs, dp.c_hs
    wn = math.sqrt(k / i_s)
    zeta = c / (2.0 * math.sqrt(k * i_s))
    wd = wn * math.sqrt(1.0 - zeta**2)
    th0 = 1e-3
    h, n = 1e-3, 80
    z = _etd_run(dp, 1e12, h, n, [0.0, 0.0, th0, th0, 0.0, 0.0], [0.0] * 6, stages)
    t = np.arange(n + 1) * h
    exact = th0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(z[:, 2], exact, rtol=0, atol=1e-9 * th0)
    np.testing.assert_allclose(z[:, 3], exact, rtol=0, atol=1e-9 * th0)
    assert abs(exact[5] / th0) > 0.01  # the oscillation is not yet gone after 5 steps


@pytest.mark.parametrize("stages", [3, 4])
def test_etd_shaft_steady_twist_under_constant_torque(stages):
    """Constant input torque, wheels free: after the transients the axle accelerates as one,
    the wheel's share of the torque ``0.5 i T I_w / (I_s + I_w)`` twisting each shaft."""
    dp = load_driveline("rear")
    pk = pack(dp)
    from plant.driveline import driveline_input_deriv

    T = 150.0
    d = np.zeros(4)
    driveline_input_deriv(T, pk, d)
    i11, i12 = dp.inertia_matrix
    i_s = i11 + i12
    z = _etd_run(dp, I_WHEEL, 1e-3, 500, [0.0] * 6, list(d) + [0.0, 0.0], stages)
    th_exact = 0.5 * dp.i_main * T * I_WHEEL / (i_s + I_WHEEL) / dp.k_hs
    assert z[-1, 2] == pytest.approx(th_exact, rel=1e-9)
    assert z[-1, 3] == pytest.approx(th_exact, rel=1e-9)
    # and the whole axle accelerates at 0.5 i T / (I_s + I_w): no slip between side gear and wheel
    acc = 0.5 * dp.i_main * T / (i_s + I_WHEEL)
    assert z[-1, 4] == pytest.approx(acc * 0.5, rel=1e-6)
    assert z[-1, 0] - z[-1, 4] == pytest.approx(0.0, abs=1e-9)

