"""The driver's pedals to the powertrain and the friction brakes, for ``none`` and the stock VSC.

:class:`BrakePedal` maps the brake pedal to the four brake-torque demands (Fig 46b's
progressive map); :func:`driver_kernel` adds the accelerator (Eq 60 on the hybrid car, the
engine on the conventional one), the hybrid brake blending (``vsc.stock``) and the production
TCS (``vsc.abs_tcs``). Both are compiled, for the controllers' compiled step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from vsc.abs_tcs import regen_latch_kernel, tcs_brake_kernel, tcs_kernel
from vsc.inputs import I_ERAT, I_FZ, I_MU, I_S, I_TENGMAX, I_THS, I_TMAXF, I_TMAXR, I_TMINF, I_TMINR, I_V
from vsc.stock import blend_kernel, hybrid_motor_torque_kernel


@dataclass(frozen=True)
class BrakePedal:
    """Driver brake pedal to friction brakes (and, hybrid, the motors) for ``none`` and stock.

    The total brake force follows the same progressive pedal map as the desired speed of Eq 63
    (Fig 46b: ``F = f_max (l b + (1 - l) b^2)``), so the deceleration a pedal asks for is the one
    the reference generator expects; it is split front/rear by a fixed balance (chosen: 60/40,
    typical of an SUV). On the hybrid car the motors take part of it (``blend``: a
    :data:`vsc.stock.BLEND_MODES` code; ``i_f``, ``i_r``: motor-to-wheel ratios). The wheel slip
    is then limited by the production ABS of :mod:`vsc.abs_tcs`. ``ideal_cap`` = 1 restores
    the former "ideal ABS" (each wheel's demand capped at ``mu Fz r_w``; off by default: the cap
    sits at or above the pure-slip peak and lets wheels lock under combined slip).
    """

    f_max: float  # N, full-pedal total brake force (vsc.toml [desired_speed] f_brake_max)
    linear: float  # share of the linear term (vsc.toml [desired_speed] brake_linear)
    r_w: float  # m, rolling radius
    front_share: float = 0.6
    ideal_cap: float = 0.0
    blend: float = 2.0  # vsc.stock.BLEND_MODES["envelope"]
    i_f: float = 1.0
    i_r: float = 1.0

    def packed(self) -> np.ndarray:
        return np.array([self.f_max, self.linear, self.r_w, self.front_share, self.ideal_cap,
                         self.blend, self.i_f, self.i_r])


@njit(cache=True)
def pedal_brakes_kernel(brake: float, bp: np.ndarray, mu: np.ndarray, fz: np.ndarray,
                        out: np.ndarray) -> None:
    """Brake pedal to the four brake-torque demands (:class:`BrakePedal`, packed), callable
    from numba. ``mu``, ``fz``: per-wheel friction and load for the optional ideal cap."""
    b = min(max(brake, 0.0), 1.0)
    f = bp[0] * (bp[1] * b + (1.0 - bp[1]) * b * b)  # Fig 46b, as Eq 63
    tf = 0.5 * bp[3] * f * bp[2]
    tr = 0.5 * (1.0 - bp[3]) * f * bp[2]
    out[0] = tf
    out[1] = tf
    out[2] = tr
    out[3] = tr
    if bp[4] != 0.0:
        for i in range(4):
            cap = mu[i] * max(fz[i], 0.0) * bp[2]
            if out[i] > cap:
                out[i] = cap


@njit(cache=True)
def driver_kernel(acc: float, brk: float, tract_gain: float, hybrid: bool, bp: np.ndarray,
                  p_at: np.ndarray, x_abs: np.ndarray, x_tcs: np.ndarray, inp: np.ndarray,
                  fric: np.ndarray, out3: np.ndarray) -> None:
    """The driver's pedals to the powertrain and the friction-brake demand (before the ABS),
    for ``none`` and the stock VSC. ``out3`` = [T_em_f, T_em_r, T_eng]; ``fric``: friction
    torques [N m]. ``tract_gain``: the Section 2.4 intervention; the TCS (vsc.abs_tcs) cuts each
    driven axle's tractive torque by its own gain."""
    pedal_brakes_kernel(brk, bp, inp[I_MU:I_MU + 4], inp[I_FZ:I_FZ + 4], fric)
    # the TCS works in the wheel's frame: the driver's request and the half-shaft torques at
    # each driven axle's wheels (the engine's ratio in the engaged gear, the motors' i_f, i_r)
    demand = np.zeros(2)
    measured = np.zeros(2)
    gain = np.ones(2)
    tcs_b = np.zeros(2)
    if hybrid:
        demand[0] = max(acc * tract_gain * inp[I_TMAXF], 0.0) * bp[6]
        demand[1] = max(acc * tract_gain * inp[I_TMAXR], 0.0) * bp[7]
        measured[1] = inp[I_THS + 2] + inp[I_THS + 3]
    else:
        demand[0] = max(acc * tract_gain * inp[I_TENGMAX], 0.0) * inp[I_ERAT]
    measured[0] = inp[I_THS] + inp[I_THS + 1]
    tcs_kernel(p_at, x_tcs, inp[I_S:I_S + 4], inp[I_V:I_V + 4], demand, measured, gain, tcs_b)
    if hybrid:
        # Eq 60's accelerator part; the brake part blended with the friction brakes
        regen_latch_kernel(p_at, x_abs, brk, inp[I_S:I_S + 4], inp[I_V:I_V + 4])
        blend_kernel(bp[5], brk, fric, inp[I_TMINF], inp[I_TMINR], bp[6], bp[7], x_abs[8:10],
                     fric, out3)
        out3[0] = hybrid_motor_torque_kernel(acc * tract_gain * gain[0], 0.0, inp[I_TMAXF],
                                             inp[I_TMINF]) + out3[0]
        out3[1] = hybrid_motor_torque_kernel(acc * tract_gain * gain[1], 0.0, inp[I_TMAXR],
                                             inp[I_TMINR]) + out3[1]
        out3[2] = 0.0
    else:
        out3[0] = 0.0
        out3[1] = 0.0
        out3[2] = acc * tract_gain * gain[0] * inp[I_TENGMAX]  # FWD: the front axle's TCS
    for i in range(4):
        fric[i] += tcs_b[i // 2]
    tcs_brake_kernel(p_at, inp[I_S:I_S + 4], inp[I_V:I_V + 4], fric)
