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

OSQP (``--solver osqp``, through its C API: allocators/osqp_capi.py) runs here too: the
common call (a certified answer inside the bounds) is ``osqp_call`` and its reading in
compiled code; the set-up, the first step's warm-up and every other answer (the cold retry,
the certificate's polish or refusal) stop the compiled loop at that step, which Python
finishes with the Python driver's own calls (``loop.call_allocator``, ``loop.post_call``,
``loop.plant_and_log``; ``Osqp.allocate_after_call`` reads the call already made), and the
loop resumes at the next. The same OSQP calls in the same order: the same logs.

Speed: the steps run in chunks of :data:`CHUNK` with the GIL released; the per-call metrics
(``step_kernels.alloc_metrics``: bound violation, |Bu - v| and the gap to ``exact``, about half a
plant step each) of one chunk run on a second thread while the loop runs the next.
"""

from __future__ import annotations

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
from allocators.osqp_capi import R_ITER, R_TIME, certified_fast, osqp_call
from allocators.verify import DEFAULT_TOL, GAP_TOL
from experiments.sim.alloc_guard import finite_and_violation, stats_from_log
from experiments.sim.gaps import gap_applies
from experiments.sim.loop import (
    RunResult,
    SimulationError,
    _fail_nonfinite,
    _mu_error,
    call_allocator,
    post_call,
    run_meta,
    setup,
)
from experiments.sim.spec import RunSpec
from experiments.sim.step_kernels import (
    E_CNS,
    E_FLOPS,
    E_ITER,
    MetricsPipe,
    RunLog,
    loop_inputs,
    plant_and_log,
)
from plant.state import N_CMD
from vsc import controllers as vc

__all__ = ["CHUNK", "simulate_compiled"]

CHUNK = MetricsPipe.CHUNK  # steps per compiled call: their metrics run beside the next
ERR_NONE, ERR_NONFINITE, ERR_MU, ERR_RESET, ERR_CALL, ERR_CALLED = 0, 1, 2, 3, 4, 5
#: ``run_steps``' allocator code of OSQP through its C API (the in-house kernels' are >= 0)
OSQP_CODE = -2


@njit(cache=True)
def _refused(data: np.ndarray) -> bool:
    """Whether ``AllocationProblem.from_packed`` refuses the problem (the same compiled check:
    non-finite fields, lb > ub, weights, H or f overflowing once formed). A weight that is not
    diagonal needs numpy's eigenvalues there (NEEDS_EIG); the controllers' weights are
    diagonal, so it never arises here and passes."""
    code = check_packed(data)[0]
    return code != OK and code != NEEDS_EIG


@njit(cache=True, nogil=True)
def run_steps(k0: int, k1: int, resume: bool, dt: float, kind: int, P: np.ndarray,
              PO: np.ndarray, X: np.ndarray, XO: np.ndarray, data: np.ndarray,
              ctx: np.ndarray, out: np.ndarray, LP: np.ndarray, LO: np.ndarray,
              LX: np.ndarray, LXO: np.ndarray, y: np.ndarray, inp: np.ndarray,
              cmd: np.ndarray, PP: np.ndarray, PS: np.ndarray, acode: int, afs: np.ndarray,
              ais: np.ndarray, aopt: np.ndarray, smap: np.ndarray, ures: np.ndarray,
              ts: np.ndarray, ex: np.ndarray, status: np.ndarray, ctrl_ticks: np.ndarray,
              data_log: np.ndarray, u_log: np.ndarray, raw_log: np.ndarray,
              obuf: np.ndarray, owork: np.ndarray, oaddrs: np.ndarray, ofig: np.ndarray,
              oout: np.ndarray) -> tuple[int, int]:
    """Steps k0..k1-1; returns (code, step). The sequence of the Python driver.

    ``resume``: step k0's inputs and reset are done (it stopped at ERR_RESET). OSQP
    (``acode == OSQP_CODE``; ``obuf, owork, oaddrs, ofig`` from ``Osqp.compiled_state``):
    a certified answer inside the bounds is taken here; a step that needs Python stops with
    ERR_RESET (the first step: the controller's reset with the warm-up call), ERR_CALL (no
    set-up for this problem's shape: before the call) or ERR_CALLED (after it, into
    ``oout``: anything but the common case), the step's start time in ``ctrl_ticks[k]``."""
    u0 = np.zeros(4)
    for k in range(k0, k1):
        if not (resume and k == k0):
            loop_inputs(k, LP, LO, LX, LXO, y, inp)
            if k == 0:  # ctrl.reset(inp): the blocks, then the allocator
                if acode == OSQP_CODE:
                    return ERR_RESET, k  # Python's (its warm-up call goes through the guard)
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
            elif acode == OSQP_CODE:
                ctrl_ticks[k] = c0
                if ofig[0] != data[0] or ofig[1] != data[1]:
                    return ERR_CALL, k
                osqp_call(data, obuf, owork, oaddrs, oout, GAP_TOL)
                for i in range(ures.shape[0]):
                    ures[i] = oout[i]
                fin, viol = finite_and_violation(ures, data)
                if not (fin and viol <= ofig[4] and certified_fast(owork, DEFAULT_TOL)):
                    return ERR_CALLED, k
                st, it = vc.ST_OPTIMAL, int(owork[R_ITER])
                fl = ofig[2] + it * ofig[3] if it > 0 else ofig[2]
                t = owork[R_TIME]  # OSQP's own solve time [s], as Osqp._read reads it
                cns = int(t * 1e9) if 0.0 <= t < 1e6 else -1
                raw_log[k] = viol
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
        if not plant_and_log(k, dt, LP, LO, LX, LXO, inp, out, cmd, PP, PS, y, ts, ex):
            return ERR_NONFINITE, k
    return ERR_NONE, k1


