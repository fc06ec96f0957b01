"""The closed loop: maneuver + driver + controller (+ allocator) + plant at a 1 ms step.

``simulate(RunSpec(...)) -> RunResult`` runs one maneuver with one controller and returns the
time series (one row per control step, the SPEC's columns) and its KPIs. The controller
acts on the measurements of the previous step (one-step delay, as a sampled controller does),
the plant holds the commands for the step (zero-order hold).

One loop, two drivers (issue 14). A step is the same short sequence of compiled kernels:

    loop_inputs      driver (steering table or Eq 11-13 path driver; pedals or Eq 10), the
                     KPI window, the controller's inputs from the last measurement
    control_pre      vsc.controllers: every block up to the allocation problem
    allocation       the allocator, on the packed problem the step wrote
    control_post     vsc.controllers: fallback rule, observer, slip SMC, distributor, ABS
    fill_commands    the plant's commands (zero-order hold)
    plant step       plant.vehicle
    loop_log         the KPI reference and the time-series row

The kernels, the layouts they index and the run's log arrays are in
experiments/sim/step_kernels.py. The **Python driver** (:func:`_simulate_python`) calls
them from Python, with any allocator
(external solvers and plugins included) called through ``Allocator.allocate`` behind the
guard (experiments/sim/alloc_guard.py), and the CAN bus of MIL runs and realtime pacing between
them; without a bus or pacing, fill_commands, the plant step and loop_log run as one compiled
call (:func:`plant_and_log`) and an allocation call's log row as another (:func:`log_call`).
The **compiled driver** (experiments/sim/compiled_loop.py) calls the same kernels inside one
compiled loop, with the in-house allocators' own compiled step (allocators/kernels.py). The
logs are the same bit for bit, except the timing columns: ``alloc_call_ns`` is the time of the
Python ``allocate`` call (Python driver only), ``alloc_compute_ns`` the allocator's own
compute time (the in-house kernel's time; an external solver's reported solve time, where it
reports one), ``ctrl_ns`` the controller's time per step.

KPI window (``kpi_window``): the same for every controller on a maneuver, so energies compare
(the seed takes them "while VSC is active"; a controller-dependent window would compare
different lengths of road). It opens at the first step at which the driver leaves steady
straight cruising: |handwheel| > 1 deg, or the brake pedal above 1%, or the accelerator
released by more than 5% from its cruising value; and stays open to the end of the run.

KPI reference: one per maneuver for every controller, the nominal Eq 4/5 yaw rate (fixed
k_us) and the driver's desired speed, logged as ``r_des`` and ``vx_des``; the controller's
own yaw target is ``r_des_ctrl`` (the proposed VSC's differs while it raises k_us, Section
5.3.2).

Per allocation call the loop also logs the gap to the ``exact`` reference on the same problem
(``alloc_gap``, see ``allocators.checks.objective_gap``), the bound violation and the
allocation error ``|Bu - v|``, computed after the steps (they do not feed back).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from allocators import AllocationError, AllocationResult, Status
from allocators import get as get_allocator
from allocators.kernel_abi import clip_ud
from experiments.sim.alloc_guard import (
    AllocatorGuard,
    AllocatorTooSlow,
    watch_user_interrupt,
)
from experiments.sim.faults import fault_block
from experiments.sim.gaps import gap_applies
from experiments.sim.maneuvers import Maneuver, load_maneuver
from experiments.sim.spec import CONTROLLERS, DRIVERS, POWERTRAINS, RunSpec, Variation
from experiments.sim.step_kernels import (
    _IN_IDX,
    _OUT_IDX,
    FS_TGT,
    FS_VHOLD,
    LM_DT,
    LM_HASENG,
    LM_HASMF,
    LM_HASPED,
    LM_MUMEAN,
    LM_MUTRUE,
    LM_PATH,
    LM_RAD1,
    LM_SDAFTER,
    LM_SDBEFORE,
    LM_STEER,
    MetricsPipe,
    RunLog,
    fill_commands,
    log_call,
    loop_inputs,
    loop_log,
    plant_and_log,
)
from plant.driver import PathDriver, SpeedDriver, load_driver
from plant.params import load_vehicle, pack
from plant.state import MEASUREMENT_NAMES, N_CMD
from plant.vehicle import Vehicle
from vsc import controllers as vc
from vsc import owners as vo
from vsc import params as vp
from vsc.allocation_step import load_allocation_params
from vsc.packed import Packed
from vsc.reference import ReferenceGenerator


class SimulationError(RuntimeError):
    """A run that could not complete (NaN state, a controller error)."""


@dataclass
class RunResult:
    spec: RunSpec
    timeseries: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    #: with ``RunSpec.record_problems``: (step index, packed problem) of every allocation call
    problems: list[tuple[int, np.ndarray]] | None = None


def stock_choice(m: Maneuver) -> str:
    """The stock fuzzy controller of a maneuver (``stock_vsc`` in its file, default Fuzzy1):
    the seed picks Fuzzy1 for the lane changes and the dry J-turn and Fuzzy2 for the wet J-turn,
    where Fuzzy1 exceeds Eq 7 by about 4 deg (Section 4.2); the built-in files say so."""
    return m.stock_vsc


def _controller(spec: RunSpec, m: Maneuver, veh: Vehicle, nominal_params):
    p = nominal_params
    nominal = vo.nominal_from({
        "m0": p.chassis.mass, "izz0": p.chassis.Izz, "a": p.chassis.a,
        "b": p.chassis.wheelbase - p.chassis.a, "track": p.chassis.track, "r_w": p.wheel.r_w,
        "i_w": p.wheel.I_w, "h_cg": p.chassis.h_cg,
    })
    blocks = vp.load_all(spec.vsc_file)
    dfront = veh.components.get("drive_f")
    drear = veh.components.get("drive_r")
    if dfront is not None and hasattr(dfront, "i_main"):
        import dataclasses

        blocks["distributor"] = dataclasses.replace(
            blocks["distributor"], i_f=float(dfront.i_main),
            i_r=float(getattr(drear, "i_main", dfront.i_main)))
    kind = spec.controller
    if kind == "stock":
        kind = stock_choice(m)
    if kind == "proposed":
        alloc = get_allocator(spec.solver or "active_set")()
        ap = load_allocation_params(spec.vsc_file) if spec.vsc_file else None
        return vo.ProposedVSC(alloc, nominal, blocks, alloc_params=ap, dt=spec.dt,
                              mu_source=spec.mu_source, powertrain=spec.powertrain)
    if kind in ("fuzzy1", "fuzzy2"):
        return vo.StockVSC(kind, get_allocator("wheel_select")(), nominal, blocks,
                           spec.powertrain, dt=spec.dt)
    if kind == "none":
        return vo.NoVSC(nominal, blocks, spec.powertrain, dt=spec.dt)
    raise ValueError(f"unknown controller {spec.controller!r}; known: {', '.join(CONTROLLERS)}")



@dataclass
class LoopSetup:
    """Everything one run builds before its first step (the Python side of both drivers)."""

    spec: RunSpec
    maneuver: Maneuver
    mu: np.ndarray
    veh: Vehicle
    ctrl: Any
    guard: AllocatorGuard | None
    y: np.ndarray
    LP: np.ndarray
    LO: np.ndarray
    LX: np.ndarray
    LXO: np.ndarray
    n: int


def _loop_blocks(spec: RunSpec, m: Maneuver, var: Variation, speed: float, veh: Vehicle,
                 ctrl: Any, mu: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """The loop's packed parameter and state arrays (driver, maneuver tables, noise, the
    motors' and engine's envelopes, the KPI reference)."""
    sp, pp = load_driver()
    sdrv = SpeedDriver(sp, spec.dt)
    misc = np.zeros(LM_MUTRUE + 1)
    misc[LM_DT] = spec.dt
    misc[LM_STEER] = var.steer_scale
    misc[LM_RAD1] = math.radians(1.0)
    sw_t, sw_rad = (np.zeros(1), np.zeros(1)) if m.driver == "path" else m.steering_table()
    ptab = m.pedal_table()
    if ptab is None:
        ped = np.zeros((3, 1))
    else:
        ped = np.array(ptab, dtype=np.float64)
        misc[LM_HASPED] = 1.0
        misc[LM_SDBEFORE] = float(m.speed_driver in ("before", "both"))
        misc[LM_SDAFTER] = float(m.speed_driver in ("after", "both"))
    if var.speed_kph is None:  # the [speed] profile, unless a variation sets another speed
        sp_t, sp_v = m.speed_table()
    else:
        sp_t, sp_v = np.zeros(1), np.array([float(speed)])
    pdrv_p, pdrv_x, path, fifo = np.zeros(1), np.zeros(1), np.zeros((1, 1)), np.zeros(0)
    if m.driver == "path":
        px, py = m.path()
        sp_ = m.params()
        pdrv = PathDriver(px, py, pp, dt=spec.dt, steering_ratio=m.steering_ratio,
                          look_ahead=sp_.get("look_ahead_m"), delay=sp_.get("delay_s"))
        if sp_.get("gain") is not None:  # [steering] gain: kp and kd (p[0], p[2]) scaled
            pdrv.p[[0, 2]] *= float(sp_["gain"])
        pdrv_p, pdrv_x, path, fifo = pdrv.p, pdrv.x, pdrv.path, pdrv.fifo
        misc[LM_PATH] = 1.0
    noise_idx = np.array([vc.IX[nm] for nm, _, _ in var.noise], dtype=np.float64)
    noise_std = np.array([sd for _, sd, _ in var.noise], dtype=np.float64)
    noise_bias = np.array([b for _, _, b in var.noise], dtype=np.float64)
    rng = np.random.default_rng(var.seed)
    # the same stream as one standard_normal(size) per step
    noise_z = (rng.standard_normal((n, noise_idx.size)) if noise_idx.size
               else np.zeros((1, 1)))
    comps = veh.components
    one = np.zeros(1)
    pk_mf = pack(comps["motor_f"]) if "motor_f" in comps else one
    pk_mr = pack(comps["motor_r"]) if "motor_r" in comps else one
    pk_eng = pack(comps["engine"]) if "engine" in comps else one
    misc[LM_HASMF] = float("motor_f" in comps)
    misc[LM_HASENG] = float("engine" in comps)
    misc[LM_MUMEAN] = float(np.mean(mu))
    misc[LM_MUTRUE] = float(spec.mu_source == "true")
    r = ctrl.ref
    kref = ReferenceGenerator(r.yaw.params, r.speed.params, r.yaw.vehicle, dt=spec.dt,
                              adapt=False)
    pk = Packed()
    for arr in (misc, sw_t, sw_rad, ped, sp_t, sp_v, sdrv.p, pdrv_p, path, noise_idx,
                noise_bias, noise_std, noise_z, _IN_IDX.astype(np.float64),
                _OUT_IDX.astype(np.float64), pk_mf, pk_mr, pk_eng, kref.yaw._p,
                kref.understeer._p, kref.speed._p, _fault_block(spec, m)):
        pk.add(arr)
    LP, LO = pk.build()
    fs = np.zeros(FS_TGT + 1)
    fs[FS_VHOLD] = speed
    xk = Packed()
    for arr in (fs, sdrv.x, pdrv_x, fifo, kref.yaw.state, kref.understeer.state,
                kref.speed.state):
        xk.add(arr)
    LX, LXO = xk.build()
    return LP, LO, LX, LXO


def _fault_block(spec: RunSpec, m: Maneuver) -> np.ndarray:
    """The diagnosis block of the maneuver's faults (experiments/sim/faults.py)."""
    if not m.faults:
        return fault_block((), 0.0)
    from vsc.faults import load_fault_params

    return fault_block(m.faults, load_fault_params(spec.vsc_file).detection_delay_s)


