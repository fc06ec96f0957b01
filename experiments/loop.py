"""The closed loop: maneuver + driver + controller (+ allocator) + plant at a 1 ms step.

``simulate(RunSpec(...)) -> RunResult`` runs one maneuver with one controller and returns the
time series (one row per control step, the SPEC's columns) and its KPIs. The controller
acts on the measurements of the previous step (one-step delay, as a sampled controller does),
the plant holds the commands for the step (zero-order hold).

KPI window (``kpi_window``): the same for every controller on a maneuver, so energies compare
(the seed takes them "while VSC is active"; a controller-dependent window would compare
different lengths of road). It opens at the first step at which the driver leaves steady
straight cruising: |handwheel| > 1 deg, or the brake pedal above 1%, or the accelerator
released by more than 5% from its cruising value; and stays open to the end of the run.

KPI reference (``KpiReference``): one per maneuver for every controller, the nominal Eq 4/5
yaw rate (fixed k_us) and the driver's desired speed, logged as ``r_des`` and ``vx_des``; the
controller's own yaw target is ``r_des_ctrl`` (the proposed VSC's differs while it raises k_us,
Section 5.3.2).

Per allocation call the loop also logs the gap to the ``exact`` reference on the same problem
(``alloc_gap``, see ``allocators.checks.objective_gap``), the bound violation and the
allocation error ``|Bu - v|``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from allocators import get as get_allocator
from allocators.checks import problem_metrics
from experiments.alloc_guard import (
    DEFAULT_DEADLINE_S,
    AllocatorGuard,
    AllocatorTooSlow,
    watch_user_interrupt,
)
from experiments.gaps import defined_gap, gap_applies
from experiments.maneuvers import Maneuver, load_maneuver
from plant import engine as eng
from plant import motor as mot
from plant.driver import PathDriver, SpeedDriver, load_driver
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
    Vehicle,
)
from vsc import controllers as vc
from vsc import params as vp
from vsc.allocation_step import load_allocation_params
from vsc.reference import ReferenceGenerator, beta_max_kernel

CONTROLLERS = ("proposed", "fuzzy1", "fuzzy2", "stock", "none")
POWERTRAINS = ("hybrid", "conventional")
DRIVERS = ("auto", "python", "compiled")


class SimulationError(RuntimeError):
    """A run that could not complete (NaN state, a controller error)."""


@dataclass(frozen=True)
class Variation:
    """What a robustness campaign changes in one run (defaults change nothing).

    The plant gets the varied vehicle; the controller keeps its nominal model (it does not know
    the true mass or friction). Noise is added to the controller's inputs (the measured
    signals named as in ``vsc.controllers.INPUTS``: ``r``, ``ax``, ``ay``, ``omega_fl``...,
    ``delta_sw``, ``beta``, ``vx``, ``vy``), white with ``std`` plus a constant ``bias``, in SI
    units, drawn from ``numpy.random.default_rng(seed)``.
    """

    mass_scale: float = 1.0
    cg_shift: float = 0.0  # [m], + moves the CG forward (a shrinks)
    izz_scale: float = 1.0  # on top of mass_scale: Izz = Izz0 * mass_scale * izz_scale
    tire_bx_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # App. B Bx scatter
    tire_by_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # App. B By scatter
    mu: tuple[float, float, float, float] | None = None  # per-wheel friction override
    mu_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    speed_kph: float | None = None  # initial speed override
    steer_scale: float = 1.0  # multiplies the handwheel profile
    noise: tuple[tuple[str, float, float], ...] = ()  # (signal, std, bias)
    seed: int = 0

    def check(self) -> None:
        if not self.mass_scale > 0 or not self.izz_scale > 0:
            raise ValueError("variation: mass_scale and izz_scale must be > 0")
        for name, std, _bias in self.noise:
            if name not in vc.IX:
                raise ValueError(f"variation.noise: unknown signal {name!r}; known: "
                                 f"{', '.join(vc.INPUTS[:30])}")
            if std < 0:
                raise ValueError(f"variation.noise: std of {name!r} must be >= 0")


@dataclass(frozen=True)
class RunSpec:
    maneuver: str  # built-in name or path to a .toml
    controller: str  # proposed | fuzzy1 | fuzzy2 | stock | none
    solver: str | None = None  # allocator for "proposed" (default active_set)
    powertrain: str = "hybrid"
    mu_source: str = "true"  # true | estimated (proposed VSC)
    exact_gap: bool = True  # log the gap to `exact` on every allocation call
    dt: float = 1e-3
    variation: Variation | None = None
    mil: bool = False  # model in the loop: every plant<->controller signal crosses the CAN bus
    realtime: bool = False  # pace each 1 ms step to the wall clock
    alloc_deadline_s: float = DEFAULT_DEADLINE_S  # per allocation call (experiments/alloc_guard.py)
    record_problems: bool = False  # keep every call's packed problem (experiments/problem_log.py)
    vehicle_file: str | None = None  # another car: a vehicle.toml (default plant/data/vehicle.toml)
    vsc_file: str | None = None  # other gains: a vsc.toml (default vsc/data/vsc.toml)
    # which driver runs the loop: "python" (any allocator, per-call timing of allocate),
    # "compiled" (in-house allocators, the whole run in one compiled call) or "auto"
    driver: str = "auto"

    def label(self) -> str:
        s = f"{self.maneuver}/{self.controller}"
        if self.solver:
            s += f"-{self.solver}"
        return s + f"@{self.powertrain}"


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


class KpiReference:
    """The one reference per maneuver every controller's KPIs are measured against: the
    nominal Eq 4/5 yaw target (k_us fixed: the Section 5.3.2 adaptation changes only the
    proposed VSC's own internal target, logged as ``r_des_ctrl``) and the driver's desired
    speed (Eq 63, or the speed the driver holds), from the inputs the controller sees."""

    def __init__(self, ctrl: Any, dt: float) -> None:
        r = ctrl.ref
        self.ref = ReferenceGenerator(r.yaw.params, r.speed.params, r.yaw.vehicle, dt=dt,
                                      adapt=False)

    def reset(self, inp: np.ndarray) -> None:
        self.ref.reset(float(inp[vc.I_VX]))

    def step(self, inp: np.ndarray) -> tuple[float, float]:
        """(r_des [rad/s], vx_des [m/s])"""
        r_des, _rdot, vx_des, _bmax = vc._reference(self.ref, inp)
        return r_des, vx_des


def _controller(spec: RunSpec, m: Maneuver, veh: Vehicle, nominal_params):
    p = nominal_params
    nominal = vc.nominal_from({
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
        return vc.ProposedVSC(alloc, nominal, blocks, alloc_params=ap, dt=spec.dt,
                              mu_source=spec.mu_source)
    if kind in ("fuzzy1", "fuzzy2"):
        return vc.StockVSC(kind, get_allocator("wheel_select")(), nominal, blocks,
                           spec.powertrain, dt=spec.dt)
    if kind == "none":
        return vc.NoVSC(nominal, blocks, spec.powertrain, dt=spec.dt)
    raise ValueError(f"unknown controller {spec.controller!r}; known: {', '.join(CONTROLLERS)}")


# the controller input vector filled from the plant's measurements
_DIRECT = [(vc.IX[n], MI[n]) for n in vc.INPUTS if n in MI]
_IN_IDX = np.array([a for a, _ in _DIRECT], dtype=np.int64)
_OUT_IDX = np.array([b for _, b in _DIRECT], dtype=np.int64)

EXTRA_COLUMNS = (
    "r_des", "vx_des", "beta_max", "beta_max_ctrl", "r_des_ctrl", "vsc_active", "accelerator", "brake", "kpi_window",
    "Fx_des", "Mz_des",
) + tuple(f"s_des_{w}" for w in vc.W4) + tuple(f"slip_bound_{w}" for w in vc.W4) + (
    "alloc_ns", "alloc_iter", "alloc_flops", "alloc_gap", "alloc_viol", "alloc_err",
    "alloc_fallback",
)
_E = {n: i for i, n in enumerate(EXTRA_COLUMNS)}


def _guard_allocator(ctrl: Any, spec: RunSpec) -> AllocatorGuard | None:
    """Put the controller's allocator behind the guard that checks every call (shape,
    finiteness, bounds, status, deadline; experiments/alloc_guard.py)."""
    inner = getattr(ctrl, "allocator", None)
    if inner is None:
        return None
    guard = AllocatorGuard(inner, deadline_s=spec.alloc_deadline_s)
    ctrl.allocator = guard
    return guard


def _log_allocation(row: np.ndarray, out: Any, spec: RunSpec, guard: AllocatorGuard | None,
                    status: np.ndarray, k: int) -> bool:
    """Log this step's allocation call into ``row``; returns whether its flops were exact.
    ``alloc_viol`` is the violation of the result as the allocator returned it (before the
    guard clipped it), so a repaired result still shows."""
    if out.problem is None:
        status[k] = ""
        return True
    p, u = out.problem, out.alloc_u
    row[_E["alloc_ns"]] = out.alloc_ns
    row[_E["alloc_iter"]] = out.alloc_iter
    row[_E["alloc_flops"]] = out.alloc_flops
    viol, err, gap = problem_metrics(p.data, u, spec.exact_gap and gap_applies(spec.solver))
    gap = defined_gap(p.data, gap)  # NaN where no scale defines it (experiments/gaps.py)
    if guard is not None and guard.last_raw_viol > viol:
        viol = guard.last_raw_viol
    row[_E["alloc_viol"]] = viol
    row[_E["alloc_err"]] = err
    row[_E["alloc_gap"]] = gap
    row[_E["alloc_fallback"]] = float(out.alloc_fallback)
    status[k] = out.alloc_status
    return bool(out.alloc_flops_exact)


def simulate(spec: RunSpec) -> RunResult:
    """Run one maneuver closed loop. Raises SimulationError when the run cannot finish.

    A real Ctrl-C interrupts; a KeyboardInterrupt raised by an allocator is its failure
    (experiments/alloc_guard.py)."""
    if spec.driver not in DRIVERS:
        raise ValueError(f"unknown driver {spec.driver!r}; known: {', '.join(DRIVERS)}")
    if spec.driver == "compiled":
        from experiments.fastloop import simulate_fast

        return simulate_fast(spec)
    with watch_user_interrupt():
        try:
            return _simulate(spec)
        except AllocatorTooSlow as exc:
            raise SimulationError(f"{spec.label()}: {exc}") from None


def _simulate(spec: RunSpec) -> RunResult:
    t0 = time.perf_counter()
    if spec.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {spec.controller!r}; known: {', '.join(CONTROLLERS)}")
    if spec.powertrain not in POWERTRAINS:
        raise ValueError(f"unknown powertrain {spec.powertrain!r}; known: {', '.join(POWERTRAINS)}")
    m = load_maneuver(spec.maneuver)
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
    meas0 = veh.reset(speed=speed)
    y = np.array([meas0[name] for name in MEASUREMENT_NAMES])
    ctrl = _controller(spec, m, veh, base)
    guard = _guard_allocator(ctrl, spec)
    problems: list[tuple[int, np.ndarray]] | None = [] if spec.record_problems else None
    kref = KpiReference(ctrl, spec.dt)
    noise_idx = np.array([vc.IX[nm] for nm, _, _ in var.noise], dtype=np.int64)
    noise_std = np.array([sd for _, sd, _ in var.noise])
    noise_bias = np.array([b for _, _, b in var.noise])
    rng = np.random.default_rng(var.seed)
    mu_true_mean = float(np.mean(mu))
    codec = None
    if spec.mil:
        from experiments.can import CanCodec
        from experiments.can.bus import SENSOR_SIGNALS

        codec = CanCodec()
        sens_names = [nm for nm in SENSOR_SIGNALS if nm not in ("accelerator", "brake")]
        sens_in = {nm: vc.IX[nm] for nm in sens_names}
        ratio = float(veh.params.steering.ratio)
    ctrl_ns = np.zeros(n_steps := int(round(m.duration_s / spec.dt)), dtype=np.int64)
    bus_ns = np.zeros(n_steps, dtype=np.int64)
    late = np.zeros(n_steps, dtype=bool)
    wall0 = time.perf_counter_ns()
    sp, pp = load_driver()
    sdrv = SpeedDriver(sp, spec.dt)
    pdrv = None
    if m.driver == "path":
        px, py = m.path()
        sp_ = m.params()
        pdrv = PathDriver(px, py, pp, dt=spec.dt, steering_ratio=m.steering_ratio,
                          look_ahead=sp_.get("look_ahead_m"), delay=sp_.get("delay_s"))
    pk_mf = pack(veh.components["motor_f"]) if "motor_f" in veh.components else None
    pk_mr = pack(veh.components["motor_r"]) if "motor_r" in veh.components else None
    pk_eng = pack(veh.components["engine"]) if "engine" in veh.components else None

    n = n_steps
    ts = np.empty((n, len(MEASUREMENT_NAMES)))
    ex = np.full((n, len(EXTRA_COLUMNS)), np.nan)
    status = np.empty(n, dtype=object)
    inp = np.zeros(vc.N_IN)
    cmd = np.zeros(N_CMD)
    v_hold = speed
    latched = False
    flops_exact = True
    cruise_acc: float | None = None
    window_open = False
    first = True
    for k in range(n):
        t = k * spec.dt
        # driver
        if pdrv is not None:
            dsw = pdrv.update(y[MI["x"]], y[MI["y"]], y[MI["psi"]], y[MI["vx"]], y[MI["vy"]])
        else:
            dsw = m.steering_wheel_angle(t) * var.steer_scale
        ped = m.pedals(t)
        if ped is None:
            hold = m.speed_hold(t)
            if hold == "reached" and not latched:
                v_hold = float(y[MI["vx"]])  # the speed reached when the pedal table ends
                latched = True
            # the [speed] profile, unless a variation sets another initial speed
            target = (m.speed_target(t) if var.speed_kph is None else speed) \
                if hold == "initial" else v_hold
            acc, brk = sdrv.update(target, float(y[MI["vx"]]))
        else:
            acc, brk = ped
            target = math.nan
        if not window_open:
            if cruise_acc is None and t >= 0.5:
                cruise_acc = acc
            if (abs(dsw) > math.radians(1.0) or brk > 0.01
                    or (cruise_acc is not None and acc < cruise_acc - 0.05)):
                window_open = True
        # controller input from the previous measurement
        inp[_IN_IDX] = y[_OUT_IDX]
        inp[vc.I_DSW] = dsw
        inp[vc.I_ACC] = acc
        inp[vc.I_BRK] = brk
        inp[vc.I_VTGT] = target
        if noise_idx.size:
            inp[noise_idx] += noise_bias + noise_std * rng.standard_normal(noise_idx.size)
        if pk_mf is not None:
            inp[vc.I_TMINF], inp[vc.I_TMAXF] = mot.motor_torque_limits(y[MI["omega_em_f"]], pk_mf)
            inp[vc.I_TMINR], inp[vc.I_TMAXR] = mot.motor_torque_limits(y[MI["omega_em_r"]], pk_mr)
        if pk_eng is not None:
            # the engine speed and gear the plant reports (the engine and transmission ECUs'
            # own signals): the pedal's full-load torque, the TCS's ratio to the wheels
            inp[vc.I_TENGMAX] = eng.engine_torque_limits(y[MI["omega_em_f"]], pk_eng)[1]
            inp[vc.I_ERAT] = eng.drive_torque_ratio(y[MI["gear"]], pk_eng)
        if codec is not None:  # sensor frames: plant -> controller
            tb0 = time.perf_counter_ns()
            seen = codec.through_bus({**{nm: float(inp[i]) for nm, i in sens_in.items()},
                                      "accelerator": acc, "brake": brk}, "sensors")
            for nm, i in sens_in.items():
                inp[i] = seen[nm]
            inp[vc.I_ACC] = seen["accelerator"]
            inp[vc.I_BRK] = seen["brake"]
            inp[vc.I_DELTA] = seen["delta_sw"] / ratio  # the controller's own road-wheel angle
            bus_ns[k] += time.perf_counter_ns() - tb0
        if first:
            ctrl.reset(inp)
            kref.reset(inp)
            first = False
        if guard is not None:
            guard.step = k
        tc0 = time.perf_counter_ns()
        out = ctrl.step(inp)
        ctrl_ns[k] = time.perf_counter_ns() - tc0
        cmd[C_DSW] = dsw
        cmd[C_TEMF] = out.T_em_f
        cmd[C_TEMR] = out.T_em_r
        cmd[C_TEHB:C_TEHB + 4] = out.T_ehb
        cmd[C_TENG] = out.T_eng  # not on the Table 3 bus: passed directly (conventional only)
        if codec is not None:  # command frames: controller -> plant
            tb0 = time.perf_counter_ns()
            got = codec.through_bus({"T_em_f": out.T_em_f, "T_em_r": out.T_em_r,
                                     "T_ehb_fl": out.T_ehb[0], "T_ehb_fr": out.T_ehb[1],
                                     "T_ehb_rl": out.T_ehb[2], "T_ehb_rr": out.T_ehb[3]},
                                    "commands")
            cmd[C_TEMF] = got["T_em_f"]
            cmd[C_TEMR] = got["T_em_r"]
            for i, w in enumerate(vc.W4):
                cmd[C_TEHB + i] = got[f"T_ehb_{w}"]
            bus_ns[k] += time.perf_counter_ns() - tb0
        y = veh.step_array(cmd)
        if not np.isfinite(y).all():
            bad = [MEASUREMENT_NAMES[i] for i in np.flatnonzero(~np.isfinite(y))[:5]]
            raise SimulationError(f"{spec.label()}: non-finite state at t = {t + spec.dt:.3f} s "
                                  f"({', '.join(bad)})")
        ts[k] = y
        if spec.realtime:  # pace to the wall clock; a step that ends after its slot is late
            deadline = wall0 + (k + 1) * int(spec.dt * 1e9)
            now = time.perf_counter_ns()
            if now > deadline:
                late[k] = True
            else:
                while time.perf_counter_ns() < deadline:
                    pass
        row = ex[k]
        row[_E["r_des"]], row[_E["vx_des"]] = kref.step(inp)
        row[_E["r_des_ctrl"]] = out.r_des
        # the Eq 7 limit of the KPIs is the true road's: with an estimated mu the controller's
        # own limit (logged as beta_max_ctrl) can differ
        row[_E["beta_max"]] = (out.beta_max if spec.mu_source == "true" else
                               beta_max_kernel(mu_true_mean, float(inp[vc.I_VX])))
        row[_E["beta_max_ctrl"]] = out.beta_max
        row[_E["vsc_active"]] = float(out.vsc_active)
        row[_E["accelerator"]] = acc
        row[_E["brake"]] = brk
        row[_E["kpi_window"]] = float(window_open)
        row[_E["Fx_des"]] = out.Fx_des
        row[_E["Mz_des"]] = out.Mz_des
        row[_E["s_des_fl"]:_E["s_des_fl"] + 4] = out.s_des
        row[_E["slip_bound_fl"]:_E["slip_bound_fl"] + 4] = out.slip_bound
        flops_exact = _log_allocation(row, out, spec, guard, status, k) and flops_exact
        if problems is not None and out.problem is not None:
            problems.append((k, out.problem.data.copy()))
    series: dict[str, np.ndarray] = {name: ts[:, i] for i, name in enumerate(MEASUREMENT_NAMES)}
    for name, i in _E.items():
        col = ex[:, i]
        if name in ("vsc_active", "kpi_window", "alloc_fallback"):
            series[name] = np.nan_to_num(col, nan=0.0) > 0.5
        else:
            series[name] = col
    series["alloc_status"] = status.astype(str)
    series["ctrl_ns"] = ctrl_ns
    if spec.mil:
        series["bus_ns"] = bus_ns
    if spec.realtime:
        series["late"] = late
    cp = veh.params.chassis
    meta: dict[str, Any] = {
        "maneuver": m.name, "controller": spec.controller, "controller_used": ctrl.name,
        "solver": spec.solver or "", "powertrain": spec.powertrain, "mu_source": spec.mu_source,
        "mass": cp.mass, "track": cp.track, "h_cg": cp.h_cg, "mu": [float(x) for x in mu],
        "dt": spec.dt, "mil": spec.mil, "realtime": spec.realtime,
    }
    if codec is not None:
        meta["can_clamps"] = {k2: v2 for k2, v2 in codec.clamp_counts.items() if v2}
    drv = veh.components.get("drive_f")
    if drv is not None:  # second Eq 114: tau = T r / J of the solid half-shaft
        meta["shaft_radius"] = 0.5 * float(drv.d_hs)
        meta["shaft_J"] = float(drv.J_polar)
        meta["shaft_k"] = float(drv.k_hs)
        meta["shaft_G"] = float(drv.G)
        meta["yield_mpa"] = float(drv.tau_yield) / 1e6  # this run's shaft (powertrain.toml)
    meta["flops_exact"] = flops_exact
    alloc = getattr(ctrl, "allocator", None)
    if alloc is not None:
        meta["allocator"] = alloc.name
        meta["allocator_exact"] = bool(alloc.exact)
    if guard is not None:
        meta["alloc_guard"] = guard.stats()
        meta["alloc_warning"] = guard.warning()
    return RunResult(spec, series, meta, time.perf_counter() - t0, problems)

