"""The simulated vehicle (the seed's EcoDYN): body + powertrain + brakes, fixed-step RK4.

``Vehicle(params, powertrain="hybrid"|"conventional"|"ideal"|"hub")``; ``reset(speed=...)``;
``step(commands) -> Measurements`` advances one 1 ms control step (zero-order hold on the
commands), all inside one njit call.

Compiled callers: :func:`plant_step` ``(t, P, S, cmd, y) -> None`` is the whole step as one
``@njit`` kernel on two flat float64 arrays, ``P, S = Vehicle.kernel_arrays()`` (the live
arrays ``step_array`` advances). ``P`` (parameters, read-only in the step): header
``P[KP_MODE]`` powertrain (0 hybrid, 1 conventional, 2 ideal, 3 hub), ``P[KP_DT]`` dt,
``P[KP_NSUB]``/``P[KP_NEHB]`` sub-steps, ``P[KP_RATIO]`` steering ratio, ``P[KP_DMAX]``
road-wheel limit, ``P[KP_SCHEME]`` 0 rk4 / 1 etd / 2 etd3, ``P[KP_NFB]`` fallback sub-steps,
``P[KP_COEF]`` index of the tire rows (4 x ``tire.NCOEF``), ``P[KP_PHI]`` index of the
shaft matrices (2 x ``N_PHI``), ``P[KP_OFFS + b]`` index of parameter block ``b``
(``PARAM_BLOCKS`` order, ``pack()`` of each; one more entry: their end); the blocks start
at ``KP_HEAD = 24``. ``S`` (state and workspace): ``S[KS_X:KS_X+NX]`` the state
(``STATE_NAMES``; gear and shift timer as floats), then ``KS_U`` processed commands,
``KS_AUX`` body auxiliaries, ``KS_SC`` scratch, ``KS_WK`` work rows; ``N_KS`` values in all.
``y`` (``N_OUT``) receives the measurements. No allocation, no Python objects.

Integration (``[integration]`` of vehicle.toml; issue 14): schemes ``"etd3"`` (default),
``"etd"`` and ``"rk4"``, the EHB first by its own RK4 steps, the battery by the trapezoidal
rule over the step: :mod:`plant.integrators`. The right-hand side: :mod:`plant.deriv`; the
array layouts (``C_*``, ``S_*``, ``O_*``, ``KP_*``, ``KS_*``, ``SC_*``, ``WK_*``):
:mod:`plant.state`. The measurement kernels (the ``y`` a step leaves, and
:meth:`Vehicle.reset`'s): :mod:`plant.outputs`.

Powertrain ``"hub"`` (issue 17, plant/hub.py): four in-wheel motors (Protean Pd18, ``[hub]`` of
powertrain.toml), one per wheel, direct drive, on the battery; no differential and no
half-shafts, so nothing stiff but the brakes (the exponential schemes have no shaft to
integrate). Each motor's request is ``T_drive_*`` (clipped once a step to its envelope at its
wheel's speed and, together, to the battery window: ``plant.hub.hub_clip``), its state the
actual torque (Eq 18, ``T_hub_act_*``), which acts on its wheel (Eq 29's drive torque, logged as
``T_hs_*`` and ``T_em_*``). The motor blocks ``motor_f``/``motor_r`` hold the one wheel motor;
the body is :func:`plant.hub.hub_vehicle_params` (the motors unsprung, the rotors in ``I_w``).

Command vector (``COMMAND_NAMES``; ``Commands`` builds it):

* ``delta_sw``      handwheel angle [rad, + left]; road-wheel angle = delta_sw / ratio (clipped)
* ``T_em_f, T_em_r`` motor torque requests [Nm at the motor shaft] (hybrid)
* ``T_ehb_fl..rr``   brake torque requests per wheel [Nm, >= 0] (EHB in hybrid/conventional,
                     applied at once in ``ideal``)
* ``T_eng``          engine torque request [Nm] (conventional)
* ``T_drive_fl..rr`` wheel torques [Nm at the wheel] (``ideal``: actuators without dynamics,
                     for checks of the body alone; ``hub``: the four wheel motors' requests)

Measurements (``MEASUREMENT_NAMES``, SI, radians, ISO axes; ``*`` in fl, fr, rl, rr):

* the SPEC's timeseries columns: ``t, x, y, psi, vx, vy, r, beta, ax, ay, phi, delta_sw, delta``,
  ``s_*, Fx_*, Fy_*, Fz_*, omega_*, T_ehb_*`` (disc torque magnitude, Eq 28), ``p_*`` (caliper
  pressure, Pa gauge), ``T_em_f, T_em_r`` (actual motor torques, Eq 18), ``I_batt`` (A, +
  discharging), ``soc``, ``twist_f, twist_r`` (mean half-shaft twist per axle, rad);
* what a production ESC measures is among them (``r, ax, ay, omega_*, delta_sw, p_*``); ``ax, ay``
  are the CG accelerations sum(F)/M (no gravity component from roll);
* what the seed's controller takes as known/estimated: ``alpha_*`` (slip angle, the tire's
  state), ``V_*`` (wheel-plane speed, Eq 37-40), ``Fz_*``, ``mu_*`` (true adhesion);
* more: ``p`` (roll rate), ``T_hs_*`` (half-shaft torque on the wheel), ``T_b_*`` (brake torque
  acting, signed against the spin), ``twist_*`` (per shaft), ``T_em_f_cmd, T_em_r_cmd`` (requests
  after the envelope/battery clip), ``omega_em_f, omega_em_r`` (motor speeds; engine speed in
  ``omega_em_f`` for the conventional car), ``V_batt, P_batt``, ``p_acc`` (accumulator, Pa gauge),
  ``T_eng`` (actual engine torque), and the energy integrals ``e_brake`` (brake heat), ``e_batt``
  (integral of V I), ``e_fuel`` (Eq 8 integrand), ``e_tire`` (slip losses) [J]. The
  conventional car's gear (1..6) is the state ``gear`` (``Vehicle.state[S_GEAR]``) and the
  measurement ``gear`` (what the transmission controller broadcasts; 0 for the other
  powertrains);
* the hub car's ``T_em_*`` (each wheel motor's actual torque), ``T_em_cmd_*`` (its clipped
  request), ``I_inv_*`` (its inverter's DC current); 0 for the other powertrains. For ``hub``,
  ``T_em_f/r`` (and ``_cmd``) are each axle's two wheel motors summed (at the wheels),
  ``omega_em_f/r`` the faster wheel of the axle, the twists 0.

``Vehicle.run(commands)`` does a whole open-loop run in one njit call.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from plant import battery as bat
from plant import body as bd
from plant import chassis as ch
from plant import driveline as dl
from plant import ehb, tire
from plant import engine as eng
from plant import faults as flt
from plant import hub as hb
from plant import motor as mot
from plant.integrators import (
    ETD_FALLBACK_SUBSTEPS,
    _ehb_advance,
    _etd,
    _etd3,
    _near_lock,
    _rk4,
)
from plant.outputs import _blocks, _coef, _electrical, _electrical_hub, _outputs
from plant.params import VehicleParams, load_vehicle, pack
from plant.state import (
    C_DSW,
    C_TDRV,
    C_TEHB,
    C_TEMF,
    C_TEMR,
    C_TENG,
    COMMAND_NAMES,
    KP_COEF,
    KP_DMAX,
    KP_DT,
    KP_HEAD,
    KP_MODE,
    KP_NEHB,
    KP_NFB,
    KP_NSUB,
    KP_OFFS,
    KP_PHI,
    KP_RATIO,
    KP_SCHEME,
    KS_AUX,
    KS_FLT,
    KS_SC,
    KS_U,
    KS_WK,
    KS_X,
    MAX_EHB_SUBSTEPS,
    MEASUREMENT_NAMES,
    MI,
    MODE_CONVENTIONAL,
    MODE_HUB,
    MODE_HYBRID,
    MODE_IDEAL,
    N_CMD,
    N_KS,
    N_OUT,
    N_PHI,
    N_SC,
    N_WK,
    NX,
    PARAM_BLOCKS,
    POWERTRAINS,
    S_DF,
    S_DR,
    S_EBATT,
    S_EHB,
    S_GEAR,
    S_HUB,
    S_SHIFT,
    S_SOC,
    S_TF,
    S_TICE,
    S_TR,
    SC_IB,
    SC_IMP,
    SC_TB1,
    SC_VB,
    SC_WEMF,
    SC_WEMR,
    SCHEME_ETD,
    SCHEME_ETD3,
    SCHEME_RK4,
    SCHEMES,
    WK_TBN,
)

# --------------------------------------------------------------------------- njit core

@njit(cache=True)
def plant_step(t: float, P: np.ndarray, S: np.ndarray, cmd: np.ndarray, y: np.ndarray) -> None:
    """One 1 ms control step of the plant, callable from numba and from Python.

    ``t`` [s] the time at the step's start (``y[O_T]`` becomes ``t + dt``); ``P`` the
    parameters and ``S`` the state/workspace of :meth:`Vehicle.kernel_arrays` (layouts
    ``KP_*``, ``KS_*``); ``cmd`` the command vector (``COMMAND_NAMES``, held over the step);
    ``y`` receives the measurements (``MEASUREMENT_NAMES``) at the step's end. ``S`` is
    advanced in place. Order: process the held commands, the integrator of ``P[KP_SCHEME]``
    (EHB, body, powertrain), the battery by the trapezoidal rule over the step, measurements."""
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(P)
    coef = _coef(P)
    mode = int(P[KP_MODE])
    dt = P[KP_DT]
    nsub = int(P[KP_NSUB])
    nehb = int(P[KP_NEHB])
    ratio = P[KP_RATIO]
    delta_max = P[KP_DMAX]
    x = S[KS_X:KS_X + NX]
    u = S[KS_U:KS_U + N_CMD]
    aux = S[KS_AUX:KS_AUX + bd.N_AUX]
    sc = S[KS_SC:KS_SC + N_SC]
    wk = S[KS_WK:KS_WK + N_WK * NX]
    for j in range(N_CMD):
        u[j] = cmd[j]
    d = cmd[C_DSW] / ratio
    if d > delta_max:
        d = delta_max
    elif d < -delta_max:
        d = -delta_max
    u[C_DSW] = d
    for i in range(4):
        u[C_TEHB + i] = max(cmd[C_TEHB + i], 0.0)
    p0 = 0.0
    i0 = 0.0
    soc0 = x[S_SOC]
    if mode == MODE_HYBRID:
        # motor requests clipped once per control step to the speed envelopes and the
        # battery's power window (held over the sub-steps, like the commands)
        _electrical(x, pb, pmf, pmr, pdf, pdr, soc0, sc)
        p0 = sc[SC_VB] * sc[SC_IB]
        i0 = sc[SC_IB]
        p_lo, p_hi = bat.battery_power_limits(soc0, pb)
        tf, tr = mot.motor_pair_clip(cmd[C_TEMF], cmd[C_TEMR], sc[SC_WEMF], sc[SC_WEMR],
                                     p_lo, p_hi, pmf, pmr)
        u[C_TEMF] = tf
        u[C_TEMR] = tr
        F = S[KS_FLT:KS_FLT + flt.N_FLT]  # motor faults on the actual torque (plant/faults.py)
        flt.motor_fault(t, F, flt.A_MOTOR_F, x, S_TF, u, C_TEMF)
        flt.motor_fault(t, F, flt.A_MOTOR_R, x, S_TR, u, C_TEMR)
    elif mode == MODE_HUB:
        # the four hub motors' requests (T_drive_*), clipped likewise (plant.hub.hub_clip)
        _electrical_hub(x, pb, pmf, pmr, soc0, sc)
        p0 = sc[SC_VB] * sc[SC_IB]
        i0 = sc[SC_IB]
        p_lo, p_hi = bat.battery_power_limits(soc0, pb)
        hb.hub_clip(cmd[C_TDRV:C_TDRV + 4], x[bd.OM:bd.OM + 4], p_lo, p_hi, pmf, pmr,
                    u[C_TDRV:C_TDRV + 4])
        u[C_TEMF] = 0.0
        u[C_TEMR] = 0.0
        F = S[KS_FLT:KS_FLT + flt.N_FLT]  # hub motor faults (motor_fl..rr), as the axle motors'
        for i in range(4):
            flt.motor_fault(t, F, flt.A_HUB0 + i, x, S_HUB + i, u, C_TDRV + i)
    else:
        u[C_TEMF] = 0.0
        u[C_TEMR] = 0.0
    if mode == MODE_CONVENTIONAL:
        # the automatic's shift decision, once per control step (never inside an RK4 step)
        g0 = int(x[S_GEAR])
        g1 = eng.shift(g0, x[S_SHIFT], cmd[C_TENG], x[S_TICE],
                       dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf), pg)
        if g1 != g0:
            x[S_GEAR] = g1
            x[S_SHIFT] = 0.0
    ne = _ehb_advance(x, u, mode, pe, dt, nehb, wk, sc)  # Eq 23-28, first (module docstring)
    flt.brake_faults(t, S[KS_FLT:KS_FLT + flt.N_FLT], wk[WK_TBN * NX:(WK_TBN + 1) * NX], ne)
    scheme = int(P[KP_SCHEME])
    if scheme != SCHEME_RK4 and _near_lock(x, wk[WK_TBN * NX:(WK_TBN + 1) * NX], ne, pw, dt):
        scheme = SCHEME_RK4  # fallback near wheel lock: RK4 with KP_NFB sub-steps
        nsub = int(P[KP_NFB])
    sc[SC_IMP] = 1.0 if scheme == SCHEME_RK4 else 0.0
    if scheme == SCHEME_ETD:
        ip = int(P[KP_PHI])
        _etd(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pe, pg, coef, P[ip:ip + N_PHI],
             P[ip + N_PHI:ip + 2 * N_PHI], dt, nsub, ne, wk, aux, sc)
    elif scheme == SCHEME_ETD3:
        ip = int(P[KP_PHI])
        _etd3(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pe, pg, coef, P[ip:ip + N_PHI],
              P[ip + N_PHI:ip + 2 * N_PHI], dt, nsub, ne, wk, aux, sc)
    else:
        _rk4(x, u, mode, pc, pw, pmf, pmr, pdf, pdr, pe, pg, coef, dt, nsub, ne, wk, aux, sc)
    if mode == MODE_CONVENTIONAL:
        x[S_SHIFT] += dt
    if mode == MODE_HYBRID or mode == MODE_HUB:
        # battery (Eq 14-17): its SOC changes over hours; trapezoidal rule over the step
        if mode == MODE_HUB:
            _electrical_hub(x, pb, pmf, pmr, soc0, sc)
        else:
            _electrical(x, pb, pmf, pmr, pdf, pdr, soc0, sc)
        i1 = sc[SC_IB]
        x[S_SOC] = soc0 + 0.5 * dt * (bat.battery_soc_rate(i0, pb)
                                      + bat.battery_soc_rate(i1, pb))
        x[S_EBATT] += 0.5 * dt * (p0 + sc[SC_VB] * i1)
    tb = sc[SC_TB1:SC_TB1 + 4]
    tn = wk[WK_TBN * NX:(WK_TBN + 1) * NX]
    ne = nehb if mode != MODE_IDEAL else 1
    for i in range(4):
        tb[i] = tn[4 * ne + i]  # disc torques at the step's end (pressures are in sc too)
    _outputs(t + dt, P, S, cmd, y, True)


@njit(cache=True)
def _run(t0: float, P: np.ndarray, S: np.ndarray, cmds: np.ndarray, outs: np.ndarray) -> None:
    """Open-loop run: ``cmds[k]`` held over step k; measurements into ``outs[k]``."""
    dt = P[KP_DT]
    for k in range(cmds.shape[0]):
        plant_step(t0 + k * dt, P, S, cmds[k], outs[k])


@njit(cache=True)
def _init_powertrain(P: np.ndarray, S: np.ndarray, soc: float) -> None:
    pc, pw, pb, pmf, pmr, pdf, pdr, pe, pg = _blocks(P)
    mode = int(P[KP_MODE])
    x = S[KS_X:KS_X + NX]
    om = x[bd.OM:bd.OM + 4]
    if mode == MODE_HUB:  # no driveline: the motors start at zero torque
        x[S_SOC] = soc
        ehb.ehb_initial_state(pe, x[S_EHB:S_EHB + 5])
        return
    dl.driveline_initial_state(om[0], om[1], 0.0, pdf, x[S_DF:S_DF + 4])
    if mode == MODE_HYBRID:
        dl.driveline_initial_state(om[2], om[3], 0.0, pdr, x[S_DR:S_DR + 4])
        x[S_SOC] = soc
    if mode == MODE_CONVENTIONAL:
        # the gear the schedule holds at light pedal at the start speed; free to shift at once
        x[S_GEAR] = eng.schedule_gear(0.0, dl.driveline_input_speed(x[S_DF:S_DF + 4], pdf), pg)
        x[S_SHIFT] = 1.0e3
    ehb.ehb_initial_state(pe, x[S_EHB:S_EHB + 5])


# --------------------------------------------------------------------------- Python API

class PlantError(ValueError):
    """Bad use of the plant (unknown powertrain, bad command, bad reset value)."""


@dataclass(frozen=True)
class Commands:
    """One control step's commands (zero-order hold over the step)."""

    delta_sw: float = 0.0
    T_em_f: float = 0.0
    T_em_r: float = 0.0
    T_ehb: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    T_eng: float = 0.0
    T_drive: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def to_array(self) -> np.ndarray:
        a = np.zeros(N_CMD)
        a[C_DSW] = self.delta_sw
        a[C_TEMF] = self.T_em_f
        a[C_TEMR] = self.T_em_r
        a[C_TEHB:C_TEHB + 4] = self.T_ehb
        a[C_TENG] = self.T_eng
        a[C_TDRV:C_TDRV + 4] = self.T_drive
        return a


