"""The controllers' Python owners: :class:`ProposedVSC`, :class:`StockVSC`, :class:`NoVSC`.

Thin Python objects over the compiled step of :mod:`vsc.controllers`: each builds its blocks
(reference, SMCs, observer, distributor, fuzzy, ABS/TCS: ``vsc/``'s Python classes), packs
their parameter and state arrays into one parameter buffer ``P`` and one state buffer ``X``
(``vsc/packed.py``) and makes every block's array attribute a view into them, so the Python
``step`` (:func:`~vsc.controllers.control_pre`, ``allocator.allocate``,
:func:`~vsc.controllers.control_post`) and the closed loop's compiled driver run the same
kernels on the same memory. ``step`` returns a :class:`ControlOutput`. What the controllers
do: the docstring of :mod:`vsc.controllers`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from allocators import AllocationContext, AllocationError, AllocationProblem, Allocator
from allocators.layout import unpack
from plant import tire
from vsc import params as vp
from vsc.abs_tcs import (
    AbsTcs,
)
from vsc.allocation_step import (
    AllocationParams,
    AllocationStep,
    load_allocation_params,
)
from vsc.controllers import (
    ERR_MU,
    K_FUZZY1,
    K_FUZZY2,
    K_NONE,
    K_PROPOSED,
    M_ACTM,
    M_ADAPT,
    M_DT,
    M_HUB,
    M_HYBRID,
    M_KLTR,
    M_LTRMAX,
    M_MUEST,
    M_MUPER,
    M_RW,
    M_SFLOOR,
    M_TBMAX,
    M_WROLL,
    M_WSPLIT,
    N_MISC,
    N_OUT,
    N_SCR,
    OUT_ACTIVE,
    OUT_BMAX,
    OUT_FALLBACK,
    OUT_FXDES,
    OUT_MZDES,
    OUT_RDES,
    OUT_SB,
    OUT_SDES,
    OUT_TEHB,
    OUT_TEMF,
    OUT_TEMR,
    OUT_TENG,
    OUT_THUB,
    OUT_VXDES,
    P_ALG,
    P_AT,
    P_BP,
    P_DIST,
    P_DS,
    P_FZ,
    P_FZS,
    P_INT,
    P_LAST,
    P_MISC,
    P_MUE,
    P_MUEG,
    P_MUET,
    P_MUG,
    P_OBS,
    P_SBT,
    P_SLIP,
    P_SPD,
    P_TIRE,
    P_US,
    P_XW,
    P_YAW,
    P_YW,
    P_YWS,
    ST_FAILED,
    STATUS_CODE,
    X_ABS,
    X_COEF,
    X_DIST,
    X_DS,
    X_FLAGS,
    X_FXHAT,
    X_INP,
    X_INT,
    X_LAST,
    X_MUC,
    X_MUE,
    X_MUHAT,
    X_OBS,
    X_OUT3,
    X_SCR,
    X_SLIP,
    X_SPD,
    X_TCS,
    X_UPREV,
    X_US,
    X_YAW,
    X_YWS,
    control_post,
    control_pre,
    control_reset,
)
from vsc.distributor import TorqueDistributor
from vsc.fuzzy import Fuzzy1, Fuzzy2
from vsc.inputs import (
    I_MU,
    N_IN,
)
from vsc.observer import (
    ForceObserver,
)
from vsc.packed import Packed, host_view
from vsc.pedals import BrakePedal
from vsc.reference import (
    ReferenceGenerator,
)
from vsc.sliding_mode import SpeedSMC, YawSMC
from vsc.slip_control import SlipController
from vsc.stock import (
    BLEND_MODES,
    TorqueIntervention,
)


@dataclass
class ControlOutput:
    """Commands for the plant and what the loop logs about this step."""

    T_em_f: float = 0.0
    T_em_r: float = 0.0
    T_ehb: np.ndarray = field(default_factory=lambda: np.zeros(4))
    T_eng: float = 0.0
    # the hub car's four wheel motors [N m] (powertrain "hub"; zeros otherwise)
    T_hub: np.ndarray = field(default_factory=lambda: np.zeros(4))
    r_des: float = 0.0
    vx_des: float = 0.0
    beta_max: float = 0.0
    vsc_active: bool = False
    s_des: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    slip_bound: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    Fx_des: float = math.nan
    Mz_des: float = math.nan
    # the allocation call of this step (None when the controller made none)
    problem: AllocationProblem | None = None
    alloc_u: np.ndarray | None = None
    alloc_status: str = ""
    alloc_call_ns: int = 0
    alloc_compute_ns: int = -1
    alloc_iter: int = 0
    alloc_flops: int = 0
    alloc_flops_exact: bool = True
    alloc_fallback: bool = False



_DUMMY = np.zeros(1)


class _Controller:
    """What the three controllers share: the packed arrays, the allocation buffers, and the
    Python step (pre kernel, ``allocator.allocate``, post kernel)."""

    name = ""
    kind = K_NONE
    allocator: Allocator | None = None

    def _pack(self, params: dict[int, np.ndarray], states: dict[int, np.ndarray],
              owners: dict[int, tuple[object, str]], state_owners: dict[int, tuple[object, str]]
              ) -> None:
        """Pack the blocks' arrays (missing blocks: one zero) and make each owner's array
        attribute a view into the packed buffer."""
        pk = Packed()
        for i in range(P_LAST + 1):
            pk.add(params.get(i, _DUMMY))
        self.P, self.PO = pk.build()
        xk = Packed()
        for i in range(X_LAST + 1):
            xk.add(states.get(i, _DUMMY))
        self.X, self.XO = xk.build()
        for i, (obj, attr) in owners.items():
            setattr(obj, attr, host_view(self.P, self.PO, i))
        for i, (obj, attr) in state_owners.items():
            setattr(obj, attr, host_view(self.X, self.XO, i))
        self.out = np.zeros(N_OUT)
        self.ctx = np.zeros(3)
        self._u0 = np.zeros(4)

    @staticmethod
    def _misc(slots: dict[int, float]) -> np.ndarray:
        """The P_MISC block from its slots (``M_*``; the others zero)."""
        m = np.zeros(N_MISC)
        for i, v in slots.items():
            m[i] = v
        return m

    def problem(self) -> AllocationProblem:
        """The allocation problem ``control_pre`` wrote, as an AllocationProblem (a copy)."""
        ctx = None
        if self.kind != K_PROPOSED:
            ov = self.ctx[1]
            ctx = AllocationContext(turn=int(self.ctx[0]), oversteer=bool(ov != 0.0),
                                    delta=float(self.ctx[2]))
        m, n = int(self.data[0]), int(self.data[1])
        return AllocationProblem.from_packed(self.data, m, n, ctx)

    def reset(self, inp: np.ndarray) -> None:
        inp = np.ascontiguousarray(inp, dtype=np.float64)
        control_reset(self.kind, self.P, self.PO, self.X, self.XO, inp)
        if self.allocator is not None:
            self._warm_up(inp)
            self.allocator.reset()

    def _warm_up(self, inp: np.ndarray) -> None:
        """One untimed solve of the first step's problem (the states are restored after it),
        so that a run's first logged solve time measures the solver, not numba's cache
        loading or a solver's first set-up, and is no deadline miss."""
        x0 = self.X.copy()
        d0 = self.data.copy()
        try:  # a first problem nothing can solve (bad inputs) is the loop's to count
            self._warm_up_call(inp)
        except AllocationError:
            pass
        finally:
            self.X[:] = x0
            self.data[:] = d0

    def _warm_up_call(self, inp: np.ndarray) -> None:
        if self.kind != K_PROPOSED:  # a problem the stock VSC would build
            self.ctx[:] = (1.0, 1.0, 0.0)
            _m, _n, _B, v, _Wv, _Wu, _ud, lb, ub = unpack(self.data)
            v[:] = (0.0, 1.0)
            lb[:] = -1.0
            ub[:] = 0.0
            self.allocator.allocate(self.problem())
        elif control_pre(self.kind, self.P, self.PO, self.X, self.XO, inp, self.data,
                         self.ctx, self.out) == 1:
            self.allocator.allocate(self.problem())

    def step(self, inp: np.ndarray) -> ControlOutput:
        inp = np.ascontiguousarray(inp, dtype=np.float64)
        out = self.out
        call = control_pre(self.kind, self.P, self.PO, self.X, self.XO, inp, self.data,
                           self.ctx, out)
        if call == ERR_MU:
            raise ValueError("tire: mu must be finite and > 0, got "
                             f"{[float(v) for v in inp[I_MU:I_MU + 4]]}")
        res = None
        p = None
        if call == 1:
            p = self.problem()
            res = self.allocator.allocate(p)
            control_post(self.kind, self.P, self.PO, self.X, self.XO, inp, True,
                         np.ascontiguousarray(res.u, dtype=np.float64),
                         STATUS_CODE.get(str(res.status), ST_FAILED), out)
        else:
            control_post(self.kind, self.P, self.PO, self.X, self.XO, inp, False, self._u0,
                         -1, out)
        o = ControlOutput(
            T_em_f=float(out[OUT_TEMF]), T_em_r=float(out[OUT_TEMR]),
            T_ehb=out[OUT_TEHB:OUT_TEHB + 4].copy(), T_eng=float(out[OUT_TENG]),
            T_hub=out[OUT_THUB:OUT_THUB + 4].copy(), r_des=float(out[OUT_RDES]), vx_des=float(out[OUT_VXDES]),
            beta_max=float(out[OUT_BMAX]), vsc_active=bool(out[OUT_ACTIVE] != 0.0),
            s_des=out[OUT_SDES:OUT_SDES + 4].copy(), slip_bound=out[OUT_SB:OUT_SB + 4].copy(),
            Fx_des=float(out[OUT_FXDES]), Mz_des=float(out[OUT_MZDES]),
            alloc_fallback=bool(out[OUT_FALLBACK] != 0.0))
        if res is not None:
            o.problem, o.alloc_u = p, res.u
            o.alloc_status, o.alloc_call_ns = str(res.status), res.solve_ns
            o.alloc_compute_ns = int(res.compute_ns)
            o.alloc_iter, o.alloc_flops = res.iterations, res.flops
            o.alloc_flops_exact = res.flops_exact
        return o


