"""The simulated vehicle (the seed's EcoDYN): body + powertrain + brakes, fixed-step RK4.

``Vehicle(params, powertrain="hybrid"|"conventional"|"ideal")``; ``reset(speed=...)``;
``step(commands) -> Measurements`` advances one 1 ms control step (zero-order hold on the
commands) with ``substeps`` RK4 sub-steps, all inside one njit call.

Command vector (``COMMAND_NAMES``; ``Commands`` builds it):

* ``delta_sw``      handwheel angle [rad, + left]; road-wheel angle = delta_sw / ratio (clipped)
* ``T_em_f, T_em_r`` motor torque requests [Nm at the motor shaft] (hybrid)
* ``T_ehb_fl..rr``   brake torque requests per wheel [Nm, >= 0] (EHB in hybrid/conventional,
                     applied at once in ``ideal``)
* ``T_eng``          engine torque request [Nm] (conventional)
* ``T_drive_fl..rr`` wheel torques [Nm at the wheel] (``ideal`` only: actuators without dynamics,
                     for checks of the body alone)

Measurements (``MEASUREMENT_NAMES``, SI, radians, ISO axes; ``*`` in fl, fr, rl, rr):

* the SPEC's timeseries columns: ``t, x, y, psi, vx, vy, r, beta, ax, ay, phi, delta_sw, delta``,
  ``s_*, Fx_*, Fy_*, Fz_*, omega_*, T_ehb_*`` (disc torque magnitude, Eq 28), ``p_*`` (caliper
  pressure, Pa gauge), ``T_em_f, T_em_r`` (actual motor torques, Eq 18), ``I_batt`` (A, +
  discharging), ``soc``, ``twist_f, twist_r`` (mean half-shaft twist per axle, rad);
* what a production ESC measures is among them (``r, ax, ay, omega_*, delta_sw, p_*``); ``ax, ay``
  are the CG accelerations sum(F)/M (no gravity component from roll);
* what the seed's controller takes as known/estimated: ``alpha_*`` (slip angle, the tire's
  state), ``V_*`` (wheel-plane speed, Eq 37-40), ``Fz_*``, ``mu_*`` (true adhesion);
* more: ``p`` (roll rate), ``T_hs_*`` (half-shaft torque on the wheel), ``T_b_*`` (brake torque
  acting, signed against the spin), ``twist_*`` (per shaft), ``T_em_f_cmd, T_em_r_cmd`` (requests
  after the envelope/battery clip), ``omega_em_f, omega_em_r`` (motor speeds; engine speed in
  ``omega_em_f`` for the conventional car), ``V_batt, P_batt``, ``p_acc`` (accumulator, Pa gauge),
  ``T_eng`` (actual engine torque), and the energy integrals ``e_brake`` (brake heat), ``e_batt``
  (integral of V I), ``e_fuel`` (Eq 8 integrand), ``e_tire`` (slip losses) [J]. The
  conventional car's gear (1..6) is the state ``gear`` (``Vehicle.state[S_GEAR]``) and the
  measurement ``gear`` (what the transmission controller broadcasts; 0 for the other
  powertrains).

``Vehicle.run(commands)`` does a whole open-loop run in one njit call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from plant import battery as bat
from plant import body as bd
from plant import chassis as ch
from plant import driveline as dl
from plant import ehb, tire
from plant import engine as eng
from plant import motor as mot
from plant.params import VehicleParams, load_vehicle, pack
from plant.tables import offsets

WHEELS = ("fl", "fr", "rl", "rr")
POWERTRAINS = ("hybrid", "conventional", "ideal")
MODE_HYBRID, MODE_CONVENTIONAL, MODE_IDEAL = 0, 1, 2

COMMAND_NAMES: tuple[str, ...] = (
    ("delta_sw", "T_em_f", "T_em_r")
    + tuple(f"T_ehb_{w}" for w in WHEELS)
    + ("T_eng",)
    + tuple(f"T_drive_{w}" for w in WHEELS)
)
C_DSW, C_TEMF, C_TEMR, C_TEHB, C_TENG, C_TDRV = 0, 1, 2, 3, 7, 8
N_CMD = len(COMMAND_NAMES)
E_PAMB = offsets(ehb.EhbParams)["p_amb"][0]  # ambient pressure in pack(EhbParams)


def _names(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_{w}" for w in WHEELS)


# --------------------------------------------------------------------------- state layout
NB = bd.N_BODY
S_TF = NB  # front motor actual torque (Eq 18) [Nm at the motor]
S_TR = NB + 1  # rear motor actual torque
S_TICE = NB + 2  # engine actual torque (conventional)
S_SOC = NB + 3  # battery state of charge
S_DF = NB + 4  # front driveline [w_lhs, w_rhs, th_l, th_r] (Eq 19-22)
S_DR = S_DF + 4  # rear driveline
S_EHB = S_DR + 4  # EHB [V_fl, V_fr, V_rl, V_rr, p_acc] (Eq 23-27)
S_EBRAKE = S_EHB + 5  # energy dissipated in the brakes [J]
S_EBATT = S_EBRAKE + 1  # energy drawn from the battery, integral of V*I [J]
S_EFUEL = S_EBRAKE + 2  # fuel energy (conventional) [J]
S_ETIRE = S_EBRAKE + 3  # energy dissipated by tire slip [J]
S_GEAR = S_EBRAKE + 4  # gear of the conventional car's automatic (1..6; 0 otherwise)
S_SHIFT = S_EBRAKE + 5  # time since its last shift [s]
NX = S_EBRAKE + 6

STATE_NAMES: tuple[str, ...] = (
    ("X", "Y", "psi", "vx", "vy", "r", "phi", "p", "ax_f", "ay_f")
    + _names("omega") + _names("s") + _names("alpha")
    + ("T_em_f_act", "T_em_r_act", "T_ice_act", "soc")
    + ("w_lhs_f", "w_rhs_f", "twist_fl", "twist_fr", "w_lhs_r", "w_rhs_r", "twist_rl", "twist_rr")
    + ("V_c_fl", "V_c_fr", "V_c_rl", "V_c_rr", "p_acc", "e_brake", "e_batt", "e_fuel", "e_tire")
    + ("gear", "t_shift")
)

# packed-parameter blocks, concatenated into one flat array (order of PARAM_BLOCKS)
PARAM_BLOCKS = ("chassis", "wheel", "battery", "motor_f", "motor_r", "drive_f", "drive_r",
                "ehb", "engine")
B_CH, B_WH, B_BAT, B_MF, B_MR, B_DF, B_DR, B_EHB, B_ENG = range(len(PARAM_BLOCKS))

MEASUREMENT_NAMES: tuple[str, ...] = (
    ("t", "x", "y", "psi", "vx", "vy", "r", "beta", "ax", "ay", "phi", "p", "delta_sw", "delta")
    + _names("s") + _names("Fx") + _names("Fy") + _names("Fz") + _names("omega")
    + _names("T_ehb") + _names("p")
    + ("T_em_f", "T_em_r", "I_batt", "soc", "twist_f", "twist_r")
    + _names("alpha") + _names("V") + _names("mu") + _names("T_hs") + _names("T_b")
    + _names("twist")
    + ("T_em_f_cmd", "T_em_r_cmd", "omega_em_f", "omega_em_r", "V_batt", "P_batt", "p_acc",
       "T_eng", "e_brake", "e_batt", "e_fuel", "e_tire", "gear")
)
MI = {n: i for i, n in enumerate(MEASUREMENT_NAMES)}
N_OUT = len(MEASUREMENT_NAMES)
O_T, O_X, O_Y, O_PSI, O_VX, O_VY, O_R, O_BETA, O_AX, O_AY, O_PHI, O_P, O_DSW, O_DELTA = (
    MI[n] for n in ("t", "x", "y", "psi", "vx", "vy", "r", "beta", "ax", "ay", "phi", "p",
                    "delta_sw", "delta"))
O_S, O_FX, O_FY, O_FZ, O_OM, O_TEHB, O_PC = (MI[f"{n}_fl"] for n in
                                             ("s", "Fx", "Fy", "Fz", "omega", "T_ehb", "p"))
O_TEMF, O_TEMR, O_IBATT, O_SOC, O_TWF, O_TWR = (MI[n] for n in
                                                ("T_em_f", "T_em_r", "I_batt", "soc",
                                                 "twist_f", "twist_r"))
O_AL, O_V, O_MU, O_THS, O_TB, O_TW = (MI[f"{n}_fl"] for n in
                                      ("alpha", "V", "mu", "T_hs", "T_b", "twist"))
(O_TEMFC, O_TEMRC, O_WEMF, O_WEMR, O_VBATT, O_PBATT, O_PACC, O_TENG, O_EBRAKE, O_EBATT,
 O_EFUEL, O_ETIRE) = (MI[n] for n in ("T_em_f_cmd", "T_em_r_cmd", "omega_em_f", "omega_em_r",
                                      "V_batt", "P_batt", "p_acc", "T_eng", "e_brake",
                                      "e_batt", "e_fuel", "e_tire"))
O_GEAR = MI["gear"]

# work array rows (rows WK_EK.. hold the EHB's RK4 stages in their first 5 columns)
WK_K1, WK_K2, WK_K3, WK_K4, WK_XT, WK_TBN, WK_EK = range(7)
N_WK = WK_EK + 5
MAX_EHB_SUBSTEPS = 8  # WK_TBN holds 4*(nehb+1) node torques
# scratch (per-derivative) layout
SC_TSH = 0  # [4] half-shaft torques on the wheels
SC_PC = 8  # [4] caliper pressures [Pa abs]
SC_PEL = 12  # motors' electrical power [W]
SC_IB = 13  # battery current [A]
SC_VB = 14  # battery terminal voltage [V]
SC_WEMF = 15  # front motor speed
SC_WEMR = 16  # rear motor speed
SC_TENG = 17  # engine torque into the front differential
SC_TB0 = 20  # [4] brake torques at the sub-step start
SC_TB1 = 24  # [4] ... at its end
SC_TBM = 28  # [4] ... their mean (sub-step middle)
N_SC = 32


# --------------------------------------------------------------------------- njit core

@njit(cache=True)
def _deriv(x: np.ndarray, u: np.ndarray, tbr: np.ndarray, mode: int, pc: np.ndarray,
           pw: np.ndarray, pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray,
           pdr: np.ndarray, pg: np.ndarray, coef: np.ndarray,
           dx: np.ndarray, aux: np.ndarray, sc: np.ndarray) -> None:
    """Derivative of the mechanical states (body, motors, drivelines, engine, energy
    integrals); ``u`` is the processed (held) command vector (road-wheel angle in
    ``u[C_DSW]``, motor commands clipped); ``tbr[4]`` the brake torque magnitudes acting now.
    The EHB and the battery are integrated outside (see :func:`_step`): the EHB depends only on
    its requests, the battery only on the motors' power."""
    delta = u[C_DSW]
    tsh = sc[SC_TSH:SC_TSH + 4]
    for j in range(S_TF, NX):
        dx[j] = 0.0
    if mode == MODE_IDEAL:
        for i in range(4):
            tsh[i] = u[C_TDRV + i]
    else:
        xdf = x[S_DF:S_DF + 4]
        om = x[bd.OM:bd.OM + 4]
        if mode == MODE_HYBRID:
            xdr = x[S_DR:S_DR + 4]
            tf = x[S_TF]
            tr = x[S_TR]
            dx[S_TF] = mot.motor_torque_rate(tf, u[C_TEMF], pmf)  # Eq 18
            dx[S_TR] = mot.motor_torque_rate(tr, u[C_TEMR], pmr)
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
            dl.driveline_deriv(xdf, t_in, om[0], om[1], pdf, dx[S_DF:S_DF + 4])
            dl.driveline_shaft_torques(xdf, om[0], om[1], pdf, tsh[0:2])
            tsh[2] = 0.0  # rear wheels free-rolling
            tsh[3] = 0.0
            we = eng.engine_speed_in_gear(tice, wc, gear, pg)
            dx[S_EFUEL] = eng.engine_fuel_power(we, tice, pg)  # Eq 8 integrand
    bd.body_deriv(x, delta, tsh, tbr, pc, pw, coef, dx, aux)
    dx[S_EBRAKE] = aux[bd.A_PBRAKE]
    dx[S_ETIRE] = aux[bd.A_PTIRE]


