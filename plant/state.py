"""The plant's array layouts: command, state, measurement and kernel-array indices.

Plain constants, no code: the index of every command (``C_*``, ``COMMAND_NAMES``), state
(``S_*``, ``STATE_NAMES``; the body's first ``bd.N_BODY`` from :mod:`plant.body`), measurement
(``O_*``, ``MEASUREMENT_NAMES``, ``MI``), and the slots of the two flat kernel arrays of
:func:`plant.vehicle.plant_step`: ``P`` (parameters, ``KP_*``, blocks ``B_*`` in
``PARAM_BLOCKS`` order) and ``S`` (state and workspace, ``KS_*``, with its scratch ``SC_*`` and
work rows ``WK_*``). The module docstring of :mod:`plant.vehicle` describes what each holds.
"""

from __future__ import annotations

from plant import body as bd
from plant import ehb
from plant import faults as flt
from plant.tables import offsets

WHEELS = ("fl", "fr", "rl", "rr")
POWERTRAINS = ("hybrid", "conventional", "ideal", "hub")
MODE_HYBRID, MODE_CONVENTIONAL, MODE_IDEAL, MODE_HUB = 0, 1, 2, 3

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
S_HUB = S_EBRAKE + 6  # [4] hub motors' actual torques (Eq 18 per wheel; powertrain "hub")
NX = S_HUB + 4

STATE_NAMES: tuple[str, ...] = (
    ("X", "Y", "psi", "vx", "vy", "r", "phi", "p", "ax_f", "ay_f")
    + _names("omega") + _names("s") + _names("alpha")
    + ("T_em_f_act", "T_em_r_act", "T_ice_act", "soc")
    + ("w_lhs_f", "w_rhs_f", "twist_fl", "twist_fr", "w_lhs_r", "w_rhs_r", "twist_rl", "twist_rr")
    + ("V_c_fl", "V_c_fr", "V_c_rl", "V_c_rr", "p_acc", "e_brake", "e_batt", "e_fuel", "e_tire")
    + ("gear", "t_shift")
    + _names("T_hub_act")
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
    + _names("T_em") + _names("T_em_cmd") + _names("I_inv")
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
O_TEMW, O_TEMWC, O_IINV = MI["T_em_fl"], MI["T_em_cmd_fl"], MI["I_inv_fl"]

# work array rows (row WK_EK holds the EHB's five RK4 stage vectors of 5 values each)
WK_K1, WK_K2, WK_K3, WK_K4, WK_XT, WK_TBN, WK_EK, WK_XA = range(8)
N_WK = WK_XA + 1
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
SC_TB0 = 20  # [4] brake torques during a sub-step
SC_TB1 = 24  # [4] ... at the step's end
SC_IMP = 28  # 1.0 if the last step was integrated by RK4 (scheme "rk4" or the etd fallback)
SC_Z = 32  # [4] zeros: "no torque" (the exponential schemes' explicit part); never written
SC_PDES = 36  # [4] the EHB's target pressures this step [Pa abs]
N_SC = 40

SCHEMES = ("rk4", "etd", "etd3")
SCHEME_RK4, SCHEME_ETD, SCHEME_ETD3 = 0, 1, 2

# ----------------------------------------------------------------------- kernel arrays P, S
# P: every parameter and constant of one plant, float64 (Vehicle.kernel_arrays()[0]).
KP_MODE = 0  # powertrain: 0 hybrid, 1 conventional, 2 ideal (MODE_*)
KP_DT = 1  # control step [s]
KP_NSUB = 2  # mechanical sub-steps per control step
KP_NEHB = 3  # EHB RK4 steps per control step
KP_RATIO = 4  # steering ratio (handwheel / road wheel)
KP_DMAX = 5  # road-wheel angle limit [rad]
KP_SCHEME = 6  # SCHEME_RK4, SCHEME_ETD or SCHEME_ETD3
KP_COEF = 7  # index in P of the tire coefficient rows (4 x tire.NCOEF, row-major)
KP_PHI = 8  # index in P of the shaft ETD matrices (front N_PHI, rear N_PHI values)
KP_OFFS = 9  # [len(PARAM_BLOCKS) + 1] index in P of each parameter block, then their end
KP_NFB = 20  # RK4 sub-steps of the etd scheme's fallback near wheel lock
KP_HEAD = 24  # the parameter blocks start here (pack() of each, PARAM_BLOCKS order)
N_PHI6 = 36  # one 6x6 matrix, row-major
N_PHI = 7 * N_PHI6  # the seven of plant.driveline.ETD_MATRICES for one axle
# S: state and workspace of one plant, float64 (Vehicle.kernel_arrays()[1]).
KS_X = 0  # [NX] state (STATE_NAMES; gear and t_shift stored as floats)
KS_U = KS_X + NX  # [N_CMD] the processed (held) commands of the last step
KS_AUX = KS_U + N_CMD  # [bd.N_AUX] body auxiliaries of the last derivative
KS_SC = KS_AUX + bd.N_AUX  # [N_SC] scratch (SC_*)
KS_WK = KS_SC + N_SC  # [N_WK * NX] work rows (WK_*)
KS_FLT = KS_WK + N_WK * NX  # [flt.N_FLT] actuator faults (plant/faults.py; Vehicle.set_faults)
N_KS = KS_FLT + flt.N_FLT
