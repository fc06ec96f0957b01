"""The plant's measurement kernels: the measurement vector at the state (:func:`_outputs`,
the hub car's motor columns :func:`_hub_outputs`), and what they share with
:func:`plant.vehicle.plant_step`: the views of the parameter blocks of ``P`` (:func:`_blocks`,
:func:`_coef`) and the electrical quantities at the state (:func:`_electrical`,
:func:`_electrical_hub`: motor power Eq 17, battery current Eq 15 and voltage Eq 14).

The measurements (``MEASUREMENT_NAMES``, the ``O_*`` slots of :mod:`plant.state`) are
described in :mod:`plant.vehicle`'s docstring. Moved here from ``plant/vehicle.py``
unchanged (session 7).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant import battery as bat
from plant import body as bd
from plant import chassis as ch
from plant import driveline as dl
from plant import engine as eng
from plant import motor as mot
from plant import tire
from plant.deriv import _deriv
from plant.integrators import _brake_torques
from plant.state import (
    B_BAT,
    B_CH,
    B_DF,
    B_DR,
    B_EHB,
    B_ENG,
    B_MF,
    B_MR,
    B_WH,
    C_DSW,
    C_TDRV,
    C_TEHB,
    C_TEMF,
    C_TEMR,
    E_PAMB,
    KP_COEF,
    KP_MODE,
    KP_OFFS,
    KS_AUX,
    KS_SC,
    KS_U,
    KS_WK,
    KS_X,
    MODE_CONVENTIONAL,
    MODE_HUB,
    MODE_HYBRID,
    MODE_IDEAL,
    N_CMD,
    N_SC,
    NX,
    O_AL,
    O_AX,
    O_AY,
    O_BETA,
    O_DELTA,
    O_DSW,
    O_EBATT,
    O_EBRAKE,
    O_EFUEL,
    O_ETIRE,
    O_FX,
    O_FY,
    O_FZ,
    O_GEAR,
    O_IBATT,
    O_IINV,
    O_MU,
    O_OM,
    O_P,
    O_PACC,
    O_PBATT,
    O_PC,
    O_PHI,
    O_PSI,
    O_R,
    O_S,
    O_SOC,
    O_T,
    O_TB,
    O_TEHB,
    O_TEMF,
    O_TEMFC,
    O_TEMR,
    O_TEMRC,
    O_TEMW,
    O_TEMWC,
    O_TENG,
    O_THS,
    O_TW,
    O_TWF,
    O_TWR,
    O_V,
    O_VBATT,
    O_VX,
    O_VY,
    O_WEMF,
    O_WEMR,
    O_X,
    O_Y,
    S_DF,
    S_DR,
    S_EBATT,
    S_EBRAKE,
    S_EFUEL,
    S_EHB,
    S_ETIRE,
    S_GEAR,
    S_HUB,
    S_SOC,
    S_TF,
    S_TICE,
    S_TR,
    SC_IB,
    SC_PC,
    SC_PEL,
    SC_TB1,
    SC_TSH,
    SC_VB,
    SC_WEMF,
    SC_WEMR,
    WK_K1,
)


@njit(cache=True)
def _electrical(x: np.ndarray, pb: np.ndarray, pmf: np.ndarray, pmr: np.ndarray,
                pdf: np.ndarray, pdr: np.ndarray, soc: float, sc: np.ndarray) -> None:
    """Motors' electrical power (Eq 17), battery current (Eq 15) and voltage (Eq 14) now."""
    wf = dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf)
    wr = dl.driveline_input_speed(x[S_DR:S_DR + 4], pdr)
    pel = (mot.motor_electrical_power(wf, x[S_TF], pmf)
           + mot.motor_electrical_power(wr, x[S_TR], pmr))
    ib = bat.battery_current(pel, soc, pb)
    sc[SC_PEL] = pel
    sc[SC_IB] = ib
    sc[SC_VB] = bat.battery_voltage(ib, soc, pb)
    sc[SC_WEMF] = wf
    sc[SC_WEMR] = wr


