"""The harness through the CLI: run, campaign, skip-complete, bad input, plugins end to end."""

import json
from pathlib import Path

import pytest

from experiments.cli import main
from experiments.reporting import outputs

ROOT = Path(__file__).resolve().parents[1]

SHORT = """
name = "short_step"
surface = "wet"
speed_kph = 60.0
duration_s = 2.0
[steering]
kind = "step"
amplitude_deg = 40.0
t_start = 0.5
rise_s = 0.2
"""

RAISING_PLUGIN = """
from allocators import AllocationError, Allocator, register

@register("raises_always")
class RaisesAlways(Allocator):
    description = "test plugin that rejects every problem"
    def _solve(self, p):
        raise AllocationError("raises_always: rejected")
"""


@pytest.fixture
def short(tmp_path):
    f = tmp_path / "short_step.toml"
    f.write_text(SHORT)
    return f


def test_run_writes_outputs_and_skips_when_complete(tmp_path, short, capsys):
    out = tmp_path / "res"
    argv = ["run", "--maneuver", str(short), "--controller", "proposed", "--solver", "active_set",
            "--out", str(out)]
    assert main(argv) == 0
    d = out / "short_step" / "proposed-active_set"
    assert outputs.is_complete(d)
    ts = outputs.read_parquet(d / "timeseries.parquet")
    for col in ("t", "vx", "r", "beta", "r_des", "s_des_fl", "alloc_call_ns", "alloc_compute_ns",
                "alloc_status", "alloc_gap"):
        assert col in ts
    k = json.loads((d / "kpis.json").read_text())
    for key in ("vx_err_max_kph", "r_err_rms_degs", "beta_max_deg", "e_total_kj",
                "alloc_compute_ns_median", "alloc_gap_max", "alloc_fallbacks"):
        assert key in k
    assert (out / "summary.csv").exists() and (out / "report.md").exists()
    # the loop driver of the run, recorded (issue 14): an in-house allocator runs compiled
    assert k["row"]["driver"] == "compiled"
    mtime = (d / "kpis.json").stat().st_mtime_ns
    assert main(argv) == 0  # complete: skipped, not rewritten
    assert (d / "kpis.json").stat().st_mtime_ns == mtime
    assert "short_step" in capsys.readouterr().out


