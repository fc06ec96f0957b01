"""Turn a raw external-solver answer into an :class:`AllocationResult`, after a certificate.

Every external backend (``osqp``, ``clarabel``, ``proxqp``, ``daqp``, ``quadprog``, ``piqp``,
``qpsolvers:*``, ``cvxpy_wls``) solves a scaled copy of the problem (:mod:`allocators.scaling`),
unscales the answer and ends its ``_solve`` with :func:`finish`, so they all read the same way
and none of them trusts the solver's status:

1. no answer or a non-finite one: ``failed`` (reason names the solver's status);
2. the raw bound violation ``max(lb - u, u - ub, 0)`` must be ``<= tol * max(1, width)``
   (``width`` the widest box side), else ``failed``; within it, ``u`` is clipped into the box
   (the raw violation is kept in ``extras["raw_bound_violation"]``), so every result we
   return satisfies the bounds exactly (``bound_tol = 0`` for every backend);
3. the certificate (:func:`certify`): the active set is read off the answer (a component at a
   bound whose gradient pushes it outward), and from there the primal active-set method of
   :mod:`allocators.active_set` finds the KKT point (one reduced KKT solve when the guess is
   right: a polish; a few more when it is not). That point is accepted as the optimum only if
   it satisfies KKT to rounding (free components: ``|g_i| <= 1e-10 (|H||u| + |f|)_i``; fixed
   ones: multipliers of the right sign, which the active-set method requires to stop). The
   answer is ``optimal`` only if its relative objective gap to that point, computed from the
   exact quadratic identity ``J(u) - J(u*) = g*'(u - u*) + 1/2 (u-u*)'H(u-u*)`` and divided by
   ``J(u*)`` (the full Eq 91 cost, floored as in :func:`allocators.checks.objective_gap`), is at
   most :data:`GAP_TOL`. Otherwise ``failed`` (``max_iter`` when the solver hit its cap), with
   the gap in the reason. Unlike a residual, the gap is a distance to the optimum in the only
   units that matter, and it cannot be small along a weak direction of H while ``u`` is far off;
4. a polish: when the gap is above :data:`GAP_TOL` but the answer's active set was right (the
   certificate reached its KKT point in one reduced solve, no active-set change), the
   certified KKT point itself is returned as ``optimal`` with ``extras["polished"] = True``
   and the solver's own gap in ``extras["raw_gap"]`` (OSQP polishes the same way; ours also
   runs when OSQP's declines, and for every backend). A wrong active set is never polished
   into an answer: the solver must have found the optimum's face;
5. the solver's own status does not decide ``optimal``: a certified answer is optimal even if
   the solver said "almost solved" or "maximum iterations" (``extras["solver_status"]`` keeps
   what it said); an uncertified one is not, whatever the solver said.

The checks run in one small numba kernel because numpy's per-call overhead would be
comparable to the fastest solvers' solve time. On failure the full
:func:`allocators.checks.residuals` (stationarity, complementarity) go into the reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from .active_set import active_set_ws
from .checks import residuals
from .flops import qp_estimate
from .layout import box
from .linalg import cost_packed
from .problem import AllocationProblem, AllocationResult, Status

#: Acceptance tolerance of the raw bound violation, in units of ``u`` times ``max(1, box width)``.
DEFAULT_TOL = 1e-7
#: Largest relative objective gap to the certified KKT point for ``optimal``: the conformance
#: suite's exactness on seed-like problems (1e-9), well inside the issue's 1e-6; answers
#: further off with the right active set are polished (step 4), the rest fail.
GAP_TOL = 1e-9
#: Relative stationarity a KKT point must meet on its free components ("to rounding").
KKT_RTOL = 1e-10
#: Active-set iterations the certificate may take from the answer's active set.
CERT_MAX_ITER = 50

#: Active-set iterations from the answer's active set within which its polished point is
#: returned (1: the answer's active set was right; 2: one bound to add or release).
POLISH_MAX_ITER = 2

def ns_of(seconds: object) -> int:
    """A solver's reported time [s] as ``AllocationResult.compute_ns`` (-1 when it gives none)."""
    try:
        s = float(seconds)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return -1
    return int(s * 1e9) if 0.0 <= s < 1e6 else -1  # NaN fails both comparisons


