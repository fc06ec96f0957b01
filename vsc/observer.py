"""Longitudinal tire-force observer (Eq 58-59) and per-wheel friction estimator (Fig 40).

Observer (seed Section 3.2.5), per wheel::

    I_w d(w_hat)/dt = T_hs - T_EHB - r_w Fx_hat + l (w - w_hat)     (Eq 58)
    d(Fx_hat)/dt    = -eta (w - w_hat)                               (Eq 59)

Error dynamics (the second "Eq 60"): d/dt [w~, F~] = [[-l/I_w, -r_w/I_w], [eta, 0]] [w~, F~]
+ [0, 1] dFx/dt, characteristic polynomial lambda^2 + (l/I_w) lambda + eta r_w/I_w: stable for
any l, eta > 0. (The seed's remark "l^2/eta <= 4 r_w I_w yields negative eigenvalues" is the
condition for *complex* eigenvalues; l^2/eta >= 4 r_w I_w makes them real.) We place a double
real pole at -p: l = 2 p I_w, eta = p^2 I_w / r_w. Discretised semi-implicitly (Fx_hat first,
then w_hat with the new Fx_hat). Assumes forward rolling (the brake torque enters with the
printed sign, as a torque opposing positive omega).

Friction estimator (Fig 40, [54]): invert the tire model ``force_fn(s, alpha, Fz, mu) -> Fx``
(injected: e.g. the plant's Eq 30; it must broadcast over numpy arrays) for mu at the observed
force, slip, slip angle and load, on a mu grid. The estimate is *confident* when the set of
mu whose predicted |Fx| lies within tolerance of the observed |Fx| is non-empty and narrower
than ``width_tol``. In the linear range of the tire (with App. B's Bx = pKx/(mu Cx) the initial
slope Fz pKx does not depend on mu) that set spans the whole grid: mu is not observable. Then:

* the last confident estimate is held for ``hold_s``, then decays towards ``mu_nominal`` with
  time constant ``tau_decay``;
* it is never allowed below the friction-circle bound mu >= (|Fx_hat| - tol) / Fz (Eq 30 has
  |Fx| <= mu Fz), so a wheel that is transmitting a large force pulls the estimate up;
* the flag ``confident`` is False for that wheel.

Confident estimates pass a first-order low-pass (``tau_filter``).

Over the plant tire the update is the compiled :func:`mu_estimator_kernel` (the grid inversion
:func:`mu_invert_kernel` per wheel, forces by ``plant.tire.fx_fy`` on coefficient rows
precomputed at the grid), bit for bit the Python steps kept for a user ``force_fn``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from plant import tire
from vsc.params import MuEstimatorParams, NominalVehicle, ObserverParams

__all__ = [
    "ForceObserver",
    "FrictionEstimator",
    "mu_estimator_kernel",
    "mu_invert_kernel",
    "observer_gains",
    "observer_kernel",
    "tire_force_fn",
]


def observer_gains(pole: float, i_w: float, r_w: float) -> tuple[float, float]:
    """(l, eta) placing both eigenvalues of the error dynamics at -pole."""
    return 2.0 * pole * i_w, pole * pole * i_w / r_w


@njit(cache=True)
def observer_kernel(p: np.ndarray, x: np.ndarray, omega: np.ndarray, t_hs: np.ndarray,
                    t_ehb: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Eq 58-59 for 4 wheels. p = [I_w, r_w, l, eta]; x = [w_hat_0..3, F_hat_0..3].

    ``out`` receives Fx_hat at the current step (before the update with this step's torques).
    """
    iw, rw, l, eta = p[0], p[1], p[2], p[3]
    for i in range(4):
        w_err = omega[i] - x[i]
        f_new = x[4 + i] - eta * w_err * dt  # Eq 59
        out[i] = f_new
        x[4 + i] = f_new
        x[i] = x[i] + dt * (t_hs[i] - t_ehb[i] - rw * f_new + l * w_err) / iw  # Eq 58


