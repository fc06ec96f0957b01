"""``daqp``: DAQP 0.11 (dual active set on the LDP form), one ``daqp.Model`` workspace, updated.

Formulation: ``min 1/2 u'Hu + f_d'u`` with ``f_d = -f``, the box as DAQP's *simple bounds*
(``A`` has zero rows, so all of ``bupper = ub``, ``blower = lb`` are variable bounds).

The workspace (``daqp.Model``) is set up on the first call (or when ``n`` changes); every
later call ``update(H, f, bupper, blower, sense)`` then ``solve()`` reuses its memory.

Settings, and why:

- cold start every call (``sense`` reset to all-inactive in each ``update``; ``warm_start=
  False``, the default): leaving ``sense`` out reuses the previous active set, but on the
  seed-like sequences that was *slower* (median 11 us against 4.9 us, max 8 iterations
  against 5): the dual active-set method starts from the unconstrained optimum and needs
  about one iteration per active bound, so there is little to save, and the warm state
  costs a refactorisation. ``warm_start=True`` keeps DAQP's own warm state. A primal start
  is ignored by DAQP (SPEC hazards);
- DAQP's default tolerances (``primal_tol = 1e-6`` on constraint violation, ``dual_tol =
  1e-12``): as an active-set method it ends on an exact face solve, so the primal tolerance
  only decides which bounds are violated; the answer is the optimum to rounding (relative
  gap <= 3e-14 measured) and simple bounds hold exactly.

Iterations: DAQP's active-set changes (``info["iterations"]``).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, n, iter, "active_set")``:
one n x n Cholesky for the LDP transform plus a rank-one factor update per iteration.
"""

from __future__ import annotations

import daqp
import numpy as np

from .external import ScaledQp
from .problem import AllocationProblem, AllocationResult
from .registry import register
from .verify import DEFAULT_TOL, finish, finish_scaled, ns_of

#: DAQP exit flags: 1 optimal, 2 soft optimal, -1 infeasible, -2 cycling, -3 unbounded,
#: -4 iteration limit, -5 non-convex, -6 initial working set overdetermined.
_OK = (1, 2)
_ITER_LIMIT = -4


@register("daqp")
class Daqp(ScaledQp):
    """DAQP dual active set, one workspace updated each call; exact, residuals checked."""

    description = "DAQP 0.11 dual active set (daqp.Model workspace), simple bounds; exact"
    solution_tol = 1e-9

    def __init__(self, warm_start: bool = False) -> None:
        super().__init__()
        self.warm_start = bool(warm_start)
        self._model: daqp.Model | None = None
        self._n = -1

    def reset(self) -> None:
        self._model = None
        self._n = -1

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        sc = self._scaler
        # the scaled problem lives in writable buffers kept by the instance (DAQP's bindings
        # need writable arrays; the problem's are read-only views); the linear term is sc.mfs = -fs
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        n = sc.n
        if self._model is None or self._n != n:
            model = daqp.Model()
            self._A = np.zeros((0, n))
            self._sense = np.zeros(n, dtype=np.int32)
            out = model.setup(sc.Hs, sc.mfs, self._A, sc.ubs, sc.lbs)  # (exitflag, setup time)
            flag = out[0] if isinstance(out, tuple) else out
            if flag is not None and flag < 0:  # not kept: the next call sets up afresh
                return finish(p, None, False, f"setup exitflag {flag}", 0, 0)
            self._model, self._n = model, n
        elif self.warm_start:
            self._model.update(H=sc.Hs, f=sc.mfs, bupper=sc.ubs, blower=sc.lbs)
        else:
            self._model.update(H=sc.Hs, f=sc.mfs, bupper=sc.ubs, blower=sc.lbs, sense=self._sense)
        x, _, flag, info = self._model.solve()
        it = info["iterations"]
        fl = self._flops(n, n, it, "active_set")
        out = finish_scaled(p, sc, x, flag in _OK, f"exitflag {flag}", it, fl, tol=DEFAULT_TOL,
                            max_iter_hit=flag == _ITER_LIMIT)
        out.compute_ns = ns_of(info.get("solve_time"))  # DAQP's own solve time [s]
        return out
