"""Force observer (Eq 58-59, error dynamics) and the friction estimator (Fig 40)."""

import dataclasses

import numpy as np
import pytest
from numba import njit

from vsc.observer import (
    ForceObserver,
    FrictionEstimator,
    mu_estimator_kernel,
    mu_invert_kernel,
    observer_gains,
    tire_force_fn,
)
from vsc.params import MuEstimatorParams, NominalVehicle, ObserverParams, load

VEH = load(NominalVehicle)
OP = load(ObserverParams)
MP = load(MuEstimatorParams)

# App. B dry asphalt coefficients, used for every mu (Bx = pKx / (mu Cx) as in App. B)
CX, EX, PKX, RBX1, RBX2 = 1.45, -0.8, 12.0, 7.0, 8.0


def eq30_fx(s, alpha, fz, mu):
    """Local pure-numpy Eq 30 (combined-slip longitudinal force), broadcasting."""
    bx = PKX / (mu * CX)
    x = bx * s
    fx0 = mu * fz * np.sin(CX * np.arctan(x - EX * (x - np.arctan(x))))
    return fx0 * np.cos(np.arctan(RBX1 * np.cos(np.arctan(RBX2 * s)) * alpha))  # Eq 30


def test_error_dynamics_eigenvalues():
    l, eta = observer_gains(OP.pole, VEH.i_w, VEH.r_w)
    a = np.array([[-l / VEH.i_w, -VEH.r_w / VEH.i_w], [eta, 0.0]])  # Section 3.2.5 error dynamics
    ev = np.linalg.eigvals(a)
    np.testing.assert_allclose(ev.real, -OP.pole, rtol=1e-6)
    assert np.all(np.abs(ev.imag) < 1e-3 * OP.pole)


def _simulate(fx_fn, n=600, dt=1e-3):
    obs = ForceObserver(OP, VEH, dt)
    omega = np.full(4, 70.0)
    obs.reset(omega)
    t_hs = np.array([800.0, 500.0, 0.0, 300.0])
    t_b = np.array([0.0, 0.0, 400.0, 0.0])
    hist = []
    for k in range(n):
        fx = fx_fn(k * dt)
        est = obs.step(omega, t_hs, t_b)
        hist.append((fx.copy(), est.copy()))
        omega = omega + dt * (t_hs - t_b - VEH.r_w * fx) / VEH.i_w  # Eq 29
    return hist


def test_observer_converges_to_constant_force():
    f_true = np.array([2000.0, -1500.0, -3000.0, 500.0])
    hist = _simulate(lambda t: f_true)
    np.testing.assert_allclose(hist[-1][1], f_true, rtol=1e-3, atol=1.0)
    # error after 5 time constants of a double pole at 60 rad/s is well below 5 %
    k = int(5 / OP.pole / 1e-3)
    assert np.all(np.abs(hist[k][1] - f_true) < 0.05 * np.abs(f_true) + 50)


def test_observer_tracks_ramp_with_bounded_lag():
    rate = 5000.0  # N/s
    hist = _simulate(lambda t: np.full(4, 1000.0 + rate * t), n=1000)
    f, est = hist[-1]
    # steady-state lag of the type-1 loop to a ramp: 2 I_w rate / (r_w l/I_w * ...) ~ rate*2/p
    assert np.all(np.abs(f - est) < 3 * rate / OP.pole)


def test_mu_estimate_in_saturation_is_confident_and_right():
    est = FrictionEstimator(MP, eq30_fx)
    mu_true = np.array([1.0, 0.5, 0.2, 0.1])
    s = np.array([0.2, -0.25, 0.3, 0.3])
    alpha = np.array([0.02, 0.0, 0.05, 0.0])
    fz = np.array([5500.0, 5500.0, 5000.0, 5000.0])
    fx = eq30_fx(s, alpha, fz, mu_true)
    for _ in range(300):
        mu, conf = est.update(fx, s, alpha, fz, np.full(4, 20.0), 1e-3)
    assert np.all(conf)
    np.testing.assert_allclose(mu, mu_true, atol=0.02)


