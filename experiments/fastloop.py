"""The closed loop of :mod:`experiments.loop` compiled whole, driver to logging, in numba.

``simulate_fast(RunSpec(...)) -> RunResult`` runs the same loop as
:func:`experiments.loop.simulate` (driver, controller input, controller, plant, logging) for
the supported specs (:func:`fast_path_supported`) inside one ``@njit(cache=True)`` function
(called once per chunk of steps, see "Speed"), calling the very kernels the Python objects
call: the reference generator (Eq 4, 5, 7, 63), the SMCs (Eq 64-84), the allocation terms
and slip bound (Eq 85-95), the in-house allocator kernel, the observer (Eq 58-59), the slip
SMC (Eq 111), the distributor (Eq 112-114), ``allocators.checks.problem_metrics`` and the
plant's ``plant_step``. Only the speed driver (Eq 10, ``plant.driver.SpeedDriver``: plain Python
there) is restated, operation for operation. The Python setup (vehicle, controller blocks,
allocator options, variation) is :mod:`experiments.loop`'s own; the packed parameters of
those objects are handed to the compiled loop, and their states are arrays it resets at
the first step as ``ctrl.reset`` does.

Supported: ``controller`` ``proposed`` (allocators ``active_set`` [default], ``fixed_point``,
``fixed_point_seed``, ``pinv_clip``, ``cgi``, ``exact``) and ``none`` (with its brake blending,
ABS and TCS: ``vsc.controllers.driver_kernel``, ``vsc.abs_tcs.abs_kernel``); both powertrains;
open-loop steering tables (every kind but ``path``) with pedal tables and the Eq 10 speed
driver (anti-windup, derivative filter, the ``after`` latch, a ``[speed]`` profile); the KPIs'
nominal reference (``loop.KpiReference``); variations (plant parameters, friction,
speed, steering scale, sensor noise: drawn up front from the same generator, so the same
numbers). Not supported (``fast_path_supported`` is False, use ``simulate``): the stock fuzzy
VSCs, external solvers, the path driver, ``mil``, ``realtime`` and the axle-split allocation
rows (``[allocation] w_split > 0`` in ``vsc.toml``: a 4-row problem).

Equivalence: the logged columns and KPIs equal ``simulate``'s bit for bit
(tests/test_fastloop.py), except the timing columns:

* ``alloc_ns``: **not** the ``simulate`` quantity. ``simulate`` times ``Allocator.allocate``
  (the Python wrapper, problem dispatch and the kernel); here each kernel call is timed by
  the CPU cycle counter (``llvm.readcyclecounter``, i.e. ``rdtsc``) inside the compiled loop,
  converted to ns by the ratio of cycle counter to ``time.perf_counter_ns`` over the whole
  run. It is the compiled kernel's own time (no Python dispatch), far below ``simulate``'s
  and not comparable with it, nor with solvers timed by ``simulate``: a harness comparing
  solve times must use ``simulate``.
* ``ctrl_ns``: the controller's compiled time per step, measured the same way.

So the KPIs ``alloc_ns_median/_p99/_max`` differ; every other KPI agrees.
``meta["fast_path"]`` is True on the results of this module.

Speed. The loop runs in chunks of :data:`CHUNK` steps, each one compiled call with the GIL
released; the per-call metrics (``problem_metrics``: bound violation, |Bu - v| and the gap
to ``exact``, which enumerates 81 faces and costs about half a plant step) do not feed back,
so the metrics of one chunk run on a second thread while the loop runs the next (the
second core does the ``exact`` solves; on a machine with one free core they just add up).
The setup (parsed parameter files, the never-stepped vehicle, the controller's packed
parameters and its slip-bound table) is memoised per content hash of the parameter files,
so a repeated run builds nothing twice (:func:`clear_setup_cache` forgets it). The floor is
the plant: about 15-17 us a step, i.e. 0.15-0.17 s of a 10 s maneuver
(``benchmarks/loop_speed.py``).

numba's disk cache is keyed on this file only, while the compiled loop inlines kernels of
``vsc/``, ``allocators/`` and ``plant/``; as ``plant.vehicle`` does, a hash of those sources
is kept next to the cache and the cached loop is dropped when it changes.
"""

from __future__ import annotations

import copy
import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from allocators import layout
from allocators.active_set import active_set_full, workspace_size
from allocators.checks import problem_metrics
from allocators.exact import exact_full
from allocators.fixed_point import projected_full, seed_full
from allocators.pseudo_inverse import cgi_full
from experiments import loop as lp
from experiments.gaps import defined_gap
from experiments.loop import EXTRA_COLUMNS, RunResult, RunSpec, SimulationError, Variation
from experiments.maneuvers import load_maneuver
from plant import engine as eng
from plant import motor as mot
from plant import tire
from plant.driver import load_driver
from plant.numba_cache import invalidate_stale
from plant.params import load_vehicle, pack
from plant.vehicle import (
    C_DSW,
    C_TEHB,
    C_TEMF,
    C_TEMR,
    C_TENG,
    MEASUREMENT_NAMES,
    MI,
    N_CMD,
    N_OUT,
    Vehicle,
    plant_step,
)
from vsc import controllers as vc
from vsc.abs_tcs import N_X_ABS, abs_kernel
from vsc.allocation_step import allocation_terms, bounds_kernel, load_allocation_params
from vsc.controllers import driver_kernel
from vsc.distributor import distributor_kernel
from vsc.observer import observer_kernel
from vsc.reference import (
    beta_max_kernel,
    desired_speed_kernel,
    understeer_kernel,
    yaw_reference_kernel,
)
from vsc.sliding_mode import smc_kernel
from vsc.slip_control import slip_kernel

__all__ = ["FAST_SOLVERS", "clear_setup_cache", "fast_path_supported", "simulate_fast"]


