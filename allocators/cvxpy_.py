"""cvxpy formulations: the WLS problem and three alternative allocation criteria.

Each is a cvxpy ``Problem`` built once per instance (on the first call, or when ``m``/``n``
change) with every datum a ``Parameter``, DPP-compliant (``problem.is_dpp()`` is asserted),
so later calls only write the Parameters and re-solve (no re-canonicalisation). The
quadratic terms use the factorisation trick: ``1/2 |Bu - v|^2_Wv = 1/2 |S_v B u - S_v v|^2``
with ``S_v = Wv^{1/2}`` (``sqrt`` of the diagonal, else the symmetric square root from
``eigh``), so ``S_v B`` (an (m, n) Parameter) multiplies the variable, which DPP allows;
likewise ``S_u = Wu^{1/2}`` for the effort.

The solver is the ``@variant``: ``cvxpy_wls@osqp``; the default is Clarabel for every
formulation (it solves LPs, QPs and SOCPs, and is cvxpy's own default). For ``cvxpy_wls``
the tolerances are set tight per solver (:data:`SOLVER_OPTS`, the native backends' values;
other installed cvxpy solvers run at their defaults). The LP formulations run at the
solver's defaults (Clarabel 1e-8): at the WLS's 1e-12 the thin feasible sets of the
``cvxpy_lex`` stages ended ``optimal_inaccurate`` on 99 of 250 problems, and their own
tolerances (``LEX_RTOL``, ``FEAS_TOL``) are far looser than 1e-8.

Timing: the first call includes cvxpy's compilation of the problem (5-20 ms); it is
reported in ``extras["compile_ns"]`` (``problem.compilation_time`` of that call) with
``extras["first_call"] = True``; later calls report their (small) parameter-substitution
time there. ``solve_ns`` is the whole call as for every allocator. Re-solves cost about 1 ms
of cvxpy overhead (SPEC hazards).

Formulations:

- ``cvxpy_wls``: Eq 91 + box, the same optimum as the QP backends; checked by
  :mod:`allocators.verify` like them (exact flag by the conformance test);
- ``cvxpy_l1``: ``min |S_v (Bu - v)|_1 + |S_u (u - ud)|_1``, ``lb <= u <= ub``: 1-norm
  allocation error plus 1-norm effort, an LP (after cvxpy's epigraph reformulation);
- ``cvxpy_linf``: ``min |S_v (Bu - v)|_inf + TIE_BREAK |S_u (u - ud)|_1`` with
  ``TIE_BREAK = 1e-3``: minimax (weighted) allocation error; the small effort term picks,
  among (near-)minimax points, one of small effort (without it the LP optimum is not
  unique whenever the error can be driven to zero);
- ``cvxpy_lex``: lexicographic: the rows of ``Bu - v`` in order of decreasing weight
  ``diag(Wv)`` (the seed's ``w_v1 << w_v2`` puts the yaw moment first, then the
  longitudinal force), each stage minimising ``|(Bu - v)_i|`` subject to the box and to
  every earlier row held within ``|(Bu - v)_j| <= e_j* + LEX_RTOL * scale_j`` of its stage
  optimum ``e_j*`` (``scale_j = |v_j| + sum_k |B_jk| max(|lb_k|, |ub_k|)``, the size of that
  row's terms; ``LEX_RTOL = 1e-6``; each row is passed to the solver divided by ``scale_j``,
  which keeps the stage LPs well scaled: unscaled, Clarabel ended 2 of 250 stage solves
  ``optimal_inaccurate``). The solver is given half that tolerance (``e_j*/scale_j +
  LEX_RTOL/2``) and the check allows all of it, a margin for the solver's own constraint
  error (about 3e-7 relative measured at Clarabel's default 1e-8); a last stage minimises the effort
  ``1/2 |S_u (u - ud)|^2`` with all rows held. ``m + 1`` solves per call.

The non-WLS ones solve a different problem, so they are ``exact = False`` and
``converges = False``; their own checks are feasibility (bound violation within
``FEAS_TOL``, then clipped into the box) and, for ``cvxpy_lex``, the stage property: the
returned ``u`` holds every stage's optimum within its tolerance. A solver status other than
optimal, or a failed check, gives ``failed`` with ``extras["reason"]``.

Iterations: the solver's iteration count (``solver_stats.num_iters``; summed over the
stages of ``cvxpy_lex``). Flops (estimate, ``flops_exact=False``): the Clarabel model of
``flops.qp_estimate(nv, nc, iter, "refactor", setup="kkt")`` with ``nv``/``nc`` the scalar
variables and constraints of the cvxpy problem (before canonicalisation).
"""

