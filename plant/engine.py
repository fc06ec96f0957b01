"""Stock engine of the conventional car: 3.6 L V6, front-wheel drive (seed Section 2.4, Eq 8).

- Full-load torque curve ``T_max(omega)`` of GM's 3.6 L V6 as fitted to the 2008 Saturn Vue XR
  (257 hp at 6500 rpm, 248 lb-ft at 2100 rpm), closed-throttle drag ``T_min(omega) = -T_drag``.
- Brake efficiency map ``eta(omega, T)`` (for Eq 8), tabulated from a Willans-line model:
  ``eta = e_i(omega) T / (T + T_fric(omega) + T_pump)``, peak 0.344 (246 g/kWh) near
  2500 rpm at full load, 0.25-0.30 in part-load cruising: the seed's "around 27 % on average".
- First-order torque lag (manifold filling): ``tau dT/dt + T = clip(T_req)``.
- Eq 8 integrand ``omega T / eta`` (:func:`engine_fuel_power`); ``T <= 0`` is overrun fuel cut
  (fuel power 0).

Gearbox: a **6-speed stepped automatic** (issue 11 item 6), the GM Hydra-Matic 6T70 family
that GM paired with the 3.6 L V6 in its 2008-2010 crossovers (Saturn Vue XR, Chevrolet
Equinox, GMC Acadia/Traverse use the 6T75): ratios 4.48, 2.87, 1.84, 1.41, 1.00, 0.74 (public
GM Powertrain figures), final drive 2.77 (not verified for the Vue XR: see the TOML comment).
State: the gear and the time since the last shift (plant state, changed once per control step
by :func:`shift`, never inside an RK4 step; ratio changes are instantaneous, no torque phase).

Shift schedule on engine speed against the pedal ``p`` (the torque request as a fraction of the
full-load torque at the present engine speed: the loop asks ``accelerator x T_full``):

* upshift from gear g when ``ratio_g omega_cage > up(p)``, ``up(p) = up_lo + (up_part - up_lo)
  p / p_kd`` below the kickdown pedal ``p_kd`` (an economy map: early upshifts), ``up_hi`` at
  and above it (wide-open throttle: upshifts near the rev limit);
* downshift when ``ratio_g omega_cage < dn(p)``, ``dn(p) = dn_lo + (dn_part - dn_lo) p / p_kd``
  below ``p_kd``, ``dn_kd`` at and above it (kickdown); a downshift goes straight to the
  highest gear whose engine speed is at least ``dn(p)`` (skip-shifts such as 6 -> 3 on
  kickdown, as a 6T70 does);
* at most one shift per ``shift_dwell`` (anti-hunting). The loader checks that ``up(p)/dn(p)``
  exceeds every ratio step, so an upshift never lands below the downshift line.

Torque converter: modelled simply. Locked (lock-up clutch) whenever the engine speed in gear is
above the converter's slip speed ``omega_conv(T) = conv_lo + (conv_stall - conv_lo)
clip(T/t_conv_ref, 0, 1)``; below it (launch, crawling) the engine runs at ``omega_conv`` and the
converter passes the torque at the speed ratio, with no torque multiplication (neglected: it
only matters below ~15 kph, and every seed maneuver starts at 50 or 90 kph). Torque into the
front differential cage: ``eta_trans T ratio`` driving, ``T ratio / eta_trans`` (times the
converter's speed ratio) on overrun. Engine inertia is neglected (quasi-static speed: a shift
changes the engine speed at once).

:func:`engine_speed` (3 arguments, no gear) is a stateless estimate: the gear the schedule
settles in at that torque and speed. The plant uses the gear it holds (``*_in_gear``
functions), and so does the closed loop (it reads the engine speed ``omega_em_f`` and the gear
the plant reports for the pedal's full-load torque and the TCS's :func:`drive_torque_ratio`).

State: the actual engine torque ``T`` [Nm], the gear (1..6) and the time since the last shift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from plant.params import ParameterError, data_path, from_table, pack, read_toml
from plant.tables import check_increasing, interp1, interp2, offsets

N_CURVE = 12
N_ER = 10
N_ET = 10
FC = tuple[(float,) * N_CURVE]  # type: ignore[misc]
FR = tuple[(float,) * N_ER]  # type: ignore[misc]
FTQ = tuple[(float,) * N_ET]  # type: ignore[misc]
FE = tuple[(float,) * (N_ER * N_ET)]  # type: ignore[misc]
RPM = math.pi / 30.0


N_GEAR = 6
FG = tuple[(float,) * N_GEAR]  # type: ignore[misc]


@dataclass(frozen=True)
class EngineParams:
    tau: float            # torque lag [s]
    idle_rpm: float       # lowest running speed [rpm]
    max_rpm: float        # rev limit: torque fades to 0 over the last 200 rpm [rpm]
    gear_ratios: FG       # 1st .. 6th gear ratio
    final_drive: float    # final-drive ratio
    eta_trans: float      # transmission + final drive efficiency
    conv_lo_rpm: float    # converter slipping: engine speed at zero torque [rpm]
    conv_stall_rpm: float  # converter slipping: engine speed at t_conv_ref and above [rpm]
    t_conv_ref: float     # torque that reaches conv_stall_rpm [Nm]
    up_lo_rpm: float      # upshift engine speed at zero pedal [rpm]
    up_part_rpm: float    # upshift engine speed as the pedal reaches p_kd [rpm]
    up_hi_rpm: float      # upshift engine speed at and above p_kd [rpm]
    dn_lo_rpm: float      # downshift engine speed at zero pedal [rpm]
    dn_part_rpm: float    # downshift engine speed as the pedal reaches p_kd [rpm]
    dn_kd_rpm: float      # downshift engine speed at and above p_kd (kickdown) [rpm]
    p_kd: float           # kickdown pedal fraction
    shift_dwell: float    # shortest time between two shifts [s]
    eta_floor: float      # lower clamp of eta in Eq 8
    curve_rpm: FC         # torque-curve speeds [rpm]
    t_full: FC            # full-load torque [Nm]
    t_drag: FC            # closed-throttle drag torque magnitude [Nm]
    eta_rpm: FR           # efficiency-map speeds [rpm]
    eta_torque: FTQ       # efficiency-map torques [Nm]
    eta: FE               # row-major eta[i*N_ET + j]

    def up_rpm(self, p: float) -> float:
        if p >= self.p_kd:
            return self.up_hi_rpm
        return self.up_lo_rpm + (self.up_part_rpm - self.up_lo_rpm) * p / self.p_kd

    def dn_rpm(self, p: float) -> float:
        if p >= self.p_kd:
            return self.dn_kd_rpm
        return self.dn_lo_rpm + (self.dn_part_rpm - self.dn_lo_rpm) * p / self.p_kd


_O = offsets(EngineParams)
_TAU = _O["tau"][0]
_IDLE = _O["idle_rpm"][0]
_MAXR = _O["max_rpm"][0]
_GR = _O["gear_ratios"][0]
_FD = _O["final_drive"][0]
_ETR = _O["eta_trans"][0]
_CLO = _O["conv_lo_rpm"][0]
_CST = _O["conv_stall_rpm"][0]
_TREF = _O["t_conv_ref"][0]
_UPLO = _O["up_lo_rpm"][0]
_UPPA = _O["up_part_rpm"][0]
_UPHI = _O["up_hi_rpm"][0]
_DNLO = _O["dn_lo_rpm"][0]
_DNPA = _O["dn_part_rpm"][0]
_DNKD = _O["dn_kd_rpm"][0]
_PKD = _O["p_kd"][0]
_DWELL = _O["shift_dwell"][0]
_EFL = _O["eta_floor"][0]
_CR = _O["curve_rpm"][0]
_TF = _O["t_full"][0]
_TD = _O["t_drag"][0]
_ER = _O["eta_rpm"][0]
_ET = _O["eta_torque"][0]
_EM = _O["eta"][0]


def load_engine(path: str | Path | None = None) -> EngineParams:
    """Engine parameters from ``[engine]`` of ``plant/data/powertrain.toml`` (or ``path``)."""
    p = data_path("powertrain.toml") if path is None else Path(path)
    doc = read_toml(p)
    where = f"{p} [engine]"
    if "engine" not in doc:
        raise ParameterError(f"{where}: missing table")
    ep = from_table(EngineParams, doc["engine"], where,
                    positive=("tau", "idle_rpm", "max_rpm", "gear_ratios", "final_drive",
                              "eta_trans", "conv_lo_rpm", "conv_stall_rpm", "t_conv_ref",
                              "up_lo_rpm", "up_part_rpm", "up_hi_rpm", "dn_lo_rpm", "dn_part_rpm", "dn_kd_rpm",
                              "p_kd", "eta_floor", "curve_rpm", "t_full", "eta_rpm"),
                    nonnegative=("shift_dwell", "t_drag", "eta_torque", "eta"))
    for name in ("curve_rpm", "eta_rpm", "eta_torque"):
        check_increasing(getattr(ep, name), f"{where}.{name}")
    g = ep.gear_ratios
    if any(g[i + 1] >= g[i] for i in range(N_GEAR - 1)):
        raise ParameterError(f"{where}.gear_ratios: must decrease strictly from 1st to 6th")
    if ep.eta_trans > 1.0:
        raise ParameterError(f"{where}.eta_trans: must be <= 1")
    if max(ep.eta) > 0.5:
        raise ParameterError(f"{where}.eta: a brake efficiency over 0.5 is not an engine")
    if not ep.idle_rpm <= ep.conv_lo_rpm < ep.conv_stall_rpm < ep.max_rpm:
        raise ParameterError(f"{where}.conv_lo_rpm: need idle <= conv_lo < conv_stall < max_rpm")
    if not ep.p_kd <= 1.0:
        raise ParameterError(f"{where}.p_kd: must be <= 1")
    if not ep.up_hi_rpm < ep.max_rpm:
        raise ParameterError(f"{where}.up_hi_rpm: must be below max_rpm")
    step = max(g[i] / g[i + 1] for i in range(N_GEAR - 1))
    # up/dn is monotone on each linear piece: its ends bound it
    for p in (0.0, ep.p_kd * (1 - 1e-9), ep.p_kd, 1.0):
        if not ep.up_rpm(p) > step * ep.dn_rpm(p):
            raise ParameterError(f"{where}.dn_lo_rpm: at pedal {p:.2f} the upshift speed "
                                 f"{ep.up_rpm(p):.0f} rpm is not above {step:.3f} x the "
                                 f"downshift speed {ep.dn_rpm(p):.0f} rpm: the box would hunt")
    return ep


def pack_engine(ep: EngineParams) -> np.ndarray:
    return pack(ep)


# ----------------------------------------------------------------------------- njit model


@njit(cache=True)
def engine_torque_limits(omega_e: float, pk: np.ndarray) -> tuple[float, float]:
    """(T_lo, T_hi) [Nm] at engine speed ``omega_e`` [rad/s]: closed-throttle drag, full load."""
    rpm = omega_e / RPM
    cr = pk[_CR:_CR + N_CURVE]
    hi = interp1(rpm, cr, pk[_TF:_TF + N_CURVE])
    lo = -interp1(rpm, cr, pk[_TD:_TD + N_CURVE])
    mx = pk[_MAXR]
    if rpm > mx - 200.0:
        hi *= max(0.0, (mx - rpm) / 200.0)
    return lo, hi


@njit(cache=True)
def gear_ratio(gear: int, pk: np.ndarray) -> float:
    """Overall ratio engine / cage in ``gear`` (1..6): gear ratio x final drive."""
    g = min(max(gear, 1), N_GEAR)
    return pk[_GR + g - 1] * pk[_FD]


@njit(cache=True)
def drive_torque_ratio(gear: float, pk: np.ndarray) -> float:
    """Torque ratio engine -> front wheels (both together) in ``gear``: ``eta_trans`` x the
    overall ratio, as :func:`engine_axle_torque` gives it while driving (what a TCS needs to
    put a wheel-torque cut into engine torque). ``gear`` as the plant reports it (float)."""
    return pk[_ETR] * gear_ratio(int(gear), pk)


@njit(cache=True)
def converter_speed(T_act: float, pk: np.ndarray) -> float:
    """Engine speed [rad/s] while the torque converter slips, at torque ``T_act``."""
    f = min(1.0, max(0.0, T_act / pk[_TREF]))
    return (pk[_CLO] + f * (pk[_CST] - pk[_CLO])) * RPM


@njit(cache=True)
def engine_speed_in_gear(T_act: float, omega_cage: float, gear: int, pk: np.ndarray) -> float:
    """Engine speed [rad/s] in ``gear`` at torque ``T_act`` and cage (mean front-wheel) speed."""
    w = max(converter_speed(T_act, pk), gear_ratio(gear, pk) * max(omega_cage, 0.0))
    return min(w, pk[_MAXR] * RPM)


@njit(cache=True)
def upshift_rpm(p: float, pk: np.ndarray) -> float:
    if p >= pk[_PKD]:
        return pk[_UPHI]  # wide-open throttle
    return pk[_UPLO] + (pk[_UPPA] - pk[_UPLO]) * p / pk[_PKD]


@njit(cache=True)
def downshift_rpm(p: float, pk: np.ndarray) -> float:
    if p >= pk[_PKD]:
        return pk[_DNKD]  # kickdown
    return pk[_DNLO] + (pk[_DNPA] - pk[_DNLO]) * p / pk[_PKD]


@njit(cache=True)
def schedule_gear(p: float, omega_cage: float, pk: np.ndarray) -> int:
    """The gear the schedule settles in at pedal ``p`` and cage speed: the highest gear whose
    engine speed is at least the downshift speed ``dn(p)`` (1st when none is)."""
    wc = max(omega_cage, 0.0)
    lim = downshift_rpm(p, pk) * RPM
    for g in range(N_GEAR, 1, -1):
        if gear_ratio(g, pk) * wc >= lim:
            return g
    return 1


@njit(cache=True)
def pedal_fraction(T_req: float, omega_e: float, pk: np.ndarray) -> float:
    """The shift schedule's pedal: torque request / full-load torque at ``omega_e``, in [0, 1]."""
    hi = engine_torque_limits(omega_e, pk)[1]
    if hi <= 1.0:
        return 1.0 if T_req > 0.0 else 0.0
    return min(1.0, max(0.0, T_req / hi))


