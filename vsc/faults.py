"""What the proposed VSC does when an actuator reports a fault (issue 17).

The flag. A real ECU learns of a failed actuator from that actuator's own diagnosis: the
inverter's torque-plausibility monitor, the EHB's pressure/valve monitor. It reaches the VSC as
a fault code and, for a stuck or derated actuator, the torque it holds or may reach, after a
detection delay (``[faults] detection_delay_s`` in ``vsc/data/vsc.toml``). The closed loop models
that diagnosis (``experiments/sim/faults.py``) and writes the flags into the controller's inputs
(:data:`FAULT_INPUTS`: per actuator of :data:`ACTUATORS` a kind code, 0 none, 1 stuck, 2 lost,
3 limited, and a value in N m: the held torque, or the limit). The controller never sees the
fault schedule itself.

What changes (the classic use of control allocation: the problem changes, the allocator does
not). With the open differential (Eq 19-21, 112-114) an axle motor's shaft torque ``T`` gives each
wheel of its axle the share ``m = T i eta / 2`` (driving; ``T i / (2 eta)`` regenerating) and each
wheel's brake takes ``Tb`` in [0, t_ehb_max] off it: wheel torque ``m - Tb``. A fault narrows one
of these ranges:

* motor lost: ``m = 0``; stuck at ``v``: ``m = share(v)``; limited to ``c``: ``m`` in
  [share(-c), share(c)] and the envelope.
* brake lost: ``Tb = 0``; stuck at ``v``: ``Tb = v``; limited to ``c``: ``Tb`` in [0, c].

1. Allocation (:func:`fault_bounds_kernel`, after the Eq 92 bound in ``control_pre``): the
   faulty wheel's slip bounds collapse to the slips its reachable torque range gives in steady
   state (wheel balance Eq 29 with ``omega_dot = 0``: ``Fx(s) r_w = T``, the tire of Eq 30 at the
   wheel's slip angle, load and mu, inverted by bisection inside the Eq 92 box): a lost motor's
   wheels can reach at most the freely-rolling slip (Fx = 0: ``s = 0`` for App. B's tire), the
   stuck motor's wheels at most the slip its share gives; a lost brake's wheel no less than the
   freely rolling slip plus what the motor's regenerative share can brake. The open differential
   also couples the two wheels of an axle (the partner of a wheel whose brake is lost cannot get
   more torque than it: ``T_partner <= T_faulty + Tb_max,faulty``), which is not a box: the
   allocator does not see that coupling, the distributor resolves it (below).
2. Distribution (:func:`fault_distribute_kernel`, after Eq 112-114 in ``control_post``): per
   axle, the motor torque is the faulty motor's (lost 0, stuck v, limited clipped) or, with a
   brake fault on the axle, the one that gives the faulty wheel its demand (``m = max(T_partner,
   T_faulty + Tb_lo)`` capped at ``T_faulty + Tb_hi``); then every brake trims its wheel from that
   share, inside its own range: the brakes take over what the motor cannot give. The healthy
   actuators keep the distributor's limits (Section 5.3.5): a recomputed motor torque passes the
   battery window (against the other motors' power as they stand) and the motor rate limit, a
   healthy brake's trim the brake rate limit, each from the step before's command; a lost or
   stuck actuator's torque is its fault's.

3. The hub car (four in-wheel motors, no differential): each wheel's torque is its own motor's
   minus its own brake's, so a fault narrows one wheel's range only (``motor_fl..rr``,
   ``brake_fl..rr``): the slip box of that wheel collapses as in item 1 and
   :func:`hub_fault_distribute_kernel` redoes that wheel's motor and brake.

The stock fuzzy VSCs and ``none`` ignore the flags.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from plant import tire
from vsc.distributor import _EEM, _EF, _ER, _IF, _IR, _PCHG, _PDIS, _RATEB, _RATEM, _TBMAX

#: actuator names; the same order as plant/faults.py ACTUATORS (tests/test_faults.py checks)
ACTUATORS: tuple[str, ...] = (
    "motor_f", "motor_r", "motor_fl", "motor_fr", "motor_rl", "motor_rr",
    "brake_fl", "brake_fr", "brake_rl", "brake_rr",
)
N_ACT = len(ACTUATORS)
A_MOTOR_F, A_MOTOR_R, A_HUB0, A_BRAKE0 = 0, 1, 2, 6
K_NONE, K_STUCK, K_LOST, K_LIMITED = 0, 1, 2, 3
FAULT_INPUTS: tuple[str, ...] = (tuple(f"fault_{a}" for a in ACTUATORS)
                                 + tuple(f"fault_value_{a}" for a in ACTUATORS))


@dataclass(frozen=True)
class FaultParams:
    """``[faults]`` of ``vsc/data/vsc.toml``."""

    detection_delay_s: float  # [s] from the fault to the flag at the VSC


def load_fault_params(path: str | Path | None = None) -> FaultParams:
    """The ``[faults]`` table of ``vsc/data/vsc.toml`` (or of ``path``)."""
    from plant.params import ParameterError, from_table, read_toml

    p = Path(path) if path is not None else Path(__file__).with_name("data") / "vsc.toml"
    doc = read_toml(p)
    if "faults" not in doc:
        raise ParameterError(f"{p} [faults]: missing section")
    return from_table(FaultParams, doc["faults"], f"{p} [faults]",
                      nonnegative=("detection_delay_s",))


@njit(cache=True)
def any_fault(inp: np.ndarray, i_fault: int) -> bool:
    for a in range(N_ACT):
        if inp[i_fault + a] != 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def _share(t_em: float, gi: float, eta: float) -> float:
    """Per-wheel torque of an axle motor's shaft torque (open differential, equal split)."""
    return 0.5 * t_em * gi * eta if t_em >= 0.0 else 0.5 * t_em * gi / eta