from __future__ import annotations

import importlib.util
import warnings
from typing import Any, ClassVar

import numpy as np

from .base import Allocator
from .problem import AllocationProblem, AllocationResult, Status
from .registry import RegistryError, register
from .scaling import Scaler
from .verify import DEFAULT_TOL, FlopModel, finish, finish_scaled

if importlib.util.find_spec("cvxpy") is None:  # the builtins guard skips this module
    raise ModuleNotFoundError("No module named 'cvxpy'", name="cvxpy")

DEFAULT_SOLVER = "CLARABEL"
TIE_BREAK = 1e-3
LEX_RTOL = 1e-6
FEAS_TOL = 1e-7

#: solver options passed by ``problem.solve`` (same tolerances as the native backends)
SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "CLARABEL": dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, tol_ktratio=1e-10,
                     max_step_fraction=0.999, max_iter=200),
    "OSQP": dict(eps_abs=1e-9, eps_rel=1e-9, polishing=True, check_termination=1, max_iter=20000),
    "PIQP": dict(eps_abs=1e-12, eps_rel=1e-12),
    "PROXQP": dict(eps_abs=1e-11, eps_rel=0.0),
    "SCS": dict(eps_abs=1e-9, eps_rel=1e-9, max_iters=100000),
}


def _sqrtm_psd(W: np.ndarray) -> np.ndarray:
    """Symmetric square root of a PSD matrix (sqrt of the diagonal when it is diagonal)."""
    d = np.diagonal(W)
    if not np.any(W - np.diag(d)):
        return np.diag(np.sqrt(np.maximum(d, 0.0)))
    lam, Q = np.linalg.eigh(W)
    return (Q * np.sqrt(np.maximum(lam, 0.0))) @ Q.T