# certify codes
CERTIFIED, GAP_TOO_LARGE, NOT_FINITE, NO_KKT_POINT = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def certify(data, H, f, u, gap_tol, u_star):  # noqa: N803
    """Clip ``u`` into the box in place and certify it (module docstring, step 3).

    Returns (code, raw bound violation, relative gap, box width, certificate iterations);
    ``u_star`` receives the KKT point. Codes: 0 certified, 1 gap above ``gap_tol``, 2 ``u``
    not finite, 3 no KKT point found to rounding (the certificate itself failed).
    """
    m, n, ud, lb, ub = box(data)
    for i in range(n):
        if not np.isfinite(u[i]):
            return NOT_FINITE, np.nan, np.nan, 0.0, 0
    bv = 0.0
    width = 0.0
    for i in range(n):
        if lb[i] - u[i] > bv:
            bv = lb[i] - u[i]
        if u[i] - ub[i] > bv:
            bv = u[i] - ub[i]
        u[i] = min(max(u[i], lb[i]), ub[i])
        if ub[i] - lb[i] > width:
            width = ub[i] - lb[i]
    # the answer's active set
    W = np.zeros(2 * n, dtype=np.int64)
    ws = np.empty(3 * n + n * n)
    for i in range(n):
        g = -f[i]
        for j in range(n):
            g += H[i, j] * u[j]
        # near a bound (to 1e-5 of its side) with the gradient outward, or a Jacobi step that
        # leaves the box (an interior-point answer sits strictly inside its active bounds)
        at = 1e-5 * (ub[i] - lb[i])
        step = u[i] - g / H[i, i]
        if (u[i] - lb[i] <= at and g >= 0.0) or (step <= lb[i] and g > 0.0):
            W[i] = -1
        elif (ub[i] - u[i] <= at and g <= 0.0) or (step >= ub[i] and g < 0.0):
            W[i] = 1
        u_star[i] = u[i]
    st, it, _ = active_set_ws(H, f, lb, ub, u_star, W[:n], CERT_MAX_ITER, ws, W[n:])
    if st != 0:
        return NO_KKT_POINT, bv, np.nan, width, it
    # KKT to rounding on the free components (the active-set stop already holds the signs)
    for i in range(n):
        if W[i] == 0:
            g = -f[i]
            a = abs(f[i])
            for j in range(n):
                g += H[i, j] * u_star[j]
                a += abs(H[i, j] * u_star[j])
            if abs(g) > KKT_RTOL * a:
                return NO_KKT_POINT, bv, np.nan, width, it
        if not np.isfinite(u_star[i]):
            return NO_KKT_POINT, bv, np.nan, width, it
    diff = 0.0
    for i in range(n):
        g = -f[i]
        he = 0.0
        for j in range(n):
            g += H[i, j] * u_star[j]
            he += H[i, j] * (u[j] - u_star[j])
        e = u[i] - u_star[i]
        diff += e * (g + 0.5 * he)
    j_star = cost_packed(data, u_star, 0)
    floor = max(1e-12 * cost_packed(data, u_star, 1), 1e-300)
    gap = diff / max(j_star, floor)
    if not np.isfinite(gap):
        return NO_KKT_POINT, bv, gap, width, it
    return (CERTIFIED if gap <= gap_tol else GAP_TOO_LARGE), bv, gap, width, it


