"""``wheel_select``: the stock VSC's wheel-selection heuristic (seed Section 2.3, Table 1).

Oversteer: brake the outer front wheel; understeer: brake the inner rear wheel (Bosch ESP
convention, seed Section 2.3). With ``assist`` (the seed's refs [28, 29]) the outer rear helps
the outer front when oversteering and the inner front helps the inner rear when
understeering. On the chosen wheel(s) it gives the slip that minimises the same cost (Eq 91)
within the bounds, braking only (``u <= 0``) unless ``brake_only=False``; the other wheels
stay at ``ud`` (clipped). With no turn or no over/understeer verdict nothing is braked.

It needs ``problem.context`` (an :class:`~allocators.problem.AllocationContext`), and the
columns of ``B`` in the order fl, fr, rl, rr. Iterations: faces visited by the exact
solve of the (one- or two-wheel) subproblem.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Allocator
from .exact import exact_kernel
from .layout import unpack
from .linalg import all_finite, form_hf
from .problem import AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register

FL, FR, RL, RR = 0, 1, 2, 3


def selected_wheels(turn: int, oversteer: bool | None, assist: bool) -> tuple[int, ...]:
    """Wheel indices (fl=0, fr=1, rl=2, rr=3) the heuristic brakes."""
    if turn == 0 or oversteer is None:
        return ()
    left = turn > 0
    if oversteer:  # outer front (+ outer rear); outer is the right side in a left turn
        wheels = (FR, RR) if left else (FL, RL)
    else:  # inner rear (+ inner front)
        wheels = (RL, FL) if left else (RR, FR)
    return wheels if assist else wheels[:1]


@register("wheel_select")
class WheelSelect(Allocator):
    """Stock heuristic: brake the outer front when oversteering, the inner rear when understeering."""

    description = "stock heuristic: outer front (oversteer) / inner rear (understeer) wheel"
    exact = False
    converges = False
    needs_context = True
    bound_tol = 0.0
    finite_by_construction = True

    def __init__(self, variant: str | None = None, assist: bool = False,
                 brake_only: bool = True) -> None:
        super().__init__()
        if variant not in (None, "", "assist"):
            raise ValueError(f"wheel_select: unknown variant {variant!r} (known: 'assist')")
        self.assist = bool(assist or variant == "assist")
        self.brake_only = bool(brake_only)

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        if p.n != 4:
            raise AllocationError(f"wheel_select: needs 4 columns (fl, fr, rl, rr), got {p.n}")
        ctx = p.context
        assert ctx is not None
        wheels = selected_wheels(ctx.turn, ctx.oversteer, self.assist)
        u = np.empty(4)
        found, faces, fl = wheel_select_kernel(p.data, _WHEEL_SETS[wheels], self.brake_only, u)
        if not found:
            return AllocationResult(np.clip(p.ud, p.lb, p.ub), Status.FAILED, faces, fl, True,
                                    extras={"reason": "no finite feasible face minimiser"})
        return AllocationResult(u, Status.OPTIMAL, faces, fl, True, extras={"wheels": wheels})


_WHEEL_SETS = {w: np.array(w, dtype=np.int64) for w in
               [(), (FL,), (FR,), (RL,), (RR,), (FR, RR), (FL, RL), (RL, FL), (RR, FR)]}


@njit(cache=True)
def wheel_select_kernel(data, sel, brake_only, u):
    """Others at clip(ud); the chosen wheels solve their subproblem exactly (3^k faces)."""
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    for i in range(n):
        u[i] = min(max(ud[i], lb[i]), ub[i])
    k = sel.shape[0]
    if k == 0:
        return True, 0, 0
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    chosen = np.zeros(n, dtype=np.bool_)
    for a in range(k):
        chosen[sel[a]] = True
    Hs = np.empty((k, k))
    fs = np.empty(k)
    lbs = np.empty(k)
    ubs = np.empty(k)
    for a in range(k):
        i = sel[a]
        t = f[i]
        for j in range(n):
            if not chosen[j]:
                t -= H[i, j] * u[j]
                fl += 2
        fs[a] = t
        for b in range(k):
            Hs[a, b] = H[i, sel[b]]
        lbs[a] = lb[i]
        ubs[a] = max(lb[i], min(ub[i], 0.0)) if brake_only else ub[i]
    us = np.empty(k)
    found, faces, fl2 = exact_kernel(Hs, fs, lbs, ubs, us)
    if found:
        for a in range(k):
            u[sel[a]] = us[a]
        found = all_finite(u)
    return found, faces, fl + fl2