@njit(cache=True, inline="always")
def _shaft(m: float, gi: float, eta: float) -> float:
    """The shaft torque whose per-wheel share is ``m`` (inverse of :func:`_share`)."""
    return 2.0 * m / (gi * eta) if m >= 0.0 else 2.0 * m * eta / gi


@njit(cache=True)
def slip_for_torque(t_wheel: float, r_w: float, alpha: float, fz: float, c: np.ndarray,
                    s_lo: float, s_hi: float) -> float:
    """Steady-state slip at which the tire's Fx (Eq 30) balances a wheel torque (Eq 29 with
    omega_dot = 0): ``Fx(s) = t_wheel / r_w``, by bisection on [s_lo, s_hi] (Fx increases in s
    inside the Eq 92 box); the end of the interval when the torque is beyond its forces."""
    target = t_wheel / r_w
    flo, _ = tire.fx_fy(s_lo, alpha, fz, c)
    fhi, _ = tire.fx_fy(s_hi, alpha, fz, c)
    if target <= flo:
        return s_lo
    if target >= fhi:
        return s_hi
    a, b = s_lo, s_hi
    for _k in range(50):  # 2^-50 of the box: far below any slip that matters
        mid = 0.5 * (a + b)
        fm, _ = tire.fx_fy(mid, alpha, fz, c)
        if fm < target:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


@njit(cache=True)
def _actuator_motor_range(inp: np.ndarray, i_fault: int, a: int, tmin: float, tmax: float
                          ) -> tuple[float, float, bool]:
    """(lo, hi) torque motor ``a`` (an index of ACTUATORS) can give inside its envelope
    [tmin, tmax], and whether it is faulty."""
    k = int(inp[i_fault + a])
    v = inp[i_fault + N_ACT + a]
    if k == K_LOST:
        return 0.0, 0.0, True
    if k == K_STUCK:
        return v, v, True
    if k == K_LIMITED:
        return max(tmin, -v), min(tmax, v), True
    return tmin, tmax, False