def _ref_blocks(ref: ReferenceGenerator) -> tuple[dict, dict, dict, dict]:
    params = {P_YAW: ref.yaw._p, P_US: ref.understeer._p, P_DS: ref.speed._p}
    states = {X_YAW: ref.yaw.state, X_US: ref.understeer.state, X_DS: ref.speed.state}
    owners = {P_YAW: (ref.yaw, "_p"), P_US: (ref.understeer, "_p"), P_DS: (ref.speed, "_p")}
    sowners = {X_YAW: (ref.yaw, "state"), X_US: (ref.understeer, "state"),
               X_DS: (ref.speed, "state")}
    return params, states, owners, sowners


class ProposedVSC(_Controller):
    """The seed's Chapter 5 controller with any allocator."""

    name = "proposed"
    kind = K_PROPOSED

    def __init__(self, allocator: Allocator, nominal: vp.NominalVehicle, blocks: dict,
                 alloc_params: AllocationParams | None = None, dt: float = 1e-3,
                 mu_source: str = "true", powertrain: str = "hybrid") -> None:
        if mu_source not in ("true", "estimated"):
            raise ValueError(f"mu_source: must be 'true' or 'estimated', got {mu_source!r}")
        self.powertrain = powertrain
        self.allocator = allocator
        self.nominal = nominal
        self.dt = dt
        self.mu_source = mu_source
        self.ref = ReferenceGenerator(blocks["reference"], blocks["desired_speed"], nominal, dt=dt)
        self.speed = SpeedSMC(blocks["speed_smc"], nominal, dt)
        self.yaw = YawSMC(blocks["yaw_smc"], nominal, dt)
        self.slip = SlipController(blocks["slip_smc"], nominal, dt)
        self.observer = ForceObserver(blocks["observer"], nominal, dt)
        self.dist = TorqueDistributor(blocks["distributor"], dt)
        self.ap = alloc_params or load_allocation_params()
        self.step_alloc = sa = AllocationStep(self.ap, nominal.a, nominal.b, nominal.track)
        # Section 3.2.5: friction per wheel from the observed force (Fig 40), every
        # ``mu_period`` steps (the inversion costs ~0.1 ms; chosen: 20 ms)
        self.mu_period = 20
        self.mu_est = None
        params, states, owners, sowners = _ref_blocks(self.ref)
        if mu_source == "estimated":
            from vsc.observer import FrictionEstimator, tire_force_fn

            self.mu_est = est = FrictionEstimator(blocks["mu_estimator"], tire_force_fn())
            params.update({P_MUE: est.p, P_MUEG: est.mu_grid, P_MUET: est.tire_table})
            states[X_MUE] = est.x
            owners[P_MUE] = (est, "p")
            sowners[X_MUE] = (est, "x")
        params.update({
            P_MISC: self._misc({M_DT: dt, M_ADAPT: 1.0, M_SFLOOR: float(self.ap.s_floor),
                                M_RW: float(nominal.r_w),
                                M_KLTR: 2.0 * nominal.h_cg / (nominal.track * nominal.m0
                                                              * nominal.g),
                                M_LTRMAX: float(self.ap.ltr_max),
                                M_WROLL: float(self.ap.w_roll),
                                M_WSPLIT: float(self.ap.w_split),
                                M_MUPER: float(self.mu_period),
                                M_MUEST: 1.0 if mu_source == "estimated" else 0.0,
                                M_HUB: 1.0 if powertrain == "hub" else 0.0}),
            P_SPD: self.speed._p, P_YWS: self.yaw._p, P_SLIP: self.slip._p,
            P_OBS: self.observer._p, P_DIST: self.dist._p, P_XW: sa.xw, P_YW: sa.yw,
            P_MUG: sa.mu_grid, P_ALG: sa.alpha_grid, P_SBT: sa.table,
            P_TIRE: tire.surface_table()})
        states.update({X_SPD: self.speed.state, X_YWS: self.yaw.state, X_SLIP: self.slip.state,
                       X_OBS: self.observer.state, X_DIST: self.dist.state,
                       X_COEF: np.zeros((4, tire.NCOEF)), X_MUC: np.full(4, -1.0),
                       X_UPREV: np.zeros(4), X_FLAGS: np.zeros(4), X_FXHAT: np.zeros(4),
                       X_MUHAT: np.ones(4), X_INP: np.zeros(N_IN), X_SCR: np.zeros(N_SCR)})
        owners.update({P_SPD: (self.speed, "_p"), P_YWS: (self.yaw, "_p"),
                       P_SLIP: (self.slip, "_p"), P_OBS: (self.observer, "_p"),
                       P_DIST: (self.dist, "_p")})
        sowners.update({X_SPD: (self.speed, "state"), X_YWS: (self.yaw, "state"),
                        X_SLIP: (self.slip, "state"), X_OBS: (self.observer, "state"),
                        X_DIST: (self.dist, "state")})
        self._pack(params, states, owners, sowners)
        # the packed problem: weights and ud = 0 preset (B, v and the bounds written per step)
        m = 4 if self.ap.w_split > 0.0 else (3 if self.ap.roll_row else 2)
        wv = sa.Wv_split if m == 4 else sa.Wv
        if m == 3:  # the roll row's weight is written per step (0 while under ltr_max)
            wv = np.zeros((3, 3))
            wv[:2, :2] = sa.Wv
        ub = np.ones(4)
        self.data = AllocationProblem(np.ones((m, 4)), np.zeros(m), wv, sa.Wu, -ub,
                                      ub).data.copy()


