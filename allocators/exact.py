"""``exact``: the reference optimum by enumerating active sets (n <= 8).

For a strictly convex box QP the optimum is the minimiser of the cost on its own face (the
set of variables at their bounds fixed there, the rest free). Every face is visited: the
free variables are solved from ``H_FF u_F = f_F - H_FA u_A`` by Cholesky; a face whose
minimiser lies inside the box is a candidate, and the candidate of least cost is the global
optimum (the global optimum is its own face's minimiser, and any candidate is feasible).
So no dual sign test is needed, and the answer is exact to the rounding of n x n solves.
3^n faces: 81 for the seed's four wheels.

Iterations: the number of faces visited (3^n). Flops: counted as it runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel_abi import (
    I_BODY,
    I_COLD,
    I_NS,
    ST_BAD_PROBLEM,
    ST_BAD_STATE,
    ST_NO_FACE,
    ST_OPTIMAL,
    ST_ZERO_DIV,
    KernelAllocator,
    _readcyclecounter,
    _stamp,
    clip_ud,
)
from .layout import unpack
from .linalg import all_finite, chol_solve_subset, form_hf, quad_value, reduced_rhs
from .problem import AllocationError, AllocationProblem, AllocationResult
from .registry import register

MAX_N = 8


@njit(cache=True)
def face_candidate(H, f, lb, ub, state, idx, rhs, x, L, u, tol):
    """The minimiser of the cost on one face (``state[i]``: 0 free, 1 at lb, 2 at ub) into
    ``u``, free variables clipped into the box. Returns (candidate, flops): candidate is False
    when the face's Cholesky fails or its minimiser leaves the box by more than ``tol``."""
    n = H.shape[0]
    fl = 0
    k = 0
    for i in range(n):
        if state[i] == 0:
            idx[k] = i
            k += 1
        elif state[i] == 1:
            u[i] = lb[i]
        else:
            u[i] = ub[i]
    if k > 0:
        fl += reduced_rhs(H, f, u, state, idx, k, rhs)
        ok, cf = chol_solve_subset(H, rhs, idx, k, L, x)
        fl += cf
        if not ok:
            return False, fl
        for a in range(k):
            i = idx[a]
            if x[a] < lb[i] - tol or x[a] > ub[i] + tol:
                return False, fl
        for a in range(k):
            i = idx[a]
            u[i] = min(max(x[a], lb[i]), ub[i])
    return True, fl


@njit(cache=True)
def _box_tol(lb, ub):
    scale = 0.0
    for i in range(lb.shape[0]):
        w = ub[i] - lb[i]
        if w > scale:
            scale = w
    return 1e-12 * max(scale, 1.0)


@njit(cache=True)
def exact_kernel(H, f, lb, ub, u_out):
    """Enumerate all 3^n faces; write the optimum into u_out. Returns (found, faces, flops)."""
    n = H.shape[0]
    fl = 0
    state = np.zeros(n, dtype=np.int64)  # 0 free, 1 at lb, 2 at ub
    idx = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    x = np.empty(n)
    L = np.empty((n, n))
    u = np.empty(n)
    best = np.inf
    found = False
    tol = _box_tol(lb, ub)
    total = 3**n
    for code in range(total):
        c = code
        skip = False
        for i in range(n):
            state[i] = c % 3
            c //= 3
            if state[i] == 2 and ub[i] == lb[i]:
                skip = True  # same face as "at lb"
        if skip:
            continue
        ok, cf = face_candidate(H, f, lb, ub, state, idx, rhs, x, L, u, tol)
        fl += cf
        if not ok:
            continue
        val, qf = quad_value(H, f, u)
        fl += qf
        if val < best:
            best = val
            found = True
            for i in range(n):
                u_out[i] = u[i]
    return found, total, fl


