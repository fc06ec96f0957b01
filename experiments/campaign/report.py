"""The campaign report.

- Monte Carlo (:func:`write_report`): ``report.md``, ``stats.csv``, ``paired.csv`` and
  ``figs/*.png`` from the KPI rows of a :class:`~experiments.campaign.store.ParquetStore`.
- The default comparison (:func:`write_comparison_report`): ``summary.csv`` and the
  seed-style ``report.md`` of :mod:`experiments.reporting.report` from the rows of the per-run folders.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.campaign.spec import _CRITERIA, Campaign
from experiments.campaign.stats import (
    _kpi_columns,
    _param_columns,
    compute_stats,
    drivers,
    is_timing,
    loss_of_control,
    main_kpis,
    paired_comparisons,
    spearman,
    timing_families,
)
from experiments.campaign.store import KpiStore, read_results
from experiments.reporting import outputs


def write_comparison_report(out: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """``summary.csv`` (one row per run) and ``report.md`` (the seed-style tables per
    maneuver and the allocator comparison), with the provenance of the hash of the run
    hashes."""
    from experiments.reporting import report

    if not rows:
        return
    report.write_summary(out, rows)
    hashes = sorted(str(r.get("run_hash", "")) for r in rows)
    h = hashlib.sha256(",".join(hashes).encode()).hexdigest()[:16]
    line = outputs.provenance_line(outputs.provenance(h)).replace("run hash",
                                                                   "hash of the run hashes")
    report.write_report(out, rows, provenance=line)


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _styled_figures(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float], figs: Path,
                    c: Campaign | None) -> list[Path]:
    """:func:`_figures` in the paper style of ``experiments.reporting.figures`` (fonts >= 7 pt, two
    columns wide, one colour per allocator, readable names)."""
    from matplotlib import rc_context

    from experiments.reporting.figure_style import STYLE

    with rc_context(STYLE):
        return _figures(cols, criteria, figs, c)


def _cfg_name(controller: str, solver: str) -> str:
    from experiments.reporting.figures import Run, display_name

    return display_name(Run("", controller, solver or None, None, Path(".")))


def _cfg_color(controller: str, solver: str):
    from experiments.reporting.figures import Run

    return Run("", controller, solver or None, None, Path(".")).color()


def _figures(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float], figs: Path,
             c: Campaign | None) -> list[Path]:
    from experiments.reporting.figure_style import COL2_IN, subplots  # a bare Figure: no pyplot

    files: list[Path] = []
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    drv = drivers(cols, len(ok))
    loc = loss_of_control(cols, criteria) if "beta_dev_max_deg" in cols else np.zeros(len(ok), bool)
    params: list[str] = []  # parameters that vary, without exact duplicates (mu vs mu_fl)
    for p in _param_columns(cols):
        x = np.asarray(cols[p], dtype=float)
        if np.nanstd(x) > 0 and not any(np.array_equal(x, np.asarray(cols[q], dtype=float),
                                                       equal_nan=True) for q in params):
            params.append(p)
    kpis = [k for k in _kpi_columns(cols) if k not in ("alloc_calls",)]

    def save(fig, name: str) -> None:
        path = figs / name
        with outputs.atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=150)
        files.append(path)

    for m in sorted(set(man)):
        cfgs = sorted({(a, b) for a, b, mm in zip(ctrl, sol, man, strict=True) if mm == m})
        labels = [_cfg_name(*cf) for cf in cfgs]
        colors = [_cfg_color(*cf) for cf in cfgs]
        sels = [(man == m) & (ctrl == a) & (sol == b) for a, b in cfgs]
        # 1. KPI distributions per config
        shown = main_kpis(cols)
        if shown:
            nc = 3
            nr = math.ceil(len(shown) / nc)
            fig, axes = subplots(nr, nc, figsize=(COL2_IN, 2.1 * nr + 0.4), squeeze=False)
            for ax, k in zip(axes.flat, shown, strict=False):
                data = []
                for s in sels:
                    sel_ok = s & ok
                    if is_timing(k) and len(set(drv[sel_ok]) - {""}) > 1:
                        data.append(np.array([]))  # two drivers' clocks: not one box
                        continue
                    v = np.asarray(cols[k], dtype=float)[sel_ok]
                    if k == "beta_dev_max_deg":
                        v = np.nan_to_num(v)
                    data.append(v[np.isfinite(v)])
                if any(d.size for d in data):
                    bp = ax.boxplot([d if d.size else [np.nan] for d in data], whis=(5, 95),
                                    patch_artist=True, medianprops={"color": "k"},
                                    flierprops={"markersize": 2})
                    for patch, col in zip(bp["boxes"], colors, strict=True):
                        patch.set_facecolor(col)
                    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=25, ha="right")
                ax.set_title(k)
            for ax in list(axes.flat)[len(shown):]:
                ax.axis("off")
            fig.suptitle(f"{m}: KPI distributions (box p25-p75, whiskers p5-p95)")
            save(fig, f"{m}_kpi_distributions.png")
        # 2. loss-of-control / failure rate against friction and speed
        fig, axes = subplots(1, 2, figsize=(COL2_IN, 2.9))
        for ax, pc, xl in ((axes[0], "p_mu_min", "lowest wheel mu"),
                           (axes[1], "p_speed0_kph", "initial speed [kph]")):
            if pc not in cols:
                ax.axis("off")
                continue
            x = np.asarray(cols[pc], dtype=float)
            xs = x[man == m]
            edges = np.unique(np.quantile(xs, np.linspace(0, 1, 7))) if xs.size else []
            if len(edges) < 2:
                edges = np.array([xs.min() - 1e-9, xs.max() + 1e-9]) if xs.size else []
            for lab, s, col in zip(labels, sels, colors, strict=True):
                centers, rate = [], []
                for e, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
                    last = e == len(edges) - 2  # half-open bins, the last one closed
                    b = s & (x >= lo) & ((x <= hi) if last else (x < hi))
                    if b.sum():
                        bad = (~ok[b]) | loc[b]
                        centers.append(0.5 * (lo + hi))
                        rate.append(float(bad.mean()))
                ax.plot(centers, rate, "o-", label=lab, color=col, markersize=3)
            ax.set_xlabel(xl)
            ax.set_ylabel("loss of control or failed run")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        h, lab_ = axes[0].get_legend_handles_labels()
        if h:
            fig.legend(h, lab_, loc="outside lower center", ncol=min(len(h), 4), frameon=False)
        fig.suptitle(f"{m}: failure rate (|beta| over Eq 7 by > "
                     f"{criteria['beta_dev_margin_deg']:g} deg, spin > "
                     f"{criteria['spin_beta_deg']:g} deg, or run failed)")
        save(fig, f"{m}_failure_vs_friction_speed.png")
        # 3. sensitivity: Spearman rank correlation of each KPI with each sampled parameter
        # (the main KPIs, one panel per config stacked: readable at two columns)
        skp = [k for k in main_kpis(cols) if k in kpis] or kpis
        if params and skp:
            mats: list[np.ndarray] = []
            for s in sels:
                mat = np.full((len(skp), len(params)), np.nan)
                for a, k in enumerate(skp):
                    y = np.asarray(cols[k], dtype=float)[s & ok]
                    for b, p in enumerate(params):
                        mat[a, b] = spearman(np.asarray(cols[p], dtype=float)[s & ok], y)
                mats.append(mat)
            keep = np.flatnonzero(np.any(np.isfinite(np.array(mats)), axis=(0, 2)))
            rows_k = [skp[a] for a in keep]
            if not rows_k:
                continue
            fig, axes = subplots(len(sels), 1, figsize=(COL2_IN, (0.14 * len(rows_k) + 0.45)
                                                        * len(sels) + 1.4), squeeze=False,
                                 sharex=True)
            for i, (ax, lab, mat) in enumerate(zip(axes[:, 0], labels, mats, strict=True)):
                im = ax.imshow(mat[keep], vmin=-1, vmax=1, cmap="RdBu_r", aspect="auto")
                ax.set_yticks(range(len(rows_k)), rows_k)
                ax.set_title(lab)
                ax.grid(False)
                if i == len(sels) - 1:
                    ax.set_xticks(range(len(params)), [p[2:] for p in params], rotation=60,
                                  ha="right")
            fig.colorbar(im, ax=list(axes[:, 0]), shrink=0.6, label="Spearman rho")
            fig.suptitle(f"{m}: sensitivity of the main KPIs to each sampled parameter")
            save(fig, f"{m}_sensitivity.png")
    return files


def write_report(out: str | Path, c: Campaign | None = None, n_boot: int = 1000,
                 figures: bool = True) -> Path:
    """Statistics of the KPI rows under ``out``: ``report.md``, ``stats.csv``, ``paired.csv``
    and ``figs/*.png``. Returns the report path."""
    out = Path(out)
    cols = read_results(out)
    meta = {}
    with contextlib.suppress(OSError, ValueError):
        meta = outputs.read_json(out / "campaign.json")
    criteria = dict(c.criteria if c is not None else meta.get("criteria", _CRITERIA))
    seed = c.seed if c is not None else int(meta.get("seed", 0))
    stats = compute_stats(cols, criteria)
    order = [tuple(x) for x in (c.configs if c is not None else meta.get("configs", []))]
    paired = paired_comparisons(cols, seed, n_boot=n_boot, order=order) if cols else []
    fams = timing_families(cols)
    timing_cols = [f"{f}_{k}" for f in fams for k in ("p50", "p95_of_p99", "max")]
    if stats:
        outputs.write_csv(out / "stats.csv", stats,
                          ["maneuver", "config", "controller", "solver", "kpi", "driver", "n",
                           "median", "p5", "p95", "worst", "runs", "ok", "failed", "loc_rate",
                           "fallback_run_rate", "fallback_call_share", "drivers",
                           *timing_cols, "timing_note"])
    if paired:
        outputs.write_csv(out / "paired.csv", paired)
    figs = _styled_figures(cols, criteria, out / "figs", c) if (figures and cols) else []
    L: list[str] = [f"# Campaign {meta.get('name', out.name)}", "",
                    outputs.provenance_line(outputs.provenance(meta.get("fingerprint"))), ""]
    probe = KpiStore(out, create=False)
    probe.read(["run_id"])
    if probe.damaged:
        L += [f"**Warning**: {probe.damage_note()}.", ""]
    if not cols:
        L += ["**No readable KPI rows** under `kpis/`: nothing to report.", ""]
    if cols and "alloc_suspect" in cols:
        sus = np.asarray(cols["alloc_suspect"], dtype=object)
        n_sus = int(sum(1 for v in sus if v is True))
        if n_sus:
            L += [f"**Warning**: {n_sus} run(s) whose allocator failed on more than 1% of its "
                  "calls (`alloc_suspect`; first reason in `alloc_first_failure`).", ""]
    if meta:
        L += [f"Source `{meta.get('source', '')}`, seed {meta.get('seed')}, "
              f"{meta.get('samples')} samples per maneuver and config, powertrain "
              f"{meta.get('powertrain')}, fingerprint `{meta.get('fingerprint')}`.", ""]
        if meta.get("dists") or meta.get("noise"):
            L += ["Sampled per run:", ""]
            L += [f"- `{k}`: {v}" for k, v in meta.get("dists", {}).items()]
            L += [f"- noise `{p}` {w}: {d}" for p, w, d in meta.get("noise", [])]
            L.append("")
    L += ["Definitions: **loss of control** = |beta| over the Eq 7 limit by more than "
          f"{criteria['beta_dev_margin_deg']:g} deg (`beta_dev_max_deg`) or |beta| over "
          f"{criteria['spin_beta_deg']:g} deg (spin), over ok runs. **fallback rate** = share of "
          "ok runs with at least one allocator fallback; fallback share = fallbacks / allocation "
          "calls. Timing (each `*_ns` family: `alloc_call_ns` the Python `allocate` call, "
          "`alloc_compute_ns` the allocator's own compute time): median of the per-run "
          "medians, p95 over runs of the per-run p99, and the largest, over runs of one loop "
          "driver only (a cell whose runs used both drivers is reported per driver). "
          "KPI tables: over ok runs with a finite value; "
          "p5/p95 are percentiles over runs; worst = max (min for margins and charge current).",
          ""]
    summ = [r for r in stats if r["kpi"] == "_summary"]
    if summ:
        th = "".join(f" {f} p50 [us] | {f} p95(p99) [us] | {f} max [us] |" for f in fams)
        L += ["## Summary per maneuver and config", "",
              "| maneuver | config | runs | ok | failed | loss of control | fallback runs | "
              "fallback calls | drivers |" + th,
              "|---|---|---|---|---|---|---|---|---|" + "---|" * (3 * len(fams))]
        for r in summ:
            tc = "".join(f" {_fmt(r[f'{f}_{k}'] / 1e3)} |" for f in fams
                         for k in ("p50", "p95_of_p99", "max"))
            L.append(f"| {r['maneuver']} | {r['config']} | {r['runs']} | {r['ok']} | "
                     f"{r['failed']} | {_fmt(r['loc_rate'])} | {_fmt(r['fallback_run_rate'])} | "
                     f"{_fmt(r['fallback_call_share'])} | {r.get('drivers') or '-'} |" + tc)
        notes = [f"- {r['maneuver']} {r['config']}: {r['timing_note']}" for r in summ
                 if r.get("timing_note")]
        L += [""] + (["Timing not pooled:", ""] + notes + [""] if notes else [])
    for m in sorted({r["maneuver"] for r in stats}):
        L += [f"## {m}: KPI distributions", "", "| KPI | config | n | median | p5 | p95 | worst |",
              "|---|---|---|---|---|---|---|"]
        for r in stats:
            if r["maneuver"] == m and r["kpi"] != "_summary" and r.get("n"):
                tag = f" ({r['driver']} driver)" if is_timing(r["kpi"]) and r.get("driver") else ""
                L.append(f"| {r['kpi']}{tag} | {r['config']} | {r['n']} | {_fmt(r.get('median'))} | "
                         f"{_fmt(r.get('p5'))} | {_fmt(r.get('p95'))} | {_fmt(r.get('worst'))} |")
        L.append("")
        pr = [r for r in paired if r["maneuver"] == m and r["n"] and r["kpi"] in main_kpis(cols)]
        if pr:
            L += [f"### {m}: paired differences (B - A on the same samples; median and 95% "
                  "bootstrap CI; all KPIs in paired.csv)", "",
                  "| A | B | KPI | n | median | 95% CI | share B worse |",
                  "|---|---|---|---|---|---|---|"]
            for r in pr:
                L.append(f"| {r['a']} | {r['b']} | {r['kpi']} | {r['n']} | {_fmt(r['median'])} | "
                         f"[{_fmt(r['ci_lo'])}, {_fmt(r['ci_hi'])}] | {_fmt(r['b_worse'])} |")
            L.append("")
    if cols:
        st = np.asarray(cols["status"]).astype(str)
        err = np.asarray(cols["error"]).astype(str)
        rid = np.asarray(cols["run_id"]).astype(str)
        bad = np.flatnonzero(st != "ok")
        if bad.size:
            L += ["## Failed runs", ""]
            L += [f"- `{rid[k]}`: {err[k]}" for k in bad[:50]]
            if bad.size > 50:
                L.append(f"- ... and {bad.size - 50} more (see kpis/)")
            L.append("")
    if figs:
        L += ["## Figures", ""] + [f"![{p.stem}](figs/{p.name})" for p in figs] + [""]
    path = out / "report.md"
    outputs.atomic_write_text(path, "\n".join(L))
    return path
