"""Bad inputs, each refused in one line: exit code 2, one line on stderr, no traceback, and no
result on disk changed or gone (issue 12).

The CLI runs in-process (``experiments.cli.main(argv)``) with stdout/stderr captured. Three kinds
of case:

- a parametrised list of the hostile inputs the issue names (``--out`` a file, under a file, in
  ``/proc``, on a read-only filesystem; non-UTF-8 files; names ``.``, ``..`` and with trailing
  space; ``--scheduler "not a url"``; ``--jobs`` 0 and huge; ``runs = 1e12``; ``duration_s``
  far too long or shorter than a control step; insane noise; ``--solver ""``; ...);
- hypothesis-generated maneuver files and campaign files (one field of a valid file replaced by
  a hostile value): every file the parser refuses must be refused by the CLI the same way;
- hypothesis-generated CLI argument lists; anything the CLI accepts is stopped before it would
  run anything (the run functions are replaced by a sentinel), so the suite stays fast.

At the end of the module one line is printed: ``bad inputs: N tried, M handled cleanly``
(``pytest tests/test_bad_inputs.py -q -s`` shows it).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import sys
from pathlib import Path
from unittest import mock

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.cli import main

TINY = {
    "name": "tiny_bad", "surface": "dry", "speed_kph": 50.0, "duration_s": 0.05,
    "steering": {"kind": "step", "amplitude_deg": 10.0, "t_start": 0.01, "rise_s": 0.01},
}
CAMPAIGN = {
    "name": "tiny_camp", "seed": 1, "runs": 1, "maneuvers": ["tiny_bad.toml"],
    "controllers": ["none"],
    "vehicle": {"mass_scale": {"dist": "uniform", "lo": 0.95, "hi": 1.05}},
    "noise": {"r_std_degs": 0.1},
}
TALLY = {"tried": 0, "clean": 0}


# ---------------------------------------------------------------------------------------
# helpers


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    top = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"[{json.dumps(k)}]\n" + "\n".join(f"{json.dumps(kk)} = {toml_value(vv)}"
                                                 for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n" + "\n".join(tables) + "\n"


def snapshot(root: Path) -> dict[str, tuple[int, int, str]]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            st_ = p.stat()
            out[str(p.relative_to(root))] = (st_.st_size, st_.st_mtime_ns,
                                             hashlib.sha256(p.read_bytes()).hexdigest())
        elif p.is_dir():
            out[str(p.relative_to(root)) + "/"] = (0, 0, "")
    return out


class WouldRun(Exception):
    """Raised instead of running anything when the CLI accepted the arguments."""


def _would_run(*a, **k):
    raise WouldRun


@contextlib.contextmanager
def nothing_runs():
    with contextlib.ExitStack() as es:
        for target in ("experiments.harness.run_campaign", "experiments.campaign.run_campaign",
                       "experiments.offline.static.run_static", "plant.validation.run_checks",
                       "experiments.reporting.figures.make_figures", "experiments.mil.sil_vs_mil.run_pair"):
            es.enter_context(mock.patch(target, _would_run))
        yield


def call(argv: list[str]) -> tuple[int | None, str, str]:
    """main(argv) in-process; rc None when it would have run something."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), nothing_runs():
        try:
            rc = main(argv)
        except WouldRun:
            rc = None
    return rc, out.getvalue(), err.getvalue()


def assert_refused(ctx, argv: list[str], rc_want: int = 2) -> None:
    """The core check of every case; counts it in the tally."""
    TALLY["tried"] += 1
    before = snapshot(ctx.root)
    rc, _out, err = call(argv)
    after = snapshot(ctx.root)
    assert rc == rc_want, f"{argv}: exit {rc}, stderr {err!r}"
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].strip(), f"{argv}: stderr {err!r}"
    assert after == before, f"{argv}: files changed: " + ", ".join(
        sorted(set(after) ^ set(before)) or [k for k in after if after[k] != before.get(k)])
    TALLY["clean"] += 1


# ---------------------------------------------------------------------------------------
# the shared tree: a completed run and a completed campaign that nothing may touch