@njit(cache=True)
def _motor_range(inp: np.ndarray, i_fault: int, ax: int, tmin: float, tmax: float
                 ) -> tuple[float, float, bool]:
    """(lo, hi) shaft torque the axle's motor can give, and whether it is faulty."""
    return _actuator_motor_range(inp, i_fault, A_MOTOR_F if ax == 0 else A_MOTOR_R, tmin, tmax)


@njit(cache=True)
def _hub_motor_range(inp: np.ndarray, i_fault: int, w: int, tmin: float, tmax: float
                     ) -> tuple[float, float, bool]:
    """(lo, hi) torque wheel ``w``'s hub motor (``motor_fl..rr``) can give, and whether it is
    faulty: direct drive, so the motor's torque is the wheel's."""
    return _actuator_motor_range(inp, i_fault, A_HUB0 + w, tmin, tmax)


@njit(cache=True)
def _brake_range(inp: np.ndarray, i_fault: int, w: int, tb_max: float
                 ) -> tuple[float, float, bool]:
    """(lo, hi) disc torque wheel ``w``'s brake can give, and whether it is faulty."""
    k = int(inp[i_fault + A_BRAKE0 + w])
    v = inp[i_fault + N_ACT + A_BRAKE0 + w]
    if k == K_LOST:
        return 0.0, 0.0, True
    if k == K_STUCK:
        return v, v, True
    if k == K_LIMITED:
        return 0.0, min(v, tb_max), True
    return 0.0, tb_max, False


@njit(cache=True)
def fault_bounds_kernel(inp: np.ndarray, i_fault: int, pdist: np.ndarray, lim: np.ndarray,
                        r_w: float, alpha: np.ndarray, fz: np.ndarray, coef: np.ndarray,
                        lb: np.ndarray, ub: np.ndarray, hub: bool = False) -> None:
    """Narrow the slip box [lb, ub] of every wheel whose motor or brake is flagged (module
    docstring, item 1). ``lim`` = [Tmin_f, Tmax_f, Tmin_r, Tmax_r] the motors' envelope (shaft;
    for the hub car, ``hub``, one wheel's motor per axle: no differential, item 3)."""
    tb_max = pdist[_TBMAX]
    if hub:
        for w in range(4):
            ax = 0 if w < 2 else 1
            m_lo, m_hi, mfault = _hub_motor_range(inp, i_fault, w, lim[2 * ax], lim[2 * ax + 1])
            b_lo, b_hi, bfault = _brake_range(inp, i_fault, w, tb_max)
            if not (mfault or bfault):
                continue
            lo0, hi0 = lb[w], ub[w]
            lb[w] = slip_for_torque(m_lo - b_hi, r_w, alpha[w], fz[w], coef[w], lo0, hi0)
            ub[w] = slip_for_torque(m_hi - b_lo, r_w, alpha[w], fz[w], coef[w], lo0, hi0)
        return
    for ax in range(2):
        gi = pdist[_IF] if ax == 0 else pdist[_IR]
        eta = pdist[_EF] if ax == 0 else pdist[_ER]
        t_lo, t_hi, mfault = _motor_range(inp, i_fault, ax, lim[2 * ax], lim[2 * ax + 1])
        m_lo = _share(t_lo, gi, eta)
        m_hi = _share(t_hi, gi, eta)
        for k in range(2):
            w = 2 * ax + k
            b_lo, b_hi, bfault = _brake_range(inp, i_fault, w, tb_max)
            if not (mfault or bfault):
                continue
            lo0, hi0 = lb[w], ub[w]
            s_hi = slip_for_torque(m_hi - b_lo, r_w, alpha[w], fz[w], coef[w], lo0, hi0)
            s_lo = slip_for_torque(m_lo - b_hi, r_w, alpha[w], fz[w], coef[w], lo0, hi0)
            if s_lo > s_hi:  # (cannot happen with lo <= hi; kept as a guard)
                s_lo = s_hi
            lb[w] = s_lo
            ub[w] = s_hi


