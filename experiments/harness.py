"""The harness: campaigns of closed-loop runs, in parallel, with results on disk.

``cmd_campaign`` is ``alloc-bench [--solver A,B]``: every selected maneuver with the
proposed VSC for each solver (hybrid), Fuzzy1 and Fuzzy2 (conventional), stock (hybrid and
conventional) and none (hybrid), the seed's whole comparison. Runs go to a process pool
(``--jobs``, default the number of cores); each finished run is written atomically under
``<out>/<maneuver>/<controller>[-<solver>][@conventional]/`` (``timeseries.parquet`` then
``kpis.json``, which marks it complete); a re-run with the same ``--out`` skips complete runs.
At the end ``summary.csv`` and ``report.md`` are written and the tables printed.

Exit codes: 0 all runs done; 1 a run failed (the others finish and are reported); 2 bad
usage (raised as UsageError by the CLI); 130 interrupted (completed runs stay on disk).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path
from typing import Any

from experiments import outputs
from experiments.errors import UsageError
from experiments.loop import CONTROLLERS, RunSpec, SimulationError, simulate

log = logging.getLogger(__name__)


def _usage(msg: str) -> Exception:
    """The CLI's UsageError (exit 2, one line)."""
    return UsageError(msg)


def default_specs(maneuvers: list[str], solvers: list[str], controllers: list[str] | None,
                  powertrains: list[str] | None, mu_source: str = "true") -> list[RunSpec]:
    """The SPEC's default campaign, narrowed by the filters."""
    out: list[RunSpec] = []
    for m in maneuvers:
        plan: list[RunSpec] = [RunSpec(m, "proposed", s, "hybrid", mu_source=mu_source)
                               for s in solvers]
        plan += [RunSpec(m, "fuzzy1", None, "conventional"), RunSpec(m, "fuzzy2", None, "conventional"),
                 RunSpec(m, "stock", None, "hybrid"), RunSpec(m, "stock", None, "conventional"),
                 RunSpec(m, "none", None, "hybrid")]
        for sp in plan:
            if controllers and sp.controller not in controllers:
                continue
            if powertrains and sp.powertrain not in powertrains:
                continue
            out.append(sp)
    # a controller asked for explicitly with a powertrain the default plan lacks: add it
    for m in maneuvers:
        for c in controllers or ():
            for pt in powertrains or ():
                sols = solvers if c == "proposed" else [None]
                for s in sols:
                    sp = RunSpec(m, c, s, pt, mu_source=mu_source if c == "proposed" else "true")
                    if sp not in out:
                        out.append(sp)
    return out


def impossible(sp: RunSpec) -> str | None:
    """Why a run makes no sense (None when it does): the proposed VSC drives the two
    motors of the hybrid (Chapter 5: it allocates slips that the motors and the brakes
    realise), so it has no conventional variant; an allocator that needs the vehicle context
    (``Allocator.needs_context``: ``wheel_select``) serves the stock VSCs, not the proposed
    one, which poses a bare Eq 91 problem."""
    if sp.controller != "proposed":
        return None
    if sp.powertrain != "hybrid":
        return ("the proposed VSC needs the hybrid powertrain (it drives the two motors; "
                "the stock VSCs are the brake-only ones)")
    if sp.solver:
        from allocators import RegistryError, get

        try:
            cls = get(sp.solver)
        except RegistryError:
            return None  # reported by the solver check
        cls = getattr(cls, "func", cls)
        if getattr(cls, "needs_context", False):
            return (f"{sp.solver} needs the vehicle context of the stock VSCs (it serves "
                    "fuzzy1, fuzzy2, stock), not the proposed VSC's allocation problem")
    return None


def drop_impossible(specs: list[RunSpec]) -> tuple[list[RunSpec], list[str]]:
    """(the runs that make sense, one note per kind of skipped run)."""
    keep: list[RunSpec] = []
    notes: dict[str, list[str]] = {}
    for sp in specs:
        why = impossible(sp)
        if why is None:
            keep.append(sp)
        else:
            notes.setdefault(why, []).append(sp.label())
    out = []
    for why, labels in notes.items():
        few = ", ".join(labels[:3]) + (f" and {len(labels) - 3} more" if len(labels) > 3 else "")
        out.append(f"skipped {len(labels)} run(s) that cannot be made ({few}): {why}")
    return keep, out