def _invalidate_stale_cache() -> None:
    """Drop this module's cached compiled loop when a module it compiles in has changed
    (numba keys the cache on this file alone; see ``plant.numba_cache``)."""
    root = Path(__file__).resolve().parent.parent
    # every module whose njit code (or constants) the compiled loop takes in
    deps = {
        "vsc": ("abs_tcs", "allocation_step", "controllers", "distributor", "observer", "reference",
                "sliding_mode", "slip_control", "stock"),
        "allocators": ("active_set", "checks", "exact", "fixed_point", "layout", "linalg",
                       "pseudo_inverse"),
        "plant": ("params", "tables", "tire", "wheel", "chassis", "body", "battery", "motor",
                  "driveline", "ehb", "engine", "vehicle"),
        "experiments": ("loop", "fastloop", "gaps"),
    }
    files = [root / sub / f"{n}.py" for sub, names in deps.items() for n in names]
    invalidate_stale(__file__, files, ("fastloop",), "fastloop_deps.sha1")


_invalidate_stale_cache()

#: allocator name -> code of the compiled loop
FAST_SOLVERS = {"active_set": 0, "fixed_point": 1, "fixed_point_seed": 2, "pinv_clip": 3,
                "cgi": 4, "exact": 5}
_STATUS_NAMES = ("optimal", "max_iter", "failed")  # codes 0, 1, 2; -1: no allocation call
ST_OPTIMAL, ST_MAX_ITER, ST_FAILED = 0, 1, 2
ERR_NONE, ERR_NONFINITE, ERR_MU = 0, 1, 2

# controller input indices
I_VX, I_R, I_BETA, I_DELTA, I_DSW = vc.I_VX, vc.I_R, vc.I_BETA, vc.I_DELTA, vc.I_DSW
I_OM, I_S, I_AL, I_V, I_FZ, I_MU, I_THS, I_TB = (vc.I_OM, vc.I_S, vc.I_AL, vc.I_V, vc.I_FZ,
                                                 vc.I_MU, vc.I_THS, vc.I_TB)
I_TMINF, I_TMAXF, I_TMINR, I_TMAXR = vc.I_TMINF, vc.I_TMAXF, vc.I_TMINR, vc.I_TMAXR
I_WEMF, I_WEMR, I_TENGMAX, I_ERAT = vc.I_WEMF, vc.I_WEMR, vc.I_TENGMAX, vc.I_ERAT
I_ACC, I_BRK, I_VTGT = vc.I_ACC, vc.I_BRK, vc.I_VTGT
N_IN = vc.N_IN
# measurement indices
M_VX, M_WEMF, M_WEMR, M_TENG = MI["vx"], MI["omega_em_f"], MI["omega_em_r"], MI["T_eng"]
M_GEAR = MI["gear"]
M_OMFL, M_OMFR = MI["omega_fl"], MI["omega_fr"]
# log columns
_E = {n: i for i, n in enumerate(EXTRA_COLUMNS)}
E_RDES, E_VXDES, E_BMAX, E_ACTIVE = (_E[n] for n in ("r_des", "vx_des", "beta_max", "vsc_active"))
E_BMAXC = _E["beta_max_ctrl"]  # mu_source = "true" only here: the controller's limit is the KPIs'
E_RDESC = _E["r_des_ctrl"]

E_ACC, E_BRK, E_WIN, E_FXDES, E_MZDES = (_E[n] for n in ("accelerator", "brake", "kpi_window",
                                                        "Fx_des", "Mz_des"))
E_SDES, E_SB = _E["s_des_fl"], _E["slip_bound_fl"]
E_NS, E_ITER, E_FLOPS, E_GAP, E_VIOL, E_ERR, E_FB = (
    _E[n] for n in ("alloc_ns", "alloc_iter", "alloc_flops", "alloc_gap", "alloc_viol",
                    "alloc_err", "alloc_fallback"))
N_EX = len(EXTRA_COLUMNS)
_OFFS = layout.offsets(2, 4)
CHUNK = 500  # steps per compiled call: the metrics of one chunk run beside the next
D_B, D_V, D_LB, D_UB, D_UD = (_OFFS[k][0] for k in ("B", "v", "lb", "ub", "ud"))


@intrinsic
def _readcyclecounter(typingctx):  # type: ignore[no-untyped-def]
    """The CPU cycle counter (``rdtsc`` on x86-64): the one clock numba code can read."""
    sig = types.int64()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])

    return sig, codegen


@njit(cache=True)
def _ticks() -> int:
    return _readcyclecounter()


# --------------------------------------------------------------------------- compiled loop

@njit(cache=True)
def _speed_driver(sd: np.ndarray, xs: np.ndarray, v_des: float, v: float,
                  dt: float) -> tuple[float, float]:
    """``plant.driver.SpeedDriver.update`` (Eq 10 with its anti-windup and derivative filter),
    step for step. sd = [kp, ki, kd, tau_d]; xs = [integral, e_prev, de, have_prev]."""
    kp, ki, kd, tau_d = sd[0], sd[1], sd[2], sd[3]
    e = v_des - v
    if xs[3] != 0.0:
        raw = (e - xs[1]) / dt
        a = dt / (tau_d + dt)
        xs[2] += a * (raw - xs[2])
    xs[1] = e
    xs[3] = 1.0
    u_try = kp * e + ki * (xs[0] + e * dt) + kd * xs[2]  # Eq 10
    if not ((u_try >= 1.0 and e > 0.0) or (u_try <= -1.0 and e < 0.0)):
        xs[0] += e * dt
    u = kp * e + ki * xs[0] + kd * xs[2]
    return min(max(u, 0.0), 1.0), min(max(-u, 0.0), 1.0)



@njit(cache=True)
def _fixed_point_status(fc, res_u, ud, lb, ub, cold):
    """allocators.fixed_point.result_of, compiled: code 0 optimal, 1 max_iter, 2 failed (a
    non-finite iterate: clip(ud), and the warm start is dropped as the base class's reset)."""
    if fc == 2:
        for i in range(res_u.shape[0]):
            res_u[i] = min(max(ud[i], lb[i]), ub[i])
        cold[0] = 1
        return ST_FAILED
    return ST_OPTIMAL if fc == 0 else ST_MAX_ITER


