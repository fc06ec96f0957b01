"""Overhead of our backends: each native solver through our Allocator vs its own API, directly.

Run: ``/work/venv/bin/python benchmarks/backend_overhead.py [--count 300] [--repeat 5]``.

On the same smooth seed-like 2x4 sequence (:func:`allocators.testing.seed_like_sequence`),
side by side in one run, per solver:

- ``direct``: the solver's own API as a careful user would call it: set up once, updated
  every call, with the same settings as our backend (imported from it), from plain writable
  numpy arrays. ``H = B'WvB + Wu`` and ``f = B'Wv v + Wu ud`` are formed in the loop by a
  small compiled function, as :class:`AllocationProblem` forms them (both paths pay it);
- ``ours``: ``alloc.allocate(p)`` on fresh problems (``H``/``f`` not yet cached), timed from
  outside: the base class, our update code, the residual check and the result included;
  problem validation (in the ``AllocationProblem`` constructor) is not (it happens when the
  problem is built, before any allocator sees it);
- ``qpsolvers``: the ``qpsolvers:<name>`` backend (``solve_problem`` per call, checked by
  us) for the same solver.

Per-call wall time, median over the sequence, best of ``--repeat`` passes (the machine is
shared). The ratio ``ours/direct`` is the target (<= 1.3); ``wrapped/direct`` is the cost of
the unified layer. ``ours`` includes the scaling and the certificate of issue 13; the direct
path runs OSQP with the same settings (polishing off, so it prints nothing).
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import sys
import time
from collections.abc import Callable

import clarabel
import daqp
import numpy as np
import osqp
import piqp
import quadprog
import scipy.sparse as sp
from numba import njit
from proxsuite import proxqp

from allocators import AllocationProblem, get
from allocators.clarabel_ import make_settings
from allocators.osqp_ import _NULL_WRITER, triu_pattern
from allocators.osqp_ import SETTINGS as OSQP_SETTINGS
from allocators.piqp_ import configure as piqp_configure
from allocators.proxqp_ import configure as proxqp_configure
from allocators.testing import seed_like_sequence

Raw = tuple[np.ndarray, ...]  # B, v, Wv, Wu, lb, ub, ud (writable copies)


@njit(cache=True)
def _hf_nb(B, v, wv, wu, ud, H, f):  # noqa: N803  (diagonal weights, as the sequence has)
    m, n = B.shape
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(m):
                s += B[k, i] * wv[k] * B[k, j]
            H[i, j] = s
        H[i, i] += wu[i]
        t = 0.0
        for k in range(m):
            t += B[k, i] * wv[k] * v[k]
        f[i] = t + wu[i] * ud[i]


def hf(B, v, Wv, Wu, ud):  # noqa: N803
    """H and f as a careful user would form them: compiled, like AllocationProblem's."""
    n = B.shape[1]
    H = np.empty((n, n))
    f = np.empty(n)
    _hf_nb(B, v, np.diagonal(Wv).copy(), np.diagonal(Wu).copy(), ud, H, f)
    return H, f


# --- direct drivers: each returns a per-problem solve function (state kept in a closure) --

def direct_osqp(first: Raw) -> Callable[[Raw], np.ndarray]:
    B, v, Wv, Wu, lb, ub, ud = first
    H, f = hf(B, v, Wv, Wu, ud)
    n = H.shape[0]
    P, r, c = triu_pattern(n)
    P.data[:] = H[r, c]
    s = osqp.OSQP()
    s.setup(P, -f, sp.identity(n, format="csc"), lb, ub, **OSQP_SETTINGS)
    started = [False]

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        if started[0]:
            s.update(Px=H[r, c], q=-f, l=lb, u=ub)
        started[0] = True
        return s.solve(raise_error=False).x

    return solve


def direct_clarabel(first: Raw) -> Callable[[Raw], np.ndarray]:
    B, v, Wv, Wu, lb, ub, ud = first
    H, f = hf(B, v, Wv, Wu, ud)
    n = H.shape[0]
    P, r, c = triu_pattern(n)
    P.data[:] = H[r, c]
    A = sp.vstack([sp.identity(n), -sp.identity(n)], format="csc")
    s = clarabel.DefaultSolver(P, -f, A, np.concatenate((ub, -lb)),
                               [clarabel.NonnegativeConeT(2 * n)], make_settings())
    started = [False]

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        if started[0]:
            s.update(P=H[r, c], q=-f, b=np.concatenate((ub, -lb)))
        started[0] = True
        return np.asarray(s.solve().x)

    return solve


def direct_proxqp(first: Raw) -> Callable[[Raw], np.ndarray]:
    B, v, Wv, Wu, lb, ub, ud = first
    H, f = hf(B, v, Wv, Wu, ud)
    qp = proxqp.dense.QP(H.shape[0], 0, 0, True)
    proxqp_configure(qp)
    qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
    qp.init(H, -f, None, None, None, None, None, lb, ub)
    started = [False]

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        if started[0]:
            qp.update(H=H, g=-f, l_box=lb, u_box=ub)
        started[0] = True
        qp.solve()
        return qp.results.x.copy()

    return solve