def _guard_allocator(ctrl: Any, spec: RunSpec) -> AllocatorGuard | None:
    """Put the controller's allocator behind the guard that checks every call (shape,
    finiteness, bounds, status, deadline; experiments/sim/alloc_guard.py)."""
    inner = getattr(ctrl, "allocator", None)
    if inner is None:
        return None
    guard = AllocatorGuard(inner, deadline_s=spec.alloc_deadline_s)
    ctrl.allocator = guard
    return guard


def setup(spec: RunSpec, guarded: bool = True) -> LoopSetup:
    """Build one run (vehicle, controller, driver, the loop's arrays); nothing stepped yet."""
    if spec.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; known: {', '.join(CONTROLLERS)}")
    if spec.powertrain not in POWERTRAINS:
        raise ValueError(f"unknown powertrain {spec.powertrain!r}; known: {', '.join(POWERTRAINS)}")
    m = load_maneuver(spec.maneuver)
    if m.faults:
        from plant.faults import missing_actuators

        bad = missing_actuators(m.faults, spec.powertrain)
        if bad:
            raise ValueError(f"{m.name}: fault on {', '.join(bad)}: no such actuator on the "
                             f"{spec.powertrain} powertrain")
    var = spec.variation or Variation()
    var.check()
    base = load_vehicle(spec.vehicle_file)
    ch = base.chassis
    plant_params = base.replace(chassis={"mass": ch.mass * var.mass_scale,
                                         "Izz": ch.Izz * var.izz_scale * var.mass_scale,
                                         "a": ch.a - var.cg_shift}) if spec.variation else base
    mu = np.asarray(var.mu if var.mu is not None else m.mu_per_wheel(), dtype=float)
    mu = mu * np.asarray(var.mu_scale, dtype=float)
    speed = m.speed if var.speed_kph is None else var.speed_kph / 3.6
    veh = Vehicle(plant_params, powertrain=spec.powertrain, mu=mu, dt=spec.dt)
    if var.tire_bx_scale != (1.0,) * 4 or var.tire_by_scale != (1.0,) * 4:
        veh.set_tire_scale(var.tire_bx_scale, var.tire_by_scale)
    veh.set_faults(m.faults)  # plant/faults.py: applied to the actuators' outputs
    meas0 = veh.reset(speed=speed)
    y = np.array([meas0[name] for name in MEASUREMENT_NAMES])
    if spec.powertrain == "hub":  # the controller's model knows the hub car's body too
        from plant.hub import hub_vehicle_params

        base = hub_vehicle_params(base, veh.components["hub"])
    ctrl = _controller(spec, m, veh, base)
    n = int(round(m.duration_s / spec.dt))
    LP, LO, LX, LXO = _loop_blocks(spec, m, var, speed, veh, ctrl, mu, n)
    guard = _guard_allocator(ctrl, spec) if guarded else None
    return LoopSetup(spec, m, mu, veh, ctrl, guard, y, LP, LO, LX, LXO, n)