@njit(cache=True)
def _electrical_hub(x: np.ndarray, pb: np.ndarray, pmf: np.ndarray, pmr: np.ndarray,
                    soc: float, sc: np.ndarray) -> None:
    """As :func:`_electrical` for the four hub motors (motor speed = wheel speed); the axle
    "motor speed" slots hold the faster wheel of each axle (whose envelope is the narrower)."""
    pel = 0.0
    for i in range(4):
        pel += mot.motor_electrical_power(x[bd.OM + i], x[S_HUB + i], pmf if i < 2 else pmr)
    ib = bat.battery_current(pel, soc, pb)
    sc[SC_PEL] = pel
    sc[SC_IB] = ib
    sc[SC_VB] = bat.battery_voltage(ib, soc, pb)
    sc[SC_WEMF] = max(abs(x[bd.OM]), abs(x[bd.OM + 1]))
    sc[SC_WEMR] = max(abs(x[bd.OM + 2]), abs(x[bd.OM + 3]))


@njit(cache=True)
def _blocks(P: np.ndarray):  # type: ignore[no-untyped-def]
    """The parameter blocks of ``P`` (PARAM_BLOCKS order; empty ones are zero-length)."""
    o = KP_OFFS
    return (P[int(P[o + B_CH]):int(P[o + B_CH + 1])], P[int(P[o + B_WH]):int(P[o + B_WH + 1])],
            P[int(P[o + B_BAT]):int(P[o + B_BAT + 1])],
            P[int(P[o + B_MF]):int(P[o + B_MF + 1])],
            P[int(P[o + B_MR]):int(P[o + B_MR + 1])],
            P[int(P[o + B_DF]):int(P[o + B_DF + 1])],
            P[int(P[o + B_DR]):int(P[o + B_DR + 1])],
            P[int(P[o + B_EHB]):int(P[o + B_EHB + 1])],
            P[int(P[o + B_ENG]):int(P[o + B_ENG + 1])])


@njit(cache=True)
def _coef(P: np.ndarray) -> np.ndarray:
    """The tire coefficient rows (4, NCOEF), a view into ``P``."""
    i = int(P[KP_COEF])
    return P[i:i + 4 * tire.NCOEF].reshape((4, tire.NCOEF))


