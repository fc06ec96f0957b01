"""The engine: plan -> resume -> execute -> store, for both kinds of campaign.

- :func:`run_campaign`: a Monte Carlo campaign (a :class:`~experiments.campaign.spec.Campaign`
  from a file) into a :class:`~experiments.campaign.store.ParquetStore`.
- :func:`run_comparison`: the default comparison (a list of RunSpecs, one run per cell, no
  variation) into a :class:`~experiments.campaign.store.RunDirStore`.

Both plan their cases (:mod:`~experiments.campaign.plan`), skip those the store holds
(``store.done``), run the rest through :func:`~experiments.campaign.executors.execute` (whose
workers call :func:`~experiments.campaign.worker.run_case`) and finish the store.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.campaign.executors import EXECUTORS, Execution, Progress, check_jobs, execute
from experiments.campaign.plan import all_ids, comparison_plan, longest_first, plan
from experiments.campaign.spec import Campaign, CampaignError
from experiments.campaign.store import ParquetStore, RunDirStore, check_out, done_run_ids, write_meta

log = logging.getLogger(__name__)


@dataclass
class RunOutcome:
    """What :func:`run_campaign` did: counts, and whether every run of the plan is on disk."""

    total: int
    skipped: int
    ok: int = 0
    failed: int = 0
    lost: int = 0  # in flight when a worker or the pool died (re-run to resume)
    wall_s: float = 0.0
    complete: bool = False
    message: str = ""
    failures: list[tuple[str, str]] = field(default_factory=list)
    damaged: dict[str, str] = field(default_factory=dict)  # KPI part name -> why unreadable
    start_s: float = 0.0  # executor start-up (pool or cluster) before the first submission


def run_campaign(c: Campaign, out: str | Path, *, executor: str = "local", jobs: int | None = None,
                 scheduler: str | None = None, client: Any = None, plugins: Sequence[str] = (),
                 retry_failed: bool = False, quiet: bool = False,
                 faults: Mapping[str, Any] | None = None) -> RunOutcome:
    """Run every case of ``c`` not yet recorded under ``out``; rows stream to ``out/kpis/``.

    ``executor``: ``local`` (process pool of ``jobs`` workers, default the core count) or
    ``dask`` (``client`` if given, else ``Client(scheduler)``, else a LocalCluster). A run
    that raises is recorded as failed; a worker process that dies takes the runs in flight
    with it (local: the campaign stops, ``complete`` is False, and a re-run resumes; dask: the
    scheduler reschedules them on the other workers).
    """
    if executor not in ("local", "dask"):
        raise CampaignError(f"--executor: must be local or dask, got {executor!r}")
    out = Path(out)
    check_out(c, out)
    probe = ParquetStore(out, c.fingerprint(), create=False, retry_failed=retry_failed)
    probe.load()  # foreign parts: CampaignError here, before anything is written
    out.mkdir(parents=True, exist_ok=True)
    write_meta(c, out)
    store = ParquetStore(out, c.fingerprint(), batch=c.batch, retry_failed=retry_failed)
    store.done_ids = probe.done_ids
    faults = dict(faults or {})
    plugins = tuple(plugins)

    def todo() -> Iterator[dict[str, Any]]:
        for case in plan(c, out, faults):
            if case["run_id"] not in store.done_ids:
                case["plugins"] = plugins
                yield case

    n_todo = c.n_runs - len(store.done_ids & all_ids(c))
    res = RunOutcome(total=c.n_runs, skipped=c.n_runs - n_todo, damaged=dict(probe.damaged))
    if probe.damaged:
        log.warning("campaign: %s (%d runs to do)", probe.damage_note(), n_todo)
    prog = Progress(n_todo, quiet, "alloc-bench campaign")
    ex = Execution()
    try:
        n_jobs = (os.cpu_count() or 1) if jobs is None else check_jobs(jobs)
        n_jobs = max(1, min(n_jobs, n_todo))  # never more workers than runs to do
        execute(todo(), store, executor=executor, jobs=n_jobs, scheduler=scheduler,
                client=client, progress=prog, into=ex)
    finally:
        prog.close()
        store.finish()
        _count(res, ex)
    res.complete = len(done_run_ids(out, store=store) & all_ids(c)) == c.n_runs
    if not res.complete and not res.message:
        res.message = "campaign incomplete; re-run the same command to resume"
    if store.damaged:
        res.damaged.update(store.damaged)
        res.message = (res.message + "; " if res.message else "") + store.damage_note()
    return res


def _count(res: RunOutcome, ex: Execution) -> None:
    res.ok, res.failed, res.lost = ex.ok, ex.failed, ex.lost
    res.failures, res.wall_s, res.start_s = list(ex.failures), ex.wall_s, ex.start_s
    res.message = ex.message


# ---------------------------------------------------------------------------------------
# the default comparison


@dataclass
class ComparisonOutcome:
    """What :func:`run_comparison` did. ``rows``: every case complete on disk (read back);
    ``failures``: (case, one line); ``not_done``: cases neither finished nor failed."""

    cases: list[dict[str, Any]]
    rows: list[dict[str, Any]]
    failures: list[tuple[dict[str, Any], str]]
    not_done: list[dict[str, Any]]
    skipped: int = 0
    execution: Execution | None = None
    interrupted: bool = False


def run_comparison(specs: Sequence[Any], out: Path, jobs: int, plugins: tuple[str, ...] = (),
                   quiet: bool = False, logger: logging.Logger | None = None,
                   cold: Callable[[], bool] | None = None, cold_note: str = "",
                   warn: bool = True) -> ComparisonOutcome:
    """Run every spec not complete on disk from the same inputs (the run hash in its
    ``kpis.json``), in the per-run folders of the SPEC. ``jobs == 1`` (or one run): in this
    process; else a local pool, the longest runs first. Never raises for a failed run;
    KeyboardInterrupt: ``interrupted`` with what is on disk (completed runs stay)."""
    lg = logger or log
    cases = comparison_plan(specs, out, plugins)
    out.mkdir(parents=True, exist_ok=True)
    store = RunDirStore(out)
    todo: list[dict[str, Any]] = []
    skipped = 0
    for case in cases:
        ok, why = store.done(case)
        if ok:
            skipped += 1
        else:
            todo.append(case)
            if why:
                lg.info("re-running %s: %s", case["label"], why)
    if skipped:
        lg.info("skipped %d run(s) already complete in %s from the same inputs (same run "
                "hash); use another --out to redo them", skipped, out)
    if todo and cold is not None and cold():
        lg.info(cold_note)
    jobs = max(1, min(jobs, len(todo)))
    prog = Progress(len(todo), quiet, lines=True)
    by_id = {c["run_id"]: c for c in cases}

    def on_row(case: dict[str, Any], row: dict[str, Any]) -> None:
        if warn and row.get("status") == "ok":
            w = store.warning(case)
            if w:
                lg.warning("%s: %s", case["label"], w)

    ex = Execution()
    interrupted = False
    try:
        execute(longest_first(todo), store, executor="inline" if jobs == 1 else "local",
                jobs=jobs, progress=prog, on_row=on_row, into=ex)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        prog.close()
    failures = [(by_id[rid], err) for rid, err in ex.failures]
    failures += [(by_id[rid], "worker process died") for rid in ex.lost_ids
                 if not interrupted and rid in by_id]
    rows = store.rows(cases)
    done_ids = {c["run_id"] for c in cases if store.done(c)[0]}
    failed_ids = {c["run_id"] for c, _ in failures}
    not_done = [c for c in todo if c["run_id"] not in done_ids and c["run_id"] not in failed_ids]
    return ComparisonOutcome(cases, rows, failures, not_done if interrupted else [], skipped,
                             ex, interrupted)


__all__ = ["EXECUTORS", "ComparisonOutcome", "RunOutcome", "run_campaign", "run_comparison"]
