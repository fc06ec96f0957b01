"""The stability controllers, composed from the blocks of ``vsc/`` and an allocator.

Every controller has ``reset(inp)`` and ``step(inp) -> ControlOutput``. ``inp`` is a flat
float array in the layout of :data:`INPUTS` (what the seed's controller measures or
estimates: yaw rate, accelerations, wheel speeds, slips, slip angles, wheel loads, friction,
plus the motors' torque envelope at their present speed and the driver's pedals and
steering), filled by the closed loop from the plant's measurements. Controllers never see
the plant itself.

- :class:`ProposedVSC` (Chapter 5): reference generator (Eq 4, 5, 7, 63) -> high-level SMC
  (Eq 64-84) -> allocation of wheel slips by any registered allocator (Eq 85-95) -> slip
  SMC with force compensation (Eq 111, observer Eq 58-59) -> torque distributor (Eq 112-114).
- :class:`StockVSC` (Sections 2.3, 2.4, 4.2): Fuzzy1 or Fuzzy2 gives a corrective yaw
  moment; the ``wheel_select`` allocator turns it into a brake torque on the chosen wheel
  (allocation in brake-torque space: ``B`` maps wheel torques to net force and yaw moment);
  the driver's pedals drive the engine (conventional) or, by Eq 60, the motors (hybrid, the
  brake pedal blended: motors up to their regenerative envelope, friction the rest), with the
  torque intervention of Section 2.4 cutting tractive torque while |beta| > Eq 7; the
  production ABS and TCS (vsc/abs_tcs.py) limit the wheel slips.
- :class:`NoVSC`: the driver's pedals straight to the powertrain and the brakes (with the same
  blending, ABS and TCS).

Reference: every controller computes the nominal Eq 4/5 target; only the proposed VSC raises
its understeer coefficient while |beta| > Eq 7 (Section 5.3.2), and only in its own internal
target. The KPIs of every controller are measured against the nominal target the loop
computes (experiments/loop.py ``KpiReference``), so they compare.

Fallback rule (allocation): a call whose status is ``failed`` or ``infeasible`` is replaced
by the previous step's allocation clipped into the new bounds (zero slip on the first call),
and counted in ``fallback``; ``max_iter`` keeps the returned, feasible iterate (counted in the
status column, not as a fallback). The integrators of the high-level SMC are held while the
allocation falls back.

Activation (``vsc_active``): the proposed VSC runs the car throughout (it is the speed and yaw
controller, so it is always on); the stock VSC is active while its corrective moment exceeds
``active_moment`` or its torque intervention is cutting; ``none`` never. The KPI window is
decided by the loop from the maneuver, identical for every controller (see experiments/loop).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from allocators import AllocationContext, AllocationProblem, Allocator, Status
from plant import tire
from vsc import params as vp
from vsc.abs_tcs import AbsTcs, abs_kernel, regen_latch_kernel, tcs_brake_kernel, tcs_kernel
from vsc.allocation_step import AllocationParams, AllocationStep, load_allocation_params
from vsc.distributor import TorqueDistributor
from vsc.fuzzy import Fuzzy1, Fuzzy2
from vsc.observer import ForceObserver
from vsc.reference import ReferenceGenerator
from vsc.sliding_mode import SpeedSMC, YawSMC
from vsc.slip_control import SlipController
from vsc.stock import (
    BLEND_MODES,
    TorqueIntervention,
    blend_kernel,
    hybrid_motor_torque_kernel,
)

W4 = ("fl", "fr", "rl", "rr")
INPUTS: tuple[str, ...] = (
    ("vx", "vy", "r", "ax", "ay", "beta", "delta", "delta_sw", "p")
    + tuple(f"omega_{w}" for w in W4) + tuple(f"s_{w}" for w in W4)
    + tuple(f"alpha_{w}" for w in W4) + tuple(f"V_{w}" for w in W4)
    + tuple(f"Fz_{w}" for w in W4) + tuple(f"mu_{w}" for w in W4)
    + tuple(f"T_hs_{w}" for w in W4) + tuple(f"T_b_{w}" for w in W4)
    + ("t_em_min_f", "t_em_max_f", "t_em_min_r", "t_em_max_r", "omega_em_f", "omega_em_r",
       "t_eng_max", "eng_ratio", "accel", "brake", "v_target")
)
IX = {n: i for i, n in enumerate(INPUTS)}
I_VX, I_VY, I_R, I_AX, I_AY, I_BETA, I_DELTA, I_DSW, I_P = range(9)
I_OM, I_S, I_AL, I_V, I_FZ, I_MU, I_THS, I_TB = (IX[f"{n}_fl"] for n in
                                                 ("omega", "s", "alpha", "V", "Fz", "mu",
                                                  "T_hs", "T_b"))
I_TMINF, I_TMAXF, I_TMINR, I_TMAXR, I_WEMF, I_WEMR, I_TENGMAX, I_ERAT, I_ACC, I_BRK, I_VTGT = (
    IX[n] for n in ("t_em_min_f", "t_em_max_f", "t_em_min_r", "t_em_max_r", "omega_em_f",
                    "omega_em_r", "t_eng_max", "eng_ratio", "accel", "brake", "v_target"))


def _reference(ref: ReferenceGenerator, inp: np.ndarray) -> tuple[float, float, float, float]:
    """(r_des, rdot_des, vx_des, beta_max). The desired speed is the driver's: Eq 63 from the
    pedals while a pedal profile drives, and the speed the driver holds (``v_target``, finite)
    while the speed driver does; Eq 63 then restarts from it when the pedal profile begins."""
    mu_mean = 0.25 * (inp[I_MU] + inp[I_MU + 1] + inp[I_MU + 2] + inp[I_MU + 3])
    r_des, rdot, vx_des, beta_lim, _ = ref.step(
        float(inp[I_DELTA]), float(inp[I_VX]), float(mu_mean), float(inp[I_BETA]),
        float(inp[I_ACC]), float(inp[I_BRK]))
    v_t = float(inp[I_VTGT])
    if math.isfinite(v_t):
        ref.speed.reset(v_t)
        vx_des = v_t
    return r_des, rdot, vx_des, beta_lim
N_IN = len(INPUTS)


@dataclass
class ControlOutput:
    """Commands for the plant and what the loop logs about this step."""

    T_em_f: float = 0.0
    T_em_r: float = 0.0
    T_ehb: np.ndarray = field(default_factory=lambda: np.zeros(4))
    T_eng: float = 0.0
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
    alloc_ns: int = 0
    alloc_iter: int = 0
    alloc_flops: int = 0
    alloc_flops_exact: bool = True
    alloc_fallback: bool = False


@dataclass(frozen=True)
class BrakePedal:
    """Driver brake pedal to friction brakes (and, hybrid, the motors) for ``none`` and stock.

    The total brake force follows the same progressive pedal map as the desired speed of Eq 63
    (Fig 46b: ``F = f_max (l b + (1 - l) b^2)``), so the deceleration a pedal asks for is the one
    the reference generator expects; it is split front/rear by a fixed balance (chosen: 60/40,
    typical of an SUV). On the hybrid car the motors take part of it (``blend``: a
    :data:`vsc.stock.BLEND_MODES` code; ``i_f``, ``i_r``: motor-to-wheel ratios). The wheel slip
    is then limited by the production ABS of :mod:`vsc.abs_tcs`. ``ideal_cap`` = 1 restores
    the former "ideal ABS" (each wheel's demand capped at ``mu Fz r_w``; off by default: the cap
    sits at or above the pure-slip peak and lets wheels lock under combined slip).
    """

    f_max: float  # N, full-pedal total brake force (vsc.toml [desired_speed] f_brake_max)
    linear: float  # share of the linear term (vsc.toml [desired_speed] brake_linear)
    r_w: float  # m, rolling radius
    front_share: float = 0.6
    ideal_cap: float = 0.0
    blend: float = 2.0  # vsc.stock.BLEND_MODES["envelope"]
    i_f: float = 1.0
    i_r: float = 1.0

    def packed(self) -> np.ndarray:
        return np.array([self.f_max, self.linear, self.r_w, self.front_share, self.ideal_cap,
                         self.blend, self.i_f, self.i_r])


class ProposedVSC:
    """The seed's Chapter 5 controller with any allocator."""

    name = "proposed"

    def __init__(self, allocator: Allocator, nominal: vp.NominalVehicle, blocks: dict,
                 alloc_params: AllocationParams | None = None, dt: float = 1e-3,
                 mu_source: str = "true") -> None:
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
        self.step_alloc = AllocationStep(self.ap, nominal.a, nominal.b, nominal.track)
        self._u_prev = np.zeros(4)
        self._hold = False
        self._coef = np.zeros((4, tire.NCOEF))
        self._mu_cached = np.full(4, -1.0)
        if mu_source not in ("true", "estimated"):
            raise ValueError(f"mu_source: must be 'true' or 'estimated', got {mu_source!r}")
        # Section 3.2.5: friction per wheel from the observed force (Fig 40), every
        # ``mu_period`` steps (the inversion costs ~0.1 ms; chosen: 20 ms)
        self.mu_period = 20
        self.mu_est = None
        if mu_source == "estimated":
            from vsc.observer import FrictionEstimator, tire_force_fn

            self.mu_est = FrictionEstimator(blocks["mu_estimator"], tire_force_fn())
        self._mu_hat = np.ones(4)
        self._k = 0
        self._fx_hat = np.zeros(4)

    def reset(self, inp: np.ndarray) -> None:
        self.ref.reset(float(inp[I_VX]))
        self.speed.reset()
        self.yaw.reset()
        self.slip.reset()
        self.observer.reset(omega=inp[I_OM:I_OM + 4].copy())
        self.dist.reset()
        self._warm_up(inp)
        self.allocator.reset()
        self._u_prev[:] = 0.0
        self._hold = False
        self._k = 0
        if self.mu_est is not None:
            self.mu_est.reset()
            self._mu_hat = np.array(self.mu_est.mu_hat, dtype=float)

    def _warm_up(self, inp: np.ndarray) -> None:
        """One untimed solve of the first step's problem, so a run's first logged solve time
        measures the solver, not numba's cache loading or a solver's first set-up."""
        mu = np.ascontiguousarray(inp[I_MU:I_MU + 4])
        s0 = np.ascontiguousarray(inp[I_S:I_S + 4])
        alpha = np.ascontiguousarray(inp[I_AL:I_AL + 4])
        B, v0 = self.step_alloc.terms(s0, alpha, np.ascontiguousarray(inp[I_FZ:I_FZ + 4]),
                                      self._coefficients(mu), float(inp[I_DELTA]))
        ub = self.step_alloc.bounds(mu, alpha)
        self.allocator.allocate(AllocationProblem(B, -v0 + B @ s0, self.step_alloc.Wv,
                                                  self.step_alloc.Wu, -ub, ub))

    def _coefficients(self, mu: np.ndarray) -> np.ndarray:
        if not np.array_equal(mu, self._mu_cached):
            self._coef = tire.coefficients(mu)
            self._mu_cached = mu.copy()
        return self._coef

    def step(self, inp: np.ndarray) -> ControlOutput:
        vx = float(inp[I_VX])
        if self.mu_est is not None:  # mu_source = "estimated": replace the true mu
            if self._k % self.mu_period == 0:
                mh, _conf = self.mu_est.update(self._fx_hat, inp[I_S:I_S + 4],
                                               inp[I_AL:I_AL + 4], inp[I_FZ:I_FZ + 4],
                                               inp[I_V:I_V + 4], self.mu_period * self.dt)
                self._mu_hat = np.array(mh, dtype=float)
            inp = inp.copy()
            inp[I_MU:I_MU + 4] = self._mu_hat
        self._k += 1
        mu = inp[I_MU:I_MU + 4]
        r_des, _rdot, vx_des, beta_lim = _reference(self.ref, inp)
        fx_des = self.speed.step(vx, vx_des, hold=self._hold)  # Eq 83
        mz_des = self.yaw.step(float(inp[I_R]), r_des, hold=self._hold)  # Eq 84
        # allocation (Eq 85-95)
        s0 = inp[I_S:I_S + 4]
        alpha = inp[I_AL:I_AL + 4]
        fz = inp[I_FZ:I_FZ + 4]
        coef = self._coefficients(np.ascontiguousarray(mu))
        B, v0 = self.step_alloc.terms(np.ascontiguousarray(s0), np.ascontiguousarray(alpha),
                                      np.ascontiguousarray(fz), coef, float(inp[I_DELTA]))
        ub = self.step_alloc.bounds(mu, alpha)
        v = np.array([fx_des, mz_des]) - v0 + B @ s0
        if self.ap.w_split > 0.0:
            Bs, vs = self.step_alloc.split_rows(np.ascontiguousarray(s0), np.ascontiguousarray(alpha),
                                                np.ascontiguousarray(fz), coef, B, v)
            p = AllocationProblem(Bs, vs, self.step_alloc.Wv_split, self.step_alloc.Wu, -ub, ub)
        else:
            p = AllocationProblem(B, v, self.step_alloc.Wv, self.step_alloc.Wu, -ub, ub)
        res = self.allocator.allocate(p)
        fallback = res.status in (Status.FAILED, Status.INFEASIBLE)
        u = np.clip(self._u_prev, -ub, ub) if fallback else res.u
        self._hold = fallback
        self._u_prev = u
        # slip control (Eq 111) with the observed forces (Eq 58-59)
        fx_hat = self.observer.step(inp[I_OM:I_OM + 4], inp[I_THS:I_THS + 4], inp[I_TB:I_TB + 4])
        self._fx_hat = fx_hat
        t_des = self.slip.step(u, inp[I_OM:I_OM + 4], inp[I_V:I_V + 4], fx_hat)
        # motor/EHB split (Eq 112-114)
        t_f, t_r, t_ehb = self.dist.step(t_des, float(inp[I_TMINF]), float(inp[I_TMAXF]),
                                         float(inp[I_TMINR]), float(inp[I_TMAXR]),
                                         float(inp[I_WEMF]), float(inp[I_WEMR]))
        return ControlOutput(
            T_em_f=t_f, T_em_r=t_r, T_ehb=t_ehb, r_des=r_des, vx_des=vx_des, beta_max=beta_lim,
            vsc_active=True, s_des=u.copy(), slip_bound=ub, Fx_des=fx_des, Mz_des=mz_des,
            problem=p, alloc_u=res.u, alloc_status=str(res.status), alloc_ns=res.solve_ns,
            alloc_iter=res.iterations, alloc_flops=res.flops, alloc_flops_exact=res.flops_exact,
            alloc_fallback=fallback)


