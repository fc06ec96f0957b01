"""Production-like wheel-slip limiters of the stock car: ABS (per wheel) and TCS (per driven axle).

The seed names both ("earlier activation of slip controllers (ABS, TCS)", Section 4.2) and
models neither; a 2008 SUV has both as standard. Used by ``none`` and the stock fuzzy VSC
(the proposed VSC regulates slip itself, Eq 96-111).

* :func:`abs_kernel` (anti-lock braking): the three-phase pressure cycle of production units,
  pressure *increase*, *hold*, *decrease* (Subaru/Honda/BMW service descriptions: "the pressure
  reduction control has three modes: pressure intensifying, pressure retaining, and pressure
  reducing"; 5-12 control cycles per second). Triggered on wheel slip with hysteresis, per
  wheel: a wheel whose braking slip exceeds ``s_on`` enters ABS control, its brake-torque
  ceiling starting from the torque it measures; while the slip stays beyond ``s_on`` the
  ceiling falls at ``rate_dec`` (outlet valve open), between ``s_off`` and ``s_on`` it is held
  (both valves closed), and once the slip has recovered below ``s_off`` it rises at
  ``rate_inc`` (inlet valve pulsed, slower than the dump). The wheel leaves ABS control when
  the demanded torque falls below the ceiling. Below ``v_min`` the slip is not measurable and
  the ABS passes the demand. The rear axle runs *select-low* (a rear wheel gets at most the ceiling
  of the other while that one is under control), as production ABS does for stability on split
  friction (BMW service text: "Select Low control at the rear axle for the purpose of
  increasing stability").
* :func:`regen_latch_kernel`: an axle's regenerative braking is switched off (latched until
  the brake pedal is released) once one of its wheels exceeds the ABS slip threshold or is
  under ABS control: the motor brakes both wheels through the open differential and the ABS
  cannot modulate it per wheel (usual practice of hybrid brake blending).
* :func:`tcs_kernel` (traction control): per driven axle, a gain on the positive (tractive)
  torque, cut at ``cut_rate`` while the larger drive slip of the axle's wheels exceeds
  ``s_on`` and restored at ``rec_rate`` once it is below ``s_off`` (engine/motor torque
  intervention of production TCS), and :func:`tcs_brake_kernel`: a brake torque on a wheel
  that spins beyond ``s_on`` and faster than the other wheel of its axle (the brake
  intervention of production TCS, which stands in for a differential lock: through an open
  differential a cut of the axle torque alone cannot stop one unloaded wheel spinning).

Parameter layout ``p`` (packed by :class:`AbsTcs`): see ``_P``; states ``x_abs`` = [ceiling x4,
active x4, regeneration off front, rear], ``x_tcs`` = [gain front, gain rear].
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vsc.params import AbsTcsParams

__all__ = ["AbsTcs", "abs_kernel", "regen_latch_kernel", "tcs_brake_kernel", "tcs_kernel"]
N_X_ABS = 10

# packed parameters
(_ON, _SON, _SOFF, _RDEC, _RINC, _VMIN, _TON, _TSON, _TSOFF, _TCUT, _TREC, _TKB, _DT) = range(13)
N_P = 13


@njit(cache=True)
def abs_kernel(p: np.ndarray, x: np.ndarray, demand: np.ndarray, slip: np.ndarray,
               t_meas: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """Brake torques [N m] passed to the EHB: ``demand`` limited per wheel by the ABS ceiling.
    ``slip``, ``t_meas`` (measured brake torque), ``v`` (wheel-plane speed): per wheel."""
    dt = p[_DT]
    for i in range(4):
        d = demand[i]
        if p[_ON] == 0.0 or v[i] < p[_VMIN]:
            x[4 + i] = 0.0
            out[i] = d
            continue
        s = slip[i]
        if x[4 + i] == 0.0:
            if s < -p[_SON] and d > 0.0:  # incipient lock: enter ABS control
                x[4 + i] = 1.0
                x[i] = min(d, max(t_meas[i], 0.0))
        if x[4 + i] != 0.0:
            c = x[i]
            if s < -p[_SON]:
                c = max(c - p[_RDEC] * dt, 0.0)  # pressure decrease
            elif s > -p[_SOFF]:
                c = c + p[_RINC] * dt  # pressure increase (re-apply)
            # else: pressure hold
            x[i] = c
            if d <= c:  # the driver asks less than the wheel takes: ABS control ends
                x[4 + i] = 0.0
                out[i] = d
            else:
                out[i] = c
        else:
            out[i] = d
    # rear select-low: a rear wheel takes at most the ceiling of the other rear wheel while that
    # one is under ABS control (a VSC brake on one rear wheel alone is not cut: the unbraked
    # wheel never enters ABS control)
    o2 = min(out[2], x[3]) if x[7] != 0.0 else out[2]
    o3 = min(out[3], x[2]) if x[6] != 0.0 else out[3]
    out[2] = o2
    out[3] = o3


@njit(cache=True)
def regen_latch_kernel(p: np.ndarray, x: np.ndarray, brake: float, slip: np.ndarray,
                       v: np.ndarray) -> None:
    """Update x[8:10], the per-axle "no regeneration" latches (see the module docstring)."""
    for a in range(2):
        if brake <= 0.0 or p[_ON] == 0.0:
            x[8 + a] = 0.0
            continue
        for i in (2 * a, 2 * a + 1):
            if x[4 + i] != 0.0 or (slip[i] < -p[_SON] and v[i] >= p[_VMIN]):
                x[8 + a] = 1.0


@njit(cache=True)
def tcs_kernel(p: np.ndarray, x: np.ndarray, slip: np.ndarray, v: np.ndarray) -> None:
    """Update the axle gains x = [g_front, g_rear] in [0, 1] from the drive slips."""
    dt = p[_DT]
    for a in range(2):
        g = x[a]
        if p[_TON] == 0.0:
            x[a] = 1.0
            continue
        s = max(slip[2 * a], slip[2 * a + 1])
        if max(v[2 * a], v[2 * a + 1]) < p[_VMIN]:
            s = 0.0
        if s > p[_TSON]:
            g = max(g - p[_TCUT] * dt, 0.0)
        elif s < p[_TSOFF]:
            g = min(g + p[_TREC] * dt, 1.0)
        x[a] = g


@njit(cache=True)
def tcs_brake_kernel(p: np.ndarray, slip: np.ndarray, v: np.ndarray, fric: np.ndarray) -> None:
    """Add the TCS brake torque [N m] to ``fric``: on a wheel spinning beyond ``s_on`` *and*
    faster than the other wheel of its axle, proportional to the smaller excess. Both wheels
    spinning alike are left to the torque cut: braking them would fight the drive torque."""
    if p[_TON] == 0.0:
        return
    for i in range(4):
        e = min(slip[i] - p[_TSON], slip[i] - slip[i ^ 1])  # i ^ 1: the other wheel of the axle
        if e > 0.0 and v[i] >= p[_VMIN]:
            fric[i] += p[_TKB] * e


class AbsTcs:
    """ABS and TCS of one car: packed parameters and states, for the Python controllers."""

    def __init__(self, params: AbsTcsParams, dt: float = 1e-3) -> None:
        self.params = params
        self.p = packed(params, dt)
        self.x_abs = np.zeros(N_X_ABS)
        self.x_tcs = np.ones(2)

    def reset(self) -> None:
        self.x_abs[:] = 0.0
        self.x_tcs[:] = 1.0

    @property
    def abs_active(self) -> np.ndarray:
        return self.x_abs[4:8] != 0.0


def packed(params: AbsTcsParams, dt: float) -> np.ndarray:
    """The parameter array of :func:`abs_kernel` / :func:`tcs_kernel`."""
    q = params
    return np.array([1.0 if q.abs_on else 0.0, q.abs_slip_on, q.abs_slip_off, q.abs_rate_dec,
                     q.abs_rate_inc, q.v_min, 1.0 if q.tcs_on else 0.0, q.tcs_slip_on,
                     q.tcs_slip_off, 1.0 / q.tcs_cut_time, 1.0 / q.tcs_recover_time,
                     q.tcs_brake_gain, float(dt)])
