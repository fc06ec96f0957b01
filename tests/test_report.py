"""summary.csv / report.md / terminal tables on synthetic rows."""

from __future__ import annotations

import csv

import pytest

from experiments.reporting import report
from experiments.sim.kpis import KPI_KEYS


def kpis(**kw):
    base = {k: None for k in KPI_KEYS}
    base.update(vx_err_max_kph=2.0, vx_err_rms_kph=1.0, r_err_max_degs=1.5, r_err_rms_degs=0.6,
                beta_max_deg=5.0, beta_dev_max_deg=None, e_traction_kj=400.0, e_brake_kj=100.0,
                e_total_kj=500.0, slip_max=0.05, twist_max_deg=0.3, shaft_stress_max_mpa=40.0,
                i_batt_max_a=450.0, i_batt_min_a=-150.0, soc_swing=0.004, phi_max_deg=3.0,
                ay_max=8.0, rollover_ay=12.2, rollover_margin=0.34, alloc_calls=0,
                alloc_fallbacks=0, alloc_status_counts={})
    base.update(kw)
    return base


def alloc(ns, gap, viol=0.0, exact=True, fallbacks=0, status=None):
    return dict(alloc_calls=1000, alloc_compute_ns_median=ns, alloc_compute_ns_p99=3 * ns,
                alloc_compute_ns_max=5 * ns, alloc_call_ns_median=ns + 1000.0,
                alloc_iter_median=10, alloc_iter_max=40, alloc_flops_median=1200.0,
                alloc_flops_max=5000.0, alloc_flops_exact=exact, alloc_viol_max=viol,
                alloc_err_max=0.1, alloc_gap_median=gap / 10, alloc_gap_max=gap,
                alloc_fallbacks=fallbacks,
                alloc_status_counts=status or {"optimal": 1000})


def make_rows():
    rows = []
    for m in ("lane_change_dry", "j_turn_wet"):
        rows.append({"maneuver": m, "controller": "none", "powertrain": "hybrid", "solver": None,
                     **kpis(beta_max_deg=12.0, beta_dev_max_deg=6.0)})
        rows.append({"maneuver": m, "controller": "fuzzy1", "powertrain": "conventional",
                     "solver": None, **kpis(r_err_rms_degs=0.5, beta_max_deg=6.0)})
        rows.append({"maneuver": m, "controller": "fuzzy2", "powertrain": "conventional",
                     "solver": None, **kpis(r_err_rms_degs=1.0, beta_max_deg=4.5)})
        rows.append({"maneuver": m, "controller": "stock", "powertrain": "conventional",
                     "solver": None, **kpis(vx_err_max_kph=8.0, e_total_kj=890.0)})
        rows.append({"maneuver": m, "controller": "stock", "powertrain": "hybrid",
                     "solver": None, **kpis(vx_err_max_kph=1.0, e_total_kj=620.0)})
        # active_set: exact quality, slower; osqp: fast but inaccurate; daqp: fast and exact
        for s, ns, gap in (("active_set", 20_000.0, 1e-12), ("osqp", 8_000.0, 2.5e-2),
                           ("daqp", 12_000.0, 1e-9), ("fixed_point", 30_000.0, 1e-8),
                           ("fixed_point_seed", 25_000.0, 3e-2)):
            extra = {"r_err_rms_degs": 0.9} if s == "fixed_point_seed" else {}
            rows.append({"maneuver": m, "controller": "proposed", "powertrain": "hybrid",
                         "solver": s, **kpis(**extra), **alloc(ns, gap, exact=s != "osqp",
                                                               status={"optimal": 990,
                                                                       "max_iter": 10})})
    return rows


def test_summary_csv(tmp_path):
    rows = make_rows()
    p = report.write_summary(tmp_path, rows)
    assert p == tmp_path / "summary.csv"
    with open(p) as fh:
        data = list(csv.DictReader(fh))
    assert len(data) == len(rows)
    cols = list(data[0])
    assert cols[:4] == ["maneuver", "controller", "powertrain", "solver"]
    for k in ("vx_err_max_kph", "e_total_kj", "alloc_compute_ns_p99", "alloc_gap_max",
              "alloc_status_optimal", "alloc_status_max_iter"):
        assert k in cols
    assert "alloc_status_counts" not in cols
    osqp = [d for d in data if d["solver"] == "osqp"][0]
    assert float(osqp["alloc_gap_max"]) == pytest.approx(2.5e-2)
    assert osqp["alloc_status_max_iter"] == "10"
    assert [d for d in data if d["controller"] == "none"][0]["solver"] == ""
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporary left


