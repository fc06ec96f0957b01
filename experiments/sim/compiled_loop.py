"""The compiled driver of the closed loop: the Python driver's kernel calls in one compiled loop.

:func:`simulate_compiled` builds a run exactly as the Python driver does
(``experiments.sim.loop.setup``) and then runs the steps in numba: ``loop_inputs``,
``control_pre``, the in-house allocator's compiled step (``allocators.kernels.solve_kernel``,
the same warm-start and reset rule its Python ``allocate`` applies), ``control_post``,
``fill_commands``, the plant step and ``loop_log``: the sequence of
:func:`experiments.sim.loop._simulate_python`, nothing restated. The logs are the same bit for
bit (tests/test_drivers.py), except the timing columns: ``alloc_call_ns`` (the Python call) is
NaN here, ``alloc_compute_ns`` is the kernel's own time as the kernel measures it in both drivers
(allocators/kernel_abi.py), and ``ctrl_ns`` the controller's compiled time per step, read
from the CPU cycle counter (``allocators.kernels.ticks``) and converted by its measured rate
(``ns_per_tick``).

Speed: the steps run in chunks of :data:`CHUNK` with the GIL released; the per-call metrics
(``loop.alloc_metrics``: bound violation, |Bu - v| and the gap to ``exact``, about half a
plant step each) of one chunk run on a second thread while the loop runs the next.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numba import njit

from allocators.kernel_abi import clip_ud
from allocators.kernels import (
    I_NS,
    KERNEL_CODES,
    STATUS_OF_CODE,
    ns_per_tick,
    reset_kernel,
    solve_kernel,
    ticks,
)
from allocators.layout import NEEDS_EIG, OK, check_packed
from experiments.sim.alloc_guard import stats_from_log
from experiments.sim.gaps import gap_applies
from experiments.sim.loop import (
    E_CNS,
    E_FLOPS,
    E_ITER,
    MetricsPipe,
    RunLog,
    RunResult,
    SimulationError,
    _fail_nonfinite,
    _mu_error,
    fill_commands,
    loop_inputs,
    loop_log,
    run_meta,
    setup,
)
from experiments.sim.spec import RunSpec
from plant.state import N_CMD
from plant.vehicle import plant_step
from vsc import controllers as vc

__all__ = ["CHUNK", "simulate_compiled"]

CHUNK = MetricsPipe.CHUNK  # steps per compiled call: their metrics run beside the next
ERR_NONE, ERR_NONFINITE, ERR_MU = 0, 1, 2


@njit(cache=True)
def _refused(data: np.ndarray) -> bool:
    """Whether ``AllocationProblem.from_packed`` refuses the problem (the same compiled check:
    non-finite fields, lb > ub, weights, H or f overflowing once formed). A weight that is not
    diagonal needs numpy's eigenvalues there (NEEDS_EIG); the controllers' weights are
    diagonal, so it never arises here and passes."""
    code = check_packed(data)[0]
    return code != OK and code != NEEDS_EIG


@njit(cache=True, nogil=True)
def run_steps(k0: int, k1: int, dt: float, kind: int, P: np.ndarray, PO: np.ndarray,
              X: np.ndarray, XO: np.ndarray, data: np.ndarray, ctx: np.ndarray,
              out: np.ndarray, LP: np.ndarray, LO: np.ndarray, LX: np.ndarray,
              LXO: np.ndarray, y: np.ndarray, inp: np.ndarray, cmd: np.ndarray,
              PP: np.ndarray, PS: np.ndarray, acode: int, afs: np.ndarray, ais: np.ndarray,
              aopt: np.ndarray, smap: np.ndarray, ures: np.ndarray, ts: np.ndarray,
              ex: np.ndarray, status: np.ndarray, ctrl_ticks: np.ndarray,
              data_log: np.ndarray, u_log: np.ndarray) -> tuple[int, int]:
    """Steps k0..k1-1; returns (error code, step). The sequence of the Python driver."""
    u0 = np.zeros(4)
    for k in range(k0, k1):
        loop_inputs(k, LP, LO, LX, LXO, y, inp)
        if k == 0:  # ctrl.reset(inp): the blocks, then the allocator
            vc.control_reset(kind, P, PO, X, XO, inp)
            if acode >= 0:
                reset_kernel(acode, afs, ais)
        c0 = ticks()
        call = vc.control_pre(kind, P, PO, X, XO, inp, data, ctx, out)
        if call < 0:
            return ERR_MU, k
        if call == 1:
            if _refused(data):  # as AllocationProblem refuses it in the Python driver
                clip_ud(data, ures)
                st, it, fl, cns = vc.ST_FAILED, 0, 0, -1
            else:
                sc, it, fl = solve_kernel(acode, data, ctx, afs, ais, aopt, ures)
                st, cns = smap[sc], ais[I_NS]
            vc.control_post(kind, P, PO, X, XO, inp, True, ures, st, out)
            ctrl_ticks[k] = ticks() - c0
            status[k] = st
            for j in range(data.shape[0]):
                data_log[k, j] = data[j]
            for i in range(4):
                u_log[k, i] = ures[i]
            ex[k, E_CNS] = cns  # the kernel's own time [ns], as its Python call reports
            ex[k, E_ITER] = it
            ex[k, E_FLOPS] = fl
        else:
            vc.control_post(kind, P, PO, X, XO, inp, False, u0, -1, out)
            ctrl_ticks[k] = ticks() - c0
        fill_commands(LX, LXO, out, cmd)
        plant_step(k * dt, PP, PS, cmd, y)
        for j in range(y.shape[0]):
            if not math.isfinite(y[j]):
                return ERR_NONFINITE, k
        loop_log(k, LP, LO, LX, LXO, inp, out, y, ts, ex)
    return ERR_NONE, k1


def _allocator_arrays(ctrl: Any) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(code, fs, is_, opts) of the controller's in-house allocator (code -1: none)."""
    alloc = getattr(ctrl, "allocator", None)
    if alloc is None:
        return -1, np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1)
    fs, is_, opts = alloc.kernel_state(int(ctrl.data[0]), int(ctrl.data[1]))
    return int(KERNEL_CODES[alloc.name]), fs, is_, opts


