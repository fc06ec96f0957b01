"""Allocator speed on the smooth seed-like sequence (issues 2, 13): median/p99 solve time,
iterations, flops, and the gap to ``exact``; DAQP's native API measured in the same run; the
fixed-point variants against issue 13's goal (median iterations <= 30, gap <= 1e-6 on every
call, median time within 2x of ``active_set``).

    python benchmarks/alloc_speed.py [--count 2000] [--repeat 5] [--json]

Times are per call from Python (``Allocator.allocate``, problem already built), the best of
``--repeat`` passes over the sequence per call index (removes scheduler noise on a shared
machine), the passes of all rows and of DAQP interleaved so that the ratios printed compare
rows measured under the same load; compare ratios, not absolute numbers, across machines.
Issue 13's ``active_set`` targets are printed beside the figures: median <= 1.5 us per call,
<= 0.5x DAQP's native ``daqp.solve``.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import allocators as A  # noqa: E402
from allocators.checks import objective_gap  # noqa: E402
from allocators.exact import solve_exact  # noqa: E402
from allocators.testing import seed_like_sequence  # noqa: E402

#: issue 13's speed targets for active_set: median per call from Python [us], and its ratio
#: to DAQP's native API measured in the same run
TARGET_US, TARGET_RATIO = 1.5, 0.5

DEFAULT = ["exact", "active_set", "fixed_point", "fixed_point_seed", "fixed_point_jacobi",
           "fixed_point_fista", "fixed_point_anderson", "fixed_point_newton", "pinv_clip", "cgi"]


def _allocator_pass(name: str, probs, best: np.ndarray) -> list:
    """One timed pass of a fresh instance over the sequence (compiled and set up outside the
    timing); ``best`` keeps the fastest time per call index."""
    alloc = A.get(name)()
    alloc.allocate(probs[0])
    alloc.reset()
    res = []
    for i, p in enumerate(probs):
        t0 = time.perf_counter_ns()
        r = alloc.allocate(p)
        t1 = time.perf_counter_ns()
        if t1 - t0 < best[i]:
            best[i] = t1 - t0
        res.append(r)
    return res


def _allocator_row(name: str, probs, best: np.ndarray, results: list) -> dict:
    gaps = np.array([objective_gap(p, r.u, solve_exact(p)) for p, r in zip(probs, results, strict=True)])
    its = np.array([r.iterations for r in results])
    fl = np.array([r.flops for r in results])
    st = [str(r.status) for r in results]
    comp = np.array([r.compute_ns for r in results], dtype=float)
    return {
        "compute_median_us": float(np.median(comp) / 1e3) if np.all(comp >= 0) else float("nan"),
        "allocator": name,
        "median_us": float(np.median(best) / 1e3),
        "p99_us": float(np.percentile(best, 99) / 1e3),
        "iter_median": float(np.median(its)),
        "iter_max": int(its.max()),
        "flops_median": float(np.median(fl)),
        "flops_exact": bool(results[0].flops_exact),
        "gap_median": float(np.median(gaps)),
        "gap_max": float(gaps.max()),
        "optimal_rate": st.count("optimal") / len(st),
        "max_iter_rate": st.count("max_iter") / len(st),
    }


def _daqp_data(probs) -> list | None:
    try:
        import daqp  # noqa: F401
    except ImportError:
        return None
    return [(np.ascontiguousarray(p.H), np.ascontiguousarray(-p.f), np.zeros((0, p.n)),
             p.ub.copy(), p.lb.copy(), np.zeros(p.n, dtype=np.int32)) for p in probs]


def _daqp_pass(data: list, best: np.ndarray) -> list:
    import daqp

    xs = []
    for i, (H, f, Am, bu, bl, sense) in enumerate(data):
        t0 = time.perf_counter_ns()
        x, fval, flag, info = daqp.solve(H, f, Am, bu, bl, sense)
        t1 = time.perf_counter_ns()
        if t1 - t0 < best[i]:
            best[i] = t1 - t0
        xs.append(np.asarray(x))
    return xs


def measure(names: list[str], probs, repeat: int) -> tuple[list[dict], dict | None]:
    """Every row and DAQP's native API, ``repeat`` passes each, the passes interleaved (pass 1
    of every row, then pass 2, ...): on a shared machine whose load drifts, the rows compared
    in one run (active_set against DAQP, the fixed-point variants against active_set) see the
    same load."""
    best = {n: np.full(len(probs), np.inf) for n in names}
    results: dict[str, list] = {}
    data = _daqp_data(probs)
    best_d = np.full(len(probs), np.inf)
    xs: list = []
    for _ in range(repeat):
        for n in names:
            results[n] = _allocator_pass(n, probs, best[n])
        if data is not None:
            xs = _daqp_pass(data, best_d)
    rows = [_allocator_row(n, probs, best[n], results[n]) for n in names]
    if data is None:
        return rows, None
    gaps = np.array([objective_gap(p, x, solve_exact(p)) for p, x in zip(probs, xs, strict=True)])
    d = {"allocator": "daqp (native daqp.solve, H and f given)", "median_us": float(np.median(best_d) / 1e3),
         "p99_us": float(np.percentile(best_d, 99) / 1e3), "gap_median": float(np.median(gaps)),
         "gap_max": float(gaps.max())}
    return rows, d


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--solver", default=",".join(DEFAULT))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    probs = seed_like_sequence(a.count, seed=0)
    load0 = os.getloadavg()[0]
    rows, d = measure(a.solver.split(","), probs, a.repeat)
    load1 = os.getloadavg()[0]
    if a.json:
        print(json.dumps({"rows": rows, "daqp_native": d, "load_average": [load0, load1],
                          "targets": {"active_set_median_us": TARGET_US,
                                      "active_set_over_daqp": TARGET_RATIO}}, indent=2))
        return 0
    print(f"{a.count} problems of the smooth seed-like sequence, best of {a.repeat} per call (passes "
          f"of every row interleaved); load average {load0:.1f} before, {load1:.1f} after on "
          f"{os.cpu_count()} CPUs\n")
    print("med us: per call from Python (Allocator.allocate); own us: the allocator's own compute "
          "time (AllocationResult.compute_ns, last pass; nan where none)\n")
    print(f"{'allocator':<18}{'med us':>8}{'own us':>8}{'p99 us':>8}{'it med':>7}{'it max':>7}{'flops med':>11}"
          f"{'gap med':>10}{'gap max':>10}{'max_iter':>9}")
    for r in rows:
        fl = f"{r['flops_median']:.0f}" + ("" if r["flops_exact"] else "~")
        print(f"{r['allocator']:<18}{r['median_us']:>8.2f}{r['compute_median_us']:>8.2f}{r['p99_us']:>8.2f}{r['iter_median']:>7.0f}"
              f"{r['iter_max']:>7d}{fl:>11}{r['gap_median']:>10.1e}{r['gap_max']:>10.1e}"
              f"{r['max_iter_rate']:>9.1%}")
    if d:
        print(f"{d['allocator']:<18}: median {d['median_us']:.2f} us, p99 {d['p99_us']:.2f} us, "
              f"gap max {d['gap_max']:.1e}")
    act = next((r for r in rows if r["allocator"] == "active_set"), None)
    if act:
        med = act["median_us"]
        print(f"\nactive_set median {med:.3f} us per call (issue 13 target <= {TARGET_US} us: "
              f"{'met' if med <= TARGET_US else 'NOT met'}; its kernel's own time "
              f"{act['compute_median_us']:.2f} us)")
        if d:
            ratio = med / d["median_us"]
            print(f"active_set / daqp native {ratio:.3f} (issue 13 target <= {TARGET_RATIO}: "
                  f"{'met' if ratio <= TARGET_RATIO else 'NOT met'})")
        for r in rows:
            if r["allocator"].startswith("fixed_point_") and r["allocator"] != "fixed_point_seed":
                goal = (r["iter_median"] <= 30 and r["gap_max"] <= 1e-6
                        and r["median_us"] <= 2 * med)
                print(f"{r['allocator']}: {r['median_us'] / med:.2f}x active_set's "
                      f"median time, {r['iter_median']:.0f} iterations median, gap max "
                      f"{r['gap_max']:.1e}: issue 13 goal {'met' if goal else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