@njit(cache=True, error_model="numpy")
def certify_scaled(data, buf, x, out, gap_tol):
    """Unscale a solver's answer ``x`` (``u = d x``, ``d`` and the unscaled ``H``, ``f`` from a
    :class:`allocators.scaling.Scaler` buffer) into ``out[:n]`` and :func:`certify` it, with
    the KKT point in ``out[n:2n]``. One compiled call."""
    n = int(data[1])
    nn = n * n
    d = buf[nn + 4 * n:nn + 5 * n]
    k = nn + 5 * n
    H = buf[k:k + nn].reshape((n, n))
    f = buf[k + nn:k + nn + n]
    u = out[:n]
    for i in range(n):
        u[i] = d[i] * x[i]
    return certify(data, H, f, u, gap_tol, out[n:2 * n])


def finish(
    p: AllocationProblem,
    u_raw: Any,
    solver_ok: bool,
    solver_status: str,
    iterations: int,
    flops: int,
    tol: float = DEFAULT_TOL,
    max_iter_hit: bool = False,
    extras: dict[str, Any] | None = None,
    gap_tol: float = GAP_TOL,
) -> AllocationResult:
    """Check ``u_raw`` (in the caller's units) for ``p`` and build the result (module docstring)."""
    ex: dict[str, Any] = {} if extras is None else extras
    ex["solver_status"] = solver_status
    n = p.n
    if u_raw is None or len(u_raw) != n:
        return _no_solution(p, solver_status, iterations, flops, max_iter_hit, ex)
    u = np.array(u_raw, dtype=np.float64)  # a copy: solvers may hand out their workspace
    u_star = np.empty(n)
    code, bv, gap, width, cert_it = certify(p.data, p.H, p.f, u, gap_tol, u_star)
    return _result(p, u, u_star, code, bv, gap, width, cert_it, solver_status, iterations, flops,
                   tol, max_iter_hit, ex, gap_tol)


def finish_scaled(
    p: AllocationProblem,
    sc: Any,
    x: Any,
    solver_ok: bool,
    solver_status: str,
    iterations: int,
    flops: int,
    tol: float = DEFAULT_TOL,
    max_iter_hit: bool = False,
    extras: dict[str, Any] | None = None,
    gap_tol: float = GAP_TOL,
) -> AllocationResult:
    """:func:`finish` for an answer ``x`` in the scaled variables of the
    :class:`~allocators.scaling.Scaler` ``sc`` (unscaled and certified in one compiled call)."""
    n = sc.n
    if x is None:
        xa = None
    else:
        xa = x if type(x) is np.ndarray and x.dtype == np.float64 else np.asarray(x, dtype=np.float64)
        if xa.ndim != 1 or xa.shape[0] != n:
            xa = None
    if xa is None:
        ex: dict[str, Any] = {} if extras is None else extras
        ex["solver_status"] = solver_status
        return _no_solution(p, solver_status, iterations, flops, max_iter_hit, ex)
    out = np.empty(2 * n)
    code, bv, gap, width, cert_it = certify_scaled(p.data, sc.buf, xa, out, gap_tol)
    return scaled_result(p, out, code, bv, gap, width, cert_it, solver_status, iterations, flops,
                         tol, max_iter_hit, extras, gap_tol)


def scaled_result(p: AllocationProblem, out: np.ndarray, code: int, bv: float, gap: float,
                  width: float, cert_it: int, solver_status: str, iterations: int, flops: int,
                  tol: float = DEFAULT_TOL, max_iter_hit: bool = False,
                  extras: dict[str, Any] | None = None,
                  gap_tol: float = GAP_TOL) -> AllocationResult:
    """The result of :func:`certify_scaled`'s outputs (``out`` = [u, KKT point], the code and
    its figures), for a backend that ran the certificate in its own compiled call."""
    n = p.n
    if code == CERTIFIED and bv <= tol * (width if width > 1.0 else 1.0):
        # the common case, in as few Python steps as possible
        ex = {} if extras is None else extras
        ex["solver_status"] = solver_status
        ex["raw_bound_violation"] = bv
        ex["certified_gap"] = gap
        return AllocationResult(out[:n], Status.OPTIMAL, iterations, flops, False, 0, ex)
    ex = {} if extras is None else extras
    ex["solver_status"] = solver_status
    return _result(p, out[:n], out[n:], code, bv, gap, width, cert_it, solver_status, iterations,
                   flops, tol, max_iter_hit, ex, gap_tol)


