"""Issue 18: the closed-loop problems recorded call by call, and exported as a qpbenchmark
test set (experiments/sim/problem_log.py, experiments/offline/qpbenchmark_export.py)."""

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from allocators import get
from experiments.cli import main
from experiments.harness import run_inputs, run_one
from experiments.sim.problem_log import PROBLEMS_NAME, read_problems
from experiments.sim.spec import RunSpec

TINY = """
name = "tiny_step"
surface = "wet"
speed_kph = 60.0
duration_s = 0.3
[steering]
kind = "step"
amplitude_deg = 60.0
t_start = 0.05
rise_s = 0.1
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded run written by the harness (as ``alloc-bench run --record-problems``)."""
    d = tmp_path_factory.mktemp("rec")
    man = d / "tiny_step.toml"
    man.write_text(TINY)
    out = d / "results"
    sp = RunSpec(str(man), "proposed", "active_set", record_problems=True)
    run_one(sp, str(out))
    return out


def test_recording_is_opt_in_and_changes_the_run_hash(tmp_path):
    man = tmp_path / "tiny_step.toml"
    man.write_text(TINY)
    plain = run_inputs(RunSpec(str(man), "proposed", "active_set"))
    rec = run_inputs(RunSpec(str(man), "proposed", "active_set", record_problems=True))
    assert "record_problems" not in plain  # existing runs keep their hash
    assert rec["record_problems"] is True


def test_problems_are_the_ones_the_loop_solved(recorded):
    from experiments.reporting.outputs import read_parquet

    run = next(recorded.rglob(PROBLEMS_NAME)).parent
    ts = read_parquet(run / "timeseries.parquet")
    steps, t, probs = read_problems(run / PROBLEMS_NAME)
    called = np.flatnonzero(ts["alloc_status"] != "")
    assert len(probs) == len(called) > 100
    np.testing.assert_array_equal(steps, called)
    np.testing.assert_array_equal(t, ts["t"][called])
    alloc = get("active_set")()
    s_des = np.column_stack([ts[f"s_des_{w}"] for w in ("fl", "fr", "rl", "rr")])
    errs = []
    for k, p in zip(steps, probs, strict=True):
        res = alloc.allocate(p)  # same allocator, same problem sequence: the same slips
        errs.append(np.max(np.abs(res.u - s_des[k])))
        assert np.abs(p.B).max() > 1e3  # physical units, as the controller built them
    assert max(errs) <= 1e-12
    import pyarrow.parquet as pq

    schema = pq.read_schema(run / PROBLEMS_NAME)  # every column says its unit and meaning
    assert all(f.metadata and {b"unit", b"description"} <= set(f.metadata) for f in schema)
    assert schema.metadata[b"run_hash"]


def test_a_run_without_recording_removes_a_stale_file(recorded, tmp_path):
    out = tmp_path / "results"
    shutil.copytree(recorded, out)
    sp_file = next(out.rglob(PROBLEMS_NAME))
    man = next(recorded.parent.glob("*.toml"))
    run_one(RunSpec(str(man), "proposed", "active_set"), str(out))
    assert not sp_file.exists()


def test_export_writes_problem_list_and_test_set(recorded, tmp_path, capsys):
    import pyarrow.parquet as pq

    dest = tmp_path / "qp"
    rc = main(["export-qpbenchmark", "--from", str(recorded), str(dest), "--sample", "7",
               "--seed", "3", "--json"])
    assert rc == 0
    info = json.loads(capsys.readouterr().out)
    assert info["problems"] == 7 and info["recorded"] > 100
    table = pq.read_table(dest / "alloc_closed_loop.parquet").to_pydict()
    assert list(table) == ["P", "q", "G", "h", "A", "b", "lb", "ub", "name"]
    assert len(set(table["name"])) == 7 and table["G"] == [None] * 7
    # P = B'WvB + Wu, q = -(B'Wv v + Wu ud) of the recorded problem of that step
    run = next(recorded.rglob(PROBLEMS_NAME))
    steps, _, probs = read_problems(run)
    step = int(table["name"][0].rsplit("_", 1)[1])
    p = probs[int(np.flatnonzero(steps == step)[0])]
    np.testing.assert_allclose(np.reshape(table["P"][0], (4, 4)), p.B.T @ p.Wv @ p.B + p.Wu,
                               rtol=1e-12)
    np.testing.assert_allclose(table["q"][0], -(p.B.T @ p.Wv @ p.v + p.Wu @ p.ud), rtol=1e-12)
    # the same seed draws the same sample; --scaled gives unit diagonals
    dest2 = tmp_path / "qp2"
    assert main(["export-qpbenchmark", "--from", str(recorded), str(dest2), "--sample", "7",
                 "--seed", "3", "--scaled"]) == 0
    t2 = pq.read_table(dest2 / "alloc_closed_loop.parquet").to_pydict()
    assert t2["name"] == table["name"]
    np.testing.assert_allclose(np.diag(np.reshape(t2["P"][0], (4, 4))), 1.0, rtol=1e-12)
    assert max(np.max(np.abs(x)) for x in t2["ub"] + t2["lb"]) <= 1.0 + 1e-12


def test_export_refuses_in_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["export-qpbenchmark", "--from", str(tmp_path / "empty"), str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--record-problems" in err and err.count("\n") == 1
    assert main(["export-qpbenchmark", "--from", str(tmp_path / "nope"), str(tmp_path / "o")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.skipif(importlib.util.find_spec("qpbenchmark") is None,
                    reason="qpbenchmark not installed (pip install 'alloc-bench[qpbenchmark]')")
def test_qpbenchmark_runs_the_export_end_to_end(recorded, tmp_path):
    dest = tmp_path / "qp"
    assert main(["export-qpbenchmark", "--from", str(recorded), str(dest), "--sample", "3",
                 "--scaled"]) == 0
    exe = Path(sys.executable).with_name("qpbenchmark")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "qpbenchmark.benchmark"]
    r = subprocess.run(cmd + [str(dest / "alloc_closed_loop.py"), "--results-path",
                              str(dest / "r.csv"), "run", "--author", "test"],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr[-2000:]
    import pandas

    df = pandas.read_csv(dest / "r.csv")
    assert set(df["problem"]) == set(pq_names(dest))
    assert len(df) >= 3 * 4  # every problem, every settings, at least one solver
    assert df["found"].any()
    assert (dest / "alloc_closed_loop.md").exists()


def pq_names(dest: Path) -> list[str]:
    import pyarrow.parquet as pq

    return pq.read_table(dest / "alloc_closed_loop.parquet").column("name").to_pylist()
