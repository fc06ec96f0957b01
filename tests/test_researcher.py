"""What a researcher meets (issue 15): CLI conventions, impossible pairs, the gap where it is
defined, the notebook API, figures for a paper. Each test failed on the code before it."""

from __future__ import annotations

import argparse
import ast
import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from experiments import cli
from experiments.cli import main


def split_command(argv):
    return cli.split_command(argv)


def build_parser(command):
    return cli.build_parser(command)

ROOT = Path(__file__).resolve().parents[1]
TINY = """name = "tiny_r15"
surface = "dry"
speed_kph = 50.0
duration_s = 0.05
[steering]
kind = "step"
amplitude_deg = 10.0
t_start = 0.01
rise_s = 0.01
"""


def _run(argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny_r15.toml"
    p.write_text(TINY)
    return p


# ----------------------------------------------------------------------------- CLI

def test_version_and_help_exit_0():
    from experiments import __version__

    rc, out, _ = _run(["--version"])
    assert rc == 0 and __version__ in out
    rc, out, _ = _run(["run", "--help"])
    out = " ".join(out.split())
    assert rc == 0 and "examples:" in out and "(default: active_set)" in out


def test_unknown_command_lists_commands_with_did_you_mean():
    rc, _, err = _run(["lsit"])
    assert rc == 2 and err.count("\n") == 1
    assert "did you mean 'list'" in err and all(c in err for c in cli.SUBCOMMANDS)


def test_global_options_before_or_after_the_subcommand():
    assert split_command(["--json", "list"]) == ("list", ["--json"])
    assert split_command(["--solver", "osqp", "--maneuver", "a"]) == (None, ["--solver", "osqp",
                                                                              "--maneuver", "a"])
    rc1, out1, _ = _run(["--json", "list"])
    rc2, out2, _ = _run(["list", "--json"])
    assert rc1 == rc2 == 0 and out1 == out2


def test_every_option_has_help():
    for cmd in [None, *cli.SUBCOMMANDS]:
        for a in build_parser(cmd)._actions:
            assert a.help, f"{cmd}: {a.option_strings or a.dest} has no help"


def test_every_error_has_one_prefix():
    for argv in (["static", "--solver", "nope"], ["run", "--maneuver", "x"], ["--jobs", "0"],
                 ["campaign", "missing.toml"], ["list", "--frobnicate"]):
        rc, _, err = _run(argv)
        assert rc == 2 and err.startswith("alloc-bench: ") and err.count("alloc-bench") == 1, err


def test_did_you_mean_and_case_insensitive_solver():
    from experiments.cli import _solver_list

    assert _solver_list("OSQP,Active_Set") == ["osqp", "active_set"]
    rc, _, err = _run(["static", "--solver", "fixed_pont"])
    assert rc == 2 and "did you mean 'fixed_point'" in err


def test_comma_lists_and_case_insensitive_choices():
    args = build_parser(None).parse_args(["--maneuver", "a,b", "--maneuver", "c",
                                          "--controller", "Proposed,none", "--powertrain", "hybrid"])
    assert args.maneuver == ["a", "b", "c"] and args.controller == ["proposed", "none"]


def test_jobs_zero_refused_like_minus_one(tiny, tmp_path):
    for j in ("0", "-1"):
        rc, _, err = _run(["--maneuver", str(tiny), "--jobs", j, "--out", str(tmp_path / "o")])
        assert rc == 2 and "--jobs: must be >= 1" in err
    assert not (tmp_path / "o").exists()


def test_run_takes_one_solver(tiny, tmp_path):
    rc, _, err = _run(["run", "--maneuver", str(tiny), "--controller", "proposed",
                       "--solver", "osqp,active_set", "--out", str(tmp_path / "o")])
    assert rc == 2 and "takes one allocator" in err


def test_verbosity_sets_logging_level():
    import logging

    from experiments.cli import _setup_logging

    _setup_logging(argparse.Namespace(verbose=1, quiet=None))
    assert logging.getLogger().level == logging.DEBUG
    _setup_logging(argparse.Namespace(verbose=None, quiet=1))
    assert logging.getLogger().level == logging.WARNING
    _setup_logging(argparse.Namespace(verbose=None, quiet=2))
    assert logging.getLogger().level == logging.ERROR
    _setup_logging(argparse.Namespace(verbose=None, quiet=None))
    assert logging.getLogger().level == logging.INFO


def test_library_logs_instead_of_printing(tiny, tmp_path, capsys, caplog):
    """run_campaign (library code) says what it skips through logging, not print."""
    import logging

    from experiments.harness import run_campaign
    from experiments.sim.spec import RunSpec

    out = tmp_path / "o"
    sp = RunSpec(str(tiny), "none")
    run_campaign([sp], out, 1, quiet=True)
    capsys.readouterr()
    with caplog.at_level(logging.INFO, logger="experiments.harness"):
        run_campaign([sp], out, 1, quiet=True)
    cap = capsys.readouterr()
    assert cap.out == "" and "skipped" not in cap.err
    assert any("skipped 1 run(s)" in r.getMessage() for r in caplog.records)


def test_completion_script_from_shtab():
    import shtab  # noqa: F401 - in the test extra (and the optional "completion" extra)
    rc, out, _ = _run(["--print-completion", "bash"])
    assert rc == 0 and "campaign" in out and "--solver" in out


# ----------------------------------------------------------------------------- pairs

def test_proposed_conventional_refused(tiny, tmp_path):
    rc, _, err = _run(["run", "--maneuver", str(tiny), "--controller", "proposed",
                       "--powertrain", "conventional", "--out", str(tmp_path / "o")])
    assert rc == 2 and "hybrid" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_list_says_which_controllers_an_allocator_serves():
    import json

    rc, out, _ = _run(["list", "--json"])
    serves = {a["name"]: a["controllers"] for a in json.loads(out)["allocators"]}
    assert serves["wheel_select"] == ["fuzzy1", "fuzzy2", "stock"]
    assert serves["active_set"] == ["proposed"]


def test_campaign_skips_wheel_select_under_proposed_with_a_note():
    from experiments.harness import default_specs, drop_impossible

    specs = default_specs(["lane_change_dry"], ["wheel_select", "active_set"], None, None)
    keep, notes = drop_impossible(specs)
    assert not any(s.solver == "wheel_select" for s in keep)
    assert any(s.solver == "active_set" for s in keep)
    assert len(notes) == 1 and "wheel_select" in notes[0]


# ----------------------------------------------------------------------------- gap

def test_gap_undefined_when_doing_nothing_costs_nothing():
    from allocators import AllocationProblem
    from allocators.checks import problem_metrics
    from experiments.sim.gaps import defined_gap

    B = np.array([[1.0, 1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0]])
    p = AllocationProblem(B, np.zeros(2), np.eye(2), np.eye(4) * 1e-3, -np.ones(4), np.ones(4))
    u = np.full(4, 1e-17)
    gap = problem_metrics(p.data, u, True)[2]
    assert gap > 1e100  # the 1e-300 floor: no scale
    assert np.isnan(defined_gap(p.data, gap))
    p2 = AllocationProblem(B, np.array([0.5, 0.1]), np.eye(2), np.eye(4) * 1e-3, -np.ones(4),
                           np.ones(4))
    g2 = problem_metrics(p2.data, np.full(4, 0.1), True)[2]
    assert defined_gap(p2.data, g2) == g2


def test_gap_applies_only_to_eq91_allocators():
    from experiments.sim.gaps import gap_applies

    assert gap_applies("active_set") and gap_applies("fixed_point") and gap_applies("cvxpy_wls")
    assert not any(gap_applies(s) for s in ("cvxpy_l1", "cvxpy_linf", "cvxpy_lex@clarabel"))


# ----------------------------------------------------------------------------- notebook API

def test_simulate_returns_dataframe_with_units_and_kpis(tiny):
    import pandas as pd

    import experiments as ab

    res = ab.simulate(str(tiny), controller="proposed", solver="active_set")
    assert isinstance(res.timeseries, pd.DataFrame) and len(res.timeseries) == 50
    assert res.timeseries.attrs["units"]["r"] == "rad/s"
    assert isinstance(res.kpis, dict) and "vx_err_max_kph" in res.kpis
    with pytest.raises(ValueError, match="unknown option"):
        ab.simulate(str(tiny), frobnicate=1)
    with pytest.raises(ValueError, match="hybrid"):
        ab.simulate(str(tiny), powertrain="conventional")
    fig = __import__("experiments.reporting.figures", fromlist=["x"]).comparison_figure([res], "tiny")
    from matplotlib.figure import Figure

    assert isinstance(fig, Figure)


def test_load_results_tidy(tiny, tmp_path):
    import experiments as ab

    out = tmp_path / "o"
    rc, text, _ = _run(["--maneuver", str(tiny), "--controller", "none,fuzzy1", "--jobs", "1",
                        "--out", str(out), "-q"])
    assert rc == 0
    assert "┃ run" in text and "wheel_select" in text  # rich.table, allocator named per run
    df = ab.load_results(out)
    assert list(df.columns[:4]) == ["maneuver", "controller", "powertrain", "solver"]
    assert len(df) == 2 and set(df.controller) == {"none", "fuzzy1"}
    r = ab.load_run(df.path.iloc[0])
    assert "vx" in r.timeseries.columns


def test_no_library_module_calls_matplotlib_use():
    for pkg in ("allocators", "plant", "vsc", "experiments"):
        for f in (ROOT / pkg).glob("*.py"):
            tree = ast.parse(f.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                        and node.func.attr == "use" and getattr(node.func.value, "id", "") == "matplotlib":
                    raise AssertionError(f"{f}: matplotlib.use")


# ----------------------------------------------------------------------------- figures

def test_figures_readable_names_and_one_colour_per_allocator():
    from experiments.reporting.figures import Run, allocator_color, display_name

    r = Run("m", "proposed", "active_set", "hybrid", Path("."))
    assert display_name(r) == "Proposed, active set"
    assert display_name(Run("m", "stock", None, "conventional", Path("."))) == "Stock, conventional"
    cols = {s: allocator_color(s) for s in ("active_set", "fixed_point", "osqp", "clarabel",
                                            "proxqp", "daqp", "quadprog", "piqp")}
    assert len(set(cols.values())) == len(cols)
    assert r.color() == allocator_color("active_set")


def _fake_run(m, i):
    from experiments.reporting.figures import Run

    t = np.linspace(0, 1, 50)
    ts = {"t": t, "I_batt": 100 * np.sin(t + i), "soc": 0.6 - 0.01 * t, "phi": 0.01 * t,
          **{f"twist_{w}": 0.001 * t for w in ("fl", "fr", "rl", "rr")}}
    return Run(m, "proposed", "active_set", "hybrid", Path("."), _ts=ts, _kpis={})


def test_figures_sizes_fonts_small_multiples_and_short_legends():
    from matplotlib import rc_context

    from experiments.reporting.figures import COL1_IN, COL2_IN, STYLE, battery_figure, roll_figure, twist_figure

    runs = [_fake_run(f"man_{i}", i) for i in range(9)]
    with rc_context(STYLE):
        bat, tw, roll = battery_figure(runs), twist_figure(runs), roll_figure(runs)
    assert bat.get_figwidth() == pytest.approx(COL2_IN) and roll.get_figwidth() == pytest.approx(COL1_IN)
    assert len([a for a in bat.axes if a.get_visible() and a.lines]) >= 9  # small multiples
    for fig in (bat, tw):
        n = sum(len(lg.get_texts()) for lg in fig.legends)
        assert n <= 4, n  # not 36 entries
        assert not any(a.get_legend() for a in fig.axes)  # legends outside the data
    for fig in (bat, tw, roll):
        fig.canvas.draw() if hasattr(fig.canvas, "draw") else None
        for txt in fig.findobj(lambda o: hasattr(o, "get_fontsize") and hasattr(o, "get_text")):
            if txt.get_text():
                assert txt.get_fontsize() >= 7, txt.get_text()


# ----------------------------------------------------------------------------- report

def test_report_defines_columns_names_allocators_and_compares_the_car(tmp_path):
    from experiments.reporting.report import findings, write_report

    base = {"maneuver": "sine_dwell_dry", "powertrain": "hybrid", "alloc_calls": 10,
            "alloc_call_ns_median": 5e3, "r_err_rms_degs": 1.0, "beta_max_deg": 2.0}
    rows = [dict(base, controller="proposed", solver="fixed_point", vx_err_max_kph=4.95,
                 e_total_kj=822.0),
            dict(base, controller="proposed", solver="osqp", vx_err_max_kph=5.99, e_total_kj=734.0),
            dict(base, controller="stock", solver="", powertrain="conventional",
                 vx_err_max_kph=9.0, e_total_kj=900.0)]
    text = write_report(tmp_path, rows).read_text()
    assert "**alloc err max**" in text and "**gap median/max**" in text
    assert "| stock@conventional | wheel_select |" in text
    car = [s for s in findings(rows) if "by allocator" in s]
    assert car and "4.95 vs 5.99" in car[0] and "822 vs 734" in car[0]


# ----------------------------------------------------------------------------- statistics

def test_campaign_statistics_come_from_scipy():
    from scipy.stats import bootstrap, spearmanr

    import experiments.campaign as cp

    rng = np.random.default_rng(3)
    d = rng.lognormal(size=40)
    lo, hi = cp.bootstrap_median_ci(d, np.random.default_rng(5), n_boot=500)
    ref = bootstrap((d,), np.median, n_resamples=500, method="BCa",
                    random_state=np.random.default_rng(5), vectorized=True).confidence_interval
    assert (lo, hi) == pytest.approx((ref.low, ref.high))
    x, y = rng.normal(size=30), rng.normal(size=30)
    assert cp.spearman(x, y) == pytest.approx(spearmanr(x, y).statistic)


def _camp(tmp_path, extra: str) -> Path:
    (tmp_path / "tiny_r15.toml").write_text(TINY)
    p = tmp_path / "c.toml"
    p.write_text('name = "c15"\nseed = 7\nruns = 16\nmaneuvers = ["tiny_r15.toml"]\n'
                 'controllers = ["none"]\n' + extra)
    return p


def test_clipped_normal_is_truncated_not_clamped(tmp_path):
    import experiments.campaign as cp

    c = cp.load_campaign(_camp(tmp_path, '[vehicle]\nmass_scale = { dist = "normal", mean = 1.0, '
                                         'std = 0.2, clip = [0.9, 1.1] }\n'))
    x = cp.sample_parameters(c.with_runs(400))["vehicle.mass_scale"]
    assert x.min() >= 0.9 and x.max() <= 1.1
    assert np.mean((x == 0.9) | (x == 1.1)) < 0.01  # a clamp puts ~62% of the mass on the bounds


@pytest.mark.parametrize("method", ["latin", "sobol"])
def test_latin_and_sobol_sampling(tmp_path, method):
    import experiments.campaign as cp

    c = cp.load_campaign(_camp(tmp_path, f'sampling = "{method}"\n[vehicle]\n'
                                         'mass_scale = { dist = "uniform", lo = 0.9, hi = 1.1 }\n'
                                         'izz_scale = { dist = "uniform", lo = 0.8, hi = 1.2 }\n'))
    s = cp.sample_parameters(c)
    x = s["vehicle.mass_scale"]
    assert len(x) == 16 and x.min() >= 0.9 and x.max() <= 1.1
    # stratified: one point in each of the 16 equal bins of every coordinate (Latin, and
    # Sobol at a power of two)
    assert sorted(np.floor((x - 0.9) / 0.2 * 16).astype(int)) == list(range(16))
    assert cp.sample_parameters(c)["vehicle.izz_scale"].tolist() == s["vehicle.izz_scale"].tolist()
    with pytest.raises(cp.CampaignError, match="sampling"):
        cp.load_campaign(_camp(tmp_path, 'sampling = "grid"\n'))


# ----------------------------------------------------------------------------- another car

def test_vehicle_and_vsc_files_from_the_command_line(tiny, tmp_path):
    import experiments as ab

    src = (ROOT / "plant" / "data" / "vehicle.toml").read_text()
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(src.replace("mass = 2200.0 ", "mass = 2600.0 ", 1))
    a = ab.simulate(str(tiny), "none")
    b = ab.simulate(str(tiny), "none", vehicle_file=str(heavy))
    fz = [f"Fz_{w}" for w in ("fl", "fr", "rl", "rr")]
    assert b.timeseries[fz].iloc[0].sum() > a.timeseries[fz].iloc[0].sum() + 3000
    out = tmp_path / "o"
    rc, _, err = _run(["run", "--maneuver", str(tiny), "--controller", "none", "--vehicle",
                       str(heavy), "--out", str(out), "-q"])
    assert rc == 0, err
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("mass = 2200.0 ", "mass = -1.0 ", 1))
    rc, _, err = _run(["run", "--maneuver", str(tiny), "--controller", "none", "--vehicle",
                       str(bad), "--out", str(tmp_path / "o2")])
    assert rc == 2 and err.startswith("alloc-bench: ") and "--vehicle" in err and err.count("\n") == 1
    vsc = tmp_path / "vsc.toml"
    vsc.write_text((ROOT / "vsc" / "data" / "vsc.toml").read_text())
    rc, _, err = _run(["run", "--maneuver", str(tiny), "--controller", "proposed", "--vsc",
                       str(vsc), "--out", str(tmp_path / "o3"), "-q"])
    assert rc == 0, err


def test_figures_no_run_never_writes_into_the_results_folder(tiny, tmp_path):
    res = tmp_path / "res"
    rc, _, _ = _run(["--maneuver", str(tiny), "--controller", "none", "--jobs", "1",
                     "--out", str(res), "-q"])
    assert rc == 0
    before = sorted(p.relative_to(res) for p in res.rglob("*"))
    rc, _, err = _run(["figures", "--from", str(res), "--out", str(tmp_path / "f"), "--no-run"])
    assert rc == 0 and "--no-run" in err
    assert sorted(p.relative_to(res) for p in res.rglob("*")) == before


def test_loop_reports_no_gap_for_another_criterion(tiny):
    import experiments as ab

    res = ab.simulate(str(tiny), "proposed", "cvxpy_l1")
    assert res.kpis["alloc_calls"] > 0
    assert res.kpis["alloc_gap_calls"] == 0 and res.kpis["alloc_gap_max"] is None
    assert res.kpis["alloc_err_max"] is not None
    ok = ab.simulate(str(tiny), "proposed", "active_set").kpis
    assert ok["alloc_gap_calls"] == ok["alloc_calls"] or ok["alloc_gap_calls"] > 0


def test_static_reports_no_gap_for_another_criterion():
    from experiments.offline.static import format_static_table, run_static

    rows = {r["allocator"]: r for r in run_static(["cvxpy_linf", "active_set"], count=5)}
    assert rows["cvxpy_linf"]["gap_max"] is None and rows["active_set"]["gap_max"] is not None
    assert "cvxpy_linf" in format_static_table(list(rows.values()))


def test_cold_numba_cache_is_announced(tiny, tmp_path, monkeypatch, caplog):
    import logging

    from numba.core import config

    from experiments import harness
    from experiments.sim.spec import RunSpec

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "empty_cache"))
    assert harness.numba_cache_cold()
    monkeypatch.setattr(harness, "numba_cache_cold", lambda: True)
    with caplog.at_level(logging.INFO, logger="experiments.harness"):
        harness.run_campaign([RunSpec(str(tiny), "none")], tmp_path / "o", 1, quiet=True)
    assert any("compiling the plant and allocators, once, about 30 s" in r.getMessage()
               for r in caplog.records)


def test_abbreviated_options_do_not_look_like_commands():
    assert split_command(["--solv", "osqp", "--man", "a"]) == (None, ["--solv", "osqp", "--man", "a"])
    assert split_command(["--plug", "p.py", "list"]) == ("list", ["--plug", "p.py"])
