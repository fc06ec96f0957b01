"""Run a standard test procedure for a list of configurations, store its runs, judge them.

For one test (a test file: built-in name or ``.toml`` path) and a list of configurations
(controller, allocator, powertrain), stage by stage (:class:`~experiments.standards.procedure.Procedure`):

1. every configuration's procedure gives its runs of the stage; each run's maneuver document
   is written as ``<out>/<test>/maneuvers/<key>.toml`` where every configuration runs the same
   maneuver under that key, else (a maneuver calibrated on each configuration's own earlier
   runs, as ISO 7975's held steer angle) one file per distinct maneuver,
   ``<key>-<content hash>.toml``;
2. the runs go through the default comparison's engine
   (:func:`experiments.campaign.engine.run_comparison`) into ``<out>/<test>/runs/<key>/<config>/``:
   stored, hashed (maneuver file content, controller, allocator, parameter files, version)
   and resumable as every result is: a run complete from the same inputs is not run again;
3. the finished runs' time series (the procedure's ``columns``) are read back for the next
   stage, until every configuration's procedure has no more runs;

then each configuration is evaluated and ``<out>/<test>/table.csv`` (one row per measured
value and configuration), ``table.md`` (the standard's table: measured values against the
limits, pass/fail per configuration), ``runs.csv`` (one row per run) and the procedure's figure
are written (atomically).

Configurations: ``proposed`` once per allocator; ``stock``, ``fuzzy1``, ``fuzzy2`` and ``none``
have no allocator (the solver is the proposed VSC's) and appear once each.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import logging
import math
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from experiments.standards.procedure import (
    REGISTRY,
    Evaluation,
    Procedure,
    Series,
    StandardError,
    TestRun,
)

log = logging.getLogger(__name__)

#: the procedure modules: ours, then those another helper adds (imported only if present)
PROCEDURE_MODULES = ("fmvss126", "iso7401", "iso4138", "iso3888", "brake_in_turn")
MAX_STAGES = 50  # chosen: no procedure here needs more than a handful (ISO 3888-2's speed series)
CONTROLLERS = ("proposed", "stock", "fuzzy1", "fuzzy2", "none")
_UNAVAILABLE: dict[str, str] = {}


def load_procedures() -> dict[str, type[Procedure]]:
    """Import every procedure module that exists (a missing one is skipped; one that fails to
    import is skipped with its reason in :data:`_UNAVAILABLE`); the registry."""
    for mod in PROCEDURE_MODULES:
        full = f"experiments.standards.{mod}"
        try:
            if importlib.util.find_spec(full) is None:
                continue
            importlib.import_module(full)
        except Exception as exc:  # noqa: BLE001 - a broken optional module must not stop the others
            _UNAVAILABLE[mod] = f"{type(exc).__name__}: {exc}"
            log.debug("standards: %s not loaded: %s", full, exc)
    return REGISTRY


def tests_dir() -> Path:
    return Path(str(resources.files("experiments.standards") / "tests"))


def builtin_tests() -> list[str]:
    """Names of the built-in test files (``experiments/standards/tests/*.toml``)."""
    return sorted(p.stem for p in tests_dir().glob("*.toml"))


def _suggest(word: str, options: Sequence[str]) -> str:
    import difflib

    close = difflib.get_close_matches(word.lower(), [o.lower() for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def load_test(name_or_path: str | Path) -> Procedure:
    """A test file (built-in name, case-insensitive, or a ``.toml`` path) as its procedure;
    StandardError (one line) for an unknown name, a missing or bad file, an unknown kind."""
    s = str(name_or_path)
    is_file = isinstance(name_or_path, Path) or s.endswith(".toml") or "/" in s or "\\" in s
    if is_file:
        p = Path(s)
        if not p.is_file():
            raise StandardError(f"{s}: file not found")
    else:
        names = builtin_tests()
        hit = next((n for n in names if n.lower() == s.lower()), None)
        if hit is None:
            raise StandardError(f"unknown test {s!r}{_suggest(s, names)}; built-in tests: "
                                f"{', '.join(names)} (or a test file, FILE.toml)")
        p = tests_dir() / f"{hit}.toml"
    try:
        with p.open("rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise StandardError(f"{p}: not valid TOML: {' '.join(str(exc).split())}") from None
    except UnicodeDecodeError as exc:
        raise StandardError(f"{p}: not a UTF-8 text file (byte {exc.start})") from None
    except OSError as exc:
        raise StandardError(f"{p}: cannot read: {exc.strerror or exc}") from None
    reg = load_procedures()
    kind = doc.get("kind")
    if kind is None:
        raise StandardError(f"{p}: kind: missing field; kinds: {', '.join(sorted(reg))}")
    if not isinstance(kind, str) or kind not in reg:
        why = f" ({_UNAVAILABLE[kind]})" if isinstance(kind, str) and kind in _UNAVAILABLE else ""
        raise StandardError(f"{p}: kind: unknown kind {kind!r}{why}"
                            f"{_suggest(str(kind), sorted(reg))}; kinds: {', '.join(sorted(reg))}")
    name = doc.get("name", p.stem)
    import re

    if not isinstance(name, str) or not re.match(r"^[A-Za-z0-9_.-]+$", name) or set(name) == {"."}:
        raise StandardError(f"{p}: name: expected a name of letters, digits, _ . -, got {name!r}")
    cls = reg[kind]
    import inspect

    if "where" in inspect.signature(cls.__init__).parameters:  # names the file in its errors
        return cls(doc, name, where=str(p))  # type: ignore[call-arg]
    return cls(doc, name)


# ---------------------------------------------------------------------------------------
# configurations


@dataclass(frozen=True)
class Config:
    """One configuration a test runs for: controller, the proposed VSC's allocator, powertrain."""

    controller: str
    solver: str | None = None
    powertrain: str = "hybrid"

    def label(self) -> str:
        s = self.controller + (f"-{self.solver}" if self.solver else "")
        return s + ("" if self.powertrain == "hybrid" else f"@{self.powertrain}")

    def as_dict(self) -> dict[str, str]:
        return {"controller": self.controller, "solver": self.solver or "",
                "powertrain": self.powertrain}


def configurations(controllers: Sequence[str], solvers: Sequence[str],
                   powertrain: str = "hybrid") -> list[Config]:
    """proposed x solvers, then each other controller once (they have no allocator)."""
    out: list[Config] = []
    for c in dict.fromkeys(controllers):
        if c not in CONTROLLERS:
            raise StandardError(f"unknown controller {c!r}{_suggest(c, CONTROLLERS)}; "
                                f"controllers: {', '.join(CONTROLLERS)}")
        if c == "proposed":
            if not solvers:
                raise StandardError("the proposed controller needs at least one allocator (--solver)")
            out += [Config(c, s, powertrain) for s in dict.fromkeys(solvers)]
        else:
            out.append(Config(c, None, powertrain))
    if not out:
        raise StandardError("no configuration to run (give at least one controller)")
    return out


# ---------------------------------------------------------------------------------------
# maneuver documents as TOML


def _toml_value(v: Any, where: str) -> str:
    if isinstance(v, np.generic):  # numpy scalars: repr(np.float64(5.0)) is not TOML
        v = v.item()
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise StandardError(f"{where}: not a finite number: {v!r}")
        return repr(float(v))
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (JSON escapes are TOML escapes)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x, where) for x in v) + "]"
    raise StandardError(f"{where}: cannot write {type(v).__name__} {v!r} to TOML")


def to_toml(doc: Mapping[str, Any]) -> str:
    """A maneuver document (scalars, lists, one level of tables) as TOML text."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    for k, v in doc.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v, k)}")
    for k, tab in tables:
        lines += ["", f"[{k}]"]
        for kk, vv in tab.items():
            if isinstance(vv, Mapping):
                raise StandardError(f"{k}.{kk}: nested tables are not maneuver fields")
            lines.append(f"{kk} = {_toml_value(vv, f'{k}.{kk}')}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------
# running


@dataclass
class TestOutcome:
    """What :func:`run_test` did for one test."""

    name: str
    kind: str
    title: str
    dir: Path
    configs: list[Config]
    evaluations: list[Evaluation] = field(default_factory=list)
    failures: list[tuple[str, str]] = field(default_factory=list)  # (config or run, one line)
    runs: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    files: list[Path] = field(default_factory=list)
    interrupted: bool = False

    @property
    def passed(self) -> dict[str, bool | None]:
        return {_label(e.config): e.passed for e in self.evaluations}


def _label(cfg: Mapping[str, str]) -> str:
    return Config(cfg["controller"], cfg.get("solver") or None,
                  cfg.get("powertrain", "hybrid")).label()


def _specs(cfg: Config, paths: Mapping[str, Path], keys: Sequence[str], options: Mapping[str, Any]) -> list[Any]:
    from experiments.sim.spec import RunSpec

    return [RunSpec(str(paths[k]), cfg.controller, cfg.solver, cfg.powertrain, **options)
            for k in keys]


def check_configs(configs: Sequence[Config]) -> None:
    """Refuse (StandardError) a configuration that cannot run: an unknown allocator, an
    allocator that cannot serve the proposed VSC, the proposed VSC without the hybrid."""
    from allocators import RegistryError, get
    from experiments.harness import impossible
    from experiments.sim.spec import RunSpec

    for c in configs:
        if c.solver:
            try:
                get(c.solver)
            except RegistryError as exc:
                raise StandardError(str(exc)) from None
        why = impossible(RunSpec("x", c.controller, c.solver, c.powertrain))
        if why:
            raise StandardError(f"{c.label()}: {why}")


def run_test(test: str | Path | Procedure, configs: Sequence[Config], out: str | Path, *,
             jobs: int = 1, plugins: Sequence[str] = (), quiet: bool = True,
             exact_gap: bool = False, vehicle_file: str | None = None,
             vsc_file: str | None = None) -> TestOutcome:
    """Run ``test`` for every configuration into ``<out>/<test name>/`` and judge it.

    ``exact_gap`` (default off): log every allocation's gap to the exact reference, as the
    default comparison does; a standard judges the vehicle, not the allocator's optimality,
    and the reference solve costs more than the run with an external solver. Bad input
    (test file, configuration): StandardError before anything is written. A failed run is a
    failure of its configuration (reported, not raised); the others are evaluated."""
    from experiments.campaign.engine import run_comparison
    from experiments.campaign.spec import CampaignError
    from experiments.campaign.store import run_dir_of
    from experiments.reporting import outputs

    t_wall = time.perf_counter()
    proc0 = test if isinstance(test, Procedure) else load_test(test)
    configs = list(dict.fromkeys(configs))
    check_configs(configs)
    out = Path(out)
    tdir = out / proc0.name
    mdir, rdir = tdir / "maneuvers", tdir / "runs"
    doc_src = proc0.doc
    procs = {c: type(proc0)(doc_src, proc0.name, **_where(proc0)) for c in configs}
    done: dict[Config, dict[str, Series]] = {c: {} for c in configs}
    active = list(configs)
    res = TestOutcome(proc0.name, proc0.kind, proc0.title, tdir, configs)
    options: dict[str, Any] = {"exact_gap": exact_gap}
    if vehicle_file:
        options["vehicle_file"] = str(vehicle_file)
    if vsc_file:
        options["vsc_file"] = str(vsc_file)
    cols = proc0.columns
    written: dict[str, str] = {}
    for n in range(MAX_STAGES + 1):
        stage: dict[Config, list[TestRun]] = {}
        for c in active:
            try:
                runs = procs[c].stage(n, done[c])
            except StandardError as exc:
                res.failures.append((c.label(), str(exc)))
                continue
            if runs:
                stage[c] = runs
        active = list(stage)
        if not active:
            break
        if n == MAX_STAGES:
            raise StandardError(f"{proc0.name}: more than {MAX_STAGES} stages (a procedure bug)")
        # check every document before writing any of this stage
        from experiments.standards.procedure import probe_maneuvers

        texts: dict[tuple[Config, str], str] = {}
        for c, runs in stage.items():
            keys = [r.key for r in runs]
            if len(set(keys)) != len(keys) or set(keys) & set(done[c]):
                raise StandardError(f"{proc0.name}: stage {n} repeats a run key (a procedure bug)")
            probe_maneuvers(runs, f"{proc0.name} stage {n}")
            for r in runs:
                texts[c, r.key] = _maneuver_text(proc0, r.maneuver, r.key)
        # one file per key where every configuration runs the same maneuver; where a key's
        # maneuver depends on the configuration (a steer angle calibrated on that car), one
        # file (and maneuver name, so run folder) per distinct maneuver, named by its content
        by_key: dict[str, set[str]] = {}
        for (_c, key), txt in texts.items():
            by_key.setdefault(key, set()).add(txt)
        mdir.mkdir(parents=True, exist_ok=True)
        paths: dict[tuple[Config, str], Path] = {}
        stems: dict[tuple[Config, str], str] = {}
        for c, runs in stage.items():
            for r in runs:
                txt = texts[c, r.key]
                stem = r.key
                if len(by_key[r.key]) > 1 or written.setdefault(r.key, txt) != txt:
                    stem = f"{r.key}-{hashlib.sha256(txt.encode()).hexdigest()[:10]}"
                    txt = _maneuver_text(proc0, r.maneuver, stem)
                p = mdir / f"{stem}.toml"
                if not p.is_file() or p.read_text(encoding="utf-8") != txt:
                    outputs.atomic_write_text(p, txt)
                paths[c, r.key], stems[c, r.key] = p, stem
        specs = []
        for c, runs in stage.items():
            specs += _specs(c, {r.key: paths[c, r.key] for r in runs}, [r.key for r in runs],
                            options)
        try:
            oc = run_comparison(specs, rdir, max(1, jobs), tuple(plugins), quiet=quiet, logger=log,
                                warn=False)
        except CampaignError as exc:
            raise StandardError(str(exc)) from None
        res.runs += len(oc.cases)
        res.skipped += oc.skipped
        failed = {(c["spec"].controller, c["spec"].solver, c["spec"].maneuver): err
                  for c, err in oc.failures}
        if oc.interrupted:
            res.interrupted = True
            break
        for c, runs in stage.items():
            for r in runs:
                path = paths[c, r.key]
                err = failed.get((c.controller, c.solver, str(path)))
                d = run_dir_of(rdir, _specs(c, {r.key: path}, [r.key], options)[0],
                               stems[c, r.key])
                if err is not None or not outputs.is_complete(d):
                    res.failures.append((f"{c.label()}: {r.key}", err or "run not complete"))
                    continue
                ts = outputs.read_parquet(d / "timeseries.parquet")
                done[c][r.key] = {k: np.asarray(v) for k, v in ts.items()
                                  if cols is None or k in cols}
        bad = {c for c in active if any(f.startswith(c.label() + ": ") for f, _ in res.failures)}
        active = [c for c in active if c not in bad]
        for c in bad:
            procs.pop(c, None)
    if res.interrupted:
        res.wall_s = time.perf_counter() - t_wall
        return res
    for c in configs:
        if c not in procs or any(f == c.label() or f.startswith(c.label() + ": ")
                                 for f, _ in res.failures):
            continue
        try:
            ev = procs[c].evaluate(done[c])
        except StandardError as exc:
            res.failures.append((c.label(), str(exc)))
            continue
        ev.config = c.as_dict()
        res.evaluations.append(ev)
    res.files = write_tables(res, proc0)
    res.wall_s = time.perf_counter() - t_wall
    return res


def _maneuver_text(proc: Procedure, maneuver: Mapping[str, Any], name: str) -> str:
    doc = dict(maneuver)
    doc["name"] = name
    return f"# {proc.title}: run {name} (written by alloc-bench test)\n" + to_toml(doc)


def _where(proc: Procedure) -> dict[str, Any]:
    import inspect

    w = getattr(proc, "where", None)
    if w is not None and "where" in inspect.signature(type(proc).__init__).parameters:
        return {"where": w}
    return {}


# ---------------------------------------------------------------------------------------
# tables


def _cell(v: Any, unit: str = "") -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        if unit == "%":
            return f"{v:.1f}"
        return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def _verdict(p: bool | None) -> str:
    return "-" if p is None else ("pass" if p else "FAIL")


def table_markdown(res: TestOutcome) -> str:
    """The standard's table: a row per measured value, a column per configuration, the limit."""
    evs = res.evaluations
    lines = [f"### {res.title} (`{res.name}`)", ""]
    if not evs:
        return "\n".join(lines + ["No configuration was evaluated.", ""])
    head = ["measured", "unit", "limit"] + [_label(e.config) for e in evs]
    names: list[str] = []
    for e in evs:
        for m in e.measured:
            if m.name not in names:
                names.append(m.name)
    body = []
    for nm in names:
        ms = [next((m for m in e.measured if m.name == nm), None) for e in evs]
        ref = next(m for m in ms if m is not None)
        lim = "-" if ref.limit is None else f"{ref.sense} {_cell(ref.limit, ref.unit)}"
        if ref.note and ref.limit is not None:
            lim += f" ({ref.note})"
        cells = []
        for m in ms:
            if m is None:
                cells.append("")
            else:
                cells.append(_cell(m.value, m.unit) + ("" if m.passed is None else
                                                       f" {_verdict(m.passed)}"))
        body.append([nm, ref.unit, lim] + cells)
    body.append(["**overall**", "", ""] + [f"**{_verdict(e.passed)}**" for e in evs])
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("---" for _ in head) + "|")
    lines += ["| " + " | ".join(b) + " |" for b in body]
    lines.append("")
    notes = [f"- {_label(e.config)}: {n}" for e in evs for n in e.notes]
    notes += [f"- {who}: {why}" for who, why in res.failures]
    if notes:
        lines += ["Notes:", ""] + notes + [""]
    return "\n".join(lines)


def write_tables(res: TestOutcome, proc: Procedure) -> list[Path]:
    """``table.csv``, ``runs.csv``, ``table.md``, ``evaluation.json`` and the figure."""
    from experiments.reporting import outputs

    res.dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for e in res.evaluations:
        for m in e.measured:
            rows.append({**e.config, "test": res.name, "kind": res.kind, "measured": m.name,
                         "value": m.value, "unit": m.unit, "limit": m.limit, "sense": m.sense or "",
                         "passed": "" if m.passed is None else m.passed, "note": m.note})
        rows.append({**e.config, "test": res.name, "kind": res.kind, "measured": "overall",
                     "value": None, "unit": "", "limit": None, "sense": "",
                     "passed": "" if e.passed is None else e.passed, "note": ""})
    files = [outputs.write_csv(res.dir / "table.csv", rows)] if rows else []
    run_rows = [{**e.config, **r} for e in res.evaluations for r in e.rows]
    if run_rows:
        files.append(outputs.write_csv(res.dir / "runs.csv", run_rows))
    files.append(outputs.atomic_write_text(res.dir / "table.md", table_markdown(res)))
    files.append(outputs.write_json(res.dir / "evaluation.json", {
        "test": res.name, "kind": res.kind, "title": res.title,
        "evaluations": [{"config": e.config, "passed": e.passed, "notes": e.notes,
                         "measured": [{"name": m.name, "value": m.value, "unit": m.unit,
                                       "limit": m.limit, "sense": m.sense, "passed": m.passed,
                                       "note": m.note} for m in e.measured],
                         "data": e.data} for e in res.evaluations],
        "failures": [list(f) for f in res.failures]}))
    if res.evaluations:
        try:
            fig = proc.figure(res.evaluations, res.dir / f"{res.name}.png")
        except Exception as exc:  # noqa: BLE001 - a figure must not lose the tables
            log.warning("%s: figure not drawn: %s", res.name, exc)
            fig = None
        if fig is not None:
            files.append(Path(fig))
    return files


def run(tests: str | Path | Sequence[str | Path], controllers: Sequence[str] = ("proposed", "stock", "none"),
        solvers: Sequence[str] = ("active_set", "osqp"), out: str | Path = "results/standards", *,
        powertrain: str = "hybrid", **options: Any) -> list[TestOutcome]:
    """Python entry: run each test (name or file) for proposed x ``solvers`` and each other
    controller once; the outcomes (``.evaluations``, ``.passed``, ``.files``). ``options``
    go to :func:`run_test` (``jobs``, ``exact_gap``, ``vehicle_file``, ``vsc_file``)."""
    items = [tests] if isinstance(tests, str | Path) else list(tests)
    procs = [t if isinstance(t, Procedure) else load_test(t) for t in items]  # all checked first
    configs = configurations(controllers, solvers, powertrain)
    check_configs(configs)
    return [run_test(p, configs, out, **options) for p in procs]


def run_cli(tests: Sequence[str], controllers: Sequence[str], solvers: Sequence[str],
            powertrain: str, out: Path, *, jobs: int = 1, plugins: Sequence[str] = (),
            as_json: bool = False, exact_gap: bool = False, vehicle_file: str | None = None,
            vsc_file: str | None = None) -> int:
    """``alloc-bench test``: load and check every test and configuration (StandardError, one
    line, nothing written), run each test, print its table. Exit code: 0 every run done (the
    verdicts are in the tables), 1 a run or an evaluation failed, 130 interrupted."""
    import sys

    procs = [load_test(t) for t in tests]
    if len({p.name for p in procs}) != len(procs):
        raise StandardError("two tests have the same name (their folders would collide)")
    configs = configurations(controllers, solvers, powertrain)
    check_configs(configs)
    outcomes = []
    for p in procs:
        res = run_test(p, configs, out, jobs=jobs, plugins=plugins, quiet=as_json,
                       exact_gap=exact_gap, vehicle_file=vehicle_file, vsc_file=vsc_file)
        outcomes.append(res)
        if res.interrupted:
            print("alloc-bench: test: interrupted (completed runs stay; re-run to resume)",
                  file=sys.stderr)
            return 130
        if not as_json:
            print(table_markdown(res))
            print(f"{res.name}: {res.runs} run(s) ({res.skipped} already done), "
                  f"{res.wall_s:.1f} s; results: {res.dir}")
    if as_json:
        print(json.dumps([{"test": r.name, "kind": r.kind, "dir": str(r.dir), "passed": r.passed,
                           "failures": [list(f) for f in r.failures],
                           "measured": {_label(e.config): {m.name: m.value for m in e.measured}
                                        for e in r.evaluations}} for r in outcomes],
                         indent=1, default=str))
    failed = [(r.name, who, why) for r in outcomes for who, why in r.failures]
    for name, who, why in failed:
        print(f"alloc-bench: test: {name}: {who}: {' '.join(why.split())}", file=sys.stderr)
    return 1 if failed else 0