@njit(cache=True)
def _brake_torques(xeh: np.ndarray, pe: np.ndarray, p_out: np.ndarray,
                   t_out: np.ndarray) -> None:
    """Caliper pressures (Eq 27) and disc torques (Eq 28), each pressure looked up once."""
    pa = pe[E_PAMB]
    for i in range(4):
        pci = ehb.caliper_pressure(i, xeh[i], pe)
        p_out[i] = pci
        t_out[i] = ehb.torque_gain(i, pe) * max(pci - pa, 0.0)


@njit(cache=True)
def _ehb_substep(xeh: np.ndarray, treq: np.ndarray, pe: np.ndarray, h: float,
                 ek: np.ndarray) -> None:
    """One RK4 step of the EHB alone (its states depend only on the torque requests)."""
    n = 5
    k1 = ek[0]
    k2 = ek[1]
    k3 = ek[2]
    k4 = ek[3]
    xt = ek[4]
    ehb.ehb_deriv(xeh, treq, pe, k1)
    for j in range(n):
        xt[j] = xeh[j] + 0.5 * h * k1[j]
    ehb.ehb_deriv(xt, treq, pe, k2)
    for j in range(n):
        xt[j] = xeh[j] + 0.5 * h * k2[j]
    ehb.ehb_deriv(xt, treq, pe, k3)
    for j in range(n):
        xt[j] = xeh[j] + h * k3[j]
    ehb.ehb_deriv(xt, treq, pe, k4)
    for j in range(n):
        xeh[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def _brake_at(tn: np.ndarray, ne: int, f: float, out: np.ndarray) -> None:
    """Disc torques at fraction ``f`` in [0, 1] of the control step: linear interpolation
    between the EHB's sub-step nodes ``tn[0..ne]`` (each 4 values)."""
    z = f * ne
    k = int(z)
    if k >= ne:
        k = ne - 1
    w = z - k
    for i in range(4):
        out[i] = (1.0 - w) * tn[4 * k + i] + w * tn[4 * (k + 1) + i]


@njit(cache=True)
def _rk4(x: np.ndarray, u: np.ndarray, mode: int, pc: np.ndarray, pw: np.ndarray,
         pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray, pdr: np.ndarray, pe: np.ndarray,
         pg: np.ndarray, coef: np.ndarray, dt: float, nsub: int, nehb: int, wk: np.ndarray,
         aux: np.ndarray, sc: np.ndarray) -> None:
    """One control step ``dt`` in place on ``x``.

    The EHB depends only on its (held) requests, so it is advanced first over the whole step
    by ``nehb`` RK4 steps of its own; its disc torques at those nodes are interpolated
    linearly for the ``nsub`` classical RK4 sub-steps of everything else."""
    n = x.shape[0]
    k1 = wk[WK_K1]
    k2 = wk[WK_K2]
    k3 = wk[WK_K3]
    k4 = wk[WK_K4]
    xt = wk[WK_XT]
    ek = wk[WK_EK:WK_EK + 5, 0:5]
    tn = wk[WK_TBN]
    tb = sc[SC_TB0:SC_TB0 + 4]
    pcal = sc[SC_PC:SC_PC + 4]
    treq = u[C_TEHB:C_TEHB + 4]
    ne = 1
    if mode == MODE_IDEAL:
        for i in range(4):
            tn[i] = treq[i]
            tn[4 + i] = treq[i]
    else:
        ne = nehb
        xeh = x[S_EHB:S_EHB + 5]
        _brake_torques(xeh, pe, pcal, tn[0:4])
        he = dt / ne
        for k in range(ne):
            _ehb_substep(xeh, treq, pe, he, ek)  # Eq 23-27
            _brake_torques(xeh, pe, pcal, tn[4 * (k + 1):4 * (k + 2)])  # Eq 27-28
    h = dt / nsub
    for m in range(nsub):
        f0 = m / nsub
        _brake_at(tn, ne, f0, tb)
        _deriv(x, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, k1, aux, sc)
        for j in range(n):
            xt[j] = x[j] + 0.5 * h * k1[j]
        _brake_at(tn, ne, f0 + 0.5 / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, k2, aux, sc)
        for j in range(n):
            xt[j] = x[j] + 0.5 * h * k2[j]
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, k3, aux, sc)
        for j in range(n):
            xt[j] = x[j] + h * k3[j]
        _brake_at(tn, ne, (m + 1.0) / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, k4, aux, sc)
        for j in range(n):
            if j < S_EHB or j >= S_EHB + 5:  # the EHB states were advanced above
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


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
def _blocks(pall: np.ndarray, offs: np.ndarray):  # type: ignore[no-untyped-def]
    return (pall[offs[B_CH]:offs[B_CH + 1]], pall[offs[B_WH]:offs[B_WH + 1]],
            pall[offs[B_BAT]:offs[B_BAT + 1]], pall[offs[B_MF]:offs[B_MF + 1]],
            pall[offs[B_MR]:offs[B_MR + 1]], pall[offs[B_DF]:offs[B_DF + 1]],
            pall[offs[B_DR]:offs[B_DR + 1]], pall[offs[B_EHB]:offs[B_EHB + 1]],
            pall[offs[B_ENG]:offs[B_ENG + 1]])


