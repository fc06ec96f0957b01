"""``fixed_point_newton_c`` / ``fixed_point_newton_c_f32``: the embedded C port of
``fixed_point_newton`` run from Python (double; float, the ECU's single-precision build).

The C source (``allocators/c/ab_fixed_point_newton.c``) is the numba kernel
(``fixed_point_variants.newton_full`` and what it calls) line for line; the double build
agrees with ``fixed_point_newton`` bit for bit on this machine (u, status, iterations, flops;
tested in ``tests/test_fixed_point_newton_c.py``). The library is compiled on first use for
each problem size and cached (``allocators/c/build.py``); the call goes through ctypes. Where
no C compiler exists the allocator is not registered (``MISSING`` says why; ``alloc-bench
list`` prints it).
"""

from __future__ import annotations

from typing import ClassVar

from .active_set_c import MISSING, CKernelAllocator
from .fixed_point import _lambda_min_wu
from .problem import AllocationProblem
from .registry import register

#: float build against the double one: max |u_f32 - u_f64| / box width, measured 1.4e-5 on
#: seed_like_sequence(300) (tested), 7.6e-4 on seed_like_sequence(2000), 2.2e-3 on 300
#: well-scaled problems (cond(H) > 1e4, where the cost is nearly flat)
F32_TOL = 3e-3
#: the float build's default tol: 1e-7 is below float rounding of the cost (chosen)
F32_GAP_TOL = 1e-5

# the C kernel's codes (numba's rule maps its own to kernel_abi.REASON_OF_CODE)
_REASON = {2: "non-finite iterate", 3: "zero divisor (L, mu or a diagonal of H; numba raises "
            "ZeroDivisionError there)", -1: "library built for another size"}


class FixedPointNewtonC(CKernelAllocator):
    """Projected Newton on the free set (Bertsekas) in C99 (double), proved-gap stop."""

    description = ("fixed_point_newton as embedded C99 (double, ctypes), compiled on first use; "
                   "stop proves gap <= tol")
    exact = False
    bound_tol = 0.0
    solution_tol = 1e-6
    kernel: ClassVar[str] = "fixed_point_newton"
    symbol: ClassVar[str] = "ab_fpn_solve_packed"
    reasons: ClassVar[dict[int, str]] = _REASON

    def __init__(self, tol: float | None = None, max_iter: int = 200, warm_start: bool = True) -> None:
        # the defaults of fixed_point_variants._Variant (the numba allocator's); float: F32_GAP_TOL
        if tol is None:
            tol = 1e-7 if self.real == "double" else F32_GAP_TOL
        if not 0 < tol < 1 or max_iter < 1:
            raise ValueError(f"{type(self).__name__}: need 0 < tol < 1 and max_iter >= 1")
        self.tol = float(tol)
        super().__init__(max_iter, warm_start)

    def _bind_extra(self, n: int) -> None:
        self._ptr = (self._data.ctypes.data, self._u.ctypes.data, self._info.ctypes.data)

    def _call(self, problem: AllocationProblem) -> int:
        pd, pu, pi = self._ptr
        return self._fn(pd, pu, _lambda_min_wu(problem), self.tol, self.max_iter, pi)


class FixedPointNewtonCF32(FixedPointNewtonC):
    """Projected Newton (Bertsekas) in C99, single precision (the ECU's float build)."""

    description = (f"fixed_point_newton as embedded C99 in float (ctypes), tol {F32_GAP_TOL:g}; on "
                   f"seed-like problems u within {F32_TOL:g} of the box width of the double answer")
    solution_tol = F32_TOL
    real: ClassVar[str] = "float"


if MISSING is None:
    register("fixed_point_newton_c")(FixedPointNewtonC)
    register("fixed_point_newton_c_f32")(FixedPointNewtonCF32)
