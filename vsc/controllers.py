"""The stability controllers, composed from the blocks of ``vsc/`` and an allocator.

Every controller has ``reset(inp)`` and ``step(inp) -> ControlOutput``. ``inp`` is a flat
float array in the layout of :data:`INPUTS` (what the seed's controller measures or
estimates: yaw rate, accelerations, wheel speeds, slips, slip angles, wheel loads, friction,
plus the motors' torque envelope at their present speed and the driver's pedals and
steering), filled by the closed loop from the plant's measurements. Controllers never see
the plant itself.

- :class:`~vsc.owners.ProposedVSC` (Chapter 5): reference generator (Eq 4, 5, 7, 63) ->
  high-level SMC (Eq 64-84) -> allocation of wheel slips by any registered allocator (Eq 85-95)
  -> slip SMC with force compensation (Eq 111, observer Eq 58-59) -> torque distributor (Eq 112-114).
- :class:`~vsc.owners.StockVSC` (Sections 2.3, 2.4, 4.2): Fuzzy1 or Fuzzy2 gives a corrective yaw
  moment; the ``wheel_select`` allocator turns it into a brake torque on the chosen wheel
  (allocation in brake-torque space: ``B`` maps wheel torques to net force and yaw moment);
  the driver's pedals drive the engine (conventional) or, by Eq 60, the motors (hybrid, the
  brake pedal blended: motors up to their regenerative envelope, friction the rest), with the
  torque intervention of Section 2.4 cutting tractive torque while |beta| > Eq 7; the
  production ABS and TCS (vsc/abs_tcs.py) limit the wheel slips.
- :class:`~vsc.owners.NoVSC`: the driver's pedals straight to the powertrain and the brakes (with the same
  blending, ABS and TCS).

Powertrain ``hub`` (four in-wheel motors, issue 17; ``M_HUB`` in ``P_MISC``): the proposed VSC
allocates the same slips; its distributor maps each wheel's torque to that wheel's motor
first, regeneration included, and its brake for the rest (``vsc.distributor.
hub_distributor_kernel``: no Eq 112-114 coupling), so a yaw moment can be made by the motors
alone, one side driving, the other regenerating. Stock and none: the pedals work on each axle's
two wheel motors alike (Eq 60 and the brake blending with ratio 2, one unit of "axle motor"
torque on each wheel); the stock VSC's corrections stay brake-only; the TCS's brake torque on
a spinning wheel comes off that wheel's own motor first. The four motor torques are
``OUT_THUB`` of the output vector (the loop's ``T_drive_*`` commands).

One step, two halves (issue 14). A control step is the compiled :func:`control_pre` (every
block up to the allocation problem, which it writes into a packed problem buffer), the
allocation call, and the compiled :func:`control_post` (fallback rule, observer, slip SMC,
distributor, ABS). The Python classes (``vsc/owners.py``) are thin owners of the arrays
those kernels work on: every block's parameter and state arrays are views into one parameter
buffer ``P`` and one state buffer ``X`` (``vsc/packed.py``), so the Python ``step`` (any
allocator, called from Python) and the closed loop's compiled driver (in-house allocators
called from numba) run the same kernels on the same memory. :func:`control_reset` is the reset of every block.

Reference: every controller computes the nominal Eq 4/5 target; only the proposed VSC raises
its understeer coefficient while |beta| > Eq 7 (Section 5.3.2), and only in its own internal
target. The KPIs of every controller are measured against the nominal target the loop
computes (experiments/sim/loop.py), so they compare.

Fallback rule (allocation): a call whose status is ``failed`` or ``infeasible`` is replaced
by the previous step's allocation clipped into the new bounds (zero slip on the first call;
the stock VSC: no corrective torque), and counted in ``fallback``; ``max_iter`` keeps the
returned, feasible iterate (counted in the status column, not as a fallback). The integrators
of the high-level SMC are held while the allocation falls back.

Activation (``vsc_active``): the proposed VSC runs the car throughout (it is the speed and yaw
controller, so it is always on); the stock VSC is active while its corrective moment exceeds
``active_moment`` or its torque intervention is cutting; ``none`` never. The KPI window is
decided by the loop from the maneuver, identical for every controller (see experiments/loop).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from allocators import Status
from allocators.layout import unpack
from plant import tire
from vsc.abs_tcs import (
    abs_kernel,
    tcs_wheel_brakes,
)
from vsc.allocation_step import (
    allocation_terms,
    bounds_kernel,
    roll_row_kernel,
    split_rows_kernel,
)
from vsc.distributor import distributor_kernel, hub_distributor_kernel
from vsc.faults import (
    any_fault,
    fault_bounds_kernel,
    fault_distribute_kernel,
    hub_fault_distribute_kernel,
)
from vsc.fuzzy import fuzzy1_kernel, fuzzy2_kernel
from vsc.inputs import (  # noqa: F401 - the input layout, public as vsc.controllers.* too
    I_ACC,
    I_AL,
    I_AX,
    I_AY,
    I_BETA,
    I_BRK,
    I_DELTA,
    I_DSW,
    I_ERAT,
    I_FAULT,
    I_FZ,
    I_MU,
    I_OM,
    I_P,
    I_R,
    I_S,
    I_TB,
    I_TENGMAX,
    I_THS,
    I_TMAXF,
    I_TMAXR,
    I_TMINF,
    I_TMINR,
    I_V,
    I_VTGT,
    I_VX,
    I_VY,
    I_WEMF,
    I_WEMR,
    INPUTS,
    IX,
    N_IN,
    W4,
)
from vsc.observer import (
    MP_MU_NOMINAL,
    MX_CONFIDENT,
    MX_MU_HAT,
    MX_T_UNCONFIDENT,
    MX_WIDTH,
    mu_estimator_kernel,
    observer_kernel,
)
from vsc.packed import view, view2
from vsc.pedals import driver_kernel
from vsc.reference import (
    beta_max_kernel,
    desired_speed_kernel,
    understeer_kernel,
    yaw_reference_kernel,
)
from vsc.sliding_mode import smc_kernel
from vsc.slip_control import slip_kernel
from vsc.stock import (
    intervention_kernel,
)

#: controller kinds of the compiled step
K_PROPOSED, K_FUZZY1, K_FUZZY2, K_NONE = 0, 1, 2, 3
KINDS = {"proposed": K_PROPOSED, "fuzzy1": K_FUZZY1, "fuzzy2": K_FUZZY2, "none": K_NONE}

#: allocation status codes of the compiled step (index into STATUS_NAMES; -1: no call)
STATUS_NAMES = tuple(str(s) for s in (Status.OPTIMAL, Status.MAX_ITER, Status.INFEASIBLE,
                                      Status.FAILED))
STATUS_CODE = {s: i for i, s in enumerate(STATUS_NAMES)}
ST_OPTIMAL, ST_MAX_ITER, ST_INFEASIBLE, ST_FAILED = range(4)

# the step's output vector (control_pre / control_post write it; the loop logs it)
(OUT_TEMF, OUT_TEMR, OUT_TEHB, OUT_TENG, OUT_RDES, OUT_VXDES, OUT_BMAX, OUT_ACTIVE, OUT_SDES,
 OUT_SB, OUT_FXDES, OUT_MZDES, OUT_FALLBACK, OUT_CALL) = (0, 1, 2, 6, 7, 8, 9, 10, 11, 15, 19,
                                                          20, 21, 22)
OUT_THUB = 23  # [4] the hub car's per-wheel motor torques (powertrain "hub"; 0 otherwise)
N_OUT = 27

# parameter blocks of P (every controller has every block; unused ones are one zero)
(P_YAW, P_US, P_DS, P_MISC, P_SPD, P_YWS, P_SLIP, P_OBS, P_DIST, P_XW, P_YW, P_MUG, P_ALG,
 P_SBT, P_TIRE, P_MUE, P_MUEG, P_MUET, P_BP, P_AT, P_FZ, P_FZS, P_INT) = range(23)
P_LAST = P_INT
# P_MISC: [dt, adapt, s_floor, w_split, mu_period, mu_estimated, hybrid, active_moment,
#          t_brake_max, r_w, hub]
M_DT, M_ADAPT, M_SFLOOR, M_WSPLIT, M_MUPER, M_MUEST, M_HYBRID, M_ACTM, M_TBMAX, M_RW = range(10)
# ... then the roll row's (issue 17; vsc.allocation_step.roll_row_kernel): k_ltr, ltr_max, w_roll
M_KLTR, M_LTRMAX, M_WROLL = 10, 11, 12
M_HUB = 13  # 1: four hub motors (plant.hub): per-wheel motor torques in OUT_THUB
N_MISC = 14
# state blocks of X
(X_YAW, X_US, X_DS, X_SPD, X_YWS, X_SLIP, X_OBS, X_DIST, X_COEF, X_MUC, X_UPREV, X_FLAGS,
 X_FXHAT, X_MUHAT, X_MUE, X_INP, X_ABS, X_TCS, X_INT, X_OUT3, X_SCR) = range(21)
X_LAST = X_SCR
# X_SCR: the proposed VSC's per-step scratch (no allocation in the step): B (2 x 4), v(s0),
# the slip SMC's torques, the motors' limits and speeds, the distributor's output, the
# allocation problem's box of this step (the fallback rule clips to it)
# (SCR_PREV: the distributor's outputs of the step before, for a fault's redistribution)
SCR_B, SCR_V0, SCR_TDES, SCR_LIM, SCR_WEM, SCR_DOUT, SCR_LB, SCR_UB, SCR_PREV, N_SCR = (
    0, 8, 10, 14, 18, 20, 28, 32, 36, 46)
# X_FLAGS: [hold, k, e_prev, first]
F_HOLD, F_K, F_EPREV, F_FIRST = range(4)

ERR_MU = -1  # control_pre: a friction coefficient that is not finite and > 0


@njit(cache=True)
def reference_kernel(p_yaw: np.ndarray, x_yaw: np.ndarray, p_us: np.ndarray, x_us: np.ndarray,
                     p_ds: np.ndarray, x_ds: np.ndarray, adapt: bool, inp: np.ndarray,
                     dt: float) -> tuple[float, float, float, float]:
    """Section 5.3.1 from the inputs: (r_des, rdot_des, vx_des, beta_max). The desired speed
    is the driver's: Eq 63 from the pedals while a pedal profile drives, the speed the driver
    holds (``v_target``, finite) while the speed driver does; Eq 63 then restarts from it."""
    vx = inp[I_VX]
    mu_mean = 0.25 * (inp[I_MU] + inp[I_MU + 1] + inp[I_MU + 2] + inp[I_MU + 3])
    k_us = x_us[0]  # the k_us adapted from the previous step's beta (causal)
    r_des, rdot = yaw_reference_kernel(p_yaw, x_yaw, inp[I_DELTA], vx, mu_mean, k_us, dt)
    bmax = beta_max_kernel(mu_mean, vx)  # Eq 7
    if adapt:  # Section 5.3.2: only the proposed VSC adapts k_us
        understeer_kernel(p_us, x_us, inp[I_BETA], bmax, dt)
    vx_des = desired_speed_kernel(p_ds, x_ds, inp[I_ACC], inp[I_BRK], dt)  # Eq 63
    v_t = inp[I_VTGT]
    if math.isfinite(v_t):
        x_ds[0] = v_t
        vx_des = v_t
    return r_des, rdot, vx_des, bmax


# --------------------------------------------------------------------------- compiled step

@njit(cache=True)
def control_reset(kind: int, P: np.ndarray, PO: np.ndarray, X: np.ndarray, XO: np.ndarray,
                  inp: np.ndarray) -> None:
    """Every block's reset at the first step (the allocator's is the caller's)."""
    misc = view(P, PO, P_MISC)
    view(X, XO, X_YAW)[:] = 0.0
    view(X, XO, X_US)[0] = view(P, PO, P_US)[0]  # the nominal k_us
    view(X, XO, X_DS)[0] = inp[I_VX]
    fl = view(X, XO, X_FLAGS)
    fl[F_HOLD] = 0.0
    fl[F_K] = 0.0
    fl[F_EPREV] = 0.0
    fl[F_FIRST] = 1.0
    view(X, XO, X_UPREV)[:] = 0.0
    view(X, XO, X_FXHAT)[:] = 0.0
    view(X, XO, X_MUC)[:] = -1.0  # no tire coefficients cached
    if kind == K_PROPOSED:
        view(X, XO, X_SPD)[:] = 0.0
        view(X, XO, X_YWS)[:] = 0.0
        view(X, XO, X_SLIP)[:] = 0.0
        obs = view(X, XO, X_OBS)
        for i in range(4):
            obs[i] = inp[I_OM + i]
            obs[4 + i] = 0.0
        view(X, XO, X_DIST)[:] = 0.0
        if misc[M_MUEST] != 0.0:  # the friction estimator starts at its nominal mu
            mue = view(X, XO, X_MUE)
            mu0 = view(P, PO, P_MUE)[MP_MU_NOMINAL]
            for i in range(4):  # FrictionEstimator.reset()
                mue[MX_MU_HAT + i] = mu0
                mue[MX_CONFIDENT + i] = 0.0
                mue[MX_T_UNCONFIDENT + i] = np.inf
                mue[MX_WIDTH + i] = np.inf
                view(X, XO, X_MUHAT)[i] = mu0
    else:
        view(X, XO, X_ABS)[:] = 0.0
        view(X, XO, X_TCS)[:] = np.inf
        view(X, XO, X_INT)[0] = 1.0


