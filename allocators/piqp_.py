"""``piqp``: PIQP 0.7 (proximal interior point), dense solver, set up once and updated.

Formulation: ``DenseSolver.setup(P, c, x_l=lb, x_u=ub)``: ``min 1/2 u'Pu + c'u`` with
``P = H`` (passed as ``H.T``, the same symmetric matrix as a Fortran-ordered view, which
PIQP's bindings require without a copy), ``c = -f`` and the box as PIQP's native variable
bounds (no constraint matrix). Set up on the first call (or when ``n`` changes), then
``update(P, c, x_l, x_u)`` + ``solve()`` every call. An interior-point method gains nothing
from a primal warm start, and PIQP offers none.

The steps around the solver (scaling, set up once or update, certificate) are
:class:`allocators.external.UpdatedQp`'s; this module says only what is the solver's own.

Settings, and why:

- ``eps_abs = eps_rel = 1e-12`` (defaults 1e-8, 1e-9), ``check_duality_gap = True`` with
  ``eps_duality_gap_abs = eps_duality_gap_rel = 1e-12``: with 1e-10/1e-11 the relative
  objective gap to the exact optimum reached 4.6e-9 on 12 of 750 seed-like problems (those
  whose optimal cost is small: the gap is relative to it); at 1e-12 the worst of 1050 was
  3e-10, for no more iterations (median 8);
- ``max_iter = 250`` (default), ``verbose = False``, ``compute_timings = False``.

Iterations: interior-point iterations (``result.info.iter``).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, 2n, iter, "refactor",
setup="kkt")``: per iteration a new factorisation of the reduced KKT system, its solves
and the bound-slack updates (2n bound rows).
"""

from __future__ import annotations

import piqp

from .external import Answer, UpdatedQp
from .registry import register
from .scaling import Scaler
from .verify import ns_of

SETTINGS = dict(
    eps_abs=1e-12,
    eps_rel=1e-12,
    check_duality_gap=True,
    eps_duality_gap_abs=1e-12,
    eps_duality_gap_rel=1e-12,
    verbose=False,
    compute_timings=True,  # info.solve_time: AllocationResult.compute_ns (chosen)
)

_SOLVED = piqp.PIQP_SOLVED
_MAX_ITER = piqp.PIQP_MAX_ITER_REACHED


def configure(solver: piqp.DenseSolver, **overrides: object) -> None:
    """Apply this module's settings to a PIQP dense solver (shared with the benchmark)."""
    for k, v in {**SETTINGS, **overrides}.items():
        setattr(solver.settings, k, v)


@register("piqp")
class Piqp(UpdatedQp):
    """PIQP dense proximal interior point, native bounds, set up once then updated."""

    description = "PIQP 0.7 dense proximal interior point (eps 1e-12), native bounds, update API"

    def __init__(self, **settings: object) -> None:
        super().__init__()
        self.settings = settings

    def _setup(self, sc: Scaler) -> piqp.DenseSolver:
        s = piqp.DenseSolver()
        configure(s, **self.settings)
        s.setup(sc.Hs.T, sc.mfs, None, None, None, None, None, sc.lbs, sc.ubs)
        return s

    def _update(self, solver: piqp.DenseSolver, sc: Scaler) -> None:
        solver.update(P=sc.Hs.T, c=sc.mfs, x_l=sc.lbs, x_u=sc.ubs)

    def _answer(self, solver: piqp.DenseSolver, n: int) -> Answer:
        st = solver.solve()
        res = solver.result
        it = int(res.info.iter)
        return Answer(res.x, st == _SOLVED, str(st), it,
                      self._flops(n, 2 * n, it, "refactor", setup="kkt"), st == _MAX_ITER,
                      ns_of(res.info.solve_time))  # PIQP's own solve time [s] (compute_timings)
