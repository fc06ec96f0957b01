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

from time import perf_counter_ns
from typing import ClassVar

import numpy as np

from .base import Allocator
from .c.build import BuildError, compiler, load
from .fixed_point import _lambda_min_wu
from .problem import AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register

#: why the C allocator is absent (None: it is registered)
MISSING: str | None = None if compiler() else "no C compiler ('cc' or $CC) on PATH"

#: float build against the double one: max |u_f32 - u_f64| / box width, measured 1.4e-5 on
#: seed_like_sequence(300) (tested), 7.6e-4 on seed_like_sequence(2000), 2.2e-3 on 300
#: well-scaled problems (cond(H) > 1e4, where the cost is nearly flat)
F32_TOL = 3e-3
#: the float build's default tol: 1e-7 is below float rounding of the cost (chosen)
F32_GAP_TOL = 1e-5

_STATUS = {0: Status.OPTIMAL, 1: Status.MAX_ITER}
# numba's code 2 covers a non-positive pivot too; fixed_point.result_of words it so
_REASON = {2: "non-finite iterate", 3: "zero divisor (L, mu or a diagonal of H; numba raises "
            "ZeroDivisionError there)", -1: "library built for another size"}


class FixedPointNewtonC(Allocator):
    """Projected Newton on the free set (Bertsekas) in C99 (double), proved-gap stop."""

    description = ("fixed_point_newton as embedded C99 (double, ctypes), compiled on first use; "
                   "stop proves gap <= tol")
    exact = False
    bound_tol = 0.0
    solution_tol = 1e-6
    finite_by_construction = True  # the kernel checks it (code 2: failed)
    real: ClassVar[str] = "double"

    def __init__(self, tol: float | None = None, max_iter: int = 200, warm_start: bool = True) -> None:
        # the defaults of fixed_point_variants._Variant (the numba allocator's); float: F32_GAP_TOL
        super().__init__()
        if tol is None:
            tol = 1e-7 if self.real == "double" else F32_GAP_TOL
        if not 0 < tol < 1 or max_iter < 1:
            raise ValueError(f"{type(self).__name__}: need 0 < tol < 1 and max_iter >= 1")
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._shape: tuple[int, ...] = ()
        self._fn = None
        self.reset()

    def reset(self) -> None:
        self._cold = True

    def _bind(self, m: int, n: int) -> None:
        """Library and persistent buffers for this size (addresses passed as ints)."""
        self._fn = load(m, n, self.real, "fixed_point_newton").ab_fpn_solve_packed
        self._data = np.empty(4 + m * n + m + m * m + n * n + 3 * n)
        self._u = np.empty(n)
        self._info = np.zeros(2, dtype=np.int64)
        self._ptr = (self._data.ctypes.data, self._u.ctypes.data, self._info.ctypes.data)
        self._shape = (m, n)
        self._cold = True

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        if not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        if self._shape != problem.B.shape:
            try:
                self._bind(*problem.B.shape)  # compiles on first use: outside the timing
            except (BuildError, OSError) as exc:
                return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED,
                                        extras={"reason": str(exc)})
        t0 = perf_counter_ns()
        if self._cold or not self.warm_start:
            self._u[:] = problem.ud  # cold start as fixed_point_newton: u = ud (clipped by C)
            self._cold = False
        self._data[:] = problem.data
        pd, pu, pi = self._ptr
        st = self._fn(pd, pu, _lambda_min_wu(problem), self.tol, self.max_iter, pi)
        it, fl = int(self._info[0]), int(self._info[1])
        if 0 <= st < 2:
            return AllocationResult(self._u.copy(), _STATUS[st], it, fl, True, perf_counter_ns() - t0)
        self.reset()
        return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED, it, fl,
                                True, perf_counter_ns() - t0, {"reason": _REASON.get(st, f"status {st}")})

    def _solve(self, p: AllocationProblem) -> AllocationResult:  # pragma: no cover - via allocate
        return self.allocate(p)


class FixedPointNewtonCF32(FixedPointNewtonC):
    """Projected Newton (Bertsekas) in C99, single precision (the ECU's float build)."""

    description = (f"fixed_point_newton as embedded C99 in float (ctypes), tol {F32_GAP_TOL:g}; on "
                   f"seed-like problems u within {F32_TOL:g} of the box width of the double answer")
    solution_tol = F32_TOL
    real: ClassVar[str] = "float"


if MISSING is None:
    register("fixed_point_newton_c")(FixedPointNewtonC)
    register("fixed_point_newton_c_f32")(FixedPointNewtonCF32)