@njit(cache=True)
def pedal_brakes_kernel(brake: float, bp: np.ndarray, mu: np.ndarray, fz: np.ndarray,
                        out: np.ndarray) -> None:
    """Brake pedal to the four brake-torque demands (:class:`BrakePedal`, packed), callable
    from numba. ``mu``, ``fz``: per-wheel friction and load for the optional ideal cap."""
    b = min(max(brake, 0.0), 1.0)
    f = bp[0] * (bp[1] * b + (1.0 - bp[1]) * b * b)  # Fig 46b, as Eq 63
    tf = 0.5 * bp[3] * f * bp[2]
    tr = 0.5 * (1.0 - bp[3]) * f * bp[2]
    out[0] = tf
    out[1] = tf
    out[2] = tr
    out[3] = tr
    if bp[4] != 0.0:
        for i in range(4):
            cap = mu[i] * max(fz[i], 0.0) * bp[2]
            if out[i] > cap:
                out[i] = cap


@njit(cache=True)
def driver_kernel(acc: float, brk: float, tract_gain: float, hybrid: bool, bp: np.ndarray,
                  p_at: np.ndarray, x_abs: np.ndarray, x_tcs: np.ndarray, inp: np.ndarray,
                  fric: np.ndarray, out3: np.ndarray) -> None:
    """The driver's pedals to the powertrain and the friction-brake demand (before the ABS),
    for ``none`` and the stock VSC. ``out3`` = [T_em_f, T_em_r, T_eng]; ``fric``: friction
    torques [N m]. ``tract_gain``: the Section 2.4 intervention; the TCS (vsc.abs_tcs) cuts each
    driven axle's tractive torque by its own gain."""
    pedal_brakes_kernel(brk, bp, inp[I_MU:I_MU + 4], inp[I_FZ:I_FZ + 4], fric)
    # the TCS works in the wheel's frame: the driver's request and the half-shaft torques at
    # each driven axle's wheels (the engine's ratio in the engaged gear, the motors' i_f, i_r)
    demand = np.zeros(2)
    measured = np.zeros(2)
    gain = np.ones(2)
    tcs_b = np.zeros(2)
    if hybrid:
        demand[0] = max(acc * tract_gain * inp[I_TMAXF], 0.0) * bp[6]
        demand[1] = max(acc * tract_gain * inp[I_TMAXR], 0.0) * bp[7]
        measured[1] = inp[I_THS + 2] + inp[I_THS + 3]
    else:
        demand[0] = max(acc * tract_gain * inp[I_TENGMAX], 0.0) * inp[I_ERAT]
    measured[0] = inp[I_THS] + inp[I_THS + 1]
    tcs_kernel(p_at, x_tcs, inp[I_S:I_S + 4], inp[I_V:I_V + 4], demand, measured, gain, tcs_b)
    if hybrid:
        # Eq 60's accelerator part; the brake part blended with the friction brakes
        regen_latch_kernel(p_at, x_abs, brk, inp[I_S:I_S + 4], inp[I_V:I_V + 4])
        blend_kernel(bp[5], brk, fric, inp[I_TMINF], inp[I_TMINR], bp[6], bp[7], x_abs[8:10],
                     fric, out3)
        out3[0] = hybrid_motor_torque_kernel(acc * tract_gain * gain[0], 0.0, inp[I_TMAXF],
                                             inp[I_TMINF]) + out3[0]
        out3[1] = hybrid_motor_torque_kernel(acc * tract_gain * gain[1], 0.0, inp[I_TMAXR],
                                             inp[I_TMINR]) + out3[1]
        out3[2] = 0.0
    else:
        out3[0] = 0.0
        out3[1] = 0.0
        out3[2] = acc * tract_gain * gain[0] * inp[I_TENGMAX]  # FWD: the front axle's TCS
    for i in range(4):
        fric[i] += tcs_b[i // 2]
    tcs_brake_kernel(p_at, inp[I_S:I_S + 4], inp[I_V:I_V + 4], fric)


class NoVSC:
    """No stability control: pedals to powertrain (Eq 60 for hybrid, blended with the friction
    brakes) and brakes, with the production ABS and TCS (:mod:`vsc.abs_tcs`)."""

    name = "none"

    def __init__(self, nominal: vp.NominalVehicle, blocks: dict, powertrain: str,
                 brake_pedal: BrakePedal | None = None, dt: float = 1e-3) -> None:
        self.powertrain = powertrain
        ds = blocks["desired_speed"]
        dist = blocks["distributor"]
        self.bp = brake_pedal or BrakePedal(
            ds.f_brake_max, ds.brake_linear, nominal.r_w,
            blend=BLEND_MODES[blocks["stock"].brake_blend], i_f=dist.i_f, i_r=dist.i_r)
        self._bp = self.bp.packed()
        self.slip_limits = AbsTcs(blocks["abs_tcs"], dt)
        self._out3 = np.zeros(3)
        # the reference is computed for logging only: the nominal Eq 4-5 target (the
        # Section 5.3.2 understeer adaptation belongs to the proposed VSC)
        self.ref = ReferenceGenerator(blocks["reference"], blocks["desired_speed"], nominal, dt=dt,
                                      adapt=False)

    def reset(self, inp: np.ndarray) -> None:
        self.ref.reset(float(inp[I_VX]))
        self.slip_limits.reset()

    def _driver(self, inp: np.ndarray, out: ControlOutput, tract_gain: float = 1.0) -> None:
        sl = self.slip_limits
        driver_kernel(float(inp[I_ACC]), float(inp[I_BRK]), tract_gain,
                      self.powertrain == "hybrid", self._bp, sl.p, sl.x_abs, sl.x_tcs, inp,
                      out.T_ehb, self._out3)
        out.T_em_f, out.T_em_r, out.T_eng = (float(v) for v in self._out3)

    def _abs(self, inp: np.ndarray, out: ControlOutput) -> None:
        """The ABS over the whole friction torque of each wheel (driver and VSC)."""
        sl = self.slip_limits
        abs_kernel(sl.p, sl.x_abs, out.T_ehb, inp[I_S:I_S + 4], inp[I_TB:I_TB + 4],
                   inp[I_V:I_V + 4], out.T_ehb)

    def step(self, inp: np.ndarray) -> ControlOutput:
        r_des, _, vx_des, beta_lim = _reference(self.ref, inp)
        out = ControlOutput(r_des=r_des, vx_des=vx_des, beta_max=beta_lim)
        self._driver(inp, out)
        self._abs(inp, out)
        return out


class StockVSC(NoVSC):
    """Brake-only fuzzy VSC (Fuzzy1 or Fuzzy2) with the wheel-selection allocator."""

    def __init__(self, kind: str, allocator: Allocator, nominal: vp.NominalVehicle, blocks: dict,
                 powertrain: str, brake_pedal: BrakePedal | None = None, dt: float = 1e-3,
                 active_moment: float = 50.0, t_brake_max: float = 3500.0) -> None:
        super().__init__(nominal, blocks, powertrain, brake_pedal, dt)
        if kind not in ("fuzzy1", "fuzzy2"):
            raise ValueError(f"StockVSC: kind must be fuzzy1 or fuzzy2, got {kind!r}")
        self.name = kind
        self.kind = kind
        self.fuzzy = Fuzzy1(blocks["fuzzy"]) if kind == "fuzzy1" else Fuzzy2(blocks["fuzzy"])
        self.allocator = allocator
        self.intervention = TorqueIntervention(blocks["stock"], dt)
        self.nominal = nominal
        self.dt = dt
        self.active_moment = active_moment
        self.t_brake_max = t_brake_max  # N m per wheel, chosen (the distributor's ceiling)
        rw, h = nominal.r_w, nominal.track / 2
        # wheel torques u (drive positive) -> net force and yaw moment (ISO: -y_i Fx_i)
        self.B = np.array([[1 / rw] * 4, [-h / rw, h / rw, -h / rw, h / rw]])
        self.Wv = np.diag([1e-8, 1e-4])  # yaw moment far above force (Eq 94 spirit); chosen
        self.Wu = np.eye(4) * 1e-9  # tiny effort weight: brake exactly what the moment needs
        self.ub = np.zeros(4)  # brake only; the lower bound is the ABS capacity of each step
        self._e_prev = 0.0

    def reset(self, inp: np.ndarray) -> None:
        super().reset(inp)
        self.fuzzy.reset()
        self.intervention.reset()
        self._warm_up()
        self.allocator.reset()
        self._e_prev = 0.0
        self._first = True

    def _warm_up(self) -> None:
        """One untimed solve before the run (as the proposed VSC does), so that numba's
        compilation or cache loading is not the first logged call nor a deadline miss."""
        ctx = AllocationContext(turn=1, oversteer=True, delta=0.0)
        self.allocator.allocate(AllocationProblem(self.B, np.array([0.0, 1.0]), self.Wv, self.Wu,
                                                  -np.ones(4), self.ub, None, ctx))

    def step(self, inp: np.ndarray) -> ControlOutput:
        r = float(inp[I_R])
        beta = float(inp[I_BETA])
        r_des, _rdot, vx_des, beta_lim = _reference(self.ref, inp)
        e = r_des - r
        e_dot = 0.0 if self._first else (e - self._e_prev) / self.dt
        self._first = False
        self._e_prev = e
        turn_dir = 1.0 if (r_des if abs(r_des) > 1e-3 else float(inp[I_DELTA])) >= 0.0 else -1.0
        m_corr = (self.fuzzy.step(e, e_dot) if self.kind == "fuzzy1"
                  else self.fuzzy.step(e, beta, turn_dir))
        out = ControlOutput(r_des=r_des, vx_des=vx_des, beta_max=beta_lim)
        # torque intervention on the driver's tractive request (Section 2.4 / Eq 60)
        self.intervention.step(1.0, beta, beta_lim)
        self._driver(inp, out, tract_gain=self.intervention.gain)
        turn = r_des if abs(r_des) > 1e-3 else float(inp[I_DELTA])
        tsign = 0 if abs(turn) < 1e-4 else (1 if turn > 0 else -1)
        active = abs(m_corr) > self.active_moment and tsign != 0
        if active:
            ctx = AllocationContext(turn=tsign, oversteer=bool(m_corr * tsign < 0),
                                    delta=float(inp[I_DELTA]))
            # the allocation's bound: a wheel's friction capacity mu Fz r_w (chosen); the
            # production ABS (vsc.abs_tcs) then regulates the slip of the wheel's total torque
            cap = inp[I_MU:I_MU + 4] * np.maximum(inp[I_FZ:I_FZ + 4], 0.0) * self.nominal.r_w
            lb = -np.maximum(np.minimum(cap, self.t_brake_max) - out.T_ehb, 0.0)
            p = AllocationProblem(self.B, np.array([0.0, m_corr]), self.Wv, self.Wu, lb,
                                  self.ub, None, ctx)
            res = self.allocator.allocate(p)
            fallback = res.status in (Status.FAILED, Status.INFEASIBLE)
            u = np.zeros(4) if fallback else res.u
            out.T_ehb = out.T_ehb + np.maximum(-u, 0.0)  # corrective torques on top
            out.problem, out.alloc_u = p, res.u
            out.alloc_status, out.alloc_ns = str(res.status), res.solve_ns
            out.alloc_iter, out.alloc_flops, out.alloc_fallback = (res.iterations, res.flops,
                                                                   fallback)
            out.alloc_flops_exact = res.flops_exact
        self._abs(inp, out)
        out.vsc_active = bool(active or self.intervention.active)
        out.Mz_des = m_corr
        return out


def nominal_from(vehicle: dict) -> vp.NominalVehicle:
    """The controller's vehicle model from a plain dict of the plant's numbers (the loop
    passes them: vsc does not read the plant's parameters itself)."""
    base = vp.load(vp.NominalVehicle)
    return dataclasses.replace(base, **{k: v for k, v in vehicle.items()
                                        if k in {f.name for f in dataclasses.fields(base)}})
