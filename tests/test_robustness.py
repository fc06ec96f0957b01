"""Issue 13: allocators hold on any well-posed problem; one bad problem never breaks one."""

import numpy as np
import pytest

import allocators as A
from allocators import AllocationProblem, Status
from allocators.builtins import SKIPPED
from allocators.checks import objective_gap
from allocators.exact import solve_exact
from allocators.generators import physical_problems, robustness_problems
from allocators.testing import check_allocator, parametrize_with_checks, seed_like_sequence

EXACT_BACKENDS = ["exact", "active_set", "daqp", "quadprog", "osqp", "clarabel", "proxqp", "piqp",
                  "cvxpy_wls"]
WARM = ["active_set", "fixed_point", "fixed_point_fista", "fixed_point_anderson",
        "fixed_point_newton", "osqp", "clarabel", "proxqp", "daqp", "piqp", "quadprog"]
VARIANTS = ["fixed_point_jacobi", "fixed_point_fista", "fixed_point_anderson", "fixed_point_newton"]


@pytest.fixture(scope="module")
def range_problems():
    probs = robustness_problems(60, 11)
    return probs, [solve_exact(p) for p in probs]


def _need(name):
    if name not in A.available():
        pytest.skip(f"{name}: backend not installed ({', '.join(SKIPPED.values()) or 'missing'})")


@pytest.mark.parametrize("name", EXACT_BACKENDS)
def test_acceptance_over_the_whole_range(name, range_problems):
    """Physical units (cond to 1e8) and well-scaled: >= 99.5% optimal within 1e-6, and no
    optimal above 1e-6 (on today's code: quadprog 80%, proxqp 34%, osqp optimal at 4.8e-3)."""
    _need(name)
    probs, refs = range_problems
    alloc = A.get(name)()
    good = 0
    for p, ref in zip(probs, refs, strict=True):
        r = alloc.allocate(p)
        g = objective_gap(p, r.u, ref)
        if r.status is Status.OPTIMAL:
            assert g <= 1e-6, f"optimal at gap {g:.3e}"
            good += 1
        else:
            assert r.extras.get("reason"), "a failure carries its reason"
    assert good >= 0.995 * len(probs)


def _boom(p):
    raise RuntimeError("solver exploded")


@pytest.mark.parametrize("name", WARM)
def test_a_failure_resets_the_state(name, monkeypatch):
    """After a failed call the next problem is solved as if it came first (bit-identical to a
    fresh instance); on today's code warm-start state survives the failure."""
    _need(name)
    seq = seed_like_sequence(12, 4)
    alloc = A.get(name)()
    for p in seq[:6]:
        alloc.allocate(p)
    if name == "active_set":  # its allocate calls the kernel directly: the kernel fails once
        import allocators.active_set as mod

        with monkeypatch.context() as mp:
            mp.setattr(mod, "active_set_call", lambda data, buf, is_, u: (2, 1, 0, -1))
            r = alloc.allocate(seq[6])
        assert r.status is Status.FAILED and "pivot" in r.extras["reason"]
    else:
        alloc._solve = _boom  # one call fails inside the solver
        r = alloc.allocate(seq[6])
        assert r.status is Status.FAILED and "exploded" in r.extras["reason"]
        del alloc._solve
    after = alloc.allocate(seq[7])
    fresh = A.get(name)().allocate(seq[7])
    np.testing.assert_array_equal(after.u, fresh.u)
    assert after.status == fresh.status


def test_daqp_first_setup_failure_recovers(monkeypatch):
    """On today's code a failed first setup left 'Model has not been set up' forever."""
    _need("daqp")
    import daqp

    real = daqp.Model
    made = {"n": 0}

    class FirstFails:
        """The first model's setup fails (as DAQP reports it: a negative exit flag)."""

        def __init__(self):
            self.m = real()

        def setup(self, *a, **k):
            return (-6, 0.0)

        def __getattr__(self, attr):
            return getattr(self.m, attr)

    def model():
        made["n"] += 1
        return FirstFails() if made["n"] == 1 else real()

    monkeypatch.setattr(daqp, "Model", model)
    seq = seed_like_sequence(5, 1)
    alloc = A.get("daqp")()
    assert alloc.allocate(seq[0]).status is Status.FAILED
    res = [alloc.allocate(p) for p in seq[1:]]
    assert all(r.status is Status.OPTIMAL for r in res), [r.extras.get("reason") for r in res]


def test_proxqp_first_init_failure_recovers(monkeypatch):
    _need("proxqp")
    from proxsuite import proxqp

    seq = seed_like_sequence(5, 1)
    alloc = A.get("proxqp")()
    real = proxqp.dense.QP

    def broken(*a, **k):
        raise RuntimeError("init failed")

    monkeypatch.setattr(proxqp.dense, "QP", broken)
    assert alloc.allocate(seq[0]).status is Status.FAILED
    monkeypatch.setattr(proxqp.dense, "QP", real)
    res = [alloc.allocate(p) for p in seq[1:]]
    assert all(r.status is Status.OPTIMAL for r in res)


