"""Robustness campaigns (experiments/campaign/): file format, sampling, executors, faults."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments import campaign as cp
from experiments.cli import main

MANEUVER = """
name = "tiny_step"
surface = "dry"
speed_kph = 70.0
duration_s = 1.0
[steering]
kind = "table"
t = [0.0, 0.2, 0.4, 1.0]
deg = [0.0, 0.0, 60.0, 60.0]
"""

CAMPAIGN = """
name = "tiny"
seed = 11
runs = {runs}
maneuvers = ["tiny_step.toml"]
controllers = ["proposed"]
solvers = ["active_set", "fixed_point_seed"]
[vehicle]
mass_scale = {{ dist = "normal", mean = 1.0, std = 0.05, clip = [0.9, 1.1] }}
izz_scale = {{ dist = "uniform", lo = 0.9, hi = 1.1 }}
[friction]
mu_scale = {{ dist = "normal", mean = 1.0, std = 0.05, clip = [0.8, 1.2] }}
split_mu_low = 0.4
tire_bx_scale = {{ dist = "uniform", lo = 0.9, hi = 1.1 }}
split_side = {{ dist = "choice", values = ["none", "left"] }}
[driver]
speed_offset_kph = {{ dist = "uniform", lo = -5.0, hi = 5.0 }}
[noise]
r_std_degs = 0.2
r_bias_degs = {{ dist = "normal", mean = 0.0, std = 0.3 }}
omega_std_rpm = 0.5
"""


def _write(tmp_path: Path, runs: int = 3, extra: str = "", name: str = "c.toml") -> Path:
    (tmp_path / "tiny_step.toml").write_text(MANEUVER)
    p = tmp_path / name
    p.write_text(CAMPAIGN.format(runs=runs) + extra)
    return p


# ---------------------------------------------------------------------------------------
# format and sampling


def test_same_file_and_seed_same_samples_and_prefix(tmp_path):
    p = _write(tmp_path)
    a = cp.sample_parameters(cp.load_campaign(p))
    b = cp.sample_parameters(cp.load_campaign(p))
    big = cp.sample_parameters(cp.load_campaign(p, runs=10))
    assert a.keys() == b.keys() == big.keys()
    for k in a:
        assert list(a[k]) == list(b[k])
        assert list(big[k][:3]) == list(a[k])  # more runs extend, never reshuffle
    c2 = cp.parse_campaign({**_toml(p), "seed": 12}, tmp_path)  # another seed
    assert not np.allclose(cp.sample_parameters(c2)["vehicle.mass_scale"],
                           a["vehicle.mass_scale"])
    assert np.all((a["vehicle.mass_scale"] >= 0.9) & (a["vehicle.mass_scale"] <= 1.1))


def _toml(p: Path) -> dict:
    import tomllib

    return tomllib.loads(p.read_text())


def test_paired_design_and_units(tmp_path):
    c = cp.load_campaign(_write(tmp_path, runs=2))
    cases = list(cp.plan(c))
    assert len(cases) == c.n_runs == 4
    by_sample: dict[int, list[dict]] = {}
    for case in cases:
        by_sample.setdefault(case["sample"], []).append(case)
    for group in by_sample.values():
        assert {g["solver"] for g in group} == {"active_set", "fixed_point_seed"}
        assert group[0]["variation"] == group[1]["variation"]  # same noise seed and parameters
    assert cases[0]["variation"]["seed"] != by_sample[1][0]["variation"]["seed"]
    noise = dict((s, (sd, b)) for s, sd, b in cases[0]["variation"]["noise"])
    assert noise["r"][0] == pytest.approx(0.2 * math.pi / 180)  # deg/s -> rad/s
    assert noise["omega_rl"][0] == pytest.approx(0.5 * 2 * math.pi / 60)  # rpm -> rad/s
    assert cases[0]["params"]["p_r_bias_degs"] == pytest.approx(
        math.degrees(noise["r"][1]))
    v = cases[0]["variation"]
    assert len(v["tire_bx_scale"]) == 4 and "tire_by_scale" not in v
    assert v["tire_bx_scale"][2] == cases[0]["params"]["p_tire_bx_scale_rl"]
    assert v["speed_kph"] == pytest.approx(70.0 + cases[0]["params"]["p_speed_offset_kph"])
    for case in cases:  # split-mu: the low side gets 0.4 before the per-wheel scatter
        mu, pr = case["variation"]["mu"], case["params"]
        if pr["p_split_side"] == "left":
            assert mu[0] == pytest.approx(0.4 * pr["p_mu_scale_fl"])
        else:
            assert mu[0] == pytest.approx(1.0 * pr["p_mu_scale_fl"])


@pytest.mark.parametrize("extra, field", [
    ("\n[vehicle2]\nx = 1\n", "vehicle2"),
    ("\n[criteria]\nspin = 3\n", "criteria.spin"),
])
def test_unknown_fields_refused(tmp_path, extra, field):
    with pytest.raises(cp.CampaignError) as ei:
        cp.load_campaign(_write(tmp_path, extra=extra))
    msg = str(ei.value)
    assert field in msg and "\n" not in msg


@pytest.mark.parametrize("old, new, field", [
    ('std = 0.05, clip = [0.9, 1.1]', 'std = -1.0, clip = [0.9, 1.1]', "vehicle.mass_scale.std"),
    ('lo = 0.9, hi = 1.1', 'lo = 1.2, hi = 1.1', "vehicle.izz_scale"),
    ('dist = "uniform", lo = -5.0', 'dist = "gamma", lo = -5.0', "driver.speed_offset_kph.dist"),
    ('r_std_degs = 0.2', 'r_std_rads = 0.2', "noise.r_std_rads"),
    ('omega_std_rpm', 'wheel_std_rpm', "noise.wheel_std_rpm"),
    ('seed = 11', 'seed = "eleven"', "seed"),
    ('seed = 11', '', "seed"),
    ('"active_set",', '"no_such_solver",', "solvers"),
    ('["tiny_step.toml"]', '["missing.toml"]', "maneuvers[0]"),
    ('values = ["none", "left"]', 'values = ["none", "up"]', "friction.split_side"),
    ('runs = 3', 'runs = 0', "runs"),
    ('mean = 1.0, std = 0.05, clip = [0.9, 1.1]', 'mean = 1.0, std = 0.05', "vehicle.mass_scale"),
    ('solvers = ["active_set", "fixed_point_seed"]', 'solvers = 3', "solvers"),
    ('maneuvers = ["tiny_step.toml"]', 'maneuvers = []', "maneuvers"),
])
def test_malformed_file_one_line_naming_field(tmp_path, old, new, field):
    p = _write(tmp_path)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(cp.CampaignError) as ei:
        cp.load_campaign(p)
    msg = str(ei.value)
    assert field in msg, msg
    assert "\n" not in msg


def test_cli_malformed_exit_2_one_line(tmp_path, capsys):
    p = _write(tmp_path)
    p.write_text(p.read_text() + "\n[noise]\n")  # a TOML error: table defined twice
    assert main(["campaign", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not valid TOML" in err


# ---------------------------------------------------------------------------------------
# statistics on synthetic rows


def _ids(rows: dict[str, list], solver: str, i: int) -> None:
    """The id columns of an ok run of config proposed-<solver> on sample i of maneuver m."""
    for k, v in (("run_id", f"m/proposed-{solver}/{i:06d}"), ("maneuver", "m"),
                 ("controller", "proposed"), ("solver", solver), ("status", "ok"),
                 ("error", ""), ("sample", i)):
        rows[k].append(v)


def _synthetic(n: int = 40) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    rows = {k: [] for k in ("run_id", "maneuver", "controller", "solver", "status", "error",
                            "sample", "beta_max_deg", "beta_dev_max_deg", "alloc_fallbacks",
                            "alloc_calls", "alloc_call_ns_median", "alloc_call_ns_p99", "alloc_call_ns_max",
                            "p_mass_scale", "rollover_margin")}
    for solver, shift in (("a", 0.0), ("b", 1.0)):
        for i in range(n):
            x = rng.normal()
            _ids(rows, solver, i)
            rows["beta_max_deg"].append(3.0 + i * 0.01 + shift + (30.0 if i == 0 else 0.0))
            rows["beta_dev_max_deg"].append(np.nan if i % 4 else 0.2 + (i == 4) * 1.0)
            rows["alloc_fallbacks"].append(1.0 if (solver == "b" and i < 10) else 0.0)
            rows["alloc_calls"].append(100.0)
            rows["alloc_call_ns_median"].append(1000.0 + x)
            rows["alloc_call_ns_p99"].append(2000.0)
            rows["alloc_call_ns_max"].append(5000.0)
            rows["p_mass_scale"].append(1.0 + 0.001 * i)
            rows["rollover_margin"].append(0.5 - shift * 0.1)
    return {k: np.array(v) for k, v in rows.items()}


def test_stats_definitions():
    cols = _synthetic()
    stats = cp.compute_stats(cols, {"beta_dev_margin_deg": 0.5, "spin_beta_deg": 20.0})
    summ = {r["config"]: r for r in stats if r["kpi"] == "_summary"}
    # loss of control: sample 0 spins (beta 33 deg > 20), sample 4 is 1.2 deg over Eq 7
    assert summ["proposed-a"]["loc_rate"] == pytest.approx(2 / 40)
    assert summ["proposed-b"]["fallback_run_rate"] == pytest.approx(10 / 40)
    assert summ["proposed-b"]["fallback_call_share"] == pytest.approx(10 / 4000)
    worst = {(r["config"], r["kpi"]): r["worst"] for r in stats if r["kpi"] != "_summary"}
    assert worst[("proposed-a", "beta_max_deg")] == pytest.approx(33.0)
    assert worst[("proposed-b", "rollover_margin")] == pytest.approx(0.4)  # lower is worse


def test_paired_differences_and_bootstrap_ci():
    cols = _synthetic()
    pr = cp.paired_comparisons(cols, seed=3, kpis=["beta_max_deg", "rollover_margin"])
    again = cp.paired_comparisons(cols, seed=3, kpis=["beta_max_deg", "rollover_margin"])
    assert pr == again  # fixed bootstrap seed
    d = {r["kpi"]: r for r in pr}
    assert d["beta_max_deg"]["n"] == 40
    assert d["beta_max_deg"]["median"] == pytest.approx(1.0)  # b - a on the same samples
    assert d["beta_max_deg"]["ci_lo"] == pytest.approx(1.0)
    assert d["beta_max_deg"]["b_worse"] == 1.0
    assert d["rollover_margin"]["b_worse"] == 1.0  # a smaller margin is worse
    assert cp.spearman(np.arange(10.0), np.arange(10.0) ** 3) == pytest.approx(1.0)
    assert math.isnan(cp.spearman(np.ones(10), np.arange(10.0)))


# ---------------------------------------------------------------------------------------
# executors and faults (tiny campaigns of 1 s maneuvers)


def test_local_campaign_raise_recorded_resume_and_report(tmp_path, capsys):
    c = cp.load_campaign(_write(tmp_path, runs=3))
    out = tmp_path / "out"
    bad = cp.run_id("tiny_step", "proposed", "fixed_point_seed", 1)
    res = cp.run_campaign(c, out, jobs=2, quiet=True, faults={bad: {"kind": "raise"}})
    assert res.complete and res.ok == 5 and res.failed == 1
    cols = cp.read_results(out)
    st = dict(zip(cols["run_id"], cols["status"], strict=True))
    assert st[bad] == "failed" and sum(s == "ok" for s in st.values()) == 5
    err = dict(zip(cols["run_id"], cols["error"], strict=True))[bad]
    assert "injected fault" in err and "\n" not in err
    ok = cols["status"] == "ok"
    assert np.all(np.isfinite(cols["beta_max_deg"][ok].astype(float)))
    assert len(list((out / "kpis").glob("part-*.parquet"))) == 1  # compacted
    # resume: nothing left to do
    again = cp.run_campaign(c, out, jobs=2, quiet=True)
    assert again.skipped == 6 and again.ok == again.failed == 0 and again.complete
    # retry the failed one, then the report
    fixed = cp.run_campaign(c, out, jobs=1, quiet=True, retry_failed=True)
    assert fixed.ok == 1 and fixed.skipped == 5
    assert set(cp.read_results(out)["status"]) == {"ok"}
    rep = cp.write_report(out, c, n_boot=200)
    text = rep.read_text()
    assert "loss of control" in text and "paired differences" in text
    for f in ("kpi_distributions", "failure_vs_friction_speed", "sensitivity"):
        assert (out / "figs" / f"tiny_step_{f}.png").stat().st_size > 1000
    assert (out / "stats.csv").exists()
    first = (out / "paired.csv").read_text().splitlines()[1]  # A, B in the file's order
    assert first.startswith("tiny_step,proposed-active_set,proposed-fixed_point_seed,")
    # a different campaign into the same directory is refused
    other = cp.parse_campaign({**_toml(tmp_path / "c.toml"), "seed": 99}, tmp_path)
    with pytest.raises(cp.CampaignError, match="different campaign"):
        cp.run_campaign(other, out, jobs=1, quiet=True)


def test_local_worker_killed_loses_no_completed_run(tmp_path):
    c = cp.load_campaign(_write(tmp_path, runs=4))
    out = tmp_path / "out"
    victim = cp.run_id("tiny_step", "proposed", "active_set", 2)
    res = cp.run_campaign(c, out, jobs=2, quiet=True, faults={victim: {"kind": "exit"}})
    assert not res.complete and res.lost >= 1 and "resume" in res.message
    first = cp.read_results(out)
    done_before = dict(zip(first["run_id"], first["worker_pid"], strict=True)) if first else {}
    assert victim not in done_before
    assert all(s == "ok" for s in (first["status"] if first else []))
    res2 = cp.run_campaign(c, out, jobs=2, quiet=True)
    assert res2.complete and res2.skipped == len(done_before)
    after = cp.read_results(out)
    assert sorted(after["run_id"]) == sorted(cp._all_ids(c))
    pid_after = dict(zip(after["run_id"], after["worker_pid"], strict=True))
    for rid, pid in done_before.items():  # completed runs were kept, not redone
        assert pid_after[rid] == pid


def test_cli_local_with_timeseries(tmp_path, capsys):
    p = _write(tmp_path, runs=1)
    text = p.read_text().replace('name = "tiny"', 'name = "tiny"\ntimeseries = true')
    p.write_text(text)
    out = tmp_path / "o"
    rc = main(["campaign", str(p), "--out", str(out), "--jobs", "1", "--json", "--no-report"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ok"] == 2 and summary["complete"]
    ts = sorted((out / "runs").rglob("*.parquet"))
    assert len(ts) == 2 and ts[0].name == "000000.parquet"


def test_dask_local_cluster_worker_killed_campaign_completes(tmp_path):
    pytest.importorskip("distributed")
    c = cp.load_campaign(_write(tmp_path, runs=3))
    out = tmp_path / "out"
    victim = cp.run_id("tiny_step", "proposed", "fixed_point_seed", 0)
    marker = tmp_path / "killed.marker"
    res = cp.run_campaign(c, out, executor="dask", jobs=2, quiet=True,
                          faults={victim: {"kind": "exit_once", "marker": str(marker)}})
    assert marker.exists()  # a worker process did die mid-campaign
    assert res.complete and res.ok == 6 and res.failed == 0  # the scheduler re-ran its runs
    cols = cp.read_results(out)
    assert set(cols["status"]) == {"ok"} and len(cols["run_id"]) == 6
    assert len(set(cols["worker_pid"])) >= 2


def test_cli_dask_executor_with_runs_override(tmp_path, capsys):
    pytest.importorskip("distributed")
    p = _write(tmp_path, runs=5)
    out = tmp_path / "o"
    rc = main(["campaign", str(p), "--executor", "dask", "--jobs", "1", "--runs", "1",
               "--out", str(out), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ok"] == 2 and summary["complete"] and Path(summary["report"]).exists()
    assert main(["campaign", str(p), "--executor", "local", "--scheduler", "tcp://x:1",
                 "--out", str(out)]) == 2
    assert "--scheduler" in capsys.readouterr().err


def test_example_campaign_files_parse():
    files = sorted((Path(cp.__file__).parent / "examples").glob("*.toml"))
    assert files
    for f in files:
        c = cp.load_campaign(f, runs=2)
        assert c.n_runs == 2 * len(c.maneuvers) * len(c.configs)
        assert len(list(cp.plan(c))) == c.n_runs


# ---------------------------------------------------------------------------------------
# the store: never lost, never mixed


def _done_campaign(tmp_path, runs=2):
    c = cp.load_campaign(_write(tmp_path, runs=runs))
    out = tmp_path / "out"
    res = cp.run_campaign(c, out, jobs=1, quiet=True)
    assert res.complete
    return c, out


def _snapshot(d: Path) -> dict:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_truncated_part_is_reported_kept_and_its_runs_rerun(tmp_path, capsys, caplog):
    """A truncated compacted part: was 0 rows, an empty report and no warning, and the part
    deleted at compaction. Now: named, kept byte for byte, its runs re-run and said so."""
    c, out = _done_campaign(tmp_path)
    part = next((out / "kpis").glob("part-*.parquet"))
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 2])
    torn = part.read_bytes()
    res = cp.run_campaign(c, out, jobs=1)
    err = capsys.readouterr().err + caplog.text  # a logged warning (issue 15: no print)
    assert part.name in err and "re-run" in err and "4 runs to do" in err
    assert res.complete and res.ok == 4 and part.name in res.damaged
    assert part.read_bytes() == torn  # nothing that holds data is deleted
    assert len(cp.read_results(out)["run_id"]) == 4
    rep = cp.write_report(out, c, n_boot=50, figures=False).read_text()
    assert "damaged KPI part" in rep and part.name in rep


def test_foreign_parquet_and_integer_run_id_refused_by_name(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    c, out = _done_campaign(tmp_path, runs=1)
    for name, table in (("part-90000000.parquet", pa.table({"x": [1.0, 2.0]})),
                        ("part-90000001.parquet", pa.table({"run_id": [1, 2], "status": ["ok"] * 2}))):
        f = out / "kpis" / name
        pq.write_table(table, f)
        before = _snapshot(out)
        with pytest.raises(cp.CampaignError, match=rf"kpis/{name}: not a KPI part"):
            cp.run_campaign(c, out, jobs=1, quiet=True)
        assert _snapshot(out) == before  # refused before anything was written
        f.unlink()
    res = cp.run_campaign(c, out, jobs=1, quiet=True)
    assert res.complete and res.skipped == 2


def test_corrupt_campaign_json_is_an_error_not_a_bypass(tmp_path):
    c, out = _done_campaign(tmp_path, runs=1)
    other = cp.parse_campaign({**_toml(tmp_path / "c.toml"), "seed": 99}, tmp_path)
    (out / "campaign.json").write_text("{ not json")
    before = _snapshot(out)
    for camp in (c, other):
        with pytest.raises(cp.CampaignError, match="campaign.json is unreadable"):
            cp.run_campaign(camp, out, jobs=1, quiet=True)
    (out / "campaign.json").write_text("{}")
    with pytest.raises(cp.CampaignError, match="no fingerprint"):
        cp.run_campaign(other, out, jobs=1, quiet=True)
    (out / "campaign.json").write_text("{ not json")
    assert _snapshot(out) == before


def test_fault_hook_is_a_parameter_only():
    import inspect

    src = inspect.getsource(cp)
    assert "ALLOC_BENCH_CAMPAIGN_FAULTS" not in src and "os.environ" not in src


def test_noise_sanity(tmp_path):
    """Noise standard deviations and biases larger than the signal itself are refused."""
    p = _write(tmp_path)
    cp.load_campaign(p)
    t = p.read_text()
    for old, new, msg in (("r_std_degs = 0.2", "r_std_degs = 1e9", "above the largest allowed 50"),
                          ("omega_std_rpm = 0.5", "omega_std_rpm = 1e6", "above the largest"),
                          ("mean = 0.0, std = 0.3", "mean = 1e7, std = 0.3", "sane range")):
        p.write_text(t.replace(old, new))
        with pytest.raises(cp.CampaignError, match=msg):
            cp.load_campaign(p)


def test_parts_carry_provenance_and_jobs_capped_at_runs(tmp_path, monkeypatch):
    import concurrent.futures as cf

    import pyarrow.parquet as pq

    seen = {}
    real = cf.ProcessPoolExecutor

    class Spy(real):
        def __init__(self, max_workers=None, **kw):
            seen["workers"] = max_workers
            super().__init__(max_workers=max_workers, **kw)

    monkeypatch.setattr(cf, "ProcessPoolExecutor", Spy)
    c = cp.load_campaign(_write(tmp_path, runs=1))
    res = cp.run_campaign(c, tmp_path / "out", jobs=8, quiet=True)
    assert res.complete and seen["workers"] == 2  # 2 runs: never 8 workers
    part = next((tmp_path / "out" / "kpis").glob("part-*.parquet"))
    md = pq.read_schema(part).metadata
    prov = json.loads(md[b"provenance"])
    assert md[b"fingerprint"].decode() == c.fingerprint() == prov["run_hash"]
    assert prov["libraries"]["numpy"] and prov["cores"] >= 1


EXITING_PLUGIN = """
import sys
from allocators import Allocator, register

