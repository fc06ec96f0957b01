"""Traction battery: the seed's zeroth-order model (Eq 14-17).

A 22 kWh Li-ion pack of 3 parallel strings of 110 series cells (seed Section 3.2.2.1, Fig 17).
Per cell: open-circuit voltage ``Voc(SOC)`` from a table (Fig 19's shape; the cell is taken as a
20 Ah lithium-iron-phosphate pouch cell, for which 330 cells x 20 Ah x 3.3 V = 21.8 kWh, the
seed's 22 kWh) and a constant resistance. Pack: ``Voc = n_s Voc_cell``, ``R = n_s R_cell / n_p``,
``Q = n_p Q_cell``.

Sign convention (differs from the printed Eq 14-15, stated once here): **current and power
are positive when discharging** (as in the seed's Fig 60, "positive and negative currents
represent battery discharging and charging"). Then

- Eq 14 reads ``V = Voc - R I``;
- Eq 15 (``P = V I = Voc I - R I^2``) gives ``I = (Voc - sqrt(Voc^2 - 4 R P)) / (2 R)``,
  computed here in the cancellation-free form ``I = 2 P / (Voc + sqrt(Voc^2 - 4 R P))``; beyond
  the maximum-power point ``P > Voc^2 / (4 R)`` the root is clamped at ``I = Voc / (2 R)``
  (the motors' power window of :func:`battery_power_limits` keeps requests well inside it);
- Eq 16's efficiency is ``V I / (Voc I)`` on discharge and ``Voc I / (V I)`` on charge;
- Eq 17: ``P_batt = P_acc + sum_i P_elec,i`` with ``P_elec,i`` from :mod:`plant.motor`.

State: ``soc`` (0..1), ``dsoc/dt = -I / (3600 Q_Ah)``.

Current limits (seed Section 5.4: about 600 A discharge, 300 A charge) are enforced upstream:
:func:`battery_power_limits` gives the range of the motors' electrical power for which the
current stays inside the limits, the cell voltage stays inside [v_cell_min, v_cell_max], and
the limits taper to zero near empty (discharge) and full (charge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from plant.params import ParameterError, data_path, from_table, pack, read_toml
from plant.tables import check_increasing, interp1, offsets

N_OCV = 13
F13 = tuple[(float,) * N_OCV]  # type: ignore[misc]


@dataclass(frozen=True)
class BatteryParams:
    n_series: float        # cells in series per string
    n_parallel: float      # parallel strings
    q_cell_ah: float       # cell capacity [Ah]
    r_cell: float          # cell resistance [ohm]
    p_acc: float           # accessory load [W] (Eq 17)
    i_dis_max: float       # pack discharge current limit [A] (> 0)
    i_chg_max: float       # pack charge current limit [A] (> 0, magnitude)
    v_cell_max: float      # cell voltage ceiling while charging [V]
    v_cell_min: float      # cell voltage floor while discharging [V]
    soc_dis_zero: float    # discharge limit is 0 at and below this SOC ...
    soc_dis_full: float    # ... and full at and above this one
    soc_chg_full: float    # charge limit full at and below this SOC ...
    soc_chg_zero: float    # ... and 0 at and above this one
    ocv_soc: F13           # SOC points of the cell OCV table (0..1, increasing)
    ocv_cell: F13          # cell open-circuit voltage [V] at those points (Fig 19)

    @property
    def q_pack_ah(self) -> float:
        return self.n_parallel * self.q_cell_ah

    @property
    def r_pack(self) -> float:
        return self.n_series * self.r_cell / self.n_parallel

    def ocv_pack(self, soc: float) -> float:
        return self.n_series * float(np.interp(soc, self.ocv_soc, self.ocv_cell))

    @property
    def energy_kwh(self) -> float:
        """Stored energy from empty to full, Q * integral of Voc over SOC [kWh]."""
        s = np.asarray(self.ocv_soc)
        v = np.asarray(self.ocv_cell) * self.n_series
        return float(np.trapezoid(v, s)) * self.q_pack_ah / 1000.0


_O = offsets(BatteryParams)
_NS = _O["n_series"][0]
_NP = _O["n_parallel"][0]
_Q = _O["q_cell_ah"][0]
_R = _O["r_cell"][0]
_PACC = _O["p_acc"][0]
_IDIS = _O["i_dis_max"][0]
_ICHG = _O["i_chg_max"][0]
_VMAX = _O["v_cell_max"][0]
_VMIN = _O["v_cell_min"][0]
_SDZ = _O["soc_dis_zero"][0]
_SDF = _O["soc_dis_full"][0]
_SCF = _O["soc_chg_full"][0]
_SCZ = _O["soc_chg_zero"][0]
_OS = _O["ocv_soc"][0]
_OV = _O["ocv_cell"][0]


def load_battery(path: str | Path | None = None) -> BatteryParams:
    """Battery parameters from ``[battery]`` of ``plant/data/powertrain.toml`` (or ``path``)."""
    p = data_path("powertrain.toml") if path is None else Path(path)
    doc = read_toml(p)
    where = f"{p} [battery]"
    if "battery" not in doc:
        raise ParameterError(f"{where}: missing table")
    bp = from_table(BatteryParams, doc["battery"], where,
                    positive=("n_series", "n_parallel", "q_cell_ah", "r_cell", "i_dis_max",
                              "i_chg_max", "v_cell_max", "v_cell_min", "ocv_cell"),
                    nonnegative=("p_acc", "ocv_soc"))
    check_increasing(bp.ocv_soc, f"{where}.ocv_soc")
    check_increasing(bp.ocv_cell, f"{where}.ocv_cell")
    if bp.ocv_soc[0] != 0.0 or bp.ocv_soc[-1] != 1.0:
        raise ParameterError(f"{where}.ocv_soc: must run from 0 to 1")
    if not bp.v_cell_min < bp.v_cell_max:
        raise ParameterError(f"{where}.v_cell_min: must be < v_cell_max")
    if not 0.0 <= bp.soc_dis_zero < bp.soc_dis_full <= bp.soc_chg_full < bp.soc_chg_zero <= 1.0:
        raise ParameterError(f"{where}.soc_dis_zero: need 0 <= soc_dis_zero < soc_dis_full"
                             " <= soc_chg_full < soc_chg_zero <= 1")
    return bp


def pack_battery(bp: BatteryParams) -> np.ndarray:
    return pack(bp)


# ----------------------------------------------------------------------------- njit model


@njit(cache=True)
def battery_ocv(soc: float, pk: np.ndarray) -> float:
    """Pack open-circuit voltage [V] (Fig 19 curve times the cells in series)."""
    return pk[_NS] * interp1(soc, pk[_OS:_OS + N_OCV], pk[_OV:_OV + N_OCV])


@njit(cache=True)
def battery_resistance(soc: float, pk: np.ndarray) -> float:
    """Pack resistance [ohm] (constant in SOC in this model)."""
    return pk[_NS] * pk[_R] / pk[_NP]


@njit(cache=True)
def battery_current(P_elec: float, soc: float, pk: np.ndarray) -> float:
    """Pack current [A], + = discharge, for the motors' electrical power ``P_elec`` [W].

    Eq 17 adds the accessory load; Eq 15 (sign-flipped, cancellation-free) solves
    ``P = Voc I - R I^2`` for the root on the stable branch."""
    P = P_elec + pk[_PACC]  # Eq 17
    voc = battery_ocv(soc, pk)
    R = battery_resistance(soc, pk)
    disc = voc * voc - 4.0 * R * P
    if disc <= 0.0:  # beyond the maximum-power point: clamp at I = Voc / (2R)
        return voc / (2.0 * R)
    return 2.0 * P / (voc + math.sqrt(disc))  # Eq 15


@njit(cache=True)
def battery_voltage(I: float, soc: float, pk: np.ndarray) -> float:
    """Terminal voltage [V], Eq 14 with I > 0 discharging: ``V = Voc - R I``."""
    return battery_ocv(soc, pk) - battery_resistance(soc, pk) * I  # Eq 14 (I > 0 discharging)


@njit(cache=True)
def battery_soc_rate(I: float, pk: np.ndarray) -> float:
    """``dsoc/dt = -I / (3600 Q_pack)`` [1/s]."""
    return -I / (3600.0 * pk[_NP] * pk[_Q])


@njit(cache=True)
def battery_deriv(soc: float, P_elec: float, pk: np.ndarray) -> float:
    """``dsoc/dt`` for the motors' electrical power ``P_elec`` (accessories added)."""
    return battery_soc_rate(battery_current(P_elec, soc, pk), pk)


