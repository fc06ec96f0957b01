"""Conformance suite for allocators: ``check_allocator(cls)`` (in the manner of scikit-learn's
``check_estimator``), and the problem generators it uses.

A plugin author runs::

    from allocators.testing import check_allocator, parametrize_with_checks
    check_allocator(MyAllocator)          # runs every check; one AssertionError lists all failures

    @parametrize_with_checks([MyAllocator])   # or: one pytest test per (allocator, check)
    def test_my_allocator(allocator, check):
        check(allocator)

Tolerances are the suite's (:data:`BOUND_TOL`, :data:`EXACT_GAP_SEED`, :data:`EXACT_GAP_RANGE`,
:data:`CLOSED_FORM_TOL`), not declared by the allocator under test; what an allocator
declares is only what it claims to be (``exact``, ``converges``, ``needs_context``). Besides
the seed-like problems below, the property-based checks (hypothesis; a small, derandomised
example count so CI stays fast) draw problems over the whole well-posed range of
:mod:`allocators.generators` (physical units to condition 1e8, and well-scaled ones), and
extreme but valid problems (H near overflow, a weight near the definiteness limit, a box of
zero width) probe what the allocator does with bad results of its own.

The problems are shaped like the seed's (Section 5.3.3): two virtual controls (net
longitudinal force, yaw moment), four wheel slips, ``B`` built from per-wheel force-slip
stiffnesses as in Eq 93, yaw weighted far above force (Eq 94, ``w_v1 << w_v2``), a small
effort weight, and a slip box. Sequences drift smoothly step to step, the way a closed loop
produces them; about 30% of the problems have an active bound. No vehicle code is imported:
the numbers below are synthetic but of the seed's orders of magnitude.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import Allocator
from .checks import bound_violation, objective_gap
from .exact import solve_exact
from .generators import _A, _B, _HALF_T, b_matrix, physical_problems, well_scaled_problems
from .problem import AllocationContext, AllocationError, AllocationProblem, AllocationResult, Status

#: the suite's tolerances (the same for every allocator)
BOUND_TOL = 1e-9  # bound violation, times max(1, box width)
EXACT_GAP_SEED = 1e-9  # relative objective gap of an exact allocator on seed-like problems
EXACT_GAP_RANGE = 1e-6  # ... of any `optimal` answer of an exact allocator over the whole range
CLOSED_FORM_TOL = {True: 1e-7, False: 1e-3}  # |u - H^-1 f| relative, exact / other convergent
#: hypothesis examples per property (small: the suite runs in CI for every built-in)
EXAMPLES = 15

# Synthetic geometry and weights (orders of magnitude of the seed's SUV; chosen)
_FZ0 = 2200 * 9.81 / 4  # static wheel load [N]
WV_SEED = np.diag([1.0e-8, 1.0e-6])  # Eq 94: force (1/1e4 N)^2, yaw 100x that: w_v1 << w_v2
WU_SEED = 20.0 * np.eye(4)  # Eq 95: small effort weight (contraction ~0.99 for fixed point)


def seed_like_sequence(
    count: int = 300, seed: int = 0, ud_nonzero: bool = False
) -> list[AllocationProblem]:
    """A smooth sequence of seed-shaped problems (the way a closed loop produces them).

    Loads, stiffnesses, steer angle, slip bounds and demands drift as sums of slow sinusoids
    with small noise; demands are scaled so that about 30% of problems have an active bound.
    Each carries an :class:`AllocationContext` (turn direction from the steer angle,
    over/understeer from the sign of the demanded yaw moment against the turn).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(count) * 1e-2  # every 10th control step of a 1 kHz loop
    def drift(nsig: int, amp: float, base: float) -> np.ndarray:
        f = rng.uniform(0.3, 3.0, size=nsig)
        ph = rng.uniform(0, 2 * np.pi, size=nsig)
        a = rng.uniform(0.3, 1.0, size=nsig)
        sig = np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]), 0)
        return base + amp * sig / np.sum(a)
    ax = drift(3, 4.0, 0.0)
    ay = drift(3, 6.0, 0.0)
    delta = drift(3, 0.08, 0.0)
    fx_d = drift(4, 3.8e4, 0.0)
    mz_d = drift(4, 1.9e4, 0.0)
    thr = np.clip(drift(2, 0.05, 0.12), 0.04, 0.2)
    stiff = [np.clip(drift(2, 4.0, 9.0), 2.0, 14.0) for _ in range(4)]
    probs = []
    for i in range(count):
        dfz_x = 2200 * 0.58 * ax[i] / (2 * (_A + _B))  # Eq 53-56-like load transfer
        dfz_y = 2200 * 0.58 * ay[i] / (2 * 2 * _HALF_T)
        fz = _FZ0 + np.array([-dfz_x - dfz_y, -dfz_x + dfz_y, dfz_x - dfz_y, dfz_x + dfz_y])
        fz = np.maximum(fz, 200.0)
        k = np.array([stiff[j][i] for j in range(4)]) * fz * (1 + 0.01 * rng.standard_normal(4))
        ky = -0.15 * k * np.tanh(ay[i] / 4.0)
        B = b_matrix(k, ky, float(delta[i]))
        v = np.array([fx_d[i], mz_d[i]]) * (1 + 0.02 * rng.standard_normal(2))
        ub = np.full(4, thr[i])
        lb = -ub
        ud = np.clip(0.02 * rng.standard_normal(4), lb, ub) if ud_nonzero else None
        turn = int(np.sign(delta[i])) if abs(delta[i]) > 1e-3 else 0
        over = None if turn == 0 else bool(np.sign(mz_d[i]) == -turn)
        ctx = AllocationContext(turn=turn, oversteer=over, delta=float(delta[i]))
        probs.append(AllocationProblem(B, v, WV_SEED, WU_SEED, lb, ub, ud, ctx))
    return probs


