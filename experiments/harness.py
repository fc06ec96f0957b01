"""The default comparison's own parts: its plan and the CLI-facing commands around it.

``alloc-bench [--solver A,B]`` (``experiments.campaign.cmd_campaign``) runs every selected
maneuver with the proposed VSC for each solver (hybrid, and the four hub motors beside it:
``proposed@hub``, issue 17), Fuzzy1 and Fuzzy2 (conventional),
stock (hybrid and conventional) and none (hybrid), the seed's whole comparison, as a campaign
with one run per cell and no variation: :func:`default_specs` is that plan,
:func:`run_campaign` runs it through the campaign engine
(:func:`experiments.campaign.run_comparison`: the SPEC's per-run folders, run-hash resume), and
:func:`finish` writes ``summary.csv`` and ``report.md`` and prints the tables. ``alloc-bench
run`` (:func:`cmd_run`) is the same path with one spec; ``alloc-bench figures``
(:func:`cmd_figures`) runs what the figures miss.

Exit codes: 0 all runs done; 1 a run failed (the others finish and are reported); 2 bad
usage (raised as UsageError by the CLI); 130 interrupted (completed runs stay on disk).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import Any

from experiments.campaign.spec import CampaignError
from experiments.campaign.store import run_hash, run_inputs, stored_state  # noqa: F401 - public names
from experiments.errors import UsageError
from experiments.reporting import outputs
from experiments.sim.spec import CONTROLLERS, RunSpec

log = logging.getLogger(__name__)


def _usage(msg: str) -> Exception:
    """The CLI's UsageError (exit 2, one line)."""
    return UsageError(msg)


def default_specs(maneuvers: list[str], solvers: list[str], controllers: list[str] | None,
                  powertrains: list[str] | None, mu_source: str = "true") -> list[RunSpec]:
    """The SPEC's default campaign, narrowed by the filters."""
    out: list[RunSpec] = []
    for m in maneuvers:
        plan: list[RunSpec] = []
        for s in solvers:  # proposed@hub beside proposed@hybrid (the other controllers: not)
            plan += [RunSpec(m, "proposed", s, "hybrid", mu_source=mu_source),
                     RunSpec(m, "proposed", s, "hub", mu_source=mu_source)]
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


def _faults_absent(sp: RunSpec) -> str | None:
    """A maneuver's fault on an actuator the run's powertrain does not have (plant/faults.py)."""
    from experiments.sim.maneuvers import ManeuverError, load_maneuver
    from plant.faults import actuators_of, missing_actuators

    try:
        faults = load_maneuver(sp.maneuver).faults
    except (ManeuverError, OSError):
        return None  # reported where the maneuver is loaded
    bad = missing_actuators(faults, sp.powertrain)
    if not bad:
        return None
    return (f"its fault on {', '.join(bad)} names no actuator of the {sp.powertrain} powertrain "
            f"(it has {', '.join(actuators_of(sp.powertrain))})")


def impossible(sp: RunSpec) -> str | None:
    """Why a run makes no sense (None when it does): the proposed VSC drives the electric
    motors (Chapter 5: it allocates slips that the motors and the brakes realise: the two
    axle motors of the hybrid or the four wheel motors of ``hub``), so it has no
    conventional variant; an allocator that needs the vehicle context
    (``Allocator.needs_context``: ``wheel_select``) serves the stock VSCs, not the proposed
    one, which poses a bare Eq 91 problem."""
    why = _faults_absent(sp)
    if why:
        return why
    if sp.controller != "proposed":
        return None
    if sp.powertrain not in ("hybrid", "hub"):
        return ("the proposed VSC needs an electric powertrain, hybrid or hub (it drives the "
                "motors; the stock VSCs are the brake-only ones)")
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
    """The run's directory (the store's :func:`~experiments.campaign.store.run_dir_of`)."""
    from experiments.campaign.store import run_dir_of

    return run_dir_of(out, sp, maneuver_name)