@njit(cache=True)
def _ramp(x: float, x0: float, x1: float) -> float:
    """0 at x0, 1 at x1, linear between (x0 < x1 or x0 > x1)."""
    t = (x - x0) / (x1 - x0)
    return min(1.0, max(0.0, t))


@njit(cache=True)
def battery_current_limits(soc: float, pk: np.ndarray) -> tuple[float, float]:
    """(I_lo, I_hi) [A], I_lo <= 0 <= I_hi: the rated limits (seed 5.4), tapered near empty/full
    and cut where the cell voltage would leave [v_cell_min, v_cell_max]."""
    voc = battery_ocv(soc, pk)
    R = battery_resistance(soc, pk)
    ns = pk[_NS]
    i_hi = pk[_IDIS] * _ramp(soc, pk[_SDZ], pk[_SDF])
    i_hi = min(i_hi, max(0.0, (voc - ns * pk[_VMIN]) / R))
    i_hi = min(i_hi, voc / (2.0 * R))  # stay on the stable side of the maximum-power point
    i_lo = pk[_ICHG] * _ramp(soc, pk[_SCZ], pk[_SCF])
    i_lo = min(i_lo, max(0.0, (ns * pk[_VMAX] - voc) / R))
    return -i_lo, i_hi


@njit(cache=True)
def battery_power_limits(soc: float, pk: np.ndarray) -> tuple[float, float]:
    """(P_lo, P_hi) [W]: the range of the motors' electrical power (Eq 17 sum, accessories
    excluded) that keeps the pack current inside :func:`battery_current_limits`.

    The window always contains 0 (the accessories are served first)."""
    voc = battery_ocv(soc, pk)
    R = battery_resistance(soc, pk)
    i_lo, i_hi = battery_current_limits(soc, pk)
    p_hi = (voc - R * i_hi) * i_hi - pk[_PACC]
    p_lo = (voc - R * i_lo) * i_lo - pk[_PACC]
    return min(p_lo, 0.0), max(p_hi, 0.0)


