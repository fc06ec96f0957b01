"""The classic cheap baselines: the clipped weighted pseudo-inverse and the cascaded inverse.

``pinv_clip``: the unconstrained optimum ``u = H^-1 f`` (the weighted pseudo-inverse
solution), clipped to the box. One Cholesky solve; iterations = 1.

``cgi``: cascaded (redistributed) generalised inverse (Bordignon; Durham): solve the
unconstrained problem over the free variables with the saturated ones held at their bounds,
saturate every free variable that left the box, and repeat until none leaves it or none is
free. Iterations = solves. Neither is exact when bounds are active.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel_abi import (
    I_BODY,
    I_COLD,
    I_NS,
    O_MAX_ITER,
    ST_BAD_STATE,
    ST_NONFINITE,
    ST_OPTIMAL,
    ST_PIVOT,
    ST_ZERO_DIV,
    KernelAllocator,
    _readcyclecounter,
    _stamp,
    clip_ud,
)
from .layout import unpack
from .linalg import all_finite, chol_solve_subset, form_hf, reduced_rhs
from .registry import register


@njit(cache=True)
def cgi_kernel(H, f, lb, ub, u, max_cascades):
    """Cascaded inverse; with max_cascades = 1 it is the clipped pseudo-inverse.

    Returns (ok, iterations, flops).
    """
    n = H.shape[0]
    fixed = np.zeros(n, dtype=np.bool_)
    idx = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    x = np.empty(n)
    L = np.empty((n, n))
    fl = 0
    it = 0
    while it < max_cascades:
        k = 0
        for i in range(n):
            if not fixed[i]:
                idx[k] = i
                k += 1
        if k == 0:
            break
        fl += reduced_rhs(H, f, u, fixed, idx, k, rhs)
        ok, cf = chol_solve_subset(H, rhs, idx, k, L, x)
        fl += cf
        it += 1
        if not ok:
            return False, it, fl
        saturated = False
        for a in range(k):
            i = idx[a]
            if x[a] < lb[i]:
                u[i] = lb[i]
                fixed[i] = True
                saturated = True
            elif x[a] > ub[i]:
                u[i] = ub[i]
                fixed[i] = True
                saturated = True
            else:
                u[i] = x[a]
        if not saturated:
            break
    return True, it, fl


@njit(cache=True)
def cgi_full(data, u, max_cascades):
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    ok, it, fl2 = cgi_kernel(H, f, lb, ub, u, max_cascades)
    if ok and not all_finite(u):
        ok = False
    return ok, it, fl + fl2


@njit(cache=True)
def cascade_rule(data, ctx, fs, is_, opts, u_out):
    """``pinv_clip`` / ``cgi``'s call (``kernel_abi``): no warm start; opts ``[cascades]``
    (1: the clipped pseudo-inverse). Codes: 0, 2 non-positive pivot, 3 non-finite answer."""
    t0 = _readcyclecounter()
    n = int(data[1])
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE, 0, 0
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    st = ST_OPTIMAL
    try:
        ok, it, fl2 = cgi_kernel(H, f, lb, ub, u_out, int(opts[O_MAX_ITER]))
    except Exception:  # ZeroDivisionError
        ok, it, fl2 = False, 0, 0
        st = ST_ZERO_DIV
    if st == ST_ZERO_DIV:
        pass
    elif not ok:
        st = ST_PIVOT
    elif not all_finite(u_out):
        st = ST_NONFINITE
    if st != ST_OPTIMAL:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
    _stamp(is_, opts, t0)
    return st, it, fl + fl2


class _CascadeBase(KernelAllocator):
    exact = False
    bound_tol = 0.0
    solution_tol = 1e-9
    _cascades = 1
    _rule = staticmethod(cascade_rule)

    def __init__(self) -> None:
        super().__init__()
        self._opts[O_MAX_ITER] = self._cascades

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return 0, I_BODY


@register("pinv_clip")
class PinvClip(_CascadeBase):
    """Weighted pseudo-inverse (unconstrained optimum), clipped to the bounds."""

    description = "weighted pseudo-inverse solution clipped to the box (one solve)"
    _cascades = 1
    kernel_code = 7


@register("cgi")
class CascadedInverse(_CascadeBase):
    """Cascaded generalised inverse: redistribute after saturating, until nothing saturates."""

    description = "cascaded generalised inverse: saturate, redistribute, repeat"
    _cascades = 64
    kernel_code = 8