def command_array(commands: Commands | Mapping[str, Any] | np.ndarray | None = None,
                  **kw: Any) -> np.ndarray:
    """A command vector from a ``Commands``, a mapping (``COMMAND_NAMES`` keys, or ``T_ehb`` /
    ``T_drive`` as 4-sequences), an array of length ``N_CMD``, or keywords."""
    if commands is None:
        commands = kw
    elif kw:
        raise PlantError("commands: give either a commands object or keywords, not both")
    if isinstance(commands, Commands):
        return commands.to_array()
    if isinstance(commands, np.ndarray):
        if commands.shape != (N_CMD,):
            raise PlantError(f"commands: expected an array of shape ({N_CMD},), "
                             f"got {commands.shape}")
        a = np.asarray(commands, dtype=np.float64)
    else:
        a = np.zeros(N_CMD)
        for k, v in commands.items():
            if k in ("T_ehb", "T_drive"):
                vals = np.asarray(v, dtype=np.float64).ravel()
                if vals.shape != (4,):
                    raise PlantError(f"commands.{k}: expected 4 values (fl, fr, rl, rr)")
                a[(C_TEHB if k == "T_ehb" else C_TDRV):][:4] = vals
            elif k in COMMAND_NAMES:
                a[COMMAND_NAMES.index(k)] = float(v)
            else:
                raise PlantError(f"commands: unknown name {k!r}; known: "
                                 f"{', '.join(COMMAND_NAMES)}, T_ehb, T_drive")
    if not np.all(np.isfinite(a)):
        bad = [COMMAND_NAMES[i] for i in np.nonzero(~np.isfinite(a))[0]]
        raise PlantError(f"commands: non-finite value for {', '.join(bad)}")
    return a


