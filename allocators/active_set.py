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

Speed (issue 13): the kernel reads its buffers by offset (:func:`_box_qp`, :func:`_form_hf_at`,
inlined), the seed's 2 x 4 problem gets the same source with constant sizes (unrolled), and
the Python path skips numba's type dispatch (:data:`active_set_call`). All of it is tested
bit for bit against the array-view kernel it replaced (``tests/test_active_set_speed.py``).
"""

from __future__ import annotations

from time import perf_counter_ns

import numpy as np
from numba import njit, types

from .kernel_abi import (
    I_BODY,
    I_COLD,
    I_M,
    I_N,
    I_NS,
    N_OPTS,
    O_MAX_ITER,
    O_WARM,
    ST_BAD_STATE,
    ST_NONFINITE,
    KernelAllocator,
    _readcyclecounter,
    _stamp,
    clip_ud,
)
from .layout import field_offsets, unpack
from .linalg import all_finite, chol_solve_at, form_hf_ws
from .linalg import form_hf_at as _form_hf_at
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
    return _box_qp(n, np.ascontiguousarray(H).reshape(n * n), 0, f, 0, lb, 0, ub, 0, u, W, 0,
                   idx, 0, ws, 0, max_iter)


@njit(inline="always", error_model="numpy")
def _box_qp(n, H, oH, f, of, lb, olb, ub, oub, u, W, oW, idx, oI, ws, ows, max_iter):
    """The active-set iteration (module docstring) on flat buffers read by offset: ``H``
    row-major at ``H[oH:]``, ``f``, ``lb``, ``ub``, the working set ``W`` and the index
    scratch ``idx`` at their offsets, ``u`` at ``u[:n]``; ``ws[ows:]`` holds rhs (n), x (n),
    n unused, L (n^2). Inlined where it is called, so a caller that passes a constant ``n``
    (:func:`active_set_rule` on the 2 x 4 problem) gets loops the compiler unrolls; one
    source for every size. Returns (status, iterations, flops): 0 optimal, 1 iteration cap,
    2 non-positive pivot."""
    fl = 0
    width = 0.0
    for i in range(n):
        lbi = lb[olb + i]
        ubi = ub[oub + i]
        if lbi == ubi:
            W[oW + i] = -1
        if W[oW + i] == -1:
            u[i] = lbi
        elif W[oW + i] == 1:
            u[i] = ubi
        else:
            u[i] = min(max(u[i], lbi), ubi)
        w = ubi - lbi
        if w > width:
            width = w
    tol = 1e-12 * max(width, 1e-300)
    orhs = ows
    ox = ows + n
    oL = ows + 3 * n
    for it in range(1, max_iter + 1):
        k = 0
        for i in range(n):
            if W[oW + i] == 0:
                idx[oI + k] = i
                k += 1
        feasible = True
        alpha = 1.0
        block = -1
        side = 0
        if k > 0:
            # rhs = f_F - H_FA u_A (linalg.reduced_rhs)
            for a in range(k):
                i = idx[oI + a]
                t = f[of + i]
                for j in range(n):
                    if W[oW + j] != 0:
                        t -= H[oH + i * n + j] * u[j]
                        fl += 2
                ws[orhs + a] = t
            # H_FF x = rhs by Cholesky, L row-major n x n (linalg.chol_solve_subset)
            ok, cf = chol_solve_at(H, oH, n, idx, oI, k, ws, oL, ws, orhs, ws, ox)
            fl += cf
            if not ok:
                return 2, it, fl
            for a in range(k):
                i = idx[oI + a]
                if ws[ox + a] < lb[olb + i] - tol or ws[ox + a] > ub[oub + i] + tol:
                    feasible = False
            if not feasible:
                for a in range(k):
                    i = idx[oI + a]
                    xa = ws[ox + a]
                    p = xa - u[i]
                    fl += 1
                    if p < 0.0 and xa < lb[olb + i] - tol:
                        s = (lb[olb + i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, -1
                    elif p > 0.0 and xa > ub[oub + i] + tol:
                        s = (ub[oub + i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, 1
                if alpha < 0.0:
                    alpha = 0.0
                for a in range(k):
                    i = idx[oI + a]
                    u[i] = u[i] + alpha * (ws[ox + a] - u[i])
                    fl += 3
                    u[i] = min(max(u[i], lb[olb + i]), ub[oub + i])
                if block < 0:  # as an array view's index -1 would (no infeasible step lacks
                    block += n  # a blocking variable; kept so every input reads the same)
                W[oW + block] = side
                u[block] = lb[olb + block] if side == -1 else ub[oub + block]
                continue
            for a in range(k):
                i = idx[oI + a]
                u[i] = min(max(ws[ox + a], lb[olb + i]), ub[oub + i])
        # feasible face minimiser: check the multipliers of the fixed variables
        worst = -1
        worst_val = -1e-11 * max(width, 1e-300)
        for i in range(n):
            if W[oW + i] != 0 and lb[olb + i] < ub[oub + i]:
                g = -f[of + i]
                for j in range(n):
                    g += H[oH + i * n + j] * u[j]
                fl += 2 * n + 1
                hii = H[oH + i * n + i]
                lam = g / hii if W[oW + i] == -1 else -g / hii
                fl += 1
                if lam < worst_val:
                    worst_val = lam
                    worst = i
        if worst < 0:
            return 0, it, fl
        W[oW + worst] = 0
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
    return workspace_size_nb(m, n)


@njit(cache=True, error_model="numpy")
def active_set_rule(data, ctx, fs, is_, opts, u_out):
    """``active_set``'s call as ``kernel_abi`` defines it: warm start, solve, reset on failure.

    ``fs``: the warm-start ``u`` (n) then the scratch of :func:`workspace_size`; ``is_``: the
    common slots, then the working set (n) and index scratch (n); ``opts``: max_iter, warm.
    Codes: 0 optimal, 1 iteration cap, 2 non-positive pivot, 3 non-finite answer, 5 state too
    small. ``ctx`` is not read.

    The seed's 2 x 4 problem runs the same code with the sizes known to the compiler (its
    loops unrolled: about 2.5x faster here); the operations and their order are the same, so
    the answer is the same to the bit (``tests/test_active_set_speed.py``)."""
    t0 = _readcyclecounter()
    if data[0] == 2.0 and data[1] == 4.0:
        return _rule(data, 2, 4, fs, is_, opts, u_out, t0)
    return _rule(data, int(data[0]), int(data[1]), fs, is_, opts, u_out, t0)


@njit(cache=True, error_model="numpy")
def active_set_rule_any(data, ctx, fs, is_, opts, u_out):
    """:func:`active_set_rule` with the sizes read at run time for every problem (the 2 x 4
    problem too): the reference its specialised path is tested against."""
    t0 = _readcyclecounter()
    return _rule(data, int(data[0]), int(data[1]), fs, is_, opts, u_out, t0)


@njit(inline="always", error_model="numpy")
def _rule(data, m, n, fs, is_, opts, u_out, t0):
    """The body of :func:`active_set_rule` for an (m, n) problem (inlined: constant sizes
    propagate into :func:`_form_hf_at` and :func:`_box_qp`). Layout of ``fs``: u (n), H
    (n^2), f (n), form scratch (m n + m), active-set scratch (3n + n^2)."""
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE, 0, 0
    if fs.shape[0] < n + workspace_size_nb(m, n) or is_.shape[0] < I_BODY + 2 * n:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        _stamp(is_, opts, t0)
        return ST_BAD_STATE, 0, 0
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    if is_[I_COLD] != 0 or opts[O_WARM] == 0.0 or is_[I_M] != m or is_[I_N] != n:
        for i in range(n):  # cold start: u = ud (clipped by the kernel), empty working set
            fs[i] = data[oud + i]
            is_[I_BODY + i] = 0
        is_[I_M] = m
        is_[I_N] = n
        is_[I_COLD] = 0
    of = n + n * n
    osc = of + n
    fl = _form_hf_at(data, m, n, fs, n, of, osc)
    st, it, fl2 = _box_qp(n, fs, n, fs, of, data, olb, data, oub, fs, is_, I_BODY, is_,
                          I_BODY + n, fs, osc + m * n + m, int(opts[O_MAX_ITER]))
    if st < 2:
        for i in range(n):
            if not np.isfinite(fs[i]):
                st = ST_NONFINITE
    if st < 2:
        for i in range(n):
            u_out[i] = fs[i]
    else:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
    _stamp(is_, opts, t0)
    return st, it, fl + fl2


_NO_CTX = np.zeros(3)


@njit(cache=True)
def _active_set_call(data, buf, is_, u_out):
    """:func:`active_set_rule` for the Python path: ``buf`` = [opts | fs] (the instance's one
    buffer, ``KernelAllocator``), no ``ctx``, and the kernel's own time returned (two
    arguments and one array read fewer per call)."""
    st, it, fl = active_set_rule(data, _NO_CTX, buf[N_OPTS:], is_, buf[:N_OPTS], u_out)
    return st, it, fl, is_[I_NS]


#: the one specialisation the Python path calls: the problem's packed buffer (read-only, as
#: ``AllocationProblem`` owns it), the instance's float and int state, a fresh answer
_CALL_SIG = (types.Array(types.float64, 1, "C", readonly=True), types.float64[::1],
             types.int64[::1], types.float64[::1])


def _first_call(data: np.ndarray, buf: np.ndarray, is_: np.ndarray, u_out: np.ndarray
                ) -> tuple[int, int, int, int]:
    """Load (or compile) the one specialisation :data:`_CALL_SIG` of :func:`_active_set_call`
    and rebind :data:`active_set_call` to its entry point; then call it."""
    global active_set_call
    active_set_call = _active_set_call.compile(_CALL_SIG)
    return active_set_call(data, buf, is_, u_out)


#: :func:`_active_set_call` through its compiled entry point, without numba's type dispatch
#: (about 0.1-0.4 us per call here, most of it typing the read-only ``data``, which misses
#: the dispatcher's fast path for writeable arrays). The entry point unboxes the arguments
#: as :data:`_CALL_SIG` says without checking their types: callers pass a 1-D float64
#: C-ordered ``data`` (the buffer an ``AllocationProblem`` builds; :meth:`ActiveSet.allocate`
#: checks the rank, an itemsize other than 8 is a ``TypeError``), the instance's own ``buf``
#: and ``is_`` and a fresh ``u_out = np.empty(n)``. Until the first call: :func:`_first_call`.
active_set_call = _first_call


@njit(cache=True)
def workspace_size_nb(m, n):
    return n * n + n + m * n + m + 3 * n + n * n


@register("active_set")
class ActiveSet(KernelAllocator):
    """Primal active-set WLS (Härkegård), warm-started; exact in finitely many steps."""

    description = "primal active-set WLS (Härkegård), warm-started working set; exact"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-9
    kernel_code = 0
    _rule = staticmethod(active_set_rule)

    def __init__(self, max_iter: int = 100, warm_start: bool = True) -> None:
        super().__init__()
        if max_iter < 1:
            raise ValueError("active_set: max_iter must be >= 1")
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._opts[O_MAX_ITER] = self.max_iter
        self._opts[O_WARM] = float(self.warm_start)

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return n + workspace_size(m, n), I_BODY + 2 * n

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        """:meth:`Allocator.allocate` in fewer steps (this is the per-call cost the closed
        loop pays most often): the same checks, rule (:func:`active_set_rule`, the one
        ``kernels.solve_kernel`` calls), timing, reset on failure and result; the rule is
        called through its compiled entry point (:data:`active_set_call`), which trusts the
        argument types, hence the rank check on ``problem.data``."""
        if type(problem) is not AllocationProblem and not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        data = problem.data
        if data.ndim != 1:  # the entry point would read a larger array header out of bounds
            raise AllocationError("problem.data: expected the packed 1-D buffer")
        t0 = perf_counter_ns()
        u = _empty(self._n)
        st, it, fl, ns = active_set_call(data, self._buf, self._is, u)
        if st < 2:
            t1 = perf_counter_ns()
            r = _new(AllocationResult)  # the dataclass's fields, without its __init__ call
            r.u = u
            r.status = _OPTIMAL if st == 0 else _MAX_ITER
            r.iterations = it
            r.flops = fl
            r.flops_exact = True
            r.solve_ns = t1 - t0
            r.extras = {}
            r.compute_ns = ns
            return r
        return self._failed(problem, u, st, it, fl, t0)

    def _solve(self, p: AllocationProblem) -> AllocationResult:  # pragma: no cover - via allocate
        return self.allocate(p)


_new = object.__new__
_empty = np.empty
_OPTIMAL, _MAX_ITER = Status.OPTIMAL, Status.MAX_ITER