def _fail_nonfinite(spec: RunSpec, y: np.ndarray, k: int) -> SimulationError:
    bad = [MEASUREMENT_NAMES[i] for i in np.flatnonzero(~np.isfinite(y))[:5]]
    return SimulationError(f"{spec.label()}: non-finite state at t = {(k + 1) * spec.dt:.3f} s "
                           f"({', '.join(bad)})")


def _mu_error(inp: np.ndarray) -> ValueError:
    return ValueError("tire: mu must be finite and > 0, got "
                      f"{[float(v) for v in inp[vc.I_MU:vc.I_MU + 4]]}")


def simulate(spec: RunSpec, bus: Bus | None = None) -> RunResult:
    """Run one maneuver closed loop. Raises SimulationError when the run cannot finish.

    ``spec.driver``: "python" (any allocator; per-call timing of ``Allocator.allocate``),
    "compiled" (in-house allocators: the whole run in compiled code) or "auto" (compiled
    where :func:`compiled_supported`, else python). Both drivers run the same kernels and
    give the same logs bit for bit except the timing columns.

    ``bus``: with ``spec.mil``, the bus every plant <-> controller signal crosses (the CAN bus
    of ``experiments.mil.sil_vs_mil.simulate_mil``); the Python driver runs it.

    A real Ctrl-C interrupts; a KeyboardInterrupt raised by an allocator is its failure
    (experiments/sim/alloc_guard.py)."""
    if spec.driver not in DRIVERS:
        raise ValueError(f"unknown driver {spec.driver!r}; known: {', '.join(DRIVERS)}")
    if spec.mil != (bus is not None):
        raise ValueError("RunSpec(mil=True) runs with a bus: use experiments.mil.sil_vs_mil.simulate_mil"
                         if spec.mil else "a bus is for a RunSpec(mil=True)")
    driver = spec.driver
    if driver == "auto":
        driver = "compiled" if compiled_supported(spec) else "python"
    if driver == "compiled":
        from experiments.sim.compiled_loop import simulate_compiled

        if not compiled_supported(spec):
            raise ValueError(f"{spec.label()}: {compiled_unsupported_reason(spec)}; use "
                             "driver='python'")
    with watch_user_interrupt():  # the guard's calls from Python (OSQP's, compiled too)
        try:
            return simulate_compiled(spec) if driver == "compiled" else \
                _simulate_python(spec, bus)
        except AllocatorTooSlow as exc:
            raise SimulationError(f"{spec.label()}: {exc}") from None