def test_campaign_parallel_json(tmp_path, short, capsys):
    out = tmp_path / "camp"
    rc = main(["--solver", "active_set,pinv_clip", "--maneuver", str(short), "--controller",
               "proposed", "--controller", "none", "--powertrain", "hybrid", "--jobs", "2", "--out",
               str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    labels = {(r["controller"], r["solver"]) for r in data["runs"]}
    assert labels == {("proposed", "active_set"), ("proposed", "pinv_clip"), ("none", "")}
    csv = (out / "summary.csv").read_text().splitlines()
    assert csv[0].startswith("maneuver,controller,powertrain,solver")
    assert len(csv) == 4


def test_failing_allocator_is_counted_flagged_and_exit_1(tmp_path, short, capsys):
    """A plugin that raises on every call: the loop falls back on every call, the run is
    stored with the count and the first reasons, one warning line names the allocator and the
    exception, the summary flags the run, and the exit code is 1 (was: exit 0, reason lost)."""
    import csv

    plug = tmp_path / "raising.py"
    plug.write_text(RAISING_PLUGIN)
    out = tmp_path / "fail"
    rc = main(["--solver", "raises_always,active_set", "--maneuver", str(short), "--controller",
               "proposed", "--powertrain", "hybrid", "--jobs", "1", "--out", str(out), "--plugin",
               str(plug)])
    assert rc == 1
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "'raises_always'" in warn[0]
    assert "AllocationError: raises_always: rejected" in warn[0]
    assert "flagged" in err
    k = json.loads((out / "short_step" / "proposed-raises_always" / "kpis.json").read_text())
    g = k["alloc_guard"]
    assert g["calls"] > 1000 and g["failed"] == g["calls"]
    assert k["alloc_fallbacks"] >= g["calls"] - 1 and k["alloc_suspect"] is True
    assert g["reasons"][0]["step"] == -1 and len(g["reasons"]) == 5
    rows = {r["solver"]: r for r in csv.DictReader((out / "summary.csv").open())}
    assert rows["raises_always"]["alloc_suspect"] == "true"
    assert rows["active_set"]["alloc_suspect"] == "false"
    assert rows["active_set"]["alloc_failed"] == "0"


def test_example_plugin_through_cli(tmp_path, short):
    out = tmp_path / "plug"
    rc = main(["run", "--maneuver", str(short), "--controller", "proposed", "--solver",
               "equal_split", "--plugin", str(ROOT / "examples" / "plugin_file.py"),
               "--out", str(out)])
    assert rc == 0
    assert outputs.is_complete(out / "short_step" / "proposed-equal_split")


@pytest.mark.parametrize("argv,needle", [
    (["run", "--maneuver", "no_such", "--controller", "none"], "lane_change_dry"),
    (["run", "--maneuver", "lane_change_dry", "--controller", "proposed", "--solver", "nope"],
     "active_set"),
    (["run", "--maneuver", "lane_change_dry", "--controller", "magic"], "choose from"),
    (["--solver", "nope"], "active_set"),
    (["--maneuver", "lane_change_dry", "--controller", "none", "--powertrain", "steam"],
     "choose from"),
    (["--jobs", "x"], "invalid int"),
])
def test_bad_usage_exit_2_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.strip().count("\n") == 0


def test_bad_maneuver_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SHORT.replace('surface = "wet"', 'surface = "lava"'))
    assert main(["run", "--maneuver", str(bad), "--controller", "none",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "surface" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").rglob("kpis.json"))


def test_mil_command(tmp_path, short, capsys):
    out = tmp_path / "mil"
    assert main(["mil", "--maneuver", str(short), "--solver", "active_set", "--out", str(out),
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["vx_max_diff_kph"] < 1.0 and rows[0]["r_max_diff_degps"] < 2.0
    assert (out / "mil_short_step.png").exists()


def test_validate_command(capsys):
    rc = main(["validate"])
    out = capsys.readouterr().out
    assert "tire_partials_vs_fd" in out and "ehb_80bar" in out
    assert rc == 0, out


def test_static_command(capsys):
    assert main(["static", "--solver", "active_set,exact", "--count", "30", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["allocator"] for r in rows} == {"active_set", "exact"}
    for r in rows:  # both exact methods: every call optimal, inside the bounds, at the optimum
        assert r["calls"] == 30 and r["statuses"] == {"optimal": 30}
        assert r["viol_max"] <= 1e-9 and r["gap_max"] <= 1e-9


def test_interrupt_keeps_completed_runs_and_names_the_rest(tmp_path, short, capsys, monkeypatch):
    """Ctrl-C after the first run: that run stays complete on disk, the CLI exits 130 and
    names the runs not done."""
    from experiments.campaign import worker

    real = worker.run_case
    calls = {"n": 0}

    def flaky(case, store=None):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(case, store)

    monkeypatch.setattr(worker, "run_case", flaky)
    out = tmp_path / "intr"
    rc = main(["--solver", "active_set,pinv_clip", "--maneuver", str(short), "--controller",
               "proposed", "--jobs", "1", "--out", str(out)])
    assert rc == 130
    err = capsys.readouterr().err
    assert "not done" in err and "pinv_clip" in err
    assert outputs.is_complete(out / "short_step" / "proposed-active_set")
    assert not (out / "short_step" / "proposed-pinv_clip" / "kpis.json").exists()
    # and a re-run finishes the rest without redoing the first
    monkeypatch.setattr(worker, "run_case", real)
    assert main(["--solver", "active_set,pinv_clip", "--maneuver", str(short), "--controller",
                 "proposed", "--jobs", "1", "--out", str(out)]) == 0
    assert outputs.is_complete(out / "short_step" / "proposed-pinv_clip")


def test_realtime_paces_to_the_wall_clock(tmp_path):
    import time

    from experiments.mil.sil_vs_mil import run_pair

    f = tmp_path / "tiny.toml"
    f.write_text(SHORT.replace("duration_s = 2.0", "duration_s = 0.4").replace("short_step", "tiny"))
    t0 = time.perf_counter()
    row = run_pair(str(f), "proposed", "active_set", realtime=True)
    wall = time.perf_counter() - t0
    assert wall >= 0.4  # the MIL run alone takes at least its simulated time
    assert row["mil_ctrl_us_median"] > 0


def test_realtime_counts_late_steps_and_overruns(tmp_path):
    """A controller slower than its 1 ms slot: every paced step is late and an overrun (the
    old test only asserted counts >= 0)."""
    import time

    import numpy as np

    from allocators import AllocationResult, Allocator, Status, available, register
    from experiments.mil.sil_vs_mil import run_pair

    if "sleepy_test" not in available():
        @register("sleepy_test")
        class Sleepy(Allocator):
            description = "test: 2 ms per call"

            def _solve(self, p):
                time.sleep(2e-3)
                return AllocationResult(u=np.zeros(p.n), status=Status.OPTIMAL)

    f = tmp_path / "tiny.toml"
    f.write_text(SHORT.replace("duration_s = 2.0", "duration_s = 0.05").replace("short_step", "tiny"))
    row = run_pair(str(f), "proposed", "sleepy_test", realtime=True)
    assert row["mil_late_steps"] == 50 and row["mil_overruns"] == 50
    fast = run_pair(str(f), "none", "active_set", realtime=True)
    assert fast["mil_overruns"] < 50


def test_figures_command_from_stored_results(tmp_path, short, capsys, monkeypatch):
    from experiments.reporting import figures

    res = tmp_path / "res"
    assert main(["--solver", "active_set", "--maneuver", str(short), "--controller", "proposed",
                 "--controller", "none", "--jobs", "1", "--out", str(res)]) == 0
    monkeypatch.setattr(figures, "missing_runs", lambda d: [])  # nothing to run first
    out = tmp_path / "figs"
    assert main(["figures", "--from", str(res), "--out", str(out)]) == 0
    assert "figure files in" in capsys.readouterr().out
    assert any(out.glob("*.png"))


# --- never stale ---------------------------------------------------------------------------

def _kpis(d):
    return json.loads((d / "kpis.json").read_text())


def test_changed_maneuver_file_reruns_and_says_so(tmp_path, short, capsys):
    out = tmp_path / "res"
    argv = ["run", "--maneuver", str(short), "--controller", "none", "--out", str(out)]
    assert main(argv) == 0
    d = out / "short_step" / "none"
    first = _kpis(d)
    short.write_text(SHORT.replace("speed_kph = 60.0", "speed_kph = 90.0"))
    capsys.readouterr()
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "re-running" in err and "maneuver_file" in err
    second = _kpis(d)
    assert second["run_hash"] != first["run_hash"]
    assert second["vx_err_max_kph"] != first["vx_err_max_kph"] or \
        second["e_total_kj"] != first["e_total_kj"]
    assert main(argv) == 0  # now the same inputs: skipped, and said so
    assert "skipped 1 run(s)" in capsys.readouterr().err


def test_mu_source_change_reruns(tmp_path, short, capsys):
    out = tmp_path / "res"
    base = ["run", "--maneuver", str(short), "--controller", "proposed", "--solver",
            "active_set", "--out", str(out)]
    assert main(base) == 0
    d = out / "short_step" / "proposed-active_set"
    assert _kpis(d)["row"]["mu_source"] == "true"
    capsys.readouterr()
    assert main(base + ["--mu-source", "estimated"]) == 0
    assert "inputs changed: mu_source" in capsys.readouterr().err
    assert _kpis(d)["row"]["mu_source"] == "estimated"


def test_two_maneuvers_with_one_name_refused(tmp_path, short, capsys):
    other = tmp_path / "other.toml"
    other.write_text(SHORT.replace("speed_kph = 60.0", "speed_kph = 80.0"))
    out = tmp_path / "res"
    rc = main(["--maneuver", str(short), "--maneuver", str(other), "--controller", "none",
               "--jobs", "1", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "both have name 'short_step'" in err and err.count("\n") == 1
    assert not out.exists()


def test_skipped_runs_keep_every_summary_column(tmp_path, short):
    out = tmp_path / "res"
    argv = ["--solver", "active_set", "--maneuver", str(short), "--controller", "proposed",
            "--controller", "none", "--powertrain", "hybrid", "--jobs", "1", "--out", str(out)]
    assert main(argv) == 0
    first = (out / "summary.csv").read_text()
    assert main(argv) == 0  # everything skipped
    again = (out / "summary.csv").read_text()
    assert again.splitlines()[0] == first.splitlines()[0]
    import csv

    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == 2 and all(r["mu_source"] == "true" for r in rows)
    assert all(len(r["run_hash"]) == 16 for r in rows)


def test_provenance_everywhere_and_column_metadata(tmp_path, short):
    import pyarrow.parquet as pq

    out = tmp_path / "res"
    assert main(["run", "--maneuver", str(short), "--controller", "proposed", "--solver",
                 "active_set", "--out", str(out)]) == 0
    d = out / "short_step" / "proposed-active_set"
    k = _kpis(d)
    prov = k["provenance"]
    for key in ("version", "commit", "python", "libraries", "cpu", "cores", "date", "run_hash"):
        assert key in prov, key
    assert prov["run_hash"] == k["run_hash"] and prov["libraries"]["numba"]
    assert prov["libraries"]["numpy"] and prov["libraries"]["osqp"]
    schema = pq.read_schema(d / "timeseries.parquet")
    md = {kk.decode(): v.decode() for kk, v in schema.metadata.items()}
    assert md["run_hash"] == k["run_hash"] and json.loads(md["provenance"])["cpu"] == prov["cpu"]
    for f in schema:
        fm = f.metadata or {}
        assert fm.get(b"unit") and fm.get(b"description"), f.name
    assert schema.field("r").metadata[b"unit"] == b"rad/s"
    head = (out / "report.md").read_text().splitlines()[2]
    assert head.startswith("Provenance: alloc-bench") and "numba" in head and "cores" in head


def test_workers_stop_when_the_parent_is_killed(tmp_path, short):
    """SIGKILL to the default campaign's parent: its pool workers die with it (they kept
    running and writing for over a minute)."""
    import contextlib
    import signal
    import subprocess
    import sys
    import time

    psutil = pytest.importorskip("psutil")
    workers = []
    slow = tmp_path / "slow.toml"
    slow.write_text(SHORT.replace("duration_s = 2.0", "duration_s = 60.0").replace(
        "short_step", "slow_step"))
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "experiments.cli", "--maneuver", str(slow),
                             "--controller", "none", "--controller", "fuzzy1", "--powertrain",
                             "hybrid", "--jobs", "2", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        parent = psutil.Process(proc.pid)
        t0 = time.monotonic()
        workers = []
        while time.monotonic() - t0 < 60 and len(workers) < 2:
            workers = parent.children(recursive=True)
            time.sleep(0.2)
        assert len(workers) >= 2, "the pool never started"
        time.sleep(1.0)  # the workers are simulating
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        gone, alive = psutil.wait_procs(workers, timeout=10)
        assert not alive, f"workers still running after the parent died: {alive}"
    finally:
        if proc.poll() is None:
            proc.kill()
        for w in workers:
            with contextlib.suppress(psutil.NoSuchProcess):
                w.kill()


def test_figures_says_what_it_runs_into_the_results_folder(tmp_path, capsys, monkeypatch):
    from experiments.reporting import figures

    res = tmp_path / "res"
    res.mkdir()
    monkeypatch.setattr(figures, "missing_runs", lambda d: [("lane_change_dry", "none", "", "")])
    monkeypatch.setattr(figures, "make_figures", lambda src, dest: [])
    assert main(["figures", "--from", str(res), "--out", str(tmp_path / "figs")]) == 0
    err = capsys.readouterr().err
    assert f"{res} lacks 1 run(s) the figures need; running them into {res}" in err
    assert "lane_change_dry/none@hybrid" in err
    assert outputs.is_complete(res / "lane_change_dry" / "none")


def test_jobs_capped_at_the_number_of_runs(tmp_path, short, monkeypatch):
    """--jobs 8 for 2 runs forks 2 workers, not 8 (1000 were forked for 12 runs)."""
    import concurrent.futures as cf

    seen = {}
    real = cf.ProcessPoolExecutor

    class Spy(real):
        def __init__(self, max_workers=None, **kw):
            seen["workers"] = max_workers
            super().__init__(max_workers=max_workers, **kw)

    monkeypatch.setattr(cf, "ProcessPoolExecutor", Spy)
    assert main(["--solver", "active_set", "--maneuver", str(short), "--controller", "proposed",
                 "--controller", "none", "--powertrain", "hybrid", "--jobs", "8", "--out",
                 str(tmp_path / "o")]) == 0
    assert seen["workers"] == 2


# --- one engine (issue 14) ------------------------------------------------------------------

def test_longest_runs_start_first(tmp_path, short):
    """The comparison's executor order: the costliest cases first (an external solver before
    an in-house one before a stock VSC), ties in plan order."""
    from experiments.campaign.plan import comparison_plan, longest_first
    from experiments.sim.spec import RunSpec

    specs = [RunSpec(str(short), "none"), RunSpec(str(short), "proposed", "active_set"),
             RunSpec(str(short), "fuzzy1", None, "conventional"),
             RunSpec(str(short), "proposed", "osqp")]
    order = [c["run_id"] for c in longest_first(comparison_plan(specs, tmp_path))]
    assert order == ["short_step/proposed-osqp", "short_step/proposed-active_set",
                     "short_step/none", "short_step/fuzzy1@conventional"]


def test_comparison_driver_choice_is_in_the_run_hash(tmp_path, short, monkeypatch):
    """Asking the comparison for the compiled driver changes the run hash of the runs it
    moves (their timing columns differ), and only theirs: Python-driver runs keep theirs."""
    from experiments.campaign import worker
    from experiments.campaign.plan import comparison_plan
    from experiments.sim.spec import RunSpec

    monkeypatch.setattr(worker, "compiled_supported", lambda sp: sp.solver != "osqp")
    specs = [RunSpec(str(short), "proposed", "active_set"), RunSpec(str(short), "proposed", "osqp")]
    slow = comparison_plan(specs, tmp_path, fast=False)
    fast = comparison_plan(specs, tmp_path, fast=True)
    assert "driver" not in slow[0]["run_inputs"] and fast[0]["run_inputs"]["driver"] == "compiled"
    assert fast[0]["run_hash"] != slow[0]["run_hash"]
    assert fast[1]["run_hash"] == slow[1]["run_hash"]  # osqp: the Python driver either way
