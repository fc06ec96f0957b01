"""Electro-hydraulic brakes: pump, accumulator, valves, calipers, discs and the pressure loop
(seed Eq 23-28, Fig 24-30).

One isolated circuit (Fig 24): a pump (1) lifts fluid from the reservoir at ambient pressure
(6) into a hydro-pneumatic accumulator (2); per wheel an inlet valve (3) feeds the wheel
cylinder (5) from the accumulator and an outlet valve (4) dumps it to the reservoir.

- Eq 23, pump: ``q_p = f(p_acc - p_a)`` from a table (flow falls to zero at the cut-off
  pressure, so the accumulator settles there).
- Eq 24, accumulator: ``dp_acc/dt = q_acc kappa p_acc / V_o (p_acc/P_o)^(1/kappa)`` with
  ``q_acc = q_p - sum(q_in)``. This is Poisson's law ``p V_gas^kappa = P_o V_o^kappa``
  differentiated, so ``V_o`` is the gas volume at the precharge pressure ``P_o`` (the seed's
  wording "initial volume of the fluid" is read that way); pressures absolute.
- Eq 25, valves: ``q = u A alpha sqrt(2/rho |dp|) sign(dp)`` with ``u`` in [0, 1]. Regularised:
  below ``p_lam`` the flow is linear in dp with the same value at ``p_lam`` (laminar), which
  removes the infinite slope of sqrt at dp = 0 (stiffness, chatter at the set point).
- Eq 26-27, caliper: ``dV_c/dt = q_in - q_out``, ``p_c = p_a + g(V_c)`` from a p-V table per axle
  (Fig 28's shape), extrapolated linearly beyond both ends.
- Eq 28, disc: ``T_b = n mu_B r_B A_B (p_c - p_a)`` with ``n = 2`` pad faces (the seed's factor
  2), ``A_B`` the piston area, floored at 0.
- Fig 29, pressure control: target ``p_des = p_a + T_req / (n mu r A)`` (clipped to
  ``p_target_max``), ``u_in = sat(k e)``, ``u_out = sat(-k e)`` with ``e = p_des - p_c`` and
  ``k = 1 / p_band`` (valves fully open for errors over ``p_band``); plus a dump rule: a target
  under ``p_dump`` (gauge) opens the outlet fully, so a release goes all the way to ambient.

State: ``x = [V_fl, V_fr, V_rl, V_rr, p_acc]`` (m^3 of fluid in each caliper, Pa absolute).
Input: brake torque requests ``T_req[4] >= 0`` [Nm]. Output: torque magnitudes >= 0 (the wheel
model gives them the sign opposing the spin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from plant.params import ParameterError, data_path, from_table, pack, read_toml
from plant.tables import check_increasing, interp1, offsets

N_PUMP = 7
N_PV = 9
FP = tuple[(float,) * N_PUMP]  # type: ignore[misc]
FV = tuple[(float,) * N_PV]  # type: ignore[misc]
BAR = 1.0e5


@dataclass(frozen=True)
class EhbParams:
    p_amb: float         # ambient (reservoir) pressure [Pa abs]
    rho: float           # brake fluid density [kg/m^3]
    alpha_flow: float    # orifice discharge coefficient (Eq 25's alpha)
    a_inlet: float       # inlet valve orifice area, wide open [m^2]
    a_outlet: float      # outlet valve orifice area, wide open [m^2]
    p_lam: float         # laminar/turbulent transition of the orifice law [Pa]
    kappa: float         # polytropic index of the accumulator gas (Eq 24)
    v_gas0: float        # gas volume at the precharge pressure (Eq 24's V_o) [m^3]
    p_pre: float         # precharge pressure (Eq 24's P_o) [Pa abs]
    mu_pad: float        # pad-disc friction coefficient (Eq 28's mu_B)
    n_faces: float       # friction faces per disc (Eq 28's factor 2)
    r_eff_f: float       # effective friction radius, front [m] (Eq 28's r_B)
    r_eff_r: float       # effective friction radius, rear [m]
    a_piston_f: float    # caliper piston area, front [m^2] (Eq 28's A_B)
    a_piston_r: float    # caliper piston area, rear [m^2]
    p_band: float        # pressure error that opens a valve fully (Fig 29's gain k = 1/p_band) [Pa]
    p_dump: float        # targets below this (gauge) open the outlet fully [Pa]
    p_target_max: float  # highest target pressure (gauge) [Pa]
    pump_dp: FP          # pump map: p_acc - p_a [Pa], increasing (Eq 23)
    pump_q: FP           # pump map: delivered flow [m^3/s]
    pv_v_f: FV           # caliper map, front: fluid volume [m^3], from 0, increasing (Eq 27)
    pv_p_f: FV           # caliper map, front: gauge pressure [Pa], from 0, increasing
    pv_v_r: FV           # caliper map, rear: fluid volume [m^3]
    pv_p_r: FV           # caliper map, rear: gauge pressure [Pa]

    @property
    def torque_per_pa(self) -> tuple[float, float, float, float]:
        """Eq 28 gain ``n mu r A`` [Nm/Pa] per wheel (fl, fr, rl, rr)."""
        gf = self.n_faces * self.mu_pad * self.r_eff_f * self.a_piston_f
        gr = self.n_faces * self.mu_pad * self.r_eff_r * self.a_piston_r
        return gf, gf, gr, gr

    @property
    def p_acc_charged(self) -> float:
        """Accumulator pressure where the pump flow reaches zero [Pa abs]."""
        q = np.asarray(self.pump_q)
        dp = np.asarray(self.pump_dp)
        k = int(np.argmax(q <= 0.0)) if np.any(q <= 0.0) else len(q) - 1
        return self.p_amb + float(dp[k])


_O = offsets(EhbParams)
_PA = _O["p_amb"][0]
_RHO = _O["rho"][0]
_ALF = _O["alpha_flow"][0]
_AIN = _O["a_inlet"][0]
_AOUT = _O["a_outlet"][0]
_PLAM = _O["p_lam"][0]
_KAP = _O["kappa"][0]
_VG0 = _O["v_gas0"][0]
_PPRE = _O["p_pre"][0]
_MU = _O["mu_pad"][0]
_NF = _O["n_faces"][0]
_RF = _O["r_eff_f"][0]
_RR = _O["r_eff_r"][0]
_APF = _O["a_piston_f"][0]
_APR = _O["a_piston_r"][0]
_PBAND = _O["p_band"][0]
_PDUMP = _O["p_dump"][0]
_PTMAX = _O["p_target_max"][0]
_PDP = _O["pump_dp"][0]
_PQ = _O["pump_q"][0]
_VF = _O["pv_v_f"][0]
_PF = _O["pv_p_f"][0]
_VR = _O["pv_v_r"][0]
_PR = _O["pv_p_r"][0]
NX = 5  # state size


def load_ehb(path: str | Path | None = None) -> EhbParams:
    """EHB parameters from ``[ehb]`` of ``plant/data/ehb.toml`` (or ``path``)."""
    p = data_path("ehb.toml") if path is None else Path(path)
    doc = read_toml(p)
    where = f"{p} [ehb]"
    if "ehb" not in doc:
        raise ParameterError(f"{where}: missing table")
    ep = from_table(EhbParams, doc["ehb"], where,
                    positive=("p_amb", "rho", "alpha_flow", "a_inlet", "a_outlet", "p_lam",
                              "kappa", "v_gas0", "p_pre", "mu_pad", "n_faces", "r_eff_f",
                              "r_eff_r", "a_piston_f", "a_piston_r", "p_band",
                              "p_target_max"),
                    nonnegative=("p_dump", "pump_dp", "pump_q", "pv_v_f", "pv_p_f", "pv_v_r",
                                 "pv_p_r"))
    for name in ("pump_dp", "pv_v_f", "pv_p_f", "pv_v_r", "pv_p_r"):
        check_increasing(getattr(ep, name), f"{where}.{name}")
    for name in ("pv_v_f", "pv_p_f", "pv_v_r", "pv_p_r", "pump_dp"):
        if getattr(ep, name)[0] != 0.0:
            raise ParameterError(f"{where}.{name}: must start at 0")
    if ep.pump_q[-1] != 0.0:
        raise ParameterError(f"{where}.pump_q: last value must be 0 (the pump's cut-off)")
    if ep.p_pre >= ep.p_acc_charged:
        raise ParameterError(f"{where}.p_pre: precharge must lie below the pump cut-off pressure")
    if ep.p_target_max + ep.p_amb > ep.p_acc_charged:
        raise ParameterError(f"{where}.p_target_max: above what the accumulator holds")
    return ep


def pack_ehb(ep: EhbParams) -> np.ndarray:
    return pack(ep)


# ----------------------------------------------------------------------------- njit model


@njit(cache=True)
def _pv(V: float, vt: np.ndarray, pt: np.ndarray) -> float:
    """Eq 27 gauge pressure from volume, linear extrapolation beyond both ends."""
    n = vt.shape[0]
    if V <= 0.0:
        return V * (pt[1] - pt[0]) / (vt[1] - vt[0])
    if V >= vt[n - 1]:
        return pt[n - 1] + (V - vt[n - 1]) * (pt[n - 1] - pt[n - 2]) / (vt[n - 1] - vt[n - 2])
    return interp1(V, vt, pt)


@njit(cache=True)
def caliper_pressure(i: int, V: float, pk: np.ndarray) -> float:
    """Caliper ``i`` (0..3) absolute pressure [Pa] at fluid volume ``V`` (Eq 27)."""
    if i < 2:
        return pk[_PA] + _pv(V, pk[_VF:_VF + N_PV], pk[_PF:_PF + N_PV])
    return pk[_PA] + _pv(V, pk[_VR:_VR + N_PV], pk[_PR:_PR + N_PV])


@njit(cache=True)
def caliper_volume(i: int, p_abs: float, pk: np.ndarray) -> float:
    """Inverse of :func:`caliper_pressure` on the table range (for initial states)."""
    g = max(p_abs - pk[_PA], 0.0)
    if i < 2:
        return interp1(g, pk[_PF:_PF + N_PV], pk[_VF:_VF + N_PV])
    return interp1(g, pk[_PR:_PR + N_PV], pk[_VR:_VR + N_PV])


@njit(cache=True)
def torque_gain(i: int, pk: np.ndarray) -> float:
    """Eq 28 gain ``n mu_B r_B A_B`` of wheel ``i`` [Nm/Pa]."""
    if i < 2:
        return pk[_NF] * pk[_MU] * pk[_RF] * pk[_APF]
    return pk[_NF] * pk[_MU] * pk[_RR] * pk[_APR]


@njit(cache=True)
def orifice_flow(u: float, area: float, dp: float, pk: np.ndarray) -> float:
    """Eq 25 [m^3/s], regularised (linear for |dp| < p_lam)."""
    if u == 0.0:  # closed valve (most calls: one of each pair is closed)
        return 0.0
    c = u * area * pk[_ALF] * math.sqrt(2.0 / pk[_RHO])  # Eq 25
    pl = pk[_PLAM]
    if dp >= pl:
        return c * math.sqrt(dp)
    if dp <= -pl:
        return -c * math.sqrt(-dp)
    return c * dp / math.sqrt(pl)


@njit(cache=True)
def pump_flow(p_acc: float, pk: np.ndarray) -> float:
    """Eq 23 [m^3/s]."""
    return interp1(p_acc - pk[_PA], pk[_PDP:_PDP + N_PUMP], pk[_PQ:_PQ + N_PUMP])  # Eq 23


@njit(cache=True)
def accumulator_rate(q_acc: float, p_acc: float, pk: np.ndarray) -> float:
    """Eq 24: ``dp_acc/dt`` [Pa/s] for the net inflow ``q_acc`` [m^3/s]."""
    return q_acc * pk[_KAP] * p_acc / pk[_VG0] * (p_acc / pk[_PPRE]) ** (1.0 / pk[_KAP])  # Eq 24


@njit(cache=True)
def target_pressure(i: int, T_req: float, pk: np.ndarray) -> float:
    """Fig 29's first block: torque request [Nm] -> target caliper pressure [Pa abs]."""
    g = min(max(T_req, 0.0) / torque_gain(i, pk), pk[_PTMAX])
    return pk[_PA] + g


