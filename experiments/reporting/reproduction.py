"""The seed's tables beside ours: ``python -m experiments.reporting.reproduction RESULTS_DIR [OUT.md]``.

For every row of the seed's Fig 13-14, 41 and 55-58 tables, our run of the same controller,
powertrain and maneuver, each KPI as ``ours (seed)``, and a flag where ours differs from the
seed's by more than 30% (and by more than a floor of 0.3 kph, 0.3 deg/s, 0.3 deg, 30 kJ, so
that small numbers do not flag on noise). The proposed rows come from an exact allocator
(:data:`EXACT_SOLVER`, ``active_set``; named in the table's heading): the seed's controller
solves its allocation, and an allocator that stops at an iteration cap would make the rows
measure the allocator, not the controller. Where the results hold fixed-point runs, a second,
separately labelled table sets the proposed rows of :data:`FIXED_POINT_SOLVER` beside the
seed's (not counted in the first table's flags). The prose of docs/reproduction.md explains
each flagged difference; this module only computes.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import Any

from experiments.reporting.report import seed_reference

COLS = [("vx_err_max_kph", "Vx err max [kph]", 0.3), ("vx_err_rms_kph", "Vx err rms [kph]", 0.3),
        ("r_err_max_degs", "r err max [deg/s]", 0.3), ("r_err_rms_degs", "r err rms [deg/s]", 0.3),
        ("beta_max_deg", "beta max [deg]", 0.3), ("beta_dev_max_deg", "beta dev max [deg]", 0.3),
        ("e_traction_kj", "E tractive [kJ]", 30.0), ("e_brake_kj", "E brake [kJ]", 30.0),
        ("e_total_kj", "E total [kJ]", 30.0)]


def _num(x: Any) -> float | None:
    if x in (None, ""):
        return None
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def load_summary(results: Path) -> list[dict[str, Any]]:
    with (results / "summary.csv").open() as fh:
        return list(csv.DictReader(fh))


EXACT_SOLVER = "active_set"
FIXED_POINT_SOLVER = "fixed_point"


def match(rows: list[dict[str, Any]], ref: dict[str, Any],
          solver: str = EXACT_SOLVER) -> dict[str, Any] | None:
    """Our row for a seed row; for the proposed VSC, the run with allocator ``solver``."""
    for r in rows:
        if (r["maneuver"] == ref["maneuver"] and r["controller"] == ref["controller"]
                and r["powertrain"] == ref["powertrain"]
                and (ref["controller"] != "proposed" or (r.get("solver") or "") == solver)):
            return r
    return None


def table(rows: list[dict[str, Any]], solver: str = EXACT_SOLVER,
          proposed_only: bool = False) -> tuple[str, int, int]:
    """Markdown table; returns (text, cells compared, cells flagged). ``solver``: the
    allocator of the proposed rows; ``proposed_only``: only the seed's proposed rows."""
    head = "| seed fig | maneuver | run | " + " | ".join(c[1] for c in COLS) + " |"
    lines = [head, "|" + "---|" * (3 + len(COLS))]
    n = flagged = 0
    for ref in seed_reference():
        if proposed_only and ref["controller"] != "proposed":
            continue
        ours = match(rows, ref, solver)
        sol = f"-{solver}" if ref["controller"] == "proposed" else ""
        run = f"{ref['label']} ({ref['controller']}{sol}@{ref['powertrain']})"
        cells = []
        for key, _, floor in COLS:
            s = _num(ref.get(key))
            o = _num(ours.get(key)) if ours else None
            if s is None and o is None:
                cells.append("- (-)")
                continue
            txt = f"{'-' if o is None else f'{o:.2f}'} ({'-' if s is None else f'{s:.2f}'})"
            so, oo = s or 0.0, o or 0.0
            if abs(oo - so) > max(0.3 * abs(so), floor):
                txt += " **!**"
                flagged += 1
            n += 1
            cells.append(txt)
        lines.append(f"| {ref['figure']} | {ref['maneuver']} | {run} | " + " | ".join(cells) + " |")
    return "\n".join(lines), n, flagged


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("usage: python -m experiments.reporting.reproduction RESULTS_DIR [OUT.md]", file=sys.stderr)
        return 2
    rows = load_summary(Path(argv[0]))
    solvers = {r.get("solver") or "" for r in rows if r["controller"] == "proposed"}
    if solvers and EXACT_SOLVER not in solvers:
        print(f"reproduction: no proposed-{EXACT_SOLVER} runs in {argv[0]} (the proposed rows "
              f"come from the exact allocator); run the campaign with --solver "
              f"{EXACT_SOLVER},...", file=sys.stderr)
        return 2
    text, n, flagged = table(rows)
    text = (f"Proposed rows: `proposed-{EXACT_SOLVER}` (an exact allocator).\n\n" + text
            + f"\n\n{flagged} of {n} cells differ from the seed by more than 30% "
            "(marked **!**).\n")
    if FIXED_POINT_SOLVER in solvers:
        t2, n2, f2 = table(rows, FIXED_POINT_SOLVER, proposed_only=True)
        text += (f"\n### A separate comparison: the proposed VSC with `{FIXED_POINT_SOLVER}`\n\n"
                 f"The same seed rows from `proposed-{FIXED_POINT_SOLVER}` runs (projected "
                 "fixed-point iteration under its iteration cap; not counted above).\n\n"
                 + t2 + f"\n\n{f2} of {n2} cells differ from the seed by more than 30%.\n")
    if len(argv) > 1:
        Path(argv[1]).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