def random_problems(count: int = 300, seed: int = 0) -> list[AllocationProblem]:
    """I.i.d. seed-shaped problems (no drift): independent draws of the same quantities."""
    rng = np.random.default_rng(seed)
    probs = []
    for _ in range(count):
        fz = _FZ0 * rng.uniform(0.4, 1.6, size=4)
        k = rng.uniform(2.0, 14.0, size=4) * fz
        ky = -0.15 * k * rng.uniform(-1, 1)
        delta = rng.uniform(-0.1, 0.1)
        B = b_matrix(k, ky, delta)
        v = np.array([rng.uniform(-1.5e4, 1.5e4), rng.uniform(-8e3, 8e3)])
        ub = np.full(4, rng.uniform(0.04, 0.2))
        turn = int(np.sign(delta))
        ctx = AllocationContext(turn=turn, oversteer=bool(rng.integers(2)), delta=float(delta))
        probs.append(AllocationProblem(B, v, WV_SEED, WU_SEED, -ub, ub, None, ctx))
    return probs


def degenerate_problems() -> list[AllocationProblem]:
    """A zero column and a rank-1 B (Wu positive definite keeps the optimum unique)."""
    B0 = b_matrix(np.array([6e4, 5e4, 4e4, 7e4]), np.zeros(4), 0.05)
    B_zero = B0.copy()
    B_zero[:, 2] = 0.0
    B_rank1 = np.outer([1.0, 0.5], [3e4, -2e4, 1e4, 4e4])
    ub = np.full(4, 0.1)
    ctx = AllocationContext(turn=1, oversteer=True, delta=0.05)
    v = np.array([8e3, -4e3])
    return [
        AllocationProblem(B_zero, v, WV_SEED, WU_SEED, -ub, ub, None, ctx),
        AllocationProblem(B_rank1, v, WV_SEED, WU_SEED, -ub, ub, None, ctx),
    ]


def well_conditioned_unconstrained(seed: int = 0) -> list[AllocationProblem]:
    """Problems whose box is inactive and whose effort weight is comparable to B'WvB, so an
    iterative method converges quickly: for the closed-form check ``u = H^-1 f``."""
    rng = np.random.default_rng(seed)
    probs = []
    for _ in range(10):
        B = b_matrix(rng.uniform(3e4, 7e4, size=4), np.zeros(4), rng.uniform(-0.05, 0.05))
        v = np.array([rng.uniform(-5e3, 5e3), rng.uniform(-3e3, 3e3)])
        Wu = 2.0e3 * np.eye(4)
        ud = rng.uniform(-0.01, 0.01, size=4)
        ub = np.full(4, 10.0)
        ctx = AllocationContext(turn=1, oversteer=True, delta=0.0)
        probs.append(AllocationProblem(B, v, WV_SEED, Wu, -ub, ub, ud, ctx))
    return probs