def run_one(sp: RunSpec, out: str, plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """One spec through the engine's worker into its per-run folder, in this process; the
    summary row (raises on a failed run)."""
    from experiments.campaign.plan import comparison_plan
    from experiments.campaign.store import RunDirStore
    from experiments.campaign.worker import run_case

    case = comparison_plan([sp], Path(out), plugins)[0]
    row = run_case(case, RunDirStore(Path(out)))
    if row["status"] != "ok":
        raise RuntimeError(row["error"])
    return row


COLD_START_NOTE = ("compiling the plant and allocators, once, about 30 s (kept in numba's "
                   "cache: later runs start at once)")


def numba_cache_cold() -> bool:
    """True when numba's on-disk cache holds no compiled plant step (the first run compiles
    the plant, the VSC and the allocators: about 30 s on 2 cores)."""
    from experiments.numba_cache import cold

    return cold()


def check_plan(specs: list[RunSpec], out: Path, plugins: tuple[str, ...] = ()) -> None:
    """Refuse (UsageError) two maneuver files with the same name and any run directory that
    would leave ``out``, before anything runs."""
    from experiments.campaign.plan import comparison_plan

    try:
        comparison_plan(specs, out, plugins)
    except CampaignError as exc:
        raise _usage(str(exc)) from None


def run_campaign(specs: list[RunSpec], out: Path, jobs: int, plugins: tuple[str, ...] = (),
                 quiet: bool = False) -> tuple[list[dict[str, Any]], list[tuple[RunSpec, str]],
                                               list[RunSpec]]:
    """Run every spec not complete on disk from the same inputs (the run hash in kpis.json)
    through the campaign engine; returns (rows, failures, not_done). The rows are read back
    from every run's kpis.json, so a summary has the same columns whether its runs were
    skipped or just run. KeyboardInterrupt: :class:`CampaignInterrupted`."""
    from experiments.campaign.engine import run_comparison

    out = Path(out)
    try:
        res = run_comparison(specs, out, jobs, plugins, quiet=quiet, logger=log,
                             cold=lambda: numba_cache_cold(), cold_note=COLD_START_NOTE)
    except CampaignError as exc:
        raise _usage(str(exc)) from None
    failures = [(c["spec"], err) for c, err in res.failures]
    not_done = [c["spec"] for c in res.not_done]
    if res.interrupted:
        raise CampaignInterrupted(res.rows, failures, not_done)
    return res.rows, failures, not_done


class CampaignInterrupted(Exception):
    def __init__(self, rows, failures, not_done) -> None:
        super().__init__("interrupted")
        self.rows, self.failures, self.not_done = rows, failures, not_done


def resolve_maneuvers(names: list[str] | None) -> list[str]:
    """Built-in names (case-insensitive) or files; an unknown name gets a "did you mean"."""
    from experiments.cli import _suggest
    from experiments.sim.maneuvers import ManeuverError, builtin_maneuvers, load_maneuver

    builtin = builtin_maneuvers()
    if not names:
        from experiments.sim.maneuvers import default_maneuvers

        return default_maneuvers()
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


def finish(rows: list[dict[str, Any]], out: Path, as_json: bool, failures, not_done) -> int:
    """Write summary.csv and report.md from the stored rows, print; returns the number of
    runs flagged because their allocator failed on more than a small share of calls."""
    from experiments.campaign.report import write_comparison_report
    from experiments.sim.alloc_guard import FAILED_SHARE_FLAG

    rows = sorted(rows, key=lambda r: (r["maneuver"], r["controller"], r["solver"], r["powertrain"],
                                       r.get("variant") or ""))
    write_comparison_report(out, rows)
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

    from experiments.reporting import report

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
    s += (f"-{r['solver']}" if r.get("solver") else "") + f"@{r['powertrain']}"
    return s + (f"+{r['variant']}" if r.get("variant") else "")


def out_dir(arg: str | None) -> Path:
    out = arg if arg is not None else outputs.default_out_dir()
    try:
        return outputs.check_out_dir(out)
    except outputs.OutputError as exc:
        raise _usage(str(exc)) from None


def param_variants(args: argparse.Namespace) -> list[dict[str, str | None]]:
    """``--vehicle``/``--vsc`` (each a comma-separated list of ``default``, built-in variant
    names or files: experiments/sim/variants.py) checked (the loaders parse every file now:
    one line on a bad one) and resolved: one ``{vehicle_file, vsc_file}`` (RunSpec fields) per
    vehicle x vsc pair, the defaults as None."""
    import itertools

    from experiments.sim.variants import VariantError, resolve_list
    from plant.params import load_vehicle
    from vsc import params as vp
    from vsc.allocation_step import load_allocation_params
    from vsc.faults import load_fault_params

    lists: dict[str, list[str | None]] = {}
    for flag, loaders in (("vehicle", (load_vehicle,)),
                          ("vsc", (vp.load_all, load_allocation_params, load_fault_params))):
        try:
            files = resolve_list(flag, getattr(args, flag, None))
        except VariantError as exc:
            raise _usage(str(exc)) from None
        for f in files:
            if f is None:
                continue
            try:
                for load in loaders:
                    load(f)
            except ValueError as exc:
                raise _usage(f"--{flag}: {exc}") from None
        lists[flag] = files
    return [{"vehicle_file": a, "vsc_file": b}
            for a, b in itertools.product(lists["vehicle"], lists["vsc"])]


def param_files(args: argparse.Namespace, command: str) -> dict[str, str | None]:
    """:func:`param_variants` for a command that runs one of each (``run``, ``test``): a list
    is refused, naming the command that takes one."""
    pairs = param_variants(args)
    if len(pairs) > 1:
        raise _usage(f"{command}: --vehicle/--vsc take "
                     "one file or variant each here; compare several with the default command: "
                     "alloc-bench --vsc default,FILE.toml ...")
    return pairs[0]


def deadline(args: argparse.Namespace) -> float:
    from experiments.sim.alloc_guard import DEFAULT_DEADLINE_S

    ms = getattr(args, "alloc_deadline_ms", None)
    if ms is None:
        return DEFAULT_DEADLINE_S
    if not (ms > 0 and ms < 1e7):
        raise _usage(f"--alloc-deadline-ms: must be > 0 (and finite), got {ms!r}")
    return ms / 1e3


def cmd_run(args: argparse.Namespace) -> int:
    from allocators import RegistryError, get

    if "," in args.solver:
        names = [s for s in args.solver.split(",") if s.strip()]
        raise _usage(f"run: --solver takes one allocator (got {len(names)}: {args.solver}); "
                     f"compare several with the default command: alloc-bench --solver {args.solver}")
    if "," in args.maneuver:
        raise _usage(f"run: --maneuver takes one maneuver (got {args.maneuver}); "
                     f"run several with: alloc-bench --maneuver {args.maneuver}")
    maneuvers = resolve_maneuvers([args.maneuver])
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
                 mu_source=args.mu_source, alloc_deadline_s=deadline(args),
                 record_problems=bool(getattr(args, "record_problems", False)),
                 **{k: v for k, v in param_files(args, "run").items() if v})
    why = impossible(sp)
    if why:
        raise _usage(f"run: --controller {sp.controller} --powertrain {sp.powertrain}"
                     + (f" --solver {sp.solver}" if sp.solver else "") + f": {why}")
    out = out_dir(args.out)
    check_plan([sp], out, tuple(args.plugin or ()))
    try:
        rows, failures, _ = run_campaign([sp], out, 1, tuple(args.plugin or ()), quiet=True)
    except CampaignInterrupted:
        return 130
    flagged = finish(rows, out, args.json, failures, [])
    return 1 if failures or flagged else 0


def cmd_figures(args: argparse.Namespace) -> int:
    from experiments.reporting.figures import make_figures, missing_runs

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
        from experiments.sim.maneuvers import default_maneuvers

        specs = []
        if missing is None:
            specs = default_specs(default_maneuvers(), ["fixed_point", "osqp"], None, None)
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


def cmd_campaign(args: argparse.Namespace) -> int:
    """The default comparison's command: :func:`experiments.campaign.cmd_campaign`."""
    from experiments.campaign import cmd_campaign as one

    return one(args)


__all__ = ["CONTROLLERS", "cmd_campaign", "cmd_figures", "cmd_run", "default_specs", "finish",
           "print_tables", "run_campaign", "run_inputs", "run_one"]