@njit(cache=True)
def _allocate(code: int, data: np.ndarray, ua: np.ndarray, W: np.ndarray, ws: np.ndarray,
              ai: np.ndarray, af: np.ndarray, cold: np.ndarray, res_u: np.ndarray
              ) -> tuple[int, int, int]:
    """One call of the allocator ``code`` as its ``Allocator._solve`` makes it (warm start,
    reset on failure). ai = [max_iter or cascades, warm_start]; af = [tol or d_threshold];
    cold[0] != 0: no warm start yet. Writes the result into res_u; returns
    (status, iterations, flops)."""
    n = res_u.shape[0]
    lb = data[D_LB:D_LB + n]
    ub = data[D_UB:D_UB + n]
    ud = data[D_UD:D_UD + n]
    if code == 0:  # active_set
        if ai[1] == 0 or cold[0] != 0:
            for i in range(n):
                ua[i] = ud[i]
            for i in range(W.shape[0]):
                W[i] = 0
            cold[0] = 0
        st, it, fl = active_set_full(data, ua, W, ws, ai[0])
        for i in range(n):
            res_u[i] = ua[i]
        if st >= 2:  # non-positive pivot (2) or non-finite answer (3): clip(ud), cold restart
            for i in range(n):
                res_u[i] = min(max(ud[i], lb[i]), ub[i])
            cold[0] = 1
            return ST_FAILED, it, fl
        return ST_OPTIMAL if st == 0 else ST_MAX_ITER, it, fl
    if code == 1:  # fixed_point (Wu diagonal: mu from its diagonal)
        if ai[1] == 0 or cold[0] != 0:
            for i in range(n):
                ua[i] = ud[i]
            cold[0] = 0
        fc, it, fl = projected_full(data, ua, -1.0, af[0], ai[0])
        for i in range(n):
            res_u[i] = ua[i]
        return _fixed_point_status(fc, res_u, ud, lb, ub, cold), it, fl
    if code == 2:  # fixed_point_seed
        fc, it, fl = seed_full(data, res_u, af[0], ai[0])
        return _fixed_point_status(fc, res_u, ud, lb, ub, cold), it, fl
    if code == 3 or code == 4:  # pinv_clip (1 cascade), cgi
        ok, it, fl = cgi_full(data, res_u, ai[0])
        if not ok:
            for i in range(n):
                res_u[i] = min(max(ud[i], lb[i]), ub[i])
            return ST_FAILED, it, fl
        return ST_OPTIMAL, it, fl
    found, faces, fl = exact_full(data, res_u)  # exact
    if not found:
        for i in range(n):
            res_u[i] = min(max(ud[i], lb[i]), ub[i])
        return ST_FAILED, faces, fl
    return ST_OPTIMAL, faces, fl


