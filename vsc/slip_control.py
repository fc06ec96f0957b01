"""Per-wheel slip tracking SMC with force compensation (seed Section 5.3.4, Eq 96-111).

Slip dynamics (Eq 96): s' = -r_w^2 Fx/(I_w V) - (V'/V)(s + 1) + r_w T/(I_w V).
Surface (Eq 97): S = c (s - s_des) + d int(s - s_des) dt.
Law (Eq 111): T = -(I_w K / (r_w c)) sat(S/Phi) + r_w Fx_hat, K = 2 c g + V_k (k + c r + 2 d)
(Eq 110), Fx_hat from the force observer (vsc.observer, Eq 58-59).

Erratum. The printed Eq 108 (the law without compensation) has
``-(I_w/r_w) V_imax (k/c k + r + 2 d/c)``; from Eq 100 with the gain of Eq 106,
``-(I_w/(r_w c)) K = -r_w Fx_max - 2 (I_w/r_w) g - (I_w/r_w) V_imax (k/c + r + 2 d/c)``:
the second ``k`` is stray. :func:`eq108_amplitude` implements the derived form (tested
against Eq 106); the law we run is Eq 111 with the gain of Eq 110 (:func:`eq110_gain`).

Low speed (ours): slip is computed as ``s = (r_w omega - V) / max(V, v_min)`` and the
integral is frozen while V < v_min. With ``gain_schedule`` the current max(V, v_min) replaces
V_imax in Eq 110 (Eq 105 bounds K with the actual V_i, so this is still a valid SMC gain);
this keeps the boundary-layer pole K/(V Phi) bounded, where the fixed V_imax gain would drive
it past the 1 kHz stability limit below ~2.5 m/s. Anti-windup as in vsc.sliding_mode
(conditional integration + clamp at i_max).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant.constants import G
from vsc.params import NominalVehicle, SlipSMCParams

__all__ = ["SlipController", "eq106_gain", "eq108_amplitude", "eq110_gain", "slip_kernel"]

_C, _D, _K, _PHI, _R, _VMAX, _SCHED, _VMIN, _IMAX, _IW, _RW, _G = range(12)


def eq110_gain(p: SlipSMCParams, v_i: float, g: float = G) -> float:
    """K of Eq 110 with V_imax replaced by ``v_i``."""
    return 2.0 * p.c * g + v_i * (p.k + p.c * p.r + 2.0 * p.d)  # Eq 110


def eq106_gain(p: SlipSMCParams, fx_max: float, r_w: float, i_w: float, g: float = G) -> float:
    """K of Eq 106 (no force compensation)."""
    return p.c * r_w**2 / i_w * fx_max + 2.0 * p.c * g + p.v_max * (p.k + p.c * p.r + 2.0 * p.d)


def eq108_amplitude(p: SlipSMCParams, fx_max: float, r_w: float, i_w: float,
                    g: float = G) -> float:
    """Torque amplitude of Eq 108 as derived from Eq 100 + Eq 106 (erratum fixed) [N m]."""
    return (r_w * fx_max + 2.0 * i_w / r_w * g
            + i_w / r_w * p.v_max * (p.k / p.c + p.r + 2.0 * p.d / p.c))  # Eq 108 (corrected)


@njit(cache=True)
def slip_kernel(p: np.ndarray, x: np.ndarray, s_des: np.ndarray, omega: np.ndarray,
                v: np.ndarray, fx_hat: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Eq 111 for 4 wheels. x = [I_0..I_3, s_0..s_3] (integrals, last regularised slips)."""
    c, d, phi, imax = p[_C], p[_D], p[_PHI], p[_IMAX]
    iw, rw, vmin = p[_IW], p[_RW], p[_VMIN]
    for i in range(4):
        vi = v[i]
        vreg = vi if vi > vmin else vmin
        s = (rw * omega[i] - vi) / vreg  # slip, regularised at low speed
        x[4 + i] = s
        e = s - s_des[i]
        vk = vreg if p[_SCHED] != 0.0 else p[_VMAX]
        kk = 2.0 * c * p[_G] + vk * (p[_K] + c * p[_R] + 2.0 * d)  # Eq 110
        i_old = x[i]
        s_old = c * e + d * i_old
        if vi >= vmin and not (abs(s_old) >= phi and e * s_old > 0.0):
            i_new = i_old + e * dt
            if i_new > imax:
                i_new = imax
            elif i_new < -imax:
                i_new = -imax
            x[i] = i_new
        ss = c * e + d * x[i]  # Eq 97
        q = ss / phi
        if q > 1.0:
            q = 1.0
        elif q < -1.0:
            q = -1.0
        out[i] = -iw * kk / (rw * c) * q + rw * fx_hat[i]  # Eq 111


class SlipController:
    """Four slip SMCs (wheel order fl, fr, rl, rr).

    ``step(s_des, omega, v_wheel, fx_hat, out=None) -> T`` : desired slips [-], wheel speeds
    omega [rad/s], wheel-plane speeds V_i [m/s] (Eq 37-40), observed longitudinal forces [N];
    returns the net wheel torque demands T_i [N m] (drive positive), written into ``out`` when
    given (no allocation). ``slip`` holds the regularised slips of the last step.
    """

    def __init__(self, params: SlipSMCParams, vehicle: NominalVehicle, dt: float = 1e-3) -> None:
        self.params = params
        self.dt = float(dt)
        self._p = np.array(
            [params.c, params.d, params.k, params.phi, params.r, params.v_max,
             1.0 if params.gain_schedule else 0.0, params.v_min, params.i_max,
             vehicle.i_w, vehicle.r_w, vehicle.g], dtype=np.float64)
        self.state = np.zeros(8)

    def reset(self) -> None:
        self.state[:] = 0.0

    @property
    def slip(self) -> np.ndarray:
        return self.state[4:8].copy()

    @property
    def integral(self) -> np.ndarray:
        return self.state[0:4].copy()

    def step(self, s_des: np.ndarray, omega: np.ndarray, v_wheel: np.ndarray, fx_hat: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            out = np.empty(4)
        slip_kernel(self._p, self.state, np.asarray(s_des, dtype=np.float64),
                    np.asarray(omega, dtype=np.float64), np.asarray(v_wheel, dtype=np.float64),
                    np.asarray(fx_hat, dtype=np.float64), self.dt, out)
        return out