@dataclass
class CheckReport:
    """What ``check_allocator`` measured (returned when every check passes)."""

    name: str
    checks: list[str] = field(default_factory=list)
    max_bound_violation: float = 0.0
    gap_median: float = float("nan")
    gap_max: float = float("nan")

    def __str__(self) -> str:
        return (f"{self.name}: {len(self.checks)} checks passed; max bound violation "
                f"{self.max_bound_violation:.2e}; gap median {self.gap_median:.2e} "
                f"max {self.gap_max:.2e}")


class _Ctx:
    """Shared state of one suite run on one allocator (problem sets and warm results cached)."""

    def __init__(self, cls: Callable[[], Allocator], count: int, seed: int) -> None:
        self.cls = cls
        self.count = count
        self.seed = seed
        self.inst = cls()
        self.name = getattr(self.inst, "name", "") or type(self.inst).__name__
        self.exact = bool(getattr(self.inst, "exact", False))
        self.converges = bool(getattr(self.inst, "converges", True))
        self.report = CheckReport(self.name)
        self._seq: list[AllocationProblem] | None = None
        self._res: list[AllocationResult] | None = None

    @property
    def seq(self) -> list[AllocationProblem]:
        if self._seq is None:
            self._seq = seed_like_sequence(self.count, self.seed)
        return self._seq

    @property
    def results(self) -> list[AllocationResult]:
        if self._res is None:
            inst = self.cls()
            self._res = [inst.allocate(p) for p in self.seq]
        return self._res


def _fail(name: str, check: str, msg: str) -> AssertionError:
    return AssertionError(f"check_allocator({name}) failed [{check}]: {msg}")


def _sane(ctx: _Ctx, check: str, where: str, p: AllocationProblem, r: object) -> AllocationResult:
    """Every result, whatever the problem: an AllocationResult with a status of the enum,
    a finite u of shape (n,) inside the box (suite tolerance)."""
    if not isinstance(r, AllocationResult):
        raise _fail(ctx.name, check, f"{where}: returned {type(r).__name__}, not an AllocationResult")
    if r.status not in tuple(Status):
        raise _fail(ctx.name, check, f"{where}: status {r.status!r} is not one of {list(map(str, Status))}")
    u = np.asarray(r.u)
    if u.shape != (p.n,):
        raise _fail(ctx.name, check, f"{where}: u has shape {u.shape}, expected ({p.n},)")
    if not np.all(np.isfinite(u)):
        raise _fail(ctx.name, check, f"{where}: non-finite u returned as {r.status}")
    bv = bound_violation(p, u)
    lim = BOUND_TOL * max(1.0, float(np.max(p.ub - p.lb)))
    if bv > lim:
        raise _fail(ctx.name, check, f"{where}: bound violation {bv:.3e} > {lim:.1e} (status {r.status})")
    return r


def _bad_problems(base: AllocationProblem) -> list[tuple[str, Callable[[], AllocationProblem]]]:
    B, v, Wv, Wu, lb, ub = base.B, base.v, base.Wv, base.Wu, base.lb, base.ub
    nanB = B.copy()
    nanB[0, 0] = np.nan
    return [
        ("B", lambda: AllocationProblem(nanB, v, Wv, Wu, lb, ub)),
        ("v", lambda: AllocationProblem(B, np.array([np.inf, 0.0]), Wv, Wu, lb, ub)),
        ("v", lambda: AllocationProblem(B, np.zeros(3), Wv, Wu, lb, ub)),
        ("lb", lambda: AllocationProblem(B, v, Wv, Wu, ub + 1.0, ub)),
        ("Wv", lambda: AllocationProblem(B, v, -Wv, Wu, lb, ub)),
        ("Wu", lambda: AllocationProblem(B, v, Wv, np.zeros((4, 4)), lb, ub)),
        ("Wu", lambda: AllocationProblem(B, v, Wv, np.eye(4) + 2.0 * np.eye(4, k=1) + 2.0 * np.eye(4, k=-1), lb, ub)),
        ("Wu", lambda: AllocationProblem(B, v, Wv, np.eye(4) + np.eye(4, k=1), lb, ub)),
        ("ud", lambda: AllocationProblem(B, v, Wv, Wu, lb, ub, np.zeros(5))),
        ("B", lambda: AllocationProblem(B.astype(complex) * (1 + 1e-3j), v, Wv, Wu, lb, ub)),
        ("H", lambda: AllocationProblem(B * 1e160, v, Wv, Wu, lb, ub)),
        ("f", lambda: AllocationProblem(B * 1e100, v * 1e300, Wv, Wu, lb, ub)),
    ]


