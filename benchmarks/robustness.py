"""Robustness of every exact backend over the well-posed range (issue 13): the status table.

    python benchmarks/robustness.py [--count 300] [--seed 0] [--solver a,b,...] [--json]

Problems: :func:`allocators.generators.robustness_problems` (physical units, B 2e4-7e4 N per
unit slip, Wv = diag(1, 10..1000), Wu 1e3..1e7 I, boxes +-0.02..+-0.15, cond up to 1e8; one
in five well-scaled, B ~ 1, Wu ~ 1e-3), seeded. Each backend gets a fresh instance and solves
the problems in order through ``allocators.get(name)().allocate(p)`` as a new user would.

Per backend: the statuses, the worst relative objective gap to the ``exact`` reference over
every answer, the worst over the answers called ``optimal``, and how many ``optimal`` answers
are above 1e-6 (the issue's acceptance: none, and at least 99.5% optimal within 1e-6), and
how many answers were returned polished by :mod:`allocators.verify` (the solver's active set
right, its point not accurate enough) with the worst of the solvers' own gaps among them.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import collections
import json
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import allocators as A  # noqa: E402
from allocators.checks import objective_gap  # noqa: E402
from allocators.exact import solve_exact  # noqa: E402
from allocators.generators import robustness_problems  # noqa: E402

DEFAULT = ["exact", "active_set", "daqp", "quadprog", "osqp", "clarabel", "proxqp", "piqp",
           "cvxpy_wls"]


def measure(name: str, probs: list, refs: list) -> dict:
    alloc = A.get(name)()
    statuses: collections.Counter = collections.Counter()
    gap_all, gap_opt, bad_opt, good = 0.0, 0.0, 0, 0
    polished, raw_max = 0, 0.0
    reasons: collections.Counter = collections.Counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for p, ref in zip(probs, refs, strict=True):
            r = alloc.allocate(p)
            st = str(r.status)
            statuses[st] += 1
            g = objective_gap(p, r.u, ref) if np.all(np.isfinite(r.u)) else np.inf
            gap_all = max(gap_all, g)
            if r.extras.get("polished"):
                polished += 1
                raw_max = max(raw_max, float(r.extras["raw_gap"]))
            if st == "optimal":
                gap_opt = max(gap_opt, g)
                bad_opt += g > 1e-6
                good += g <= 1e-6
            else:
                reasons[str(r.extras.get("reason", ""))[:60]] += 1
    return {"backend": name, "statuses": dict(statuses), "gap_max": gap_all,
            "gap_max_optimal": gap_opt, "optimal_above_1e-6": int(bad_opt),
            "optimal_within_1e-6_rate": good / len(probs),
            "polished": polished, "raw_gap_max_polished": raw_max,
            "reasons": dict(reasons.most_common(3))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", default=",".join(DEFAULT))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    probs = robustness_problems(a.count, a.seed)
    refs = [solve_exact(p) for p in probs]
    names = [n for n in a.solver.split(",") if n]
    avail = set(A.available())
    rows = []
    for n in names:
        if n not in avail:
            print(f"{n}: not available (skipped)", file=sys.stderr)
            continue
        rows.append(measure(n, probs, refs))
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{a.count} problems (physical units, cond <= 1e8; 1 in 5 well-scaled), seed {a.seed}\n")
    print("| backend | statuses | worst gap (all) | worst gap (optimal) | optimal > 1e-6 "
          "| optimal within 1e-6 | polished (solver's own worst gap) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        st = ", ".join(f"{v} {k}" for k, v in sorted(r["statuses"].items(), key=lambda kv: -kv[1]))
        print(f"| {r['backend']} | {st} | {r['gap_max']:.1e} | {r['gap_max_optimal']:.1e} "
              f"| {r['optimal_above_1e-6']} | {r['optimal_within_1e-6_rate']:.1%} "
              f"| {r['polished']} ({r['raw_gap_max_polished']:.1e}) |")
    for r in rows:
        if r["reasons"]:
            print(f"  {r['backend']}: " + "; ".join(f"{v}x {k}" for k, v in r["reasons"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
