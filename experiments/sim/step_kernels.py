"""The closed loop's step kernels and its log: what both drivers call each step.

The layouts they index (the log's extra columns ``EXTRA_COLUMNS`` and their ``E_*`` slots,
the loop's parameter and state blocks ``L_*``), the kernels of a step (``loop_inputs``,
``fill_commands``, ``loop_log``, ``plant_and_log``, ``log_call``), the per-call metrics
(``alloc_metrics``, run beside the loop by ``MetricsPipe``) and the arrays a run fills
(``RunLog``). The drivers that call them: experiments/sim/loop.py (Python) and
experiments/sim/compiled_loop.py (compiled); the sequence is in loop.py's docstring.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from allocators.checks import problem_metrics
from experiments.sim.faults import diagnosis_kernel
from experiments.sim.gaps import defined_gap
from plant import engine as eng
from plant import motor as mot
from plant.driver import path_driver_kernel, speed_driver_kernel
from plant.state import C_DSW, C_TDRV, C_TEHB, C_TEMF, C_TEMR, C_TENG, MEASUREMENT_NAMES, MI
from plant.vehicle import plant_step
from vsc import controllers as vc
from vsc.packed import view, view2
from vsc.reference import beta_max_kernel

# --------------------------------------------------------------------------- the loop's blocks

# the controller input vector filled from the plant's measurements
_DIRECT = [(vc.IX[n], MI[n]) for n in vc.INPUTS if n in MI]
_IN_IDX = np.array([a for a, _ in _DIRECT], dtype=np.int64)
_OUT_IDX = np.array([b for _, b in _DIRECT], dtype=np.int64)

EXTRA_COLUMNS = (
    "r_des", "vx_des", "beta_max", "beta_max_ctrl", "r_des_ctrl", "vsc_active", "accelerator",
    "brake", "kpi_window", "Fx_des", "Mz_des",
) + tuple(f"s_des_{w}" for w in vc.W4) + tuple(f"slip_bound_{w}" for w in vc.W4) + (
    "alloc_call_ns", "alloc_compute_ns", "alloc_iter", "alloc_flops", "alloc_gap", "alloc_viol",
    "alloc_err", "alloc_fallback", "alloc_polished", "alloc_raw_gap",
)
_E = {n: i for i, n in enumerate(EXTRA_COLUMNS)}
E_RDES, E_VXDES, E_BMAX, E_BMAXC, E_RDESC, E_ACTIVE, E_ACC, E_BRK, E_WIN, E_FXDES, E_MZDES = (
    _E[n] for n in ("r_des", "vx_des", "beta_max", "beta_max_ctrl", "r_des_ctrl", "vsc_active",
                    "accelerator", "brake", "kpi_window", "Fx_des", "Mz_des"))
E_SDES, E_SB = _E["s_des_fl"], _E["slip_bound_fl"]
E_NS, E_CNS, E_ITER, E_FLOPS, E_GAP, E_VIOL, E_ERR, E_FB, E_POL, E_RAWGAP = (
    _E[n] for n in ("alloc_call_ns", "alloc_compute_ns", "alloc_iter", "alloc_flops", "alloc_gap",
                    "alloc_viol", "alloc_err", "alloc_fallback", "alloc_polished",
                    "alloc_raw_gap"))
_BOOL_COLUMNS = ("vsc_active", "kpi_window", "alloc_fallback", "alloc_polished")

# loop parameter blocks (vsc/packed.py)
(L_MISC, L_SWT, L_SWR, L_PED, L_SPT, L_SPV, L_SD, L_PDP, L_PATH, L_NIDX, L_NBIAS, L_NSTD,
 L_NZ, L_INIDX, L_OUTIDX, L_MF, L_MR, L_ENG, L_KYAW, L_KUS, L_KDS, L_FLT) = range(22)
# L_MISC
(LM_DT, LM_STEER, LM_RAD1, LM_HASPED, LM_SDBEFORE, LM_SDAFTER, LM_PATH, LM_HASMF, LM_HASENG,
 LM_MUMEAN, LM_MUTRUE) = range(11)
# loop state blocks
L_FS, L_SDX, L_PDX, L_FIFO, L_KYAWX, L_KUSX, L_KDSX = range(7)
# L_FS: [v_hold, latched, cruise_acc, have_cruise, window_open, acc, brk, dsw, target]
FS_VHOLD, FS_LATCH, FS_CRUISE, FS_HAVECR, FS_WIN, FS_ACC, FS_BRK, FS_DSW, FS_TGT = range(9)
M_X, M_Y, M_PSI, M_VX, M_VY = (MI[n] for n in ("x", "y", "psi", "vx", "vy"))
M_WEMF, M_WEMR, M_GEAR = MI["omega_em_f"], MI["omega_em_r"], MI["gear"]


@njit(cache=True)
def loop_inputs(k: int, LP: np.ndarray, LO: np.ndarray, LX: np.ndarray, LXO: np.ndarray,
                y: np.ndarray, inp: np.ndarray) -> None:
    """The driver (open-loop steering or the Eq 11-13 path driver; pedal tables or the Eq 10
    speed driver), the KPI window, and the controller's input vector from the previous
    step's measurement ``y`` (one-step delay, as a sampled controller)."""
    misc = view(LP, LO, L_MISC)
    dt = misc[LM_DT]
    t = k * dt
    fs = view(LX, LXO, L_FS)
    if misc[LM_PATH] != 0.0:
        dsw = path_driver_kernel(view(LP, LO, L_PDP), view(LX, LXO, L_PDX),
                                 view2(LP, LO, L_PATH), view(LX, LXO, L_FIFO), y[M_X], y[M_Y],
                                 y[M_PSI], y[M_VX], y[M_VY], dt)
    else:
        dsw = np.interp(t, view(LP, LO, L_SWT), view(LP, LO, L_SWR)) * misc[LM_STEER]
    ped = view2(LP, LO, L_PED)
    ped_t = ped[0]
    hold_code = 0  # maneuvers.Maneuver.speed_hold: 0 pedals, 1 initial, 2 reached
    if misc[LM_HASPED] == 0.0:
        hold_code = 1
    elif t < ped_t[0] and misc[LM_SDBEFORE] != 0.0:
        hold_code = 1
    elif t > ped_t[ped_t.shape[0] - 1] and misc[LM_SDAFTER] != 0.0:
        hold_code = 2
    if hold_code != 0:
        if hold_code == 2 and fs[FS_LATCH] == 0.0:
            fs[FS_VHOLD] = y[M_VX]  # the speed reached when the pedal table ends
            fs[FS_LATCH] = 1.0
        target = (np.interp(t, view(LP, LO, L_SPT), view(LP, LO, L_SPV)) if hold_code == 1
                  else fs[FS_VHOLD])
        acc, brk = speed_driver_kernel(view(LP, LO, L_SD), view(LX, LXO, L_SDX), target,
                                       y[M_VX], dt)
    else:
        acc = np.interp(t, ped_t, ped[1])
        brk = np.interp(t, ped_t, ped[2])
        target = math.nan
    if fs[FS_WIN] == 0.0:
        if fs[FS_HAVECR] == 0.0 and t >= 0.5:
            fs[FS_CRUISE] = acc
            fs[FS_HAVECR] = 1.0
        if (abs(dsw) > misc[LM_RAD1] or brk > 0.01
                or (fs[FS_HAVECR] != 0.0 and acc < fs[FS_CRUISE] - 0.05)):
            fs[FS_WIN] = 1.0
    fs[FS_ACC] = acc
    fs[FS_BRK] = brk
    fs[FS_DSW] = dsw
    fs[FS_TGT] = target
    ii = view(LP, LO, L_INIDX)
    oi = view(LP, LO, L_OUTIDX)
    for j in range(ii.shape[0]):
        inp[int(ii[j])] = y[int(oi[j])]
    inp[vc.I_DSW] = dsw
    inp[vc.I_ACC] = acc
    inp[vc.I_BRK] = brk
    inp[vc.I_VTGT] = target
    nidx = view(LP, LO, L_NIDX)
    nz = nidx.shape[0]
    if nz:  # sensor noise, drawn up front: all read, then all written (numpy's inp[idx] +=)
        z = view2(LP, LO, L_NZ)[k]
        bias = view(LP, LO, L_NBIAS)
        std = view(LP, LO, L_NSTD)
        tmp = np.empty(nz)
        for j in range(nz):
            tmp[j] = inp[int(nidx[j])] + (bias[j] + std[j] * z[j])
        for j in range(nz):
            inp[int(nidx[j])] = tmp[j]
    if misc[LM_HASMF] != 0.0:
        inp[vc.I_TMINF], inp[vc.I_TMAXF] = mot.motor_torque_limits(y[M_WEMF],
                                                                   view(LP, LO, L_MF))
        inp[vc.I_TMINR], inp[vc.I_TMAXR] = mot.motor_torque_limits(y[M_WEMR],
                                                                   view(LP, LO, L_MR))
    if misc[LM_HASENG] != 0.0:
        # the engine speed and gear the plant reports (the engine and transmission ECUs'
        # own signals): the pedal's full-load torque, the TCS's ratio to the wheels
        pe = view(LP, LO, L_ENG)
        inp[vc.I_TENGMAX] = eng.engine_torque_limits(y[M_WEMF], pe)[1]
        inp[vc.I_ERAT] = eng.drive_torque_ratio(y[M_GEAR], pe)
    diagnosis_kernel(t, view(LP, LO, L_FLT), y, inp, vc.I_FAULT)  # actuator fault flags


