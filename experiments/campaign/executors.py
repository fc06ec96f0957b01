"""Executors: where the cases run, and the one progress display.

:func:`execute` feeds cases to ``inline`` (this process, one after the other: no pool to
start; the default comparison with ``--jobs 1`` and ``alloc-bench run``), ``local`` (a
process pool of ``jobs`` workers) or ``dask`` (``client`` if given, else ``Client(scheduler)``,
else a LocalCluster of ``jobs`` single-threaded worker processes). At most ``2 x workers``
cases are in flight, so memory stays flat however long the plan. Each finished row goes to
``store.add``; the store flushes when due.

A case that raises is a failed row (the worker never raises). A worker process that dies
takes the cases in flight with it: ``local`` stops, counts them ``lost`` and says so (a re-run
resumes); ``dask`` reschedules them on the other workers.

Pool start-up: workers are forked (Linux) after the parent has imported the simulation
(:func:`preload`), so a worker starts with the plant, controllers and allocators imported and
numba's compiled functions loaded from the cache, once, in the parent, instead of once per
worker.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from experiments.campaign.spec import CampaignError

EXECUTORS = ("inline", "local", "dask")
MAX_JOBS_PER_CORE = 4  # chosen: more workers than 4 per core only thrash (each holds a plant)
_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")


def max_jobs() -> int:
    return max(8, MAX_JOBS_PER_CORE * (os.cpu_count() or 1))


def check_jobs(jobs: int | None, what: str = "--jobs") -> int | None:
    """Refuse ``--jobs`` below 1 or above :func:`max_jobs` (one-line CampaignError)."""
    if jobs is None:
        return None
    if jobs < 1:
        raise CampaignError(f"{what}: must be >= 1, got {jobs}")
    if jobs > max_jobs():
        raise CampaignError(f"{what}: {jobs} workers is more than {max_jobs()} "
                            f"({MAX_JOBS_PER_CORE} per core on this machine)")
    return jobs


def check_scheduler(address: str) -> str:
    """A Dask scheduler address: ``[tcp|tls|ws|wss|inproc|ucx]://host:port`` or
    ``host:port`` (one-line CampaignError otherwise)."""
    import re

    m = re.fullmatch(r"(?:([a-z]+)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", address)
    if m is None or (m.group(1) and m.group(1) not in _SCHEMES) or int(m.group(3)) > 65535:
        raise CampaignError(f"--scheduler {address!r}: not a scheduler address (expected "
                            f"tcp://host:port or host:port; schemes: {', '.join(_SCHEMES)})")
    return address


# ---------------------------------------------------------------------------------------
# the progress display


class Progress:
    """A rich progress bar on a terminal (runs done, failed, running, time left); otherwise
    one plain line per finished run (``lines``: the default comparison) or a line every 10 s
    (logs, CI: long Monte Carlo campaigns); nothing when ``quiet``."""

    def __init__(self, total: int, quiet: bool, title: str = "alloc-bench",
                 lines: bool = False) -> None:
        self.total, self.quiet, self.lines = total, quiet, lines
        self.done = self.failed = 0
        self.t0 = self.last = time.perf_counter()
        self._bar = None
        if not quiet and total and sys.stderr.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn(f"[bold]{title}"), BarColumn(),
                                     MofNCompleteColumn(),
                                     TextColumn("{task.fields[failed]} failed"),
                                     TimeRemainingColumn(), transient=True)
            self._bar.start()
            self._task = self._bar.add_task("runs", total=total, failed=0)

    def update(self, ok: bool, label: str = "", wall: float | None = None) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        if self._bar is not None:
            self._bar.update(self._task, advance=1, failed=self.failed)
            return
        if self.quiet:
            return
        if self.lines:
            w = f" {wall:.1f}s" if wall is not None and math.isfinite(wall) else ""
            print(f"[{self.done}/{self.total}] {'done' if ok else 'FAILED'} {label}{w}",
                  file=sys.stderr, flush=True)
            return
        now = time.perf_counter()
        if now - self.last < 10.0 and self.done != self.total:
            return
        self.last = now
        rate = self.done / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        print(f"[campaign] {self.done}/{self.total} runs ({self.failed} failed), "
              f"{rate:.2f} runs/s, ETA {eta:.0f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


# ---------------------------------------------------------------------------------------
# what an execution did


@dataclass
class Execution:
    """Counts of one :func:`execute` (the engines' outcomes are built from it)."""

    ok: int = 0
    failed: int = 0
    lost: int = 0  # in flight when a worker or the pool died (re-run to resume)
    lost_ids: list[str] = field(default_factory=list)
    message: str = ""
    failures: list[tuple[str, str]] = field(default_factory=list)  # (run id, error)
    wall_s: float = 0.0
    start_s: float = 0.0  # pool start-up: from execute() to the first submission
    rows: list[dict[str, Any]] = field(default_factory=list)  # with keep_rows


def preload() -> None:
    """Import, in this process before a pool forks, what every worker needs: the loop, the
    allocators' registry, the KPIs, the writers (pyarrow) and the provenance (git commit,
    library versions), so that each worker starts with them instead of importing them again.

    And numba's own set-up: its typing and target contexts (the registries of every numpy and
    Python function it can compile, and the scipy BLAS it checks for) are built at the first
    call of any compiled function, about 0.35 s per process; one call of a trivial cached
    kernel here builds them once, before the fork (a worker's first run went from 0.93 to
    0.40-0.50 s).

    Not numba's compiled code: a dispatcher loads it from the cache at its first call, per
    process. Loading every cached overload up front was tried and is worse: it took 2.3 s of
    CPU for 240 overloads of 210 dispatchers, and the run after it was 4x slower (1.4 -> 5.2 s
    CPU), presumably because the dispatchers then also hold overloads of other array layouts
    and pick those; the lazy load costs about 0.4 s per worker and configuration."""
    import pyarrow.parquet  # noqa: F401

    import allocators  # noqa: F401
    import experiments.sim.alloc_guard  # noqa: F401
    import experiments.sim.columns  # noqa: F401
    import experiments.sim.kpis  # noqa: F401
    import experiments.sim.loop  # noqa: F401
    import experiments.sim.problem_log  # noqa: F401
    from allocators import available
    from experiments.reporting import outputs

    available()  # the registry: builtins and entry points, once, before the fork
    outputs.provenance()  # cached per process: the git commit and library versions, once
    from allocators.kernel_abi import ticks

    ticks()  # numba's typing and target contexts, once, before the fork


def _worker_init(parent: int) -> None:
    """Local pool worker: die with the parent (Linux PR_SET_PDEATHSIG), so a parent killed
    with SIGKILL leaves no orphaned workers; elsewhere a best effort."""
    import signal

    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def execute(cases: Iterable[dict[str, Any]], store: Any, *, executor: str = "local",
            jobs: int = 1, scheduler: str | None = None, client: Any = None,
            progress: Progress | None = None, on_row: Callable | None = None,
            keep_rows: bool = False, into: Execution | None = None) -> Execution:
    """Run ``cases`` (see the module docstring); rows go to ``store.add`` and ``on_row``.
    ``into``: the Execution to fill (what it holds survives a KeyboardInterrupt)."""
    if executor not in EXECUTORS:
        raise CampaignError(f"--executor: must be local or dask, got {executor!r}")
    ex = into if into is not None else Execution()
    t0 = time.perf_counter()

    def take(case: dict[str, Any], row: dict[str, Any]) -> None:
        store.add(row)
        ok = row.get("status") == "ok"
        if ok:
            ex.ok += 1
        else:
            ex.failed += 1
            ex.failures.append((case["run_id"], row.get("error", "")))
        if keep_rows:
            ex.rows.append(row)
        if progress is not None:
            progress.update(ok, case.get("label", case["run_id"]), row.get("wall_s"))
        if on_row is not None:
            on_row(case, row)

    try:
        if executor == "inline":
            _run_inline(cases, store, take, ex)
        elif executor == "local":
            _run_local(cases, jobs, store, take, ex)
        else:
            _run_dask(cases, jobs, scheduler, client, store, take, ex)
    finally:
        store.flush(force=True)
        ex.wall_s = time.perf_counter() - t0
    return ex


def _run_inline(cases: Iterable[dict[str, Any]], store: Any, take: Callable,
                ex: Execution) -> None:
    from experiments.campaign import worker

    for case in cases:
        try:
            row = worker.run_case(case, store)
        except KeyboardInterrupt:
            ex.lost += 1
            ex.lost_ids.append(case["run_id"])
            raise
        take(case, row)
        store.flush()


def _run_local(cases: Iterable[dict[str, Any]], jobs: int, store: Any, take: Callable,
               ex: Execution) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from experiments.campaign.worker import run_case

    if jobs < 1:
        raise CampaignError(f"--jobs: must be >= 1, got {jobs}")
    window = 2 * jobs
    pending: dict[Any, dict[str, Any]] = {}
    t0 = time.perf_counter()
    fork = "fork" in mp.get_all_start_methods()
    if fork:
        preload()
    ctx = mp.get_context("fork") if fork else None

    def collect(futures: Iterable[Any]) -> bool:
        """Record the finished futures; True when the pool broke."""
        broken = False
        for f in list(futures):
            case = pending.pop(f, None)
            try:
                row = f.result()
            except BrokenProcessPool:
                broken = True
                ex.lost += 1
                if case is not None:
                    ex.lost_ids.append(case["run_id"])
                continue
            take(case, row)
        return broken

    with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init,
                             initargs=(os.getpid(),), mp_context=ctx) as pool:
        it: Iterator[dict[str, Any]] = iter(cases)
        exhausted = False
        ex.start_s = time.perf_counter() - t0
        try:
            while True:
                broken = False
                while not exhausted and len(pending) < window:
                    case = next(it, None)
                    if case is None:
                        exhausted = True
                        break
                    try:
                        pending[pool.submit(run_case, case, store)] = case
                    except BrokenProcessPool:
                        broken = True
                        break
                if not pending and not broken:
                    break
                if not broken:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    broken = collect(finished)
                if broken:  # keep what finished, count the rest as lost
                    wait(pending, timeout=5.0)
                    collect([f for f in pending if f.done()])
                    ex.lost += len(pending)
                    ex.lost_ids += [c["run_id"] for c in pending.values()]
                    store.flush(force=True)
                    ex.message = (f"a worker process died; {ex.lost} runs in flight were not "
                                  f"recorded; re-run the same command to resume")
                    pool.shutdown(wait=False, cancel_futures=True)
                    return
                store.flush()
        except KeyboardInterrupt:
            for f in pending:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            ex.lost += len(pending)
            ex.lost_ids += [c["run_id"] for c in pending.values()]
            raise


