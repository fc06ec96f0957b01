"""``proxqp``: ProxQP (proxsuite 0.8, dense backend, proximal augmented Lagrangian), init once.

Formulation: ``proxqp.dense.QP(n, 0, 0, box_constraints=True)``: ``min 1/2 u'Hu + g'u`` with
``g = -f`` and the box given as ``l_box = lb``, ``u_box = ub`` (ProxQP's native box
constraints, no constraint matrix). ``init`` on the first call (or when ``n`` changes), then
``update(H, g, l_box, u_box)`` + ``solve()`` every call.

The steps around the solver (scaling, set up once or update, certificate) are
:class:`allocators.external.UpdatedQp`'s; this module says only what is the solver's own.

Settings, and why:

- ``eps_abs = 1e-11``, ``eps_rel = 0``: at 1e-9 the relative objective gap reached 5.7e-9
  (cold) and 7.3e-7 (warm start) on the seed-like problems;
- ``check_duality_gap = True`` with ``eps_duality_gap_abs = 1e-11``, ``eps_duality_gap_rel = 0``:
  without it ProxQP stops with small primal/dual residuals but a wrong active set (the SPEC
  hazard: "solved" while far from the optimum). Measured on 750 seed-like problems:
  eps 1e-9 without the gap test: 31 warm-started solves above a 1e-9 gap; with it at 1e-11:
  none, in any initial-guess mode;
- ``initial_guess = EQUALITY_CONSTRAINED_INITIAL_GUESS`` (the default, ``warm_start=False``):
  the measured median was 12 us against 17 us for ``WARM_START_WITH_PREVIOUS_RESULT``, with
  the same iteration counts (2-3): warm start does not help at n = 4, so it is off.
  ``warm_start=True`` selects it, with the proxsuite 0.8.0 segfault avoided: the first
  ``solve()`` after ``init`` always runs with ``NO_INITIAL_GUESS``, and only then is the
  initial guess switched to the previous result (``update()`` + ``solve()`` under
  ``WARM_START_WITH_PREVIOUS_RESULT`` before any first solve crashes the process);
- ``max_iter = 1000``, ``verbose = False``.

Status is never trusted (:mod:`allocators.verify`): a "solved" point that fails the natural
residual check is ``failed`` with the residuals in ``extras["reason"]``.

Iterations: ProxQP's inner iterations (``results.info.iter``).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, n, iter, "solve",
setup="kkt")`` plus one (2n)x(2n) Cholesky per mu update (``info.mu_updates``): the dense
backend refactorises only when the proximal parameters change.
"""

from __future__ import annotations

from proxsuite import proxqp

from .external import Answer, UpdatedQp
from .flops import cholesky_flops
from .registry import register
from .scaling import Scaler
from .verify import ns_of

EPS = 1e-11
_SOLVED = proxqp.PROXQP_SOLVED
_MAX_ITER = proxqp.PROXQP_MAX_ITER_REACHED


def configure(qp: proxqp.dense.QP, eps: float = EPS) -> None:
    """Apply this module's settings to a ProxQP dense solver (shared with the benchmark)."""
    s = qp.settings
    s.eps_abs = eps
    s.eps_rel = 0.0
    s.check_duality_gap = True
    s.eps_duality_gap_abs = eps
    s.eps_duality_gap_rel = 0.0
    s.max_iter = 1000
    s.verbose = False
    s.compute_timings = True  # info.solve_time (us): AllocationResult.compute_ns


@register("proxqp")
class ProxQp(UpdatedQp):
    """ProxQP dense with native box constraints, init once then update; residuals checked."""

    description = "ProxQP dense (eps 1e-11, duality-gap test), native box, update API"

    def __init__(self, warm_start: bool = False, eps: float = EPS) -> None:
        super().__init__()
        self.warm_start = bool(warm_start)
        self.eps = float(eps)

    def _setup(self, sc: Scaler) -> proxqp.dense.QP:
        n = sc.n
        qp = proxqp.dense.QP(n, 0, 0, True)
        configure(qp, self.eps)
        # first solve never warm-starts (proxsuite 0.8.0 segfault, see module docstring)
        guess = proxqp.InitialGuess
        qp.settings.initial_guess = (guess.NO_INITIAL_GUESS if self.warm_start
                                     else guess.EQUALITY_CONSTRAINED_INITIAL_GUESS)
        qp.init(sc.Hs, sc.mfs, None, None, None, None, None, sc.lbs, sc.ubs)
        qp.solve()
        if self.warm_start:
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._refactor = cholesky_flops(2 * n)
        return qp  # kept only once init and the first solve went through

    def _update(self, qp: proxqp.dense.QP, sc: Scaler) -> None:
        qp.update(H=sc.Hs, g=sc.mfs, l_box=sc.lbs, u_box=sc.ubs)
        qp.solve()

    def _answer(self, qp: proxqp.dense.QP, n: int) -> Answer:  # solved by _setup / _update
        info = qp.results.info
        it = int(info.iter)
        fl = self._flops(n, n, it, "solve", setup="kkt",
                         extra=int(info.mu_updates) * self._refactor)
        st = info.status
        return Answer(qp.results.x, st == _SOLVED, str(st), it, fl, st == _MAX_ITER,
                      ns_of(info.solve_time * 1e-6))  # ProxQP's own solve time [us]
