"""Reference generator (seed Sections 2.2, 5.3.1): desired yaw rate, sideslip limit, desired speed.

Frame: ISO 8855 (x forward, y left, z up; a left steer gives a positive yaw rate). The seed's
Eq 1-4 use F_y = -2 C alpha with *negative* cornering stiffnesses C (its understeer test reads
|aC_f| < |bC_r|); with our positive per-tire stiffnesses ``c_f = -C_f(seed)``, ``c_r = -C_r(seed)``
Eq 4 becomes (this is what is implemented, tested against the state-space bicycle of Eq A.9)::

    r_d(s)/delta(s) = (b1 s + b0) / (a2 s^2 + a1 s + a0)
    b1 = a M V^2 / (2 l c_r),   b0 = V
    a2 = M Iz V^2 / (4 l c_f c_r)
    a1 = ((c_f + c_r) Iz V + M V (a^2 c_f + b^2 c_r)) / (2 l c_f c_r)
    a0 = l + k_us V^2

so the steady-state gain is V / (l + k_us V^2) (V/l at k_us = 0, the kinematic value).

Three modes (``ReferenceParams.mode``):

* ``eq4``: the second-order transfer function above, realised in observable canonical form
  (the output is a state, so it stays continuous when V, hence the coefficients, change) and
  integrated by backward Euler (L-stable: the poles grow like 1/V at low speed).
* ``first_order``: the steady-state gain of Eq 4 followed by a first-order lag ``tau``.
* ``static``: the steady-state gain only.

Then Eq 5: |r_des| <= ay_factor * mu g / V. ``rdot_des`` is the backward difference of the
saturated output (what a yaw-acceleration error should be built from).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from plant.constants import G
from vsc.params import DesiredSpeedParams, NominalVehicle, ParameterError, ReferenceParams

__all__ = [
    "DesiredSpeed",
    "ReferenceGenerator",
    "UndersteerAdaptation",
    "YawReference",
    "beta_max",
    "beta_max_kernel",
]

_MODES = {"eq4": 0.0, "first_order": 1.0, "static": 2.0}
_DEG = math.pi / 180.0


@njit(cache=True)
def beta_max_kernel(mu: float, v: float) -> float:
    """Eq 7: beta_max = mu (10 deg - 7 deg (V / 40 m/s)^2), in rad, floored at 0."""
    b = mu * (10.0 - 7.0 * (v / 40.0) ** 2) * (math.pi / 180.0)  # Eq 7
    return b if b > 0.0 else 0.0


def beta_max(mu: float, v: float) -> float:
    """Sideslip limit of Eq 7 [rad] for friction ``mu`` and speed ``v`` [m/s] (>= 0)."""
    b = mu * (10.0 - 7.0 * (v / 40.0) ** 2) * _DEG  # Eq 7
    return b if b > 0.0 else 0.0


# parameter array layout of the yaw-reference kernel
_YM, _YIZ, _YA, _YB, _YCF, _YCR, _YMODE, _YTAU, _YAYF, _YVMIN, _YG = range(11)


@njit(cache=True)
def eq4_coefficients(p: np.ndarray, v: float, k_us: float) -> tuple:
    """(b1, b0, a2, a1, a0) of Eq 4 in the positive-stiffness (ISO) form, V regularised."""
    m, iz, a, b = p[_YM], p[_YIZ], p[_YA], p[_YB]
    cf, cr = p[_YCF], p[_YCR]
    l = a + b
    ve = max(v, p[_YVMIN])
    # below v_min: the model at v_min scaled by V/v_min, so r_des -> 0 at standstill
    scale = max(v, 0.0) / ve
    b1 = scale * a * m * ve * ve / (2.0 * l * cr)  # Eq 4 numerator (seed sign with C_r < 0)
    b0 = scale * ve  # Eq 4: V
    a2 = m * iz * ve * ve / (4.0 * l * cf * cr)  # Eq 4
    a1 = ((cf + cr) * iz * ve + m * ve * (a * a * cf + b * b * cr)) / (2.0 * l * cf * cr)  # Eq 4
    a0 = l + k_us * ve * ve  # Eq 4: k_us V^2 + l
    return b1, b0, a2, a1, a0


@njit(cache=True)
def yaw_reference_kernel(
    p: np.ndarray, x: np.ndarray, delta: float, vx: float, mu: float, k_us: float, dt: float
) -> tuple:
    """One step of the yaw reference. State x = [x1, x2, r_prev]. Returns (r_des, rdot_des)."""
    mode = p[_YMODE]
    b1, b0, a2, a1, a0 = eq4_coefficients(p, vx, k_us)
    if mode == 0.0:
        # Eq 4 in observable canonical form: x1' = -p1 x1 + x2 + q1 d, x2' = -p0 x1 + q0 d, y = x1
        p1 = a1 / a2
        p0 = a0 / a2
        q1 = b1 / a2
        q0 = b0 / a2
        r1 = x[0] + dt * q1 * delta
        r2 = x[1] + dt * q0 * delta
        det = 1.0 + dt * p1 + dt * dt * p0  # backward Euler: (I - dt A) x+ = x + dt B u
        x[0] = (r1 + dt * r2) / det
        x[1] = ((1.0 + dt * p1) * r2 - dt * p0 * r1) / det
        r_lin = x[0]
    elif mode == 1.0:
        gain = b0 / a0  # steady state of Eq 4
        tau = p[_YTAU]
        x[0] = (x[0] + dt / tau * gain * delta) / (1.0 + dt / tau)
        r_lin = x[0]
    else:
        r_lin = b0 / a0 * delta
    ve = max(vx, p[_YVMIN])
    r_lim = p[_YAYF] * mu * p[_YG] / ve  # Eq 5: |r| <= mu g / Vx
    r_des = min(max(r_lin, -r_lim), r_lim)
    rdot = (r_des - x[2]) / dt
    x[2] = r_des
    return r_des, rdot


class YawReference:
    """Desired yaw rate of Eq 4 saturated by Eq 5 (see the module docstring for the form).

    ``step(delta, vx, mu, k_us=None)``: road-wheel steer angle ``delta`` [rad] (handwheel/ratio),
    speed ``vx`` [m/s], friction ``mu``, optional understeer coefficient [s^2/m] (default the
    parameter's); returns ``(r_des [rad/s], rdot_des [rad/s^2])``.
    """

    def __init__(self, params: ReferenceParams, vehicle: NominalVehicle, dt: float = 1e-3) -> None:
        if params.mode not in _MODES:
            raise ParameterError(f"reference.mode: unknown mode {params.mode!r}")
        if not dt > 0:
            raise ParameterError(f"dt: must be > 0, got {dt!r}")
        self.params = params
        self.vehicle = vehicle
        self.dt = float(dt)
        self._p = np.array(
            [vehicle.m0, vehicle.izz0, vehicle.a, vehicle.b, params.c_f, params.c_r,
             _MODES[params.mode], params.tau, params.ay_factor, params.v_min, vehicle.g],
            dtype=np.float64,
        )
        self.state = np.zeros(3)

    def reset(self, delta: float = 0.0, vx: float = 0.0, mu: float = 1.0,
              k_us: float | None = None) -> None:
        """Zero the state, or start at the steady state of ``delta`` at ``vx`` when given."""
        self.state[:] = 0.0
        if delta != 0.0:
            k = self.params.k_us if k_us is None else k_us
            b1, b0, a2, a1, a0 = eq4_coefficients(self._p, vx, k)
            r_ss = b0 / a0 * delta
            if self.params.mode == "eq4":
                self.state[0] = r_ss
                self.state[1] = (a1 / a2) * r_ss - (b1 / a2) * delta  # x2 = p1 x1 - q1 d
            elif self.params.mode == "first_order":
                self.state[0] = r_ss
            lim = self.params.ay_factor * mu * self.vehicle.g / max(vx, self.params.v_min)
            self.state[2] = min(max(r_ss, -lim), lim)

    def steady_state_gain(self, vx: float, k_us: float | None = None) -> float:
        """r/delta at steady state: V / (l + k_us V^2) [1/s] (Eq 4 at s = 0)."""
        k = self.params.k_us if k_us is None else k_us
        _, b0, _, _, a0 = eq4_coefficients(self._p, vx, k)
        return b0 / a0

    def step(self, delta: float, vx: float, mu: float,
             k_us: float | None = None) -> tuple[float, float]:
        k = self.params.k_us if k_us is None else k_us
        return yaw_reference_kernel(self._p, self.state, delta, vx, mu, k, self.dt)


@njit(cache=True)
def understeer_kernel(p: np.ndarray, x: np.ndarray, beta: float, beta_lim: float,
                      dt: float) -> float:
    """k_us raised at k_us_rate while |beta| > beta_lim, relaxed at k_us_relax_rate otherwise."""
    k0, rate, kmax, relax = p[0], p[1], p[2], p[3]
    k = x[0]
    if abs(beta) > beta_lim:
        k = min(k + rate * dt, kmax)  # Section 5.3.2: raise k_us while |beta| > beta_max
    else:
        k = max(k - relax * dt, k0)
    x[0] = k
    return k


class UndersteerAdaptation:
    """Section 5.3.2 (end): while |beta| > beta_max, raise the understeer coefficient of Eq 4.

    Rule (rates from ``ReferenceParams``): k_us rises at ``k_us_rate`` [s^2/m per s] up to
    ``k_us_max`` while |beta| > beta_max, and falls back at ``k_us_relax_rate`` to the nominal
    ``k_us`` once |beta| <= beta_max (0 keeps the raised value, the seed's literal text).
    ``step(beta, beta_max) -> k_us`` [s^2/m].
    """

    def __init__(self, params: ReferenceParams, dt: float = 1e-3) -> None:
        self.params = params
        self.dt = float(dt)
        kmax = max(params.k_us_max, params.k_us)
        self._p = np.array([params.k_us, params.k_us_rate, kmax, params.k_us_relax_rate])
        self.state = np.array([params.k_us])

    def reset(self) -> None:
        self.state[0] = self.params.k_us

    @property
    def k_us(self) -> float:
        return float(self.state[0])

    def step(self, beta: float, beta_limit: float) -> float:
        return understeer_kernel(self._p, self.state, beta, beta_limit, self.dt)


# desired-speed parameter layout
_DFT, _DPT, _DVE, _DFB, _DBL, _DRL, _DCA, _DFR, _DM, _DG = range(10)


@njit(cache=True)
def tractive_force_kernel(p: np.ndarray, v: float, accel: float) -> float:
    """Fig 46a (chosen shape): F_t = accel * min(F_max, P_max / max(V, v_eps))."""
    a = min(max(accel, 0.0), 1.0)
    return a * min(p[_DFT], p[_DPT] / max(v, p[_DVE]))


@njit(cache=True)
def braking_force_kernel(p: np.ndarray, brake: float) -> float:
    """Fig 46b (chosen shape): F_b = F_max (l b + (1 - l) b^2), progressive in the pedal."""
    b = min(max(brake, 0.0), 1.0)
    lin = p[_DBL]
    return p[_DFB] * (lin * b + (1.0 - lin) * b * b)


@njit(cache=True)
def desired_speed_kernel(p: np.ndarray, x: np.ndarray, accel: float, brake: float,
                         dt: float) -> float:
    """Eq 63: V_des = V_x0 + int (F_t - F_b [- road load]) / M dt. State x = [V_des]."""
    v = x[0]
    f = tractive_force_kernel(p, v, accel) - braking_force_kernel(p, brake)
    if p[_DRL] != 0.0 and v > 0.0:
        f -= p[_DCA] * v * v + p[_DFR] * p[_DM] * p[_DG]  # road load (our addition, see TOML)
    v = v + dt * f / p[_DM]  # Eq 63
    if v < 0.0:
        v = 0.0
    x[0] = v
    return v


class DesiredSpeed:
    """Desired speed of Eq 63 from the pedal maps of Fig 46.

    Maps (the seed draws them, prints no numbers; shapes chosen, numbers in ``vsc.toml``):
    tractive ``F_t(V, a) = a * min(f_trac_max, p_trac_max / max(V, v_eps))`` (constant force,
    then constant power: 0.9 * 185 kW of both machines at the wheels); braking
    ``F_b(b) = f_brake_max (l b + (1 - l) b^2)`` (1 g at full pedal, soft early stroke).
    With ``road_load`` the aero and rolling resistance at V_des are subtracted (Eq 63 prints
    none). ``step(accel, brake) -> V_des`` [m/s]; pedals in 0..1; V_des >= 0.
    """

    def __init__(self, params: DesiredSpeedParams, m0: float, v0: float = 0.0, dt: float = 1e-3,
                 g: float = G) -> None:
        self.params = params
        self.dt = float(dt)
        self.v0 = float(v0)
        self._p = np.array(
            [params.f_trac_max, params.p_trac_max, params.v_eps, params.f_brake_max,
             params.brake_linear, 1.0 if params.road_load else 0.0, params.c_aero, params.f_roll,
             m0, g], dtype=np.float64)
        self.state = np.array([self.v0])

    def reset(self, v0: float | None = None) -> None:
        if v0 is not None:
            self.v0 = float(v0)
        self.state[0] = self.v0

    @property
    def v_des(self) -> float:
        return float(self.state[0])

    def tractive_force(self, v: float, accel: float) -> float:
        return tractive_force_kernel(self._p, v, accel)

    def braking_force(self, brake: float) -> float:
        return braking_force_kernel(self._p, brake)

    def road_load(self, v: float) -> float:
        p = self.params
        return p.c_aero * v * v + p.f_roll * self._p[_DM] * self._p[_DG] if p.road_load else 0.0

    def step(self, accel: float, brake: float) -> float:
        return desired_speed_kernel(self._p, self.state, accel, brake, self.dt)


def plant_handling_terms(vehicle: NominalVehicle, mu: float = 1.0,
                         handling: Any = None) -> tuple[float, float, float]:
    """``(k_us, c_f, c_r)`` consistent with the plant the controller drives (issue 11 item 9):
    the per-tire cornering stiffness of the plant's tire model (``plant.tire``, with its load
    sensitivity when the vehicle's ``[handling]`` option has one) at the nominal static loads,
    the front one effective through the plant's lumped steer compliance D
    (``c / (1 + 2 D c)``, D per N of front-axle lateral force), and Eq 2's understeer
    coefficient at s = 0, ``k_us = M (b/(2 c_f) - a/(2 c_r)) / l``. The App. B plant gives
    ``k_us ~ 0`` (neutral steer), the "suv" option about 4.8e-3 s^2/m (2.7 deg/g).
    ``handling``: a ``plant.params.HandlingParams`` (default: the package vehicle's)."""
    from plant import tire  # vsc may import plant.tire only

    hd = tire.default_handling() if handling is None else handling
    coef = tire.coefficients(mu, tire.surface_table(None, hd))[0]
    m, a, b, g = vehicle.m0, vehicle.a, vehicle.b, vehicle.g
    l = a + b  # noqa: E741
    cf = tire.cornering_stiffness(m * g * b / (2 * l), coef)
    cr = tire.cornering_stiffness(m * g * a / (2 * l), coef)
    d = hd.compliance_f if hd.model == "suv" else 0.0
    cf = cf / (1.0 + 2.0 * d * cf)
    return m * (b / (2 * cf) - a / (2 * cr)) / l, cf, cr


def consistent_reference_params(ref: ReferenceParams, vehicle: NominalVehicle
                                ) -> ReferenceParams:
    """``ref`` with k_us, c_f, c_r from :func:`plant_handling_terms` when
    ``k_us_source = "plant"``; unchanged for ``"value"``."""
    if ref.k_us_source != "plant":
        return ref
    import dataclasses

    k, cf, cr = plant_handling_terms(vehicle)
    return dataclasses.replace(ref, k_us=max(k, 0.0), c_f=cf, c_r=cr)


class ReferenceGenerator:
    """Section 5.3.1 in one object: yaw reference (Eq 4-5), Eq 7, the k_us rule, Eq 63.

    ``step(delta, vx, mu, beta, accel, brake)`` -> ``(r_des, rdot_des, vx_des, beta_max, k_us)``.
    The k_us used at a step is the one adapted from the *previous* step's beta (causal).
    ``adapt=False``: the nominal target (k_us fixed), what the KPIs of every controller use.
    """

    def __init__(self, ref: ReferenceParams, speed: DesiredSpeedParams, vehicle: NominalVehicle,
                 v0: float = 0.0, dt: float = 1e-3, adapt: bool = True) -> None:
        self.adapt = bool(adapt)  # False: k_us stays nominal (no Section 5.3.2 adaptation)
        ref = consistent_reference_params(ref, vehicle)  # k_us_source (issue 11 item 9)
        self.params = ref
        self.yaw = YawReference(ref, vehicle, dt)
        self.understeer = UndersteerAdaptation(ref, dt)
        self.speed = DesiredSpeed(speed, vehicle.m0, v0, dt, vehicle.g)

    def reset(self, v0: float | None = None) -> None:
        self.yaw.reset()
        self.understeer.reset()
        self.speed.reset(v0)

    def step(self, delta: float, vx: float, mu: float, beta: float, accel: float,
             brake: float) -> tuple[float, float, float, float, float]:
        k = self.understeer.k_us
        r_des, rdot = self.yaw.step(delta, vx, mu, k)
        bmax = beta_max_kernel(mu, vx)
        if self.adapt:
            self.understeer.step(beta, bmax)
        v_des = self.speed.step(accel, brake)
        return r_des, rdot, v_des, bmax, k
