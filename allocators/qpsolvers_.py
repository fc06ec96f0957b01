"""``qpsolvers:<name>``: every solver ``qpsolvers`` finds installed, via ``solve_problem``.

One class per name in ``qpsolvers.available_solvers``, registered as ``qpsolvers:<name>``
(``qpsolvers:osqp``, ``qpsolvers:daqp``, ...). Each call builds a ``qpsolvers.Problem(P, q,
lb=lb, ub=ub)`` with ``P = H``, ``q = -f`` and calls ``solve_problem``: this is the cost of the
unified layer as a user meets it (for OSQP, Clarabel, SCS and HiGHS qpsolvers sets the solver
up from scratch on every call, about 0.4-0.5 ms; SPEC hazards). ``P`` is handed over as a
``scipy.sparse`` CSC matrix to the solvers qpsolvers lists only as sparse (so it does not
warn about a dense-to-sparse conversion) and as a dense array to the others.

Settings: the same tolerances as our native backends where qpsolvers forwards them
(:data:`SETTINGS`), so the two paths solve to the same accuracy and differ only in the
layer; solvers not in the table run at qpsolvers' defaults. Warm-start values are not
passed (qpsolvers ignores them for several solvers, DAQP included; SPEC hazards).

Output: OSQP runs with polishing off (the certificate polishes), so it prints nothing;
HiGHS's banner (C ``printf`` on fd 1, once per process, when the first ``Highs`` is made) is
absorbed once, when the first ``qpsolvers:highs`` instance is made. Nothing is redirected
around a solve.
Warnings raised inside the call (OSQP's ``raise_error`` deprecation notice) are suppressed
for the call only.

The answer is checked by :mod:`allocators.verify` like every backend; ``exact`` per solver
is what the conformance suite measured (:data:`EXACT`): the approximate ones declare their
tolerances: SCS (a first-order conic solver; relative gap up to 1.2e-8 at eps 1e-9) and
HiGHS (its QP solver regularises the Hessian, about 1e-7 by default: gap 3e-8 on the
zero-column case even with feasibility tolerances of 1e-10).

Iterations: taken from the solver's info where qpsolvers passes it on (``extras``); 0 with
``extras["iterations_known"] = False`` otherwise (Clarabel, DAQP, HiGHS through qpsolvers).
Flops (estimate): the native backend's model where the iterations are known, else 0.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import qpsolvers
import scipy.sparse as sp

from .external import ScaledQp
from .osqp_ import _Fd1Silencer
from .problem import AllocationProblem, AllocationResult
from .registry import register
from .verify import DEFAULT_TOL, finish, finish_scaled

SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, polishing=False, check_termination=1, max_iter=4000),
    "clarabel": dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, tol_ktratio=1e-10,
                     max_step_fraction=0.999, presolve_enable=False),
    "proxqp": dict(eps_abs=1e-11, eps_rel=0.0, check_duality_gap=True,
                   eps_duality_gap_abs=1e-11, eps_duality_gap_rel=0.0),
    "piqp": dict(eps_abs=1e-12, eps_rel=1e-12, check_duality_gap=True,
                 eps_duality_gap_abs=1e-12, eps_duality_gap_rel=1e-12),
    "scs": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=100000),
    "highs": dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10),
}

#: exactness measured by ``check_allocator`` (1e-9 relative gap); approximate ones carry
#: (bound_tol, solution_tol).
EXACT: dict[str, bool] = {"scs": False, "highs": False}
APPROX_TOL: dict[str, tuple[float, float]] = {"scs": (0.0, 1e-6), "highs": (0.0, 1e-6)}
CHECK_TOL: dict[str, float] = {"scs": 1e-6}

#: (constraint rows per variable, per-iteration model, setup model) for the flop estimate
_FLOP_MODEL = {
    "osqp": (1, "solve", "kkt"),
    "proxqp": (1, "solve", "kkt"),
    "piqp": (2, "refactor", "kkt"),
    "quadprog": (2, "active_set", "chol"),
    "scs": (2, "solve", "kkt"),
}


def _iterations(name: str, extras: dict[str, Any]) -> int | None:
    try:
        if name in ("osqp", "piqp", "proxqp"):
            return int(extras["info"].iter)
        if name == "quadprog":
            return int(extras["iterations"][0])
        if name == "scs":
            return int(extras["iter"])
    except (KeyError, AttributeError, TypeError, IndexError):
        return None
    return None


_BANNER_DONE = False


def _highs_banner_once() -> None:
    """HiGHS prints its banner (C ``printf``) when the first ``Highs`` object of the process
    is made; make that one here, once, with fd 1 redirected, so no solve ever needs it."""
    global _BANNER_DONE
    if _BANNER_DONE:
        return
    _BANNER_DONE = True
    try:
        import highspy
    except ImportError:
        return
    with _Fd1Silencer():
        highspy.Highs()


class QpsolversBackend(ScaledQp):
    """Base of the generated ``qpsolvers:<name>`` classes."""

    solver: ClassVar[str] = ""

    def __init__(self) -> None:
        super().__init__()
        self._settings = SETTINGS.get(self.solver, {})
        self._sparse = self.solver in qpsolvers.sparse_solvers and \
            self.solver not in qpsolvers.dense_solvers
        if self.solver == "highs":
            _highs_banner_once()
        self._tol = CHECK_TOL.get(self.solver, DEFAULT_TOL)

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        sc = self._scaler
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        P = sp.csc_matrix(sc.Hs) if self._sparse else sc.Hs
        prob = qpsolvers.Problem(P, sc.mfs, lb=sc.lbs, ub=sc.ubs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(prob, solver=self.solver, **self._settings)
        it = _iterations(self.solver, sol.extras)
        extras: dict[str, Any] = {"iterations_known": it is not None}
        fl = 0
        if it is not None and self.solver in _FLOP_MODEL:
            k, per, setup = _FLOP_MODEL[self.solver]
            fl = self._flops(p.n, k * p.n, it, per, setup)
        return finish_scaled(p, sc, sol.x, bool(sol.found), "found" if sol.found else "not found", it or 0, fl,
                      tol=self._tol, extras=extras)


def _make(name: str) -> type[QpsolversBackend]:
    exact = EXACT.get(name, True)
    btol, stol = APPROX_TOL.get(name, (0.0, 1e-7))
    cls = type(
        f"Qpsolvers_{name}",
        (QpsolversBackend,),
        {
            "solver": name,
            "exact": exact,
            "bound_tol": btol,
            "solution_tol": stol,
            "description": f"{name} through qpsolvers.solve_problem (set up every call)"
            + ("" if exact else "; approximate"),
            "__doc__": f"``{name}`` through ``qpsolvers.solve_problem`` (see module docstring).",
            "__module__": __name__,
        },
    )
    return register(f"qpsolvers:{name}")(cls)


BACKENDS: dict[str, type[QpsolversBackend]] = {
    name: _make(name) for name in sorted(qpsolvers.available_solvers)
}