class _CvxpyAllocator(Allocator):
    """Shared machinery: the Parameters, the solver choice, compile-time bookkeeping."""

    finite_by_construction = True  # _solve_raw and verify.finish never return a non-finite u
    exact = False
    converges = False
    bound_tol = 0.0
    solution_tol = 1e-6
    tight: ClassVar[bool] = False  # use SOLVER_OPTS (the WLS formulation) or solver defaults

    def __init__(self, variant: str | None = None) -> None:
        super().__init__()
        import cvxpy as cp

        self._cp = cp
        solver = (variant or DEFAULT_SOLVER).upper()
        installed = cp.installed_solvers()
        if solver not in installed:
            raise RegistryError(
                f"{self.name or type(self).__name__}@{variant}: cvxpy solver {solver!r} is not "
                f"installed; installed: {', '.join(installed)}"
            )
        self.solver = solver
        self.solver_opts = SOLVER_OPTS.get(solver, {}) if self.tight else {}
        self._flops = FlopModel()
        self._shape: tuple[int, int] | None = None
        self.compile_ns_first: int | None = None
        self._scaler = Scaler()

    def reset(self) -> None:
        """Forget the compiled problem and the solver's warm state (rebuilt on the next call)."""
        self._shape = None

    # -- parameters shared by every formulation --------------------------------------
    def _make_params(self, m: int, n: int) -> None:
        cp = self._cp
        self.u = cp.Variable(n)
        self.SvB = cp.Parameter((m, n))  # Wv^{1/2} B
        self.Svv = cp.Parameter(m)  # Wv^{1/2} v
        self.Su = cp.Parameter((n, n))  # Wu^{1/2}
        self.Suud = cp.Parameter(n)  # Wu^{1/2} ud
        self.lb = cp.Parameter(n)
        self.ub = cp.Parameter(n)
        self.box = [self.u >= self.lb, self.u <= self.ub]

    def _set_params(self, p: AllocationProblem) -> None:
        Sv = _sqrtm_psd(p.Wv)
        Su = _sqrtm_psd(p.Wu)
        self.SvB.value = Sv @ p.B
        self.Svv.value = Sv @ p.v
        self.Su.value = Su
        self.Suud.value = Su @ p.ud
        self.lb.value = p.lb
        self.ub.value = p.ub

    def _build(self, p: AllocationProblem) -> None:  # pragma: no cover
        raise NotImplementedError

    def _ensure(self, p: AllocationProblem) -> None:
        if self._shape != (p.m, p.n) or self._needs_rebuild(p):
            self._make_params(p.m, p.n)
            self._build(p)
            self._shape = (p.m, p.n)
            self._first = True

    def _needs_rebuild(self, p: AllocationProblem) -> bool:
        return False

    def _run(self, prob: Any) -> tuple[str, int, int, int]:
        """Solve one cvxpy problem; (status, iterations, compile_ns, solver_ns)."""
        try:
            with warnings.catch_warnings():  # "Solution may be inaccurate": our status says it
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=self.solver, warm_start=True, **self.solver_opts)
        except self._cp.error.SolverError as exc:
            return f"SolverError: {exc}", 0, 0, 0
        st = prob.solver_stats
        it = int(st.num_iters or 0) if st is not None else 0
        comp = int(1e9 * (prob.compilation_time or 0.0))
        sol = int(1e9 * (st.solve_time or 0.0)) if st is not None and st.solve_time else 0
        return str(prob.status), it, comp, sol

    def _timing_extras(self, comp: int, sol: int) -> dict[str, Any]:
        first = self._first
        self._first = False
        if first:
            self.compile_ns_first = comp
        return {"compile_ns": comp, "solver_ns": sol, "first_call": first, "solver": self.solver}

    def _flop_estimate(self, prob: Any, it: int) -> int:
        sm = prob.size_metrics
        nc = int(sm.num_scalar_eq_constr + sm.num_scalar_leq_constr)
        return self._flops(int(sm.num_scalar_variables), nc, it, "refactor", "kkt")

    def _feasible(self, p: AllocationProblem, x: Any, status: str, it: int, fl: int,
                  ex: dict[str, Any]) -> tuple[AllocationResult | None, np.ndarray | None]:
        """Shared feasibility check of the non-WLS formulations: (failed result | None, u)."""
        ex["solver_status"] = status
        if x is None or not np.all(np.isfinite(x)):
            ex["reason"] = f"no solution (cvxpy status {status})"
            return AllocationResult(np.clip(p.ud, p.lb, p.ub), Status.FAILED, it, fl, False,
                                    extras=ex), None
        u = np.array(x, dtype=np.float64)
        bv = float(max(0.0, np.max(p.lb - u), np.max(u - p.ub)))
        ex["raw_bound_violation"] = bv
        tol = FEAS_TOL * max(1.0, float(np.max(p.ub - p.lb)))
        u = np.clip(u, p.lb, p.ub)
        if bv > tol:
            ex["reason"] = f"bound violation {bv:.3e} > {tol:.1e} (cvxpy status {status})"
            return AllocationResult(u, Status.FAILED, it, fl, False, extras=ex), None
        if status != "optimal":
            ex["reason"] = f"cvxpy status {status!r}"
            return AllocationResult(u, Status.FAILED, it, fl, False, extras=ex), None
        return None, u