def compiled_unsupported_reason(spec: RunSpec) -> str | None:
    """Why the compiled driver cannot run ``spec`` (None when it can)."""
    if spec.mil:
        return "mil (the CAN bus is Python)"
    if spec.realtime:
        return "realtime pacing"
    if spec.record_problems:
        return "record_problems"
    if spec.controller == "proposed":
        from allocators.kernels import KERNEL_CODES

        name = spec.solver or "active_set"
        if name == "osqp":  # external, but called from compiled code through its C API
            from allocators.osqp_ import Osqp
            from allocators.osqp_capi import load

            if not (Osqp.c_api and load() is not None):
                return "allocator 'osqp' without its C API (allocators/osqp_capi.py)"
        elif name not in KERNEL_CODES:
            return (f"allocator {name!r} is not an in-house compiled kernel (nor osqp "
                    "through its C API)")
    return None


def compiled_supported(spec: RunSpec) -> bool:
    """Whether the compiled driver runs ``spec``: every controller, both friction sources,
    every maneuver kind, variations, with the in-house allocators and ``osqp`` (its C API);
    not MIL or realtime."""
    return compiled_unsupported_reason(spec) is None


def run_meta(su: LoopSetup, driver: str) -> dict[str, Any]:
    spec = su.spec
    cp = su.veh.params.chassis
    meta: dict[str, Any] = {
        "maneuver": su.maneuver.name, "controller": spec.controller,
        "controller_used": su.ctrl.name, "solver": spec.solver or "",
        "powertrain": spec.powertrain, "mu_source": spec.mu_source,
        "mass": cp.mass, "track": cp.track, "h_cg": cp.h_cg, "mu": [float(x) for x in su.mu],
        "a": cp.a, "b": cp.wheelbase - cp.a,
        "faults": [dict(vars(f)) for f in su.maneuver.faults],
        "dt": spec.dt, "mil": spec.mil, "realtime": spec.realtime,
        "driver": driver,
    }
    drv = su.veh.components.get("drive_f")
    if drv is not None:  # second Eq 114: tau = T r / J of the solid half-shaft
        meta["shaft_radius"] = 0.5 * float(drv.d_hs)
        meta["shaft_J"] = float(drv.J_polar)
        meta["shaft_k"] = float(drv.k_hs)
        meta["shaft_G"] = float(drv.G)
        meta["yield_mpa"] = float(drv.tau_yield) / 1e6  # this run's shaft (powertrain.toml)
    return meta


