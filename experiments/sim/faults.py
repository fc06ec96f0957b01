"""The actuators' own diagnosis in the closed loop: fault flags to the controller (issue 17).

A maneuver's ``[[faults]]`` (experiments/sim/maneuvers.py) go twice into a run: into the plant,
which applies them to the actuators' outputs from ``at_s`` (plant/faults.py, ``Vehicle.set_faults``),
and into this diagnosis, which raises each actuator's fault flag in the controller's inputs
(``vsc.faults.FAULT_INPUTS``) ``detection_delay_s`` later (``[faults]`` of vsc.toml) and clears it
the same delay after ``until_s``. A flag carries the kind (1 stuck, 2 lost, 3 limited) and a
value: the limit for ``limited``; for ``stuck`` the torque the actuator reports holding (its
measured torque, the plant's ``T_em_f``/``T_em_r``, a hub motor's ``T_em_fl..rr`` or
``T_ehb_*``: what an inverter's torque estimate or a caliper's pressure sensor gives), which
equals the file's ``value`` when given.

:func:`diagnosis_kernel` runs inside ``loop_inputs`` (both drivers); :func:`fault_block` packs
its parameter block ``[delay, meas_idx[N_ACT], F...]`` (``F`` the plant's table,
``plant.faults.pack_faults``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

from plant import faults as pf
from plant.state import MI

#: the measurement that reports each actuator's torque (-1: none on this plant)
MEAS_OF_ACTUATOR: tuple[int, ...] = tuple(
    MI.get({"motor_f": "T_em_f", "motor_r": "T_em_r"}.get(a, a.replace("brake", "T_ehb")
                                                          .replace("motor_", "T_em_")), -1)
    for a in pf.ACTUATORS)

FB_DELAY, FB_MEAS = 0, 1
FB_TABLE = FB_MEAS + pf.N_ACT


def fault_block(faults: Sequence[Any], delay_s: float) -> np.ndarray:
    """The loop's fault parameter block (module docstring)."""
    out = np.zeros(FB_TABLE + pf.N_FLT)
    out[FB_DELAY] = delay_s
    out[FB_MEAS:FB_TABLE] = MEAS_OF_ACTUATOR
    out[FB_TABLE:] = pf.pack_faults(list(faults))
    return out


@njit(cache=True)
def diagnosis_kernel(t: float, fb: np.ndarray, y: np.ndarray, inp: np.ndarray,
                     i_fault: int) -> None:
    """The flags of step ``t`` into ``inp[i_fault:i_fault + 2 N_ACT]`` (kinds, then values)."""
    n_act = pf.N_ACT
    for a in range(n_act):
        inp[i_fault + a] = 0.0
        inp[i_fault + n_act + a] = 0.0
    F = fb[FB_TABLE:]
    d = fb[FB_DELAY]
    for j in range(int(F[0])):
        b = 1 + j * pf.FW
        if not (F[b + pf.F_AT] + d <= t + pf.T_EPS and t + pf.T_EPS < F[b + pf.F_UNTIL] + d):
            continue
        a = int(F[b + pf.F_ACT])
        kind = int(F[b + pf.F_KIND])
        inp[i_fault + a] = kind
        v = 0.0
        if kind == pf.K_LIMITED:
            v = F[b + pf.F_VALUE]
        elif kind == pf.K_STUCK:
            mi = int(fb[FB_MEAS + a])
            v = y[mi] if mi >= 0 else F[b + pf.F_VALUE]
        inp[i_fault + n_act + a] = v