@njit(cache=True, inline="always")
def _power(t: float, w: float, eem: float) -> float:
    """Battery power of a motor torque at speed ``w`` (as vsc.distributor: drawn / eta_em,
    regenerated x eta_em)."""
    m = t * w
    return m / eem if m > 0.0 else m * eem


@njit(cache=True)
def _battery_cap(t: float, w: float, p_other: float, pdist: np.ndarray) -> float:
    """``t`` scaled so that its power and ``p_other`` stay inside the battery window
    [-p_chg, p_dis] (the distributor's window, applied to one recomputed motor)."""
    pw = _power(t, w, pdist[_EEM])
    if pw > 0.0 and pw + p_other > pdist[_PDIS]:
        return t * min(max((pdist[_PDIS] - p_other) / pw, 0.0), 1.0)
    if pw < 0.0 and pw + p_other < -pdist[_PCHG]:
        return t * min(max((-pdist[_PCHG] - p_other) / pw, 0.0), 1.0)
    return t


@njit(cache=True, inline="always")
def _rate(t: float, prev: float, d: float) -> float:
    return min(max(t, prev - d), prev + d)


@njit(cache=True)
def fault_distribute_kernel(inp: np.ndarray, i_fault: int, pdist: np.ndarray,
                            t_des: np.ndarray, lim: np.ndarray, w_em: np.ndarray, dt: float,
                            prev: np.ndarray, out: np.ndarray, x: np.ndarray) -> None:
    """Redo Eq 112-114 on every axle with a flagged motor or brake (module docstring, item 2):
    ``out`` = [T_em_f, T_em_r, Tb_fl..Tb_rr] from the distributor, rewritten; ``prev`` the
    distributor's previous outputs (before this step), for the rate limits; ``w_em`` the motor
    speeds (battery window); the distributor's state ``x`` follows."""
    tb_max = pdist[_TBMAX]
    dm = pdist[_RATEM] * dt
    db = pdist[_RATEB] * dt
    for ax in range(2):
        gi = pdist[_IF] if ax == 0 else pdist[_IR]
        eta = pdist[_EF] if ax == 0 else pdist[_ER]
        t_lo, t_hi, mfault = _motor_range(inp, i_fault, ax, lim[2 * ax], lim[2 * ax + 1])
        lo0, hi0, bf0 = _brake_range(inp, i_fault, 2 * ax, tb_max)
        lo1, hi1, bf1 = _brake_range(inp, i_fault, 2 * ax + 1, tb_max)
        if not (mfault or bf0 or bf1):
            continue
        if mfault:
            t_em = min(max(out[ax], t_lo), t_hi)
        else:
            d0, d1 = t_des[2 * ax], t_des[2 * ax + 1]
            # the share that gives a faulty-brake wheel its demand, the other trimmed
            m = max(d0 + lo0, d1 + lo1)
            if bf0:
                m = min(m, d0 + hi0)
            if bf1:
                m = min(m, d1 + hi1)
            t_em = min(max(_shaft(m, gi, eta), t_lo), t_hi)
        # the distributor's limits: battery window, rate, then the range again (a lost or
        # stuck motor's range is its one torque)
        t_em = _battery_cap(t_em, w_em[ax], _power(out[1 - ax], w_em[1 - ax], pdist[_EEM]), pdist)
        t_em = min(max(_rate(t_em, prev[ax], dm), t_lo), t_hi)
        out[ax] = t_em
        m = _share(t_em, gi, eta)
        w0, w1 = 2 * ax, 2 * ax + 1
        tb0, tb1 = m - t_des[w0], m - t_des[w1]
        if not bf0:  # a healthy brake keeps its rate limit
            tb0 = _rate(tb0, prev[2 + w0], db)
        if not bf1:
            tb1 = _rate(tb1, prev[2 + w1], db)
        out[2 + w0] = min(max(tb0, lo0), hi0)
        out[2 + w1] = min(max(tb1, lo1), hi1)
    for j in range(6):
        x[j] = out[j]