def test_no_optimal_with_nan_from_a_kernel():
    """A plugin whose kernel returns NaN is failed by the base class, never optimal."""

    class NanAlloc(A.Allocator):
        def _solve(self, p):
            return A.AllocationResult(np.full(p.n, np.nan), Status.OPTIMAL)

    r = NanAlloc().allocate(seed_like_sequence(1)[0])
    assert r.status is Status.FAILED and np.all(np.isfinite(r.u))


class _Broken(A.Allocator):
    """Out of bounds, and optimal with the wrong shape on problems with an active bound."""

    description = "deliberately broken (conformance self-test)"

    def _solve(self, p):
        return A.AllocationResult(p.ub + 1.0, Status.OPTIMAL)


def test_check_allocator_reports_every_failure_at_once():
    with pytest.raises(AssertionError) as exc:
        check_allocator(_Broken, count=20)
    msg = str(exc.value)
    assert "checks failed" in msg
    assert msg.count("check_allocator(") >= 3  # bounds, whole range, degenerate, ...
    assert "[bounds]" in msg and "[whole range]" in msg


@parametrize_with_checks([A.get(n) for n in VARIANTS], count=40)
def test_variants_conform(allocator, check):
    check(allocator)


def test_parametrize_with_checks_gives_one_test_per_check():
    mark = parametrize_with_checks([A.get("active_set")])
    argnames, params = mark.args[0], mark.args[1]
    assert argnames == "allocator,check"
    assert len(params) >= 10


def test_projected_newton_meets_the_iteration_and_gap_goal():
    """Issue 13's goal on the smooth seed-like sequence: median iterations <= 30 and relative
    gap <= 1e-6 on every call (time is measured by benchmarks/alloc_speed.py)."""
    seq = seed_like_sequence(400, 0)
    alloc = A.get("fixed_point_newton")()
    res = [alloc.allocate(p) for p in seq]
    assert np.median([r.iterations for r in res]) <= 30
    assert all(r.status is Status.OPTIMAL for r in res)
    assert max(objective_gap(p, r.u, solve_exact(p)) for p, r in zip(seq, res, strict=True)) <= 1e-6


@pytest.mark.parametrize("name", VARIANTS)
def test_variant_optimal_means_proved_gap(name):
    """The variants' stop rule proves the gap: whenever they say optimal, gap <= tol."""
    alloc = A.get(name)(tol=1e-7, max_iter=20000)
    for p in seed_like_sequence(60, 7) + physical_problems(20, 5):
        r = alloc.allocate(p)
        if r.status is Status.OPTIMAL:
            assert objective_gap(p, r.u, solve_exact(p)) <= 1e-7 * (1 + 1e-6) + 1e-15


def test_overflowing_and_complex_problems_refused():
    p = seed_like_sequence(1)[0]
    with pytest.raises(A.AllocationError, match="H = B'WvB"):
        AllocationProblem(p.B * 1e160, p.v, p.Wv, p.Wu, p.lb, p.ub)
    with pytest.raises(A.AllocationError, match="f = B'Wv v"):
        AllocationProblem(p.B * 1e100, p.v * 1e300, p.Wv, p.Wu, p.lb, p.ub)
    with pytest.raises(A.AllocationError, match="B: complex"):
        AllocationProblem(p.B.astype(complex), p.v, p.Wv, p.Wu, p.lb, p.ub)
    with pytest.raises(A.AllocationError, match="v: complex"):
        AllocationProblem(p.B, [1 + 2j, 0], p.Wv, p.Wu, p.lb, p.ub)


def test_definiteness_verdict_does_not_depend_on_scale():
    """A weight and the same weight times 1e-13 get the same verdict, diagonal or not."""
    p = seed_like_sequence(1)[0]
    W = np.eye(4) + 0.1 * (np.eye(4, k=1) + np.eye(4, k=-1))
    for scale in (1.0, 1e-13, 1e13):
        AllocationProblem(p.B, p.v, p.Wv, scale * W, p.lb, p.ub)  # non-diagonal: eigenvalue path
        AllocationProblem(p.B, p.v, p.Wv, scale * np.eye(4), p.lb, p.ub)  # diagonal path
    tiny = np.diag([1.0, 1.0, 1.0, 1e-14])
    for W_bad in (tiny, tiny + 1e-20 * (np.eye(4, k=1) + np.eye(4, k=-1))):
        for scale in (1.0, 1e-13):
            with pytest.raises(A.AllocationError, match="Wu"):
                AllocationProblem(p.B, p.v, p.Wv, scale * W_bad, p.lb, p.ub)


def test_report_names_the_fixed_point_winner():
    from experiments.reporting.report import findings

    rows = [{"maneuver": "lane_change_dry", "controller": "proposed", "solver": s,
             "alloc_flops_median": fl, "alloc_compute_ns_median": ns, "alloc_gap_max": g,
             "alloc_iter_median": it}
            for s, fl, ns, g, it in (("fixed_point", 10932, 5800, 255.0, 200),
                                     ("fixed_point_newton", 798, 5700, 2.8e-23, 1),
                                     ("fixed_point_fista", 33700, 42900, 1.5e-2, 200))]
    text = " ".join(findings(rows))
    assert "on flops **fixed_point_newton**" in text
    assert "on compute time **fixed_point_newton**" in text
    assert "on gap **fixed_point_newton**" in text
