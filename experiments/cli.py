"""The ``alloc-bench`` command line.

``alloc-bench [--solver A,B ...]`` runs the default campaign (the optional default command);
the subcommands are ``run``, ``static``, ``list``, ``figures``, ``validate``, ``mil`` and
``campaign`` (SPEC "CLI"). Global options (``--plugin``, ``--json``, ``-v``/``-q``,
``--version``) are accepted before or after the subcommand. Exit codes: 0 success, 2 bad usage
(one line, ``alloc-bench: ...``, with "did you mean" for near misses), 1 when a run failed,
130 interrupted.

User mistakes get one line on stderr, never a traceback. ``-v``/``-q`` set the level of the
``logging`` records the library emits (WARNING by default).
"""

from __future__ import annotations

import argparse
import difflib
import json
import logging
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from experiments.errors import UsageError

STATIC_MAX_COUNT = 100_000  # chosen: each problem is kept in memory with its reference solution
SUBCOMMANDS = {
    "run": "one maneuver with one controller (and allocator)",
    "static": "allocators alone on recorded or random problems",
    "list": "allocators (with the controllers each serves), maneuvers, controllers",
    "figures": "regenerate paper_figs/ from a results folder",
    "validate": "the plant's checks as a pass/fail table",
    "mil": "SIL vs MIL over the Appendix E CAN bus",
    "campaign": "Monte Carlo robustness campaign from a file",
    "export-c": "write the embedded C allocator for an ECU project",
    "export-qpbenchmark": "write recorded allocation problems as a qpbenchmark test set",
    "test": "standard test procedures (FMVSS 126, ISO 7401, ...) judged per controller and allocator",
}
CONTROLLERS = {
    "proposed": "the seed's Chapter 5 VSC: SMC + allocator (--solver) + slip control + distributor",
    "fuzzy1": "stock brake-only fuzzy VSC, yaw error x yaw-acceleration error (Fig 9)",
    "fuzzy2": "stock brake-only fuzzy VSC, yaw error x sideslip (Fig 11)",
    "stock": "the seed's pick of fuzzy1/fuzzy2 per maneuver (Section 4.2)",
    "none": "no stability control",
}
POWERTRAINS = ("hybrid", "conventional", "hub")
# the printed fixed-point method, the fixed-point winner of issue 13, a QP solver
DEFAULT_SOLVERS = "fixed_point,fixed_point_newton,osqp"

EPILOG = """examples:
  alloc-bench --solver fixed_point,osqp                  the seed's comparison, every maneuver
  alloc-bench --solver active_set --maneuver lane_change_dry,j_turn_wet --out results/mine
  alloc-bench run --maneuver my_step.toml --controller proposed --solver osqp
  alloc-bench static --solver all --count 300
  alloc-bench figures --from results/mine --out figs
  alloc-bench campaign experiments/campaign/examples/robustness_j_turn.toml --jobs 2
  alloc-bench test fmvss126 --controller proposed,stock,none --solver active_set,osqp
  alloc-bench --maneuver fishhook_dry --controller proposed --vsc default,roll_row_strong
  alloc-bench list --json
"""

_DEADLINE_HELP = ("per-call allocator deadline in ms (50 control periods); misses are counted, "
                  "a hopelessly slow allocator stops the run")