def spec_dir(out: Path, sp: RunSpec, maneuver_name: str) -> Path:
    """The run's directory; a name that would leave ``out`` is refused (OutputError)."""
    pt = sp.powertrain if sp.powertrain != "hybrid" else None
    d = outputs.run_dir(out, maneuver_name, sp.controller, sp.solver, pt)
    if not d.resolve().is_relative_to(out.resolve()):
        raise outputs.OutputError(f"run directory {d} would be outside --out {out}")
    return d


def _maneuver_name(sp: RunSpec) -> str:
    return _maneuver_info(sp.maneuver)[0]


def _maneuver_info(maneuver: str) -> tuple[str, str]:
    """(name, resolved source file) of a maneuver."""
    from experiments.maneuvers import load_maneuver

    m = load_maneuver(maneuver)
    return m.name, str(Path(m.source).resolve())


def _param_files() -> list[Path]:
    """The parameter files every run reads (plant/data/*.toml, vsc/data/*.toml)."""
    from importlib import resources

    files: list[Path] = []
    for pkg in ("plant", "vsc"):
        d = Path(str(resources.files(pkg) / "data"))
        files += sorted(d.glob("*.toml"))
    return files


def _plugin_digest(spec: str) -> str:
    p = Path(spec)
    if p.is_file():
        return outputs.file_digest(p)
    import importlib.util

    try:
        found = importlib.util.find_spec(spec)
    except (ImportError, ValueError):
        found = None
    if found is not None and found.origin and Path(found.origin).is_file():
        return outputs.file_digest(found.origin)
    return spec