def test_linear_range_not_observable_holds_then_decays():
    p = dataclasses.replace(MP, hold_s=0.2, tau_decay=0.5)
    est = FrictionEstimator(p, eq30_fx)
    fz = np.full(4, 5000.0)
    v = np.full(4, 20.0)
    s_sat = np.full(4, 0.3)
    for _ in range(300):
        mu, conf = est.update(eq30_fx(s_sat, 0.0, fz, 0.3), s_sat, np.zeros(4), fz, v, 1e-3)
    assert np.all(conf)
    mu_conf = mu.copy()
    s_lin = np.full(4, 0.012)
    fx_lin = eq30_fx(s_lin, 0.0, fz, 0.3)
    # the linear range really is mu-independent with App. B's Bx = pKx/(mu Cx)
    spread = np.ptp(eq30_fx(0.012, 0.0, 5000.0, np.linspace(0.3, 1.2, 10)))
    assert spread < 0.1 * abs(eq30_fx(0.012, 0.0, 5000.0, 0.3))
    for _ in range(150):  # within hold_s
        mu, conf = est.update(fx_lin, s_lin, np.zeros(4), fz, v, 1e-3)
    assert not np.any(conf)
    np.testing.assert_allclose(mu, mu_conf)
    for _ in range(5000):  # long after: decayed towards nominal
        mu, conf = est.update(fx_lin, s_lin, np.zeros(4), fz, v, 1e-3)
    assert not np.any(conf)
    np.testing.assert_allclose(mu, p.mu_nominal, atol=0.01)


def test_friction_circle_lower_bound_and_unusable_inputs():
    est = FrictionEstimator(MP, eq30_fx)
    est.reset(mu=0.1)
    fz = np.full(4, 4000.0)
    fx = np.full(4, 2000.0)  # needs mu >= 0.5 whatever the slip
    mu, conf = est.update(fx, np.zeros(4), np.zeros(4), fz, np.full(4, 20.0), 1e-3)
    assert not np.any(conf)  # slip below s_min: no inversion
    assert np.all(mu >= (2000.0 - MP.force_tol_rel * 2000.0) / 4000.0 - 1e-12)
    mu, conf = est.update(fx, np.full(4, 0.3), np.zeros(4), fz, np.full(4, 0.5), 1e-3)
    assert not np.any(conf)  # too slow
    light = np.full(4, 10.0)
    mu, conf = est.update(fx, np.full(4, 0.3), np.zeros(4), light, np.full(4, 20.0), 1e-3)
    assert not np.any(conf)  # unloaded wheel
    assert np.all(np.isfinite(mu))


def test_force_fn_must_be_callable():
    with pytest.raises(TypeError, match="force_fn"):
        FrictionEstimator(MP, 3.0)


def test_estimator_kernel_path_checks_the_wheel_count():
    """The kernel reads four wheels unchecked: the class refuses anything else."""
    est = FrictionEstimator(MP)
    with pytest.raises(ValueError, match="4 wheels each"):
        est.update(np.zeros(3), np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4), 0.02)


def test_estimator_with_the_plant_tire():
    pytest.importorskip("plant.tire")
    from vsc.observer import tire_force_fn

    fn = tire_force_fn()
    s = np.array([0.25, 0.3, -0.3, 0.3])
    fz = np.full(4, 5000.0)
    mu_true = np.array([1.0, 0.5, 0.8, 0.3])
    fx = fn(s, np.zeros(4), fz, mu_true)
    assert fn(s[:, None], np.zeros((4, 1)), fz[:, None], np.array([[0.5, 1.0]])).shape == (4, 2)
    est = FrictionEstimator(MP, fn)
    for _ in range(300):
        mu, conf = est.update(fx, s, np.zeros(4), fz, np.full(4, 20.0), 1e-3)
    assert np.all(conf)
    np.testing.assert_allclose(mu, mu_true, atol=0.03)