@njit(cache=True)
def shift(gear: int, since: float, T_req: float, T_act: float, omega_cage: float,
          pk: np.ndarray) -> int:
    """The gear after this control step's shift decision (``since``: time since the last
    shift [s]). Upshift one gear above ``up(p)``; below ``dn(p)`` downshift to
    :func:`schedule_gear` (skip-shifts on kickdown); nothing within ``shift_dwell``."""
    if since < pk[_DWELL]:
        return gear
    wc = max(omega_cage, 0.0)
    we = gear_ratio(gear, pk) * wc
    p = pedal_fraction(T_req, engine_speed_in_gear(T_act, wc, gear, pk), pk)
    if gear < N_GEAR and we > upshift_rpm(p, pk) * RPM:
        return gear + 1
    if gear > 1 and we < downshift_rpm(p, pk) * RPM:
        return min(gear - 1, schedule_gear(p, wc, pk))
    return gear


@njit(cache=True)
def engine_speed(T_act: float, omega_cage: float, pk: np.ndarray) -> float:
    """Stateless estimate of the engine speed [rad/s] (no gear known): in the gear the schedule
    settles in with the pedal read as ``T_act / t_conv_ref``. For the closed loop's full-load
    torque lookup; the plant uses :func:`engine_speed_in_gear` with the gear it holds."""
    p = min(1.0, max(0.0, T_act / pk[_TREF]))
    return engine_speed_in_gear(T_act, omega_cage, schedule_gear(p, omega_cage, pk), pk)