@njit(cache=True, nogil=True)
def _loop(k0: int, k1: int, dt: float, ctrl_kind: int, alloc_code: int,
          # loop state between chunks: [v_hold, latched, cruise_acc, have_cruise, window_open,
          # hold], the controller input and command vectors, the tire-coefficient cache, the
          # last allocation, the allocator's cold-start flag
          fs: np.ndarray, inp: np.ndarray, cmd: np.ndarray, mu_cached: np.ndarray,
          coef: np.ndarray, u_prev: np.ndarray, cold: np.ndarray,
          # plant
          x: np.ndarray, mode: int, pall: np.ndarray, offs: np.ndarray, coef_plant: np.ndarray,
          ratio: float, dmax: float, nsub: int, nehb: int, wk: np.ndarray, aux: np.ndarray,
          sc: np.ndarray, u_pl: np.ndarray, y: np.ndarray,
          pk_mf: np.ndarray, pk_mr: np.ndarray, pk_eng: np.ndarray,
          # driver and maneuver
          sw_t: np.ndarray, sw_rad: np.ndarray, steer_scale: float, ped: np.ndarray,
          ped_mode: np.ndarray, sp_t: np.ndarray, sp_v: np.ndarray, sd: np.ndarray,
          xs: np.ndarray, rad1: float,
          noise_idx: np.ndarray, noise_bias: np.ndarray, noise_std: np.ndarray,
          noise_z: np.ndarray, in_idx: np.ndarray, out_idx: np.ndarray,
          # controller parameters
          p_yaw: np.ndarray, p_us: np.ndarray, p_ds: np.ndarray, p_spd: np.ndarray,
          p_yws: np.ndarray, p_slip: np.ndarray, p_obs: np.ndarray, p_dist: np.ndarray,
          xw: np.ndarray, yw: np.ndarray, mu_grid: np.ndarray, alpha_grid: np.ndarray,
          sb_table: np.ndarray, s_floor: float, tire_table: np.ndarray, bp: np.ndarray,
          p_at: np.ndarray,
          # controller states
          x_yaw: np.ndarray, x_us: np.ndarray, x_ds: np.ndarray, x_spd: np.ndarray,
          x_yws: np.ndarray, x_slip: np.ndarray, x_obs: np.ndarray, x_dist: np.ndarray,
          x_nom: np.ndarray, x_abs: np.ndarray, x_tcs: np.ndarray,
          # allocator
          data: np.ndarray, ua: np.ndarray, W: np.ndarray, ws: np.ndarray, ai: np.ndarray,
          af: np.ndarray,
          # logs
          ts: np.ndarray, ex: np.ndarray, status: np.ndarray, ctrl_ticks: np.ndarray,
          data_log: np.ndarray, u_log: np.ndarray,
          ) -> tuple[int, int]:
    """Steps k0..k1-1 of the loop of ``experiments.loop.simulate``; returns (error code,
    step). The GIL is released: the metrics of the previous chunk run meanwhile."""
    ped_t = ped[0]
    has_ped = ped_mode[0] != 0
    sd_before = ped_mode[1] != 0
    sd_after = ped_mode[2] != 0
    v_hold = fs[0]
    latched = fs[1] != 0.0
    cruise_acc = fs[2]
    have_cruise = fs[3] != 0.0
    window_open = fs[4] != 0.0
    hold = fs[5] != 0.0
    nz = noise_idx.shape[0]
    zn = np.empty(nz)
    # controller scratch
    mu = np.empty(4)
    B = np.zeros((2, 4))
    v0 = np.zeros(2)
    ub = np.empty(4)
    u = np.zeros(4)
    res_u = np.zeros(4)
    fx_hat = np.empty(4)
    t_des = np.empty(4)
    lim = np.empty(4)
    w_em = np.empty(2)
    dout = np.empty(6)
    t_ehb = np.zeros(4)
    out3 = np.zeros(3)
    x_nom_yaw = x_nom[0:3]
    x_nom_ds = x_nom[3:4]
    for k in range(k0, k1):
        t = k * dt
        # driver (loop.simulate, open-loop steering)
        dsw = np.interp(t, sw_t, sw_rad) * steer_scale
        hold_code = 0  # maneuvers.Maneuver.speed_hold: 0 pedals, 1 initial, 2 reached
        if not has_ped:
            hold_code = 1
        elif t < ped_t[0] and sd_before:
            hold_code = 1
        elif t > ped_t[ped_t.shape[0] - 1] and sd_after:
            hold_code = 2
        if hold_code != 0:
            if hold_code == 2 and not latched:
                v_hold = y[M_VX]
                latched = True
            target = np.interp(t, sp_t, sp_v) if hold_code == 1 else v_hold
            acc, brk = _speed_driver(sd, xs, target, y[M_VX], dt)
        else:
            acc = np.interp(t, ped_t, ped[1])
            brk = np.interp(t, ped_t, ped[2])
            target = math.nan
        if not window_open:
            if not have_cruise and t >= 0.5:
                cruise_acc = acc
                have_cruise = True
            if (abs(dsw) > rad1 or brk > 0.01
                    or (have_cruise and acc < cruise_acc - 0.05)):
                window_open = True
        # controller input from the previous measurement
        for j in range(in_idx.shape[0]):
            inp[in_idx[j]] = y[out_idx[j]]
        inp[I_DSW] = dsw
        inp[I_ACC] = acc
        inp[I_BRK] = brk
        inp[I_VTGT] = target
        if nz:  # numpy's inp[idx] += ...: all read, then all written
            for j in range(nz):
                zn[j] = inp[noise_idx[j]] + (noise_bias[j] + noise_std[j] * noise_z[k, j])
            for j in range(nz):
                inp[noise_idx[j]] = zn[j]
        if pk_mf.shape[0] > 0:
            inp[I_TMINF], inp[I_TMAXF] = mot.motor_torque_limits(y[M_WEMF], pk_mf)
            inp[I_TMINR], inp[I_TMAXR] = mot.motor_torque_limits(y[M_WEMR], pk_mr)
        if pk_eng.shape[0] > 0:
            inp[I_TENGMAX] = eng.engine_torque_limits(y[M_WEMF], pk_eng)[1]  # loop.simulate
            inp[I_ERAT] = eng.drive_torque_ratio(y[M_GEAR], pk_eng)
        tc0 = _readcyclecounter()
        if k == 0:  # ctrl.reset(inp)
            x_yaw[:] = 0.0
            x_us[0] = p_us[0]
            x_ds[0] = inp[I_VX]
            x_spd[0] = 0.0
            x_yws[0] = 0.0
            x_slip[:] = 0.0
            for i in range(4):
                x_obs[i] = inp[I_OM + i]
                x_obs[4 + i] = 0.0
            x_dist[:] = 0.0
            cold[0] = 1
            u_prev[:] = 0.0
            hold = False
            x_nom[0:3] = 0.0  # loop.KpiReference.reset
            x_nom[3] = inp[I_VX]
            x_abs[:] = 0.0  # vsc.abs_tcs.AbsTcs.reset
            x_tcs[:] = np.inf
        # reference (vsc.controllers._reference, ReferenceGenerator.step)
        vx = inp[I_VX]
        mu_mean = 0.25 * (inp[I_MU] + inp[I_MU + 1] + inp[I_MU + 2] + inp[I_MU + 3])
        k_us = x_us[0]
        r_des, _rdot = yaw_reference_kernel(p_yaw, x_yaw, inp[I_DELTA], vx, mu_mean, k_us, dt)
        bmax = beta_max_kernel(mu_mean, vx)
        if ctrl_kind == 0:  # only the proposed VSC adapts k_us (Section 5.3.2)
            understeer_kernel(p_us, x_us, inp[I_BETA], bmax, dt)
        vx_des = desired_speed_kernel(p_ds, x_ds, inp[I_ACC], inp[I_BRK], dt)
        v_t = inp[I_VTGT]
        if math.isfinite(v_t):
            x_ds[0] = v_t
            vx_des = v_t
        # the KPIs' nominal reference (loop.KpiReference: k_us fixed)
        r_nom, _rd = yaw_reference_kernel(p_yaw, x_nom_yaw, inp[I_DELTA], vx, mu_mean, p_us[0],
                                          dt)
        vx_nom = desired_speed_kernel(p_ds, x_nom_ds, inp[I_ACC], inp[I_BRK], dt)
        if math.isfinite(v_t):
            x_nom_ds[0] = v_t
            vx_nom = v_t
        st = -1
        it = 0
        fl = 0
        t_alloc = 0
        fallback = False
        fx_des = math.nan
        mz_des = math.nan
        t_em_f = 0.0
        t_em_r = 0.0
        t_eng = 0.0
        if ctrl_kind == 0:  # ProposedVSC.step
            fx_des = smc_kernel(p_spd, x_spd, vx - vx_des, dt, hold)  # Eq 83
            mz_des = smc_kernel(p_yws, x_yws, inp[I_R] - r_des, dt, hold)  # Eq 84
            changed = False
            for i in range(4):
                mu[i] = inp[I_MU + i]
                if mu[i] != mu_cached[i]:
                    changed = True
            if changed:
                for i in range(4):
                    if not (math.isfinite(mu[i]) and mu[i] > 0.0):
                        return ERR_MU, k
                coef[:, :] = tire.coefficients_nb(mu, tire_table)
                mu_cached[:] = mu
            s0 = inp[I_S:I_S + 4]
            alpha = inp[I_AL:I_AL + 4]
            allocation_terms(s0, alpha, inp[I_FZ:I_FZ + 4], coef, inp[I_DELTA], xw, yw, B, v0)
            bounds_kernel(mu, alpha, mu_grid, alpha_grid, sb_table, s_floor, ub)
            bs = B @ s0
            # the packed problem (layout.py): B, v, lb = -ub, ub; weights and ud preset
            for i in range(2):
                for j in range(4):
                    data[D_B + 4 * i + j] = B[i, j]
            data[D_V] = (fx_des - v0[0]) + bs[0]
            data[D_V + 1] = (mz_des - v0[1]) + bs[1]
            for i in range(4):
                data[D_LB + i] = -ub[i]
                data[D_UB + i] = ub[i]
            ta0 = _readcyclecounter()
            st, it, fl = _allocate(alloc_code, data, ua, W, ws, ai, af, cold, res_u)
            t_alloc = _readcyclecounter() - ta0
            fallback = st == ST_FAILED
            if fallback:
                for i in range(4):
                    u[i] = min(max(u_prev[i], -ub[i]), ub[i])
            else:
                for i in range(4):
                    u[i] = res_u[i]
            hold = fallback
            u_prev[:] = u
            # slip control (Eq 111) with the observed forces (Eq 58-59)
            observer_kernel(p_obs, x_obs, inp[I_OM:I_OM + 4], inp[I_THS:I_THS + 4],
                            inp[I_TB:I_TB + 4], dt, fx_hat)
            slip_kernel(p_slip, x_slip, u, inp[I_OM:I_OM + 4], inp[I_V:I_V + 4], fx_hat, dt,
                        t_des)
            lim[0] = inp[I_TMINF]
            lim[1] = inp[I_TMAXF]
            lim[2] = inp[I_TMINR]
            lim[3] = inp[I_TMAXR]
            w_em[0] = inp[I_WEMF]
            w_em[1] = inp[I_WEMR]
            distributor_kernel(p_dist, x_dist, t_des, lim, w_em, dt, dout)  # Eq 112-114
            t_em_f = dout[0]
            t_em_r = dout[1]
            for i in range(4):
                t_ehb[i] = dout[2 + i]
        else:  # NoVSC.step: pedals to the powertrain and the brakes, then the ABS
            driver_kernel(inp[I_ACC], inp[I_BRK], 1.0, mode == 0, bp, p_at, x_abs, x_tcs, inp,
                          t_ehb, out3)
            t_em_f = out3[0]
            t_em_r = out3[1]
            t_eng = out3[2]
            abs_kernel(p_at, x_abs, t_ehb, inp[I_S:I_S + 4], inp[I_TB:I_TB + 4],
                       inp[I_V:I_V + 4], t_ehb)
        ctrl_ticks[k] = _readcyclecounter() - tc0
        cmd[C_DSW] = dsw
        cmd[C_TEMF] = t_em_f
        cmd[C_TEMR] = t_em_r
        for i in range(4):
            cmd[C_TEHB + i] = t_ehb[i]
        cmd[C_TENG] = t_eng
        plant_step(k * dt, pall, wk, cmd, y)  # pall, wk: the plant's kernel arrays P, S
        for j in range(y.shape[0]):
            if not math.isfinite(y[j]):
                return ERR_NONFINITE, k
        for j in range(y.shape[0]):
            ts[k, j] = y[j]
        row = ex[k]
        row[E_RDES] = r_nom
        row[E_VXDES] = vx_nom
        row[E_RDESC] = r_des
        row[E_BMAX] = bmax
        row[E_BMAXC] = bmax
        row[E_ACTIVE] = 1.0 if ctrl_kind == 0 else 0.0
        row[E_ACC] = acc
        row[E_BRK] = brk
        row[E_WIN] = 1.0 if window_open else 0.0
        row[E_FXDES] = fx_des
        row[E_MZDES] = mz_des
        status[k] = st
        if ctrl_kind == 0:
            for i in range(4):
                row[E_SDES + i] = u[i]
                row[E_SB + i] = ub[i]
            row[E_NS] = t_alloc  # cycle counter ticks; converted to ns by the caller
            row[E_ITER] = it
            row[E_FLOPS] = fl
            row[E_FB] = 1.0 if fallback else 0.0
            # the problem and the allocator's answer, for the metrics pass (_metrics)
            for j in range(data.shape[0]):
                data_log[k, j] = data[j]
            for i in range(4):
                u_log[k, i] = res_u[i]
    fs[0] = v_hold
    fs[1] = 1.0 if latched else 0.0
    fs[2] = cruise_acc
    fs[3] = 1.0 if have_cruise else 0.0
    fs[4] = 1.0 if window_open else 0.0
    fs[5] = 1.0 if hold else 0.0
    return ERR_NONE, k1


