"""The plant's integrators: the EHB's own RK4 steps and the mechanical step schemes.

Integration (``[integration]`` of vehicle.toml; issue 14). The stiff part of the plant is
linear: the half-shaft spring-damper (Eq 22, ``T_ihs = k_hs th_i + c_hs (w_ihs - w_i)``) between
the differential's side gears (Eq 20, inertia matrix Eq 21) and the wheels (Eq 29's ``T_ihs``
term). With the wheels free its fastest mode has ``lambda = -2459 +- 1466j 1/s``
(``plant.driveline.driveline_eigenvalues``): one classical RK4 step of 1 ms amplifies it by
``|R(lambda h)| = 1.05`` per step, which is why the plant used two 0.5 ms sub-steps. The
exponential schemes write each driven axle's ``z = [w_lhs, w_rhs, th_l, th_r, omega_l,
omega_r]`` as ``z' = L z + N(x)``, ``L`` that coupling (``plant.driveline.shaft_matrix``:
Eq 20-22 and the shaft term of Eq 29, constant) and ``N`` everything else (motor/engine torque
on the side gears, tire, brake and rolling torques on the wheels, all other states), and take
one exponential Runge-Kutta step (Cox & Matthews 2002): ``"etd3"`` (default, ETD3RK, three
evaluations of ``N``) or ``"etd"`` (ETDRK4, four); their matrices ``e^{Lh/2}``, ``e^{Lh}``,
``phi_k(Lh)`` are computed once per vehicle (``plant.driveline.shaft_etd_matrices``). Both
are exact for the linear spring-damper under constant forcing (tests/test_plant_driveline.py:
the free damped oscillation and the steady twist under constant torque against their closed
forms), keep steady states, and on every state outside the shafts they *are* Kutta's RK3 or
classical RK4. The other stiff term is a wheel held by its brake in the friction's linear
zone ``|omega| < omega_brake`` (a locked or stopped wheel: rate ``T_b / (I_w omega_brake)``
up to 3.6e3 1/s, plus the contact damper's 1.5e3 1/s at standstill); a step in which a wheel
braked with more than ``ETD_TB_MIN`` may reach that zone is taken by the old scheme instead
(``ETD_FALLBACK_SUBSTEPS`` = 2 RK4 sub-steps of 0.5 ms, stable there as before;
``S[KS_SC + SC_IMP]`` is 1 after such a step). Scheme ``"rk4"`` is classical RK4 with
``substeps`` sub-steps on everything (the scheme before issue 14 with ``substeps = 2``). In all,
the EHB (Eq 23-27, depends only on its requests) is advanced first by its own RK4 steps and its
disc torques (Eq 28) interpolated in time; the battery uses the trapezoidal rule over the step.

Kernels: :func:`_ehb_advance` (the EHB over the step, its disc torques at the nodes),
:func:`_brake_at` (their interpolation), :func:`_rk4`, :func:`_etd`, :func:`_etd3` (one
control step in place on the state, :func:`plant.deriv._deriv` the right-hand side) and
:func:`_near_lock` (the exponential schemes' fallback test). :func:`plant.vehicle.plant_step`
chooses among them (``P[KP_SCHEME]``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant import body as bd
from plant import driveline as dl
from plant import ehb
from plant.deriv import _deriv
from plant.state import (
    C_TEHB,
    E_PAMB,
    MODE_CONVENTIONAL,
    MODE_HYBRID,
    MODE_IDEAL,
    N_PHI6,
    NX,
    S_DF,
    S_DR,
    S_EHB,
    SC_PC,
    SC_PDES,
    SC_TB0,
    WK_EK,
    WK_K1,
    WK_K2,
    WK_K3,
    WK_K4,
    WK_TBN,
    WK_XA,
    WK_XT,
)

ETD_TB_MIN = 600.0  # Nm; chosen: brake rate 600/(I_w omega_brake) = 0.5/ms, harmless explicitly
ETD_FALLBACK_SUBSTEPS = 2  # chosen: the RK4 sub-steps that were stable near lock before issue 14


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
def _ehb_substep(xeh: np.ndarray, pdes: np.ndarray, pe: np.ndarray, h: float,
                 ek: np.ndarray) -> None:
    """One RK4 step of the EHB alone (its states depend only on the torque requests, here
    their target pressures ``pdes``); ``ek``: 25 values of workspace."""
    n = 5
    k1 = ek[0:5]
    k2 = ek[5:10]
    k3 = ek[10:15]
    k4 = ek[15:20]
    xt = ek[20:25]
    ehb.ehb_deriv_targets(xeh, pdes, pe, k1)
    for j in range(n):
        xt[j] = xeh[j] + 0.5 * h * k1[j]
    ehb.ehb_deriv_targets(xt, pdes, pe, k2)
    for j in range(n):
        xt[j] = xeh[j] + 0.5 * h * k2[j]
    ehb.ehb_deriv_targets(xt, pdes, pe, k3)
    for j in range(n):
        xt[j] = xeh[j] + h * k3[j]
    ehb.ehb_deriv_targets(xt, pdes, pe, k4)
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
def _ehb_advance(x: np.ndarray, u: np.ndarray, mode: int, pe: np.ndarray, dt: float,
                 nehb: int, wk: np.ndarray, sc: np.ndarray) -> int:
    """Advance the EHB over the whole step by ``nehb`` RK4 steps of its own (Eq 23-27) and
    store its disc torques at those nodes in row WK_TBN (Eq 27-28); returns the number of
    intervals (1 in ``ideal`` mode, where the requests act at once)."""
    tn = wk[WK_TBN * NX:(WK_TBN + 1) * NX]
    ek = wk[WK_EK * NX:WK_EK * NX + 25]
    pcal = sc[SC_PC:SC_PC + 4]
    treq = u[C_TEHB:C_TEHB + 4]
    if mode == MODE_IDEAL:
        for i in range(4):
            tn[i] = treq[i]
            tn[4 + i] = treq[i]
        return 1
    xeh = x[S_EHB:S_EHB + 5]
    pdes = sc[SC_PDES:SC_PDES + 4]
    for i in range(4):
        pdes[i] = ehb.target_pressure(i, treq[i], pe)  # Fig 29's first block, once a step
    _brake_torques(xeh, pe, pcal, tn[0:4])
    he = dt / nehb
    for k in range(nehb):
        _ehb_substep(xeh, pdes, pe, he, ek)  # Eq 23-27
        _brake_torques(xeh, pe, pcal, tn[4 * (k + 1):4 * (k + 2)])  # Eq 27-28
    return nehb


@njit(cache=True, inline="always")
def _work_views(wk: np.ndarray, sc: np.ndarray):  # type: ignore[no-untyped-def]
    """The step schemes' workspace (one source for :func:`_rk4`, :func:`_etd`, :func:`_etd3`):
    the rows ``k1, k2, k3, k4, xt, xa, tn`` of ``wk`` (``NX`` values each; ``tn`` the EHB's
    disc torques at its nodes, :func:`_ehb_advance`) and the brake torques ``tb`` in ``sc``."""
    return (wk[WK_K1 * NX:(WK_K1 + 1) * NX], wk[WK_K2 * NX:(WK_K2 + 1) * NX],
            wk[WK_K3 * NX:(WK_K3 + 1) * NX], wk[WK_K4 * NX:(WK_K4 + 1) * NX],
            wk[WK_XT * NX:(WK_XT + 1) * NX], wk[WK_XA * NX:(WK_XA + 1) * NX],
            wk[WK_TBN * NX:(WK_TBN + 1) * NX], sc[SC_TB0:SC_TB0 + 4])


@njit(cache=True, inline="always")
def _etd_start(wk: np.ndarray, sc: np.ndarray, mode: int, dt: float, nsub: int):  # type: ignore[no-untyped-def]
    """The opening both ETD schemes share: :func:`_work_views`, the number of driven axles
    (their shafts are the linear part: 2 hybrid, 1 conventional, 0 ideal and hub), the
    sub-step ``h`` and its half ``hh``."""
    k1, k2, k3, k4, xt, xa, tn, tb = _work_views(wk, sc)
    nax = 2 if mode == MODE_HYBRID else (1 if mode == MODE_CONVENTIONAL else 0)
    h = dt / nsub
    return k1, k2, k3, k4, xt, xa, tn, tb, nax, h, 0.5 * h


@njit(cache=True)
def _rk4(x: np.ndarray, u: np.ndarray, mode: int, pc: np.ndarray, pw: np.ndarray,
         pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray, pdr: np.ndarray, pe: np.ndarray,
         pg: np.ndarray, coef: np.ndarray, dt: float, nsub: int, ne: int, wk: np.ndarray,
         aux: np.ndarray, sc: np.ndarray) -> None:
    """One control step ``dt`` in place on ``x`` by ``nsub`` classical RK4 sub-steps (scheme
    "rk4", the one before issue 14, and the fallback of "etd" near wheel lock).

    The EHB depends only on its (held) requests, so it was advanced first over the whole step
    (:func:`_ehb_advance`, ``ne`` intervals); its disc torques at those nodes are
    interpolated linearly for the sub-steps of everything else."""
    n = NX
    k1, k2, k3, k4, xt, xa, tn, tb = _work_views(wk, sc)
    h = dt / nsub
    for m in range(nsub):
        f0 = m / nsub
        _brake_at(tn, ne, f0, tb)
        _deriv(x, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, False, k1, aux, sc)
        for j in range(n):
            xt[j] = x[j] + 0.5 * h * k1[j]
        _brake_at(tn, ne, f0 + 0.5 / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, False, k2, aux, sc)
        for j in range(n):
            xt[j] = x[j] + 0.5 * h * k2[j]
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, False, k3, aux, sc)
        for j in range(n):
            xt[j] = x[j] + h * k3[j]
        _brake_at(tn, ne, (m + 1.0) / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, False, k4, aux, sc)
        for j in range(S_EHB):  # the EHB states were advanced before
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        for j in range(S_EHB + 5, n):
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True, inline="always")
def _commit_shafts(x: np.ndarray, xt: np.ndarray, nax: int) -> None:
    """The ETD steps' last line: each driven axle's shaft coordinates (side-gear speeds and
    twists, its two wheel speeds), computed exactly into ``xt``, become the new state."""
    for ax in range(nax):
        sd = S_DF if ax == 0 else S_DR
        om0 = bd.OM + 2 * ax
        for r in range(4):
            x[sd + r] = xt[sd + r]
        x[om0] = xt[om0]
        x[om0 + 1] = xt[om0 + 1]


@njit(cache=True, inline="always")
def _etd_half_stage(x: np.ndarray, u: np.ndarray, mode: int, pc: np.ndarray, pw: np.ndarray,
                    pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray, pdr: np.ndarray,
                    pg: np.ndarray, coef: np.ndarray, mf: np.ndarray, mr: np.ndarray, m: int,
                    nsub: int, hh: float, nax: int, ne: int, k1: np.ndarray, k2: np.ndarray,
                    xa: np.ndarray, tn: np.ndarray, tb: np.ndarray, aux: np.ndarray,
                    sc: np.ndarray) -> None:
    """The first two stages both ETD schemes share (sub-step ``m`` of ``nsub``): ``k1 = N(x)``
    at the sub-step's start, the half-step point ``a = E2 x + P2 N(x)`` (Euler on the states
    outside the shafts) into ``xa``, and ``k2 = N(a)`` with the brakes at the half step."""
    f0 = m / nsub
    _brake_at(tn, ne, f0, tb)
    _deriv(x, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, True, k1, aux, sc)
    for j in range(NX):
        xa[j] = x[j] + hh * k1[j]
    for ax in range(nax):  # a = E2 x + P2 N(x)
        dl.shaft_matvec2(xa, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                         mf if ax == 0 else mr, 0, x, N_PHI6, k1, 1.0, k1, 0.0)
    _brake_at(tn, ne, f0 + 0.5 / nsub, tb)
    _deriv(xa, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, True, k2, aux, sc)


@njit(cache=True)
def _etd(x: np.ndarray, u: np.ndarray, mode: int, pc: np.ndarray, pw: np.ndarray,
         pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray, pdr: np.ndarray, pe: np.ndarray,
         pg: np.ndarray, coef: np.ndarray, mf: np.ndarray, mr: np.ndarray, dt: float,
         nsub: int, ne: int, wk: np.ndarray, aux: np.ndarray, sc: np.ndarray) -> None:
    """One control step ``dt`` in place on ``x``, scheme "etd" (module docstring): per
    sub-step ``h`` the exponential RK4 of Cox & Matthews on ``x' = L x + N(x)``, ``L`` the
    half-shaft coupling of each driven axle (``mf``, ``mr``: the six matrices of
    :func:`plant.driveline.shaft_etd_matrices`, 216 values each) and ``N`` the rest
    (:func:`_deriv` with ``split``); on every state outside the shafts it is classical RK4.
    The EHB as in :func:`_rk4`."""
    n = NX
    k1, k2, k3, k4, xt, xa, tn, tb, nax, h, hh = _etd_start(wk, sc, mode, dt, nsub)
    # offsets of E2, P2 in an axle's matrices (the final line's E, F1..F3 in shaft_etd_final)
    E2, P2 = 0, N_PHI6
    for m in range(nsub):
        _etd_half_stage(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, mf, mr, m, nsub, hh,
                        nax, ne, k1, k2, xa, tn, tb, aux, sc)
        for j in range(n):
            xt[j] = x[j] + hh * k2[j]
        for ax in range(nax):  # b = E2 x + P2 N(a)
            dl.shaft_matvec2(xt, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                             mf if ax == 0 else mr, E2, x, P2, k2, 1.0, k2, 0.0)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, True, k3, aux, sc)
        for j in range(n):
            xt[j] = x[j] + h * k3[j]
        for ax in range(nax):  # c = E2 a + P2 (2 N(b) - N(x))
            dl.shaft_matvec2(xt, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                             mf if ax == 0 else mr, E2, xa, P2, k3, 2.0, k1, -1.0)
        _brake_at(tn, ne, (m + 1.0) / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, True, k4, aux, sc)
        for ax in range(nax):  # the shaft coordinates of the new state, into xt
            dl.shaft_etd_final(xt, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                               mf if ax == 0 else mr, x, k1, k2, k3, k4)
        h6 = h / 6.0
        for j in range(S_EHB):  # the EHB states were advanced before
            x[j] += h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        for j in range(S_EHB + 5, n):
            x[j] += h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        _commit_shafts(x, xt, nax)


@njit(cache=True)
def _etd3(x: np.ndarray, u: np.ndarray, mode: int, pc: np.ndarray, pw: np.ndarray,
          pmf: np.ndarray, pmr: np.ndarray, pdf: np.ndarray, pdr: np.ndarray, pe: np.ndarray,
          pg: np.ndarray, coef: np.ndarray, mf: np.ndarray, mr: np.ndarray, dt: float,
          nsub: int, ne: int, wk: np.ndarray, aux: np.ndarray, sc: np.ndarray) -> None:
    """As :func:`_etd` with the three-stage exponential RK of Cox & Matthews (ETD3RK), which
    is Kutta's third-order RK on every state outside the shafts."""
    n = NX
    k1, k2, k3, k4, xt, xa, tn, tb, nax, h, hh = _etd_start(wk, sc, mode, dt, nsub)
    E, Q = 2 * N_PHI6, 6 * N_PHI6  # offsets in an axle's matrices (E2, P2 at 0: _etd_half_stage)
    for m in range(nsub):
        _etd_half_stage(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, mf, mr, m, nsub, hh,
                        nax, ne, k1, k2, xa, tn, tb, aux, sc)
        for j in range(n):
            xt[j] = x[j] + h * (2.0 * k2[j] - k1[j])
        for ax in range(nax):  # b = E x + Q (2 N(a) - N(x))
            dl.shaft_matvec2(xt, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                             mf if ax == 0 else mr, E, x, Q, k2, 2.0, k1, -1.0)
        _brake_at(tn, ne, (m + 1.0) / nsub, tb)
        _deriv(xt, u, tb, mode, pc, pw, pmf, pmr, pdf, pdr, pg, coef, True, k3, aux, sc)
        for ax in range(nax):  # E x + F1 N0 + 4 F2 Na + F3 Nb, into xt
            dl.shaft_etd_final(xt, S_DF if ax == 0 else S_DR, bd.OM + 2 * ax,
                               mf if ax == 0 else mr, x, k1, k2, k2, k3)
        h6 = h / 6.0
        for j in range(S_EHB):  # the EHB states were advanced before
            x[j] += h6 * (k1[j] + 4.0 * k2[j] + k3[j])
        for j in range(S_EHB + 5, n):
            x[j] += h6 * (k1[j] + 4.0 * k2[j] + k3[j])
        _commit_shafts(x, xt, nax)


@njit(cache=True)
def _near_lock(x: np.ndarray, tn: np.ndarray, ne: int, pw: np.ndarray, dt: float) -> bool:
    """Whether a braked wheel is in, or may reach within this step, the brakes' linear zone
    ``|omega| < omega_brake`` (a locked or stopped wheel): there the friction's rate
    ``T_b / (I_w omega_brake)`` (up to 3.6e3 1/s, plus 1.5e3 of the contact damper at
    standstill) is too stiff for one explicit 1 ms step. Only torques over ``ETD_TB_MIN``
    count (below, the rate is under 0.5/ms)."""
    iw = pw[bd.W_IW]
    omb = pw[bd.W_OMB]
    for i in range(4):
        tmax = 0.0
        for k in range(ne + 1):
            tmax = max(tmax, tn[4 * k + i])
        # the brake alone moves omega by dt T_b / I_w in a step; margin 3x, plus 4 zone widths
        if tmax > ETD_TB_MIN and abs(x[bd.OM + i]) < 4.0 * omb + 3.0 * dt * tmax / iw:
            return True
    return False