@njit(cache=True)
def fill_commands(LX: np.ndarray, LXO: np.ndarray, out: np.ndarray, cmd: np.ndarray) -> None:
    """The plant's command vector from the controller's output (zero-order hold)."""
    cmd[C_DSW] = view(LX, LXO, L_FS)[FS_DSW]
    cmd[C_TEMF] = out[vc.OUT_TEMF]
    cmd[C_TEMR] = out[vc.OUT_TEMR]
    for i in range(4):
        cmd[C_TEHB + i] = out[vc.OUT_TEHB + i]
    cmd[C_TENG] = out[vc.OUT_TENG]  # not on the Table 3 bus: passed directly (conventional)
    for i in range(4):  # the hub car's wheel motors (plant "T_drive_*"; zeros otherwise)
        cmd[C_TDRV + i] = out[vc.OUT_THUB + i]


@njit(cache=True)
def loop_log(k: int, LP: np.ndarray, LO: np.ndarray, LX: np.ndarray, LXO: np.ndarray,
             inp: np.ndarray, out: np.ndarray, y: np.ndarray, ts: np.ndarray,
             ex: np.ndarray) -> None:
    """Step k's row of the time series, with the KPIs' nominal reference (Eq 4/5 with k_us
    fixed, and the driver's desired speed) from the inputs the controller saw."""
    misc = view(LP, LO, L_MISC)
    if k == 0:
        view(LX, LXO, L_KYAWX)[:] = 0.0
        view(LX, LXO, L_KUSX)[0] = view(LP, LO, L_KUS)[0]
        view(LX, LXO, L_KDSX)[0] = inp[vc.I_VX]
    r_nom, _rd, vx_nom, _bm = vc.reference_kernel(
        view(LP, LO, L_KYAW), view(LX, LXO, L_KYAWX), view(LP, LO, L_KUS),
        view(LX, LXO, L_KUSX), view(LP, LO, L_KDS), view(LX, LXO, L_KDSX), False, inp,
        misc[LM_DT])
    for j in range(y.shape[0]):
        ts[k, j] = y[j]
    fs = view(LX, LXO, L_FS)
    row = ex[k]
    row[E_RDES] = r_nom
    row[E_VXDES] = vx_nom
    row[E_RDESC] = out[vc.OUT_RDES]
    # the Eq 7 limit of the KPIs is the true road's: with an estimated mu the controller's
    # own limit (logged as beta_max_ctrl) can differ
    row[E_BMAX] = (out[vc.OUT_BMAX] if misc[LM_MUTRUE] != 0.0
                   else beta_max_kernel(misc[LM_MUMEAN], inp[vc.I_VX]))
    row[E_BMAXC] = out[vc.OUT_BMAX]
    row[E_ACTIVE] = out[vc.OUT_ACTIVE]
    row[E_ACC] = fs[FS_ACC]
    row[E_BRK] = fs[FS_BRK]
    row[E_WIN] = fs[FS_WIN]
    row[E_FXDES] = out[vc.OUT_FXDES]
    row[E_MZDES] = out[vc.OUT_MZDES]
    for i in range(4):
        row[E_SDES + i] = out[vc.OUT_SDES + i]
        row[E_SB + i] = out[vc.OUT_SB + i]
    row[E_FB] = out[vc.OUT_FALLBACK]


