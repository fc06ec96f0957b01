"""Statistics of a campaign's KPI rows: per cell (maneuver x config) distributions, loss of
control and fallback rates, paired differences with bootstrap CIs, rank correlations.

KPI columns are found generically (every numeric column that is not an id, a sampled
parameter or bookkeeping). Timing KPIs (:func:`is_timing`: ``*_ns`` and ``*_ns_*``, e.g.
``alloc_call_ns_p99``, ``alloc_compute_ns_median``) are only pooled over runs whose timing came
from the same loop driver (the ``driver`` field of a row: a Python ``allocate`` call and a
compiled kernel's cycle count are not one quantity): a cell whose runs used both drivers gets
one row per driver for each timing KPI, and a paired difference of a timing KPI is taken only
over samples where both sides ran on the same driver.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_LOWER_IS_WORSE = ("rollover_margin", "shaft_stress_margin", "i_batt_min_a", "rollover_ay")
_NOT_KPIS = {"sample", "worker_pid", "wall_s", "case_s", "sim_cpu_s", "alloc_flops_exact", "duration_s",
             "n_steps", "alloc_suspect"}
_ID_COLS = ("run_id", "maneuver", "controller", "solver", "powertrain", "status", "error",
            "controller_used", "alloc_status_counts", "alloc_first_failure", "driver",
            "fast_path", "run_hash", "mu_source")
# the main KPIs of the tables and figures; every timing KPI's p99 joins them (main_kpis)
MAIN_KPIS = ("beta_max_deg", "beta_dev_max_deg", "r_err_rms_degs", "r_err_max_degs",
             "vx_err_max_kph", "e_total_kj", "slip_max", "path_dev_max_m")
# the summary's timing figures of every timing family X (X_median, X_p99, X_max per run):
# (summary key suffix, per-run source suffix, percentile over runs)
TIMING_SUMMARY = (("p50", "median", 50), ("p95_of_p99", "p99", 95), ("max", "max", 100))


def is_timing(kpi: str) -> bool:
    """A KPI measured in nanoseconds of some clock (``*_ns`` or ``*_ns_<stat>``): its value
    depends on the loop driver that measured it."""
    return kpi.endswith("_ns") or "_ns_" in kpi


def timing_families(cols: Mapping[str, Any]) -> list[str]:
    """The timing KPI families present: ``alloc_call_ns`` for ``alloc_call_ns_median`` etc."""
    out: dict[str, None] = {}
    for k in cols:
        if is_timing(k) and k.endswith("_median"):
            out.setdefault(k[: -len("_median")], None)
    return list(out)


def main_kpis(cols: Mapping[str, Any]) -> list[str]:
    """:data:`MAIN_KPIS` present in ``cols``, then each timing family's ``_p99``."""
    return ([k for k in MAIN_KPIS if k in cols]
            + [f"{f}_p99" for f in timing_families(cols) if f"{f}_p99" in cols])


def drivers(cols: Mapping[str, Any], n: int) -> np.ndarray:
    """The loop driver of each row (``""`` where the rows do not say)."""
    d = cols.get("driver")
    if d is None:
        return np.full(n, "", dtype=object)
    return np.array(["" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x)
                     for x in np.asarray(d, dtype=object)], dtype=object)


def _cfg_label(ctrl: str, solver: str) -> str:
    return ctrl + (f"-{solver}" if solver else "")


def _kpi_columns(cols: Mapping[str, np.ndarray]) -> list[str]:
    out = []
    for k, v in cols.items():
        if k in _ID_COLS or k in _NOT_KPIS or k.startswith("p_"):
            continue
        if np.asarray(v).dtype.kind in "fiu":
            out.append(k)
    return out


def _param_columns(cols: Mapping[str, np.ndarray]) -> list[str]:
    return [k for k, v in cols.items() if k.startswith("p_") and np.asarray(v).dtype.kind in "fiu"]


def loss_of_control(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float]) -> np.ndarray:
    """Per row: sideslip over Eq 7 by more than ``beta_dev_margin_deg`` (beta_dev_max_deg is
    None/NaN when never over: not a loss), or |beta| over ``spin_beta_deg`` (a spin)."""
    dev = np.nan_to_num(np.asarray(cols["beta_dev_max_deg"], dtype=float), nan=0.0)
    beta = np.nan_to_num(np.asarray(cols["beta_max_deg"], dtype=float), nan=0.0)
    return (dev > criteria["beta_dev_margin_deg"]) | (beta > criteria["spin_beta_deg"])