def direct_daqp(first: Raw) -> Callable[[Raw], np.ndarray]:
    B, v, Wv, Wu, lb, ub, ud = first
    H, f = hf(B, v, Wv, Wu, ud)
    n = H.shape[0]
    m = daqp.Model()
    A = np.zeros((0, n))
    sense = np.zeros(n, dtype=np.int32)
    m.setup(H, -f, A, ub, lb)
    started = [False]

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        if started[0]:
            m.update(H=H, f=-f, bupper=ub, blower=lb, sense=sense)
        started[0] = True
        return np.array(m.solve()[0])

    return solve


def direct_quadprog(first: Raw) -> Callable[[Raw], np.ndarray]:
    n = first[0].shape[1]
    C = np.hstack((np.eye(n), -np.eye(n)))

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        return quadprog.solve_qp(H, f, C, np.concatenate((lb, -ub)), 0)[0]

    return solve


def direct_piqp(first: Raw) -> Callable[[Raw], np.ndarray]:
    B, v, Wv, Wu, lb, ub, ud = first
    H, f = hf(B, v, Wv, Wu, ud)
    s = piqp.DenseSolver()
    piqp_configure(s)
    s.setup(H.T, -f, None, None, None, None, None, lb, ub)
    started = [False]

    def solve(raw: Raw) -> np.ndarray:
        B, v, Wv, Wu, lb, ub, ud = raw
        H, f = hf(B, v, Wv, Wu, ud)
        if started[0]:
            s.update(P=H.T, c=-f, x_l=lb, x_u=ub)
        started[0] = True
        s.solve()
        return s.result.x.copy()

    return solve


DIRECT = {
    "osqp": direct_osqp,
    "clarabel": direct_clarabel,
    "proxqp": direct_proxqp,
    "daqp": direct_daqp,
    "quadprog": direct_quadprog,
    "piqp": direct_piqp,
}


def raw_of(p: AllocationProblem) -> Raw:
    return tuple(np.array(a) for a in (p.B, p.v, p.Wv, p.Wu, p.lb, p.ub, p.ud))


def fresh(probs: list[AllocationProblem]) -> list[AllocationProblem]:
    """Copies whose H and f are not cached yet (the allocator pays for forming them)."""
    return [AllocationProblem(p.B, p.v, p.Wv, p.Wu, p.lb, p.ub, p.ud, p.context) for p in probs]


def time_direct(name: str, raws: list[Raw]) -> tuple[float, np.ndarray]:
    solve = DIRECT[name](raws[0])
    ts = np.empty(len(raws))
    xs = np.empty((len(raws), raws[0][0].shape[1]))
    saved = sys.stdout
    sys.stdout = _NULL_WRITER  # OSQP's messages; swapped once, outside the timing
    try:
        for i, raw in enumerate(raws):
            t0 = time.perf_counter_ns()
            xs[i] = solve(raw)
            ts[i] = time.perf_counter_ns() - t0
    finally:
        sys.stdout = saved
    return float(np.median(ts)) / 1e3, xs


def time_ours(factory: Callable[[], object], probs: list[AllocationProblem],
              swap_stdout: bool = False) -> tuple[float, np.ndarray]:
    alloc = factory()
    ps = fresh(probs)
    ts = np.empty(len(ps))
    xs = np.empty((len(ps), ps[0].n))
    saved = sys.stdout
    if swap_stdout:
        sys.stdout = _NULL_WRITER
    try:
        for i, p in enumerate(ps):
            t0 = time.perf_counter_ns()
            r = alloc.allocate(p)  # type: ignore[attr-defined]
            ts[i] = time.perf_counter_ns() - t0
            xs[i] = r.u
    finally:
        sys.stdout = saved
    return float(np.median(ts)) / 1e3, xs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solvers", default=",".join(DIRECT), help="comma-separated subset")
    args = ap.parse_args()
    names = [s for s in args.solvers.split(",") if s]
    unknown = sorted(set(names) - set(DIRECT))
    if unknown:
        ap.error(f"unknown solver(s) {', '.join(unknown)}; known: {', '.join(DIRECT)}")
    probs = seed_like_sequence(args.count, args.seed)
    raws = [raw_of(p) for p in probs]
    # warm every code path once (numba caches, imports)
    for name in names:
        time_direct(name, raws[:5])
        time_ours(get(name), probs[:5])
        time_ours(get(f"qpsolvers:{name}"), probs[:5])
    print(f"{args.count} seed-like problems, median per-call wall time [us], best of "
          f"{args.repeat} passes")
    print(f"{'solver':<18} {'direct':>8} {'ours':>8} {'ours/dir':>8} {'qpsolvers':>10} "
          f"{'wrap/dir':>8} {'max|u_ours-u_dir|':>18}  target (issue 13)")
    for name in names:
        d = o = w = np.inf
        du = 0.0
        for _ in range(args.repeat):  # interleaved passes: drift of the machine hits all
            td, xd = time_direct(name, raws)
            to, xo = time_ours(get(name), probs)
            tw, _ = time_ours(get(f"qpsolvers:{name}"), probs)
            d, o, w = min(d, td), min(o, to), min(w, tw)
            du = max(du, float(np.max(np.abs(np.clip(xd, [r[4] for r in raws],
                                                      [r[5] for r in raws]) - xo))))
        target = f"ours/dir <= 1.3: {'met' if o / d <= 1.3 else 'NOT met'}" if name == "daqp" else ""
        print(f"{name:<18} {d:8.2f} {o:8.2f} {o / d:8.2f} {w:10.1f} {w / d:8.1f} {du:18.1e}  {target}")


if __name__ == "__main__":
    main()