@njit(cache=True)
def engine_ratio(omega_e: float, omega_cage: float, gear: int, pk: np.ndarray
                 ) -> tuple[float, float]:
    """(ratio, slip): the torque ratio engine -> cage in ``gear`` and the converter's speed
    ratio (1 when locked, < 1 while slipping)."""
    wc = max(omega_cage, 0.0)
    r = gear_ratio(gear, pk)
    if r * wc >= omega_e:
        return r, 1.0
    return r, r * wc / omega_e


@njit(cache=True)
def engine_axle_torque(T_act: float, omega_cage: float, gear: int, pk: np.ndarray) -> float:
    """Torque into the front differential cage [Nm] (both sides together): the ``T_em``
    input of :func:`plant.driveline.driveline_deriv` with the ``front_ice`` driveline."""
    we = engine_speed_in_gear(T_act, omega_cage, gear, pk)
    r, slip = engine_ratio(we, omega_cage, gear, pk)
    if T_act >= 0.0:
        return pk[_ETR] * T_act * r
    return T_act * r / pk[_ETR] * slip


@njit(cache=True)
def engine_torque_rate(T_act: float, T_req: float, omega_cage: float, gear: int,
                       pk: np.ndarray) -> float:
    """Torque lag: ``dT/dt = (clip(T_req) - T) / tau`` with the limits at the present speed."""
    we = engine_speed_in_gear(T_act, omega_cage, gear, pk)
    lo, hi = engine_torque_limits(we, pk)
    return (min(hi, max(lo, T_req)) - T_act) / pk[_TAU]


@njit(cache=True)
def engine_efficiency(omega_e: float, T: float, pk: np.ndarray) -> float:
    """Brake efficiency eta(omega, T) (map, clamped at its edges, >= eta_floor)."""
    e = interp2(pk[_ER:_ER + N_ER], pk[_ET:_ET + N_ET], pk[_EM:_EM + N_ER * N_ET],
                omega_e / RPM, T)
    return max(e, pk[_EFL])


@njit(cache=True)
def engine_fuel_power(omega_e: float, T: float, pk: np.ndarray) -> float:
    """Eq 8 integrand ``omega T / eta(omega, T)`` [W]; 0 for T <= 0 (fuel cut on overrun)."""
    if T <= 0.0:
        return 0.0
    return omega_e * T / engine_efficiency(omega_e, T, pk)  # Eq 8