@njit(cache=True)
def battery_efficiency(P_elec: float, soc: float, pk: np.ndarray) -> float:
    """Eq 16: ``V I / (Voc I)`` discharging, its reciprocal charging (1 at zero current)."""
    I = battery_current(P_elec, soc, pk)
    voc = battery_ocv(soc, pk)
    v = battery_voltage(I, soc, pk)
    if abs(I) < 1e-12:
        return 1.0
    if I > 0.0:
        return v / voc  # Eq 16, discharging (the reciprocal form)
    return voc / v  # Eq 16, charging


# ----------------------------------------------------------------------------- Python helpers


@njit(cache=True)
def _simulate(power: np.ndarray, dt: float, soc0: float, pk: np.ndarray,
              soc: np.ndarray, cur: np.ndarray, volt: np.ndarray) -> None:
    """RK4 on SOC with the power held over each step; records SOC at step starts and the
    current/voltage at the midpoint (where the energy integrals are sampled)."""
    s = soc0
    n = power.shape[0]
    for k in range(n):
        P = power[k]
        k1 = battery_deriv(s, P, pk)
        k2 = battery_deriv(s + 0.5 * dt * k1, P, pk)
        k3 = battery_deriv(s + 0.5 * dt * k2, P, pk)
        k4 = battery_deriv(s + dt * k3, P, pk)
        soc[k] = s
        sm = s + 0.5 * dt * k2
        cur[k] = battery_current(P, sm, pk)
        volt[k] = battery_voltage(cur[k], sm, pk)
        s = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    soc[n] = s


def battery_energy_check(power_w: np.ndarray, dt: float, soc0: float = 0.9,
                         params: BatteryParams | None = None) -> dict[str, Any]:
    """Run a power-demand cycle (motors' electrical power, W per step of ``dt``) and compare
    energies [J]:

    - ``e_terminal`` = integral of V I dt (what the pack delivered at its terminals),
    - ``e_demand`` = integral of (P_elec + P_acc) dt (what was asked for),
    - ``e_loss`` = integral of R I^2 dt,
    - ``e_stored`` = Q * integral of Voc over SOC from the final to the initial SOC
      (chemical energy drawn, from the SOC swing alone),

    with ``rel_err_terminal`` = |e_terminal - e_demand| / scale and ``rel_err_stored`` =
    |e_stored - (e_terminal + e_loss)| / scale, scale = integral of |V I| dt.
    """
    bp = load_battery() if params is None else params
    pk = pack(bp)
    power = np.ascontiguousarray(power_w, dtype=np.float64)
    n = power.shape[0]
    soc = np.empty(n + 1)
    cur = np.empty(n)
    volt = np.empty(n)
    _simulate(power, float(dt), float(soc0), pk, soc, cur, volt)
    e_term = float(np.sum(volt * cur) * dt)
    e_dem = float(np.sum(power + bp.p_acc) * dt)
    e_loss = float(np.sum(bp.r_pack * cur * cur) * dt)
    # exact integral of the piecewise-linear Voc(SOC) between the two SOCs
    grid = np.union1d(np.asarray(bp.ocv_soc), [soc[0], soc[-1]])
    lo, hi = sorted((soc[-1], soc[0]))
    g = grid[(grid >= lo) & (grid <= hi)]
    vg = bp.n_series * np.interp(g, bp.ocv_soc, bp.ocv_cell)
    e_st = float(np.trapezoid(vg, g)) * bp.q_pack_ah * 3600.0
    if soc[-1] > soc[0]:
        e_st = -e_st
    scale = max(float(np.sum(np.abs(volt * cur)) * dt), 1.0)
    return {
        "e_terminal": e_term, "e_demand": e_dem, "e_loss": e_loss, "e_stored": e_st,
        "rel_err_terminal": abs(e_term - e_dem) / scale,
        "rel_err_stored": abs(e_st - (e_term + e_loss)) / scale,
        "soc": soc, "current": cur, "voltage": volt,
        "i_max": float(cur.max()), "i_min": float(cur.min()),
    }