@njit(cache=True)
def _outputs(t: float, x: np.ndarray, u: np.ndarray, cmd: np.ndarray, mode: int,
             pall: np.ndarray, offs: np.ndarray, coef: np.ndarray, wk: np.ndarray,
             aux: np.ndarray, sc: np.ndarray, out: np.ndarray, fresh: bool) -> None:
    """Fill the measurement vector at state ``x`` (one extra derivative evaluation).
    ``fresh``: the brake torques/pressures and the electrical quantities in ``sc`` are
    already those of ``x`` (end of :func:`_step`), so they are not recomputed."""
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(pall, offs)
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
    else:
        sc[SC_PEL] = 0.0
        sc[SC_IB] = 0.0
        sc[SC_VB] = 0.0
        sc[SC_WEMF] = 0.0
        sc[SC_WEMR] = 0.0
    k1 = wk[WK_K1]
    _deriv(x, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, k1, aux, sc)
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
    for i in range(4):
        out[O_S + i] = x[bd.SL + i]
        out[O_FX + i] = aux[bd.A_FX + i]
        out[O_FY + i] = aux[bd.A_FY + i]
        out[O_FZ + i] = aux[bd.A_FZ + i]
        out[O_OM + i] = x[bd.OM + i]
        out[O_TEHB + i] = tb[i]
        out[O_PC + i] = pcal[i] - pe[E_PAMB] if mode != MODE_IDEAL else 0.0  # gauge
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
    out[O_PACC] = x[S_EHB + 4] - pe[E_PAMB] if mode != MODE_IDEAL else 0.0  # gauge
    out[O_TENG] = x[S_TICE]
    out[O_EBRAKE] = x[S_EBRAKE]
    out[O_EBATT] = x[S_EBATT]
    out[O_EFUEL] = x[S_EFUEL]
    out[O_ETIRE] = x[S_ETIRE]
    out[O_GEAR] = x[S_GEAR] if mode == MODE_CONVENTIONAL else 0.0


