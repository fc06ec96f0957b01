"""``clarabel``: Clarabel 0.11 (homogeneous-embedding interior point), set up once, updated.

Formulation: ``min 1/2 u'Pu + q'u, s = b - Au in the nonnegative cone`` with ``P = triu(H)``
(all n(n+1)/2 entries stored), ``q = -f``, ``A = [I; -I]``, ``b = [ub; -lb]``.

Clarabel 0.11 has a data-update API: ``solver.update(P=data, q=..., b=...)`` keeps the
structure and the symbolic factorisation (``is_data_update_allowed()`` is True when presolve
is off). So the solver is built once and updated every call; it is rebuilt only when ``n``
changes. An interior-point method cannot warm start usefully, and Clarabel offers none.

The steps around the solver (scaling, set up once or update, certificate) are
:class:`allocators.external.UpdatedQp`'s; this module says only what is the solver's own.

Settings, and why:

- ``presolve_enable = False``: presolve may drop rows, which forbids data updates;
- ``tol_gap_abs = tol_gap_rel = tol_feas = 1e-12`` and ``tol_ktratio = 1e-10`` (defaults 1e-8,
  1e-8, 1e-8, 1e-6): at 1e-10 relative objective gaps reach 1.8e-8 on problems whose optimal
  cost is small (the gap is relative to it), above the 1e-9 of the conformance suite;
- ``max_step_fraction = 0.999`` (default 0.99): with the tight tolerances and the default
  fraction, about 1 in 750 seed-like solves stopped with ``InsufficientProgress`` at a natural
  residual of 6.5e-7; the longer step lets it finish (all 750 solved, gap <= 2e-10, and
  one iteration fewer on the median);
- ``max_iter = 100`` (default 200; it needs about 10-15), ``verbose = False``;
- equilibration and iterative refinement at their defaults.

An IPM stops at a point strictly inside the box, so its answer carries an O(tol) distance
to the active bounds; our natural-residual check (:mod:`allocators.verify`) is applied at a
tolerance of 1e-7 (units of ``u``), the same as for the exact backends.

Iterations: interior-point iterations (``result.iterations``).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, 2n, iter, "refactor",
setup="kkt")``: per iteration a new LDL' of the (3n)x(3n) KKT system and its solves.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

from .external import Answer, UpdatedQp
from .osqp_ import triu_pattern
from .registry import register
from .scaling import Scaler

SETTINGS = dict(
    verbose=False,
    presolve_enable=False,
    tol_gap_abs=1e-12,
    tol_gap_rel=1e-12,
    tol_feas=1e-12,
    tol_ktratio=1e-10,
    max_step_fraction=0.999,
    max_iter=100,
)

_SOLVED = clarabel.SolverStatus.Solved
_MAX_ITER = clarabel.SolverStatus.MaxIterations


def make_settings(**overrides: object) -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    for k, v in {**SETTINGS, **overrides}.items():
        setattr(s, k, v)
    return s


@register("clarabel")
class Clarabel(UpdatedQp):
    """Clarabel interior point, built once and updated through its data-update API."""

    description = "Clarabel 0.11 interior point (tol 1e-12), data-update API, residuals checked"

    def __init__(self, **settings: object) -> None:
        super().__init__()
        self.settings = make_settings(**settings)

    def _setup(self, sc: Scaler) -> clarabel.DefaultSolver:
        n = sc.n
        P, r, c = triu_pattern(n)
        self._r, self._c = r, c
        P.data[:] = sc.Hs[r, c]
        A = sp.vstack([sp.identity(n), -sp.identity(n)], format="csc")
        return clarabel.DefaultSolver(P, sc.mfs, A, _b(sc), [clarabel.NonnegativeConeT(2 * n)],
                                      self.settings)

    def _update(self, solver: clarabel.DefaultSolver, sc: Scaler) -> None:
        solver.update(P=sc.Hs[self._r, self._c], q=sc.mfs, b=_b(sc))

    def _answer(self, solver: clarabel.DefaultSolver, n: int) -> Answer:
        res = solver.solve()
        it = int(res.iterations)
        x = np.asarray(res.x) if res.x is not None else None
        # compute_ns stays -1: Clarabel's solve_time is its root timer, setup included (measured
        # 79-102 us against 33-85 us of wall time for the whole update + solve), not this solve
        return Answer(x, res.status == _SOLVED, str(res.status), it,
                      self._flops(n, 2 * n, it, "refactor", setup="kkt"), res.status == _MAX_ITER)


def _b(sc: Scaler) -> np.ndarray:
    """The cone constraint's right-hand side ``[ub; -lb]`` (scaled)."""
    return np.concatenate((sc.ubs, -sc.lbs))