@njit(cache=True)
def hub_fault_distribute_kernel(inp: np.ndarray, i_fault: int, pdist: np.ndarray,
                                t_des: np.ndarray, lim: np.ndarray, w_m: np.ndarray, dt: float,
                                prev: np.ndarray, out: np.ndarray, x: np.ndarray) -> None:
    """The hub car's distribution redone on every wheel with a flagged motor or brake (module
    docstring, item 3): ``out`` = [T_m0..T_m3, Tb_0..Tb_3] from the hub distributor, rewritten,
    and its state ``x`` (Tb at 2..5, T_m at 6..9) follows. Per wheel, no coupling: the motor's
    torque is the faulty one's (lost 0, stuck v, limited clipped), or with a faulty brake the
    one that gives the wheel its demand beside the brake's torque; the brake trims the rest.
    The healthy actuators keep the hub distributor's limits (battery window against the other
    motors' power, the rate ``rate_ehb`` at the wheel from ``prev``, the distributor's state
    before this step); ``w_m`` the four motor speeds."""
    tb_max = pdist[_TBMAX]
    d_r = pdist[_RATEB] * dt
    for w in range(4):
        ax = 0 if w < 2 else 1
        t_lo, t_hi, mfault = _hub_motor_range(inp, i_fault, w, lim[2 * ax], lim[2 * ax + 1])
        b_lo, b_hi, bfault = _brake_range(inp, i_fault, w, tb_max)
        if not (mfault or bfault):
            continue
        d = t_des[w]
        if mfault:
            t_m = min(max(out[w], t_lo), t_hi)
        else:  # wheel torque t_m - Tb = d with Tb inside the faulty brake's range
            t_m = min(max(out[w], d + b_lo), d + b_hi)
            t_m = min(max(t_m, t_lo), t_hi)
        p_other = 0.0
        for j in range(4):
            if j != w:
                p_other += _power(out[j], w_m[j], pdist[_EEM])
        t_m = _battery_cap(t_m, w_m[w], p_other, pdist)
        t_m = min(max(_rate(t_m, prev[6 + w], d_r), t_lo), t_hi)
        out[w] = t_m
        tb = t_m - d
        if not bfault:
            tb = _rate(tb, prev[2 + w], d_r)
        out[4 + w] = min(max(tb, b_lo), b_hi)
        x[6 + w] = out[w]
        x[2 + w] = out[4 + w]


def wheel_torque_range(kind: str, value: float | None, actuator: str, t_em_min: float,
                       t_em_max: float, gi: float, eta: float, tb_max: float
                       ) -> tuple[float, float]:
    """Python mirror for tests and reports: the wheel torque range a flagged actuator leaves
    to one of its wheels (the other actuator of that wheel healthy)."""
    if actuator.startswith("motor"):
        lo, hi = {"lost": (0.0, 0.0), "stuck": (value, value),
                  "limited": (max(t_em_min, -(value or 0.0)), min(t_em_max, value or 0.0))}[kind]
        return _share(lo, gi, eta) - tb_max, _share(hi, gi, eta)
    lo, hi = {"lost": (0.0, 0.0), "stuck": (value, value), "limited": (0.0, value)}[kind]
    return _share(t_em_min, gi, eta) - hi, _share(t_em_max, gi, eta) - lo


__all__ = ["ACTUATORS", "FAULT_INPUTS", "FaultParams", "any_fault", "fault_bounds_kernel",
           "fault_distribute_kernel", "hub_fault_distribute_kernel", "load_fault_params", "slip_for_torque"]
