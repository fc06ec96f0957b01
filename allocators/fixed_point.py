"""The fixed-point allocators of Appendix D: as printed, and corrected.

Both use the seed's step ``eta = 1/||H||_F`` (App. D: ``n = 1/norm(T,'fro')``, with the
seed's ``T = (1-ep) B'WvB + ep Wu``; the seed's ``ep`` is absorbed into our ``Wv``/``Wu``),
and the seed's map ``U <- eta f - (eta H - I) U`` (App. D; ``f = (1-ep) B'Wv v`` there).

``fixed_point_seed`` is the loop exactly as printed: it starts from zero every call, keeps
iterating on the *unsaturated* iterate (``U_0 = U`` is set before ``U`` is clipped) and stops
when the step ``|U - U_0|`` drops under ``d_threshold``. It therefore returns the clipped
*unconstrained* optimum, not the box-constrained one (SPEC "Appendix D as printed"). The
printed loop has no cap; ours stops at ``max_iter`` and says so.

``fixed_point`` is the projected fixed-point iteration (Burken et al.; Petersen & Bodson):
``u <- clip(u - eta (H u - f))``, warm-started from the previous call's ``u``. Since
``eta <= 1/lambda_max(H)`` and the projection is non-expansive, the map contracts with
``q = 1 - eta mu`` for any ``mu <= lambda_min(H)``; we use ``mu = max(lambda_min(Wu),
Gershgorin bound of H)``. The stop rule ``q/(1-q) |u_k - u_{k-1}|_2 <= tol`` then
*guarantees* ``|u_k - u*|_2 <= tol``. At the seed's weights (small effort weight) ``q`` is
close to 1 and the rule needs many iterations; hitting ``max_iter`` is reported, not hidden.

Iterations: applications of the map. Flops: counted as they run, including ``H`` and ``f``.
For these non-exact allocators ``optimal`` means the method's own stop rule fired; the
harness measures the distance to the optimum separately.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel_abi import (
    I_BODY,
    I_COLD,
    I_M,
    I_N,
    I_NS,
    O_MAX_ITER,
    O_TOL,
    O_WARM,
    ST_BAD_STATE,
    ST_NONFINITE,
    ST_ZERO_DIV,
    KernelAllocator,
    _readcyclecounter,
    _stamp,
    clip_ud,
)
from .layout import WU_DIAG, field_offsets, unpack
from .linalg import all_finite, form_hf
from .problem import AllocationProblem
from .registry import register


@njit(cache=True)
def _frobenius(H):
    n = H.shape[0]
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += H[i, j] * H[i, j]
    return np.sqrt(s), 2 * n * n + 1


@njit(cache=True)
def fixed_point_seed_kernel(H, f, lb, ub, u, d_threshold, max_iter):
    """Appendix D as printed. Returns (stopped_by_rule, iterations, flops)."""
    n = H.shape[0]
    nrm, fl = _frobenius(H)
    eta = 1.0 / nrm
    fl += 1
    U0 = np.zeros(n)  # U_0 = [0 0 0 0]': no warm start
    Un = np.empty(n)
    dnorm = 0.01 * np.sqrt(float(n))  # d = [0.01 ...]'; norm(d)
    k = 0
    while dnorm > d_threshold:
        if k >= max_iter:
            for i in range(n):
                u[i] = min(max(U0[i], lb[i]), ub[i])
            return False, k, fl
        # U = eta f - (eta T - I) U_0  ==  U_0 + eta (f - T U_0)
        for i in range(n):
            t = f[i]
            for j in range(n):
                t -= H[i, j] * U0[j]
            Un[i] = U0[i] + eta * t
        fl += n * (2 * n + 2)
        s = 0.0
        for i in range(n):
            d = Un[i] - U0[i]
            s += d * d
        dnorm = np.sqrt(s)
        fl += 3 * n + 1
        k += 1
        for i in range(n):
            U0[i] = Un[i]  # U_0 = U, before U is saturated (the printed order)
    for i in range(n):
        u[i] = min(max(U0[i], lb[i]), ub[i])  # the saturation applied to the returned U
    return True, k, fl


@njit(cache=True)
def fixed_point_kernel(H, f, lb, ub, u, mu, tol, max_iter):
    """Projected fixed point from the start ``u`` (in/out); ``mu <= lambda_min(H)``.

    Returns (converged, iterations, flops)."""
    n = H.shape[0]
    nrm, fl = _frobenius(H)
    eta = 1.0 / nrm
    # Gershgorin lower bound of lambda_min(H), compared with the caller's mu
    g_lo = np.inf
    for i in range(n):
        r = H[i, i]
        for j in range(n):
            if j != i:
                r -= abs(H[i, j])
        if r < g_lo:
            g_lo = r
    fl += n * (n - 1)
    if g_lo > mu:
        mu = g_lo
    q = 1.0 - eta * mu
    fl += 3
    if q < 0.0:
        q = 0.0
    if q >= 1.0:
        q = 1.0 - 1e-16
    factor = q / (1.0 - q)
    fl += 2
    un = np.empty(n)
    for i in range(n):
        u[i] = min(max(u[i], lb[i]), ub[i])
    for k in range(1, max_iter + 1):
        for i in range(n):
            t = f[i]
            for j in range(n):
                t -= H[i, j] * u[j]
            un[i] = min(max(u[i] + eta * t, lb[i]), ub[i])
        fl += n * (2 * n + 2)
        s = 0.0
        for i in range(n):
            d = un[i] - u[i]
            s += d * d
            u[i] = un[i]
        step = np.sqrt(s)
        fl += 3 * n + 2
        if factor * step <= tol:
            return True, k, fl
    return False, max_iter, fl


@njit(cache=True)
def _form(data):
    n = int(data[1])
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    return H, f, fl


@njit(cache=True)
def seed_full(data, u, d_threshold, max_iter):
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H, f, fl0 = _form(data)
    ok, it, fl = fixed_point_seed_kernel(H, f, lb, ub, u, d_threshold, max_iter)
    return _code(ok, u), it, fl0 + fl


@njit(cache=True)
def _code(ok, u):
    """0 the stop rule fired, 1 iteration cap, 2 a non-finite answer (``failed``)."""
    if not all_finite(u):
        return 2
    return 0 if ok else 1


@njit(cache=True)
def projected_full(data, u, mu, tol, max_iter):
    """``mu < 0``: take lambda_min(Wu) from its diagonal (the problem says Wu is diagonal)."""
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H, f, fl0 = _form(data)
    if mu < 0.0:
        mu = Wu[0, 0]
        for i in range(1, n):
            mu = min(mu, Wu[i, i])
    ok, it, fl = fixed_point_kernel(H, f, lb, ub, u, mu, tol, max_iter)
    return _code(ok, u), it, fl0 + fl


@njit(cache=True)
def lambda_min_wu(data):
    """-1 when Wu is diagonal (the kernels read its diagonal), else its least eigenvalue
    (compiled: the Python path, the compiled callers and the C port get the same number)."""
    if data[WU_DIAG] != 0.0:
        return -1.0
    m = int(data[0])
    n = int(data[1])
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    Wu = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Wu[i, j] = data[owu + i * n + j]
    return np.linalg.eigvalsh(Wu)[0]


@njit(inline="always")
def rule_start(data, m, n, fs, is_, opts, u_out, t0):  # noqa: ANN001, ANN201
    """The fixed-point family's opening (:func:`family_rule`, ``fixed_point_variants.newton_rule``):
    ``-1`` when the solve may go on, the start in ``fs[:n]`` (the previous answer; ``ud`` when
    cold, when warm starts are off, or for another shape); else the status to return,
    ``ST_BAD_STATE`` (``u_out`` of another size; or state too small: then ``clip(ud)``, a cold
    restart next call, the time stamped)."""
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE
    if fs.shape[0] < n or is_.shape[0] < I_BODY:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        _stamp(is_, opts, t0)
        return ST_BAD_STATE
    oud = field_offsets(m, n)[4]
    if is_[I_COLD] != 0 or opts[O_WARM] == 0.0 or is_[I_M] != m or is_[I_N] != n:
        for i in range(n):
            fs[i] = data[oud + i]  # the kernel clips it into the box
        is_[I_M] = m
        is_[I_N] = n
        is_[I_COLD] = 0
    return -1


@njit(inline="always")
def rule_finish(data, n, u, code, it, fl, is_, opts, u_out, t0):  # noqa: ANN001, ANN201
    """The fixed-point family's close after the solve's ``(code, it, fl)``: the stop rule or
    the cap (code 0, 1) returns ``u[:n]``; a failure (2, a non-finite iterate; ``ST_ZERO_DIV``,
    a zero divisor) returns ``clip(ud)`` and restarts cold next call. Stamps the time; returns
    ``(status, iterations, flops)``. (Raises nothing: it may stand outside the caller's ``try``.)"""
    if code < 2:
        for i in range(n):
            u_out[i] = u[i]
        st = code
    else:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        st = ST_ZERO_DIV if code == ST_ZERO_DIV else ST_NONFINITE
    _stamp(is_, opts, t0)
    return st, it, fl


@njit(inline="always")
def family_rule(kernel, data, fs, is_, opts, u_out):  # noqa: ANN001, ANN201
    """The fixed-point family's call (``kernel_abi``): warm start from the previous answer
    (``fs[:n]``; ``ud`` when cold, when warm starts are off, or for another shape), the
    ``kernel(data, u, mu, tol, max_iter)`` solve, and on a failure (its code 2, a non-finite
    iterate) ``clip(ud)`` and a cold restart next call (:func:`rule_start`,
    :func:`rule_finish`)."""
    t0 = _readcyclecounter()
    m = int(data[0])
    n = int(data[1])
    st = rule_start(data, m, n, fs, is_, opts, u_out, t0)
    if st >= 0:
        return st, 0, 0
    u = fs[:n]
    try:
        code, it, fl = kernel(data, u, lambda_min_wu(data), opts[O_TOL], int(opts[O_MAX_ITER]))
    except Exception:  # numba raises ZeroDivisionError (L, mu or a diagonal of H zero)
        code, it, fl = ST_ZERO_DIV, 0, 0
    return rule_finish(data, n, u, code, it, fl, is_, opts, u_out, t0)


@njit(cache=True)
def fixed_point_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point``'s call (``kernel_abi``; ``ctx`` not read)."""
    return family_rule(projected_full, data, fs, is_, opts, u_out)


@njit(cache=True)
def fixed_point_seed_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point_seed``'s call (``kernel_abi``): no warm start (the printed loop starts
    from zero), opts ``[max_iter, -, d_threshold]``; a non-finite answer is code 3."""
    t0 = _readcyclecounter()
    n = int(data[1])
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE, 0, 0
    try:
        code, it, fl = seed_full(data, u_out, opts[O_TOL], int(opts[O_MAX_ITER]))
    except Exception:  # ZeroDivisionError: a zero H
        code, it, fl = ST_ZERO_DIV, 0, 0
    st = code
    if code >= 2:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        st = ST_ZERO_DIV if code == ST_ZERO_DIV else ST_NONFINITE
    _stamp(is_, opts, t0)
    return st, it, fl


def _lambda_min_wu(p: AllocationProblem) -> float:
    """:func:`lambda_min_wu` of a problem (the C port's mu)."""
    return float(lambda_min_wu(p.data))


@register("fixed_point_seed")
class FixedPointSeed(KernelAllocator):
    """Appendix D exactly as printed (clips the unconstrained iterate), with an iteration cap."""

    description = "Appendix D as printed: unsaturated iterate, cold start, step-size stop"
    exact = False
    converges = True  # on an unconstrained problem it does reach the optimum
    bound_tol = 0.0
    # the step-size stop test guarantees nothing: on well-conditioned unconstrained problems
    # it leaves errors of a few 1e-4 with d_threshold = 1e-4 (measured by check_allocator)
    solution_tol = 1e-3
    kernel_code = 2
    _rule = staticmethod(fixed_point_seed_rule)

    def __init__(self, d_threshold: float = 1e-4, max_iter: int = 200) -> None:
        # d_threshold: the seed does not print its value; chosen 1e-4 (slip units) so the
        # rule can fire within the cap. max_iter: chosen, a real-time budget (the printed
        # loop has none).
        super().__init__()
        if not d_threshold > 0 or max_iter < 1:
            raise ValueError("fixed_point_seed: need d_threshold > 0 and max_iter >= 1")
        self.d_threshold = float(d_threshold)
        self.max_iter = int(max_iter)
        self._opts[O_MAX_ITER] = self.max_iter
        self._opts[O_TOL] = self.d_threshold

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return 0, I_BODY


@register("fixed_point")
class FixedPoint(KernelAllocator):
    """Projected fixed point (Burken / Petersen & Bodson), warm start, guaranteed-error stop."""

    description = "projected fixed point, warm start, stop guarantees |u-u*| <= tol"
    exact = False
    bound_tol = 0.0
    solution_tol = 1e-5
    kernel_code = 1
    _rule = staticmethod(fixed_point_rule)  # the variants (fixed_point_variants.py) swap it
    _tol_max = float("inf")  # here tol is a distance in u; the variants' is a relative gap (< 1)

    def __init__(self, tol: float = 1e-6, max_iter: int = 200, warm_start: bool = True) -> None:
        # tol: 1e-6 in slip units (a thousandth of a typical 1e-3 slip resolution); chosen.
        # max_iter: 200, the same real-time budget as fixed_point_seed; chosen.
        super().__init__()
        if not 0 < tol < self._tol_max or max_iter < 1:
            bound = "" if self._tol_max == float("inf") else f" < {self._tol_max:g}"
            raise ValueError(f"{self.name or type(self).__name__}: need 0 < tol{bound} and max_iter >= 1")
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._opts[O_MAX_ITER] = self.max_iter
        self._opts[O_WARM] = float(self.warm_start)
        self._opts[O_TOL] = self.tol