@njit(cache=True)
def _step(t: float, x: np.ndarray, cmd: np.ndarray, mode: int, pall: np.ndarray,
          offs: np.ndarray, coef: np.ndarray, ratio: float, delta_max: float, dt: float,
          nsub: int, nehb: int, wk: np.ndarray, aux: np.ndarray, sc: np.ndarray, u: np.ndarray,
          out: np.ndarray) -> None:
    """One control step: process the held commands, ``nsub`` RK4 sub-steps (EHB, body,
    powertrain), the battery by the trapezoidal rule over the step, measurements."""
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(pall, offs)
    for j in range(cmd.shape[0]):
        u[j] = cmd[j]
    d = cmd[C_DSW] / ratio
    if d > delta_max:
        d = delta_max
    elif d < -delta_max:
        d = -delta_max
    u[C_DSW] = d
    for i in range(4):
        u[C_TEHB + i] = max(cmd[C_TEHB + i], 0.0)
    p0 = 0.0
    i0 = 0.0
    soc0 = x[S_SOC]
    if mode == MODE_HYBRID:
        # motor requests clipped once per control step to the speed envelopes and the
        # battery's power window (held over the sub-steps, like the commands)
        _electrical(x, pb, pmf, pmr, pdf, pdr, soc0, sc)
        p0 = sc[SC_VB] * sc[SC_IB]
        i0 = sc[SC_IB]
        p_lo, p_hi = bat.battery_power_limits(soc0, pb)
        tf, tr = mot.motor_pair_clip(cmd[C_TEMF], cmd[C_TEMR], sc[SC_WEMF], sc[SC_WEMR],
                                     p_lo, p_hi, pmf, pmr)
        u[C_TEMF] = tf
        u[C_TEMR] = tr
    else:
        u[C_TEMF] = 0.0
        u[C_TEMR] = 0.0
    if mode == MODE_CONVENTIONAL:
        # the automatic's shift decision, once per control step (never inside an RK4 step)
        g0 = int(x[S_GEAR])
        g1 = eng.shift(g0, x[S_SHIFT], cmd[C_TENG], x[S_TICE],
                       dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf), pg)
        if g1 != g0:
            x[S_GEAR] = g1
            x[S_SHIFT] = 0.0
    _rk4(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pe, pg, coef, dt, nsub, nehb, wk, aux, sc)
    if mode == MODE_CONVENTIONAL:
        x[S_SHIFT] += dt
    if mode == MODE_HYBRID:
        # battery (Eq 14-17): its SOC changes over hours; trapezoidal rule over the step
        _electrical(x, pb, pmf, pmr, pdf, pdr, soc0, sc)
        i1 = sc[SC_IB]
        x[S_SOC] = soc0 + 0.5 * dt * (bat.battery_soc_rate(i0, pb)
                                      + bat.battery_soc_rate(i1, pb))
        x[S_EBATT] += 0.5 * dt * (p0 + sc[SC_VB] * i1)
    tb = sc[SC_TB1:SC_TB1 + 4]
    tn = wk[WK_TBN]
    ne = nehb if mode != MODE_IDEAL else 1
    for i in range(4):
        tb[i] = tn[4 * ne + i]  # disc torques at the step's end (pressures are in sc too)
    _outputs(t + dt, x, u, cmd, mode, pall, offs, coef, wk, aux, sc, out, True)