@register("cvxpy_wls")
class CvxpyWls(_CvxpyAllocator):
    """Eq 91 + box as a DPP cvxpy problem (factorised weights); residuals checked."""

    description = ("cvxpy, Eq 91 + box (DPP Parameters, factorised weights); "
                   "@solver, default clarabel")
    exact = True
    converges = True
    solution_tol = 1e-7
    tight = True

    def _build(self, p: AllocationProblem) -> None:
        cp = self._cp
        obj = 0.5 * cp.sum_squares(self.SvB @ self.u - self.Svv) + \
            0.5 * cp.sum_squares(self.Su @ self.u - self.Suud)
        self.prob = cp.Problem(cp.Minimize(obj), self.box)
        assert self.prob.is_dpp()

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        self._ensure(p)
        # scaled as every external backend (allocators.scaling): u = d x, the objective times
        # c = 1/s^2 (the factors times sqrt(c)); the minimiser is unchanged
        sc = self._scaler
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        d = sc.d
        rc = 1.0 / (d[0] * np.sqrt(p.H[0, 0]))  # sqrt(c) = 1/s, since d_0 = s / sqrt(H_00)
        Sv = _sqrtm_psd(p.Wv)
        Su = _sqrtm_psd(p.Wu)
        self.SvB.value = rc * (Sv @ p.B) * d[None, :]
        self.Svv.value = rc * (Sv @ p.v)
        self.Su.value = rc * Su * d[None, :]
        self.Suud.value = rc * (Su @ p.ud)
        self.lb.value = sc.lbs.copy()
        self.ub.value = sc.ubs.copy()
        status, it, comp, sol = self._run(self.prob)
        ex = self._timing_extras(comp, sol)
        fl = self._flop_estimate(self.prob, it)
        ok = status == "optimal"
        return finish_scaled(p, sc, self.u.value, ok, status, it, fl, tol=DEFAULT_TOL,
                      max_iter_hit=status == "user_limit", extras=ex)


@register("cvxpy_l1")
class CvxpyL1(_CvxpyAllocator):
    """1-norm allocation error + 1-norm effort (an LP); a different criterion from Eq 91."""

    description = "cvxpy LP: |Wv^1/2 (Bu-v)|_1 + |Wu^1/2 (u-ud)|_1 in the box (not Eq 91)"

    def _build(self, p: AllocationProblem) -> None:
        cp = self._cp
        obj = cp.norm1(self.SvB @ self.u - self.Svv) + cp.norm1(self.Su @ self.u - self.Suud)
        self.prob = cp.Problem(cp.Minimize(obj), self.box)
        assert self.prob.is_dpp()

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        self._ensure(p)
        self._set_params(p)
        status, it, comp, sol = self._run(self.prob)
        ex = self._timing_extras(comp, sol)
        fl = self._flop_estimate(self.prob, it)
        bad, u = self._feasible(p, self.u.value, status, it, fl, ex)
        if bad is not None:
            return bad
        ex["objective"] = float(self.prob.value)
        return AllocationResult(u, Status.OPTIMAL, it, fl, False, extras=ex)


@register("cvxpy_linf")
class CvxpyLinf(CvxpyL1):
    """Minimax (weighted) allocation error + a 1e-3 effort tie-break (an LP)."""

    description = ("cvxpy LP: min |Wv^1/2 (Bu-v)|_inf + 1e-3 |Wu^1/2 (u-ud)|_1 in the box "
                   "(not Eq 91)")

    def _build(self, p: AllocationProblem) -> None:
        cp = self._cp
        obj = cp.norm_inf(self.SvB @ self.u - self.Svv) + \
            TIE_BREAK * cp.norm1(self.Su @ self.u - self.Suud)
        self.prob = cp.Problem(cp.Minimize(obj), self.box)
        assert self.prob.is_dpp()