@njit(cache=True, nogil=True)
def _metrics(data_log: np.ndarray, u_log: np.ndarray, k0: int, k1: int, exact_gap: bool,
             ex: np.ndarray) -> None:
    """``allocators.checks.problem_metrics`` of the logged calls k0..k1-1 (bound violation,
    |Bu - v|, gap to ``exact``); they do not feed back, so they run beside the loop."""
    for k in range(k0, k1):
        viol, err, gap = problem_metrics(data_log[k], u_log[k], exact_gap)
        ex[k, E_VIOL] = viol
        ex[k, E_ERR] = err
        ex[k, E_GAP] = defined_gap(data_log[k], gap)  # as loop.py (experiments/gaps.py)


# --------------------------------------------------------------------------- Python API

def fast_path_supported(spec: RunSpec) -> bool:
    """True when :func:`simulate_fast` runs ``spec`` (the same results as ``simulate``)."""
    if spec.mil or spec.realtime or spec.mu_source != "true":
        return False
    if spec.vehicle_file or spec.vsc_file:  # the compiled loop memoises the built-in files
        return False
    if spec.controller == "proposed":
        if (spec.solver or "active_set") not in FAST_SOLVERS:
            return False
    elif spec.controller != "none":
        return False
    if spec.powertrain not in lp.POWERTRAINS:
        return False
    try:
        m = load_maneuver(spec.maneuver)
    except ValueError:
        return False
    return _supported(spec, m)