def _no_solution(p: AllocationProblem, solver_status: str, iterations: int, flops: int,
                 max_iter_hit: bool, ex: dict[str, Any]) -> AllocationResult:
    """The result when the solver gave no answer of the problem's size: ``ud`` clipped into
    the box, ``failed`` (``max_iter`` when the solver hit its cap)."""
    ex["reason"] = f"solver returned no solution (status {solver_status})"
    status = Status.MAX_ITER if max_iter_hit else Status.FAILED
    return AllocationResult(np.clip(p.ud, p.lb, p.ub), status, iterations, flops, False,
                            extras=ex)


def _result(p: AllocationProblem, u: np.ndarray, u_star: np.ndarray, code: int, bv: float,
            gap: float, width: float, cert_it: int, solver_status: str, iterations: int,
            flops: int, tol: float, max_iter_hit: bool, ex: dict[str, Any],
            gap_tol: float) -> AllocationResult:
    if code == NOT_FINITE:
        ex["reason"] = f"solver returned a non-finite solution (status {solver_status})"
        return AllocationResult(np.clip(p.ud, p.lb, p.ub), Status.FAILED, iterations, flops,
                                False, extras=ex)
    ex["raw_bound_violation"] = bv
    ex["certified_gap"] = gap
    scale = tol if width <= 1.0 else tol * width
    if bv > scale:
        ex["reason"] = f"bound violation {bv:.3e} > {scale:.1e} (solver status {solver_status})"
        return AllocationResult(u, Status.FAILED, iterations, flops, False, extras=ex)
    if code == CERTIFIED:
        return AllocationResult(u, Status.OPTIMAL, iterations, flops, False, extras=ex)
    if code == GAP_TOO_LARGE and cert_it <= POLISH_MAX_ITER:
        # the answer's active set was right or one change from it (a reduced KKT solve or
        # two reached a KKT point): the polished point is the optimum, certified; the
        # solver's own gap is kept
        ex["polished"] = True
        ex["raw_gap"] = gap
        ex["certified_gap"] = 0.0
        return AllocationResult(u_star, Status.OPTIMAL, iterations, flops, False, extras=ex)
    r = residuals(p, u)
    detail = (f"stationarity {r.stationarity:.2e}, complementarity {r.complementarity:.2e}, "
              f"solver status {solver_status!r}")
    if code == NO_KKT_POINT:
        ex["reason"] = f"certificate failed: no KKT point to rounding near the answer ({detail})"
        return AllocationResult(u, Status.FAILED, iterations, flops, False, extras=ex)
    ex["reason"] = f"relative objective gap {gap:.3e} > {gap_tol:.1e} to the certified optimum ({detail})"
    status = Status.MAX_ITER if max_iter_hit else Status.FAILED
    return AllocationResult(u, status, iterations, flops, False, extras=ex)


class FlopModel:
    """``flops.qp_estimate`` as ``setup + iterations * per_iteration``, computed once per size.

    ``qp_estimate`` evaluates its factorisation counts with Python loops (microseconds per
    call); the backends call it on every solve, so it is evaluated twice per size here.
    """

    __slots__ = ("key", "base", "per_iter")

    def __init__(self) -> None:
        self.key: tuple | None = None
        self.base = 0
        self.per_iter = 0

    def __call__(self, n: int, m_con: int, iterations: int, per_iter: str, setup: str = "chol",
                 extra: int = 0) -> int:
        key = (n, m_con, per_iter, setup)
        if key != self.key:
            self.base = qp_estimate(n, m_con, 0, per_iter, setup)
            self.per_iter = qp_estimate(n, m_con, 1, per_iter, setup) - self.base
            self.key = key
        return self.base + extra + max(iterations, 0) * self.per_iter
