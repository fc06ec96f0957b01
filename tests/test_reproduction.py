"""experiments/reporting/reproduction.py: the proposed rows from the exact allocator, fixed-point apart."""

import csv

from experiments.reporting import reproduction as rp
from experiments.reporting.report import seed_reference


def _write(tmp_path, solvers):
    rows = []
    for ref in seed_reference():
        for sol in (solvers if ref["controller"] == "proposed" else [""]):
            # every KPI encodes the solver, so the test sees which run a cell came from
            v = {"": 1.0, "fixed_point": 2.0, "osqp": 3.0, "active_set": 4.0}[sol]
            rows.append({"maneuver": ref["maneuver"], "controller": ref["controller"],
                         "powertrain": ref["powertrain"], "solver": sol,
                         **{c[0]: v for c in rp.COLS}})
    uniq = {(r["maneuver"], r["controller"], r["powertrain"], r["solver"]): r for r in rows}
    with (tmp_path / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(uniq.values())


def test_proposed_rows_come_from_active_set_and_fixed_point_is_separate(tmp_path, capsys):
    _write(tmp_path, ["fixed_point", "osqp", "active_set"])  # fixed_point first, as before
    assert rp.main([str(tmp_path), str(tmp_path / "t.md")]) == 0
    text = (tmp_path / "t.md").read_text()
    main, _, second = text.partition("### A separate comparison")
    assert "proposed-active_set" in main.splitlines()[0]
    prop = [ln for ln in main.splitlines() if "(proposed-" in ln]
    assert prop and all("(proposed-active_set@hybrid)" in ln and "4.00 (" in ln for ln in prop)
    assert not any("2.00 (" in ln for ln in prop)  # no fixed-point cell in the main table
    sec = [ln for ln in second.splitlines() if "(proposed-" in ln]
    assert len(sec) == len(prop) and all("proposed-fixed_point" in ln and "2.00 (" in ln
                                         for ln in sec)


def test_results_without_the_exact_allocator_are_refused(tmp_path, capsys):
    _write(tmp_path, ["fixed_point", "osqp"])
    assert rp.main([str(tmp_path)]) == 2
    assert "active_set" in capsys.readouterr().err