def _supported(spec: RunSpec, m: Any) -> bool:
    if spec.mil or spec.realtime or m.driver == "path" or spec.mu_source != "true":
        return False
    if spec.controller == "none":
        return True
    if spec.controller != "proposed" or (spec.solver or "active_set") not in FAST_SOLVERS:
        return False
    # the axle-split rows (w_split > 0) make a 4-row problem: not compiled here
    try:
        split = _memo(("load_allocation_params", _data_digest()),
                      load_allocation_params).w_split > 0.0
    except ValueError:
        return False
    return not split


def _allocator_options(alloc: Any, code: int) -> tuple[np.ndarray, np.ndarray]:
    """(ai, af) of the compiled ``_allocate`` from an allocator instance's options."""
    if code == 0:
        return np.array([alloc.max_iter, int(alloc.warm_start)]), np.zeros(1)
    if code == 1:
        return np.array([alloc.max_iter, int(alloc.warm_start)]), np.array([alloc.tol])
    if code == 2:
        return np.array([alloc.max_iter, 0]), np.array([alloc.d_threshold])
    if code in (3, 4):
        return np.array([alloc._cascades, 0]), np.zeros(1)
    return np.zeros(2, dtype=np.int64), np.zeros(1)


def simulate_fast(spec: RunSpec) -> RunResult:
    """``experiments.loop.simulate(spec)`` in one compiled call (see the module docstring:
    same results; ``alloc_ns``/``ctrl_ns`` are the compiled code's own times, not comparable
    with ``simulate``'s). Raises ValueError for a spec it does not support, SimulationError
    when the run cannot finish."""
    t0 = time.perf_counter()
    if spec.controller not in lp.CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; "
                         f"known: {', '.join(lp.CONTROLLERS)}")
    if spec.powertrain not in lp.POWERTRAINS:
        raise ValueError(f"unknown powertrain {spec.powertrain!r}; "
                         f"known: {', '.join(lp.POWERTRAINS)}")
    m = load_maneuver(spec.maneuver)
    if not _supported(spec, m):
        raise ValueError(f"{spec.label()}: not supported by the fast path (see "
                         "experiments.fastloop.fast_path_supported); use simulate")
    # setup: as experiments.loop.simulate (the parameter files parsed once per content)
    digest = _data_digest()
    var = spec.variation or Variation()
    var.check()
    base = _memo(("load_vehicle", digest), load_vehicle)
    ch = base.chassis
    plant_params = base.replace(chassis={"mass": ch.mass * var.mass_scale,
                                         "Izz": ch.Izz * var.izz_scale * var.mass_scale,
                                         "a": ch.a - var.cg_shift}) if spec.variation else base
    mu = np.asarray(var.mu if var.mu is not None else m.mu_per_wheel(), dtype=float)
    mu = mu * np.asarray(var.mu_scale, dtype=float)
    speed = m.speed if var.speed_kph is None else var.speed_kph / 3.6
    # a copy of a never-stepped Vehicle is a new Vehicle: its constructor's TOML reads once
    proto = _memo(("vehicle", repr(plant_params), spec.powertrain, tuple(mu.tolist()),
                   float(spec.dt), digest),
                  lambda: Vehicle(plant_params, powertrain=spec.powertrain, mu=mu, dt=spec.dt))
    veh = copy.deepcopy(proto)
    meas0 = veh.reset(speed=speed)
    y = np.array([meas0[name] for name in MEASUREMENT_NAMES])
    n = int(round(m.duration_s / spec.dt))
    noise_idx = np.array([vc.IX[nm] for nm, _, _ in var.noise], dtype=np.int64)
    noise_std = np.array([sd for _, sd, _ in var.noise], dtype=np.float64)
    noise_bias = np.array([b for _, _, b in var.noise], dtype=np.float64)
    rng = np.random.default_rng(var.seed)
    # the same stream as one standard_normal(size) per step
    noise_z = (rng.standard_normal((n, noise_idx.size)) if noise_idx.size
               else np.zeros((n, 0)))
    sp, _pp = _memo(("load_driver", digest), load_driver)
    sd = np.array([sp.kp, sp.ki, sp.kd, sp.tau_d], dtype=np.float64)
    xs = np.zeros(4)
    sw_t, sw_rad = m.steering_table()
    ptab = m.pedal_table()
    if ptab is None:
        ped = np.zeros((3, 1))
        ped_mode = np.array([0, 0, 0], dtype=np.int64)
    else:
        ped = np.ascontiguousarray(np.array(ptab, dtype=np.float64))
        ped_mode = np.array([1, int(m.speed_driver in ("before", "both")),
                             int(m.speed_driver in ("after", "both"))], dtype=np.int64)
    if var.speed_kph is None:  # loop.simulate: the [speed] profile unless the speed is varied
        sp_t, sp_v = (np.ascontiguousarray(a) for a in m.speed_table())
    else:
        sp_t, sp_v = np.zeros(1), np.array([float(speed)])
    empty = np.zeros(0)
    comps = veh.components
    pk_mf = pack(comps["motor_f"]) if "motor_f" in comps else empty
    pk_mr = pack(comps["motor_r"]) if "motor_r" in comps else empty
    pk_eng = pack(comps["engine"]) if "engine" in comps else empty
    # controller: packed parameters (memoised) and fresh states (reset at the first step)
    cs = _controller_setup(spec, m, veh, base, digest)
    kind, code, ai, af, bp = cs["kind"], cs["code"], cs["ai"], cs["af"], cs["bp"]
    blocks = cs["blocks"]
    data = cs["data"].copy()
    x_yaw, x_us, x_ds = np.zeros(3), np.zeros(1), np.zeros(1)
    states = {k: np.zeros(sz) for k, sz in cs["state_sizes"].items()}
    ua = np.zeros(4)
    W = np.zeros(8, dtype=np.int64)
    ws = np.empty(workspace_size(2, 4))
    ts = np.empty((n, N_OUT))
    ex = np.full((n, len(EXTRA_COLUMNS)), np.nan)
    status = np.full(n, -1, dtype=np.int64)
    ctrl_ticks = np.zeros(n, dtype=np.int64)
    nlog = n if kind == 0 else 0
    data_log = np.empty((nlog, data.shape[0]))
    u_log = np.empty((nlog, 4))
    _ticks()
    w0 = time.perf_counter_ns()
    c0 = _ticks()
    fs = np.array([float(speed), 0.0, 0.0, 0.0, 0.0, 0.0])
    inp = np.zeros(N_IN)
    cmd = np.zeros(N_CMD)
    mu_cached = np.full(4, -1.0)
    coef = np.zeros((4, tire.NCOEF))
    u_prev = np.zeros(4)
    cold = np.ones(1, dtype=np.int64)
    args = (
        float(spec.dt), kind, code, fs, inp, cmd, mu_cached, coef, u_prev, cold,
        veh.x, veh.mode, veh.kernel_arrays()[0], veh._offs, veh._coef, veh._ratio, veh._dmax,
        veh.substeps, veh.ehb_substeps, veh.kernel_arrays()[1], veh._aux, veh._sc, veh._u, y,
        pk_mf, pk_mr, pk_eng,
        np.ascontiguousarray(sw_t), np.ascontiguousarray(sw_rad), float(var.steer_scale), ped,
        ped_mode, sp_t, sp_v, sd, xs, math.radians(1.0),
        noise_idx, noise_bias, noise_std, np.ascontiguousarray(noise_z), lp._IN_IDX,
        lp._OUT_IDX,
        blocks["p_yaw"], blocks["p_us"], blocks["p_ds"], blocks["p_spd"], blocks["p_yws"],
        blocks["p_slip"], blocks["p_obs"], blocks["p_dist"], blocks["xw"], blocks["yw"],
        blocks["mu_grid"], blocks["alpha_grid"], blocks["sb_table"], blocks["s_floor"],
        blocks["tire_table"], bp, cs["p_at"],
        x_yaw, x_us, x_ds, states["x_spd"], states["x_yws"], states["x_slip"],
        states["x_obs"], states["x_dist"], np.zeros(4), np.zeros(N_X_ABS), np.full(2, np.inf),
        data, ua, W, ws, ai, af,
        ts, ex, status, ctrl_ticks, data_log, u_log)
    gap = bool(spec.exact_gap)
    err, k_end = ERR_NONE, 0
    pending = None
    with ThreadPoolExecutor(max_workers=1) as pool:
        for k0 in range(0, n, CHUNK):
            k1 = min(k0 + CHUNK, n)
            err, k_end = _loop(k0, k1, *args)
            if pending is not None:
                pending.result()
                pending = None
            if err != ERR_NONE:
                break
            if kind == 0:  # the metrics of this chunk beside the loop's next chunk
                pending = pool.submit(_metrics, data_log, u_log, k0, k1, gap, ex)
        if pending is not None:
            pending.result()
    c1 = _ticks()
    w1 = time.perf_counter_ns()
    veh._k += k_end
    if err == ERR_NONFINITE:
        yb = y
        bad = [MEASUREMENT_NAMES[i] for i in np.flatnonzero(~np.isfinite(yb))[:5]]
        raise SimulationError(f"{spec.label()}: non-finite state at t = "
                              f"{k_end * spec.dt + spec.dt:.3f} s ({', '.join(bad)})")
    if err == ERR_MU:
        raise ValueError("tire: mu must be finite and > 0, got "
                         f"{[float(v) for v in inp[I_MU:I_MU + 4]]}")
    ticks_per_ns = (c1 - c0) / max(w1 - w0, 1)
    series: dict[str, np.ndarray] = {name: ts[:, i] for i, name in enumerate(MEASUREMENT_NAMES)}
    if kind == 0:
        ex[:, E_NS] = np.round(ex[:, E_NS] / ticks_per_ns)
    for name, i in _E.items():
        col = ex[:, i]
        if name in ("vsc_active", "kpi_window", "alloc_fallback"):
            series[name] = np.nan_to_num(col, nan=0.0) > 0.5
        else:
            series[name] = col
    names = np.array(("",) + _STATUS_NAMES, dtype=object)
    series["alloc_status"] = names[status + 1].astype(str)
    series["ctrl_ns"] = np.round(ctrl_ticks / ticks_per_ns).astype(np.int64)
    cp = veh.params.chassis
    meta: dict[str, Any] = {
        "maneuver": m.name, "controller": spec.controller, "controller_used": cs["name"],
        "solver": spec.solver or "", "powertrain": spec.powertrain, "mu_source": spec.mu_source,
        "mass": cp.mass, "track": cp.track, "h_cg": cp.h_cg, "mu": [float(v) for v in mu],
        "yield_mpa": 144.8, "dt": spec.dt, "mil": spec.mil, "realtime": spec.realtime,
    }
    drv = veh.components.get("drive_f")
    if drv is not None:  # second Eq 114: tau = T r / J of the solid half-shaft
        meta["shaft_radius"] = 0.5 * float(drv.d_hs)
        meta["shaft_J"] = float(drv.J_polar)
        meta["shaft_k"] = float(drv.k_hs)
        meta["shaft_G"] = float(drv.G)
    meta["flops_exact"] = True  # every in-house kernel counts its flops as it runs
    if cs["allocator"] is not None:
        meta["allocator"] = cs["allocator"]
        meta["allocator_exact"] = cs["allocator_exact"]
        from experiments.alloc_guard import stats_from_log  # the loop's guard counts, mirrored

        meta["alloc_guard"], meta["alloc_warning"] = stats_from_log(
            cs["allocator"], series["alloc_status"], series["alloc_ns"], spec.alloc_deadline_s)
    meta["fast_path"] = True
    return RunResult(spec, series, meta, time.perf_counter() - t0)