class ForceObserver:
    """Four Eq 58-59 observers. ``step(omega, t_hs, t_ehb, out=None) -> Fx_hat`` [N].

    omega: measured wheel speeds [rad/s]; t_hs: half-shaft (drive) torques [N m];
    t_ehb: brake torques [N m, >= 0]; wheel order fl, fr, rl, rr.
    """

    def __init__(self, params: ObserverParams, vehicle: NominalVehicle, dt: float = 1e-3) -> None:
        self.params = params
        self.dt = float(dt)
        self.l, self.eta = observer_gains(params.pole, vehicle.i_w, vehicle.r_w)
        self._p = np.array([vehicle.i_w, vehicle.r_w, self.l, self.eta])
        self.state = np.zeros(8)

    def reset(self, omega: np.ndarray | None = None, fx: np.ndarray | None = None) -> None:
        self.state[:] = 0.0
        if omega is not None:
            self.state[0:4] = omega
        if fx is not None:
            self.state[4:8] = fx

    @property
    def fx_hat(self) -> np.ndarray:
        return self.state[4:8].copy()

    @property
    def omega_hat(self) -> np.ndarray:
        return self.state[0:4].copy()

    def step(self, omega: np.ndarray, t_hs: np.ndarray, t_ehb: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            out = np.empty(4)
        observer_kernel(self._p, self.state, np.asarray(omega, dtype=np.float64),
                        np.asarray(t_hs, dtype=np.float64), np.asarray(t_ehb, dtype=np.float64),
                        self.dt, out)
        return out


ForceFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def tire_force_fn() -> ForceFn:
    """A broadcasting ``force_fn(s, alpha, Fz, mu) -> Fx`` over the plant's tire (Eq 30).

    Uses ``plant.tire.coefficients`` (App. B surfaces interpolated in mu) and
    ``plant.tire.forces`` (vsc may import ``plant.tire`` only). The function
    carries its interpolation table as ``force_fn.surface_table``: a :class:`FrictionEstimator`
    given it runs the compiled :func:`mu_estimator_kernel` over the same tire.
    """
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

    force_fn.surface_table = table  # type: ignore[attr-defined]
    return force_fn


# FrictionEstimator.p: parameters
(MP_MU_MIN, MP_MU_MAX, MP_MU_NOMINAL, MP_S_MIN, MP_FZ_MIN, MP_V_MIN, MP_FORCE_TOL_REL,
 MP_FORCE_TOL_ABS, MP_WIDTH_TOL, MP_TAU_FILTER, MP_HOLD_S, MP_TAU_DECAY) = range(12)
MP_N = 12
# FrictionEstimator.x: four blocks of 4 wheels (confident as 0.0 / 1.0)
MX_MU_HAT, MX_CONFIDENT, MX_T_UNCONFIDENT, MX_WIDTH = 0, 4, 8, 12
MX_N = 16


@njit(cache=True)
def mu_invert_kernel(p: np.ndarray, mu_grid: np.ndarray, tire_table: np.ndarray, fx: float,
                     s: float, alpha: float, fz: float) -> tuple[float, float, bool]:
    """Grid inversion of one wheel (Fig 40): ``(mu_star, width, consistent_any)``.

    ``tire_table[k]`` is the plant tire's coefficient row at ``mu_grid[k]``
    (``plant.tire.coefficients_nb(mu_grid, surface_table)``); forces by ``plant.tire.fx_fy``."""
    n = mu_grid.shape[0]
    target = abs(fx)
    tol = max(p[MP_FORCE_TOL_REL] * target, p[MP_FORCE_TOL_ABS])
    r = np.empty(n)
    k = -1
    k_nan = -1
    best = np.inf
    first_ok = -1
    last_ok = -1
    for j in range(n):
        rj = abs(tire.fx_fy(s, alpha, fz, tire_table[j])[0]) - target
        r[j] = rj
        a = abs(rj)
        # k as np.argmin(|r|): the first minimum, or the first NaN if there is one
        if np.isnan(a):
            if k_nan < 0:
                k_nan = j
        elif k < 0 or a < best:
            k = j
            best = a
        if a <= tol:
            if first_ok < 0:
                first_ok = j
            last_ok = j
    if k_nan >= 0 or k < 0:
        k = max(k_nan, 0)
    m = mu_grid[k]
    # refine by linear interpolation across a sign change next to the best node
    for j in (k - 1, k):
        if 0 <= j < n - 1 and r[j] <= 0.0 <= r[j + 1] and r[j + 1] > r[j]:
            m = mu_grid[j] + (mu_grid[j + 1] - mu_grid[j]) * (-r[j]) / (r[j + 1] - r[j])
            break
    if first_ok >= 0:
        lo = mu_grid[max(first_ok - 1, 0)]
        hi = mu_grid[min(last_ok + 1, n - 1)]
        return m, hi - lo, True  # conservative: includes the neighbouring nodes
    return m, np.inf, False


@njit(cache=True)
def mu_estimator_kernel(p: np.ndarray, x: np.ndarray, mu_grid: np.ndarray,
                        tire_table: np.ndarray, fx_hat: np.ndarray, s: np.ndarray,
                        alpha: np.ndarray, fz: np.ndarray, v: np.ndarray, dt: float,
                        mu_out: np.ndarray) -> None:
    """One update of the four-wheel friction estimator (Fig 40, Section 3.2.5) over the plant
    tire; the compiled :meth:`FrictionEstimator.update`.

    ``p = [mu_min, mu_max, mu_nominal, s_min, fz_min, v_min, force_tol_rel, force_tol_abs,
    width_tol, tau_filter, hold_s, tau_decay]``; ``x = [mu_hat 4, confident 4 (0/1),
    t_unconfident 4, width 4]`` (updated in place); ``mu_grid`` (G,), ``tire_table`` (G, NCOEF)
    the tire's coefficient rows at the grid; inputs of 4 wheels; ``mu_out`` receives mu_hat."""
    a_f = dt / (p[MP_TAU_FILTER] + dt)
    a_d = dt / (p[MP_TAU_DECAY] + dt)
    fz_min = p[MP_FZ_MIN]
    for i in range(4):
        usable = abs(s[i]) >= p[MP_S_MIN] and fz[i] >= fz_min and v[i] >= p[MP_V_MIN]
        conf = False
        width = np.inf
        mu_star = 0.0
        if usable:  # (an unusable wheel's inversion is never used: not inverted)
            mu_star, width, any_ok = mu_invert_kernel(p, mu_grid, tire_table, fx_hat[i], s[i],
                                                      alpha[i], fz[i])
            conf = any_ok and width <= p[MP_WIDTH_TOL]
        x[MX_WIDTH + i] = width
        afx = abs(fx_hat[i])
        tol = max(p[MP_FORCE_TOL_REL] * afx, p[MP_FORCE_TOL_ABS])
        lower = (afx - tol) / max(fz[i], fz_min) if fz[i] >= fz_min else 0.0
        mu = x[MX_MU_HAT + i]
        if conf:
            mu += a_f * (mu_star - mu)
            x[MX_T_UNCONFIDENT + i] = 0.0
        else:
            x[MX_T_UNCONFIDENT + i] += dt
            if x[MX_T_UNCONFIDENT + i] > p[MP_HOLD_S]:
                mu += a_d * (p[MP_MU_NOMINAL] - mu)
        # friction-circle lower bound (Eq 30: |Fx| <= mu Fz)
        mu = min(max(mu, lower, p[MP_MU_MIN]), p[MP_MU_MAX])
        x[MX_MU_HAT + i] = mu
        x[MX_CONFIDENT + i] = 1.0 if conf else 0.0
        mu_out[i] = mu


class FrictionEstimator:
    """Per-wheel friction coefficient from the observed force (Fig 40).

    ``update(fx_hat, s, alpha, fz, v, dt) -> (mu_hat, confident)``: arrays of 4 (fl, fr, rl, rr);
    slip [-], slip angle [rad], load [N], wheel-plane speed [m/s], elapsed time since the last
    update [s] (the estimator may run slower than the control loop). ``force_fn`` must accept
    numpy arrays of shape (4, n) and broadcast. Behaviour when mu is not observable: see the
    module docstring.

    Over the plant tire (``force_fn`` None or from :func:`tire_force_fn`) ``update`` runs
    :func:`mu_estimator_kernel` on the live arrays ``p``, ``x``, ``mu_grid`` and ``tire_table``
    (the tire's coefficient rows at the grid); with any other ``force_fn`` it runs the same
    steps in Python (``tire_table`` is None) on the same ``p`` and ``x``.
    """

    def __init__(self, params: MuEstimatorParams, force_fn: ForceFn | None = None) -> None:
        if force_fn is None:
            force_fn = tire_force_fn()
        if not callable(force_fn):
            raise TypeError("force_fn: expected a callable force_fn(s, alpha, Fz, mu) -> Fx")
        self.params = params
        self.force_fn = force_fn
        self.mu_grid = np.linspace(params.mu_min, params.mu_max, int(params.n_grid))
        self.p = np.array([params.mu_min, params.mu_max, params.mu_nominal, params.s_min,
                           params.fz_min, params.v_min, params.force_tol_rel,
                           params.force_tol_abs, params.width_tol, params.tau_filter,
                           params.hold_s, params.tau_decay], dtype=np.float64)
        self.x = np.zeros(MX_N)
        table = getattr(force_fn, "surface_table", None)
        self.tire_table: np.ndarray | None = None
        if table is not None:
            self.tire_table = tire.coefficients(self.mu_grid, table)
        self._mu_out = np.empty(4)
        self.reset()

    @property
    def mu_hat(self) -> np.ndarray:
        """The per-wheel estimates (a live view of ``x``)."""
        return self.x[MX_MU_HAT:MX_MU_HAT + 4]

    @property
    def confident(self) -> np.ndarray:
        """Whether each wheel's last update was confident (a copy)."""
        return self.x[MX_CONFIDENT:MX_CONFIDENT + 4] != 0.0

    @property
    def t_unconfident(self) -> np.ndarray:
        """Time since each wheel's last confident update [s] (a live view of ``x``)."""
        return self.x[MX_T_UNCONFIDENT:MX_T_UNCONFIDENT + 4]

    @property
    def width(self) -> np.ndarray:
        """Width of each wheel's mu-consistent interval at the last update (a live view)."""
        return self.x[MX_WIDTH:MX_WIDTH + 4]

    def reset(self, mu: float | None = None) -> None:
        self.mu_hat[:] = self.params.mu_nominal if mu is None else mu
        self.x[MX_CONFIDENT:MX_CONFIDENT + 4] = 0.0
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
        if self.tire_table is not None:
            args = [_f64(a) for a in (fx_hat, s, alpha, fz, v)]
            if any(a.shape != (4,) for a in args):
                raise ValueError("FrictionEstimator.update: fx_hat, s, alpha, fz, v must be 4 "
                                 f"wheels each, got shapes {[a.shape for a in args]}")
            mu_estimator_kernel(self.p, self.x, self.mu_grid, self.tire_table, *args, float(dt),
                                self._mu_out)
            return self._mu_out.copy(), self.confident
        return self._update_python(fx_hat, s, alpha, fz, v, dt)

    def _update_python(self, fx_hat: np.ndarray, s: np.ndarray, alpha: np.ndarray,
                       fz: np.ndarray, v: np.ndarray, dt: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`update` with a user ``force_fn`` (the steps of :func:`mu_estimator_kernel`)."""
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
        mu_hat, t_unc = self.mu_hat, self.t_unconfident
        for i in range(4):
            if conf[i]:
                mu_hat[i] += a_f * (mu_star[i] - mu_hat[i])
                t_unc[i] = 0.0
            else:
                t_unc[i] += dt
                if t_unc[i] > p.hold_s:
                    mu_hat[i] += a_d * (p.mu_nominal - mu_hat[i])
            # friction-circle lower bound (Eq 30: |Fx| <= mu Fz)
            mu_hat[i] = min(max(mu_hat[i], lower[i], p.mu_min), p.mu_max)
        self.x[MX_CONFIDENT:MX_CONFIDENT + 4] = conf
        return mu_hat.copy(), self.confident


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)
