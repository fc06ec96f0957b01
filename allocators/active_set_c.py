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
from .layout import packed_size
from .problem import AllocationError, AllocationProblem, AllocationResult, Status
from .registry import register

#: why the C allocators are absent (None: they are registered)
MISSING: str | None = None if compiler() else "no C compiler ('cc' or $CC) on PATH"

#: float build against the double one on the seed-like sequence (tests/test_active_set_c.py):
#: max |u_f32 - u_f64| / box width (measured 1.3e-5)
F32_TOL = 1e-4

_STATUS = {0: Status.OPTIMAL, 1: Status.MAX_ITER}
_REASON = {2: "non-positive pivot", 3: "non-finite solution", -1: "library built for another size"}


class CKernelAllocator(Allocator):
    """What every ctypes-run C port shares: one library and persistent buffers per problem
    size (addresses passed as ints: creating ctypes views per call would cost more than the
    solve), the cold/warm start, timing, and the failure result with the kernel's reason.
    A port defines ``_kernel`` (the symbol), ``_bind_extra`` (its own buffers), ``_cold_start``
    and ``_call`` (returns the kernel's status code)."""

    finite_by_construction = True  # the kernels check it (codes >= 2: failed)
    real: ClassVar[str] = "double"
    kernel: ClassVar[str] = "active_set"  # allocators/c/build.py KERNELS
    symbol: ClassVar[str] = "ab_solve_packed"
    reasons: ClassVar[dict[int, str]] = {}

    def __init__(self, max_iter: int, warm_start: bool) -> None:
        super().__init__()
        self.max_iter = int(max_iter)
        self.warm_start = bool(warm_start)
        self._shape: tuple[int, ...] = ()
        self._fn = None
        self.reset()

    def reset(self) -> None:
        self._cold = True

    def _bind(self, m: int, n: int) -> None:
        self._fn = getattr(load(m, n, self.real, self.kernel), self.symbol)
        self._data = np.empty(packed_size(m, n))
        self._u = np.empty(n)
        self._info = np.zeros(2, dtype=np.int64)
        self._bind_extra(n)
        self._shape = (m, n)
        self._cold = True

    def _bind_extra(self, n: int) -> None:
        """Buffers of this port beyond data, u and info."""

    def _cold_start(self, problem: AllocationProblem) -> None:
        self._u[:] = problem.ud  # the kernel clips it into the box

    def _call(self, problem: AllocationProblem) -> int:  # pragma: no cover - each port's own
        raise NotImplementedError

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
            self._cold_start(problem)
            self._cold = False
        self._data[:] = problem.data
        st = self._call(problem)
        it, fl = int(self._info[0]), int(self._info[1])
        if 0 <= st < 2:
            return AllocationResult(self._u.copy(), _STATUS[st], it, fl, True, perf_counter_ns() - t0)
        self.reset()
        return AllocationResult(np.clip(problem.ud, problem.lb, problem.ub), Status.FAILED, it, fl,
                                True, perf_counter_ns() - t0,
                                {"reason": self.reasons.get(st, f"status {st}")})

    def _solve(self, p: AllocationProblem) -> AllocationResult:  # pragma: no cover - via allocate
        return self.allocate(p)


class ActiveSetC(CKernelAllocator):
    """Primal active-set WLS (Härkegård) in C99 (double), warm-started; exact."""

    description = "active_set as embedded C99 (double, ctypes), compiled on first use; exact"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-9
    reasons: ClassVar[dict[int, str]] = _REASON

    def __init__(self, max_iter: int = 100, warm_start: bool = True) -> None:
        if max_iter < 1:
            raise ValueError(f"{type(self).__name__}: max_iter must be >= 1")
        super().__init__(max_iter, warm_start)

    def _bind_extra(self, n: int) -> None:
        self._W = np.zeros(n, dtype=np.int32)
        self._ptr = (self._data.ctypes.data, self._u.ctypes.data, self._W.ctypes.data,
                     self._info.ctypes.data)

    def _cold_start(self, problem: AllocationProblem) -> None:
        self._u[:] = problem.ud  # cold start as active_set: u = ud, empty working set
        self._W[:] = 0

    def _call(self, problem: AllocationProblem) -> int:
        pd, pu, pw, pi = self._ptr
        return self._fn(pd, pu, pw, self.max_iter, pi)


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