@njit(cache=True)
def _run(t0: float, x: np.ndarray, cmds: np.ndarray, mode: int, pall: np.ndarray,
         offs: np.ndarray, coef: np.ndarray, ratio: float, delta_max: float, dt: float,
         nsub: int, nehb: int, wk: np.ndarray, aux: np.ndarray, sc: np.ndarray, u: np.ndarray,
         outs: np.ndarray) -> None:
    """Open-loop run: ``cmds[k]`` held over step k; measurements into ``outs[k]``."""
    for k in range(cmds.shape[0]):
        _step(t0 + k * dt, x, cmds[k], mode, pall, offs, coef, ratio, delta_max, dt, nsub,
              nehb, wk, aux, sc, u, outs[k])


@njit(cache=True)
def _init_powertrain(x: np.ndarray, mode: int, pall: np.ndarray, offs: np.ndarray,
                     soc: float) -> None:
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(pall, offs)
    om = x[bd.OM:bd.OM + 4]
    dl.driveline_initial_state(om[0], om[1], 0.0, pdf, x[S_DF:S_DF + 4])
    if mode == MODE_HYBRID:
        dl.driveline_initial_state(om[2], om[3], 0.0, pdr, x[S_DR:S_DR + 4])
        x[S_SOC] = soc
    if mode == MODE_CONVENTIONAL:
        # the gear the schedule holds at light pedal at the start speed; free to shift at once
        x[S_GEAR] = eng.schedule_gear(0.0, dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf), pg)
        x[S_SHIFT] = 1.0e3
    ehb.ehb_initial_state(pe, x[S_EHB:S_EHB + 5])