class Ctx:
    pass


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    c = Ctx()
    c.root = root
    c.tiny = root / "tiny_bad.toml"
    c.tiny.write_text(to_toml(TINY))
    c.camp = root / "camp.toml"
    c.camp.write_text(to_toml(CAMPAIGN))
    c.file = root / "a_file.txt"
    c.file.write_text("not a directory\n")
    c.res = root / "res"
    c.camp_out = root / "camp_out"
    old = os.getcwd()
    os.chdir(root)  # the default results/<timestamp> would land here
    try:
        assert main(["run", "--maneuver", str(c.tiny), "--controller", "none",
                     "--out", str(c.res)]) == 0
        assert main(["campaign", str(c.camp), "--out", str(c.camp_out), "--jobs", "1",
                     "--no-report"]) == 0
        assert (c.res / "tiny_bad" / "none" / "kpis.json").exists()
        yield c
    finally:
        os.chdir(old)
        print(f"\nbad inputs: {TALLY['tried']} tried, {TALLY['clean']} handled cleanly",
              file=sys.__stderr__)


def _file(ctx, name: str, text: str | bytes) -> str:
    p = ctx.root / "inputs" / name
    p.parent.mkdir(exist_ok=True)
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return str(p)


def _maneuver(ctx, fname: str, **changes) -> str:
    doc = {**TINY, **changes}
    return _file(ctx, f"{fname}.toml", to_toml({k: v for k, v in doc.items() if v is not None}))


def _campaign(ctx, fname: str, **changes) -> str:
    doc = {**CAMPAIGN, "maneuvers": [str(ctx.tiny)], **changes}
    return _file(ctx, f"{fname}.toml", to_toml({k: v for k, v in doc.items() if v is not None}))


# ---------------------------------------------------------------------------------------
# the cases the issue lists


def _outs(ctx):
    return {"a file": str(ctx.file), "under a file": str(ctx.file / "sub"),
            "in /proc": "/proc/alloc_bench_out", "read-only filesystem": "/sys/alloc_bench_out",
            "empty": ""}


def _commands(ctx):
    return {"run": ["run", "--maneuver", str(ctx.tiny), "--controller", "none"],
            "default": ["--maneuver", str(ctx.tiny), "--controller", "none", "--jobs", "1"],
            "campaign": ["campaign", str(ctx.camp), "--jobs", "1"]}


@pytest.mark.parametrize("cmd", ["run", "default", "campaign"])
@pytest.mark.parametrize("where", ["a file", "under a file", "in /proc", "read-only filesystem",
                                   "empty"])
def test_out_that_cannot_hold_results(ctx, cmd, where):
    assert_refused(ctx, _commands(ctx)[cmd] + ["--out", _outs(ctx)[where]])


def test_out_without_permission(ctx, tmp_path):
    if os.geteuid() == 0:  # root writes through any mode bits: /sys covers read-only above
        d = "/sys/kernel/alloc_bench_out"
    else:
        p = ctx.root / "locked"
        p.mkdir(exist_ok=True)
        p.chmod(0o555)
        d = str(p / "out")
    assert_refused(ctx, _commands(ctx)["run"] + ["--out", d])


def test_figures_from_and_out_files(ctx):
    assert_refused(ctx, ["figures", "--from", str(ctx.file)])
    assert_refused(ctx, ["figures", "--from", str(ctx.res), "--out", str(ctx.file)])


@pytest.mark.parametrize("cmd", ["run", "default", "campaign"])
def test_non_utf8_maneuver_file(ctx, cmd):
    f = _file(ctx, "latin1.toml", to_toml(TINY).replace("tiny_bad", "caf\xe9").encode("latin-1"))
    if cmd == "campaign":
        argv = ["campaign", _campaign(ctx, "c_latin1", maneuvers=[f]),
                "--out", str(ctx.root / "o")]
    else:
        argv = [*_commands(ctx)[cmd], "--out", str(ctx.root / "o")]
        argv[argv.index(str(ctx.tiny))] = f
    assert_refused(ctx, argv)


def test_non_utf8_campaign_file(ctx):
    f = _file(ctx, "c_bin.toml", b'name = "\xff\xfe"\nseed = 1\n')
    assert_refused(ctx, ["campaign", f, "--out", str(ctx.root / "o")])


@pytest.mark.parametrize("name", [".", "..", "x ", " x", "a/b", "", "a\\b", "tab\t"])
def test_maneuver_names_that_would_leave_out(ctx, name):
    f = _maneuver(ctx, "named", name=name)
    assert_refused(ctx, ["run", "--maneuver", f, "--controller", "none", "--out", str(ctx.res)])