def simulate_compiled(spec: RunSpec) -> RunResult:
    """``experiments.sim.loop.simulate`` with the compiled driver (see the module docstring)."""
    t0 = time.perf_counter()
    su = setup(spec, guarded=False)  # in-house kernels: finite and in bounds by construction
    setup_s = time.perf_counter() - t0
    ctrl, veh, y = su.ctrl, su.veh, su.y
    n = su.n
    acode, afs, ais, aopt = _allocator_arrays(ctrl)
    smap = np.array([vc.STATUS_CODE[str(s)] for s in STATUS_OF_CODE], dtype=np.int64)
    PP, PS = veh.kernel_arrays()
    log = RunLog(n, ctrl.data.shape[0])
    inp = np.zeros(vc.N_IN)
    cmd = np.zeros(N_CMD)
    ures = np.zeros(4)
    exact_gap = bool(spec.exact_gap and gap_applies(spec.solver))
    args = (float(spec.dt), ctrl.kind, ctrl.P, ctrl.PO, ctrl.X, ctrl.XO, ctrl.data, ctrl.ctx,
            ctrl.out, su.LP, su.LO, su.LX, su.LXO, y, inp, cmd, PP, PS, acode, afs, ais, aopt,
            smap, ures, log.ts, log.ex, log.status, log.ctrl_ns, log.data_log, log.u_log)
    err, k_end = ERR_NONE, 0
    metrics = MetricsPipe(log, exact_gap)
    try:
        for k0 in range(0, n, CHUNK):
            err, k_end = run_steps(k0, min(k0 + CHUNK, n), *args)
            if err != ERR_NONE:
                break
            metrics.upto(k_end)
    finally:
        metrics.close(k_end)
    if err == ERR_NONFINITE:
        raise _fail_nonfinite(spec, y, k_end)
    if err == ERR_MU:
        raise _mu_error(inp)
    log.ctrl_ns[:] = np.round(log.ctrl_ns * ns_per_tick()).astype(np.int64)
    series = log.series()
    meta = run_meta(su, "compiled")
    meta["setup_s"] = setup_s
    meta["flops_exact"] = True  # every in-house kernel counts its flops as it runs
    alloc = getattr(ctrl, "allocator", None)
    if alloc is not None:
        meta["allocator"] = alloc.name
        meta["allocator_exact"] = bool(alloc.exact)
        meta["alloc_guard"], meta["alloc_warning"] = stats_from_log(
            alloc.name, series["alloc_status"], series["alloc_compute_ns"],
            spec.alloc_deadline_s)
    if err != ERR_NONE:  # pragma: no cover - raised above
        raise SimulationError(f"{spec.label()}: error {err} at step {k_end}")
    return RunResult(spec, series, meta, time.perf_counter() - t0)