class NoVSC(_Controller):
    """No stability control: pedals to powertrain (Eq 60 for hybrid, blended with the friction
    brakes) and brakes, with the production ABS and TCS (:mod:`vsc.abs_tcs`)."""

    name = "none"
    kind = K_NONE

    @property
    def _bp(self) -> np.ndarray:
        """The packed brake pedal (:meth:`BrakePedal.packed`), live in ``P``."""
        return host_view(self.P, self.PO, P_BP)

    def __init__(self, nominal: vp.NominalVehicle, blocks: dict, powertrain: str,
                 brake_pedal: BrakePedal | None = None, dt: float = 1e-3) -> None:
        self._setup_pedals(nominal, blocks, powertrain, brake_pedal, dt)
        self._pack(*self._pedal_blocks(self._misc({M_DT: dt, M_HYBRID: self._hybrid,
                                                   M_HUB: self._hub})))
        self.data = np.zeros(4)

    def _setup_pedals(self, nominal: vp.NominalVehicle, blocks: dict, powertrain: str,
                      brake_pedal: BrakePedal | None, dt: float) -> None:
        self.powertrain = powertrain
        # the hub car's pedals work as the hybrid's, on an "axle motor" that is the axle's two
        # wheel motors alike (ratio 2 from its torque to the axle's wheels)
        self._hybrid = 1.0 if powertrain in ("hybrid", "hub") else 0.0
        self._hub = 1.0 if powertrain == "hub" else 0.0
        ds = blocks["desired_speed"]
        dist = blocks["distributor"]
        i_f, i_r = (2.0, 2.0) if powertrain == "hub" else (dist.i_f, dist.i_r)
        self.bp = brake_pedal or BrakePedal(
            ds.f_brake_max, ds.brake_linear, nominal.r_w,
            blend=BLEND_MODES[blocks["stock"].brake_blend], i_f=i_f, i_r=i_r)
        self.slip_limits = AbsTcs(blocks["abs_tcs"], dt)
        # the reference is computed for logging only: the nominal Eq 4-5 target (the
        # Section 5.3.2 understeer adaptation belongs to the proposed VSC)
        self.ref = ReferenceGenerator(blocks["reference"], blocks["desired_speed"], nominal, dt=dt,
                                      adapt=False)

    def _pedal_blocks(self, misc: np.ndarray) -> tuple[dict, dict, dict, dict]:
        params, states, owners, sowners = _ref_blocks(self.ref)
        sl = self.slip_limits
        params.update({P_MISC: misc, P_BP: self.bp.packed(), P_AT: sl.p})
        states.update({X_ABS: sl.x_abs, X_TCS: sl.x_tcs, X_OUT3: np.zeros(3),
                       X_SCR: np.zeros(N_SCR),  # (hub: the TCS's wheel brakes, _driver_pedals)
                       X_FLAGS: np.zeros(4), X_INT: np.ones(1)})
        owners[P_AT] = (sl, "p")
        sowners.update({X_ABS: (sl, "x_abs"), X_TCS: (sl, "x_tcs")})
        return params, states, owners, sowners