def _dist_row(v: np.ndarray, k: str) -> dict[str, Any]:
    v = v[np.isfinite(v)]
    r: dict[str, Any] = {"n": int(v.size)}
    if v.size:
        p5, med, p95 = np.percentile(v, [5, 50, 95])
        worst = v.min() if k in _LOWER_IS_WORSE else v.max()
        r.update(median=float(med), p5=float(p5), p95=float(p95), worst=float(worst))
    return r


def compute_stats(cols: Mapping[str, np.ndarray],
                  criteria: Mapping[str, float]) -> list[dict[str, Any]]:
    """One row per (maneuver, config, KPI) and one summary row per (maneuver, config).

    KPI rows: ``n`` (ok runs with a finite value), ``median``, ``p5``, ``p95``, ``worst``
    (max; min for margins and charge current), ``driver`` (the loop driver of the runs; a
    timing KPI of a cell that used both drivers gets one row per driver, never a pooled one).
    Summary rows (``kpi = "_summary"``): runs, ok, failed, loss-of-control rate over ok runs,
    fallback rate (share of ok runs with at least one allocator fallback) and fallback share
    of all allocation calls, ``drivers`` (the drivers its runs used), and for every timing
    family X present (``alloc_call_ns``, ``alloc_compute_ns``, ...): ``X_p50`` (median of the
    per-run medians), ``X_p95_of_p99`` and ``X_max`` over the runs of one driver (NaN, with
    ``timing_note``, when the cell mixes drivers: see the per-driver KPI rows).
    """
    if not cols:
        return []
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    drv = drivers(cols, len(ok))
    kpis = _kpi_columns(cols)
    fams = timing_families(cols)
    loc = loss_of_control(cols, criteria) if "beta_dev_max_deg" in cols else np.zeros(len(ok), bool)
    rows: list[dict[str, Any]] = []
    for m in sorted(set(man)):
        for c, s in sorted({(a, b) for a, b, mm in zip(ctrl, sol, man, strict=True) if mm == m}):
            sel = (man == m) & (ctrl == c) & (sol == s)
            sok = sel & ok
            nok = int(sok.sum())
            used = sorted(set(drv[sok]) - {""})
            mixed = len(used) > 1
            base = {"maneuver": m, "config": _cfg_label(c, s), "controller": c, "solver": s}
            fb = np.nan_to_num(np.asarray(cols.get("alloc_fallbacks", np.zeros(len(ok))),
                                          dtype=float)[sok])
            calls = np.nan_to_num(np.asarray(cols.get("alloc_calls", np.zeros(len(ok))),
                                             dtype=float)[sok])
            summ = {**base, "kpi": "_summary", "runs": int(sel.sum()), "ok": nok,
                    "failed": int((sel & ~ok).sum()),
                    "loc_rate": float(loc[sok].mean()) if nok else math.nan,
                    "fallback_run_rate": float((fb > 0).mean()) if nok else math.nan,
                    "fallback_call_share": float(fb.sum() / calls.sum()) if calls.sum() else
                    math.nan, "drivers": "+".join(used)}
            for fam in fams:
                for key, src, q in TIMING_SUMMARY:
                    v = np.asarray(cols.get(f"{fam}_{src}", np.full(len(ok), np.nan)),
                                   dtype=float)[sok]
                    v = v[np.isfinite(v)]
                    summ[f"{fam}_{key}"] = (float(np.percentile(v, q)) if v.size and not mixed
                                            else math.nan)
            if mixed and fams:
                summ["timing_note"] = ("runs on " + " and ".join(used) + " drivers: timing "
                                       "not pooled (per-driver rows)")
            rows.append(summ)
            for k in kpis:
                if is_timing(k) and mixed:  # one row per driver, never pooled
                    for d in used:
                        v = np.asarray(cols[k], dtype=float)[sok & (drv == d)]
                        rows.append({**base, "kpi": k, "driver": d, **_dist_row(v, k)})
                    continue
                v = np.asarray(cols[k], dtype=float)[sok]
                rows.append({**base, "kpi": k, "driver": "+".join(used), **_dist_row(v, k)})
    return rows