@njit(cache=True)
def plant_and_log(k: int, dt: float, LP: np.ndarray, LO: np.ndarray, LX: np.ndarray,
                  LXO: np.ndarray, inp: np.ndarray, out: np.ndarray, cmd: np.ndarray,
                  PP: np.ndarray, PS: np.ndarray, y: np.ndarray, ts: np.ndarray,
                  ex: np.ndarray) -> bool:
    """The Python driver's steps after the controller in one call when nothing stands between
    them (no bus, no pacing): fill_commands, the plant step (into ``y``), loop_log. False,
    and nothing logged, when the plant's state is not finite."""
    fill_commands(LX, LXO, out, cmd)
    plant_step(k * dt, PP, PS, cmd, y)
    for i in range(y.shape[0]):
        if not np.isfinite(y[i]):
            return False
    loop_log(k, LP, LO, LX, LXO, inp, out, y, ts, ex)
    return True


@njit(cache=True)
def log_call(k: int, data: np.ndarray, u: np.ndarray, st: int, call_ns: float, compute_ns: float,
             iterations: float, flops: float, raw_viol: float, status: np.ndarray,
             data_log: np.ndarray, u_log: np.ndarray, ex: np.ndarray,
             raw_log: np.ndarray, polished: bool, raw_gap: float) -> None:
    """One allocation call's row of the log (Python driver), in one call. ``polished``: the
    answer is the certificate's KKT point, not the solver's own (allocators/verify.py), whose
    gap ``raw_gap`` the log keeps beside the certified one."""
    status[k] = st
    if polished:
        ex[k, E_POL] = 1.0
        ex[k, E_RAWGAP] = raw_gap
    data_log[k, :] = data
    u_log[k, :] = u
    ex[k, E_NS] = call_ns
    ex[k, E_CNS] = compute_ns
    ex[k, E_ITER] = iterations
    ex[k, E_FLOPS] = flops
    raw_log[k] = raw_viol