@njit(cache=True)
def exact_certified(H, f, lb, ub, guess, u_out):
    """The exact optimum, found from a guess: the face ``guess`` lies on (a variable within
    1e-9 of the box width of a bound is held there) is solved as :func:`exact_kernel` solves
    each face; if its minimiser is in the box and every held variable's multiplier has the
    sign of an optimum (``g = H u - f``: ``g_i >= 0`` at lb, ``<= 0`` at ub, no test where
    lb = ub), the KKT conditions hold, which for a strictly convex QP prove it the global
    optimum (the multipliers are tested without tolerance: a doubtful sign enumerates).
    Otherwise every face is enumerated (:func:`exact_kernel`). So the answer does not depend
    on who made the guess, only the time does: one n x n solve instead of 3^n when the guess
    is on the optimum's face. Returns (found, faces, flops) like :func:`exact_kernel`."""
    n = H.shape[0]
    state = np.zeros(n, dtype=np.int64)
    ok = True
    for i in range(n):
        w = ub[i] - lb[i]
        g = guess[i]
        if not np.isfinite(g):
            ok = False
        elif g <= lb[i] + 1e-9 * w:
            state[i] = 1
        elif g >= ub[i] - 1e-9 * w:
            state[i] = 2
    if ok:
        idx = np.empty(n, dtype=np.int64)
        rhs = np.empty(n)
        x = np.empty(n)
        L = np.empty((n, n))
        ok, fl = face_candidate(H, f, lb, ub, state, idx, rhs, x, L, u_out, _box_tol(lb, ub))
        if ok:
            for i in range(n):
                if state[i] == 0 or lb[i] == ub[i]:
                    continue
                gi = -f[i]
                for j in range(n):
                    gi += H[i, j] * u_out[j]
                if (state[i] == 1 and not gi >= 0.0) or (state[i] == 2 and not gi <= 0.0):
                    ok = False
                    break
            fl += 2 * n * n
        if ok:
            return True, 1, fl
    found, faces, fl2 = exact_kernel(H, f, lb, ub, u_out)
    return found, faces + 1, fl2


@njit(cache=True)
def exact_full(data, u_out):
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    found, faces, fl2 = exact_kernel(H, f, lb, ub, u_out)
    if found and not all_finite(u_out):
        found = False
    return found, faces, fl + fl2


@njit(cache=True)
def exact_rule(data, ctx, fs, is_, opts, u_out):
    """``exact``'s call (``kernel_abi``): no state. Codes: 0, 4 no finite feasible face
    minimiser, 6 n > MAX_N (the Python allocator raises AllocationError instead)."""
    t0 = _readcyclecounter()
    n = int(data[1])
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE, 0, 0
    if n > MAX_N:
        clip_ud(data, u_out)
        _stamp(is_, opts, t0)
        return ST_BAD_PROBLEM, 0, 0
    zero_div = False
    try:
        found, faces, fl = exact_full(data, u_out)
    except Exception:  # ZeroDivisionError
        found, faces, fl = False, 0, 0
        zero_div = True
    # not found: PD H in exact arithmetic; rounding can break it: reported, not hidden
    return face_rule_end(data, is_, opts, t0, u_out, zero_div, found, faces, fl)


@njit(cache=True)
def face_rule_end(data, is_, opts, t0, u_out, zero_div, found, faces, fl):
    """The end of a rule that solves by face enumeration (``exact``, ``wheel_select``), after
    its solve (``zero_div``: it raised ZeroDivisionError; ``found``: it found a finite face
    minimiser): with none, ``u_out`` is ud clipped into the box and the state cold; the
    compute time stamped. Returns (code, faces, flops): 0, 4 no face minimiser, or the
    ZeroDivisionError code."""
    st = ST_OPTIMAL
    if not found:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        st = ST_ZERO_DIV if zero_div else ST_NO_FACE
    _stamp(is_, opts, t0)
    return st, faces, fl


@register("exact")
class Exact(KernelAllocator):
    """Enumeration of active sets with a face-minimiser test: the reference optimum (n <= 8)."""

    description = "enumerate all 3^n active sets (n <= 8); the exact reference"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-9
    kernel_code = 9
    _rule = staticmethod(exact_rule)

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return 0, I_BODY

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        if p.n > MAX_N:
            raise AllocationError(f"exact: n = {p.n} > {MAX_N} variables is too many to enumerate")
        return super()._solve(p)


def solve_exact(p: AllocationProblem) -> np.ndarray:
    """The exact optimum of ``p`` (for checks and the harness's gap column)."""
    u = np.empty(p.n)
    found, _, _ = exact_full(p.data, u)
    if not found:
        raise AllocationError("exact: no feasible face minimiser (H not positive definite?)")
    return u
