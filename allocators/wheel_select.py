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

from .exact import exact_kernel, face_rule_end
from .kernel_abi import (
    I_BODY,
    I_NS,
    NO_CONTEXT,
    O_ASSIST,
    O_BRAKE_ONLY,
    ST_BAD_PROBLEM,
    ST_BAD_STATE,
    KernelAllocator,
    _readcyclecounter,
    _stamp,
    clip_ud,
)
from .layout import unpack
from .linalg import all_finite, form_hf
from .problem import AllocationContext, AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register

FL, FR, RL, RR = 0, 1, 2, 3


@njit(cache=True)
def wheel_choice(turn, oversteer, assist, sel):
    """The heuristic's wheels (compiled): ``turn`` -1/0/+1, ``oversteer`` 1/0 (-1: undecided),
    ``assist``; writes the indices (fl=0, fr=1, rl=2, rr=3) into ``sel[:k]``, returns k."""
    if turn == 0 or oversteer < 0:
        return 0
    left = turn > 0
    if oversteer > 0:  # outer front (+ outer rear); outer is the right side in a left turn
        a, b = (FR, RR) if left else (FL, RL)
    else:  # inner rear (+ inner front)
        a, b = (RL, FL) if left else (RR, FR)
    sel[0] = a
    if assist:
        sel[1] = b
        return 2
    return 1


def selected_wheels(turn: int, oversteer: bool | None, assist: bool) -> tuple[int, ...]:
    """Wheel indices (fl=0, fr=1, rl=2, rr=3) the heuristic brakes (:func:`wheel_choice`)."""
    sel = np.zeros(2, dtype=np.int64)
    k = wheel_choice(int(turn), -1 if oversteer is None else int(bool(oversteer)), bool(assist), sel)
    return tuple(int(w) for w in sel[:k])


@njit(cache=True)
def wheel_select_rule(data, ctx, fs, is_, opts, u_out):
    """``wheel_select``'s call (``kernel_abi``): ctx ``[turn, oversteer, delta]``, opts
    ``[-, -, -, assist, brake_only]``; the chosen wheels are left in ``is_[I_BODY]`` (their
    number) and ``is_[I_BODY + 1:]``. Codes: 0, 4 no finite face minimiser, 6 n != 4."""
    t0 = _readcyclecounter()
    n = int(data[1])
    if u_out.shape[0] != n:
        is_[I_NS] = -1
        return ST_BAD_STATE, 0, 0
    if n != 4 or is_.shape[0] < I_BODY + 3:
        clip_ud(data, u_out)
        _stamp(is_, opts, t0)
        return ST_BAD_PROBLEM if n != 4 else ST_BAD_STATE, 0, 0
    sel = is_[I_BODY + 1:I_BODY + 3]
    k = wheel_choice(int(ctx[0]), int(ctx[1]), opts[O_ASSIST] != 0.0, sel)
    is_[I_BODY] = k
    zero_div = False
    try:
        found, faces, fl = wheel_select_kernel(data, sel[:k], opts[O_BRAKE_ONLY] != 0.0, u_out)
    except Exception:  # ZeroDivisionError
        found, faces, fl = False, 0, 0
        zero_div = True
    return face_rule_end(data, is_, opts, t0, u_out, zero_div, found, faces, fl)


@register("wheel_select")
class WheelSelect(KernelAllocator):
    """Stock heuristic: brake the outer front when oversteering, the inner rear when understeering."""

    description = "stock heuristic: outer front (oversteer) / inner rear (understeer) wheel"
    exact = False
    converges = False
    needs_context = True
    bound_tol = 0.0
    kernel_code = 10
    uses_context = True
    _rule = staticmethod(wheel_select_rule)

    def __init__(self, variant: str | None = None, assist: bool = False,
                 brake_only: bool = True) -> None:
        super().__init__()
        if variant not in (None, "", "assist"):
            raise ValueError(f"wheel_select: unknown variant {variant!r} (known: 'assist')")
        self.assist = bool(assist or variant == "assist")
        self.brake_only = bool(brake_only)
        self._opts[O_ASSIST] = float(self.assist)
        self._opts[O_BRAKE_ONLY] = float(self.brake_only)

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return 0, I_BODY + 3

    def _context(self, p: AllocationProblem) -> np.ndarray:
        return context_array(p.context)

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        if p.n != 4:
            raise AllocationError(f"wheel_select: needs 4 columns (fl, fr, rl, rr), got {p.n}")
        res = super()._solve(p)
        if res.status is Status.OPTIMAL:
            k = int(self._is[I_BODY])
            res.extras["wheels"] = tuple(int(w) for w in self._is[I_BODY + 1:I_BODY + 1 + k])
        return res


def context_array(ctx: AllocationContext | None) -> np.ndarray:
    """The ``ctx`` array of ``kernel_abi`` for a context (None: no turn, undecided)."""
    if ctx is None:
        return NO_CONTEXT.copy()
    over = -1.0 if ctx.oversteer is None else float(bool(ctx.oversteer))
    return np.array([float(ctx.turn), over, float(ctx.delta)])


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
