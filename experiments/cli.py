"""The ``alloc-bench`` command line.

``alloc-bench [--solver A,B ...]`` runs the default campaign; the subcommands are ``run``,
``static``, ``list``, ``figures``, ``validate`` (SPEC "CLI"). Exit codes: 0 success, 2 bad
usage (the message lists what exists), 1 when a run failed.

User mistakes get one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import NoReturn

STATIC_MAX_COUNT = 100_000  # chosen: each problem is kept in memory with its reference solution
SUBCOMMANDS = ("run", "static", "list", "figures", "validate", "mil", "campaign", "export-c",
               "export-qpbenchmark")
CONTROLLERS = {
    "proposed": "the seed's Chapter 5 VSC: SMC + allocator (--solver) + slip control + distributor",
    "fuzzy1": "stock brake-only fuzzy VSC, yaw error x yaw-acceleration error (Fig 9)",
    "fuzzy2": "stock brake-only fuzzy VSC, yaw error x sideslip (Fig 11)",
    "stock": "the seed's pick of fuzzy1/fuzzy2 per maneuver (Section 4.2)",
    "none": "no stability control",
}


_DEADLINE_HELP = ("per-call allocator deadline in ms (default 50: 50 control periods); misses "
                  "are counted, a hopelessly slow allocator stops the run")


class UsageError(Exception):
    """A user's mistake on the command line: exit 2 with one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")


def _load_plugins(specs: Sequence[str] | None) -> None:
    from allocators import RegistryError, load_plugin

    for spec in specs or ():
        try:
            load_plugin(spec)
        except RegistryError as exc:
            raise UsageError(str(exc)) from None


def _solver_list(text: str | None) -> list[str]:
    from allocators import RegistryError, available, get

    if text is None:
        return []
    names = [s.strip() for s in text.split(",")]
    if not text.strip() or not all(names):
        raise UsageError(f"--solver {text!r}: empty allocator name; give names separated by "
                         "commas, e.g. fixed_point,osqp (or 'all')")
    if names == ["all"]:
        return available()
    for n in names:
        try:
            get(n)
        except RegistryError as exc:
            raise UsageError(str(exc)) from None
    return names


