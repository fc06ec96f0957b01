"""Supervisory logic of the stock VSC (seed Sections 2.3, 2.4 and 4.2).

* :func:`brake_wheel_selection`: Table 1 / Section 2.3 decision block: a corrective yaw moment
  is made by braking one wheel, the outer front when the moment opposes the turn (oversteer)
  and the inner rear when it follows the turn (understeer); brake torque 2 |M| r_w / t.
* :class:`TorqueIntervention`: Section 2.4: the VSC cuts the driver's tractive torque (engine,
  or the accelerator part of Eq 60) while |beta| exceeds the Eq 7 limit. Ours: the cut is a
  gain g in [0, 1] ramping to 0 in ``cut_time`` while |beta| > beta_max and back to 1 in
  ``recover_time`` afterwards (a ramp, not a switch, to avoid torque chatter at the threshold);
  only positive (tractive) torque is cut, braking/regeneration passes unchanged.
* :func:`hybrid_motor_torque`: Eq 60 (Section 4.2): T_EM = a T_EMmax(w) + b T_EMmin(w), the
  pedals mapped straight onto the motor's torque envelope (T_EMmin < 0 is the regen limit).
* :func:`blend_kernel`: the driver's brake demand shared between the axle motors and the
  friction brakes (Section 4.2: the driver's "braking command ... is satisfied by the electric
  motors, instead of the engine"), so the hybrid car does not brake twice.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vsc.params import StockParams

__all__ = [
    "BLEND_MODES",
    "TorqueIntervention",
    "blend_kernel",
    "brake_wheel_selection",
    "hybrid_motor_torque",
    "intervention_kernel",
    "wheel_selection_kernel",
]

FL, FR, RL, RR = 0, 1, 2, 3

#: ``[stock] brake_blend`` -> the mode code of :func:`blend_kernel`
BLEND_MODES = {"none": 0.0, "eq60": 1.0, "envelope": 2.0}


def hybrid_motor_torque(accel: float, brake: float, t_em_max: float, t_em_min: float) -> float:
    """Eq 60: motor torque command from the pedals (0..1) and the motor's limits at its speed."""
    a = min(max(accel, 0.0), 1.0)
    b = min(max(brake, 0.0), 1.0)
    return a * t_em_max + b * t_em_min  # Eq 60


#: :func:`hybrid_motor_torque` compiled, for composers that run the loop in numba (the same
#: source, so the same arithmetic)
hybrid_motor_torque_kernel = njit(cache=True)(hybrid_motor_torque)


@njit(cache=True)
def blend_kernel(mode: float, brake: float, demand: np.ndarray, t_em_min_f: float,
                 t_em_min_r: float, i_f: float, i_r: float, regen_off: np.ndarray,
                 fric: np.ndarray, regen: np.ndarray) -> None:
    """Hybrid brake blending of the driver's demand (wheel torques ``demand`` [N m], >= 0).

    ``mode`` 2 (envelope): each axle's motor takes the axle's demand up to its regenerative
    limit ``-T_EMmin i`` at the wheels, the friction brakes the rest (half per wheel); 1 (eq60):
    the motor takes ``-b T_EMmin i`` (Eq 60), at most the demand, friction the rest; 0 (none):
    Eq 60 on top of the full friction demand. In modes 1-2 an axle whose ``regen_off`` flag
    is set (front, rear: a wheel near lock or under ABS control, vsc.abs_tcs) regenerates
    nothing (the open differential cannot modulate one wheel): friction takes the whole demand.
    ``fric``: friction torques [N m]; ``regen``: motor torques [N m] at the motor shafts (<= 0), front and rear."""
    b = min(max(brake, 0.0), 1.0)
    for a in range(2):
        tmin = t_em_min_f if a == 0 else t_em_min_r
        i = i_f if a == 0 else i_r
        d0 = demand[2 * a]
        d1 = demand[2 * a + 1]
        if mode == 0.0:
            regen[a] = b * tmin  # Eq 60
            fric[2 * a] = d0
            fric[2 * a + 1] = d1
            continue
        cap = -tmin * i if mode == 2.0 else -b * tmin * i
        if regen_off[a] != 0.0:
            cap = 0.0
        r = min(d0 + d1, max(cap, 0.0))  # regenerated wheel torque of the axle
        regen[a] = -r / i
        fric[2 * a] = max(d0 - 0.5 * r, 0.0)
        fric[2 * a + 1] = max(d1 - 0.5 * r, 0.0)


@njit(cache=True)
def wheel_selection_kernel(m_corr: float, turn: float, track: float, r_w: float,
                           out: np.ndarray) -> int:
    """Brake torques for a corrective moment (Table 1); returns the braked wheel index or -1."""
    for i in range(4):
        out[i] = 0.0
    if m_corr == 0.0:
        return -1
    t_b = 2.0 * abs(m_corr) * r_w / track  # a brake force F at half-track t/2 gives |M| = F t/2
    pro = turn * m_corr > 0.0  # moment in the turning direction: understeer correction
    if pro:
        w = RL if turn > 0.0 else RR  # inner rear
    else:
        # contra-cornering (oversteer) or straight ahead: outer front, i.e. the front wheel on the
        # side whose braking gives the moment's sign (left wheels give a positive moment)
        w = FL if m_corr > 0.0 else FR
    out[w] = t_b
    return w


def brake_wheel_selection(m_corr: float, turn: float, track: float, r_w: float,
                          out: np.ndarray | None = None) -> np.ndarray:
    """Brake torques [N m] (fl, fr, rl, rr) making the corrective yaw moment ``m_corr`` [N m].

    ``turn``: turning direction, any quantity with its sign (r_des or the steer angle; > 0 left).
    Oversteer correction (moment against the turn) brakes the outer front wheel, understeer
    correction (moment with the turn) the inner rear (seed Table 1, Bosch ESP convention).
    """
    if out is None:
        out = np.zeros(4)
    wheel_selection_kernel(m_corr, turn, track, r_w, out)
    return out


@njit(cache=True)
def intervention_kernel(p: np.ndarray, x: np.ndarray, t_driver: float, beta: float,
                        beta_lim: float, dt: float) -> float:
    """p = [cut_time, recover_time]; x = [gain]. Returns the torque passed on."""
    g = x[0]
    if abs(beta) > beta_lim:
        g = max(g - dt / p[0], 0.0)
    else:
        g = min(g + dt / p[1], 1.0)
    x[0] = g
    return g * t_driver if t_driver > 0.0 else t_driver


class TorqueIntervention:
    """Section 2.4 engine/motor torque intervention.

    ``step(t_driver, beta, beta_max) -> torque`` [N m]: the driver's torque request (engine
    torque, or motor torque of Eq 60), the sideslip [rad] and the Eq 7 limit [rad].
    ``gain`` is the current cut factor (1 = no intervention).
    """

    def __init__(self, params: StockParams, dt: float = 1e-3) -> None:
        self.params = params
        self.dt = float(dt)
        self._p = np.array([params.cut_time, params.recover_time])
        self.state = np.ones(1)

    def reset(self) -> None:
        self.state[0] = 1.0

    @property
    def gain(self) -> float:
        return float(self.state[0])

    @property
    def active(self) -> bool:
        return self.state[0] < 1.0

    def step(self, t_driver: float, beta: float, beta_limit: float) -> float:
        return intervention_kernel(self._p, self.state, t_driver, beta, beta_limit, self.dt)