# --------------------------------------------------------------------------- Python API

class PlantError(ValueError):
    """Bad use of the plant (unknown powertrain, bad command, bad reset value)."""


@dataclass(frozen=True)
class Commands:
    """One control step's commands (zero-order hold over the step)."""

    delta_sw: float = 0.0
    T_em_f: float = 0.0
    T_em_r: float = 0.0
    T_ehb: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    T_eng: float = 0.0
    T_drive: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def to_array(self) -> np.ndarray:
        a = np.zeros(N_CMD)
        a[C_DSW] = self.delta_sw
        a[C_TEMF] = self.T_em_f
        a[C_TEMR] = self.T_em_r
        a[C_TEHB:C_TEHB + 4] = self.T_ehb
        a[C_TENG] = self.T_eng
        a[C_TDRV:C_TDRV + 4] = self.T_drive
        return a


def command_array(commands: Commands | Mapping[str, Any] | np.ndarray | None = None,
                  **kw: Any) -> np.ndarray:
    """A command vector from a ``Commands``, a mapping (``COMMAND_NAMES`` keys, or ``T_ehb`` /
    ``T_drive`` as 4-sequences), an array of length ``N_CMD``, or keywords."""
    if commands is None:
        commands = kw
    elif kw:
        raise PlantError("commands: give either a commands object or keywords, not both")
    if isinstance(commands, Commands):
        return commands.to_array()
    if isinstance(commands, np.ndarray):
        if commands.shape != (N_CMD,):
            raise PlantError(f"commands: expected an array of shape ({N_CMD},), "
                             f"got {commands.shape}")
        a = np.asarray(commands, dtype=np.float64)
    else:
        a = np.zeros(N_CMD)
        for k, v in commands.items():
            if k in ("T_ehb", "T_drive"):
                vals = np.asarray(v, dtype=np.float64).ravel()
                if vals.shape != (4,):
                    raise PlantError(f"commands.{k}: expected 4 values (fl, fr, rl, rr)")
                a[(C_TEHB if k == "T_ehb" else C_TDRV):][:4] = vals
            elif k in COMMAND_NAMES:
                a[COMMAND_NAMES.index(k)] = float(v)
            else:
                raise PlantError(f"commands: unknown name {k!r}; known: "
                                 f"{', '.join(COMMAND_NAMES)}, T_ehb, T_drive")
    if not np.all(np.isfinite(a)):
        bad = [COMMAND_NAMES[i] for i in np.nonzero(~np.isfinite(a))[0]]
        raise PlantError(f"commands: non-finite value for {', '.join(bad)}")
    return a


class Measurements(Mapping[str, float]):
    """Read-only view of one step's measurement vector, by ``MEASUREMENT_NAMES``."""

    __slots__ = ("values",)

    def __init__(self, values: np.ndarray) -> None:
        self.values = values

    def __getitem__(self, name: str) -> float:
        return float(self.values[MI[name]])

    def __iter__(self):  # type: ignore[override]
        return iter(MEASUREMENT_NAMES)

    def __len__(self) -> int:
        return N_OUT

    def wheel(self, prefix: str) -> np.ndarray:
        """The four per-wheel values of ``prefix`` (e.g. ``"Fz"``) in order fl, fr, rl, rr."""
        i = MI[f"{prefix}_fl"]
        return self.values[i:i + 4].copy()

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(MEASUREMENT_NAMES, self.values, strict=True)}


def _mu_array(mu: float | Sequence[float]) -> np.ndarray:
    m = np.asarray(mu, dtype=np.float64).ravel()
    if m.size == 1:
        m = np.repeat(m, 4)
    if m.shape != (4,):
        raise PlantError("mu: expected one value or four (fl, fr, rl, rr)")
    if not np.all(np.isfinite(m)) or np.any(m <= 0):
        raise PlantError(f"mu: must be finite and > 0, got {m.tolist()}")
    return m


def load_components(powertrain: str) -> dict[str, Any]:
    """The powertrain and brake parameter sets a powertrain needs (Plant B's loaders)."""
    if powertrain == "ideal":
        return {}
    comps: dict[str, Any] = {
        "battery": bat.load_battery(),
        "motor_f": mot.load_motor("front"),
        "motor_r": mot.load_motor("rear"),
        "drive_f": dl.load_driveline("front"),
        "drive_r": dl.load_driveline("rear"),
        "ehb": ehb.load_ehb(),
    }
    if powertrain == "conventional":
        comps = {"drive_f": dl.load_driveline("front_ice"), "ehb": comps["ehb"],
                 "engine": eng.load_engine()}
    return comps