def _run_dask(cases: Iterable[dict[str, Any]], jobs: int, scheduler: str | None, client: Any,
              store: Any, take: Callable, ex: Execution) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover
        raise CampaignError("--executor dask: needs dask.distributed "
                            "(pip install 'dask[distributed]')") from None
    from experiments.campaign.worker import failed_row, run_case

    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if client is None:
            if scheduler:
                try:
                    client = stack.enter_context(Client(scheduler, timeout="20s"))
                except (OSError, TimeoutError, ValueError, TypeError) as exc:
                    raise CampaignError(f"--scheduler {scheduler}: cannot connect "
                                        f"({type(exc).__name__})") from None
            else:
                cluster = stack.enter_context(LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True,
                    dashboard_address=None, silence_logs=40))
                client = stack.enter_context(Client(cluster))
        nthreads = sum(client.nthreads().values()) or jobs
        window = 2 * nthreads
        it = iter(cases)
        ac = as_completed()
        by_key: dict[str, dict[str, Any]] = {}  # future key -> case

        def submit(case: dict[str, Any]) -> None:
            fut = client.submit(run_case, case, store, pure=False,
                                key=f"campaign-run-{case['run_id']}-{os.urandom(4).hex()}")
            by_key[fut.key] = case
            ac.add(fut)

        ex.start_s = time.perf_counter() - t0
        for _ in range(window):
            case = next(it, None)
            if case is None:
                break
            submit(case)
        try:
            for fut in ac:
                case = by_key.pop(fut.key)
                try:
                    row = fut.result()
                except Exception as exc:  # KilledWorker: the run killed every worker it met
                    row = failed_row(case, exc)
                take(case, row)
                fut.release()
                store.flush()
                case = next(it, None)
                if case is not None:
                    submit(case)
        except KeyboardInterrupt:
            ex.lost += ac.count()
            ex.lost_ids += [c["run_id"] for c in by_key.values()]
            raise