@register("exits_always")
class ExitsAlways(Allocator):
    description = "test plugin: sys.exit(3) in every solve"
    def _solve(self, p):
        sys.exit(3)
"""


def test_plugin_sys_exit_is_its_failure_not_the_campaigns(tmp_path):
    """sys.exit inside _solve used to end the whole campaign silently (exit 3)."""
    from allocators import load_plugin

    plug = tmp_path / "exiting.py"
    plug.write_text(EXITING_PLUGIN)
    load_plugin(str(plug))
    p = _write(tmp_path, runs=1)
    p.write_text(p.read_text().replace('"fixed_point_seed"', '"exits_always"'))
    c = cp.load_campaign(p)
    out = tmp_path / "out"
    res = cp.run_campaign(c, out, jobs=1, quiet=True, plugins=(str(plug),))
    assert res.complete and res.ok == 2 and res.failed == 0
    cols = cp.read_results(out)
    k = list(cols["solver"]).index("exits_always")
    assert cols["alloc_suspect"][k] and cols["alloc_failed"][k] > 900
    assert "SystemExit(3) raised by the allocator" in cols["alloc_first_failure"][k]
    j = 1 - k
    assert not cols["alloc_suspect"][j] and cols["alloc_failed"][j] == 0
    rep = cp.write_report(out, c, n_boot=50, figures=False).read_text()
    assert "1 run(s) whose allocator failed" in rep


# ---------------------------------------------------------------------------------------
# one engine: the driver of a run, timing never pooled across drivers (issue 14)


def test_choose_driver_is_the_one_decision(monkeypatch):
    """fast + supported -> compiled; not fast, or not supported -> python; the decision is
    the loop's own test, behind worker.compiled_supported (patched here)."""
    from experiments.campaign import worker
    from experiments.sim.spec import RunSpec

    sp = RunSpec("lane_change_dry", "proposed", "active_set")
    assert worker.choose_driver(sp, fast=False) == "python"
    assert worker.choose_driver(RunSpec("lane_change_dry", "proposed", "clarabel"),
                                fast=True) == "python"  # an external solver: Python only
    monkeypatch.setattr(worker, "compiled_supported", lambda spec: True)
    assert worker.choose_driver(sp, fast=True) == "compiled"
    monkeypatch.setattr(worker, "compiled_supported", lambda spec: False)
    assert worker.choose_driver(sp, fast=True) == "python"
    case = {"spec": sp, "fast": True}
    assert worker.spec_of(case).driver == "python"