@pytest.mark.parametrize("name", [".", "..", "x ", " x", "a/b", "", "nl\n"])
def test_campaign_names_that_would_leave_out(ctx, name):
    f = _campaign(ctx, "c_named", name=name)
    assert_refused(ctx, ["campaign", f, "--jobs", "1"])


@pytest.mark.parametrize("addr", ["not a url", "tcp://", "host:99999", "http://x:1", ""])
def test_scheduler_not_an_address(ctx, addr):
    assert_refused(ctx, ["campaign", str(ctx.camp), "--executor", "dask", "--scheduler", addr,
                         "--out", str(ctx.camp_out)])


@pytest.mark.parametrize("cmd", ["default", "campaign"])
@pytest.mark.parametrize("jobs", ["0", "-1", "100000"])
def test_jobs_zero_negative_or_absurd(ctx, cmd, jobs):
    argv = _commands(ctx)[cmd]
    argv = [a for a in argv if a != "1" and a != "--jobs"] + ["--jobs", jobs]
    assert_refused(ctx, argv + ["--out", str(ctx.res if cmd == "default" else ctx.camp_out)])


@pytest.mark.parametrize("change", [{"runs": 10**12}, {"runs": 1e12},
                                    {"runs": None, "total_runs": 10**13}])
def test_runs_refused_before_planning(ctx, change):
    assert_refused(ctx, ["campaign", _campaign(ctx, "c_runs", **change), "--jobs", "1",
                         "--out", str(ctx.root / "o")])


def test_runs_option_refused(ctx):
    assert_refused(ctx, ["campaign", str(ctx.camp), "--runs", str(10**12), "--out",
                         str(ctx.camp_out)])
    assert_refused(ctx, ["campaign", str(ctx.camp), "--runs", "0", "--out", str(ctx.camp_out)])


@pytest.mark.parametrize("duration", [1e5, 1e-4, 0.0, -1.0, math.nan, math.inf])
def test_duration_refused(ctx, duration):
    f = _maneuver(ctx, "dur", duration_s=duration)
    assert_refused(ctx, ["run", "--maneuver", f, "--controller", "none", "--out", str(ctx.res)])


@pytest.mark.parametrize("noise", [{"r_std_degs": 1e9}, {"r_bias_degs": -1e9},
                                   {"ay_std_ms2": -1.0}, {"omega_fl_std_rpm": 1e7},
                                   {"delta_sw_bias_deg": {"dist": "normal", "mean": 0.0,
                                                          "std": 1e6}}])
def test_noise_without_sense(ctx, noise):
    assert_refused(ctx, ["campaign", _campaign(ctx, "c_noise", noise=noise), "--out",
                         str(ctx.root / "o")])


@pytest.mark.parametrize("argv", [
    ["--solver", "", "--maneuver", "{tiny}", "--controller", "proposed"],
    ["--solver", "active_set,,osqp", "--maneuver", "{tiny}"],
    ["--solver", " ", "--maneuver", "{tiny}"],
    ["run", "--maneuver", "{tiny}", "--controller", "proposed", "--solver", ""],
    ["static", "--solver", ""],
    ["static", "--solver", "active_set", "--count", "0"],
    ["static", "--solver", "active_set", "--count", str(10**12)],
])
def test_empty_solver_and_counts(ctx, argv):
    assert_refused(ctx, [a.replace("{tiny}", str(ctx.tiny)) for a in argv] + (
        ["--out", str(ctx.res)] if argv[0] != "static" else []))


@pytest.mark.parametrize("ms", ["0", "-5", "nan", "inf", "x"])
def test_deadline_refused(ctx, ms):
    assert_refused(ctx, _commands(ctx)["run"] + ["--alloc-deadline-ms", ms, "--out", str(ctx.res)])


