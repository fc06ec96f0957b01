"""The in-house allocators as compiled calls, public to compiled callers (the closed loop).

``solve_kernel(code, data, ctx, fs, is_, opts, u_out) -> (status code, iterations, flops)``
runs allocator ``code`` (:data:`KERNEL_CODES`) exactly as its Python ``_solve`` does: both
call the same compiled *rule* of the allocator's module (its warm start, its solve, its reset
on failure), on the same state arrays when they come from the instance::

    alloc = allocators.get("active_set")()
    fs, is_, opts = alloc.kernel_state(2, 4)          # the LIVE arrays alloc._solve uses
    st, it, fl = solve_kernel(alloc.kernel_code, data, NO_CONTEXT, fs, is_, opts, u_out)
    STATUS_OF_CODE[st], is_[I_NS]                      # Status, the kernel's own time [ns]

Array layouts, option and state slots, status codes: :mod:`allocators.kernel_abi` (re-exported
here). ``reset_kernel(code, fs, is_)`` is the reset rule (``Allocator.reset`` calls it).
"""

from __future__ import annotations

from numba import njit

from .active_set import active_set_rule
from .exact import exact_rule
from .fixed_point import fixed_point_rule, fixed_point_seed_rule
from .fixed_point_variants import anderson_rule, fista_rule, jacobi_rule, newton_rule
from .kernel_abi import (
    I_BODY,
    I_COLD,
    I_M,
    I_N,
    I_NS,
    N_OPTS,
    NO_CONTEXT,
    O_ASSIST,
    O_BRAKE_ONLY,
    O_MAX_ITER,
    O_NS_PER_TICK,
    O_TOL,
    O_WARM,
    REASON_OF_CODE,
    ST_BAD_PROBLEM,
    ST_BAD_STATE,
    ST_MAX_ITER,
    ST_NO_FACE,
    ST_NONFINITE,
    ST_OPTIMAL,
    ST_PIVOT,
    ST_ZERO_DIV,
    STATUS_OF_CODE,
    clip_ud,
    ns_per_tick,
    reset_kernel,
    ticks,
)
from .pseudo_inverse import cascade_rule
from .wheel_select import context_array, wheel_choice, wheel_select_rule

#: kernel code of every in-house compiled allocator (``Allocator.kernel_code``)
KERNEL_CODES: dict[str, int] = {
    "active_set": 0,
    "fixed_point": 1,
    "fixed_point_seed": 2,
    "fixed_point_jacobi": 3,
    "fixed_point_fista": 4,
    "fixed_point_anderson": 5,
    "fixed_point_newton": 6,
    "pinv_clip": 7,
    "cgi": 8,
    "exact": 9,
    "wheel_select": 10,
}


@njit(cache=True)
def solve_kernel(code, data, ctx, fs, is_, opts, u_out):
    """One call of in-house allocator ``code`` (module docstring). An unknown code is
    ``ST_BAD_PROBLEM`` with ``u_out = clip(ud)``."""
    if code == 0:
        return active_set_rule(data, ctx, fs, is_, opts, u_out)
    if code == 1:
        return fixed_point_rule(data, ctx, fs, is_, opts, u_out)
    if code == 2:
        return fixed_point_seed_rule(data, ctx, fs, is_, opts, u_out)
    if code == 3:
        return jacobi_rule(data, ctx, fs, is_, opts, u_out)
    if code == 4:
        return fista_rule(data, ctx, fs, is_, opts, u_out)
    if code == 5:
        return anderson_rule(data, ctx, fs, is_, opts, u_out)
    if code == 6:
        return newton_rule(data, ctx, fs, is_, opts, u_out)
    if code == 7 or code == 8:
        return cascade_rule(data, ctx, fs, is_, opts, u_out)
    if code == 9:
        return exact_rule(data, ctx, fs, is_, opts, u_out)
    if code == 10:
        return wheel_select_rule(data, ctx, fs, is_, opts, u_out)
    if u_out.shape[0] == int(data[1]):
        clip_ud(data, u_out)
    is_[I_NS] = -1
    return ST_BAD_PROBLEM, 0, 0

__all__ = [
    "I_BODY", "I_COLD", "I_M", "I_N", "I_NS", "KERNEL_CODES", "NO_CONTEXT", "N_OPTS",
    "O_ASSIST", "O_BRAKE_ONLY", "O_MAX_ITER", "O_NS_PER_TICK", "O_TOL", "O_WARM",
    "REASON_OF_CODE", "STATUS_OF_CODE", "ST_BAD_PROBLEM", "ST_BAD_STATE", "ST_MAX_ITER",
    "ST_NONFINITE", "ST_NO_FACE", "ST_OPTIMAL", "ST_PIVOT", "ST_ZERO_DIV", "context_array", "ns_per_tick",
    "reset_kernel", "solve_kernel", "ticks", "wheel_choice",
]