@njit(cache=True)
def valve_commands(p_des: float, p_c: float, pk: np.ndarray) -> tuple[float, float]:
    """Fig 29: (u_in, u_out) in [0, 1] from the pressure error, with the dump rule."""
    if p_des - pk[_PA] < pk[_PDUMP]:
        return 0.0, 1.0
    e = (p_des - p_c) / pk[_PBAND]
    u_in = min(1.0, max(0.0, e))
    u_out = min(1.0, max(0.0, -e))
    return u_in, u_out


@njit(cache=True)
def ehb_pressure(x: np.ndarray, pk: np.ndarray, out: np.ndarray) -> None:
    """Caliper pressures [Pa abs] of the four wheels into ``out[0:4]`` (Eq 27)."""
    for i in range(4):
        out[i] = caliper_pressure(i, x[i], pk)


@njit(cache=True)
def ehb_torque(x: np.ndarray, pk: np.ndarray, out: np.ndarray) -> None:
    """Brake torque magnitudes [Nm] >= 0 into ``out[0:4]`` (Eq 28)."""
    for i in range(4):
        out[i] = torque_gain(i, pk) * max(caliper_pressure(i, x[i], pk) - pk[_PA], 0.0)  # Eq 28


@njit(cache=True)
def ehb_deriv_targets(x: np.ndarray, p_des: np.ndarray, pk: np.ndarray, dx: np.ndarray) -> None:
    """``dx[0:5]`` for the target pressures ``p_des[0:4]`` [Pa abs] of :func:`target_pressure`
    (Eq 23-27, Fig 29): the plant computes them once per step (its requests are held)."""
    p_acc = x[4]
    pa = pk[_PA]
    q_in_sum = 0.0
    for i in range(4):
        p_c = caliper_pressure(i, x[i], pk)  # Eq 27
        u_in, u_out = valve_commands(p_des[i], p_c, pk)  # Fig 29
        q_in = orifice_flow(u_in, pk[_AIN], p_acc - p_c, pk)  # Eq 25
        q_out = orifice_flow(u_out, pk[_AOUT], p_c - pa, pk)
        dx[i] = q_in - q_out  # Eq 26
        q_in_sum += q_in
    dx[4] = accumulator_rate(pump_flow(p_acc, pk) - q_in_sum, p_acc, pk)  # Eq 23-24


