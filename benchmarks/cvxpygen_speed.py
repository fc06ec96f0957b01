"""Speed of the cvxpygen backends (issue 18): the generated C call alone and the whole
``allocate`` from Python (scaling, the ctypes call, unscaling, certificate), beside
``active_set`` and the ``osqp`` backend, on the seed-like sequence, in one run.

    python benchmarks/cvxpygen_speed.py [--count 300] [--repeat 5]

"C call" is ``alloc_solve(buf)`` through ctypes on the last problem's parameters, repeated
(so it includes about 0.3-0.5 us of ctypes dispatch); "allocate" is the median over the
sequence of ``AllocationResult.solve_ns``. Ratios are to ``active_set``'s allocate in the
same run. Needs ``alloc-bench[codegen]`` and a C compiler.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import time

import numpy as np

from allocators import available, get
from allocators.testing import seed_like_sequence


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    seq = seed_like_sequence(args.count, 0)
    names = ["active_set", "osqp", "cvxpygen_qocogen", "cvxpygen_osqp"]
    missing = [n for n in names if n not in available()]
    if missing:
        raise SystemExit(f"not available: {', '.join(missing)} (pip install 'alloc-bench[codegen]')")
    rows = []
    for name in names:
        alloc = get(name)()
        alloc.allocate(seq[0])  # builds or loads the generated code, JIT, set-up
        alloc.reset()
        med = []
        for _ in range(args.repeat):
            res = [alloc.allocate(p) for p in seq]
            med.append(np.median([r.solve_ns for r in res]) / 1e3)
        c_us = float("nan")
        if name.startswith("cvxpygen"):
            k = 20000
            t0 = time.perf_counter_ns()
            for _ in range(k):
                alloc._lib.fn(alloc._ptr)
            c_us = (time.perf_counter_ns() - t0) / k / 1e3
        its = np.median([r.iterations for r in res])
        ok = sum(str(r.status) == "optimal" for r in res)
        pol = sum(bool(r.extras.get("polished")) for r in res)
        rows.append((name, min(med), c_us, its, ok, pol))
    base = rows[0][1]
    print(f"{'allocator':<18} {'allocate_us':>11} {'x active_set':>12} {'C_call_us':>9} "
          f"{'it_med':>6} {'optimal':>8} {'polished':>8}")
    for name, t, c, its, ok, pol in rows:
        cs = f"{c:.1f}" if c == c else "-"
        print(f"{name:<18} {t:>11.1f} {t / base:>12.1f} {cs:>9} {its:>6g} "
              f"{ok:>4}/{len(seq):<3} {pol:>8}")
    print(f"{len(seq)} seed-like problems; allocate = median solve_ns (best of {args.repeat}); "
          "C call = ctypes call of the generated solver alone")


if __name__ == "__main__":
    main()