def _timing_cols(drivers_b: list[str]) -> dict[str, np.ndarray]:
    """Two configs on 6 samples; config b's runs on the drivers given (a: python)."""
    rows: dict[str, list] = {k: [] for k in ("run_id", "maneuver", "controller", "solver",
                                             "status", "error", "sample", "driver",
                                             "beta_max_deg", "alloc_call_ns_median",
                                             "alloc_call_ns_p99", "alloc_call_ns_max",
                                             "alloc_compute_ns_median", "alloc_compute_ns_p99",
                                             "alloc_compute_ns_max")}
    for solver, drv in (("a", ["python"] * len(drivers_b)), ("b", drivers_b)):
        for i, d in enumerate(drv):
            _ids(rows, solver, i)
            rows["driver"].append(d)
            rows["beta_max_deg"].append(3.0 + i)
            call = 5000.0 if d == "python" else np.nan  # no Python call time when compiled
            comp = 1000.0 if d == "python" else 200.0
            for k, v in (("call", call), ("compute", comp)):
                rows[f"alloc_{k}_ns_median"].append(v)
                rows[f"alloc_{k}_ns_p99"].append(2 * v)
                rows[f"alloc_{k}_ns_max"].append(3 * v)
    return {k: np.array(v) for k, v in rows.items()}