@njit(cache=True)
def ehb_deriv(x: np.ndarray, T_req: np.ndarray, pk: np.ndarray, dx: np.ndarray) -> None:
    """``dx[0:5]`` for brake torque requests ``T_req[0:4]`` [Nm] (Eq 23-27, Fig 29)."""
    p_des = np.empty(4)
    for i in range(4):
        p_des[i] = target_pressure(i, T_req[i], pk)  # Fig 29's first block
    ehb_deriv_targets(x, p_des, pk, dx)


@njit(cache=True)
def ehb_initial_state(pk: np.ndarray, x: np.ndarray) -> None:
    """Calipers empty (ambient), accumulator charged to the pump cut-off."""
    for i in range(4):
        x[i] = 0.0
    dp = pk[_PDP:_PDP + N_PUMP]
    q = pk[_PQ:_PQ + N_PUMP]
    k = N_PUMP - 1
    for j in range(N_PUMP):
        if q[j] <= 0.0:
            k = j
            break
    x[4] = pk[_PA] + dp[k]


@njit(cache=True)
def _rk4_run(x0: np.ndarray, T_req_hist: np.ndarray, dt: float, pk: np.ndarray,
             p_hist: np.ndarray, acc_hist: np.ndarray) -> None:
    """Integrate with RK4 (request held over each step); record gauge pressures [Pa]."""
    x = x0.copy()
    k1 = np.empty(NX)
    k2 = np.empty(NX)
    k3 = np.empty(NX)
    k4 = np.empty(NX)
    xt = np.empty(NX)
    n = T_req_hist.shape[0]
    for s in range(n + 1):
        for i in range(4):
            p_hist[s, i] = caliper_pressure(i, x[i], pk) - pk[_PA]
        acc_hist[s] = x[4] - pk[_PA]
        if s == n:
            break
        tr = T_req_hist[s]
        ehb_deriv(x, tr, pk, k1)
        for j in range(NX):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        ehb_deriv(xt, tr, pk, k2)
        for j in range(NX):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        ehb_deriv(xt, tr, pk, k3)
        for j in range(NX):
            xt[j] = x[j] + dt * k3[j]
        ehb_deriv(xt, tr, pk, k4)
        for j in range(NX):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


