"""Where the objective gap to the exact optimum is defined (issue 15).

``allocators.checks.problem_metrics`` divides ``J(u) - J(u*)`` by ``max(J(u*), 1e-12 J0,
1e-300)`` with ``J0`` the cost of doing nothing (``u = clip(ud)``). When ``J0`` is zero (a
zero demand met by ``ud``), nothing sets a scale: the 1e-300 floor turned a 1e-33 difference
into gaps of 1e+267. Such a call has no relative gap: it is logged as NaN (its ``alloc_err``
and ``alloc_viol`` still are), and the KPIs count the calls with a defined gap.

The gap also applies only to an allocator that minimises Eq 91 (exactly or approximately). The
cvxpy 1-norm, inf-norm and lexicographic formulations minimise another criterion, so their
distance from the Eq 91 optimum says nothing of how well they solve their own problem: they
are compared on the measures that apply to every allocator (``alloc_err``, bound violation,
solve time) and on the car's behaviour. An allocator class may say so itself with a
``criterion`` attribute (``"eq91"`` or anything else); without one these three are the
known others.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from allocators.layout import unpack

OTHER_CRITERION = ("cvxpy_l1", "cvxpy_linf", "cvxpy_lex")  # not Eq 91 (allocators/cvxpy_.py)
J0_ZERO = 1e-280  # chosen: below it problem_metrics' denominator is its 1e-300 floor


@functools.lru_cache(maxsize=256)
def gap_applies(solver: str | None) -> bool:
    """Whether the Eq 91 objective gap means anything for this allocator."""
    if not solver:
        return True
    from allocators import RegistryError, get

    base = solver.split("@")[0]
    try:
        cls = get(base)
    except RegistryError:
        return True
    crit = getattr(getattr(cls, "func", cls), "criterion", None)
    if isinstance(crit, str):
        return crit == "eq91"
    return base not in OTHER_CRITERION


@njit(cache=True, nogil=True)
def do_nothing_cost(data: np.ndarray) -> float:
    """Eq 91 cost of ``u = clip(ud)``: the scale the relative gap is measured against."""
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    u0 = np.empty(n)
    for i in range(n):
        u0[i] = min(max(ud[i], lb[i]), ub[i])
    r = B @ u0 - v
    e = u0 - ud
    return 0.5 * r @ (Wv @ r) + 0.5 * e @ (Wu @ e)


@njit(cache=True, nogil=True)
def defined_gap(data: np.ndarray, gap: float) -> float:
    """``gap`` where it is defined, NaN where the problem sets no scale (``J0`` zero)."""
    if np.isnan(gap):
        return gap
    if do_nothing_cost(data) <= J0_ZERO:
        return np.nan
    return gap