class Bus(Protocol):
    """What a MIL run puts between the loop's kernels (Python driver only): the sensor frames
    (plant -> controller, in place on the input vector) and the command frames (controller
    -> plant, in place on the command vector). experiments/mil/sil_vs_mil.py gives the CAN bus; the
    simulation itself imports no CAN code."""

    clamp_counts: dict[str, int]

    def sensors(self, inp: np.ndarray) -> None: ...

    def commands(self, cmd: np.ndarray) -> None: ...


def _refused(data: np.ndarray, guard: AllocatorGuard | None, reason: str) -> AllocationResult:
    """The failed result of a call whose problem is invalid (the compiled driver's kernels
    return ``clip(ud, lb, ub)`` and a failure code on the same data)."""
    u = np.empty(int(data[1]))
    clip_ud(data, u)
    if guard is not None:
        guard.refused(reason)
    return AllocationResult(u=u, status=Status.FAILED, extras={"reason": reason})


def call_allocator(ctrl: Any, guard: AllocatorGuard | None,
                   called: np.ndarray | None = None) -> AllocationResult:
    """The allocation call of a step whose ``control_pre`` posed a problem, from Python: the
    controller's allocator (behind the guard) on ``ctrl.problem()``; a problem that
    ``AllocationProblem`` refuses is a failed call. ``called``: the answer of a call a
    compiled caller already made (``allocate_after_call``; the compiled driver's OSQP)."""
    data = ctrl.data
    try:
        p = ctrl.problem()
        alloc = ctrl.allocator
        return alloc.allocate(p) if called is None else alloc.allocate_after_call(p, called)
    except AllocationError as exc:  # bad inputs made a problem nothing can solve:
        return _refused(data, guard, str(exc))  # a failed call, as compiled