_SETUP_CACHE: dict[tuple, Any] = {}
_SETUP_CACHE_MAX = 32


def _data_digest() -> str:
    """Content hash of every parameter file the controller setup reads."""
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha1()
    for sub in ("vsc/data", "plant/data"):
        for f in sorted((root / sub).glob("*.toml")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def clear_setup_cache() -> None:
    """Forget the memoised setups (parsed parameter files, vehicles, controllers)."""
    _SETUP_CACHE.clear()


def _controller_setup(spec: RunSpec, m: Any, veh: Vehicle, base: Any,
                      digest: str) -> dict[str, Any]:
    """Packed parameters of the controller ``simulate`` would build (``loop._controller``).

    Building it costs ~0.1 s (TOML parsing, the slip-bound table of ``AllocationStep``);
    it depends only on the controller, allocator, powertrain, dt and the parameter files
    (the controller keeps its nominal model under a variation), so it is memoised on those,
    the files by content hash: the memo cannot change a result. The loop never writes the
    parameter arrays; the block states are not kept (the loop resets them at the first step).
    """
    key = ("controller", spec.controller, spec.solver or "active_set", spec.powertrain,
           float(spec.dt), digest)
    return _memo(key, lambda: _build_controller_setup(spec, m, veh, base))


def _memo(key: tuple, build: Any) -> Any:
    hit = _SETUP_CACHE.get(key)
    if hit is None:
        hit = build()
        if len(_SETUP_CACHE) >= _SETUP_CACHE_MAX:
            _SETUP_CACHE.pop(next(iter(_SETUP_CACHE)))
        _SETUP_CACHE[key] = hit
    return hit


def _build_controller_setup(spec: RunSpec, m: Any, veh: Vehicle, base: Any) -> dict[str, Any]:
    ctrl = lp._controller(spec, m, veh, base)
    ref = ctrl.ref
    blocks = dict(p_yaw=ref.yaw._p, p_us=ref.understeer._p, p_ds=ref.speed._p,
                  tire_table=tire.surface_table())
    if spec.controller == "proposed":
        sa = ctrl.step_alloc
        if ctrl.ap.w_split > 0.0:
            raise ValueError(f"{spec.label()}: allocation.w_split > 0 (axle-split rows) is not "
                             "supported by the fast path; use simulate")
        blocks.update(p_spd=ctrl.speed._p, p_yws=ctrl.yaw._p, p_slip=ctrl.slip._p,
                      p_obs=ctrl.observer._p, p_dist=ctrl.dist._p, xw=sa.xw, yw=sa.yw,
                      mu_grid=sa.mu_grid, alpha_grid=sa.alpha_grid, sb_table=sa.table,
                      s_floor=float(sa.params.s_floor))
        sizes = dict(x_spd=ctrl.speed.state.size, x_yws=ctrl.yaw.state.size,
                     x_slip=ctrl.slip.state.size, x_obs=ctrl.observer.state.size,
                     x_dist=ctrl.dist.state.size)
        alloc = ctrl.allocator
        code = FAST_SOLVERS[alloc.name]
        ai, af = _allocator_options(alloc, code)
        # the packed problem buffer: weights, ud and the diagonal flags from a real problem
        data = lp_problem_template(sa)
        bp = np.zeros(2)
        p_at = np.zeros(13)
        kind, aname, aexact = 0, alloc.name, bool(alloc.exact)
    else:
        blocks.update(p_spd=np.zeros(5), p_yws=np.zeros(5), p_slip=np.zeros(12),
                      p_obs=np.zeros(4), p_dist=np.zeros(10), xw=np.zeros(4), yw=np.zeros(4),
                      mu_grid=np.zeros(2), alpha_grid=np.zeros(2), sb_table=np.zeros((2, 2)),
                      s_floor=0.0)
        sizes = dict(x_spd=1, x_yws=1, x_slip=8, x_obs=8, x_dist=6)
        code = 0
        ai, af = np.zeros(2, dtype=np.int64), np.zeros(1)
        data = np.zeros(layout.packed_size(2, 4))
        bp = ctrl.bp.packed()
        p_at = ctrl.slip_limits.p.copy()
        kind, aname, aexact = 1, None, False
    for k, v in list(blocks.items()):
        if isinstance(v, np.ndarray):
            blocks[k] = np.ascontiguousarray(v).copy()
    return dict(kind=kind, code=code, ai=ai, af=af, bp=bp, p_at=p_at, blocks=blocks, data=data,
                state_sizes=sizes, name=ctrl.name, allocator=aname, allocator_exact=aexact)


def lp_problem_template(step_alloc: Any) -> np.ndarray:
    """A writable packed problem (layout.py) with the allocation step's weights, ``ud = 0``
    and the diagonal flags set by the problem's own validation; B, v and the bounds are
    overwritten at every step."""
    from allocators import AllocationProblem

    ub = np.ones(4)
    p = AllocationProblem(np.ones((2, 4)), np.zeros(2), step_alloc.Wv, step_alloc.Wu, -ub, ub)
    return p.data.copy()
