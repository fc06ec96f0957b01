"""The allocator interface every built-in and plugin implements."""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from .problem import AllocationError, AllocationProblem, AllocationResult, Status


class Allocator:
    """Base class: subclasses implement :meth:`_solve`; :meth:`allocate` times it.

    Class attributes a subclass sets (the conformance suite reads them):

    - ``description``: one line for ``alloc-bench list``;
    - ``exact``: True when the result is the optimum to solver precision (checked against
      ``exact`` to a relative objective gap of 1e-9 by ``check_allocator``);
    - ``converges``: True when it reaches the optimum of an unconstrained problem (False for
      heuristics and for methods that stop early by design);
    - ``needs_context``: True when it needs ``problem.context`` (it raises AllocationError
      when the context is missing);
    - ``bound_tol``, ``solution_tol``: documentation of what the allocator achieves (the
      conformance suite applies its own tolerances, the same for every allocator).

    Instances may keep warm-start state between calls; :meth:`reset` clears it. Any call that
    ends ``failed`` or ``infeasible`` (or raises inside the solver) resets it, so that the next
    problem is solved as if it came first (one bad problem never breaks an allocator).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    exact: ClassVar[bool] = False
    bound_tol: ClassVar[float] = 1e-9
    converges: ClassVar[bool] = True
    solution_tol: ClassVar[float] = 1e-7
    needs_context: ClassVar[bool] = False
    # set by allocators whose own code never returns a non-finite u as anything but
    # ``failed`` (the compiled kernels check it themselves; ``verify.finish`` does for the
    # external backends): skips a ~2 us numpy check here. The conformance suite tests it.
    finite_by_construction: ClassVar[bool] = False
    #: the in-house compiled allocators' code for ``kernels.solve_kernel`` (None: not one;
    #: those also have ``kernel_state()``, the live state arrays a compiled caller shares)
    kernel_code: ClassVar[int | None] = None

    def __init__(self, **options: Any) -> None:
        if options:
            raise TypeError(f"{type(self).__name__}: unknown option(s) {', '.join(options)}")

    def reset(self) -> None:
        """Forget warm-start state."""

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        """Solve ``problem``; never raises for a valid problem (a solver error is ``failed``)."""
        if not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        if self.needs_context and problem.context is None:
            raise AllocationError(f"{self.name or type(self).__name__}: needs problem.context")
        return self._allocate_with(problem, ())

    def _allocate_with(self, problem: AllocationProblem, args: tuple) -> AllocationResult:
        """:meth:`allocate`'s body after the argument checks: ``self._solve(problem, *args)``
        timed, a solver's exception made a ``failed`` result, a non-finite ``u`` refused,
        and a reset after a failure (a backend's variant of the call passes ``args``)."""
        t0 = time.perf_counter_ns()
        try:
            res = self._solve(problem, *args)
        except AllocationError:
            raise
        except Exception as exc:  # a solver's own failure is a result, not a crash
            res = AllocationResult(
                u=np.clip(problem.ud, problem.lb, problem.ub),
                status=Status.FAILED,
                extras={"reason": f"{type(exc).__name__}: {exc}"},
            )
        t1 = time.perf_counter_ns()
        if res.solve_ns == 0:
            res.solve_ns = t1 - t0
        if not self.finite_by_construction and not np.isfinite(res.u).all():
            res.u = np.clip(problem.ud, problem.lb, problem.ub)
            res.status = Status.FAILED
            res.extras.setdefault("reason", "non-finite solution")
        st = res.status
        if st is not Status.OPTIMAL and st != Status.OPTIMAL and st != Status.MAX_ITER:
            self.reset()  # workspace and warm start may be poisoned: start afresh next call
        return res

    def _solve(self, problem: AllocationProblem) -> AllocationResult:  # pragma: no cover
        raise NotImplementedError