@njit(cache=True)
def _outputs(t: float, P: np.ndarray, S: np.ndarray, cmd: np.ndarray, out: np.ndarray,
             fresh: bool) -> None:
    """Fill the measurement vector at the state in ``S`` (the auxiliaries of one derivative
    evaluation, without its rates).
    ``fresh``: the brake torques/pressures and the electrical quantities in ``sc`` are
    already those of ``x`` (end of :func:`plant_step`), so they are not recomputed."""
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(P)
    coef = _coef(P)
    mode = int(P[KP_MODE])
    x = S[KS_X:KS_X + NX]
    u = S[KS_U:KS_U + N_CMD]
    aux = S[KS_AUX:KS_AUX + bd.N_AUX]
    sc = S[KS_SC:KS_SC + N_SC]
    k1 = S[KS_WK + WK_K1 * NX:KS_WK + (WK_K1 + 1) * NX]
    tb = sc[SC_TB1:SC_TB1 + 4]
    pcal = sc[SC_PC:SC_PC + 4]
    if mode == MODE_IDEAL:
        for i in range(4):
            tb[i] = u[C_TEHB + i]
            pcal[i] = 0.0
    elif not fresh:
        _brake_torques(x[S_EHB:S_EHB + 5], pe, pcal, tb)
    if mode == MODE_HYBRID:
        if not fresh:
            _electrical(x, pb, pmf, pmr, pdf, pdr, x[S_SOC], sc)
    elif mode == MODE_HUB:
        if not fresh:
            _electrical_hub(x, pb, pmf, pmr, x[S_SOC], sc)
    else:
        sc[SC_PEL] = 0.0
        sc[SC_IB] = 0.0
        sc[SC_VB] = 0.0
        sc[SC_WEMF] = 0.0
        sc[SC_WEMR] = 0.0
    # the auxiliaries (forces, loads, speeds, ax, ay, shaft torques) without the rates
    _deriv(x, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, False, k1, aux, sc, False)
    vx = x[ch.VX]
    vy = x[ch.VY]
    out[O_T] = t
    out[O_X] = x[ch.X]
    out[O_Y] = x[ch.Y]
    out[O_PSI] = x[ch.PSI]
    out[O_VX] = vx
    out[O_VY] = vy
    out[O_R] = x[ch.R]
    out[O_BETA] = math.atan2(vy, abs(vx)) if (abs(vx) + abs(vy)) > 1e-9 else 0.0
    out[O_AX] = aux[bd.A_AX]
    out[O_AY] = aux[bd.A_AY]
    out[O_PHI] = x[ch.PHI]
    out[O_P] = x[ch.P]
    out[O_DSW] = cmd[C_DSW]
    out[O_DELTA] = u[C_DSW]
    pa = pe[E_PAMB] if mode != MODE_IDEAL else 0.0
    for i in range(4):
        out[O_S + i] = x[bd.SL + i]
        out[O_FX + i] = aux[bd.A_FX + i]
        out[O_FY + i] = aux[bd.A_FY + i]
        out[O_FZ + i] = aux[bd.A_FZ + i]
        out[O_OM + i] = x[bd.OM + i]
        out[O_TEHB + i] = tb[i]
        out[O_PC + i] = pcal[i] - pa if mode != MODE_IDEAL else 0.0  # gauge
        out[O_AL + i] = x[bd.AL + i]
        out[O_V + i] = aux[bd.A_V + i]
        out[O_MU + i] = coef[i, tire.C_MU]
        out[O_THS + i] = sc[SC_TSH + i]
        out[O_TB + i] = aux[bd.A_TB + i]
    out[O_TW + 0] = x[S_DF + 2]
    out[O_TW + 1] = x[S_DF + 3]
    out[O_TW + 2] = x[S_DR + 2]
    out[O_TW + 3] = x[S_DR + 3]
    out[O_TWF] = 0.5 * (x[S_DF + 2] + x[S_DF + 3])
    out[O_TWR] = 0.5 * (x[S_DR + 2] + x[S_DR + 3])
    out[O_TEMF] = x[S_TF]
    out[O_TEMR] = x[S_TR]
    out[O_TEMFC] = u[C_TEMF]
    out[O_TEMRC] = u[C_TEMR]
    out[O_WEMF] = sc[SC_WEMF]
    out[O_WEMR] = sc[SC_WEMR]
    if mode == MODE_CONVENTIONAL:
        out[O_WEMF] = eng.engine_speed_in_gear(
            x[S_TICE], dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf), int(x[S_GEAR]), pg)
    out[O_IBATT] = sc[SC_IB]
    out[O_SOC] = x[S_SOC]
    out[O_VBATT] = sc[SC_VB]
    out[O_PBATT] = sc[SC_VB] * sc[SC_IB]
    out[O_PACC] = x[S_EHB + 4] - pa if mode != MODE_IDEAL else 0.0  # gauge
    out[O_TENG] = x[S_TICE]
    out[O_EBRAKE] = x[S_EBRAKE]
    out[O_EBATT] = x[S_EBATT]
    out[O_EFUEL] = x[S_EFUEL]
    out[O_ETIRE] = x[S_ETIRE]
    out[O_GEAR] = x[S_GEAR] if mode == MODE_CONVENTIONAL else 0.0
    if mode == MODE_HUB:
        _hub_outputs(x, u, pmf, pmr, sc, out)
    else:
        for i in range(4):
            out[O_TEMW + i] = 0.0
            out[O_TEMWC + i] = 0.0
            out[O_IINV + i] = 0.0


@njit(cache=True)
def _hub_outputs(x: np.ndarray, u: np.ndarray, pmf: np.ndarray, pmr: np.ndarray,
                 sc: np.ndarray, out: np.ndarray) -> None:
    """The hub car's motor columns: per wheel the actual torque, the clipped request and the
    inverter's DC current (its electrical power over the pack voltage); the axle columns
    ``T_em_f/r`` (and ``_cmd``) are the sums of the axle's two wheel motors (at the wheels:
    direct drive), ``twist_*`` stay 0 (no half-shafts)."""
    vb = sc[SC_VB]
    for i in range(4):
        th = x[S_HUB + i]
        out[O_TEMW + i] = th
        out[O_TEMWC + i] = u[C_TDRV + i]
        pe = mot.motor_electrical_power(x[bd.OM + i], th, pmf if i < 2 else pmr)
        out[O_IINV + i] = pe / vb if vb > 0.0 else 0.0
    out[O_TEMF] = x[S_HUB] + x[S_HUB + 1]
    out[O_TEMR] = x[S_HUB + 2] + x[S_HUB + 3]
    out[O_TEMFC] = u[C_TDRV] + u[C_TDRV + 1]
    out[O_TEMRC] = u[C_TDRV + 2] + u[C_TDRV + 3]