CRIT = {"beta_dev_margin_deg": 0.5, "spin_beta_deg": 20.0}


def test_timing_kpis_found_generically_per_family():
    stats = cp.compute_stats(_timing_cols(["python"] * 6), CRIT)
    summ = {r["config"]: r for r in stats if r["kpi"] == "_summary"}
    assert summ["proposed-a"]["alloc_call_ns_p50"] == 5000.0
    assert summ["proposed-a"]["alloc_compute_ns_p95_of_p99"] == 2000.0
    assert summ["proposed-b"]["alloc_compute_ns_max"] == 3000.0
    assert "alloc_ns_p50" not in summ["proposed-a"]  # no special case of one column name
    assert summ["proposed-a"]["drivers"] == "python"
    assert cp.is_timing("alloc_call_ns_p99") and not cp.is_timing("beta_max_deg")


def test_timing_from_two_drivers_is_never_pooled(tmp_path):
    """Config b ran 3 samples on each driver: its timing summary is NaN with a note, its
    timing KPI rows are one per driver, non-timing KPIs stay pooled, and a paired timing
    difference uses only the samples where both sides ran on the same driver."""
    cols = _timing_cols(["python", "compiled"] * 3)
    stats = cp.compute_stats(cols, CRIT)
    summ = {r["config"]: r for r in stats if r["kpi"] == "_summary"}
    b = summ["proposed-b"]
    assert math.isnan(b["alloc_compute_ns_p50"]) and "not pooled" in b["timing_note"]
    assert b["drivers"] == "compiled+python"
    per = {(r["kpi"], r["driver"]): r for r in stats
           if r["config"] == "proposed-b" and r["kpi"] == "alloc_compute_ns_median"}
    assert per[("alloc_compute_ns_median", "python")]["median"] == 1000.0
    assert per[("alloc_compute_ns_median", "compiled")]["median"] == 200.0
    assert per[("alloc_compute_ns_median", "python")]["n"] == 3
    beta = [r for r in stats if r["config"] == "proposed-b" and r["kpi"] == "beta_max_deg"]
    assert len(beta) == 1 and beta[0]["n"] == 6
    pr = {r["kpi"]: r for r in cp.paired_comparisons(
        cols, 1, kpis=["alloc_compute_ns_median", "beta_max_deg"], n_boot=50)}
    assert pr["alloc_compute_ns_median"]["n"] == 3 and pr["alloc_compute_ns_median"]["median"] == 0
    assert "different drivers" in pr["alloc_compute_ns_median"]["note"]
    assert pr["beta_max_deg"]["n"] == 6 and "note" not in pr["beta_max_deg"]


def test_monte_carlo_rows_record_the_driver(tmp_path):
    c = cp.load_campaign(_write(tmp_path, runs=1))
    out = tmp_path / "out"
    res = cp.run_campaign(c, out, jobs=1, quiet=True)
    assert res.complete
    cols = cp.read_results(out)
    assert set(cols["driver"]) <= {"python", "compiled"} and len(cols["driver"]) == 2
    rep = cp.write_report(out, c, n_boot=50, figures=False).read_text()
    assert "| drivers |" in rep
