"""The plant's right-hand side: the derivative of the mechanical states (body, motors,
drivelines, engine, energy integrals) at a processed command vector and brake torques.

:func:`_deriv` is what the integrators of :mod:`plant.integrators` step and what
:func:`plant.vehicle.plant_step`'s measurements evaluate (without the rates); the EHB and the
battery are integrated outside it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant import body as bd
from plant import driveline as dl
from plant import engine as eng
from plant import motor as mot
from plant.state import (
    C_DSW,
    C_TDRV,
    C_TEMF,
    C_TEMR,
    C_TENG,
    MODE_HUB,
    MODE_HYBRID,
    MODE_IDEAL,
    NX,
    S_DF,
    S_DR,
    S_EBRAKE,
    S_EFUEL,
    S_ETIRE,
    S_GEAR,
    S_HUB,
    S_TF,
    S_TICE,
    S_TR,
    SC_TENG,
    SC_TSH,
    SC_Z,
)


@njit(cache=True)
def _deriv(x: np.ndarray, u: np.ndarray, tbr: np.ndarray, mode: int, pc: np.ndarray,
           pw: np.ndarray, pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray,
           pdr: np.ndarray, pg: np.ndarray, coef: np.ndarray, split: bool,
           dx: np.ndarray, aux: np.ndarray, sc: np.ndarray, rates: bool = True) -> None:
    """Derivative of the mechanical states (body, motors, drivelines, engine, energy
    integrals); ``u`` is the processed (held) command vector (road-wheel angle in
    ``u[C_DSW]``, motor commands clipped); ``tbr[4]`` the brake torque magnitudes acting now.
    The EHB and the battery are integrated outside (see :func:`plant_step`): the EHB depends only on
    its requests, the battery only on the motors' power.

    ``split``: the explicit part of the split integrator only: without the half-shaft
    coupling (Eq 22's torque on side gears and wheels, the twist rates; see
    :func:`plant.driveline.shaft_matrix`), which :func:`_etd` integrates exponentially."""
    delta = u[C_DSW]
    tsh = sc[SC_TSH:SC_TSH + 4]
    zero = sc[SC_Z:SC_Z + 4]
    tbody = tsh
    for j in range(S_TF, NX):
        dx[j] = 0.0
    if mode == MODE_IDEAL:
        for i in range(4):
            tsh[i] = u[C_TDRV + i]
    elif mode == MODE_HUB:
        # one motor per wheel, direct drive: its torque acts on the wheel (no differential,
        # no half-shaft); the clipped requests ride in T_drive_* (plant_step)
        for i in range(4):
            th = x[S_HUB + i]
            dx[S_HUB + i] = mot.motor_torque_rate(th, u[C_TDRV + i], pmf if i < 2 else pmr)  # Eq 18
            tsh[i] = th
    else:
        xdf = x[S_DF:S_DF + 4]
        om = x[bd.OM:bd.OM + 4]
        if mode == MODE_HYBRID:
            xdr = x[S_DR:S_DR + 4]
            tf = x[S_TF]
            tr = x[S_TR]
            dx[S_TF] = mot.motor_torque_rate(tf, u[C_TEMF], pmf)  # Eq 18
            dx[S_TR] = mot.motor_torque_rate(tr, u[C_TEMR], pmr)
            if split:
                dl.driveline_input_deriv(tf, pdf, dx[S_DF:S_DF + 4])  # Eq 20, input only
                dl.driveline_input_deriv(tr, pdr, dx[S_DR:S_DR + 4])
                tbody = zero
            else:
                dl.driveline_deriv(xdf, tf, om[0], om[1], pdf, dx[S_DF:S_DF + 4])  # Eq 19-22
                dl.driveline_deriv(xdr, tr, om[2], om[3], pdr, dx[S_DR:S_DR + 4])
                dl.driveline_shaft_torques(xdf, om[0], om[1], pdf, tsh[0:2])
                dl.driveline_shaft_torques(xdr, om[2], om[3], pdr, tsh[2:4])
        else:  # conventional: V6 through the 6-speed automatic into the front differential
            tice = x[S_TICE]
            gear = int(x[S_GEAR])
            wc = dl.driveline_input_speed(xdf, pdf)  # cage speed (i_main = 1)
            dx[S_TICE] = eng.engine_torque_rate(tice, u[C_TENG], wc, gear, pg)
            t_in = eng.engine_axle_torque(tice, wc, gear, pg)
            sc[SC_TENG] = t_in
            if split:
                dl.driveline_input_deriv(t_in, pdf, dx[S_DF:S_DF + 4])
                tbody = zero
            else:
                dl.driveline_deriv(xdf, t_in, om[0], om[1], pdf, dx[S_DF:S_DF + 4])
                dl.driveline_shaft_torques(xdf, om[0], om[1], pdf, tsh[0:2])
                tsh[2] = 0.0  # rear wheels free-rolling
                tsh[3] = 0.0
            we = eng.engine_speed_in_gear(tice, wc, gear, pg)
            dx[S_EFUEL] = eng.engine_fuel_power(we, tice, pg)  # Eq 8 integrand
    bd.body_deriv(x, delta, tbody, tbr, pc, pw, coef, dx, aux, rates)
    dx[S_EBRAKE] = aux[bd.A_PBRAKE]
    dx[S_ETIRE] = aux[bd.A_PTIRE]