class Measurements(Mapping[str, float]):
    """Read-only view of one step's measurement vector, by ``MEASUREMENT_NAMES``."""

    __slots__ = ("values",)

    def __init__(self, values: np.ndarray) -> None:
        self.values = values

    def __getitem__(self, name: str) -> float:
        return float(self.values[MI[name]])

    def __iter__(self):  # type: ignore[override]
        return iter(MEASUREMENT_NAMES)

    def __len__(self) -> int:
        return N_OUT

    def wheel(self, prefix: str) -> np.ndarray:
        """The four per-wheel values of ``prefix`` (e.g. ``"Fz"``) in order fl, fr, rl, rr."""
        i = MI[f"{prefix}_fl"]
        return self.values[i:i + 4].copy()

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(MEASUREMENT_NAMES, self.values, strict=True)}


def _mu_array(mu: float | Sequence[float]) -> np.ndarray:
    m = np.asarray(mu, dtype=np.float64).ravel()
    if m.size == 1:
        m = np.repeat(m, 4)
    if m.shape != (4,):
        raise PlantError("mu: expected one value or four (fl, fr, rl, rr)")
    if not np.all(np.isfinite(m)) or np.any(m <= 0):
        raise PlantError(f"mu: must be finite and > 0, got {m.tolist()}")
    return m