def _allocator_arrays(ctrl: Any) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(code, fs, is_, opts) of the controller's in-house allocator (code -1: none;
    :data:`OSQP_CODE` for OSQP, whose arrays are :func:`_osqp_arrays`)."""
    alloc = getattr(ctrl, "allocator", None)
    if alloc is None:
        return -1, np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1)
    if alloc.name == "osqp":
        return OSQP_CODE, np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1)
    fs, is_, opts = alloc.kernel_state(int(ctrl.data[0]), int(ctrl.data[1]))
    return int(KERNEL_CODES[alloc.name]), fs, is_, opts


def _osqp_arrays(guard: Any) -> tuple[np.ndarray, ...]:
    """(obuf, owork, oaddrs, ofig) for ``run_steps`` from the guarded OSQP's present set-up
    (ofig = [m, n, base flops, flops per iteration, the guard's bound tolerance]); NaN
    shapes, so that the next call goes to Python, before a set-up. Dummies for the others."""
    cs = guard.inner.compiled_state() if guard is not None else None  # only OSQP's is guarded
    if cs is None:
        return (np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.int64),
                np.array([np.nan, np.nan, 0.0, 0.0, 0.0]))
    buf, work, addrs, figs = cs
    return buf, work, addrs, np.append(figs, guard.bound_tol)


def _count_compiled_calls(guard: Any, series: dict[str, np.ndarray], python_steps: list[int],
                          deadline_s: float) -> int:
    """Add to the guard the calls it did not see, those made in compiled code: the certified
    answers taken there (deadline misses by their compute time) and the problems refused
    there (failures, as ``AllocatorGuard.refused`` counts them in the Python driver).
    Returns the number of answers taken there."""
    st = series["alloc_status"]
    seen = np.zeros(st.shape[0], dtype=bool)
    seen[python_steps] = True
    compiled = (st != "") & ~seen
    guard.calls += int(np.count_nonzero(compiled))
    cns = np.asarray(series["alloc_compute_ns"], dtype=np.float64)[compiled]
    guard.deadline_misses += int(np.count_nonzero(cns > deadline_s * 1e9))
    refused = np.flatnonzero(compiled & (st == "failed"))
    for k in refused:
        guard.step = int(k)
        guard.failed += 1
        guard._reason("invalid problem (refused in compiled code: the reason is not recorded)")
    return int(np.count_nonzero(compiled)) - refused.size


def simulate_compiled(spec: RunSpec) -> RunResult:
    """``experiments.sim.loop.simulate`` with the compiled driver (see the module docstring)."""
    t0 = time.perf_counter()
    osqp = spec.controller == "proposed" and spec.solver == "osqp"
    # in-house kernels: finite and in bounds by construction; OSQP's calls from Python
    # (set-up, the uncommon answers) go through the guard as in the Python driver
    su = setup(spec, guarded=osqp)
    setup_s = time.perf_counter() - t0
    ctrl, veh, y, guard = su.ctrl, su.veh, su.y, su.guard
    n = su.n
    acode, afs, ais, aopt = _allocator_arrays(ctrl)
    smap = np.array([vc.STATUS_CODE[str(s)] for s in STATUS_OF_CODE], dtype=np.int64)
    PP, PS = veh.kernel_arrays()
    log = RunLog(n, ctrl.data.shape[0])
    inp = np.zeros(vc.N_IN)
    cmd = np.zeros(N_CMD)
    ures = np.zeros(4)
    oout = np.zeros(8)
    exact_gap = bool(spec.exact_gap and gap_applies(spec.solver))
    dt = float(spec.dt)
    head = (dt, ctrl.kind, ctrl.P, ctrl.PO, ctrl.X, ctrl.XO, ctrl.data, ctrl.ctx, ctrl.out,
            su.LP, su.LO, su.LX, su.LXO, y, inp, cmd, PP, PS, acode, afs, ais, aopt, smap, ures,
            log.ts, log.ex, log.status, log.ctrl_ns, log.data_log, log.u_log, log.raw_viol)
    args = head + _osqp_arrays(guard) + (oout,)
    err, k_end = ERR_NONE, 0
    python_steps: list[int] = []  # the steps whose call was made from Python
    flops_exact = True  # as the Python driver: False once a call's flops were estimated
    metrics = MetricsPipe(log, exact_gap)
    try:
        k0, resume = 0, False
        while k0 < n:
            k1 = min((k0 // CHUNK + 1) * CHUNK, n)
            err, k_end = run_steps(k0, k1, resume, *args)
            resume = False
            if err == ERR_RESET:  # the first step's controller reset, as the Python driver's
                ctrl.reset(inp)
                k0, resume = k_end, True
                continue
            if err in (ERR_CALL, ERR_CALLED):  # this step's call, and its rest, from Python
                guard.step = k_end
                res = call_allocator(ctrl, guard, oout.copy() if err == ERR_CALLED else None)
                post_call(k_end, ctrl, guard, inp, res, log, ticks, int(log.ctrl_ns[k_end]),
                          np.nan)
                python_steps.append(k_end)
                flops_exact = flops_exact and res.flops_exact
                if not plant_and_log(k_end, dt, su.LP, su.LO, su.LX, su.LXO, inp, ctrl.out,
                                     cmd, PP, PS, y, log.ts, log.ex):
                    err = ERR_NONFINITE
                    break
                args = head + _osqp_arrays(guard) + (oout,)  # a new set-up has new arrays
                err, k0 = ERR_NONE, k_end + 1
                metrics.upto(k0)
                continue
            if err != ERR_NONE:
                break
            metrics.upto(k_end)
            k0 = k_end
    finally:
        metrics.close(k_end if err != ERR_NONE else n)
    if err == ERR_NONFINITE:
        raise _fail_nonfinite(spec, y, k_end)
    if err == ERR_MU:
        raise _mu_error(inp)
    log.ctrl_ns[:] = np.round(log.ctrl_ns * ns_per_tick()).astype(np.int64)
    series = log.series()
    meta = run_meta(su, "compiled")
    meta["setup_s"] = setup_s
    alloc = getattr(ctrl, "allocator", None)
    if alloc is not None:
        meta["allocator"] = alloc.name
        meta["allocator_exact"] = bool(alloc.exact)
        if guard is None:  # in-house kernels count their flops as they run
            meta["alloc_guard"], meta["alloc_warning"] = stats_from_log(
                alloc.name, series["alloc_status"], series["alloc_compute_ns"],
                spec.alloc_deadline_s)
        else:  # OSQP's answers taken in compiled code have modelled flops
            if _count_compiled_calls(guard, series, python_steps, spec.alloc_deadline_s):
                flops_exact = False
            meta["alloc_guard"], meta["alloc_warning"] = guard.stats(), guard.warning()
    meta["flops_exact"] = flops_exact
    if err != ERR_NONE:  # pragma: no cover - raised above
        raise SimulationError(f"{spec.label()}: error {err} at step {k_end}")
    return RunResult(spec, series, meta, time.perf_counter() - t0)