def test_report_md_tables_and_findings(tmp_path):
    rows = make_rows()
    p = report.write_report(tmp_path, rows)
    text = p.read_text()
    assert p.name == "report.md"
    assert not list(tmp_path.glob(".*tmp"))
    assert "## lane_change_dry" in text and "## j_turn_wet" in text
    for h in ("(Vx_error)max [kph]", "(r_error)rms [deg/s]", "(beta_deviation)max [deg]",
              "Consumed energy [kJ] (Tractive+Brake=Total)", "stress max [MPa]",
              "compute p99 [us]", "call median [us]", "gap max"):
        assert h in text
    assert "400.0+100.0=500.0" in text
    # seed rows beside ours (Fig 13a, 41a, 55 on the dry lane change; Fuzzy1 con numbers)
    assert "seed Fig 13a Fuzzy1" in text and "724.8+165.4=890.2" in text
    assert "460.8+139.9=600.7" in text
    assert "1.2e+03~" in text  # osqp flops estimated
    fnd = text.split("## Findings")[1]
    assert "**daqp**" in fnd  # fastest with gap < 1e-6 everywhere (osqp is faster but inexact)
    assert "osqp does not (max gap 0.025)" in fnd
    assert "fixed_point_seed" in fnd and "0.03 vs 1e-08" in fnd
    assert "beta stayed under Eq 7" in fnd and "none@hybrid (+6.00 deg)" in fnd
    claims_part = text.split("## Seed claims")[1]  # the generated claim table (experiments.reporting.claims)
    assert "yaw holds" in claims_part  # Fuzzy1's lower r rms on the maneuvers that have both
    assert "8.0x" in claims_part  # hybrid stock speed error ratio on the lane change


def test_findings_no_allocator_meets_tolerance():
    rows = [r for r in make_rows() if r.get("solver") in (None, "osqp")]
    f = report.findings(rows)
    assert any("No allocator kept the gap" in s for s in f)


def test_rows_without_allocation_and_terminal_tables(tmp_path):
    rows = [r for r in make_rows() if r["controller"] != "proposed"]
    text = report.write_report(tmp_path, rows).read_text()
    assert "### Allocators" not in text
    out = report.format_terminal_tables(make_rows())
    assert "== lane_change_dry ==" in out and "proposed-daqp@hybrid" in out
    assert "compute median [us]" in out
    assert "20.0" in out  # 20 000 ns -> 20.0 us


def test_seed_reference_transcription():
    ref = report.seed_reference()
    assert len(ref) == 24
    by = {(r["figure"], r["label"]): r for r in ref}
    assert by[("55", "Proposed")]["vx_err_max_kph"] == 1.40
    assert by[("55", "Stock")]["vx_err_max_kph"] == 7.92
    assert [by[(f, "Proposed")]["e_total_kj"] for f in ("55", "56", "57", "58")] == \
        [600.7, 408.7, 375.3, 216.3]
    assert [by[(f, "Stock")]["e_total_kj"] for f in ("55", "56", "57", "58")] == \
        [890.2, 580.2, 648.0, 646.0]
    assert by[("13b", "Fuzzy1")]["beta_dev_max_deg"] == 0.56
    assert by[("14b", "Fuzzy1")]["beta_dev_max_deg"] == 3.82
    assert by[("41b", "Hyb")]["beta_dev_max_deg"] == 0.53
    assert by[("58", "Proposed")]["beta_dev_max_deg"] == 1.09
    # the Con/Stock rows repeat the seed's pick of fuzzy controller (Fuzzy2 on the wet J-turn)
    for fig13, fig41, fig55, lab in (("13a", "41a", "55", "Fuzzy1"), ("13b", "41b", "56", "Fuzzy1"),
                                     ("14a", "41c", "57", "Fuzzy1"),
                                     ("14b", "41d", "58", "Fuzzy2")):
        keys = [k for k, _ in report.SEED_COLUMNS] + ["e_total_kj"]
        a, b, c = by[(fig13, lab)], by[(fig41, "Con")], by[(fig55, "Stock")]
        assert [a[k] for k in keys] == [b[k] for k in keys] == [c[k] for k in keys]
    # parts add up to the printed total within the printed rounding, except where noted
    for r in ref:
        s = r["e_traction_kj"] + r["e_brake_kj"]
        if "parts add" not in r["note"]:
            assert s == pytest.approx(r["e_total_kj"], abs=0.051), r