def load_components(powertrain: str) -> dict[str, Any]:
    """The powertrain and brake parameter sets a powertrain needs (Plant B's loaders)."""
    if powertrain == "ideal":
        return {}
    comps: dict[str, Any] = {
        "battery": bat.load_battery(),
        "motor_f": mot.load_motor("front"),
        "motor_r": mot.load_motor("rear"),
        "drive_f": dl.load_driveline("front"),
        "drive_r": dl.load_driveline("rear"),
        "ehb": ehb.load_ehb(),
    }
    if powertrain == "conventional":
        comps = {"drive_f": dl.load_driveline("front_ice"), "ehb": comps["ehb"],
                 "engine": eng.load_engine()}
    if powertrain == "hub":
        # the per-wheel motor in the motor_f/motor_r blocks (front and rear wheels alike);
        # "hub" (the rating: mass, rotor) is not a packed block
        rating, hub_motor = hb.load_hub()
        comps = {"battery": comps["battery"], "motor_f": hub_motor, "motor_r": hub_motor,
                 "ehb": comps["ehb"], "hub": rating}
    return comps


class Vehicle:
    """The plant.

    ``powertrain``: ``"hybrid"`` (two axle motors, battery, EHB), ``"conventional"`` (stock V6
    FWD, EHB), ``"hub"`` (four in-wheel motors, battery, EHB; the body of
    :func:`plant.hub.hub_vehicle_params`) or ``"ideal"`` (wheel torques ``T_drive_*`` and
    brake torques applied directly; for checks of the body alone). ``dt`` is the control step (1 ms, seed Section 5.5).

    Integration (module docstring): ``scheme`` "etd3" (default, from ``[integration]`` of
    vehicle.toml) or "etd" takes ``substeps`` (default 1) exponential Runge-Kutta steps per
    control step, the half-shaft spring-damper integrated exactly, and falls back to two
    0.5 ms RK4 sub-steps while a braked wheel is near lock; "rk4" takes ``substeps``
    classical RK4 steps (2 before issue 14). The stiffest parts are the differential's side-gear mode on the
    elastic half-shafts (|lambda| ~ 2.9e3 1/s, Eq 20-22 with k_hs = 100 kNm/rad) and a wheel
    held by its brake at standstill (|lambda| = T_b/(I_w omega_brake) <= 3.6e3 1/s at 200
    bar); tests/test_vehicle.py shows that halving the step changes nothing material and that
    the 1 ms etd3 step agrees with 0.25 ms RK4 to the same tolerances.
    The EHB (Eq 23-27) depends only on its requests, so it is advanced separately by
    ``ehb_substeps`` RK4 steps per control step (default 1: its stiffest mode, a caliper
    release, has a 1.3 ms time constant; 1 ms vs 0.125 ms differ by < 0.01 bar) and its disc
    torque is interpolated linearly in time for the mechanical sub-steps. (In ``ideal`` mode the
    brake requests act unfiltered: above about 2.5 I_w omega_brake / h, 6000 Nm at the
    defaults, a wheel held at standstill would exceed RK4's stability limit.) The battery SOC
    and energy (Eq 14-17, time scale hours) use the trapezoidal rule over the control step.

    ``components`` overrides loaded component parameter sets by name
    (``battery, motor_f, motor_r, drive_f, drive_r, ehb, engine``)."""

    def __init__(self, params: VehicleParams | None = None, powertrain: str = "hybrid",
                 mu: float | Sequence[float] = 1.0, dt: float = 1e-3, substeps: int | None = None,
                 ehb_substeps: int | None = None, components: Mapping[str, Any] | None = None,
                 scheme: str | None = None) -> None:
        if powertrain not in POWERTRAINS:
            raise PlantError(f"powertrain: unknown {powertrain!r}; known: {', '.join(POWERTRAINS)}")
        if not (dt > 0 and math.isfinite(dt)):
            raise PlantError(f"dt: must be > 0, got {dt!r}")
        self.params = load_vehicle() if params is None else params
        integ = self.params.integration
        substeps = int(integ.substeps) if substeps is None else substeps
        ehb_substeps = int(integ.ehb_substeps) if ehb_substeps is None else ehb_substeps
        scheme = integ.scheme if scheme is None else scheme
        if int(substeps) != substeps or substeps < 1:
            raise PlantError(f"substeps: must be a positive integer, got {substeps!r}")
        if scheme not in SCHEMES:
            raise PlantError(f"scheme: unknown {scheme!r}; known: {', '.join(SCHEMES)}")
        self.powertrain = powertrain
        self.mode = POWERTRAINS.index(powertrain)
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.scheme = scheme
        if int(ehb_substeps) != ehb_substeps or not 1 <= ehb_substeps <= MAX_EHB_SUBSTEPS:
            raise PlantError(f"ehb_substeps: must be an integer in 1..{MAX_EHB_SUBSTEPS}, "
                             f"got {ehb_substeps!r}")
        self.ehb_substeps = int(ehb_substeps)
        comps = load_components(powertrain)
        if powertrain == "hub":  # the motors unsprung, the rotors in the wheels (plant.hub)
            self.params = hb.hub_vehicle_params(self.params, comps["hub"])
        if components:
            unknown = sorted(set(components) - set(PARAM_BLOCKS[2:]))
            if unknown:
                raise PlantError(f"components: unknown name(s) {', '.join(unknown)}")
            comps.update(components)
        self.components = comps
        blocks = [pack(self.params.chassis), pack(self.params.wheel)]
        for name in PARAM_BLOCKS[2:]:
            blocks.append(pack(comps[name]) if name in comps else np.zeros(0))
        self._offs = np.cumsum([0] + [b.size for b in blocks]).astype(np.int64)
        npall = int(self._offs[-1])
        i_coef = KP_HEAD + npall
        i_phi = i_coef + 4 * tire.NCOEF
        P = np.zeros(i_phi + 2 * N_PHI)
        P[KP_MODE] = self.mode
        P[KP_DT] = self.dt
        P[KP_NSUB] = self.substeps
        P[KP_NEHB] = self.ehb_substeps
        P[KP_RATIO] = float(self.params.steering.ratio)
        P[KP_DMAX] = float(self.params.steering.delta_max)
        P[KP_SCHEME] = SCHEMES.index(scheme)
        P[KP_NFB] = ETD_FALLBACK_SUBSTEPS * self.substeps
        P[KP_COEF] = i_coef
        P[KP_PHI] = i_phi
        P[KP_OFFS:KP_OFFS + len(blocks) + 1] = KP_HEAD + self._offs
        P[KP_HEAD:KP_HEAD + npall] = np.concatenate(blocks)
        # the exponential integrator's matrices of the half-shafts (module docstring)
        h = self.dt / self.substeps
        for j, key in enumerate(("drive_f", "drive_r")):
            if key in comps:
                mats = dl.shaft_etd_matrices(comps[key], self.params.wheel.I_w, h)
                P[i_phi + j * N_PHI:i_phi + (j + 1) * N_PHI] = mats.ravel()
        self._P = P
        self._S = np.zeros(N_KS)
        self._bind_views()
        self._table = tire.surface_table(self.params.tires, self.params.handling)
        self._ratio = float(self.params.steering.ratio)
        self._dmax = float(self.params.steering.delta_max)
        self._cmd = np.zeros(N_CMD)
        self._out = np.zeros(N_OUT)
        self._k = 0
        self._tire_scale: tuple[np.ndarray, np.ndarray] | None = None
        self.set_mu(mu)
        self.reset()

    _VIEWS = ("_pall", "_coef", "x", "_u", "_aux", "_sc", "_wk")

    def _bind_views(self) -> None:
        """The attributes that are views into ``P`` and ``S`` (the arrays plant_step advances)."""
        P, S = self._P, self._S
        i_coef = int(P[KP_COEF])
        self._pall = P[KP_HEAD:int(P[KP_OFFS + len(PARAM_BLOCKS)])]
        self._coef = P[i_coef:i_coef + 4 * tire.NCOEF].reshape(4, tire.NCOEF)
        self.x = S[KS_X:KS_X + NX]
        self._u = S[KS_U:KS_U + N_CMD]
        self._aux = S[KS_AUX:KS_AUX + bd.N_AUX]
        self._sc = S[KS_SC:KS_SC + N_SC]
        self._wk = S[KS_WK:KS_WK + N_WK * NX].reshape(N_WK, NX)

    def __getstate__(self) -> dict[str, Any]:
        # copies and pickles carry P and S; the views are rebuilt on them (a deep copy of a
        # view would be a detached array)
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(P, S)`` for :func:`plant_step`: the live parameter and state/workspace arrays
        (the same objects :meth:`step_array` advances; layouts ``KP_*`` and ``KS_*`` in
        ``plant.vehicle``). ``set_mu``/``set_tire_scale`` write into ``P`` in place and
        ``reset`` into ``S``, so a compiled caller keeps them; the step counter behind
        :attr:`t` is the caller's business (``plant_step`` takes ``t``)."""
        return self._P, self._S

    # -- configuration
    def set_mu(self, mu: float | Sequence[float]) -> None:
        """Adhesion per wheel (one value or fl, fr, rl, rr); takes effect at the next step."""
        self._mu = _mu_array(mu)
        self._coef[:] = tire.coefficients_nb(self._mu, self._table)  # in place: a view of P
        self._apply_tire_scale()

    def set_tire_scale(self, bx: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
                       by: Sequence[float] = (1.0, 1.0, 1.0, 1.0)) -> None:
        """Scatter of the tire's stiffness factors per wheel (fl, fr, rl, rr): App. B's Bx
        (longitudinal slip stiffness pKx/(mu Cx)) and By (cornering stiffness) are multiplied
        by these; for robustness campaigns (the controller keeps its nominal tire)."""
        bxa = np.asarray(bx, dtype=np.float64)
        bya = np.asarray(by, dtype=np.float64)
        if bxa.shape != (4,) or bya.shape != (4,) or not (np.all(bxa > 0) and np.all(bya > 0)):
            raise PlantError("set_tire_scale: bx and by must be 4 positive factors each")
        self._tire_scale = (bxa, bya)
        self._coef[:] = tire.coefficients_nb(self._mu, self._table)
        self._apply_tire_scale()

    def _apply_tire_scale(self) -> None:
        sc = self._tire_scale
        if sc is not None:
            self._coef[:, tire.C_BX] *= sc[0]
            self._coef[:, tire.C_BY] *= sc[1]

    @property
    def mu(self) -> np.ndarray:
        return self._mu.copy()

    @property
    def coefficients(self) -> np.ndarray:
        """Tire coefficient rows (4, NCOEF) the plant uses now (for the controller's model)."""
        return self._coef.copy()

    @property
    def t(self) -> float:
        return self._k * self.dt

    # -- simulation
    def reset(self, speed: float = 0.0, x: float = 0.0, y: float = 0.0, psi: float = 0.0,
              mu: float | Sequence[float] | None = None, soc: float = 0.6) -> Measurements:
        """Straight running at ``speed`` [m/s] (wheels rolling at zero slip, driveline
        untwisted, calipers empty, accumulator charged), at ``(x, y, psi)``, time 0."""
        for name, v in (("speed", speed), ("x", x), ("y", y), ("psi", psi), ("soc", soc)):
            if not math.isfinite(v):
                raise PlantError(f"reset: {name} must be finite, got {v!r}")
        if speed < 0:
            raise PlantError(f"reset: speed must be >= 0, got {speed!r}")
        if not 0.0 <= soc <= 1.0:
            raise PlantError(f"reset: soc must lie in [0, 1], got {soc!r}")
        if mu is not None:
            self.set_mu(mu)
        self.x[:] = 0.0
        self.x[ch.X] = x
        self.x[ch.Y] = y
        self.x[ch.PSI] = psi
        self.x[ch.VX] = speed
        self.x[bd.OM:bd.OM + 4] = speed / self.params.wheel.r_w
        if self.mode != MODE_IDEAL:
            _init_powertrain(self._P, self._S, float(soc))
        self._k = 0
        self._cmd[:] = 0.0
        self._u[:] = 0.0
        flt.reset_faults(self._S[KS_FLT:KS_FLT + flt.N_FLT])
        _outputs(0.0, self._P, self._S, self._cmd, self._out, False)
        return Measurements(self._out.copy())

    def set_faults(self, faults: Sequence[Any]) -> None:
        """Actuator faults for the next steps (plant/faults.py: each with ``actuator``,
        ``kind``, ``at_s`` and optional ``value``, ``until_s``); ``[]`` clears them."""
        try:
            F = flt.pack_faults(faults)
        except flt.FaultError as exc:
            raise PlantError(str(exc)) from None
        self._S[KS_FLT:KS_FLT + flt.N_FLT] = F

    def step_array(self, cmd: np.ndarray) -> np.ndarray:
        """Fast path: command vector (``N_CMD`` float64) in, measurement vector (``N_OUT``) out.
        The returned array is reused by the next call: copy it to keep it."""
        plant_step(self._k * self.dt, self._P, self._S, cmd, self._out)
        self._k += 1
        return self._out

    def step(self, commands: Commands | Mapping[str, Any] | np.ndarray | None = None,
             **kw: Any) -> Measurements:
        """Advance one control step with the commands held; returns the measurements."""
        cmd = command_array(commands, **kw)
        return Measurements(self.step_array(cmd).copy())

    def run(self, commands: np.ndarray) -> np.ndarray:
        """Open loop: ``commands`` of shape (n, N_CMD), one row per control step; returns the
        (n, N_OUT) measurements (one njit call for the whole run)."""
        cmds = np.ascontiguousarray(commands, dtype=np.float64)
        if cmds.ndim != 2 or cmds.shape[1] != N_CMD or not np.all(np.isfinite(cmds)):
            raise PlantError(f"run: commands must be a finite (n, {N_CMD}) array")
        outs = np.zeros((cmds.shape[0], N_OUT))
        _run(self._k * self.dt, self._P, self._S, cmds, outs)
        self._k += cmds.shape[0]
        return outs

    @property
    def state(self) -> np.ndarray:
        """A copy of the full state vector (layout ``STATE_NAMES``)."""
        return self.x.copy()