@njit(cache=True)
def _driver_pedals(P: np.ndarray, PO: np.ndarray, X: np.ndarray, XO: np.ndarray,
                   inp: np.ndarray, tract_gain: float, out: np.ndarray) -> None:
    """The driver's pedals to the powertrain and the friction brakes (``none`` and stock)."""
    t_ehb = out[OUT_TEHB:OUT_TEHB + 4]
    out3 = view(X, XO, X_OUT3)
    driver_kernel(inp[I_ACC], inp[I_BRK], tract_gain, view(P, PO, P_MISC)[M_HYBRID] != 0.0,
                  view(P, PO, P_BP), view(P, PO, P_AT), view(X, XO, X_ABS), view(X, XO, X_TCS),
                  inp, t_ehb, out3)
    out[OUT_TEMF] = out3[0]
    out[OUT_TEMR] = out3[1]
    out[OUT_TENG] = out3[2]
    if view(P, PO, P_MISC)[M_HUB] != 0.0:
        # the hub car: the pedals' "axle motor" is the axle's two wheel motors alike (the
        # brake pedal's i_f = i_r = 2: one unit of it is one unit of torque on each wheel)
        for i in range(4):
            out[OUT_THUB + i] = out3[i // 2]
        out[OUT_TEMF] = 0.0
        out[OUT_TEMR] = 0.0
        # the TCS on each wheel's own motor: the brake torque it asked for a spinning wheel
        # comes off that wheel's motor first (the same net wheel torque), the brake the rest
        meas = view(X, XO, X_SCR)[0:2]
        tcs_b = view(X, XO, X_SCR)[2:6]
        meas[0] = inp[I_THS] + inp[I_THS + 1]
        meas[1] = inp[I_THS + 2] + inp[I_THS + 3]
        tcs_wheel_brakes(view(P, PO, P_AT), view(X, XO, X_TCS), inp[I_S:I_S + 4],
                         inp[I_V:I_V + 4], meas, tcs_b)
        for i in range(4):
            shift = min(tcs_b[i], max(out[OUT_THUB + i], 0.0), t_ehb[i])
            out[OUT_THUB + i] -= shift
            t_ehb[i] -= shift


@njit(cache=True)
def _mu_changed(X: np.ndarray, XO: np.ndarray, P: np.ndarray, PO: np.ndarray,
                mu: np.ndarray) -> bool:
    """Refresh the cached tire coefficients when mu changed; False for an invalid mu."""
    cached = view(X, XO, X_MUC)
    changed = False
    for i in range(4):
        if mu[i] != cached[i]:
            changed = True
    if changed:
        for i in range(4):
            if not (math.isfinite(mu[i]) and mu[i] > 0.0):
                return False
        view2(X, XO, X_COEF)[:, :] = tire.coefficients_nb(mu, view2(P, PO, P_TIRE))
        cached[:] = mu
    return True


@njit(cache=True)
def control_pre(kind: int, P: np.ndarray, PO: np.ndarray, X: np.ndarray, XO: np.ndarray,
                inp: np.ndarray, data: np.ndarray, ctx: np.ndarray, out: np.ndarray) -> int:
    """The step up to the allocation problem: writes it into ``data`` (the packed problem,
    allocators/layout.py; its weights are preset) and ``ctx`` ([turn, oversteer, delta]).
    Returns 1 when the step calls the allocator, 0 when not, ERR_MU for an invalid mu."""
    misc = view(P, PO, P_MISC)
    dt = misc[M_DT]
    fl = view(X, XO, X_FLAGS)
    out[:] = 0.0
    for i in range(4):
        out[OUT_SDES + i] = np.nan
        out[OUT_SB + i] = np.nan
    out[OUT_FXDES] = np.nan
    out[OUT_MZDES] = np.nan
    if kind == K_PROPOSED:
        src = inp
        if misc[M_MUEST] != 0.0:  # mu_source = "estimated" (Section 3.2.5, Fig 40)
            per = int(misc[M_MUPER])
            if int(fl[F_K]) % per == 0:
                mu_estimator_kernel(view(P, PO, P_MUE), view(X, XO, X_MUE), view(P, PO, P_MUEG),
                                    view2(P, PO, P_MUET), view(X, XO, X_FXHAT),
                                    inp[I_S:I_S + 4], inp[I_AL:I_AL + 4], inp[I_FZ:I_FZ + 4],
                                    inp[I_V:I_V + 4], per * dt, view(X, XO, X_MUHAT))
            src = view(X, XO, X_INP)
            src[:] = inp
            src[I_MU:I_MU + 4] = view(X, XO, X_MUHAT)
        fl[F_K] += 1.0
        hold = fl[F_HOLD] != 0.0
        r_des, _rdot, vx_des, bmax = reference_kernel(
            view(P, PO, P_YAW), view(X, XO, X_YAW), view(P, PO, P_US), view(X, XO, X_US),
            view(P, PO, P_DS), view(X, XO, X_DS), misc[M_ADAPT] != 0.0, src, dt)
        fx_des = smc_kernel(view(P, PO, P_SPD), view(X, XO, X_SPD), src[I_VX] - vx_des, dt,
                            hold)  # Eq 83
        mz_des = smc_kernel(view(P, PO, P_YWS), view(X, XO, X_YWS), src[I_R] - r_des, dt,
                            hold)  # Eq 84
        mu = src[I_MU:I_MU + 4]
        if not _mu_changed(X, XO, P, PO, mu):
            return ERR_MU
        # allocation (Eq 85-95): B and v(s0) about the present slips, the Eq 92 bound
        s0 = src[I_S:I_S + 4]
        alpha = src[I_AL:I_AL + 4]
        fz = src[I_FZ:I_FZ + 4]
        coef = view2(X, XO, X_COEF)
        scr = view(X, XO, X_SCR)
        B = scr[SCR_B:SCR_B + 8].reshape((2, 4))
        v0 = scr[SCR_V0:SCR_V0 + 2]
        allocation_terms(s0, alpha, fz, coef, src[I_DELTA], view(P, PO, P_XW),
                         view(P, PO, P_YW), B, v0)
        ub = out[OUT_SB:OUT_SB + 4]
        bounds_kernel(mu, alpha, view(P, PO, P_MUG), view(P, PO, P_ALG), view2(P, PO, P_SBT),
                      misc[M_SFLOOR], ub)
        m, n, Bd, vd, Wvd, _Wu, _ud, lb, ubd = unpack(data)
        bs = B @ s0
        for i in range(2):
            for j in range(4):
                Bd[i, j] = B[i, j]
        vd[0] = (fx_des - v0[0]) + bs[0]
        vd[1] = (mz_des - v0[1]) + bs[1]
        if m == 4:  # the axle-split rows (w_split > 0)
            split_rows_kernel(s0, alpha, fz, coef, B, Bd, vd)
        elif m == 3:  # the roll row (roll_row = true; issue 17)
            roll_row_kernel(s0, alpha, fz, coef, src[I_DELTA], misc[M_KLTR], misc[M_LTRMAX],
                            misc[M_WROLL], Bd, vd, Wvd, 2)
        for i in range(4):
            lb[i] = -ub[i]
            ubd[i] = ub[i]
        if any_fault(src, I_FAULT):  # a flagged actuator narrows its wheels' box (vsc/faults.py)
            lim = scr[SCR_LIM:SCR_LIM + 4]
            lim[0], lim[1], lim[2], lim[3] = src[I_TMINF], src[I_TMAXF], src[I_TMINR], src[I_TMAXR]
            fault_bounds_kernel(src, I_FAULT, view(P, PO, P_DIST), lim, misc[M_RW], alpha, fz,
                                coef, lb, ubd, misc[M_HUB] != 0.0)
        scr[SCR_LB:SCR_LB + 4] = lb  # the box the fallback rule keeps (a fault collapses it)
        scr[SCR_UB:SCR_UB + 4] = ubd
        out[OUT_RDES] = r_des
        out[OUT_VXDES] = vx_des
        out[OUT_BMAX] = bmax
        out[OUT_ACTIVE] = 1.0
        out[OUT_FXDES] = fx_des
        out[OUT_MZDES] = mz_des
        return 1
    # the stock fuzzy VSCs and none: reference (nominal, for logging and the fuzzy rules)
    r_des, _rdot, vx_des, bmax = reference_kernel(
        view(P, PO, P_YAW), view(X, XO, X_YAW), view(P, PO, P_US), view(X, XO, X_US),
        view(P, PO, P_DS), view(X, XO, X_DS), False, inp, dt)
    out[OUT_RDES] = r_des
    out[OUT_VXDES] = vx_des
    out[OUT_BMAX] = bmax
    if kind == K_NONE:
        _driver_pedals(P, PO, X, XO, inp, 1.0, out)
        return 0
    r = inp[I_R]
    beta = inp[I_BETA]
    e = r_des - r
    e_dot = 0.0 if fl[F_FIRST] != 0.0 else (e - fl[F_EPREV]) / dt
    fl[F_FIRST] = 0.0
    fl[F_EPREV] = e
    turn_dir = 1.0 if (r_des if abs(r_des) > 1e-3 else inp[I_DELTA]) >= 0.0 else -1.0
    if kind == K_FUZZY1:
        m_corr = fuzzy1_kernel(view(P, PO, P_FZ), view2(P, PO, P_FZS), e, e_dot)
    else:
        m_corr = fuzzy2_kernel(view(P, PO, P_FZ), view2(P, PO, P_FZS), e, beta, turn_dir)
    # torque intervention on the driver's tractive request (Section 2.4 / Eq 60)
    x_int = view(X, XO, X_INT)
    intervention_kernel(view(P, PO, P_INT), x_int, 1.0, beta, bmax, dt)
    _driver_pedals(P, PO, X, XO, inp, x_int[0], out)
    turn = r_des if abs(r_des) > 1e-3 else inp[I_DELTA]
    tsign = 0 if abs(turn) < 1e-4 else (1 if turn > 0 else -1)
    active = abs(m_corr) > misc[M_ACTM] and tsign != 0
    out[OUT_MZDES] = m_corr
    out[OUT_ACTIVE] = 1.0 if (active or x_int[0] < 1.0) else 0.0
    if not active:
        return 0
    ctx[0] = tsign
    ctx[1] = 1.0 if m_corr * tsign < 0 else 0.0
    ctx[2] = inp[I_DELTA]
    # the allocation's bound: a wheel's friction capacity mu Fz r_w (chosen); the production
    # ABS (vsc.abs_tcs) then regulates the slip of the wheel's total torque
    m, n, Bd, vd, _Wv, _Wu, _ud, lb, ubd = unpack(data)
    vd[0] = 0.0
    vd[1] = m_corr
    for i in range(4):
        cap = inp[I_MU + i] * max(inp[I_FZ + i], 0.0) * misc[M_RW]
        lb[i] = -max(min(cap, misc[M_TBMAX]) - out[OUT_TEHB + i], 0.0)
        ubd[i] = 0.0  # brake only
    return 1


@njit(cache=True)
def control_post(kind: int, P: np.ndarray, PO: np.ndarray, X: np.ndarray, XO: np.ndarray,
                 inp: np.ndarray, called: bool, u_res: np.ndarray, status: int,
                 out: np.ndarray) -> None:
    """The step after the allocation: the fallback rule, then (proposed) the observer, slip
    SMC and distributor, or (stock, none) the corrective brake torques and the ABS."""
    misc = view(P, PO, P_MISC)
    dt = misc[M_DT]
    fallback = called and (status == ST_FAILED or status == ST_INFEASIBLE)
    out[OUT_CALL] = 1.0 if called else 0.0
    out[OUT_FALLBACK] = 1.0 if fallback else 0.0
    if kind == K_PROPOSED:
        # the fallback: the last slips, clipped to this step's box (the Eq 92 box, or the one
        # a flagged fault collapsed: control_pre keeps it in the scratch)
        box = view(X, XO, X_SCR)
        u_prev = view(X, XO, X_UPREV)
        u = out[OUT_SDES:OUT_SDES + 4]
        for i in range(4):
            u[i] = min(max(u_prev[i], box[SCR_LB + i]), box[SCR_UB + i]) if fallback else u_res[i]
        view(X, XO, X_FLAGS)[F_HOLD] = 1.0 if fallback else 0.0
        u_prev[:] = u
        # slip control (Eq 111) with the observed forces (Eq 58-59)
        fx_hat = view(X, XO, X_FXHAT)
        observer_kernel(view(P, PO, P_OBS), view(X, XO, X_OBS), inp[I_OM:I_OM + 4],
                        inp[I_THS:I_THS + 4], inp[I_TB:I_TB + 4], dt, fx_hat)
        scr = view(X, XO, X_SCR)
        t_des = scr[SCR_TDES:SCR_TDES + 4]
        slip_kernel(view(P, PO, P_SLIP), view(X, XO, X_SLIP), u, inp[I_OM:I_OM + 4],
                    inp[I_V:I_V + 4], fx_hat, dt, t_des)
        lim = scr[SCR_LIM:SCR_LIM + 4]
        lim[0] = inp[I_TMINF]
        lim[1] = inp[I_TMAXF]
        lim[2] = inp[I_TMINR]
        lim[3] = inp[I_TMAXR]
        w_em = scr[SCR_WEM:SCR_WEM + 2]
        w_em[0] = inp[I_WEMF]
        w_em[1] = inp[I_WEMR]
        faulty = any_fault(inp, I_FAULT)
        x_dist = view(X, XO, X_DIST)
        prev = scr[SCR_PREV:SCR_PREV + 10]
        if faulty:  # the step before's commands, for the rate limits of the redistribution
            prev[:x_dist.shape[0]] = x_dist
        if misc[M_HUB] != 0.0:  # one motor per wheel: no Eq 112-114 coupling
            dh = scr[SCR_DOUT:SCR_DOUT + 8]
            hub_distributor_kernel(view(P, PO, P_DIST), x_dist, t_des, lim,
                                   inp[I_OM:I_OM + 4], dt, dh)
            if faulty:  # a flagged motor or brake: that wheel redone
                hub_fault_distribute_kernel(inp, I_FAULT, view(P, PO, P_DIST), t_des, lim,
                                            inp[I_OM:I_OM + 4], dt, prev, dh, x_dist)
            out[OUT_TEMF] = 0.0
            out[OUT_TEMR] = 0.0
            for i in range(4):
                out[OUT_THUB + i] = dh[i]
                out[OUT_TEHB + i] = dh[4 + i]
            out[OUT_TENG] = 0.0
            return
        dout = scr[SCR_DOUT:SCR_DOUT + 6]
        distributor_kernel(view(P, PO, P_DIST), x_dist, t_des, lim, w_em, dt,
                           dout)  # Eq 112-114
        if faulty:  # the brakes take over a flagged motor (vsc/faults.py)
            fault_distribute_kernel(inp, I_FAULT, view(P, PO, P_DIST), t_des, lim, w_em, dt,
                                    prev, dout, x_dist)
        out[OUT_TEMF] = dout[0]
        out[OUT_TEMR] = dout[1]
        for i in range(4):
            out[OUT_TEHB + i] = dout[2 + i]
        out[OUT_TENG] = 0.0
        return
    t_ehb = out[OUT_TEHB:OUT_TEHB + 4]
    if called and not fallback:  # the corrective brake torques on top of the driver's
        for i in range(4):
            t_ehb[i] = t_ehb[i] + max(-u_res[i], 0.0)
    # the ABS over the whole friction torque of each wheel (driver and VSC)
    abs_kernel(view(P, PO, P_AT), view(X, XO, X_ABS), t_ehb, inp[I_S:I_S + 4],
               inp[I_TB:I_TB + 4], inp[I_V:I_V + 4], t_ehb)