@njit(cache=True, nogil=True)
def alloc_metrics(data_log: np.ndarray, u_log: np.ndarray, status: np.ndarray,
                  raw_viol: np.ndarray, k0: int, k1: int, exact_gap: bool,
                  ex: np.ndarray) -> None:
    """``allocators.checks.problem_metrics`` of the logged calls k0..k1-1: the bound violation
    (at least the one the guard saw before it clipped), |Bu - v| and the gap to ``exact``
    (NaN where no scale defines it, experiments/sim/gaps.py). They do not feed back, so the
    compiled driver runs them on a second thread beside the loop."""
    for k in range(k0, k1):
        if status[k] < 0:
            continue
        viol, err, gap = problem_metrics(data_log[k], u_log[k], exact_gap)
        ex[k, E_VIOL] = max(viol, raw_viol[k])
        ex[k, E_ERR] = err
        ex[k, E_GAP] = defined_gap(data_log[k], gap)
        # the allocator's own answer's gap: the logged one, unless the certificate polished it
        if not ex[k, E_POL] > 0.5 or not np.isfinite(ex[k, E_GAP]):
            ex[k, E_RAWGAP] = ex[k, E_GAP]


class MetricsPipe:
    """Runs :func:`alloc_metrics` of each finished chunk of steps on a second thread (the
    kernel releases the GIL), beside the loop's next chunk; :meth:`close` waits for the last."""

    CHUNK = 500  # steps

    def __init__(self, log: RunLog, exact_gap: bool) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.log = log
        self.exact_gap = exact_gap
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._pending: Any = None
        self._k0 = 0

    def upto(self, k1: int) -> None:
        """Steps before k1 are logged: hand them over (one chunk at a time)."""
        if k1 - self._k0 < self.CHUNK:
            return
        self._wait()
        lg = self.log
        self._pending = self._pool.submit(alloc_metrics, lg.data_log, lg.u_log, lg.status,
                                          lg.raw_viol, self._k0, k1, self.exact_gap, lg.ex)
        self._k0 = k1

    def _wait(self) -> None:
        if self._pending is not None:
            self._pending.result()
            self._pending = None

    def close(self, k1: int) -> None:
        self._wait()
        if k1 > self._k0:
            lg = self.log
            alloc_metrics(lg.data_log, lg.u_log, lg.status, lg.raw_viol, self._k0, k1,
                          self.exact_gap, lg.ex)
            self._k0 = k1
        self._pool.shutdown()



class RunLog:
    """The arrays a run fills, and their conversion to the time series of RunResult."""

    def __init__(self, n: int, ndata: int) -> None:
        self.ts = np.empty((n, len(MEASUREMENT_NAMES)))
        self.ex = np.full((n, len(EXTRA_COLUMNS)), np.nan)
        self.status = np.full(n, -1, dtype=np.int64)
        self.ctrl_ns = np.zeros(n, dtype=np.int64)
        self.data_log = np.zeros((n, ndata))
        self.u_log = np.zeros((n, 4))
        self.raw_viol = np.zeros(n)

    def series(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {name: self.ts[:, i]
                                      for i, name in enumerate(MEASUREMENT_NAMES)}
        for name, i in _E.items():
            col = self.ex[:, i]
            out[name] = np.nan_to_num(col, nan=0.0) > 0.5 if name in _BOOL_COLUMNS else col
        names = np.array(("",) + vc.STATUS_NAMES, dtype=object)
        out["alloc_status"] = names[self.status + 1].astype(str)
        out["ctrl_ns"] = self.ctrl_ns
        return out