# --- the checks: each takes (factory, ctx) and raises AssertionError -------------------------

def check_interface(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    if not isinstance(ctx.inst, Allocator):
        raise _fail(ctx.name, "interface", "not an allocators.Allocator instance")
    try:
        ctx.inst.allocate("not a problem")  # type: ignore[arg-type]
    except AllocationError:
        pass
    else:
        raise _fail(ctx.name, "interface", "allocate() accepted a non-problem")


def check_bad_input(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """Bad problems raise AllocationError naming the field before any allocator runs."""
    for fieldname, make in _bad_problems(ctx.seq[0]):
        try:
            make()
        except AllocationError as exc:
            if fieldname not in str(exc):
                raise _fail(ctx.name, "bad input", f"message {exc!s} does not name {fieldname}") from None
        else:
            raise _fail(ctx.name, "bad input", f"a bad {fieldname} was accepted")


def check_bounds(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """Bounds, shape, finiteness and status on the smooth sequence (warm, as in a loop)."""
    worst = 0.0
    for i, (p, r) in enumerate(zip(ctx.seq, ctx.results, strict=True)):
        _sane(ctx, "bounds", f"problem {i}", p, r)
        worst = max(worst, bound_violation(p, r.u))
    ctx.report.max_bound_violation = worst


def check_determinism(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    again = cls()
    for i, (p, r) in enumerate(zip(ctx.seq, ctx.results, strict=True)):
        r2 = again.allocate(p)
        if not np.array_equal(r.u, r2.u):
            raise _fail(ctx.name, "determinism", f"problem {i}: two runs differ by {np.max(np.abs(r.u - r2.u)):.3e}")


#: how far an allocator's own compute time may exceed the wall time of its call: clocks differ
#: (a cycle counter against ``perf_counter_ns``) by a calibration error, and a solver's own
#: timer can start before ours stops (chosen: 5% plus 2 us)
COMPUTE_SLACK = (0.05, 2000)


def check_timings(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """``solve_ns`` is a positive wall time; ``compute_ns`` is -1 (none) or in
    [0, solve_ns + slack] (:data:`COMPUTE_SLACK`)."""
    rel, ab = COMPUTE_SLACK
    for i, r in enumerate(ctx.results):
        if not (isinstance(r.solve_ns, int) and r.solve_ns > 0):
            raise _fail(ctx.name, "timings", f"problem {i}: solve_ns = {r.solve_ns!r}, expected an int > 0")
        c = r.compute_ns
        if not isinstance(c, int | np.integer):
            raise _fail(ctx.name, "timings", f"problem {i}: compute_ns = {c!r}, expected an int")
        if c != -1 and not 0 <= c <= r.solve_ns * (1 + rel) + ab:
            raise _fail(ctx.name, "timings", f"problem {i}: compute_ns = {c} outside [0, solve_ns "
                        f"{r.solve_ns} + slack] (and not -1)")


def check_zero_demand(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    tol = CLOSED_FORM_TOL[ctx.exact]
    for i, p in enumerate(ctx.seq[:20]):
        q = AllocationProblem(p.B, np.zeros(p.m), p.Wv, p.Wu, p.lb, p.ub, None, p.context)
        r = cls().allocate(q)
        if np.max(np.abs(r.u)) > max(tol, 1e-12):
            raise _fail(ctx.name, "zero demand", f"problem {i}: v = 0, ud = 0 gave |u| = {np.max(np.abs(r.u)):.3e}")
    if ctx.converges:
        for i, p in enumerate(well_conditioned_unconstrained(ctx.seed + 1)):
            q = AllocationProblem(p.B, p.B @ p.ud, p.Wv, p.Wu, p.lb, p.ub, p.ud, p.context)
            r = cls().allocate(q)
            err = float(np.max(np.abs(r.u - p.ud)))
            if err > tol:
                raise _fail(ctx.name, "zero demand", f"problem {i}: v = B ud gave |u - ud| = {err:.3e} > {tol:.1e}")


def check_closed_form(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    if not ctx.converges:
        return
    tol = CLOSED_FORM_TOL[ctx.exact]
    for i, p in enumerate(well_conditioned_unconstrained(ctx.seed)):
        u_cf = np.linalg.solve(p.H, p.f)
        r = cls().allocate(p)
        err = float(np.max(np.abs(r.u - u_cf)))
        if err > tol * max(1.0, float(np.max(np.abs(u_cf)))):
            raise _fail(ctx.name, "unconstrained closed form", f"problem {i}: |u - H^-1 f| = {err:.3e} > {tol:.1e}")


def check_degenerate(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    for i, p in enumerate(degenerate_problems()):
        r = _sane(ctx, "degenerate B", f"case {i}", p, cls().allocate(p))
        if ctx.exact:
            g = objective_gap(p, r.u, solve_exact(p))
            if g > EXACT_GAP_SEED:
                raise _fail(ctx.name, "degenerate B", f"case {i}: objective gap {g:.3e} > {EXACT_GAP_SEED:.0e}")


def check_exact_agreement(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """Exact allocators: within 1e-9 of ``exact`` on the sequence, i.i.d. and non-zero ud."""
    if not ctx.exact:
        gaps = [objective_gap(p, r.u, solve_exact(p)) for p, r in zip(ctx.seq, ctx.results, strict=True)]
        ctx.report.gap_median, ctx.report.gap_max = float(np.median(gaps)), float(np.max(gaps))
        return
    inst = cls()
    iid = random_problems(ctx.count, ctx.seed + 2)
    udseq = seed_like_sequence(ctx.count // 2, ctx.seed + 3, ud_nonzero=True)
    sets = [("smooth sequence", ctx.seq, ctx.results), ("i.i.d. problems", iid, [inst.allocate(p) for p in iid]),
            ("non-zero ud", udseq, [cls().allocate(p) for p in udseq])]
    gaps = []
    for label, probs, res in sets:
        for i, (p, r) in enumerate(zip(probs, res, strict=True)):
            g = objective_gap(p, r.u, solve_exact(p))
            gaps.append(g)
            if g > EXACT_GAP_SEED:
                raise _fail(ctx.name, "agreement with exact",
                            f"{label} problem {i}: relative gap {g:.3e} > {EXACT_GAP_SEED:.0e} (status {r.status})")
    ctx.report.gap_median, ctx.report.gap_max = float(np.median(gaps)), float(np.max(gaps))


def check_warm_start(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """Exact allocators: a warm instance agrees with a fresh one on every problem."""
    if not ctx.exact:
        return
    for i, (p, r) in enumerate(zip(ctx.seq, ctx.results, strict=True)):
        cold = cls().allocate(p)
        g = abs(objective_gap(p, r.u, cold.u))
        if g > EXACT_GAP_SEED:
            raise _fail(ctx.name, "warm start", f"problem {i}: warm and cold differ, gap {g:.3e}")


def _range_problem(kind: str, seed: int) -> AllocationProblem:
    return (physical_problems(1, seed) if kind == "physical" else well_scaled_problems(1, seed))[0]


def check_whole_range(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """Property (hypothesis): over the whole well-posed range every result is sane, and an
    exact allocator's ``optimal`` is within 1e-6 of the optimum."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    inst = cls()

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None)
    @given(kind=st.sampled_from(["physical", "well_scaled"]), seed=st.integers(0, 2**31 - 1))
    def prop(kind: str, seed: int) -> None:
        p = _range_problem(kind, seed)
        if inst.needs_context and p.context is None:
            p = AllocationProblem(p.B, p.v, p.Wv, p.Wu, p.lb, p.ub, p.ud, AllocationContext(1, True, 0.0))
        r = _sane(ctx, "whole range", f"{kind} problem (seed {seed})", p, inst.allocate(p))
        if ctx.exact and r.status is Status.OPTIMAL:
            g = objective_gap(p, r.u, solve_exact(p))
            if g > EXACT_GAP_RANGE:
                raise _fail(ctx.name, "whole range",
                            f"{kind} problem (seed {seed}): optimal at relative gap {g:.3e} > {EXACT_GAP_RANGE:.0e}")

    prop()


def extreme_problems(base: AllocationProblem) -> list[tuple[str, AllocationProblem]]:
    """Valid problems at the edge of double precision (what may make a solver fail)."""
    B, v, Wv, Wu, lb, ub = base.B, base.v, base.Wv, base.Wu, base.lb, base.ub
    big = 1e150
    wu_tiny = np.diag(np.diag(Wu)) * 1e-11
    wu_tiny[0, 0] = Wu[0, 0]  # ratio 1e-11: just inside the definiteness limit (1e-12)
    return [
        ("H near overflow", AllocationProblem(B * big, v * big, Wv, Wu, lb, ub, None, base.context)),
        ("weight near the definiteness limit", AllocationProblem(B, v, Wv, wu_tiny, lb, ub, None, base.context)),
        ("box of zero width", AllocationProblem(B, v, Wv, Wu, 0.5 * (lb + ub), 0.5 * (lb + ub), None, base.context)),
        ("tiny B", AllocationProblem(B * 1e-150, v * 1e-150, Wv, Wu, lb, ub, None, base.context)),
    ]


def _same_as_first(ctx: _Ctx, check: str, label: str, p: AllocationProblem, r: AllocationResult,
                   fresh: AllocationResult) -> None:
    """After a failure the state is reset: the next result equals a fresh instance's; after
    a success it must still be sane (and exact when exact)."""
    _sane(ctx, check, label, p, r)
    if ctx.exact:
        g = abs(objective_gap(p, r.u, fresh.u))
        if g > EXACT_GAP_SEED or r.status is not Status.OPTIMAL:
            raise _fail(ctx.name, check, f"{label}: status {r.status}, gap {g:.3e} to a fresh instance")


def check_bad_then_good(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """A warm instance meets an extreme problem, then good ones: it is not broken by it; if
    the extreme problem failed, the next answer is exactly a fresh instance's."""
    good = ctx.seq[:6]
    for label, bad in extreme_problems(ctx.seq[0]):
        inst = cls()
        for p in good[:3]:
            inst.allocate(p)
        rb = _sane(ctx, "bad then good", f"after {label}", bad, inst.allocate(bad))
        after = [inst.allocate(p) for p in good[3:]]
        fresh_inst = cls()
        fresh = [fresh_inst.allocate(p) for p in good[3:]]
        if rb.status in (Status.FAILED, Status.INFEASIBLE) and not np.array_equal(after[0].u, fresh[0].u):
            raise _fail(ctx.name, "bad then good",
                        f"{label} ended {rb.status} but the next answer differs from a fresh "
                        f"instance's by {np.max(np.abs(after[0].u - fresh[0].u)):.3e} (state not reset)")
        for k, (p, r, fr) in enumerate(zip(good[3:], after, fresh, strict=True)):
            _same_as_first(ctx, "bad then good", f"good problem {k} after {label}", p, r, fr)


def check_first_problem_failure(cls: Callable[[], Allocator], ctx: _Ctx) -> None:
    """A fresh instance whose *first* problem is extreme still solves the next ones."""
    good = ctx.seq[:3]
    for label, bad in extreme_problems(ctx.seq[0]):
        inst = cls()
        rb = _sane(ctx, "first-problem failure", f"{label} first", bad, inst.allocate(bad))
        after = [inst.allocate(p) for p in good]
        fresh_inst = cls()
        fresh = [fresh_inst.allocate(p) for p in good]
        if rb.status in (Status.FAILED, Status.INFEASIBLE) and not np.array_equal(after[0].u, fresh[0].u):
            raise _fail(ctx.name, "first-problem failure",
                        f"{label} first ended {rb.status}; the next answer differs from a fresh instance's")
        for k, (p, r, fr) in enumerate(zip(good, after, fresh, strict=True)):
            _same_as_first(ctx, "first-problem failure", f"good problem {k} after {label} first", p, r, fr)


#: (label, check) in the order check_allocator runs them; the labels go into CheckReport.checks
CHECKS: list[tuple[str, Callable[[Callable[[], Allocator], _Ctx], None]]] = [
    ("interface", check_interface),
    ("bad input raises AllocationError", check_bad_input),
    ("bounds held on the smooth sequence", check_bounds),
    ("deterministic", check_determinism),
    ("timings: compute_ns within solve_ns", check_timings),
    ("zero demand gives ud", check_zero_demand),
    ("unconstrained case matches H^-1 f", check_closed_form),
    ("degenerate B handled", check_degenerate),
    ("agrees with exact to 1e-9", check_exact_agreement),
    ("warm start does not change the optimum", check_warm_start),
    ("sane over the whole range (property-based)", check_whole_range),
    ("one bad problem does not break it", check_bad_then_good),
    ("a failing first problem does not break it", check_first_problem_failure),
]


class _BoundCheck:
    """One check bound to a name, callable on an allocator factory (pytest's parameter)."""

    def __init__(self, label: str, fn: Callable[[Callable[[], Allocator], _Ctx], None],
                 count: int, seed: int) -> None:
        self.label, self.fn, self.count, self.seed = label, fn, count, seed
        self.__name__ = fn.__name__

    def __call__(self, cls: Callable[[], Allocator]) -> None:
        self.fn(cls, _Ctx(cls, self.count, self.seed))

    def __repr__(self) -> str:
        return self.fn.__name__


def _label_of(cls: object) -> str:
    name = getattr(cls, "name", "") or getattr(cls, "__name__", "") or repr(cls)
    return str(name)


def parametrize_with_checks(classes: list[Callable[[], Allocator]], count: int = 60,
                            seed: int = 0) -> Any:
    """A pytest ``parametrize`` decorator over every (allocator, check) pair, in the manner of
    scikit-learn's ``parametrize_with_checks``: each check is its own test, so every failure
    shows, not the first. The test function takes ``allocator`` and ``check`` and calls
    ``check(allocator)``."""
    import pytest

    params, ids = [], []
    for cls in classes:
        for label, fn in CHECKS:
            params.append((cls, _BoundCheck(label, fn, count, seed)))
            ids.append(f"{_label_of(cls)}-{fn.__name__}")
    return pytest.mark.parametrize("allocator,check", params, ids=ids)


def check_allocator(
    cls: Callable[[], Allocator],
    exact: bool | None = None,
    count: int = 300,
    seed: int = 0,
) -> CheckReport:
    """Run every check of the conformance suite on an allocator class (or a zero-argument
    factory) and report every failure at once.

    Checks: the interface; bad problems raise AllocationError naming the field before any
    solver runs; bounds, shape, finiteness and status on a smooth seed-like sequence; the
    same input gives bit-identical output from a fresh instance; zero demand gives ``ud``;
    the unconstrained case matches ``u = H^-1 f`` (for allocators with ``converges``);
    degenerate ``B`` (zero column, rank 1); for exact allocators (``exact`` argument, else
    the class's flag) agreement with ``exact`` to a relative gap of 1e-9 on the sequence,
    on i.i.d. problems and with a non-zero ``ud``, and warm start never changing the
    optimum; property-based, over the whole well-posed range, every result sane and every
    exact ``optimal`` within 1e-6; and extreme problems (near overflow, near the
    definiteness limit, a zero-width box) met warm or first do not break the allocator (a
    failure resets its state). Tolerances are the suite's. Returns a :class:`CheckReport`;
    raises one AssertionError listing every failed check.
    """
    ctx = _Ctx(cls, count, seed)
    if exact is not None:
        ctx.exact = bool(exact)
    failures: list[str] = []
    for label, fn in CHECKS:
        try:
            fn(cls, ctx)
        except AssertionError as exc:
            failures.append(str(exc))
        except Exception as exc:  # a crash in one check is that check's failure
            failures.append(f"check_allocator({ctx.name}) failed [{label}]: raised "
                            f"{type(exc).__name__}: {exc}")
        else:
            ctx.report.checks.append(label)
    if failures:
        raise AssertionError(f"{len(failures)} of {len(CHECKS)} checks failed:\n" + "\n".join(failures))
    return ctx.report