def post_call(k: int, ctrl: Any, guard: AllocatorGuard | None, inp: np.ndarray,
              res: AllocationResult, log: RunLog, clock: Any, t0: int, call_ns: float) -> None:
    """The rest of a step's controller after a call made from Python: ``control_post`` on the
    answer, the controller's time (``clock() - t0``) and the call's row of the log."""
    u = res.u
    if u.dtype != np.float64 or not u.flags.c_contiguous:
        u = np.ascontiguousarray(u, dtype=np.float64)
    st = vc.STATUS_CODE.get(res.status, vc.ST_FAILED)
    vc.control_post(ctrl.kind, ctrl.P, ctrl.PO, ctrl.X, ctrl.XO, inp, True, u, st, ctrl.out)
    log.ctrl_ns[k] = clock() - t0
    log_call(k, ctrl.data, u, st, call_ns, res.compute_ns, res.iterations, res.flops,
             guard.last_raw_viol if guard is not None else 0.0, log.status, log.data_log,
             log.u_log, log.ex, log.raw_viol, bool(res.extras.get("polished", False)),
             float(res.extras.get("raw_gap", np.nan)))


def _simulate_python(spec: RunSpec, bus: Bus | None = None) -> RunResult:
    """The Python driver: the compiled kernels of the loop and the controller, the allocator
    called from Python (behind the guard) on every step that needs it."""
    t0 = time.perf_counter()
    su = setup(spec)
    setup_s = time.perf_counter() - t0
    ctrl, guard, veh, y = su.ctrl, su.guard, su.veh, su.y
    LP, LO, LX, LXO = su.LP, su.LO, su.LX, su.LXO
    kind, P, PO, X, XO = ctrl.kind, ctrl.P, ctrl.PO, ctrl.X, ctrl.XO
    data, ctx, out = ctrl.data, ctrl.ctx, ctrl.out
    alloc = ctrl.allocator
    n = su.n
    log = RunLog(n, data.shape[0])
    ts, ex = log.ts, log.ex
    problems: list[tuple[int, np.ndarray]] | None = [] if spec.record_problems else None
    bus_ns = np.zeros(n, dtype=np.int64)
    late = np.zeros(n, dtype=bool)
    inp = np.zeros(vc.N_IN)
    cmd = np.zeros(N_CMD)
    u0 = np.zeros(4)
    flops_exact = True
    metrics = MetricsPipe(log, bool(spec.exact_gap and gap_applies(spec.solver)))
    perf = time.perf_counter_ns
    control_pre, control_post = vc.control_pre, vc.control_post
    fused = bus is None and not spec.realtime
    if fused:  # the plant stepped by plant_and_log into a vector of the loop's own
        PP, PS = veh.kernel_arrays()
        y = y.copy()
        dt = float(veh.dt)
    wall0 = perf()
    try:
        for k in range(n):
            loop_inputs(k, LP, LO, LX, LXO, y, inp)
            if bus is not None:
                tb0 = perf()
                bus.sensors(inp)
                bus_ns[k] += perf() - tb0
            if k == 0:
                ctrl.reset(inp)
            if guard is not None:
                guard.step = k
            tc0 = perf()
            call = control_pre(kind, P, PO, X, XO, inp, data, ctx, out)
            if call == 1:
                res = call_allocator(ctrl, guard)
                post_call(k, ctrl, guard, inp, res, log, perf, tc0,
                          guard.last_call_ns if guard is not None else res.solve_ns)
                if not res.flops_exact:
                    flops_exact = False
                if problems is not None:
                    problems.append((k, data.copy()))
            elif call == 0:
                control_post(kind, P, PO, X, XO, inp, False, u0, -1, out)
                log.ctrl_ns[k] = perf() - tc0
            else:
                raise _mu_error(inp)
            if fused:  # no bus, no pacing: the rest of the step in one compiled call
                if not plant_and_log(k, dt, LP, LO, LX, LXO, inp, out, cmd, PP, PS, y, ts, ex):
                    raise _fail_nonfinite(spec, y, k)
                metrics.upto(k + 1)
                continue
            fill_commands(LX, LXO, out, cmd)
            if bus is not None:
                tb0 = perf()
                bus.commands(cmd)
                bus_ns[k] += perf() - tb0
            y = veh.step_array(cmd)
            if not np.isfinite(y).all():
                raise _fail_nonfinite(spec, y, k)
            if spec.realtime:  # pace to the wall clock; a step that ends after its slot is late
                deadline = wall0 + (k + 1) * int(spec.dt * 1e9)
                if perf() > deadline:
                    late[k] = True
                else:
                    while perf() < deadline:
                        pass
            loop_log(k, LP, LO, LX, LXO, inp, out, y, ts, ex)
            metrics.upto(k + 1)
    finally:
        metrics.close(n)
    series = log.series()
    if spec.mil:
        series["bus_ns"] = bus_ns
    if spec.realtime:
        series["late"] = late
    meta = run_meta(su, "python")
    meta["setup_s"] = setup_s
    if bus is not None:
        meta["can_clamps"] = {k2: v2 for k2, v2 in bus.clamp_counts.items() if v2}
    meta["flops_exact"] = flops_exact
    if alloc is not None:
        meta["allocator"] = alloc.name
        meta["allocator_exact"] = bool(alloc.exact)
    if guard is not None:
        meta["alloc_guard"] = guard.stats()
        meta["alloc_warning"] = guard.warning()
    return RunResult(spec, series, meta, time.perf_counter() - t0, problems)