# --------------------------------------------------------------------------- reference
# The friction estimator as it was before the compiled kernel (commit 530e99d), verbatim but
# for the names: the kernel must give bit for bit what it gave.

def ref_tire_force_fn():
    """A broadcasting ``force_fn(s, alpha, Fz, mu) -> Fx`` over the plant's tire (Eq 30).

    Uses ``plant.tire.coefficients`` (App. B surfaces interpolated in mu) and
    ``plant.tire.forces``; imported lazily (vsc may import ``plant.tire`` only).
    """
    from plant import tire

    table = tire.surface_table()

    def force_fn(s: np.ndarray, alpha: np.ndarray, fz: np.ndarray, mu: np.ndarray) -> np.ndarray:
        b = np.broadcast_arrays(np.asarray(s, dtype=np.float64),
                                np.asarray(alpha, dtype=np.float64),
                                np.asarray(fz, dtype=np.float64),
                                np.asarray(mu, dtype=np.float64))
        shape = b[0].shape
        flat = [np.ascontiguousarray(x).ravel() for x in b]
        coef = tire.coefficients(flat[3], table)
        fx, _ = tire.forces(flat[0], flat[1], flat[2], coef)
        return fx.reshape(shape)

    return force_fn


class RefFrictionEstimator:
    """Per-wheel friction coefficient from the observed force (Fig 40).

    ``update(fx_hat, s, alpha, fz, v, dt) -> (mu_hat, confident)``: arrays of 4 (fl, fr, rl, rr);
    slip [-], slip angle [rad], load [N], wheel-plane speed [m/s], elapsed time since the last
    update [s] (the estimator may run slower than the control loop). ``force_fn`` must accept
    numpy arrays of shape (4, n) and broadcast. Behaviour when mu is not observable: see the
    module docstring.
    """

    def __init__(self, params: MuEstimatorParams, force_fn) -> None:
        if not callable(force_fn):
            raise TypeError("force_fn: expected a callable force_fn(s, alpha, Fz, mu) -> Fx")
        self.params = params
        self.force_fn = force_fn
        self.mu_grid = np.linspace(params.mu_min, params.mu_max, int(params.n_grid))
        self.mu_hat = np.full(4, params.mu_nominal)
        self.confident = np.zeros(4, dtype=bool)
        self.t_unconfident = np.full(4, np.inf)
        self.width = np.full(4, np.inf)

    def reset(self, mu: float | None = None) -> None:
        self.mu_hat[:] = self.params.mu_nominal if mu is None else mu
        self.confident[:] = False
        self.t_unconfident[:] = np.inf
        self.width[:] = np.inf

    def invert(self, fx: np.ndarray, s: np.ndarray, alpha: np.ndarray,
               fz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid inversion: (mu_star, width, consistent_any) per wheel (no state change)."""
        p = self.params
        g = self.mu_grid
        target = np.abs(np.asarray(fx, dtype=np.float64))
        f = np.abs(np.asarray(self.force_fn(np.asarray(s, dtype=np.float64)[:, None],
                                            np.asarray(alpha, dtype=np.float64)[:, None],
                                            np.asarray(fz, dtype=np.float64)[:, None],
                                            g[None, :]), dtype=np.float64))
        tol = np.maximum(p.force_tol_rel * target, p.force_tol_abs)
        resid = f - target[:, None]
        ok = np.abs(resid) <= tol[:, None]
        n = g.size
        mu_star = np.empty(target.size)
        width = np.empty(target.size)
        any_ok = ok.any(axis=1)
        for i in range(target.size):
            r = resid[i]
            k = int(np.argmin(np.abs(r)))
            m = g[k]
            # refine by linear interpolation across a sign change next to the best node
            for j in (k - 1, k):
                if 0 <= j < n - 1 and r[j] <= 0.0 <= r[j + 1] and r[j + 1] > r[j]:
                    m = g[j] + (g[j + 1] - g[j]) * (-r[j]) / (r[j + 1] - r[j])
                    break
            mu_star[i] = m
            if any_ok[i]:
                idx = np.flatnonzero(ok[i])
                lo = g[max(idx[0] - 1, 0)]
                hi = g[min(idx[-1] + 1, n - 1)]
                width[i] = hi - lo  # conservative: includes the neighbouring nodes
            else:
                width[i] = np.inf
        return mu_star, width, any_ok

    def update(self, fx_hat: np.ndarray, s: np.ndarray, alpha: np.ndarray, fz: np.ndarray,
               v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        fx_hat = np.asarray(fx_hat, dtype=np.float64)
        s = np.asarray(s, dtype=np.float64)
        fz = np.asarray(fz, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        mu_star, width, any_ok = self.invert(fx_hat, s, alpha, fz)
        usable = (np.abs(s) >= p.s_min) & (fz >= p.fz_min) & (v >= p.v_min)
        conf = usable & any_ok & (width <= p.width_tol)
        self.width[:] = np.where(usable, width, np.inf)
        a_f = dt / (p.tau_filter + dt)
        a_d = dt / (p.tau_decay + dt)
        tol = np.maximum(p.force_tol_rel * np.abs(fx_hat), p.force_tol_abs)
        lower = np.where(fz >= p.fz_min, (np.abs(fx_hat) - tol) / np.maximum(fz, p.fz_min), 0.0)
        for i in range(4):
            if conf[i]:
                self.mu_hat[i] += a_f * (mu_star[i] - self.mu_hat[i])
                self.t_unconfident[i] = 0.0
            else:
                self.t_unconfident[i] += dt
                if self.t_unconfident[i] > p.hold_s:
                    self.mu_hat[i] += a_d * (p.mu_nominal - self.mu_hat[i])
            # friction-circle lower bound (Eq 30: |Fx| <= mu Fz)
            self.mu_hat[i] = min(max(self.mu_hat[i], lower[i], p.mu_min), p.mu_max)
        self.confident[:] = conf
        return self.mu_hat.copy(), self.confident.copy()


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.int64)


def _maneuver(rng: np.random.Generator, n: int, dt_est: float):
    """Four wheels through braking and traction: slip ramps from the linear range into
    saturation (confident), long linear stretches (held, then decaying), standstill and a
    lifted wheel (unusable), a surface change, large forces on a low estimate (the
    friction-circle bound), observer-like noise on the force."""
    fn = ref_tire_force_fn()
    t = np.arange(n) * dt_est
    mu_true = np.where(t[:, None] < 0.5 * t[-1], [1.0, 0.9, 0.5, 0.3], [0.2, 0.2, 0.8, 1.0])
    ph = rng.uniform(0, 2 * np.pi, 4)
    s = 0.15 * np.sin(2 * np.pi * t[:, None] / rng.uniform(0.8, 3.0, 4) + ph) ** 3
    s = s * np.sign(rng.normal(size=4))
    s[(t > 0.3 * t[-1]) & (t < 0.45 * t[-1])] = 0.004  # linear range: mu not observable
    alpha = 0.05 * np.sin(t[:, None] * rng.uniform(0.5, 2.0, 4))
    fz = 4500.0 + 800.0 * np.sin(t[:, None] * 1.3 + ph)
    fz[(t > 0.6 * t[-1]) & (t < 0.65 * t[-1]), 3] = 0.0  # lifted wheel
    fz[(t > 0.7 * t[-1]) & (t < 0.72 * t[-1]), 2] = 250.0  # below fz_min
    v = np.full((n, 4), 20.0)
    v[t > 0.9 * t[-1]] = 1.0  # too slow
    fx = fn(s, alpha, fz, mu_true) + rng.normal(0, 60.0, (n, 4))
    big = (t > 0.8 * t[-1]) & (t < 0.83 * t[-1])
    fx[big] = 3500.0  # needs mu >= ~0.7 whatever the slip: the friction-circle bound
    s[big] = 0.002
    return fx, s, alpha, fz, v


@pytest.mark.parametrize("variant", ["default", "fast_decay", "coarse", "fine"])
def test_mu_estimator_kernel_is_bit_identical_to_the_python_estimator(variant: str) -> None:
    p = {"default": MP,
         "fast_decay": dataclasses.replace(MP, hold_s=0.05, tau_decay=0.1, width_tol=0.3),
         "coarse": dataclasses.replace(MP, n_grid=7.0, force_tol_abs=200.0, width_tol=0.6),
         "fine": dataclasses.replace(MP, n_grid=60.0, mu_min=0.1, tau_filter=0.01)}[variant]
    rng = np.random.default_rng(len(variant))
    for dt_est, n in ((0.02, 1500), (1e-3, 3000)):
        fx, s, alpha, fz, v = _maneuver(rng, n, dt_est)
        ref = RefFrictionEstimator(p, ref_tire_force_fn())
        new = FrictionEstimator(p, tire_force_fn())
        assert new.tire_table is not None and new.tire_table.shape == (int(p.n_grid), 15)
        seen = {"conf": 0, "held": 0, "decay": 0, "lower": 0, "unusable": 0}
        for k in range(n):
            mu_r, c_r = ref.update(fx[k], s[k], alpha[k], fz[k], v[k], dt_est)
            mu_n, c_n = new.update(fx[k], s[k], alpha[k], fz[k], v[k], dt_est)
            assert _bits(mu_n).tolist() == _bits(mu_r).tolist(), k
            assert c_n.tolist() == c_r.tolist()
            assert _bits(new.t_unconfident).tolist() == _bits(ref.t_unconfident).tolist()
            assert _bits(new.width).tolist() == _bits(ref.width).tolist()
            tol = np.maximum(p.force_tol_rel * np.abs(fx[k]), p.force_tol_abs)
            lower = (np.abs(fx[k]) - tol) / np.maximum(fz[k], p.fz_min)
            seen["conf"] += int(c_r.sum())
            seen["held"] += int(np.sum(~c_r & (ref.t_unconfident <= p.hold_s)))
            seen["decay"] += int(np.sum(~c_r & (ref.t_unconfident > p.hold_s)))
            seen["lower"] += int(np.sum((mu_r == lower) & (fz[k] >= p.fz_min)))
            seen["unusable"] += int(np.sum(np.isinf(ref.width)))
        assert min(seen.values()) > 0, seen
        new.reset(0.4)
        ref.reset(0.4)
        np.testing.assert_array_equal(new.x[:4], 0.4)
        assert not np.any(new.confident) and np.all(np.isinf(new.x[8:]))
        assert _bits(new.update(fx[5], s[5], alpha[5], fz[5], v[5], 0.02)[0]).tolist() == \
            _bits(ref.update(fx[5], s[5], alpha[5], fz[5], v[5], 0.02)[0]).tolist()


def test_mu_estimator_custom_force_fn_keeps_the_python_path() -> None:
    rng = np.random.default_rng(4)
    fx, s, alpha, fz, v = _maneuver(rng, 600, 0.02)
    ref, new = RefFrictionEstimator(MP, eq30_fx), FrictionEstimator(MP, eq30_fx)
    assert new.tire_table is None
    for k in range(600):
        a = ref.update(fx[k], s[k], alpha[k], fz[k], v[k], 0.02)
        b = new.update(fx[k], s[k], alpha[k], fz[k], v[k], 0.02)
        assert _bits(a[0]).tolist() == _bits(b[0]).tolist() and a[1].tolist() == b[1].tolist()
    # the default force is the plant tire's, through the kernel
    assert FrictionEstimator(MP).tire_table is not None


def test_mu_estimator_arrays_are_live() -> None:
    est = FrictionEstimator(MP)
    assert est.p.shape == (12,) and est.x.shape == (16,)
    np.testing.assert_array_equal(est.mu_grid, np.linspace(MP.mu_min, MP.mu_max, int(MP.n_grid)))
    est.mu_hat[:] = 0.7  # a view of x
    assert np.all(est.x[:4] == 0.7)
    fx = np.full(4, 3000.0)
    s = np.full(4, 0.2)
    z = np.zeros(4)
    fz = np.full(4, 5000.0)
    v = np.full(4, 20.0)
    x0 = est.x.copy()
    out = np.empty(4)
    mu_estimator_kernel(est.p, est.x, est.mu_grid, est.tire_table, fx, s, z, fz, v, 0.02, out)
    x1 = est.x.copy()
    est.x[:] = x0
    mu, conf = est.update(fx, s, z, fz, v, 0.02)
    np.testing.assert_array_equal(est.x, x1)
    np.testing.assert_array_equal(mu, out)
    np.testing.assert_array_equal(conf, x1[4:8] != 0.0)


@njit(cache=False)
def _estimate_compiled(p, x, grid, table, fx, s, alpha, fz, v, dt):
    out = np.empty((fx.shape[0], 8))
    mu = np.empty(4)
    for k in range(fx.shape[0]):
        mu_estimator_kernel(p, x, grid, table, fx[k], s[k], alpha[k], fz[k], v[k], dt, mu)
        out[k, :4] = mu
        out[k, 4:] = x[4:8]
    return out


def test_mu_estimator_kernel_runs_inside_a_compiled_loop() -> None:
    rng = np.random.default_rng(9)
    fx, s, alpha, fz, v = _maneuver(rng, 800, 0.02)
    est = FrictionEstimator(MP)
    got = _estimate_compiled(est.p, est.x, est.mu_grid, est.tire_table, fx, s, alpha, fz, v, 0.02)
    ref = RefFrictionEstimator(MP, ref_tire_force_fn())
    want = np.array([np.concatenate(ref.update(fx[k], s[k], alpha[k], fz[k], v[k], 0.02))
                     for k in range(800)])
    np.testing.assert_array_equal(_bits(got), _bits(want))


def test_mu_invert_kernel_matches_the_python_inversion_on_edge_cases() -> None:
    """Grid inversion per wheel, with exact ties (no load, no force: every residual 0), a
    target exactly on a grid node, a NaN force and the usual random rows."""
    ref = RefFrictionEstimator(MP, ref_tire_force_fn())
    new = FrictionEstimator(MP)
    fn = ref_tire_force_fn()
    rng = np.random.default_rng(12)
    rows = [rng.uniform([-4000, -0.4, -0.1, 0], [4000, 0.4, 0.1, 8000], (4, 4)) for _ in range(300)]
    on_node = fn(np.full(4, 0.25), np.zeros(4), np.full(4, 5000.0), new.mu_grid[[0, 5, 11, -1]])
    rows.append(np.column_stack([on_node, np.full(4, 0.25), np.zeros(4), np.full(4, 5000.0)]))
    rows.append(np.column_stack([np.zeros(4), [0.0, 0.2, 0.0, -0.3], np.zeros(4), np.zeros(4)]))
    rows.append(np.array([[np.nan, 0.2, 0.0, 5000.0], [1000.0, np.nan, 0.0, 5000.0],
                          [1000.0, 0.2, 0.0, np.inf], [-0.0, -0.0, 0.0, 5000.0]]))
    for r in rows:
        with np.errstate(invalid="ignore"):
            want = ref.invert(r[:, 0], r[:, 1], r[:, 2], r[:, 3])
        got = [mu_invert_kernel(new.p, new.mu_grid, new.tire_table, *r[i]) for i in range(4)]
        for i in range(4):
            assert _bits(got[i][:2]).tolist() == _bits([want[0][i], want[1][i]]).tolist(), r[i]
            assert got[i][2] == want[2][i]