def _cmd_list(args: argparse.Namespace) -> int:
    from allocators import entries

    rows = entries()
    out: dict[str, object] = {
        "allocators": [
            {"name": e.name, "exact": e.exact, "source": e.source, "description": e.description}
            for e in rows
        ],
        "controllers": [{"name": k, "description": v} for k, v in CONTROLLERS.items()],
    }
    from allocators.builtins import SKIPPED

    out["unavailable"] = [{"module": k, "reason": v} for k, v in SKIPPED.items()]
    try:
        from experiments.maneuvers import builtin_maneuvers, load_maneuver

        mans = []
        for name in builtin_maneuvers():
            m = load_maneuver(name)
            mans.append({"name": name, "description": getattr(m, "description", "") or ""})
        out["maneuvers"] = mans
    except ImportError:  # pragma: no cover - during bootstrap only
        out["maneuvers"] = []
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    w = max(len(e.name) for e in rows)
    print("Allocators (exact = agrees with the exact reference to 1e-9):")
    for e in rows:
        flag = "exact " if e.exact else "approx"
        print(f"  {e.name:<{w}}  {flag}  {e.description}  [{e.source}]")
    for mod, why in SKIPPED.items():  # built-ins absent on this machine, and why
        print(f"  ({mod}: absent, {why})")
    print("Maneuvers:")
    for m in out["maneuvers"]:  # type: ignore[union-attr]
        print(f"  {m['name']:<{w}}  {m['description']}")
    print("Controllers:")
    for k, v in CONTROLLERS.items():
        print(f"  {k:<{w}}  {v}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from plant.validation import run_checks

    rows = run_checks()
    if args.json:
        print(json.dumps([r.as_dict() if hasattr(r, "as_dict") else vars(r) for r in rows], indent=2))
    else:
        w = max(len(r.name) for r in rows)
        print(f"{'check':<{w}}  {'value':>12}  {'limit':<22} {'unit':<8} result")
        for r in rows:
            print(f"{r.name:<{w}}  {r.value:>12.6g}  {r.limit:<22} {r.unit:<8} "
                  f"{'pass' if r.passed else 'FAIL'}")
    return 0 if all(r.passed for r in rows) else 1


def _cmd_static(args: argparse.Namespace) -> int:
    solvers = _solver_list(args.solver)
    if not solvers:
        raise UsageError("static: --solver needs at least one allocator name (or 'all')")
    if args.count < 1:
        raise UsageError("static: --count must be >= 1")
    if args.count > STATIC_MAX_COUNT:
        raise UsageError(f"static: --count {args.count} is more than {STATIC_MAX_COUNT} problems")
    from experiments.static import format_static_table, run_static

    rows = run_static(solvers, count=args.count, seed=args.seed, problems=args.problems)
    if args.json:
        print(json.dumps(rows, indent=2, default=float))
    else:
        print(format_static_table(rows))
    return 0


def build_parser(command: str | None) -> argparse.ArgumentParser:
    if command is None:
        p = _Parser(prog="alloc-bench", description="Compare control allocators for VSC on every "
                    "maneuver. Subcommands: " + ", ".join(SUBCOMMANDS) + ".")
        p.add_argument("--solver", default="fixed_point,osqp", help="comma-separated allocator names")
        p.add_argument("--maneuver", action="append", help="built-in name or FILE.toml (repeatable)")
        p.add_argument("--controller", action="append", choices=list(CONTROLLERS))
        p.add_argument("--powertrain", action="append", choices=["hybrid", "conventional"])
        p.add_argument("--jobs", type=int, default=None)
        p.add_argument("--out", default=None)
        p.add_argument("--plugin", action="append")
        p.add_argument("--json", action="store_true")
        p.add_argument("--mu-source", choices=["true", "estimated"], default="true",
                       help="friction seen by the proposed VSC: the road's, or estimated (Fig 40)")
        p.add_argument("--alloc-deadline-ms", type=float, default=None, help=_DEADLINE_HELP)
        return p
    p = _Parser(prog=f"alloc-bench {command}")
    p.add_argument("--plugin", action="append", help="plugin file.py or module (repeatable)")
    p.add_argument("--json", action="store_true")
    if command == "static":
        p.add_argument("--solver", required=True)
        p.add_argument("--problems", choices=["recorded", "random"], default="recorded")
        p.add_argument("--count", type=int, default=300)
        p.add_argument("--seed", type=int, default=0)
    elif command == "run":
        p.add_argument("--maneuver", required=True)
        p.add_argument("--controller", required=True, choices=list(CONTROLLERS))
        p.add_argument("--solver", default="active_set")
        p.add_argument("--powertrain", choices=["hybrid", "conventional"], default="hybrid")
        p.add_argument("--out", default=None)
        p.add_argument("--mu-source", choices=["true", "estimated"], default="true")
        p.add_argument("--alloc-deadline-ms", type=float, default=None, help=_DEADLINE_HELP)
        p.add_argument("--record-problems", action="store_true",
                       help="store every allocation problem in problems.parquet")
    elif command == "figures":
        p.add_argument("--from", dest="from_dir", default=None)
        p.add_argument("--out", default="paper_figs", help="where the figures go (default paper_figs/)")
    elif command == "mil":
        p.add_argument("--solver", default="active_set")
        p.add_argument("--maneuver", action="append", help="built-in name or FILE.toml (default: all)")
        p.add_argument("--controller", choices=list(CONTROLLERS), default="proposed")
        p.add_argument("--realtime", action="store_true", help="pace every 1 ms step to the wall clock")
        p.add_argument("--out", default=None)
    elif command == "export-c":
        from experiments.export_c import add_arguments

        add_arguments(p)
    elif command == "export-qpbenchmark":
        from experiments.qpbenchmark_export import add_arguments

        add_arguments(p)
    elif command == "campaign":
        p.add_argument("file", metavar="FILE.toml", help="campaign file (docs/campaigns.md)")
        p.add_argument("--executor", choices=["local", "dask"], default="local")
        p.add_argument("--scheduler", default=None, help="Dask scheduler address (with dask)")
        p.add_argument("--out", default=None, help="default results/campaigns/<name>/")
        p.add_argument("--jobs", type=int, default=None, help="workers (default: cores)")
        p.add_argument("--runs", type=int, default=None, help="override the file's runs")
        p.add_argument("--retry-failed", action="store_true", help="re-run failed runs")
        p.add_argument("--no-report", action="store_true", help="skip report.md and figures")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    rest = argv[1:] if command else argv
    try:
        args = build_parser(command).parse_args(rest)
        _load_plugins(getattr(args, "plugin", None))
        if command == "list":
            return _cmd_list(args)
        if command == "validate":
            return _cmd_validate(args)
        if command == "static":
            return _cmd_static(args)
        if command == "export-c":
            from experiments.export_c import cmd_export_c

            return cmd_export_c(args)
        if command == "export-qpbenchmark":
            from experiments.qpbenchmark_export import cmd_export_qpbenchmark

            return cmd_export_qpbenchmark(args)
        if command == "campaign":
            from experiments.campaign import cmd_campaign

            return cmd_campaign(args)
        from experiments import harness  # the closed-loop commands

        if command == "run":
            return harness.cmd_run(args)
        if command == "figures":
            return harness.cmd_figures(args)
        if command == "mil":
            from experiments import mil

            return mil.cmd_mil(args)
        args.solvers = _solver_list(args.solver)
        return harness.cmd_campaign(args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except OSError as exc:  # a write that failed after the checks (disk full, removed dir)
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"alloc-bench: {exc.strerror or type(exc).__name__}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("alloc-bench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
