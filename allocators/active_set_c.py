"""``active_set_c`` / ``active_set_c_f32``: the embedded C port of ``active_set`` run from Python.

The C source (``allocators/c/ab_active_set.c``) is the numba kernel line for line; the double
build agrees with ``active_set`` to rounding (bit for bit on this machine, tested), the float
build to the tolerance in ``F32_TOL``. The library is compiled on first use for each problem
size and cached (``allocators/c/build.py``); the call goes through ctypes (about 1 us).
Where no C compiler exists these allocators are not registered (``MISSING`` says why;
``alloc-bench list`` prints it).
"""

from __future__ import annotations

from time import perf_counter_ns
from typing import ClassVar

import numpy as np

from .base import Allocator
from .c.build import BuildError, compiler, load
from .problem import AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register

#: why the C allocators are absent (None: they are registered)
MISSING: str | None = None if compiler() else "no C compiler ('cc' or $CC) on PATH"

#: float build against the double one on the seed-like sequence (tests/test_active_set_c.py):
#: max |u_f32 - u_f64| / box width (measured 1.3e-5)
F32_TOL = 1e-4

_STATUS = {0: Status.OPTIMAL, 1: Status.MAX_ITER}
_REASON = {2: "non-positive pivot", 3: "non-finite solution", -1: "library built for another size"}


class ActiveSetC(Allocator):
    """Primal active-set WLS (Härkegård) in C99 (double), warm-started; exact."""

    description = "active_set as embedded C99 (double, ctypes), compiled on first use; exact"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-9
    finite_by_construction = True
    real: ClassVar[str] = "double"

    def __init__(self, max_iter: int = 100, warm_start: bool = True) -> None:
        super().__init__()
        if max_iter < 1:
            raise ValueError(f"{type(self).__name__}: max_iter must be >= 1")
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._shape: tuple[int, ...] = ()
        self._fn = None
        self.reset()

    def reset(self) -> None:
        self._cold = True

    def _bind(self, m: int, n: int) -> None:
        """Library and persistent buffers for this size (their addresses are passed as ints:
        creating ctypes views per call would cost more than the solve)."""
        self._fn = load(m, n, self.real).ab_solve_packed
        self._data = np.empty(4 + m * n + m + m * m + n * n + 3 * n)
        self._u = np.empty(n)
        self._W = np.zeros(n, dtype=np.int32)
        self._info = np.zeros(2, dtype=np.int64)
        self._ptr = (self._data.ctypes.data, self._u.ctypes.data, self._W.ctypes.data,
                     self._info.ctypes.data)
        self._shape = (m, n)
        self._cold = True

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        if type(problem) is not AllocationProblem and not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        if self._shape != problem.B.shape:
            try:
                self._bind(*problem.B.shape)  # compiles on first use: outside the timing
            except (BuildError, OSError) as exc:
                return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED,
                                        extras={"reason": str(exc)})
        t0 = perf_counter_ns()
        if self._cold or not self.warm_start:
            self._u[:] = problem.ud  # cold start as active_set: u = ud, empty working set
            self._W[:] = 0
            self._cold = False
        self._data[:] = problem.data
        pd, pu, pw, pi = self._ptr
        st = self._fn(pd, pu, pw, self.max_iter, pi)
        it, fl = int(self._info[0]), int(self._info[1])
        if st < 2 and st >= 0:
            return AllocationResult(self._u.copy(), _STATUS[st], it, fl, True, perf_counter_ns() - t0)
        self.reset()
        return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED, it, fl,
                                True, perf_counter_ns() - t0, {"reason": _REASON.get(st, f"status {st}")})

    def _solve(self, p: AllocationProblem) -> AllocationResult:  # pragma: no cover - via allocate
        return self.allocate(p)


class ActiveSetCF32(ActiveSetC):
    """Primal active-set WLS (Härkegård) in C99, single precision (the ECU's float build)."""

    description = ("active_set as embedded C99 in float (ctypes); on seed-like problems u within "
                   f"{F32_TOL:g} of the box width of the double answer")
    exact = False
    solution_tol = F32_TOL
    real: ClassVar[str] = "float"


if MISSING is None:
    register("active_set_c")(ActiveSetC)
    register("active_set_c_f32")(ActiveSetCF32)
