"""``active_set``: primal active-set weighted least squares, after Härkegård (2002).

Each iteration solves the equality-constrained problem on the current working set (the
variables fixed at a bound are held there, the rest are free) by a Cholesky solve of
``H_FF u_F = f_F - H_FA u_A``. If that point is feasible the method moves there and checks
the Lagrange multipliers of the fixed variables (``g = Hu - f``; at a lower bound ``g_i >= 0``,
at an upper bound ``g_i <= 0``): all of the right sign means optimal; otherwise the most
wrong-signed one (Jacobi-scaled, ``g_i / H_ii``) is released. If it is infeasible the method
steps as far as the box allows and fixes the blocking variable. For a strictly convex QP
this terminates at the exact optimum in finitely many iterations.

Iterations: equality-constrained subproblems solved (Härkegård's count). Warm start: the
working set and ``u`` of the previous call (``u`` clipped into the new box), so in a closed
loop most calls take one or two iterations. Flops are counted as it runs.
"""

from __future__ import annotations

from time import perf_counter_ns

import numpy as np
from numba import njit

from .base import Allocator
from .layout import unpack
from .linalg import all_finite, chol_solve_subset, form_hf_ws, reduced_rhs
from .problem import AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register


@njit(cache=True)
def active_set_kernel(H, f, lb, ub, u, W, max_iter):
    """Solve the box QP from the feasible start ``u`` with working set ``W`` (in/out).

    ``W[i]``: 0 free, -1 at lb, +1 at ub. Returns (status, iterations, flops) with status
    0 optimal, 1 iteration cap, 2 non-positive pivot.
    """
    n = H.shape[0]
    return active_set_ws(H, f, lb, ub, u, W, max_iter, np.empty(3 * n + n * n),
                         np.empty(n, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def active_set_ws(H, f, lb, ub, u, W, max_iter, ws, idx):
    """:func:`active_set_kernel` with caller-supplied workspace (3n + n^2 floats, n ints)."""
    n = H.shape[0]
    fl = 0
    width = 0.0
    for i in range(n):
        if lb[i] == ub[i]:
            W[i] = -1
        if W[i] == -1:
            u[i] = lb[i]
        elif W[i] == 1:
            u[i] = ub[i]
        else:
            u[i] = min(max(u[i], lb[i]), ub[i])
        w = ub[i] - lb[i]
        if w > width:
            width = w
    tol = 1e-12 * max(width, 1e-300)
    rhs = ws[:n]
    x = ws[n:2 * n]
    L = ws[3 * n:3 * n + n * n].reshape((n, n))
    for it in range(1, max_iter + 1):
        k = 0
        for i in range(n):
            if W[i] == 0:
                idx[k] = i
                k += 1
        feasible = True
        alpha = 1.0
        block = -1
        side = 0
        if k > 0:
            fl += reduced_rhs(H, f, u, W, idx, k, rhs)
            ok, cf = chol_solve_subset(H, rhs, idx, k, L, x)
            fl += cf
            if not ok:
                return 2, it, fl
            for a in range(k):
                i = idx[a]
                if x[a] < lb[i] - tol or x[a] > ub[i] + tol:
                    feasible = False
            if not feasible:
                for a in range(k):
                    i = idx[a]
                    p = x[a] - u[i]
                    fl += 1
                    if p < 0.0 and x[a] < lb[i] - tol:
                        s = (lb[i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, -1
                    elif p > 0.0 and x[a] > ub[i] + tol:
                        s = (ub[i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, 1
                if alpha < 0.0:
                    alpha = 0.0
                for a in range(k):
                    i = idx[a]
                    u[i] = u[i] + alpha * (x[a] - u[i])
                    fl += 3
                    u[i] = min(max(u[i], lb[i]), ub[i])
                W[block] = side
                u[block] = lb[block] if side == -1 else ub[block]
                continue
            for a in range(k):
                i = idx[a]
                u[i] = min(max(x[a], lb[i]), ub[i])
        # feasible face minimiser: check the multipliers of the fixed variables
        worst = -1
        worst_val = -1e-11 * max(width, 1e-300)
        for i in range(n):
            if W[i] != 0 and lb[i] < ub[i]:
                g = -f[i]
                for j in range(n):
                    g += H[i, j] * u[j]
                fl += 2 * n + 1
                lam = g / H[i, i] if W[i] == -1 else -g / H[i, i]
                fl += 1
                if lam < worst_val:
                    worst_val = lam
                    worst = i
        if worst < 0:
            return 0, it, fl
        W[worst] = 0
    return 1, max_iter, fl


@njit(cache=True)
def active_set_full(data, u, W, ws, max_iter):
    """Form H and f and solve; ``W`` holds the working set (n) then index scratch (n);
    ``ws`` is float scratch of at least workspace_size(m, n). No allocation.
    Status 3: the answer is not finite (reported as ``failed``)."""
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H = ws[:n * n].reshape((n, n))
    f = ws[n * n:n * n + n]
    k = n * n + n
    fl = form_hf_ws(data, H, f, ws[k:k + m * n + m])
    k += m * n + m
    st, it, fl2 = active_set_ws(H, f, lb, ub, u, W[:n], max_iter, ws[k:], W[n:])
    if not all_finite(u):
        st = 3
    return st, it, fl + fl2


def workspace_size(m: int, n: int) -> int:
    return n * n + n + m * n + m + 3 * n + n * n


@njit(cache=True, error_model="numpy")
def active_set_packed(data, W, ws):
    """:func:`active_set_full` with three arguments (each costs dispatch time): ``W`` holds
    the working set (n), index scratch (n) and ``max_iter`` (1); ``ws`` holds the warm-start
    ``u`` (n, in/out) then the scratch of :func:`workspace_size`. ``lb``/``ub`` are read by
    offset (no views of the other fields). Same status codes."""
    m = int(data[0])
    n = int(data[1])
    o = 4 + m * n + m + m * m + n * n + n  # layout: header, B, v, Wv, Wu, ud, then lb, ub
    lb = data[o:o + n]
    ub = data[o + n:o + 2 * n]
    u = ws[:n]
    H = ws[n:n + n * n].reshape((n, n))
    k = n + n * n
    f = ws[k:k + n]
    k += n
    fl = form_hf_ws(data, H, f, ws[k:k + m * n + m])
    k += m * n + m
    st, it, fl2 = active_set_ws(H, f, lb, ub, u, W[:n], W[2 * n], ws[k:], W[n:2 * n])
    if not all_finite(u):
        st = 3
    return st, it, fl + fl2


_STATUS = (Status.OPTIMAL, Status.MAX_ITER, Status.FAILED)


@register("active_set")
class ActiveSet(Allocator):
    """Primal active-set WLS (Härkegård), warm-started; exact in finitely many steps."""

    description = "primal active-set WLS (Härkegård), warm-started working set; exact"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-9
    finite_by_construction = True

    def __init__(self, max_iter: int = 100, warm_start: bool = True) -> None:
        super().__init__()
        if max_iter < 1:
            raise ValueError("active_set: max_iter must be >= 1")
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._W: np.ndarray | None = None
        self._ws: np.ndarray = np.empty(0)
        self._u: np.ndarray = np.empty(0)  # a view of the warm-start u in the workspace
        self._shape: tuple[int, ...] = ()

    def reset(self) -> None:
        self._W = None
        self._shape = ()

    def _start(self, p: AllocationProblem) -> tuple[np.ndarray, np.ndarray]:
        """Fresh working set and workspace (u = ud: the kernel clips it into the box)."""
        m, n = p.B.shape
        W = np.zeros(2 * n + 1, dtype=np.int64)
        W[2 * n] = self.max_iter
        ws = np.empty(n + workspace_size(m, n))
        ws[:n] = p.ud
        if self.warm_start:
            self._W, self._ws, self._shape, self._u = W, ws, p.B.shape, ws[:n]
        else:
            self._u = ws[:n]
        return W, ws

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        """:meth:`Allocator.allocate` in fewer steps (this is the per-call cost the closed
        loop pays most often): the same checks, timing, reset on failure and result."""
        if type(problem) is not AllocationProblem and not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        t0 = perf_counter_ns()
        W = self._W
        if W is None or not self.warm_start or self._shape != problem.B.shape:
            W, ws = self._start(problem)
        else:
            ws = self._ws
        # the kernel updates u (in ws) and W in place: the warm start of the next call
        st, it, fl = active_set_packed(problem.data, W, ws)
        if st < 2:
            return AllocationResult(self._u.copy(), _STATUS[st], it, fl, True, perf_counter_ns() - t0)
        self.reset()
        reason = "non-positive pivot" if st == 2 else "non-finite solution"
        return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED, it, fl,
                                True, perf_counter_ns() - t0, {"reason": reason})

    def _solve(self, p: AllocationProblem) -> AllocationResult:  # pragma: no cover - via allocate
        return self.allocate(p)