def run_inputs(sp: RunSpec, plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """Everything that defines a run, each item as a value or a file digest (SPEC "Outputs"):
    maneuver file content, controller, powertrain, allocator and options, friction source,
    parameter files, plugin files, package version (and the loop's own settings)."""
    _, src = _maneuver_info(sp.maneuver)
    params = {f"{f.parent.parent.name}/{f.name}": outputs.file_digest(f) for f in _param_files()}
    return {
        "maneuver_file": outputs.file_digest(src), "controller": sp.controller,
        "powertrain": sp.powertrain, "allocator": sp.solver or "", "mu_source": sp.mu_source,
        "exact_gap": sp.exact_gap, "dt": sp.dt, "alloc_deadline_s": sp.alloc_deadline_s,
        "variation": repr(sp.variation), "parameter_files": params,
        **({"vehicle_file": outputs.file_digest(sp.vehicle_file)} if sp.vehicle_file else {}),
        **({"vsc_file": outputs.file_digest(sp.vsc_file)} if sp.vsc_file else {}),
        "plugins": {pl: _plugin_digest(pl) for pl in plugins},
        "version": outputs.package_version(),
    } | ({"record_problems": True} if sp.record_problems else {})


def run_hash(inputs: dict[str, Any]) -> str:
    import hashlib
    import json

    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def run_one(sp: RunSpec, out: str, plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """Worker: simulate, compute KPIs, write the run atomically; return the summary row."""
    from allocators import load_plugin
    from experiments.alloc_guard import FAILED_SHARE_FLAG
    from experiments.columns import field_metadata
    from experiments.kpis import compute_kpis

    for pl in plugins:
        load_plugin(pl)
    inputs = run_inputs(sp, plugins)
    h = run_hash(inputs)
    res = simulate(sp)
    kpis = compute_kpis(res.timeseries, res.meta)
    kpis["wall_s"] = res.wall_s
    g = res.meta.get("alloc_guard") or {}
    calls = int(g.get("calls", 0))
    kpis["alloc_failed"] = int(g.get("failed", 0))
    kpis["alloc_clipped"] = int(g.get("clipped", 0))
    kpis["alloc_deadline_misses"] = int(g.get("deadline_misses", 0))
    kpis["alloc_suspect"] = bool(calls and kpis["alloc_failed"] > FAILED_SHARE_FLAG * calls)
    row = {"maneuver": res.meta["maneuver"], "controller": sp.controller,
           "controller_used": res.meta["controller_used"], "powertrain": sp.powertrain,
           "solver": sp.solver or "", "mu_source": sp.mu_source, **kpis, "run_hash": h}
    d = spec_dir(Path(out), sp, res.meta["maneuver"])
    prov = outputs.provenance(h)
    import json

    if res.problems is not None:  # before kpis.json: a run cut short stays incomplete
        from experiments.problem_log import PROBLEMS_NAME, write_problems

        d.mkdir(parents=True, exist_ok=True)
        write_problems(d / PROBLEMS_NAME, res.problems, res.timeseries["t"], {"run_hash": h})
    else:  # a stale recording of an earlier run must not pass for this one's
        from experiments.problem_log import PROBLEMS_NAME

        (d / PROBLEMS_NAME).unlink(missing_ok=True)
    outputs.write_run(d, res.timeseries,
                      kpis | {"run": row_meta(sp, res.meta), "row": row, "run_hash": h,
                              "run_inputs": inputs, "provenance": prov,
                              "alloc_guard": g, "alloc_warning": res.meta.get("alloc_warning")},
                      {"run_hash": h, "provenance": json.dumps(prov, sort_keys=True)},
                      field_meta=field_metadata)
    return row


def row_meta(sp: RunSpec, meta: dict[str, Any]) -> dict[str, Any]:
    return {"spec": asdict(sp), "meta": meta}


def _row_from_disk(d: Path, sp: RunSpec, name: str) -> dict[str, Any]:
    """The summary row stored in the run's kpis.json (every column, skipped runs too)."""
    k = outputs.read_json(d / "kpis.json")
    if isinstance(k.get("row"), dict):
        return k["row"]
    for key in ("run", "run_hash", "run_inputs", "provenance", "alloc_guard", "alloc_warning"):
        k.pop(key, None)
    return {"maneuver": name, "controller": sp.controller,
            "controller_used": k.get("controller_used", sp.controller),
            "powertrain": sp.powertrain, "solver": sp.solver or "", "mu_source": sp.mu_source, **k}


def stored_state(d: Path, inputs: dict[str, Any]) -> tuple[bool, str]:
    """(complete from the same inputs, why not): compares the stored run hash and names
    which inputs changed."""
    if not d.exists():
        return False, ""
    if not outputs.is_complete(d):
        return False, "incomplete on disk"
    try:
        k = outputs.read_json(d / "kpis.json")
    except (OSError, ValueError):
        return False, "kpis.json unreadable"
    if k.get("run_hash") == run_hash(inputs):
        return True, ""
    old = k.get("run_inputs")
    if not isinstance(old, dict):
        return False, "stored without a run hash (older version)"
    changed = sorted(key for key in set(old) | set(inputs) if old.get(key) != inputs.get(key))
    return False, "inputs changed: " + (", ".join(changed) or "run hash")


COLD_START_NOTE = ("compiling the plant and allocators, once, about 30 s (kept in numba's "
                   "cache: later runs start at once)")


def numba_cache_cold() -> bool:
    """True when numba's on-disk cache holds no compiled plant step (the first run compiles
    the plant, the VSC and the allocators: about 30 s on 2 cores)."""
    from experiments.numba_cache import cold

    return cold()


class _Progress:
    """A rich progress bar on a terminal; one plain line per finished run otherwise."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.done, self.quiet = total, 0, quiet
        self.tty = sys.stderr.isatty() and not quiet
        self._bar = None
        if self.tty:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("[bold]alloc-bench"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[running]} running"), TimeRemainingColumn(),
                                 transient=True)
            self._bar.start()
            self._task = self._bar.add_task("runs", total=total, running=0)

    def update(self, label: str, ok: bool, running: int, wall: float | None = None) -> None:
        self.done += 1
        if self._bar is not None:
            self._bar.update(self._task, advance=1, running=running)
        elif not self.quiet:
            w = f" {wall:.1f}s" if wall is not None else ""
            print(f"[{self.done}/{self.total}] {'done' if ok else 'FAILED'} {label}{w}",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


MAX_JOBS_PER_CORE = 4  # chosen: more workers than 4 per core only thrash (each holds a plant)


def max_jobs() -> int:
    return max(8, MAX_JOBS_PER_CORE * (os.cpu_count() or 1))


def check_jobs(jobs: int | None, what: str = "--jobs") -> int | None:
    """Refuse ``--jobs`` below 1 or above :func:`max_jobs` (one line)."""
    if jobs is None:
        return None
    if jobs < 1:
        raise _usage(f"{what}: must be >= 1, got {jobs}")
    if jobs > max_jobs():
        raise _usage(f"{what}: {jobs} workers is more than {max_jobs()} "
                     f"({MAX_JOBS_PER_CORE} per core on this machine)")
    return jobs


def plan_runs(specs: list[RunSpec], out: Path, plugins: tuple[str, ...] = ()
              ) -> tuple[dict[RunSpec, Path], dict[RunSpec, dict[str, Any]]]:
    """Directory and inputs of every spec, before anything runs: refuses (UsageError) two
    maneuver files with the same name and any directory that would leave ``out``."""
    by_name: dict[str, str] = {}
    dirs: dict[RunSpec, Path] = {}
    inputs: dict[RunSpec, dict[str, Any]] = {}
    for sp in specs:
        name, src = _maneuver_info(sp.maneuver)
        if by_name.setdefault(name, src) != src:
            raise _usage(f"--maneuver: {by_name[name]} and {src} both have name {name!r} "
                         "(their results would overwrite each other); rename one")
        try:
            dirs[sp] = spec_dir(out, sp, name)
        except outputs.OutputError as exc:
            raise _usage(str(exc)) from None
        inputs[sp] = run_inputs(sp, plugins)
    return dirs, inputs


def _warn_run(d: Path, label: str) -> None:
    """The one warning line of a run whose allocator failed, was clipped or was late."""
    try:
        w = outputs.read_json(d / "kpis.json").get("alloc_warning")
    except (OSError, ValueError):
        return
    if w:
        log.warning("%s: %s", label, w)


def run_campaign(specs: list[RunSpec], out: Path, jobs: int, plugins: tuple[str, ...] = (),
                 quiet: bool = False) -> tuple[list[dict[str, Any]], list[tuple[RunSpec, str]],
                                               list[RunSpec]]:
    """Run every spec not complete on disk from the same inputs (the run hash in kpis.json);
    returns (rows, failures, not_done). The rows are read back from every run's kpis.json,
    so a summary has the same columns whether its runs were skipped or just run."""
    dirs, inputs = plan_runs(specs, out, plugins)
    out.mkdir(parents=True, exist_ok=True)
    failures: list[tuple[RunSpec, str]] = []
    todo: list[RunSpec] = []
    skipped = 0
    for sp in dict.fromkeys(specs):
        ok, why = stored_state(dirs[sp], inputs[sp])
        if ok:
            skipped += 1
        else:
            todo.append(sp)
            if why:
                log.info("re-running %s: %s", sp.label(), why)
    if skipped:
        log.info("skipped %d run(s) already complete in %s from the same inputs (same run "
                 "hash); use another --out to redo them", skipped, out)
    if todo and numba_cache_cold():
        log.info(COLD_START_NOTE)
    prog = _Progress(len(todo), quiet)
    finished: list[RunSpec] = []
    not_done: list[RunSpec] = []
    jobs = max(1, min(jobs, len(todo)))

    def done_ok(sp: RunSpec, wall: float | None) -> None:
        finished.append(sp)
        prog.update(sp.label(), True, 0, wall)
        _warn_run(dirs[sp], sp.label())

    try:
        if jobs <= 1:
            for sp in todo:
                try:
                    r = run_one(sp, str(out), plugins)
                    done_ok(sp, r.get("wall_s"))
                except KeyboardInterrupt:
                    raise
                except (Exception, SystemExit) as exc:  # a failed run is reported; others go on
                    failures.append((sp, _one_line(exc)))
                    prog.update(sp.label(), False, 0)
        else:
            from experiments.campaign import _worker_init

            with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init,
                                     initargs=(os.getpid(),)) as pool:
                pending: dict[Future, RunSpec] = {pool.submit(run_one, sp, str(out), plugins): sp
                                                  for sp in todo}
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for f in done:
                            sp = pending.pop(f)
                            try:
                                r = f.result()
                                done_ok(sp, r.get("wall_s"))
                            except (Exception, SystemExit) as exc:
                                failures.append((sp, _one_line(exc)))
                                prog.update(sp.label(), False, min(len(pending), jobs))
                except KeyboardInterrupt:
                    for f in pending:
                        f.cancel()
                    not_done = list(pending.values())
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    except KeyboardInterrupt:
        prog.close()
        failed = {sp for sp, _ in failures}
        not_done = not_done or [sp for sp in todo if sp not in finished and sp not in failed]
        raise CampaignInterrupted(_rows_on_disk(specs, dirs, inputs), failures,
                                  not_done) from None
    prog.close()
    return _rows_on_disk(specs, dirs, inputs), failures, not_done


def _rows_on_disk(specs: list[RunSpec], dirs: dict[RunSpec, Path],
                  inputs: dict[RunSpec, dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for sp in dict.fromkeys(specs):
        if stored_state(dirs[sp], inputs[sp])[0]:
            rows.append(_row_from_disk(dirs[sp], sp, _maneuver_name(sp)))
    return rows


class CampaignInterrupted(Exception):
    def __init__(self, rows, failures, not_done) -> None:
        super().__init__("interrupted")
        self.rows, self.failures, self.not_done = rows, failures, not_done


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, (SimulationError, ValueError)):
        return f"{type(exc).__name__}: {exc}".splitlines()[0]
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}".splitlines()[0]


def _resolve_maneuvers(names: list[str] | None) -> list[str]:
    """Built-in names (case-insensitive) or files; an unknown name gets a "did you mean"."""
    from experiments.cli import _suggest
    from experiments.maneuvers import ManeuverError, builtin_maneuvers, load_maneuver

    builtin = builtin_maneuvers()
    if not names:
        return builtin
    out = []
    for n in names:
        is_file = n.endswith(".toml") or "/" in n or "\\" in n
        if not is_file and n not in builtin and n.lower() in builtin:
            n = n.lower()
        try:
            load_maneuver(n)
        except ManeuverError as exc:
            raise _usage(str(exc) + ("" if is_file else _suggest(n, builtin))) from None
        out.append(n)
    return list(dict.fromkeys(out))


def _finish(rows: list[dict[str, Any]], out: Path, as_json: bool, failures, not_done) -> int:
    """Write summary.csv and report.md from the stored rows, print; returns the number of
    runs flagged because their allocator failed on more than a small share of calls."""
    from experiments import report
    from experiments.alloc_guard import FAILED_SHARE_FLAG

    rows = sorted(rows, key=lambda r: (r["maneuver"], r["controller"], r["solver"], r["powertrain"]))
    if rows:
        report.write_summary(out, rows)
        hashes = sorted(str(r.get("run_hash", "")) for r in rows)
        import hashlib

        h = hashlib.sha256(",".join(hashes).encode()).hexdigest()[:16]
        prov = outputs.provenance(h)
        line = outputs.provenance_line(prov).replace("run hash", "hash of the run hashes")
        report.write_report(out, rows, provenance=line)
    flagged = [r for r in rows if r.get("alloc_suspect")]
    if as_json:
        import json

        print(json.dumps({"out": str(out), "runs": rows,
                          "failed": [{"run": sp.label(), "error": e} for sp, e in failures],
                          "not_done": [sp.label() for sp in not_done],
                          "flagged": [_row_label(r) for r in flagged]},
                         default=outputs.to_jsonable, indent=1))
    else:
        if rows:
            print_tables(rows)
        print(f"\nresults: {out}  (summary.csv, report.md)")
    for sp, err in failures:
        print(f"alloc-bench: run failed: {sp.label()}: {err}", file=sys.stderr)
    if flagged:
        print(f"alloc-bench: {len(flagged)} run(s) flagged (alloc_suspect in summary.csv): the "
              f"allocator failed on more than {FAILED_SHARE_FLAG:.0%} of its calls: "
              + ", ".join(_row_label(r) for r in flagged), file=sys.stderr)
    if not_done:
        print("alloc-bench: not done: " + ", ".join(sp.label() for sp in not_done), file=sys.stderr)
    return len(flagged)


def print_tables(rows: list[dict[str, Any]]) -> None:
    """The report's tables on the terminal as ``rich`` tables (per maneuver: seed-style KPIs,
    then the allocators), then the findings; wide enough not to wrap when piped."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from experiments import report

    con = Console(width=None if sys.stdout.isatty() else 240, highlight=False, soft_wrap=False)
    rs = report._rows(rows)
    for m, mr in report._by_maneuver(rs).items():
        for title, (head, body) in ((m, report._seed_style(mr, m, with_seed=False)),
                                    (f"{m}: allocators", report._alloc_table(mr))):
            if not body:
                continue
            t = Table(title=escape(title), title_justify="left", header_style="bold")
            for i, h in enumerate(head):
                t.add_column(escape(h), justify="left" if i <= (1 if "allocators" in title else 0)
                             else "right", overflow="fold")
            for b in body:
                t.add_row(*(escape(str(c)) for c in b))
            con.print(t)
    f = report.findings(rs)
    if f:
        con.print("Findings:")
        for line in f:
            con.print(escape(f"- {line}"))


def _row_label(r: dict[str, Any]) -> str:
    s = f"{r['maneuver']}/{r['controller']}"
    return s + (f"-{r['solver']}" if r.get("solver") else "") + f"@{r['powertrain']}"


def _out_dir(arg: str | None) -> Path:
    out = arg if arg is not None else outputs.default_out_dir()
    try:
        return outputs.check_out_dir(out)
    except outputs.OutputError as exc:
        raise _usage(str(exc)) from None


def param_files(args: argparse.Namespace) -> dict[str, str | None]:
    """``--vehicle``/``--vsc`` checked (the loaders parse them now: one line on a bad file) and
    resolved: RunSpec fields ``vehicle_file``/``vsc_file``."""
    from plant.params import load_vehicle
    from vsc import params as vp
    from vsc.allocation_step import load_allocation_params

    out: dict[str, str | None] = {"vehicle_file": None, "vsc_file": None}
    for flag, key, loaders in (("vehicle", "vehicle_file", (load_vehicle,)),
                               ("vsc", "vsc_file", (vp.load_all, load_allocation_params))):
        f = getattr(args, flag, None)
        if not f:
            continue
        try:
            for load in loaders:
                load(f)
        except ValueError as exc:
            raise _usage(f"--{flag}: {exc}") from None
        out[key] = str(Path(f).resolve())
    return out


def _deadline(args: argparse.Namespace) -> float:
    from experiments.alloc_guard import DEFAULT_DEADLINE_S

    ms = getattr(args, "alloc_deadline_ms", None)
    if ms is None:
        return DEFAULT_DEADLINE_S
    if not (ms > 0 and ms < 1e7):
        raise _usage(f"--alloc-deadline-ms: must be > 0 (and finite), got {ms!r}")
    return ms / 1e3


def cmd_campaign(args: argparse.Namespace) -> int:
    import dataclasses

    solvers: list[str] = args.solvers or ["fixed_point", "osqp"]
    maneuvers = _resolve_maneuvers(args.maneuver)
    specs = default_specs(maneuvers, solvers, args.controller, args.powertrain,
                          getattr(args, "mu_source", "true"))
    specs, notes = drop_impossible(specs)
    if not specs:
        raise _usage("nothing to run: the --controller/--powertrain filters exclude every run"
                     + (f" ({notes[0]})" if notes else ""))
    for n in notes:
        print(f"alloc-bench: note: {n}", file=sys.stderr)
    dl = _deadline(args)
    pf = param_files(args)
    specs = [dataclasses.replace(sp, alloc_deadline_s=dl,
                                 **{k: v for k, v in pf.items() if v}) for sp in specs]
    out = _out_dir(args.out)
    jobs = check_jobs(args.jobs) or (os.cpu_count() or 1)
    plugins = tuple(args.plugin or ())
    plan_runs(specs, out, plugins)  # name clashes and paths out of --out: refused first
    t0 = time.perf_counter()
    try:
        quiet = args.json or bool(getattr(args, "quiet", None))
        rows, failures, not_done = run_campaign(specs, out, jobs, plugins, quiet=quiet)
    except CampaignInterrupted as ci:
        _finish(ci.rows, out, args.json, ci.failures, ci.not_done)
        return 130
    flagged = _finish(rows, out, args.json, failures, not_done)
    if not args.json:
        print(f"{len(rows)} runs in {time.perf_counter() - t0:.1f} s wall", file=sys.stderr)
    return 1 if failures or flagged else 0


def cmd_run(args: argparse.Namespace) -> int:
    from allocators import RegistryError, get

    if "," in args.solver:
        names = [s for s in args.solver.split(",") if s.strip()]
        raise _usage(f"run: --solver takes one allocator (got {len(names)}: {args.solver}); "
                     f"compare several with the default command: alloc-bench --solver {args.solver}")
    if "," in args.maneuver:
        raise _usage(f"run: --maneuver takes one maneuver (got {args.maneuver}); "
                     f"run several with: alloc-bench --maneuver {args.maneuver}")
    maneuvers = _resolve_maneuvers([args.maneuver])
    solver = args.solver
    if args.controller == "proposed":
        from experiments.cli import resolve_solver

        try:
            solver = resolve_solver(args.solver)
            get(solver)
        except RegistryError as exc:
            raise _usage(str(exc)) from None
    sp = RunSpec(maneuvers[0], args.controller,
                 solver if args.controller == "proposed" else None, args.powertrain,
                 mu_source=args.mu_source, alloc_deadline_s=_deadline(args),
                 record_problems=bool(getattr(args, "record_problems", False)),
                 **{k: v for k, v in param_files(args).items() if v})
    why = impossible(sp)
    if why:
        raise _usage(f"run: --controller {sp.controller} --powertrain {sp.powertrain}"
                     + (f" --solver {sp.solver}" if sp.solver else "") + f": {why}")
    out = _out_dir(args.out)
    plan_runs([sp], out, tuple(args.plugin or ()))
    try:
        rows, failures, _ = run_campaign([sp], out, 1, tuple(args.plugin or ()), quiet=True)
    except CampaignInterrupted:
        return 130
    flagged = _finish(rows, out, args.json, failures, [])
    return 1 if failures or flagged else 0


def cmd_figures(args: argparse.Namespace) -> int:
    from experiments.figures import make_figures, missing_runs

    src = Path(args.from_dir) if args.from_dir else _latest_results()
    if src is None:
        src = outputs.default_out_dir()
    if args.from_dir and src.exists() and not src.is_dir():
        raise _usage(f"figures --from {src}: is a file, not a results directory")
    dest = Path(getattr(args, "out", None) or "paper_figs")
    try:
        outputs.check_out_dir(dest, "figures --out")
    except outputs.OutputError as exc:
        raise _usage(str(exc)) from None
    missing = missing_runs(src) if src.exists() else None
    if getattr(args, "no_run", False):
        if missing is None:
            raise _usage(f"figures --from {src}: no such results folder (and --no-run)")
        if missing:
            print(f"alloc-bench: figures: {src} lacks {len(missing)} run(s) some figures need; "
                  "--no-run: drawing only what it holds", file=sys.stderr)
        missing = []
    if missing is None or missing:
        # run what the figures need (the default campaign narrowed to the missing runs)
        from experiments.maneuvers import builtin_maneuvers

        specs = []
        if missing is None:
            specs = default_specs(builtin_maneuvers(), ["fixed_point", "osqp"], None, None)
        else:
            for man, ctrl, solver, pt in missing:
                specs.append(RunSpec(man, ctrl, solver or None, pt or "hybrid"))
        try:
            outputs.check_out_dir(src, "figures --from")
        except outputs.OutputError as exc:
            raise _usage(f"{exc} (the figures need {len(specs)} run(s) it does not hold)") from None
        print(f"alloc-bench: figures: {src} lacks {len(specs)} run(s) the figures need; running "
              f"them into {src} now (--no-run draws only what it holds): "
              + ", ".join(sp.label() for sp in specs[:8])
              + (" ..." if len(specs) > 8 else ""), file=sys.stderr)
        try:
            rows, failures, _ = run_campaign(specs, src, os.cpu_count() or 1,
                                             tuple(args.plugin or ()))
        except CampaignInterrupted:
            return 130
        for sp, err in failures:
            print(f"alloc-bench: run failed: {sp.label()}: {err}", file=sys.stderr)
    files = make_figures(src, dest)
    print(f"{len(files)} figure files in {dest}/ from {src}")
    return 0


def _latest_results() -> Path | None:
    base = Path("results")
    if not base.is_dir():
        return None
    dirs = [d for d in base.iterdir() if d.is_dir() and (d / "summary.csv").exists()]
    # the newest campaign (results/reference is committed and would sort after timestamps)
    return max(dirs, key=lambda d: (d / "summary.csv").stat().st_mtime) if dirs else None


__all__ = ["CONTROLLERS", "cmd_campaign", "cmd_figures", "cmd_run", "default_specs", "run_campaign"]