def lex_order(Wv: np.ndarray) -> tuple[int, ...]:
    """Rows of ``Bu - v`` by decreasing weight ``diag(Wv)`` (stable: ties keep index order)."""
    return tuple(int(i) for i in np.argsort(-np.diagonal(Wv), kind="stable"))


@register("cvxpy_lex")
class CvxpyLex(_CvxpyAllocator):
    """Lexicographic: heaviest-weighted row of Bu - v first (yaw), then the next, then effort."""

    description = ("cvxpy lexicographic: |Mz error|, then |Fx error| (rows by decreasing Wv), "
                   "then effort, each stage held within 1e-6 (not Eq 91)")

    def _needs_rebuild(self, p: AllocationProblem) -> bool:
        return lex_order(p.Wv) != getattr(self, "order", None)

    def _make_params(self, m: int, n: int) -> None:
        super()._make_params(m, n)
        cp = self._cp
        self.Bp = cp.Parameter((m, n))
        self.vp = cp.Parameter(m)
        self.hold = cp.Parameter(m, nonneg=True)

    def _build(self, p: AllocationProblem) -> None:
        cp = self._cp
        self.order = lex_order(p.Wv)
        r = self.Bp @ self.u - self.vp
        self.stages = []
        for k, i in enumerate(self.order):
            cons = list(self.box) + [cp.abs(r[j]) <= self.hold[j] for j in self.order[:k]]
            self.stages.append(cp.Problem(cp.Minimize(cp.abs(r[i])), cons))
        cons = list(self.box) + [cp.abs(r[j]) <= self.hold[j] for j in self.order]
        effort = 0.5 * cp.sum_squares(self.Su @ self.u - self.Suud)
        self.stages.append(cp.Problem(cp.Minimize(effort), cons))
        assert all(s.is_dpp() for s in self.stages)

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        self._ensure(p)
        self._set_params(p)
        amax = np.maximum(np.abs(p.lb), np.abs(p.ub))
        scale = np.maximum(np.abs(p.v) + np.abs(p.B) @ amax, 1e-300)
        # each row is solved divided by its scale (dimensionless, O(1)): conditioning
        self.Bp.value = p.B / scale[:, None]
        self.vp.value = p.v / scale
        tol = LEX_RTOL * scale
        hold = np.zeros(p.m)
        stage_opt = np.zeros(p.m)
        it_total = comp_total = sol_total = fl = 0
        status = "optimal"
        for k, prob in enumerate(self.stages):
            self.hold.value = hold.copy()
            status, it, comp, sol = self._run(prob)
            it_total += it
            comp_total += comp
            sol_total += sol
            fl += self._flop_estimate(prob, it)
            if status != "optimal":
                break
            if k < p.m:
                i = self.order[k]
                stage_opt[i] = max(float(prob.value), 0.0) * scale[i]
                hold[i] = stage_opt[i] / scale[i] + 0.5 * LEX_RTOL  # margin for solver error
        ex = self._timing_extras(comp_total, sol_total)
        ex["order"] = self.order
        ex["stage_optimum"] = stage_opt
        ex["stage_tol"] = tol
        bad, u = self._feasible(p, self.u.value, status, it_total, fl, ex)
        if bad is not None:
            return bad
        err = np.abs(p.B @ u - p.v)
        # the stage property: every row within its stage optimum + tolerance (+ rounding)
        slack = err - (stage_opt + tol) - 1e-9 * np.maximum(scale, 1.0)
        if np.any(slack > 0):
            j = int(np.argmax(slack))
            ex["reason"] = (f"stage property violated: row {j} error {err[j]:.6g} > stage optimum "
                            f"{stage_opt[j]:.6g} + {tol[j]:.1e}")
            return AllocationResult(u, Status.FAILED, it_total, fl, False, extras=ex)
        return AllocationResult(u, Status.OPTIMAL, it_total, fl, False, extras=ex)
