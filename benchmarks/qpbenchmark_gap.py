"""What qpbenchmark's "success" means on the closed-loop allocation problems (issue 18).

qpbenchmark judges a solve by residuals (primal, dual, duality gap below the settings'
tolerances); this script solves the exported problems again exactly as qpbenchmark does
(``qpbenchmark.utils.time_solve_problem`` with the test set's solver settings) and measures
each answer's distance to the optimum, the relative objective gap to ``allocators.exact``
(:func:`allocators.checks.objective_gap`) of the recorded problem, unscaled where the export was
``--scaled``. Per solver and settings: qpbenchmark's success rate (from its own results file),
the median time qpbenchmark measured, and among its successes the largest gap and the share
with a gap above 1e-6.

    alloc-bench run --maneuver lane_change_dry --controller proposed --record-problems --out R
    alloc-bench export-qpbenchmark --from R T --sample 200 [--scaled]
    qpbenchmark T/alloc_closed_loop.py --results-path T/r.csv run --author NAME
    python benchmarks/qpbenchmark_gap.py --from R --test-set T [--settings default,high_accuracy]
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import json
from pathlib import Path

import numpy as np


def main() -> None:
    import pandas
    from qpbenchmark.benchmark import load_test_set
    from qpbenchmark.utils import time_solve_problem

    from allocators.checks import objective_gap
    from allocators.exact import solve_exact
    from allocators.scaling import Scaler
    from experiments.offline.qpbenchmark_export import TEST_SET_NAME, collect

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="src", required=True)
    ap.add_argument("--test-set", required=True)
    ap.add_argument("--settings", default="default,high_accuracy")
    args = ap.parse_args()
    dest = Path(args.test_set)
    scaled = "scaled (alloc-bench" in (dest / f"{TEST_SET_NAME}.py").read_text()
    recorded = {f"{label}_{step:06d}": p for label, step, p in collect(Path(args.src))}
    ts = load_test_set(str((dest / f"{TEST_SET_NAME}.py").resolve()))
    df = pandas.read_csv(dest / "r.csv")
    tol = ts.tolerances
    rows = []
    problems = list(ts)
    for settings in args.settings.split(","):
        t = tol[settings]
        for solver in sorted(set(df["solver"])):
            sub = df[(df["solver"] == solver) & (df["settings"] == settings)].set_index("problem")
            ok = (sub["found"].astype(bool) & (sub["primal_residual"] < t.primal)
                  & (sub["dual_residual"] < t.dual) & (sub["duality_gap"] < t.gap))
            gaps = []
            for prob in problems:
                if not bool(ok.get(prob.name, False)):
                    continue
                sol, _ = time_solve_problem(prob, solver, **ts.solver_settings[settings][solver])
                p = recorded[prob.name]
                x = np.asarray(sol.x, dtype=float)
                if scaled:
                    sc = Scaler()
                    sc(p)
                    x = sc.d * x
                gaps.append(objective_gap(p, np.clip(x, p.lb, p.ub), solve_exact(p)))
            g = np.array(gaps)
            rows.append({"settings": settings, "solver": solver,
                         "success_pct": 100.0 * float(ok.mean()),
                         "time_med_us": 1e6 * float(sub["runtime"].median()),
                         "gap_max": float(np.max(g)) if gaps else float("nan"),
                         "gap_gt_1e-6_pct": 100.0 * float(np.mean(g > 1e-6)) if gaps else float("nan")})
    print(f"{'settings':<14} {'solver':<9} {'success%':>8} {'t_med_us':>9} {'gap_max':>9} "
          f"{'gap>1e-6 %':>10}")
    for r in rows:
        print(f"{r['settings']:<14} {r['solver']:<9} {r['success_pct']:>8.1f} "
              f"{r['time_med_us']:>9.1f} {r['gap_max']:>9.1e} {r['gap_gt_1e-6_pct']:>10.1f}")
    print(f"{len(problems)} problems, {'scaled' if scaled else 'as recorded'}; gap = relative "
          "objective gap to allocators.exact among qpbenchmark's successes (answer clipped to "
          "the box)")
    (dest / "gap.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