def bootstrap_median_ci(d: np.ndarray, rng: np.random.Generator, n_boot: int = 1000,
                        level: float = 0.95) -> tuple[float, float]:
    """BCa bootstrap CI of the median of ``d`` (the paired differences), by
    ``scipy.stats.bootstrap`` (bias-corrected and accelerated: better coverage than the
    percentile interval for the skewed KPI differences). Constant data: the point itself."""
    import warnings

    from scipy.stats import bootstrap

    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return math.nan, math.nan
    if d.size == 1 or np.all(d == d[0]):
        return float(d[0]), float(d[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BCa's degenerate-jackknife warning: handled below
        res = bootstrap((d,), np.median, n_resamples=n_boot, confidence_level=level,
                        method="BCa", random_state=rng, vectorized=True)
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa undefined (ties): percentile
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = bootstrap((d,), np.median, n_resamples=n_boot, confidence_level=level,
                            method="percentile", random_state=rng, vectorized=True)
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return lo, hi


def paired_comparisons(cols: Mapping[str, np.ndarray], seed: int,
                       kpis: Sequence[str] | None = None, n_boot: int = 1000,
                       order: Sequence[tuple[str, str]] | None = None) -> list[dict[str, Any]]:
    """Paired differences between configs on the same samples, per maneuver.

    For every pair (A, B) of configs with A before B in ``order`` (the campaign's configs:
    controllers then solvers, file order; without it alphabetical) and every KPI: the samples
    where both runs are ok and both values finite; ``d = B - A`` per sample; ``n``, ``median``
    of d, its 95% BCa bootstrap CI (scipy.stats.bootstrap) (``n_boot`` resamples,
    ``default_rng([seed, 1])``), and ``b_worse`` = share of samples with d > 0 (for margins,
    d < 0). A KPI None on one side (e.g. beta_dev_max_deg when never over Eq 7) counts as 0
    for ``beta_dev_max_deg`` and is skipped otherwise. A timing KPI is differenced only where
    both runs used the same loop driver (the samples left out are counted in ``note``)."""
    if not cols:
        return []
    rng = np.random.default_rng([seed, 1])
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    sample = np.asarray(cols["sample"]).astype(int)
    drv = drivers(cols, len(ok))
    kp = list(kpis) if kpis is not None else _kpi_columns(cols)
    out: list[dict[str, Any]] = []
    for m in sorted(set(man)):
        cfgs = sorted(set(zip(ctrl, sol, strict=True)))
        if order:  # the campaign's order: controllers, then solvers, as in the file
            rank = {tuple(cf): k for k, cf in enumerate(order)}
            cfgs.sort(key=lambda cf: (rank.get(cf, len(rank)), cf))
        cfgs = [cf for cf in cfgs if np.any((man == m) & (ctrl == cf[0]) & (sol == cf[1]))]
        for i in range(len(cfgs)):
            for j in range(i + 1, len(cfgs)):
                (ca, sa), (cb, sb) = cfgs[i], cfgs[j]
                ia = np.flatnonzero((man == m) & (ctrl == ca) & (sol == sa) & ok)
                ib = np.flatnonzero((man == m) & (ctrl == cb) & (sol == sb) & ok)
                common, pa_, pb_ = np.intersect1d(sample[ia], sample[ib], return_indices=True)
                ra, rb = ia[pa_], ib[pb_]
                for k in kp:
                    va = np.asarray(cols[k], dtype=float)[ra]
                    vb = np.asarray(cols[k], dtype=float)[rb]
                    if k == "beta_dev_max_deg":
                        va, vb = np.nan_to_num(va), np.nan_to_num(vb)
                    fin = np.isfinite(va) & np.isfinite(vb)
                    note = ""
                    if is_timing(k):  # a Python call time minus a kernel time means nothing
                        same = drv[ra] == drv[rb]
                        if not same.all():
                            note = f"{int((~same).sum())} sample(s) on different drivers left out"
                        fin &= same
                    d = vb[fin] - va[fin]
                    lo, hi = bootstrap_median_ci(d, rng, n_boot)
                    worse = (d < 0) if k in _LOWER_IS_WORSE else (d > 0)
                    out.append({"maneuver": m, "a": _cfg_label(ca, sa), "b": _cfg_label(cb, sb),
                                "kpi": k, "n": int(d.size),
                                "median": float(np.median(d)) if d.size else math.nan,
                                "ci_lo": lo, "ci_hi": hi,
                                "b_worse": float(worse.mean()) if d.size else math.nan,
                                **({"note": note} if note else {})})
    return out


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (``scipy.stats.spearmanr``) over the finite pairs; NaN when
    either side is constant or fewer than 3 pairs."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    f = np.isfinite(x) & np.isfinite(y)
    if f.sum() < 3 or np.ptp(x[f]) == 0 or np.ptp(y[f]) == 0:
        return math.nan
    return float(spearmanr(x[f], y[f]).statistic)

