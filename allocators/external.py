"""What the external QP backends share: their claims, their buffers, and for those with a
set-up-once, update-after API the steps around the solver.

:class:`ScaledQp` is the base of every backend that solves the scaled problem
(:mod:`allocators.scaling`) and certifies the answer (:mod:`allocators.verify`): ``quadprog``,
``daqp``, ``qpsolvers:*`` and the three below. What the certificate gives them all is said
once here: ``finite_by_construction`` (``verify.finish`` returns a finite ``u``), ``exact``,
``bound_tol = 0`` (the answer is clipped into the box), ``solution_tol = 1e-7`` (a backend
that does better says so), and the flop model and scaling buffers each instance keeps.

``clarabel``, ``piqp`` and ``proxqp`` (one small module each: the solver's formulation, its
settings and why) subclass :class:`UpdatedQp` and say only what is the solver's own:

- :meth:`UpdatedQp._setup`: build a solver for the scaled problem and set it up (the first
  call, or when ``n`` changes);
- :meth:`UpdatedQp._update`: give the solver kept the next scaled problem;
- :meth:`UpdatedQp._answer`: solve (where ``_setup``/``_update`` did not) and read the
  answer off the solver as an :class:`Answer`.

Around them, once for all (:meth:`UpdatedQp._solve`):

1. scale the problem (:class:`allocators.scaling.Scaler`); an ``H`` with a non-positive
   diagonal is ``failed`` ("H has a non-positive diagonal") before any solver is called;
2. set up a new solver on the first call or when ``n`` changes (kept only once ``_setup``
   returned it), else update the one kept;
3. read the answer (:meth:`UpdatedQp._answer`);
4. unscale and certify it (:func:`allocators.verify.finish_scaled` at
   :data:`~allocators.verify.DEFAULT_TOL`): the solver's status never decides ``optimal``;
   its own solve time, where it reports one, is the result's ``compute_ns``.

:meth:`UpdatedQp.reset` drops the solver (``Allocator.allocate`` calls it after a failed call),
so the next call sets up afresh.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from .base import Allocator
from .problem import AllocationProblem, AllocationResult
from .scaling import Scaler
from .verify import DEFAULT_TOL, FlopModel, finish, finish_scaled


class Answer(NamedTuple):
    """A solver's answer as a backend reads it (:meth:`UpdatedQp._answer`)."""

    x: Any  #: the solution in the scaled variables (None: the solver gave none)
    solved: bool  #: the solver's own verdict (kept in the result, never trusted)
    status: str  #: the solver's status, as text (``extras["solver_status"]``)
    iterations: int
    flops: int  #: the estimate of ``flops.qp_estimate`` (``flops_exact=False``)
    max_iter_hit: bool  #: the solver stopped at its iteration cap
    compute_ns: int = -1  #: the solver's own solve time [ns] (-1: none reported)


class ScaledQp(Allocator):
    """An external QP solver on the scaled problem, its answer certified (module docstring)."""

    finite_by_construction = True  # verify.finish returns a finite u
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-7

    def __init__(self) -> None:
        super().__init__()
        self._flops = FlopModel()
        self._scaler = Scaler()


class UpdatedQp(ScaledQp):
    """An external QP solver set up once per size and updated every call (module docstring)."""

    def __init__(self) -> None:
        super().__init__()
        self._solver: Any = None
        self._n = -1

    def reset(self) -> None:
        self._solver = None
        self._n = -1

    def _setup(self, sc: Scaler) -> Any:
        """A new solver set up for the scaled problem of ``sc`` (kept once this returns)."""
        raise NotImplementedError

    def _update(self, solver: Any, sc: Scaler) -> None:
        """Give ``solver`` (set up for this size) the scaled problem of ``sc``."""
        raise NotImplementedError

    def _answer(self, solver: Any, n: int) -> Answer:
        """Solve the problem set up or updated (unless ``_setup``/``_update`` did) and read the answer."""
        raise NotImplementedError

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        sc = self._scaler
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        n = p.n
        if self._solver is None or self._n != n:
            self._solver = self._setup(sc)
            self._n = n
        else:
            self._update(self._solver, sc)
        a = self._answer(self._solver, n)
        out = finish_scaled(p, sc, a.x, a.solved, a.status, a.iterations, a.flops,
                            tol=DEFAULT_TOL, max_iter_hit=a.max_iter_hit)
        out.compute_ns = a.compute_ns
        return out