class StockVSC(NoVSC):
    """Brake-only fuzzy VSC (Fuzzy1 or Fuzzy2) with the wheel-selection allocator."""

    def __init__(self, kind: str, allocator: Allocator, nominal: vp.NominalVehicle, blocks: dict,
                 powertrain: str, brake_pedal: BrakePedal | None = None, dt: float = 1e-3,
                 active_moment: float = 50.0, t_brake_max: float = 3500.0) -> None:
        if kind not in ("fuzzy1", "fuzzy2"):
            raise ValueError(f"StockVSC: kind must be fuzzy1 or fuzzy2, got {kind!r}")
        self._setup_pedals(nominal, blocks, powertrain, brake_pedal, dt)
        self.name = kind
        self.kind = K_FUZZY1 if kind == "fuzzy1" else K_FUZZY2
        self.fuzzy = Fuzzy1(blocks["fuzzy"]) if kind == "fuzzy1" else Fuzzy2(blocks["fuzzy"])
        self.allocator = allocator
        self.intervention = TorqueIntervention(blocks["stock"], dt)
        self.nominal = nominal
        self.dt = dt
        self.active_moment = active_moment
        self.t_brake_max = t_brake_max  # N m per wheel, chosen (the distributor's ceiling)
        misc = self._misc({M_DT: dt, M_HYBRID: self._hybrid, M_ACTM: active_moment,
                           M_TBMAX: t_brake_max, M_RW: nominal.r_w, M_HUB: self._hub})
        params, states, owners, sowners = self._pedal_blocks(misc)
        params.update({P_FZ: self.fuzzy.p, P_FZS: self.fuzzy.z, P_INT: self.intervention._p})
        states[X_INT] = self.intervention.state
        owners[P_INT] = (self.intervention, "_p")
        sowners[X_INT] = (self.intervention, "state")
        self._pack(params, states, owners, sowners)
        rw, h = nominal.r_w, nominal.track / 2
        # wheel torques u (drive positive) -> net force and yaw moment (ISO: -y_i Fx_i)
        self.B = np.array([[1 / rw] * 4, [-h / rw, h / rw, -h / rw, h / rw]])
        self.Wv = np.diag([1e-8, 1e-4])  # yaw moment far above force (Eq 94 spirit); chosen
        self.Wu = np.eye(4) * 1e-9  # tiny effort weight: brake exactly what the moment needs
        # brake only; the lower bound is the ABS capacity of each step
        self.data = AllocationProblem(self.B, np.zeros(2), self.Wv, self.Wu, -np.ones(4),
                                      np.zeros(4)).data.copy()


def nominal_from(vehicle: dict) -> vp.NominalVehicle:
    """The controller's vehicle model from a plain dict of the plant's numbers (the loop
    passes them: vsc does not read the plant's parameters itself)."""
    base = vp.load(vp.NominalVehicle)
    return dataclasses.replace(base, **{k: v for k, v in vehicle.items()
                                        if k in {f.name for f in dataclasses.fields(base)}})
