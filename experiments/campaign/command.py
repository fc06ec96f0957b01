"""The one ``cmd_campaign``: ``alloc-bench [--solver A,B ...]`` (the default comparison) and
``alloc-bench campaign FILE.toml`` (a Monte Carlo campaign) through the same engine.

Exit codes: 0 every run ok; 1 a run failed (the others finish and are reported), an
allocator was flagged, or a Monte Carlo campaign is incomplete (re-run to resume); 2 bad usage
(one line naming the problem); 130 interrupted (completed runs stay on disk).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from experiments.campaign.executors import check_jobs, check_scheduler
from experiments.campaign.spec import CampaignError
from experiments.errors import UsageError
from experiments.reporting import outputs


def cmd_campaign(args: Any) -> int:
    """A campaign file (``args.file``): Monte Carlo; none: the default comparison."""
    if getattr(args, "file", None) is not None:
        return _monte_carlo(args)
    return _comparison(args)


# ---------------------------------------------------------------------------------------
# the default comparison


def _comparison(args: Any) -> int:
    import dataclasses

    from experiments import harness

    solvers: list[str] = args.solvers or ["fixed_point", "osqp"]
    maneuvers = harness.resolve_maneuvers(args.maneuver)
    specs = harness.default_specs(maneuvers, solvers, args.controller, args.powertrain,
                                  getattr(args, "mu_source", "true"))
    specs, notes = harness.drop_impossible(specs)
    if not specs:
        raise UsageError("nothing to run: the --controller/--powertrain filters exclude every run"
                         + (f" ({notes[0]})" if notes else ""))
    for n in notes:
        print(f"alloc-bench: note: {n}", file=sys.stderr)
    dl = harness.deadline(args)
    specs = [dataclasses.replace(sp, alloc_deadline_s=dl, **pf)
             for pf in harness.param_variants(args) for sp in specs]
    out = harness.out_dir(args.out)
    try:
        jobs = check_jobs(args.jobs) or (os.cpu_count() or 1)
    except CampaignError as exc:
        raise UsageError(str(exc)) from None
    plugins = tuple(args.plugin or ())
    harness.check_plan(specs, out, plugins)  # name clashes, paths out of --out: refused first
    t0 = time.perf_counter()
    try:
        quiet = args.json or bool(getattr(args, "quiet", None))
        rows, failures, not_done = harness.run_campaign(specs, out, jobs, plugins, quiet=quiet)
    except harness.CampaignInterrupted as ci:
        harness.finish(ci.rows, out, args.json, ci.failures, ci.not_done)
        return 130
    flagged = harness.finish(rows, out, args.json, failures, not_done)
    if not args.json:
        print(f"{len(rows)} runs in {time.perf_counter() - t0:.1f} s wall", file=sys.stderr)
    return 1 if failures or flagged else 0


# ---------------------------------------------------------------------------------------
# Monte Carlo


def _monte_carlo(args: Any) -> int:
    """``alloc-bench campaign FILE.toml [--executor local|dask] [--scheduler ADDRESS]
    [--out DIR] [--jobs N] [--runs N] [--retry-failed] [--no-report]``."""
    import experiments.campaign as pkg  # run_campaign and write_report by their public names
    from experiments.campaign.spec import load_campaign
    from experiments.campaign.store import ParquetStore, check_out, done_run_ids

    try:
        c = load_campaign(args.file, runs=args.runs)
        if args.scheduler is not None and args.executor != "dask":
            raise CampaignError("--scheduler: only with --executor dask")
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
        check_jobs(args.jobs)
        out = args.out if args.out is not None else Path("results") / "campaigns" / c.name
        try:
            out = outputs.check_out_dir(out)
        except outputs.OutputError as exc:
            raise CampaignError(str(exc)) from None
        check_out(c, out)  # campaign.json and the KPI parts, before a word is printed
        done_run_ids(out, store=ParquetStore(out, c.fingerprint(), create=False))
        if not args.json:
            print(f"campaign {c.name}: {c.n_runs} runs ({c.samples} samples x "
                  f"{len(c.maneuvers)} maneuvers x {len(c.configs)} configs) -> {out}",
                  file=sys.stderr)
        res = pkg.run_campaign(c, out, executor=args.executor, jobs=args.jobs,
                               scheduler=args.scheduler, plugins=tuple(args.plugin or ()),
                               retry_failed=args.retry_failed,
                               quiet=args.json or bool(getattr(args, "quiet", None)))
    except CampaignError as exc:
        raise UsageError(f"alloc-bench campaign: {exc}") from None
    except KeyboardInterrupt:
        print("alloc-bench campaign: interrupted; completed runs are on disk; re-run to resume",
              file=sys.stderr)
        return 130
    report = pkg.write_report(out, c, figures=not args.no_report) if not args.no_report else None
    summary = {"out": str(out), "total": res.total, "skipped": res.skipped, "ok": res.ok,
               "failed": res.failed, "lost": res.lost, "complete": res.complete,
               "wall_s": round(res.wall_s, 3), "report": str(report) if report else None,
               "message": res.message}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        rate = (res.ok + res.failed) / res.wall_s if res.wall_s > 0 else 0.0
        print(f"{res.ok + res.failed} runs in {res.wall_s:.1f} s ({rate:.2f} runs/s): {res.ok} ok, "
              f"{res.failed} failed, {res.skipped} already on disk; results: {out}"
              + (f", report: {report}" if report else ""))
        for rid, err in res.failures[:20]:
            print(f"alloc-bench campaign: run failed: {rid}: {err}", file=sys.stderr)
        if res.message:
            print(f"alloc-bench campaign: {res.message}", file=sys.stderr)
    return 0 if (res.complete and res.failed == 0 and _no_failed_on_disk(out)) else 1


def _no_failed_on_disk(out: Path) -> bool:
    from experiments.campaign.store import done_run_ids

    return done_run_ids(out, retry_failed=True) == done_run_ids(out)
