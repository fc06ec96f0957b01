"""Closed-loop KPIs of one run (SPEC "KPIs"; the seed's table columns of Fig 13-14, 41, 55-58).

``compute_kpis(ts, meta)`` takes one run's time series (one row per 1 ms control step, SI units and
radians, the columns of SPEC "Outputs") and its metadata, and returns a flat dict of KPIs with the
unit in the key. How each is computed:

Window. Every vehicle KPI is taken over the rows where ``ts["kpi_window"]`` is true (the loop
decides it, e.g. the span in which the VSC is active, as the seed's tables are; without the
column, the whole run). An empty window gives None for every peak/error KPI and 0.0 for the
energies (an integral over an empty set).

Tracking errors (desired - actual, over the window; "max" is the largest magnitude, "rms" is
``sqrt(mean(err^2))`` over the window's rows):

* ``vx_err_max_kph``, ``vx_err_rms_kph``: ``vx_des - vx`` in kph.
* ``r_err_max_degs``, ``r_err_rms_degs``: ``r_des - r`` in deg/s.

Sideslip: ``beta_max_deg`` = max |beta| [deg]; ``beta_dev_max_deg`` = max(|beta| - beta_max) [deg]
with ``beta_max`` the Eq 7 column, None when |beta| never exceeds it (the seed's "-").

Energy (Eq 8/9 and 61/62) [kJ]: from the plant's cumulative integrals ``e_brake`` (Eq 9/62,
sum of omega_i T_EHBi dissipated in the brakes), ``e_batt`` (integral of V I, positive = drawn
from the battery; the plant uses the terminal voltage, Eq 61 prints V_oc) and ``e_fuel`` (Eq 8,
fuel energy omega T / eta of the engine). Row k is the control step that runs from t_k to
t_{k+1}, so the energy of the window is the sum of ``e[k+1] - e[k]`` over window rows k (the
last row has no successor and adds nothing). ``e_traction_kj`` is the battery energy for the
hybrid (and ideal) powertrain, the fuel energy for ``conventional``; ``e_brake_kj`` the brake
energy; ``e_total_kj`` their sum. Without an ``e_brake`` column, Eq 9 is integrated directly
as ``sum_i |omega_i| T_ehb_i dt`` (rectangles, dt = t[k+1] - t[k]). Without the needed
traction column ``e_traction_kj`` (and the total) is None.

Slip: ``slip_max_<w>`` = max |s_w| over the window, ``slip_max`` their max. ``slip_bound_viol_max``
= max(|s_w| - slip_bound_w) over the rows where an allocation bound is given (finite
``slip_bound_*``; all such rows, window or not), clipped at 0 (0.0 when never over); None when
the run has no bound (no allocation). ``slip_des_bound_viol_max`` is the same for the desired
slip ``s_des_*`` (what the allocator was asked to keep inside the bound).

Half-shafts: ``twist_max_deg`` = max |twist| over the per-wheel columns ``twist_fl..rr`` (or the
per-axle ``twist_f, twist_r`` when those are absent) [deg]. ``shaft_stress_max_mpa``: the second
Eq 114, ``tau = r phi G / l``, taken from, in this order: stress columns in the series
(``tau_fl..rr`` or ``tau_f, tau_r`` [Pa]); twist with ``meta["shaft_k"]`` (torsional stiffness,
so ``G/l = k/J``: ``tau = k phi r / J``, what ``plant.driveline.shaft_stress`` reports); twist with
``meta["shaft_G"]`` and ``meta["shaft_length"]`` (the printed form); half-shaft torque ``T_hs_*``
with ``tau = |T| r / J``. ``r`` is ``meta["shaft_radius"]`` (alias ``r_shaft``, or half of
``d_shaft``/``d_hs``), ``J`` is ``meta["shaft_J"]`` (alias ``J_shaft``; default ``pi r^4 / 2``,
a solid shaft); ``shaft_k`` may come as ``k_hs`` and ``shaft_G`` as ``G`` (the field names of
``plant.driveline.DrivelineParams``). None when none of these is available.
``shaft_stress_margin`` = 1 - stress / ``meta["yield_mpa"]`` (by default :func:`shaft_yield_mpa`).

Battery: ``i_batt_max_a`` (peak discharge, positive), ``i_batt_min_a`` (peak charge, negative),
``soc_swing`` = max(soc) - min(soc) (fraction, not %).

Roll (Section 5.6): ``phi_max_deg`` = max |phi| [deg]; ``ay_max`` = max |ay| [m/s^2];
``rollover_ay`` = Eq 116 ``g (t/2 - h sin phi) / (h cos phi)`` with ``t = meta["track"]``,
``h = meta["h_cg"]`` and, as the seed does, phi = the run's maximum roll angle;
``rollover_margin`` = 1 - ay_max / rollover_ay (positive = below the threshold).

Path: ``path_dev_max_m`` = max |y - y_des| over the window; None without a ``y_des`` column.

Allocator figures (over every allocation call of the run, window or not: a call is a row with
a finite ``alloc_iter``): ``alloc_calls``; the time of the Python ``allocate`` call
``alloc_call_ns_median/_p99/_max`` [ns] (Python driver only: None from the compiled driver) and
the allocator's own compute time ``alloc_compute_ns_median/_p99/_max`` [ns] (the in-house
kernel's time, an external solver's reported solve time; None where it reports none): two
different clocks, never pooled;
``alloc_iter_median/_max``; ``alloc_flops_median/_max`` with ``alloc_flops_exact`` from
``meta["flops_exact"]`` (True = counted, False = estimated); ``alloc_viol_max`` (max bound
violation), ``alloc_err_max`` (max ``||Bu - v||``), ``alloc_gap_median/_max`` (objective gap to
the exact reference, over the calls where it is defined: ``experiments/sim/gaps.py``) and
``alloc_gap_calls`` (how many calls have a defined gap: 0 for an allocator of another
criterion); ``alloc_polished_calls`` (calls whose answer is the certificate's polished KKT
point, ``alloc_polished``) and ``alloc_raw_gap_max`` (the largest gap of the solver's own
answers, ``alloc_raw_gap``: what the solver delivered before the certificate);
``alloc_fallbacks`` (rows with ``alloc_fallback`` true); ``alloc_status_counts`` (dict
status -> count). Without any call: ``alloc_calls`` = 0, ``alloc_fallbacks`` = 0,
``alloc_polished_calls`` = 0, ``alloc_status_counts`` = {}, the rest None.

Faults (issue 17, experiments/sim/fault_kpis.py): ``fault_fx_err_rms`` [N],
``fault_mz_err_rms`` [N m], ``fault_alloc_err_rms`` over the fault window; None without faults.

Also: ``duration_s`` (run length), ``window_s`` (window length, rows x dt), ``n_steps``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from experiments.sim.fault_kpis import FAULT_KPI_KEYS, fault_kpis
from plant.constants import G

__all__ = ["KPI_KEYS", "WHEELS", "KpiError", "compute_kpis", "rollover_threshold"]

WHEELS = ("fl", "fr", "rl", "rr")
MS_TO_KPH = 3.6


@functools.lru_cache(maxsize=1)
def shaft_yield_mpa() -> float:
    """The half-shaft shear yield [MPa] of the default powertrain, read from its one home,
    ``plant/data/powertrain.toml`` (``tau_yield``, seed Section 5.4); a run's own driveline
    value reaches the KPIs as ``meta["yield_mpa"]``."""
    from plant.params import data_path, read_toml

    doc = read_toml(data_path("powertrain.toml"))
    return min(float(doc[f"driveline_{a}"]["tau_yield"]) for a in ("front", "rear")) / 1e6

REQUIRED = ("t", "vx", "vx_des", "r", "r_des", "beta", "beta_max")

KPI_KEYS: tuple[str, ...] = (
    "vx_err_max_kph", "vx_err_rms_kph", "r_err_max_degs", "r_err_rms_degs",
    "beta_max_deg", "beta_dev_max_deg", "e_traction_kj", "e_brake_kj", "e_total_kj",
    "slip_max", *(f"slip_max_{w}" for w in WHEELS), "slip_bound_viol_max",
    "slip_des_bound_viol_max", "twist_max_deg", "shaft_stress_max_mpa", "shaft_stress_margin",
    "i_batt_max_a", "i_batt_min_a", "soc_swing", "phi_max_deg", "ay_max", "rollover_ay",
    "rollover_margin", "path_dev_max_m",
    "alloc_calls", "alloc_call_ns_median", "alloc_call_ns_p99", "alloc_call_ns_max",
    "alloc_compute_ns_median", "alloc_compute_ns_p99", "alloc_compute_ns_max", "alloc_iter_median",
    "alloc_iter_max", "alloc_flops_median", "alloc_flops_max", "alloc_flops_exact",
    "alloc_viol_max", "alloc_err_max", "alloc_gap_median", "alloc_gap_max", "alloc_gap_calls",
    "alloc_fallbacks", "alloc_polished_calls", "alloc_raw_gap_max",
    "alloc_status_counts", "duration_s", "window_s", "n_steps",
    *FAULT_KPI_KEYS,
)


class KpiError(ValueError):
    """A time series or metadata the KPIs cannot be computed from (one-line message)."""


def _f(x: Any) -> float | None:
    """Plain float, or None for None/NaN/inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _absmax(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


def _rms(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _col(ts: Mapping[str, np.ndarray], name: str, n: int) -> np.ndarray | None:
    if name not in ts:
        return None
    a = np.asarray(ts[name])
    if a.shape != (n,):
        raise KpiError(f"timeseries column {name!r} has shape {a.shape}, expected ({n},)")
    return a


def _fcol(ts: Mapping[str, np.ndarray], name: str, n: int) -> np.ndarray | None:
    a = _col(ts, name, n)
    if a is None:
        return None
    try:
        return a.astype(float)
    except (TypeError, ValueError):
        raise KpiError(f"timeseries column {name!r} is not numeric") from None


def rollover_threshold(track: float, h_cg: float, phi: float = 0.0, g: float = G) -> float:
    """Eq 116: lateral acceleration [m/s^2] that starts roll-over at roll angle ``phi`` [rad]."""
    return g * (0.5 * track - h_cg * math.sin(phi)) / (h_cg * math.cos(phi))


def _window_energy(e: np.ndarray, win: np.ndarray) -> float:
    """Sum of e[k+1] - e[k] over window rows k (row k owns the step t_k -> t_{k+1})."""
    if e.size < 2:
        return 0.0
    de = np.diff(e)
    de = np.where(np.isfinite(de), de, 0.0)
    return float(np.sum(de[win[:-1]]))


def _window_integral(y: np.ndarray, t: np.ndarray, win: np.ndarray) -> float:
    """Rectangle rule: sum of y[k] (t[k+1] - t[k]) over window rows k."""
    if y.size < 2:
        return 0.0
    dt = np.diff(t)
    yk = np.where(np.isfinite(y[:-1]), y[:-1], 0.0)
    return float(np.sum((yk * dt)[win[:-1]]))


def _meta_float(meta: Mapping[str, Any], key: str) -> float | None:
    v = meta.get(key)
    if v is None:
        return None
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise KpiError(f"meta[{key!r}] must be a number, got {v!r}") from None
    return x if math.isfinite(x) else None


def _first(meta: Mapping[str, Any], *keys: str) -> float | None:
    for k in keys:
        v = _meta_float(meta, k)
        if v is not None:
            return v
    return None


def _shaft_stress_pa(ts: Mapping[str, np.ndarray], n: int, win: np.ndarray,
                     meta: Mapping[str, Any], twists: list[np.ndarray]) -> float | None:
    """Peak |tau| [Pa] by the second Eq 114 (see the module docstring for the order)."""
    taus = [c for nm in (*(f"tau_{w}" for w in WHEELS), "tau_f", "tau_r")
            if (c := _fcol(ts, nm, n)) is not None]
    if taus:
        return _absmax(np.concatenate([c[win] for c in taus]))
    r = _first(meta, "shaft_radius", "r_shaft")
    if r is None:
        d = _first(meta, "d_shaft", "d_hs")
        r = None if d is None else 0.5 * d
    if r is None:
        return None
    J = _first(meta, "shaft_J", "J_shaft")
    if J is None:
        J = math.pi * r ** 4 / 2.0  # solid round shaft
    k = _first(meta, "shaft_k", "k_hs")
    Gs, ln = _first(meta, "shaft_G", "G"), _meta_float(meta, "shaft_length")
    if twists and (k is not None or (Gs is not None and ln is not None)):
        tw = _absmax(np.concatenate([c[win] for c in twists]))
        if tw is None:
            return None
        if k is not None:
            return k * tw * r / J  # second Eq 114 with G/l = k/J
        return r * tw * Gs / ln  # second Eq 114 as printed
    ths = [c for w in WHEELS if (c := _fcol(ts, f"T_hs_{w}", n)) is not None]
    if ths:
        tq = _absmax(np.concatenate([c[win] for c in ths]))
        return None if tq is None else tq * r / J  # tau = T r / J
    return None


def _alloc_kpis(ts: Mapping[str, np.ndarray], n: int, meta: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {k: None for k in KPI_KEYS if k.startswith("alloc_")}
    out["alloc_calls"] = 0
    out["alloc_fallbacks"] = 0
    out["alloc_gap_calls"] = 0
    out["alloc_polished_calls"] = 0
    out["alloc_status_counts"] = {}
    fe = meta.get("flops_exact")
    out["alloc_flops_exact"] = None if fe is None else bool(fe)
    it = _fcol(ts, "alloc_iter", n)
    if it is None:
        return out
    calls = np.isfinite(it)
    ncall = int(np.count_nonzero(calls))
    out["alloc_calls"] = ncall
    fb = _col(ts, "alloc_fallback", n)
    if fb is not None:
        fbv = np.asarray(fb)
        if fbv.dtype == object:
            fbv = np.array([bool(x) if x is not None and x == x else False for x in fbv])
        else:
            fbv = np.where(np.isfinite(fbv.astype(float)), fbv.astype(float), 0.0) != 0
        out["alloc_fallbacks"] = int(np.count_nonzero(fbv))
    st = _col(ts, "alloc_status", n)
    if st is not None:
        counts: dict[str, int] = {}
        for s in st:
            if s is None or (isinstance(s, float) and not math.isfinite(s)):
                continue
            s = s.decode() if isinstance(s, bytes) else str(s)
            if s and s not in ("nan", "None"):
                counts[s] = counts.get(s, 0) + 1
        out["alloc_status_counts"] = dict(sorted(counts.items()))
    if ncall == 0:
        return out
    for clock in ("alloc_call_ns", "alloc_compute_ns"):
        c = _fcol(ts, clock, n)
        if c is None:
            continue
        x = c[calls & np.isfinite(c) & (c >= 0)]  # compute_ns -1: the solver reports none
        if x.size:
            out[f"{clock}_median"] = float(np.median(x))
            out[f"{clock}_p99"] = float(np.percentile(x, 99))
            out[f"{clock}_max"] = float(np.max(x))

    def stats(name: str, median: str | None, mx: str) -> None:
        c = _fcol(ts, name, n)
        if c is None:
            return
        v = c[np.isfinite(c)]
        if v.size:
            if median:
                out[median] = float(np.median(v))
            out[mx] = float(np.max(v))

    stats("alloc_iter", "alloc_iter_median", "alloc_iter_max")
    stats("alloc_flops", "alloc_flops_median", "alloc_flops_max")
    stats("alloc_viol", None, "alloc_viol_max")
    stats("alloc_err", None, "alloc_err_max")
    stats("alloc_gap", "alloc_gap_median", "alloc_gap_max")
    g = _fcol(ts, "alloc_gap", n)
    out["alloc_gap_calls"] = int(np.isfinite(g[calls]).sum()) if g is not None else 0
    stats("alloc_raw_gap", None, "alloc_raw_gap_max")
    pol = _col(ts, "alloc_polished", n)
    out["alloc_polished_calls"] = (int(np.count_nonzero(np.nan_to_num(
        np.asarray(pol, dtype=float)) > 0.5)) if pol is not None else 0)
    return out


def compute_kpis(ts: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> dict[str, Any]:
    """The KPIs of one closed-loop run (see the module docstring for every definition).

    ``ts``: ``{column: 1-D array}``, one row per control step (SI, radians). ``meta``:
    ``powertrain``, ``track``, ``h_cg``, ``shaft_radius``, ``shaft_J``/``shaft_k``/``shaft_G``+
    ``shaft_length``, ``yield_mpa``, ``flops_exact``, ... (missing ones give None KPIs).
    Returns ``{key: float | int | bool | None}`` plus ``alloc_status_counts`` (a dict).
    """
    if not isinstance(ts, Mapping):
        raise KpiError("compute_kpis: ts must be a mapping of column name to array")
    missing = [c for c in REQUIRED if c not in ts]
    if missing:
        raise KpiError(f"compute_kpis: timeseries lacks column {missing[0]!r}")
    n = int(np.asarray(ts["t"]).shape[0]) if np.ndim(ts["t"]) == 1 else -1
    if n < 0:
        raise KpiError("compute_kpis: column 't' must be 1-D")
    t = _fcol(ts, "t", n)
    wcol = _col(ts, "kpi_window", n)
    if wcol is None:
        win = np.ones(n, dtype=bool)
    else:
        wv = np.asarray(wcol)
        win = (np.nan_to_num(wv.astype(float)) != 0) if wv.dtype != bool else wv.copy()
    nw = int(np.count_nonzero(win))
    out: dict[str, Any] = {k: None for k in KPI_KEYS}
    out["n_steps"] = n
    out["duration_s"] = float(t[-1] - t[0]) if n >= 2 else 0.0
    dt = float(np.median(np.diff(t))) if n >= 2 else 0.0
    out["window_s"] = nw * dt

    def w(name: str) -> np.ndarray | None:
        c = _fcol(ts, name, n)
        return None if c is None else c[win]

    # tracking errors: desired - actual
    if nw:
        ev = (w("vx_des") - w("vx")) * MS_TO_KPH
        er = np.degrees(w("r_des") - w("r"))
        out["vx_err_max_kph"], out["vx_err_rms_kph"] = _absmax(ev), _rms(ev)
        out["r_err_max_degs"], out["r_err_rms_degs"] = _absmax(er), _rms(er)
        beta, bmax = w("beta"), w("beta_max")
        out["beta_max_deg"] = _absmax(np.degrees(beta))
        over = np.abs(beta) - bmax
        over = over[np.isfinite(over)]
        if over.size and np.max(over) > 0.0:
            out["beta_dev_max_deg"] = float(np.degrees(np.max(over)))

    # energy (Eq 8/9, 61/62)
    e_b = _fcol(ts, "e_brake", n)
    if e_b is not None:
        e_brake = _window_energy(e_b, win)
    else:
        e_brake = 0.0
        have = False
        for wh in WHEELS:
            om, tb = _fcol(ts, f"omega_{wh}", n), _fcol(ts, f"T_ehb_{wh}", n)
            if om is not None and tb is not None:
                have = True
                e_brake += _window_integral(np.abs(om) * np.abs(tb), t, win)  # Eq 9
        e_brake = e_brake if have else None
    conventional = str(meta.get("powertrain", "hybrid")) == "conventional"
    e_tr_col = _fcol(ts, "e_fuel" if conventional else "e_batt", n)
    e_tr = None if e_tr_col is None else _window_energy(e_tr_col, win)
    out["e_brake_kj"] = None if e_brake is None else e_brake / 1e3
    out["e_traction_kj"] = None if e_tr is None else e_tr / 1e3
    if e_brake is not None and e_tr is not None:
        out["e_total_kj"] = (e_tr + e_brake) / 1e3

    # slip
    smax = []
    for wh in WHEELS:
        c = w(f"s_{wh}")
        if c is not None and nw:
            out[f"slip_max_{wh}"] = _absmax(c)
            if out[f"slip_max_{wh}"] is not None:
                smax.append(out[f"slip_max_{wh}"])
    out["slip_max"] = max(smax) if smax else None
    for key, prefix in (("slip_bound_viol_max", "s"), ("slip_des_bound_viol_max", "s_des")):
        viol: float | None = None
        for wh in WHEELS:
            b, s = _fcol(ts, f"slip_bound_{wh}", n), _fcol(ts, f"{prefix}_{wh}", n)
            if b is None or s is None:
                continue
            m = np.isfinite(b) & np.isfinite(s)
            if np.any(m):
                v = float(np.max(np.abs(s[m]) - b[m]))
                viol = max(viol if viol is not None else 0.0, v, 0.0)
        out[key] = viol

    # half-shafts
    twists = [c for wh in WHEELS if (c := _fcol(ts, f"twist_{wh}", n)) is not None]
    if not twists:
        twists = [c for nm in ("twist_f", "twist_r") if (c := _fcol(ts, nm, n)) is not None]
    if nw:
        if twists:
            tw = _absmax(np.concatenate([c[win] for c in twists]))
            out["twist_max_deg"] = None if tw is None else math.degrees(tw)
        tau = _shaft_stress_pa(ts, n, win, meta, twists)
        if tau is not None:
            out["shaft_stress_max_mpa"] = tau / 1e6
            ymp = _meta_float(meta, "yield_mpa") or shaft_yield_mpa()
            out["shaft_stress_margin"] = 1.0 - (tau / 1e6) / ymp

    # battery
    ib, soc = w("I_batt"), w("soc")
    if ib is not None and nw:
        ibf = ib[np.isfinite(ib)]
        if ibf.size:
            out["i_batt_max_a"], out["i_batt_min_a"] = float(ibf.max()), float(ibf.min())
    if soc is not None and nw:
        sf = soc[np.isfinite(soc)]
        if sf.size:
            out["soc_swing"] = float(sf.max() - sf.min())

    # roll-over (Eq 115-116)
    phi, ay = w("phi"), w("ay")
    if phi is not None and nw:
        pm = _absmax(phi)
        out["phi_max_deg"] = None if pm is None else math.degrees(pm)
    if ay is not None and nw:
        out["ay_max"] = _absmax(ay)
    track, h = _meta_float(meta, "track"), _meta_float(meta, "h_cg")
    if track is not None and h is not None and h > 0 and nw:
        pm = math.radians(out["phi_max_deg"]) if out["phi_max_deg"] is not None else 0.0
        thr = rollover_threshold(track, h, pm)
        out["rollover_ay"] = thr
        if out["ay_max"] is not None and thr > 0:
            out["rollover_margin"] = 1.0 - out["ay_max"] / thr

    # path deviation
    yd, y = w("y_des"), w("y")
    if yd is not None and y is not None and nw:
        out["path_dev_max_m"] = _absmax(y - yd)

    out.update(_alloc_kpis(ts, n, meta))
    out.update(fault_kpis(ts, meta))  # issue 17: experiments/sim/fault_kpis.py
    return {k: (_f(v) if isinstance(v, float) else v) for k, v in out.items()}