class Vehicle:
    """The plant.

    ``powertrain``: ``"hybrid"`` (two axle motors, battery, EHB), ``"conventional"`` (stock V6
    FWD, EHB) or ``"ideal"`` (wheel torques ``T_drive_*`` and brake torques applied directly;
    for checks of the body alone). ``dt`` is the control step (1 ms, seed Section 5.5).

    Integration: ``substeps`` classical RK4 steps per control step for the mechanics (default
    2, i.e. 0.5 ms). The stiffest parts are the differential's side-gear mode on the elastic
    half-shafts (|lambda| ~ 2.9e3 1/s, Eq 20-22 with k_hs = 100 kNm/rad) and a wheel held by
    its brake at standstill (|lambda| = T_b/(I_w omega_brake) <= 3.6e3 1/s at 200 bar):
    |lambda h| <= 1.8 at 0.5 ms, inside RK4's stability region (2.78 on the real axis);
    tests/test_vehicle.py shows that halving the sub-step changes nothing material.
    The EHB (Eq 23-27) depends only on its requests, so it is advanced separately by
    ``ehb_substeps`` RK4 steps per control step (default 1: its stiffest mode, a caliper
    release, has a 1.3 ms time constant; 1 ms vs 0.125 ms differ by < 0.01 bar) and its disc
    torque is interpolated linearly in time for the mechanical sub-steps. (In ``ideal`` mode the
    brake requests act unfiltered: above about 2.5 I_w omega_brake / h, 6000 Nm at the
    defaults, a wheel held at standstill would exceed RK4's stability limit.) The battery SOC
    and energy (Eq 14-17, time scale hours) use the trapezoidal rule over the control step.

    ``components`` overrides loaded component parameter sets by name
    (``battery, motor_f, motor_r, drive_f, drive_r, ehb, engine``)."""

    def __init__(self, params: VehicleParams | None = None, powertrain: str = "hybrid",
                 mu: float | Sequence[float] = 1.0, dt: float = 1e-3, substeps: int = 2,
                 ehb_substeps: int = 1, components: Mapping[str, Any] | None = None) -> None:
        if powertrain not in POWERTRAINS:
            raise PlantError(f"powertrain: unknown {powertrain!r}; known: {', '.join(POWERTRAINS)}")
        if not (dt > 0 and math.isfinite(dt)):
            raise PlantError(f"dt: must be > 0, got {dt!r}")
        if int(substeps) != substeps or substeps < 1:
            raise PlantError(f"substeps: must be a positive integer, got {substeps!r}")
        self.params = load_vehicle() if params is None else params
        self.powertrain = powertrain
        self.mode = POWERTRAINS.index(powertrain)
        self.dt = float(dt)
        self.substeps = int(substeps)
        if int(ehb_substeps) != ehb_substeps or not 1 <= ehb_substeps <= MAX_EHB_SUBSTEPS:
            raise PlantError(f"ehb_substeps: must be an integer in 1..{MAX_EHB_SUBSTEPS}, "
                             f"got {ehb_substeps!r}")
        self.ehb_substeps = int(ehb_substeps)
        comps = load_components(powertrain)
        if components:
            unknown = sorted(set(components) - set(PARAM_BLOCKS[2:]))
            if unknown:
                raise PlantError(f"components: unknown name(s) {', '.join(unknown)}")
            comps.update(components)
        self.components = comps
        blocks = [pack(self.params.chassis), pack(self.params.wheel)]
        for name in PARAM_BLOCKS[2:]:
            blocks.append(pack(comps[name]) if name in comps else np.zeros(0))
        self._offs = np.cumsum([0] + [b.size for b in blocks]).astype(np.int64)
        self._pall = np.concatenate(blocks)
        self._table = tire.surface_table(self.params.tires, self.params.handling)
        self._ratio = float(self.params.steering.ratio)
        self._dmax = float(self.params.steering.delta_max)
        self.x = np.zeros(NX)
        self._wk = np.zeros((N_WK, NX))
        self._aux = np.zeros(bd.N_AUX)
        self._sc = np.zeros(N_SC)
        self._u = np.zeros(N_CMD)
        self._cmd = np.zeros(N_CMD)
        self._out = np.zeros(N_OUT)
        self._k = 0
        self._tire_scale: tuple[np.ndarray, np.ndarray] | None = None
        self.set_mu(mu)
        self.reset()

    # -- configuration
    def set_mu(self, mu: float | Sequence[float]) -> None:
        """Adhesion per wheel (one value or fl, fr, rl, rr); takes effect at the next step."""
        self._mu = _mu_array(mu)
        self._coef = tire.coefficients_nb(self._mu, self._table)
        self._apply_tire_scale()

    def set_tire_scale(self, bx: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
                       by: Sequence[float] = (1.0, 1.0, 1.0, 1.0)) -> None:
        """Scatter of the tire's stiffness factors per wheel (fl, fr, rl, rr): App. B's Bx
        (longitudinal slip stiffness pKx/(mu Cx)) and By (cornering stiffness) are multiplied
        by these; for robustness campaigns (the controller keeps its nominal tire)."""
        bxa = np.asarray(bx, dtype=np.float64)
        bya = np.asarray(by, dtype=np.float64)
        if bxa.shape != (4,) or bya.shape != (4,) or not (np.all(bxa > 0) and np.all(bya > 0)):
            raise PlantError("set_tire_scale: bx and by must be 4 positive factors each")
        self._tire_scale = (bxa, bya)
        self._coef = tire.coefficients_nb(self._mu, self._table)
        self._apply_tire_scale()

    def _apply_tire_scale(self) -> None:
        sc = self._tire_scale
        if sc is not None:
            self._coef[:, tire.C_BX] *= sc[0]
            self._coef[:, tire.C_BY] *= sc[1]

    @property
    def mu(self) -> np.ndarray:
        return self._mu.copy()

    @property
    def coefficients(self) -> np.ndarray:
        """Tire coefficient rows (4, NCOEF) the plant uses now (for the controller's model)."""
        return self._coef.copy()

    @property
    def t(self) -> float:
        return self._k * self.dt

    # -- simulation
    def reset(self, speed: float = 0.0, x: float = 0.0, y: float = 0.0, psi: float = 0.0,
              mu: float | Sequence[float] | None = None, soc: float = 0.6) -> Measurements:
        """Straight running at ``speed`` [m/s] (wheels rolling at zero slip, driveline
        untwisted, calipers empty, accumulator charged), at ``(x, y, psi)``, time 0."""
        for name, v in (("speed", speed), ("x", x), ("y", y), ("psi", psi), ("soc", soc)):
            if not math.isfinite(v):
                raise PlantError(f"reset: {name} must be finite, got {v!r}")
        if speed < 0:
            raise PlantError(f"reset: speed must be >= 0, got {speed!r}")
        if not 0.0 <= soc <= 1.0:
            raise PlantError(f"reset: soc must lie in [0, 1], got {soc!r}")
        if mu is not None:
            self.set_mu(mu)
        self.x[:] = 0.0
        self.x[ch.X] = x
        self.x[ch.Y] = y
        self.x[ch.PSI] = psi
        self.x[ch.VX] = speed
        self.x[bd.OM:bd.OM + 4] = speed / self.params.wheel.r_w
        if self.mode != MODE_IDEAL:
            _init_powertrain(self.x, self.mode, self._pall, self._offs, float(soc))
        self._k = 0
        self._cmd[:] = 0.0
        self._u[:] = 0.0
        _outputs(0.0, self.x, self._u, self._cmd, self.mode, self._pall, self._offs,
                 self._coef, self._wk, self._aux, self._sc, self._out, False)
        return Measurements(self._out.copy())

    def step_array(self, cmd: np.ndarray) -> np.ndarray:
        """Fast path: command vector (``N_CMD`` float64) in, measurement vector (``N_OUT``) out.
        The returned array is reused by the next call: copy it to keep it."""
        _step(self._k * self.dt, self.x, cmd, self.mode, self._pall, self._offs, self._coef,
              self._ratio, self._dmax, self.dt, self.substeps, self.ehb_substeps, self._wk,
              self._aux, self._sc,
              self._u, self._out)
        self._k += 1
        return self._out

    def step(self, commands: Commands | Mapping[str, Any] | np.ndarray | None = None,
             **kw: Any) -> Measurements:
        """Advance one control step with the commands held; returns the measurements."""
        cmd = command_array(commands, **kw)
        return Measurements(self.step_array(cmd).copy())

    def run(self, commands: np.ndarray) -> np.ndarray:
        """Open loop: ``commands`` of shape (n, N_CMD), one row per control step; returns the
        (n, N_OUT) measurements (one njit call for the whole run)."""
        cmds = np.ascontiguousarray(commands, dtype=np.float64)
        if cmds.ndim != 2 or cmds.shape[1] != N_CMD or not np.all(np.isfinite(cmds)):
            raise PlantError(f"run: commands must be a finite (n, {N_CMD}) array")
        outs = np.zeros((cmds.shape[0], N_OUT))
        _run(self._k * self.dt, self.x, cmds, self.mode, self._pall, self._offs, self._coef,
             self._ratio, self._dmax, self.dt, self.substeps, self.ehb_substeps, self._wk,
              self._aux, self._sc,
             self._u, outs)
        self._k += cmds.shape[0]
        return outs

    @property
    def state(self) -> np.ndarray:
        """A copy of the full state vector (layout ``STATE_NAMES``)."""
        return self.x.copy()