def test_plugin_name_that_would_leave_out(ctx):
    """A plugin allocator named with "/": refused at the output-path level too (registration
    refuses it in allocators/registry.py)."""
    plug = _file(ctx, "evil_plugin.py", (
        "import numpy as np\n"
        "from allocators import AllocationResult, Allocator, Status, register\n"
        "try:\n"
        "    @register('../../evil')\n"
        "    class Evil(Allocator):\n"
        "        description = 'writes outside --out'\n"
        "        def _solve(self, p):\n"
        "            return AllocationResult(u=np.zeros(p.n), status=Status.OPTIMAL)\n"
        "except Exception:\n"
        "    pass\n"))
    assert_refused(ctx, ["run", "--maneuver", str(ctx.tiny), "--controller", "proposed",
                         "--solver", "../../evil", "--plugin", plug, "--out", str(ctx.res)])
    assert_refused(ctx, ["--maneuver", str(ctx.tiny), "--controller", "proposed", "--solver",
                         "../../evil", "--plugin", plug, "--jobs", "1", "--out", str(ctx.res)])
    camp = _campaign(ctx, "c_evil", controllers=["proposed"], solvers=["../../evil"],
                     timeseries=True)
    assert_refused(ctx, ["campaign", camp, "--plugin", plug, "--jobs", "1",
                         "--out", str(ctx.root / "o")])
    assert not (ctx.root.parent / "evil").exists()


def test_missing_files(ctx):
    assert_refused(ctx, ["run", "--maneuver", str(ctx.root / "nope.toml"), "--controller", "none",
                         "--out", str(ctx.res)])
    assert_refused(ctx, ["campaign", str(ctx.root / "nope.toml")])
    assert_refused(ctx, ["run", "--maneuver", str(ctx.tiny), "--controller", "none",
                         "--plugin", str(ctx.root / "nope.py"), "--out", str(ctx.res)])


def test_two_maneuvers_one_name(ctx):
    other = _maneuver(ctx, "same_name", speed_kph=80.0)
    assert_refused(ctx, ["--maneuver", str(ctx.tiny), "--maneuver", other, "--controller",
                         "none", "--jobs", "1", "--out", str(ctx.res)])


def test_damaged_campaign_directory(ctx, tmp_path):
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    bad = ctx.root / "camp_corrupt"
    shutil.copytree(ctx.camp_out, bad)
    (bad / "campaign.json").write_text("{ torn")
    assert_refused(ctx, ["campaign", str(ctx.camp), "--jobs", "1", "--out", str(bad)])
    foreign = ctx.root / "camp_foreign"
    shutil.copytree(ctx.camp_out, foreign)
    pq.write_table(pa.table({"x": [1.0]}), foreign / "kpis" / "part-99999999.parquet")
    assert_refused(ctx, ["campaign", str(ctx.camp), "--jobs", "1", "--out", str(foreign)])


# ---------------------------------------------------------------------------------------
# hypothesis: hostile values in maneuver and campaign files, and hostile argument lists

HOSTILE = st.one_of(
    st.none(), st.booleans(), st.integers(-10**13, 10**13),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(
        ["", ".", "..", " x", "x ", "a/b", "dry", "path", "table", "\u00e9", "1e12"]),
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), max_size=4),
)
SETTINGS = settings(max_examples=150, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])
MANEUVER_FIELDS = ["name", "surface", "mu", "speed_kph", "duration_s", "steering_ratio",
                   "driver", "stock_vsc", "steering.kind", "steering.amplitude_deg",
                   "steering.t_start", "steering.rise_s", "steering.x", "pedals.t",
                   "pedals.brake", "description"]
CAMPAIGN_FIELDS = ["name", "seed", "runs", "maneuvers", "controllers", "solvers", "powertrain",
                   "mu_source", "batch", "vehicle.mass_scale", "friction.mu",
                   "driver.speed_kph", "noise.r_std_degs", "noise.ay_bias_ms2",
                   "criteria.spin_beta_deg", "timeseries"]


def _mutate(base: dict, path: str, value) -> dict:
    doc = json.loads(json.dumps(base))
    parts = path.split(".")
    tab = doc
    for p in parts[:-1]:
        tab = tab.setdefault(p, {})
    if value is None:
        tab.pop(parts[-1], None)
    else:
        tab[parts[-1]] = value
    return doc


@SETTINGS
@given(changes=st.lists(st.tuples(st.sampled_from(MANEUVER_FIELDS), HOSTILE), min_size=1,
                        max_size=3))
