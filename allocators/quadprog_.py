"""``quadprog``: quadprog 0.1 (Goldfarb-Idnani dual active set, dense), the classic reference.

Formulation: ``quadprog.solve_qp(G, a, C, b, meq=0)`` minimises ``1/2 x'Gx - a'x`` subject to
``C'x >= b``: ``G = H``, ``a = f``, ``C = [I, -I]`` (n x 2n), ``b = [lb, -ub]``.

quadprog has no persistent workspace and no warm start: every call is a full solve (it
factors ``G`` itself). Nothing to set: it has no tolerances, and as a dual active-set method
it ends on an exact face solve, so the answer is the optimum to rounding.

Iterations: quadprog's iteration count (the first entry of its ``iterations`` output: the
number of constraints added to the active set, dropped ones included).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, 2n, iter, "active_set")``:
one n x n Cholesky plus a rank-one update of the factor and the products with the
2n constraint columns per iteration.
"""

from __future__ import annotations

import numpy as np
import quadprog

from .external import ScaledQp
from .problem import AllocationProblem, AllocationResult
from .registry import register
from .verify import DEFAULT_TOL, finish, finish_scaled


@register("quadprog")
class Quadprog(ScaledQp):
    """quadprog Goldfarb-Idnani dual active set; exact, residuals checked."""

    description = "quadprog Goldfarb-Idnani dual active set (no warm start); exact"
    solution_tol = 1e-9

    def __init__(self) -> None:
        super().__init__()
        self._n = -1

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        n = p.n
        if self._n != n:
            self._C = np.hstack((np.eye(n), -np.eye(n)))
            self._n = n
        sc = self._scaler
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        b = np.concatenate((sc.lbs, -sc.ubs))
        try:
            x, _, _, iters, _, _ = quadprog.solve_qp(sc.Hs, sc.fs, self._C, b, 0)
        except ValueError as exc:  # "constraints are inconsistent" / "matrix G is not PD"
            return finish(p, None, False, str(exc), 0, 0)
        it = int(iters[0])
        fl = self._flops(n, 2 * n, it, "active_set")
        return finish_scaled(p, sc, x, True, "solved", it, fl, tol=DEFAULT_TOL)