def _suggest(word: str, options: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for a near miss, else ''."""
    close = difflib.get_close_matches(word.lower(), [o.lower() for o in options], n=1, cutoff=0.6)
    if not close:
        return ""
    real = next(o for o in options if o.lower() == close[0])
    return f" (did you mean {real!r}?)"


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Every option's default shown (where the help does not already say it); the examples
    epilog kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        h = action.help or ""
        d = action.default
        if "(default" in h or d in (None, False, argparse.SUPPRESS) or not action.option_strings:
            return h
        return h + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a: Any, **kw: Any) -> None:
        kw.setdefault("formatter_class", _Formatter)
        super().__init__(*a, **kw)

    def error(self, message: str) -> NoReturn:  # one line, exit 2
        m = re.match(r"unrecognized arguments: (\S+)", message)
        if m:
            word = m.group(1).split("=")[0]
            message += _suggest(word, [o for a in self._actions for o in a.option_strings])
        raise UsageError(f"{self.prog}: {message}")


class _CommaList(argparse.Action):
    """``--flag a,b --flag c`` -> ``[a, b, c]``; with ``choices``, case-insensitive and with a
    "did you mean" for a near miss."""

    def __init__(self, *a: Any, valid: Sequence[str] | None = None, **kw: Any) -> None:
        self.valid = tuple(valid) if valid else None
        super().__init__(*a, **kw)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # noqa: ANN001
        items = [s.strip() for s in str(values).split(",")]
        if not all(items):
            raise UsageError(f"{parser.prog}: {option_string} {values!r}: empty name in the list")
        if self.valid:
            norm = []
            for s in items:
                hit = next((v for v in self.valid if v.lower() == s.lower()), None)
                if hit is None:
                    raise UsageError(f"{parser.prog}: {option_string}: unknown {s!r}"
                                     f"{_suggest(s, self.valid)}; choose from {', '.join(self.valid)}")
                norm.append(hit)
            items = norm
        old = list(getattr(namespace, self.dest, None) or [])
        setattr(namespace, self.dest, old + [s for s in items if s not in old])


def _choice(valid: Sequence[str], what: str) -> Callable[[str], str]:
    """A case-insensitive ``type=`` for one of ``valid`` (did you mean on a near miss)."""
    def conv(s: str) -> str:
        hit = next((v for v in valid if v.lower() == s.strip().lower()), None)
        if hit is None:
            raise UsageError(f"alloc-bench: {what}: unknown {s!r}{_suggest(s, valid)}; "
                             f"choose from {', '.join(valid)}")
        return hit
    conv.__name__ = what
    return conv


def _load_plugins(specs: Sequence[str] | None) -> None:
    from allocators import RegistryError, load_plugin

    for spec in specs or ():
        try:
            load_plugin(spec)
        except RegistryError as exc:
            raise UsageError(str(exc)) from None


def resolve_solver(name: str) -> str:
    """The registered spelling of an allocator name (case-insensitive; ``@variant`` kept);
    UsageError with a "did you mean" otherwise."""
    from allocators import RegistryError, available, get

    try:
        get(name)
        return name
    except RegistryError as exc:
        first = exc
    known = available()
    base, at, variant = name.partition("@")
    hit = next((k for k in known if k.lower() == base.lower()), None)
    if hit is not None:
        cand = hit + (at + variant.lower() if at else "")
        try:
            get(cand)
            return cand
        except RegistryError as exc:
            raise UsageError(str(exc)) from None
    msg = str(first)
    sug = _suggest(base, known)
    if sug:
        msg = msg.replace(";", sug + ";", 1) if ";" in msg else msg + sug
    raise UsageError(msg)


def _solver_list(text: str | None) -> list[str]:
    from allocators import available

    if text is None:
        return []
    names = [s.strip() for s in text.split(",")]
    if not text.strip() or not all(names):
        raise UsageError(f"--solver {text!r}: empty allocator name; give names separated by "
                         "commas, e.g. fixed_point,osqp (or 'all')")
    if [n.lower() for n in names] == ["all"]:
        return available()
    return list(dict.fromkeys(resolve_solver(n) for n in names))


def serves(name: str) -> list[str]:
    """The controllers an allocator can serve: the stock VSCs hand ``wheel_select`` the
    vehicle context it needs (``Allocator.needs_context``); the proposed VSC poses a bare
    Eq 91 problem, so an allocator that needs the context cannot serve it."""
    from allocators import get

    cls = get(name)
    cls = getattr(cls, "func", cls)  # functools.partial for name@variant
    if getattr(cls, "needs_context", False):
        return ["fuzzy1", "fuzzy2", "stock"]
    return ["proposed"]


def _cmd_list(args: argparse.Namespace) -> int:
    from allocators import entries

    rows = entries()
    out: dict[str, object] = {
        "allocators": [
            {"name": e.name, "exact": e.exact, "source": e.source, "description": e.description,
             "controllers": serves(e.name)}
            for e in rows
        ],
        "controllers": [{"name": k, "description": v} for k, v in CONTROLLERS.items()],
    }
    from allocators.builtins import SKIPPED
    from experiments.sim.maneuvers import builtin_maneuvers, load_maneuver

    out["unavailable"] = [{"module": k, "reason": v} for k, v in SKIPPED.items()]
    out["maneuvers"] = [{"name": n, "description": getattr(load_maneuver(n), "description", "") or ""}
                        for n in builtin_maneuvers()]
    from experiments.sim.variants import KINDS, builtin_variants, describe

    out["variants"] = [{"flag": f"--{k}", "name": n, "description": describe(p)}
                       for k in KINDS for n, p in builtin_variants(k).items()]
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    con = Console(width=160 if not sys.stdout.isatty() else None, soft_wrap=False)
    t = Table(title="Allocators (exact = agrees with the exact reference to 1e-9)",
              title_justify="left", box=None)
    for h in ("name", "exact", "serves", "description", "source"):
        t.add_column(h, overflow="fold")
    for e, d in zip(rows, out["allocators"], strict=True):  # type: ignore[arg-type]
        t.add_row(e.name, "exact" if e.exact else "approx", ",".join(d["controllers"]),
                  escape(e.description), escape(f"[{e.source}]"))
    con.print(t)
    for mod, why in SKIPPED.items():  # built-ins absent on this machine, and why
        con.print(escape(f"  ({mod}: absent, {why})"))
    t = Table(title="Maneuvers", title_justify="left", box=None)
    t.add_column("name")
    t.add_column("description", overflow="fold")
    for m in out["maneuvers"]:  # type: ignore[union-attr]
        t.add_row(m["name"], escape(m["description"]))
    con.print(t)
    t = Table(title="Controllers", title_justify="left", box=None)
    t.add_column("name")
    t.add_column("description", overflow="fold")
    for k, v in CONTROLLERS.items():
        t.add_row(k, escape(v))
    con.print(t)
    t = Table(title="Parameter variants (--vehicle/--vsc NAME; 'default' = the built-in files)",
              title_justify="left", box=None)
    for h in ("flag", "name", "description"):
        t.add_column(h, overflow="fold")
    for v in out["variants"]:  # type: ignore[union-attr]
        t.add_row(v["flag"], v["name"], escape(v["description"]))
    con.print(t)
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from plant.validation import run_checks

    rows = run_checks()
    if args.json:
        print(json.dumps([r.as_dict() if hasattr(r, "as_dict") else vars(r) for r in rows], indent=2))
    else:
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        t = Table(box=None)
        for h, j in (("check", "left"), ("value", "right"), ("limit", "left"), ("unit", "left"),
                     ("result", "left")):
            t.add_column(h, justify=j)  # type: ignore[arg-type]
        for r in rows:
            t.add_row(escape(r.name), f"{r.value:.6g}", escape(str(r.limit)), escape(str(r.unit)),
                      "pass" if r.passed else "FAIL")
        Console(width=160 if not sys.stdout.isatty() else None).print(t)
    return 0 if all(r.passed for r in rows) else 1


def _cmd_static(args: argparse.Namespace) -> int:
    solvers = _solver_list(args.solver)
    if not solvers:
        raise UsageError("static: --solver needs at least one allocator name (or 'all')")
    if args.count < 1:
        raise UsageError("static: --count must be >= 1")
    if args.count > STATIC_MAX_COUNT:
        raise UsageError(f"static: --count {args.count} is more than {STATIC_MAX_COUNT} problems")
    from experiments.offline.static import print_static_table, run_static

    rows = run_static(solvers, count=args.count, seed=args.seed, problems=args.problems)
    if args.json:
        print(json.dumps(rows, indent=2, default=float))
    else:
        print_static_table(rows)
    return 0


def _cmd_test(args: argparse.Namespace) -> int:
    """``alloc-bench test``: every check before anything is written, then the runner."""
    from experiments.sim.maneuvers import ManeuverError
    from experiments.standards.procedure import StandardError
    from experiments.standards.runner import run_cli

    names = [s.strip() for s in args.tests.split(",")]
    if not all(names):
        raise UsageError(f"test: {args.tests!r}: empty test name in the list")
    if args.jobs < 1:
        raise UsageError(f"test: --jobs must be >= 1, got {args.jobs}")
    controllers = args.controller or ["proposed", "stock", "none"]
    solvers = _solver_list(args.solver) if "proposed" in controllers else []
    from experiments import harness

    try:
        return run_cli(names, controllers, solvers, args.powertrain, harness.out_dir(args.out),
                       jobs=args.jobs, plugins=tuple(args.plugin or ()), as_json=args.json,
                       exact_gap=args.exact_gap, **harness.param_files(args, "test"))
    except StandardError as exc:
        raise UsageError(f"test: {exc}") from None
    except ManeuverError as exc:  # a test file's numbers gave a maneuver the parser refuses
        raise UsageError(f"test: a generated maneuver: {exc}") from None


def _version() -> str:
    from experiments import __version__

    return f"alloc-bench {__version__}"


def _global_options(p: argparse.ArgumentParser, top: bool) -> None:
    """Options every command takes, before or after the subcommand."""
    sup = {} if top else {"default": argparse.SUPPRESS}
    p.add_argument("--plugin", action="append", metavar="FILE.py|MODULE",
                   help="load an allocator plugin first (repeatable)", **sup)
    p.add_argument("--json", action="store_true", help="machine-readable output on stdout", **sup)
    p.add_argument("-v", "--verbose", action="count", help="more log output (debug)", **sup)
    p.add_argument("-q", "--quiet", action="count",
                   help="less output: warnings only, no progress (-qq: errors only)", **sup)
    if top:
        p.add_argument("--version", action="version", version=_version(),
                       help="print the version and exit")
        p.add_argument("--print-completion", metavar="SHELL", default=None,
                       type=_choice(("bash", "zsh", "tcsh"), "--print-completion"),
                       help="print a shell completion script (bash, zsh or tcsh; needs the "
                       "'completion' extra: pip install 'alloc-bench[completion]') and exit")


def _param_files(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default=None, metavar="FILE.toml|NAME",
                   help="another car: a vehicle.toml like plant/data/vehicle.toml (or a few "
                   "lines with base = \"plant:vehicle.toml\"), a built-in variant (suv_handling; "
                   "'alloc-bench list' shows them) or 'default' (the seed's SUV); the default "
                   "command takes a comma-separated list and compares them")
    p.add_argument("--vsc", default=None, metavar="FILE.toml|NAME",
                   help="other controller gains: a vsc.toml like vsc/data/vsc.toml (or a few "
                   "lines with base = \"vsc:vsc.toml\"), a built-in variant (roll_row) or "
                   "'default' (the built-in gains); the default command takes a list, e.g. "
                   "--vsc default,roll_row, and the report compares them")


def _mu_source(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mu-source", type=_choice(("true", "estimated"), "--mu-source"), default="true",
                   help="friction seen by the proposed VSC: the road's, or estimated (Fig 40)")


def build_parser(command: str | None) -> argparse.ArgumentParser:
    if command is None:
        p = _Parser(prog="alloc-bench", epilog=EPILOG,
                    description="Compare control allocators for VSC on every maneuver (the "
                    "default command), or run a subcommand:\n" + "\n".join(
                        f"  {k:<9} {v}" for k, v in SUBCOMMANDS.items())
                    + "\n`alloc-bench COMMAND --help` shows a command's options.")
        _global_options(p, top=True)
        p.add_argument("--solver", default=DEFAULT_SOLVERS,
                       help="allocators of the proposed VSC, comma-separated (or 'all'); "
                       "case-insensitive")
        p.add_argument("--maneuver", action=_CommaList, default=None, metavar="NAME|FILE.toml",
                       help="maneuvers, comma-separated or repeated (default: every built-in)")
        p.add_argument("--controller", action=_CommaList, valid=list(CONTROLLERS), default=None,
                       metavar="C", help="controllers, comma-separated: " + ", ".join(CONTROLLERS)
                       + " (default: the seed's comparison)")
        p.add_argument("--powertrain", action=_CommaList, valid=POWERTRAINS, default=None,
                       metavar="P", help="powertrains, comma-separated: hybrid, conventional, hub "
                       "(default: the seed's pairs, and proposed@hub)")
        p.add_argument("--jobs", type=int, default=None, help="worker processes, >= 1 (default: cores)")
        p.add_argument("--out", default=None, help="results folder (default: results/<timestamp>/)")
        _mu_source(p)
        _param_files(p)
        p.add_argument("--alloc-deadline-ms", type=float, default=None, help=_DEADLINE_HELP + " (default: 50)")
        return p
    p = _Parser(prog=f"alloc-bench {command}", description=SUBCOMMANDS[command], epilog=EPILOG)
    _global_options(p, top=False)
    if command == "static":
        p.add_argument("--solver", required=True, help="allocators, comma-separated (or 'all')")
        p.add_argument("--problems", type=_choice(("recorded", "random"), "--problems"),
                       default="recorded", help="recorded (from a lane change) or random problems")
        p.add_argument("--count", type=int, default=300, help="number of problems")
        p.add_argument("--seed", type=int, default=0, help="random seed of the problems")
    elif command == "run":
        p.add_argument("--maneuver", required=True, metavar="NAME|FILE.toml",
                       help="one built-in maneuver or maneuver file")
        p.add_argument("--controller", required=True, type=_choice(list(CONTROLLERS), "--controller"),
                       help="one of " + ", ".join(CONTROLLERS))
        p.add_argument("--solver", default="active_set", help="the allocator (one; proposed only)")
        p.add_argument("--powertrain", type=_choice(POWERTRAINS, "--powertrain"), default="hybrid",
                       help="hybrid, conventional or hub (four in-wheel motors)")
        p.add_argument("--out", default=None, help="results folder (default: results/<timestamp>/)")
        _mu_source(p)
        _param_files(p)
        p.add_argument("--alloc-deadline-ms", type=float, default=None, help=_DEADLINE_HELP + " (default: 50)")
        p.add_argument("--record-problems", action="store_true",
                       help="store every allocation problem in problems.parquet (export-qpbenchmark reads it)")
    elif command == "figures":
        p.add_argument("--from", dest="from_dir", default=None,
                       help="results folder (default: the newest under results/)")
        p.add_argument("--out", default="paper_figs", help="where the figures go")
        p.add_argument("--no-run", action="store_true",
                       help="draw only what the folder holds; never run missing runs into it")
    elif command == "mil":
        p.add_argument("--solver", default="active_set", help="the allocator")
        p.add_argument("--maneuver", action=_CommaList, default=None, metavar="NAME|FILE.toml",
                       help="maneuvers, comma-separated or repeated (default: all)")
        p.add_argument("--controller", type=_choice(list(CONTROLLERS), "--controller"),
                       default="proposed", help="one of " + ", ".join(CONTROLLERS))
        p.add_argument("--realtime", action="store_true", help="pace every 1 ms step to the wall clock")
        p.add_argument("--out", default=None, help="results folder (default: results/<timestamp>/)")
    elif command == "export-c":
        from experiments.offline.export_c import add_arguments

        add_arguments(p)
    elif command == "export-qpbenchmark":
        from experiments.offline.qpbenchmark_export import add_arguments

        add_arguments(p)
    elif command == "test":
        p.add_argument("tests", metavar="TEST[,TEST...]",
                       help="built-in test names (fmvss126, iso7401, ...) or test files (.toml), "
                       "comma-separated")
        p.add_argument("--controller", action=_CommaList, default=None, metavar="C",
                       valid=["proposed", "stock", "fuzzy1", "fuzzy2", "none"],
                       help="controllers, comma-separated (default: proposed,stock,none)")
        p.add_argument("--solver", default="active_set,osqp",
                       help="allocators of the proposed VSC, comma-separated")
        p.add_argument("--powertrain", type=_choice(POWERTRAINS, "--powertrain"), default="hybrid",
                       help="hybrid, conventional or hub (the proposed VSC needs hybrid or hub)")
        p.add_argument("--jobs", type=int, default=1, help="worker processes, >= 1")
        p.add_argument("--out", default=None, help="results folder (default: results/<timestamp>/)")
        p.add_argument("--exact-gap", action="store_true",
                       help="also log every allocation's gap to the exact reference (slower)")
        _param_files(p)
    elif command == "campaign":
        p.add_argument("file", metavar="FILE.toml", help="campaign file (docs/user/campaigns.md)")
        p.add_argument("--executor", type=_choice(("local", "dask"), "--executor"), default="local",
                       help="local process pool or a Dask cluster")
        p.add_argument("--scheduler", default=None, help="Dask scheduler address (with dask)")
        p.add_argument("--out", default=None, help="results folder (default: results/campaigns/<name>/)")
        p.add_argument("--jobs", type=int, default=None, help="workers (default: cores)")
        p.add_argument("--runs", type=int, default=None, help="override the file's runs")
        p.add_argument("--retry-failed", action="store_true", help="re-run failed runs")
        p.add_argument("--no-report", action="store_true", help="skip report.md and figures")
    return p


# options of the top-level parser that take a value (to find the subcommand among argv)
_VALUE_OPTIONS = {"--plugin", "--solver", "--maneuver", "--controller", "--powertrain", "--jobs",
                  "--out", "--mu-source", "--alloc-deadline-ms", "--from", "--problems", "--count",
                  "--seed", "--executor", "--scheduler", "--runs", "--print-completion",
                  "--vehicle", "--vsc"}


_FLAG_OPTIONS = {"--json", "--verbose", "--quiet", "--version", "--help", "--realtime",
                 "--retry-failed", "--no-report", "--no-run", "--exact-gap"}


def _abbrev_takes_value(a: str) -> bool:
    """``--solv`` (argparse accepts unique prefixes) takes a value like ``--solver``."""
    if not a.startswith("--") or "=" in a:
        return False
    hits = {o for o in _VALUE_OPTIONS | _FLAG_OPTIONS if o.startswith(a)}
    return bool(hits) and hits <= _VALUE_OPTIONS


def split_command(argv: Sequence[str]) -> tuple[str | None, list[str]]:
    """(subcommand or None for the default campaign, the other arguments). The subcommand is
    the first bare word not taken as an option's value; an unknown word is refused with the
    list of commands (and a "did you mean")."""
    argv = list(argv)
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            break
        if a.startswith("-"):
            if a in _VALUE_OPTIONS or _abbrev_takes_value(a):
                i += 1
            i += 1
            continue
        if a == "help":  # `alloc-bench help [COMMAND]`
            nxt = argv[i + 1].lower() if i + 1 < len(argv) else ""
            return (nxt, ["--help"]) if nxt in SUBCOMMANDS else (None, ["--help"])
        if a in SUBCOMMANDS:
            return a, argv[:i] + argv[i + 1:]
        low = a.lower()
        if low in SUBCOMMANDS:
            return low, argv[:i] + argv[i + 1:]
        raise UsageError(f"alloc-bench: unknown command {a!r}{_suggest(a, list(SUBCOMMANDS))}; "
                         f"commands: {', '.join(SUBCOMMANDS)}, help (none: the default campaign)")
    return None, argv


class _LogFormat(logging.Formatter):
    """``alloc-bench: message`` (info), ``alloc-bench: warning: message``; with -vv the
    logger's name too."""

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.levelno >= logging.WARNING:
            msg = f"{record.levelname.lower()}: {msg}"
        elif record.levelno < logging.INFO:
            msg = f"debug: {record.name}: {msg}"
        return f"alloc-bench: {msg}"


def _setup_logging(args: argparse.Namespace) -> None:
    """INFO by default (what the commands narrate: skipped runs, the cold start); ``-v``
    DEBUG, ``-q`` WARNING, ``-qq`` ERROR. Library modules log; they never print."""
    level = logging.INFO - 10 * int(getattr(args, "verbose", 0) or 0) \
        + 10 * int(getattr(args, "quiet", 0) or 0)
    level = min(max(level, logging.DEBUG), logging.CRITICAL)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(_LogFormat())
    root = logging.getLogger()
    for old in list(root.handlers):
        if getattr(old, "_alloc_bench", False):
            root.removeHandler(old)
    h._alloc_bench = True  # type: ignore[attr-defined]
    root.addHandler(h)
    root.setLevel(level)
    for noisy in ("numba", "distributed", "matplotlib", "asyncio", "fsspec", "PIL", "fontTools"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


_PREFIX = re.compile(r"^alloc-bench(?: (\w+))?: ")


def error_line(msg: str, command: str | None = None) -> str:
    """One line with one ``alloc-bench:`` prefix: ``alloc-bench: [command: ]message``."""
    msg = " ".join(str(msg).split("\n")[0].split()) if msg else "error"
    m = _PREFIX.match(msg)
    sub = command
    if m:
        sub = m.group(1) or None
        msg = msg[m.end():]
    if sub and not msg.startswith(f"{sub}:"):
        msg = f"{sub}: {msg}"
    return f"alloc-bench: {msg}"


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command: str | None = None
    try:
        command, rest = split_command(argv)
        try:
            args = build_parser(command).parse_args(rest)
        except SystemExit as exc:  # --help, --version
            return int(exc.code or 0)
        for k in ("plugin", "verbose", "quiet"):
            if not hasattr(args, k):
                setattr(args, k, None)
        if not hasattr(args, "json"):
            args.json = False
        _setup_logging(args)
        if getattr(args, "print_completion", None):
            return _print_completion(args.print_completion)
        _load_plugins(args.plugin)
        if command == "list":
            return _cmd_list(args)
        if command == "validate":
            return _cmd_validate(args)
        if command == "static":
            return _cmd_static(args)
        if command == "test":
            return _cmd_test(args)
        if command == "export-c":
            from experiments.offline.export_c import cmd_export_c

            return cmd_export_c(args)
        if command == "export-qpbenchmark":
            from experiments.offline.qpbenchmark_export import cmd_export_qpbenchmark

            return cmd_export_qpbenchmark(args)
        if command in ("campaign", None):  # a campaign file, or the default comparison
            from experiments.campaign import cmd_campaign

            if command is None:
                args.solvers = _solver_list(args.solver)
            return cmd_campaign(args)
        from experiments import harness  # the closed-loop commands

        if command == "run":
            return harness.cmd_run(args)
        if command == "figures":
            return harness.cmd_figures(args)
        if command == "mil":
            from experiments.mil import sil_vs_mil as mil

            return mil.cmd_mil(args)
        raise AssertionError(f"unhandled command {command!r}")  # pragma: no cover
    except UsageError as exc:
        print(error_line(str(exc), command), file=sys.stderr)
        return 2
    except OSError as exc:  # a write that failed after the checks (disk full, removed dir)
        where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"alloc-bench: {exc.strerror or type(exc).__name__}{where}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("alloc-bench: interrupted", file=sys.stderr)
        return 130
    finally:  # main() may be called again (tests, notebooks): leave no handler behind
        root = logging.getLogger()
        for h in list(root.handlers):
            if getattr(h, "_alloc_bench", False):
                root.removeHandler(h)


def _print_completion(shell: str) -> int:
    try:
        import shtab
    except ImportError:
        raise UsageError("--print-completion: needs shtab: pip install 'alloc-bench[completion]'") from None
    print(shtab.complete(completion_parser(), shell=shell))
    return 0


def completion_parser() -> argparse.ArgumentParser:
    """One parser with every subcommand, for shell completion scripts (``shtab``)."""
    p = build_parser(None)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, what in SUBCOMMANDS.items():
        sp = build_parser(name)
        sub.add_parser(name, help=what, parents=[sp], add_help=False, conflict_handler="resolve")
    return p


if __name__ == "__main__":  # pragma: no cover  (python -m experiments.cli: numba's cache first)
    from experiments.numba_cache import configure

    configure()
    sys.exit(main())