def test_generated_maneuver_files(ctx, changes):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    doc = TINY
    for field, value in changes:
        doc = _mutate(doc, field, value)
        if field in ("pedals.t", "pedals.brake"):
            doc.setdefault("pedals", {}).setdefault("t", [0.0, 0.05])
    f = _file(ctx, "gen_maneuver.toml", to_toml(doc))
    try:
        load_maneuver(f)
    except ManeuverError:
        assert_refused(ctx, ["run", "--maneuver", f, "--controller", "none",
                             "--out", str(ctx.res)])
        return
    # accepted by the parser: the CLI must accept it too (and then it would run)
    rc, _o, err = call(["run", "--maneuver", f, "--controller", "none", "--out", str(ctx.res)])
    assert rc is None or (rc == 2 and err.count("\n") == 1), err


@SETTINGS
@given(changes=st.lists(st.tuples(st.sampled_from(CAMPAIGN_FIELDS), HOSTILE), min_size=1,
                        max_size=3))
def test_generated_campaign_files(ctx, changes):
    from experiments.campaign import CampaignError, load_campaign

    doc = {**CAMPAIGN, "maneuvers": [str(ctx.tiny)]}
    for field, value in changes:
        doc = _mutate(doc, field, value)
    f = _file(ctx, "gen_campaign.toml", to_toml(doc))
    try:
        load_campaign(f)
    except CampaignError:
        assert_refused(ctx, ["campaign", f, "--jobs", "1", "--out", str(ctx.root / "gen_o")])
        return
    rc, _o, err = call(["campaign", f, "--jobs", "1", "--out", str(ctx.root / "gen_o")])
    assert rc is None or (rc == 2 and err.count("\n") == 1), err


FLAGS = ["--solver", "--maneuver", "--controller", "--powertrain", "--jobs", "--out", "--json",
         "--mu-source", "--alloc-deadline-ms", "--runs", "--executor", "--scheduler", "--count",
         "--from", "--plugin", "--problems"]
VALUES = ["", "0", "-1", "1e12", "nan", ".", "..", "/proc/x", "{file}", "{file}/x", "x y", "\x00",
          "-", "--", "1e-4", "100000", "/sys/x", "a,,b",
          "active_set", "none", "proposed", "hybrid", "lane_change_dry", "{tiny}", "dask"]


@SETTINGS
@given(cmd=st.sampled_from([None, "run", "campaign", "static", "figures", "list"]),
       rest=st.lists(st.one_of(st.sampled_from(FLAGS), st.sampled_from(VALUES)), max_size=7))
def test_generated_argument_lists(ctx, cmd, rest):
    argv = ([cmd] if cmd else []) + [a.replace("{file}", str(ctx.file)).replace(
        "{tiny}", str(ctx.tiny)) for a in rest]
    if cmd == "campaign":
        argv.insert(1, str(ctx.camp))
    before = snapshot(ctx.root)
    rc, _o, err = call(argv)
    assert snapshot(ctx.root) == before, argv
    assert "Traceback" not in err
    if rc is None or rc == 0:  # accepted (it would have run), or `list`
        return
    TALLY["tried"] += 1
    assert rc == 2, (argv, rc, err)
    assert len(err.strip().splitlines()) == 1, (argv, err)
    TALLY["clean"] += 1


@settings(max_examples=30, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(changes=st.lists(st.tuples(st.sampled_from(
    ["speed_kph", "mu", "steering_ratio", "steering.amplitude_deg", "steering.t_start",
     "steering.rise_s", "surface"]), HOSTILE), min_size=1, max_size=2))
def test_generated_maneuvers_the_parser_accepts_run_or_fail_in_one_line(ctx, changes):
    """Hostile values the parser lets through (huge speeds, odd ratios) are run for real (50
    steps, no controller): a clean result, or exit 1 with one line per failed run."""
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    doc = TINY
    for field, value in changes:
        doc = _mutate(doc, field, value)
    f = _file(ctx, "gen_run.toml", to_toml(doc))
    try:
        load_maneuver(f)
    except ManeuverError:
        return
    out = ctx.root / "gen_runs"
    err, o = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(o):
        rc = main(["run", "--maneuver", f, "--controller", "none", "--out", str(out)])
    text = err.getvalue()
    assert "Traceback" not in text
    TALLY["tried"] += 1
    if rc == 1:
        failed = [ln for ln in text.splitlines() if "run failed" in ln]
        assert len(failed) == 1, text
    else:
        assert rc == 0, (rc, text)
    TALLY["clean"] += 1