# ----------------------------------------------------------------------------- Python helpers


def ehb_simulate(T_req: np.ndarray, dt: float, params: EhbParams | None = None,
                 x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the EHB alone for a request history ``T_req`` (steps x 4, Nm held per step).

    Returns ``(t [s], p_gauge [bar] (steps+1 x 4), p_acc_gauge [bar])``."""
    ep = load_ehb() if params is None else params
    pk = pack(ep)
    req = np.ascontiguousarray(T_req, dtype=np.float64)
    if req.ndim != 2 or req.shape[1] != 4:
        raise ValueError("T_req must have shape (steps, 4)")
    if x0 is None:
        x0 = np.empty(NX)
        ehb_initial_state(pk, x0)
    n = req.shape[0]
    p = np.empty((n + 1, 4))
    acc = np.empty(n + 1)
    _rk4_run(np.asarray(x0, dtype=np.float64), req, float(dt), pk, p, acc)
    return np.arange(n + 1) * dt, p / BAR, acc / BAR


def ehb_step_response(p_target_bar: float = 180.0, t_end: float = 0.2, dt: float = 1e-4,
                      wheel: int = 0, t_release: float | None = None,
                      params: EhbParams | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fig 30: a step of target pressure on one wheel (default fl) at t = 0, optionally
    released (target 0) at ``t_release``. Returns ``(t [s], p [bar gauge])`` of that wheel."""
    if not 0 <= wheel < 4:
        raise ValueError(f"wheel must be 0..3 (fl, fr, rl, rr), got {wheel}")
    ep = load_ehb() if params is None else params
    n = int(round(t_end / dt))
    t = np.arange(n) * dt
    req = np.zeros((n, 4))
    on = np.ones(n, dtype=bool) if t_release is None else t < t_release
    req[on, wheel] = p_target_bar * BAR * ep.torque_per_pa[wheel]
    tt, p, _ = ehb_simulate(req, dt, ep)
    return tt, p[:, wheel]


def time_to_pressure(t: np.ndarray, p: np.ndarray, level: float) -> float:
    """First time [s] ``p`` reaches ``level`` (linear interpolation); inf if never."""
    idx = np.nonzero(p >= level)[0]
    if idx.size == 0:
        return math.inf
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - p[k - 1]) * (t[k] - t[k - 1]) / (p[k] - p[k - 1]))


def ehb_jacobian(x: np.ndarray, T_req: np.ndarray, params: EhbParams | None = None,
                 rel: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of :func:`ehb_deriv` at ``x`` (for step-size checks)."""
    ep = load_ehb() if params is None else params
    pk = pack(ep)
    J = np.empty((NX, NX))
    f1 = np.empty(NX)
    f2 = np.empty(NX)
    req = np.asarray(T_req, dtype=np.float64)
    for j in range(NX):
        h = rel * max(abs(x[j]), 1e-6 if j < 4 else 1e5)
        xp = np.array(x, dtype=np.float64)
        xm = np.array(x, dtype=np.float64)
        xp[j] += h
        xm[j] -= h
        ehb_deriv(xp, req, pk, f1)
        ehb_deriv(xm, req, pk, f2)
        J[:, j] = (f1 - f2) / (2 * h)
    return J
