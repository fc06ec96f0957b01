"""Parameter variants (issue 17's roll trade-off in the report): files that start from another
(``base``), ``--vehicle``/``--vsc`` lists of built-in variants and files, run folders that keep
a variant beside its default run, and the report's "Parameter variants" table and finding."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from experiments.campaign.plan import comparison_plan
from experiments.campaign.spec import CampaignError
from experiments.cli import main
from experiments.reporting import outputs, report
from experiments.reporting.figures import _parse_dir, scan_runs
from experiments.reporting.variant_report import variant_findings, variant_table
from experiments.sim import variants
from experiments.sim.spec import RunSpec
from plant.params import ParameterError, read_toml, toml_digest
from vsc.allocation_step import load_allocation_params
from vsc.params import load_all

SHORT = """
name = "short_turn"
surface = "dry"
speed_kph = 60.0
duration_s = 0.6
[steering]
kind = "step"
amplitude_deg = 40.0
t_start = 0.1
rise_s = 0.1
"""


# ---------------------------------------------------------------------------- base files

def test_a_file_with_base_is_its_base_with_its_own_keys_over_it(tmp_path):
    built_in = read_toml(Path(variants.variants_dir("vsc")).parent / "vsc.toml")
    f = tmp_path / "mine.toml"
    f.write_text('base = "vsc:vsc.toml"\n[allocation]\nroll_row = true\nw_roll = 7.0\n')
    doc = read_toml(f)
    assert "base" not in doc
    assert doc["allocation"]["roll_row"] is True and doc["allocation"]["w_roll"] == 7.0
    # the other keys of the table and every other table are the built-in file's
    rest = {k: v for k, v in doc["allocation"].items() if k not in ("roll_row", "w_roll")}
    assert rest == {k: v for k, v in built_in["allocation"].items()
                    if k not in ("roll_row", "w_roll")}
    assert {k: v for k, v in doc.items() if k != "allocation"} == {
        k: v for k, v in built_in.items() if k != "allocation"}
    ap = load_allocation_params(f)
    assert ap.roll_row and ap.w_roll == 7.0
    assert set(load_all(f)) == set(load_all())  # every section loads


def test_base_chains_relative_paths_and_digest_follows_the_base(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text('base = "vsc:vsc.toml"\n[allocation]\nw_roll = 1.0\n')
    b = tmp_path / "sub" / "b.toml"
    b.parent.mkdir()
    b.write_text('base = "../a.toml"\n[allocation]\nroll_row = true\n')
    assert load_allocation_params(b).w_roll == 1.0 and load_allocation_params(b).roll_row
    d0 = toml_digest(b)
    a.write_text('base = "vsc:vsc.toml"\n[allocation]\nw_roll = 2.0\n')  # b's bytes unchanged
    assert toml_digest(b) != d0  # so a run of b is re-run when its base changes


@pytest.mark.parametrize("text, msg", [
    ('base = 3\n', "expected a file name"),
    ('base = "nosuch.toml"\n', "file not found"),
    ('base = "nosuchpkg:vsc.toml"\n', "no package"),
    ('base = "self.toml"\n', "cycle"),
])
def test_bad_base_is_one_line_error(tmp_path, text, msg):
    f = tmp_path / "self.toml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=msg) as ei:
        read_toml(f)
    assert "\n" not in str(ei.value)


def test_a_misspelt_key_in_a_variant_is_refused(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text('base = "vsc:vsc.toml"\n[allocation]\nrol_row = true\n')
    with pytest.raises(ParameterError, match="rol_row"):
        load_allocation_params(f)


def test_built_in_variants_load_and_say_what_they_change():
    vsc = variants.builtin_variants("vsc")
    assert {"roll_row", "roll_row_strong"} <= set(vsc)
    assert load_allocation_params(vsc["roll_row"]).roll_row
    strong = load_allocation_params(vsc["roll_row_strong"])
    assert strong.roll_row and strong.w_roll == 1.0e4
    from plant.params import load_vehicle

    veh = variants.builtin_variants("vehicle")
    assert "suv_handling" in veh
    assert read_toml(veh["suv_handling"])["handling"]["model"] == "suv"
    load_vehicle(veh["suv_handling"])
    for p in (*vsc.values(), *veh.values()):
        assert variants.describe(p)  # `alloc-bench list` shows it


# ---------------------------------------------------------------------------- names, labels

def test_resolve_names_files_and_default(tmp_path):
    assert variants.resolve("vsc", "default") is None
    assert variants.resolve("vsc", "roll_row").endswith("roll_row.toml")
    f = tmp_path / "x.toml"
    f.write_text('base = "vsc:vsc.toml"\n')
    assert variants.resolve("vsc", str(f)) == str(f.resolve())
    with pytest.raises(variants.VariantError, match="built-in: default, roll_row"):
        variants.resolve("vsc", "rollrow")
    with pytest.raises(variants.VariantError, match="file not found"):
        variants.resolve("vsc", "nosuch.toml")
    assert variants.resolve_list("vsc", "default,roll_row,default") == [
        None, variants.resolve("vsc", "roll_row")]
    with pytest.raises(variants.VariantError, match="empty item"):
        variants.resolve_list("vsc", "default,,roll_row")


def test_label_and_run_folder_round_trip():
    assert variants.label(None, None) is None
    assert variants.label(None, "/x/roll_row.toml") == "roll_row"
    assert variants.label("/x/suv handling.toml", "/y/roll_row.toml") == "suv_handling.roll_row"
    name = outputs.run_dir_name("proposed", "active_set", "hub", "roll_row")
    assert name == "proposed-active_set@hub+roll_row"
    assert _parse_dir(name) == ("proposed", "active_set", "hub", "roll_row")
    assert _parse_dir("stock@conventional") == ("stock", None, "conventional", None)
    sp = RunSpec("lane_change_dry", "proposed", "active_set", vsc_file="/x/roll_row.toml")
    assert sp.variant == "roll_row" and sp.label().endswith("@hybrid+roll_row")


def test_runs_that_differ_only_by_their_vsc_file_get_their_own_folders(tmp_path):
    """The defect of issue 17: both went to one folder, the second over the first."""
    f = str(variants.resolve("vsc", "roll_row"))
    specs = [RunSpec("lane_change_dry", "proposed", "active_set"),
             RunSpec("lane_change_dry", "proposed", "active_set", vsc_file=f)]
    cases = comparison_plan(specs, tmp_path)
    assert len({c["run_dir"] for c in cases}) == 2
    assert len({c["run_hash"] for c in cases}) == 2
    assert [c["variant"] for c in cases] == ["", "roll_row"]


def test_two_files_with_one_label_are_refused_before_running(tmp_path):
    a, b = tmp_path / "a" / "mine.toml", tmp_path / "b" / "mine.toml"
    for p in (a, b):
        p.parent.mkdir()
        p.write_text('base = "vsc:vsc.toml"\n')
    specs = [RunSpec("lane_change_dry", "proposed", "active_set", vsc_file=str(a)),
             RunSpec("lane_change_dry", "proposed", "active_set", vsc_file=str(b))]
    with pytest.raises(CampaignError, match="same variant label 'mine'"):
        comparison_plan(specs, tmp_path / "out")


# ---------------------------------------------------------------------------- the report

def _row(solver, variant, margin, r_rms):
    return {"maneuver": "fishhook_dry", "controller": "proposed", "powertrain": "hybrid",
            "solver": solver, "variant": variant, "rollover_margin": margin,
            "r_err_rms_degs": r_rms, "beta_max_deg": 5.0, "ay_max": 10.0}


def test_variant_table_and_finding_per_allocator():
    rows = [_row("active_set", "", 0.026, 4.3), _row("active_set", "roll_row_strong", 0.037, 4.9),
            _row("osqp", "", 0.026, 4.3), _row("osqp", "roll_row_strong", 0.030, 4.6),
            _row("cgi", "roll_row_strong", 0.05, 9.0)]  # no default run: not paired
    head, body = variant_table(rows, report.config_label)
    assert head[:3] == ["run", "parameters", "roll-over margin [%]"]
    assert [b[:3] for b in body] == [
        ["proposed-active_set@hybrid", "default", "2.6"],
        ["proposed-active_set@hybrid", "roll_row_strong", "3.7 (+1.1)"],
        ["proposed-osqp@hybrid", "default", "2.6"],
        ["proposed-osqp@hybrid", "roll_row_strong", "3.0 (+0.4)"]]
    (line,) = variant_findings({"fishhook_dry": rows})
    assert "roll-over margin 2.6 -> 3.7 %" in line and "r error rms 4.30 -> 4.90" in line
    assert "most margin gained: active_set (+1.1 points)" in line
    assert variant_table([_row("osqp", "", 0.02, 1.0)], report.config_label) is None


def test_report_and_summary_with_and_without_variants(tmp_path):
    rows = [_row("active_set", "", 0.026, 4.3), _row("active_set", "roll_row", 0.025, 3.8)]
    report.write_summary(tmp_path, rows)
    with open(tmp_path / "summary.csv") as fh:
        head = next(csv.reader(fh))
    assert head[:5] == ["maneuver", "controller", "powertrain", "solver", "variant"]
    text = report.write_report(tmp_path, rows).read_text()
    assert "### Parameter variants" in text and "| proposed-active_set@hybrid | roll_row |" in text
    assert "fishhook_dry, roll_row against the default parameters" in text
    # no variant: the SPEC's four ids then the KPIs, no variant column, no variant section
    report.write_summary(tmp_path, rows[:1])
    with open(tmp_path / "summary.csv") as fh:
        head = next(csv.reader(fh))
    assert "variant" not in head
    assert "Parameter variants" not in report.write_report(tmp_path, rows[:1]).read_text()


# ---------------------------------------------------------------------------- the CLI

def test_cli_compares_default_and_variant_in_one_results_folder(tmp_path, capsys):
    man = tmp_path / "short_turn.toml"
    man.write_text(SHORT)
    mine = tmp_path / "stiff.toml"  # a researcher's own variant: three lines
    mine.write_text('base = "vsc:variants/roll_row.toml"\n[allocation]\nw_roll = 1.0e4\n')
    out = tmp_path / "res"
    argv = ["--maneuver", str(man), "--controller", "proposed", "--powertrain", "hybrid",
            "--solver", "active_set", "--vsc", f"default,roll_row,{mine}", "--out", str(out),
            "--jobs", "1", "-q"]
    assert main(argv) == 0
    names = sorted(p.name for p in (out / "short_turn").iterdir())
    assert names == ["proposed-active_set", "proposed-active_set+roll_row",
                     "proposed-active_set+stiff"]
    k = json.loads((out / "short_turn" / "proposed-active_set+stiff" / "kpis.json").read_text())
    assert k["run"]["spec"]["vsc_file"] == str(mine.resolve())
    assert {r.variant for r in scan_runs(out)} == {None, "roll_row", "stiff"}
    text = (out / "report.md").read_text()
    assert "### Parameter variants" in text and "| roll_row |" in text and "| stiff |" in text
    # a second invocation with the same files runs nothing
    capsys.readouterr()
    assert main(argv) == 0


@pytest.mark.parametrize("argv, msg", [
    (["--vsc", "rollrow"], "--vsc: 'rollrow' is neither a file nor a built-in variant"),
    (["--vehicle", "default,"], "--vehicle: 'default,': empty item"),
    (["run", "--maneuver", "lane_change_dry", "--controller", "proposed", "--vsc",
      "default,roll_row"],
     "run: --vehicle/--vsc take one file or variant each here"),
])
def test_cli_bad_variant_is_a_one_line_error(tmp_path, capsys, argv, msg):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_api_simulate_takes_a_variant_name():
    from experiments.api import simulate

    with pytest.raises(ValueError, match="neither a file nor a built-in variant"):
        simulate("lane_change_dry", vsc_file="rollrow")
