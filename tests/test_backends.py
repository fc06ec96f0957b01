"""External-solver backends: conformance, and that a solver's status is never trusted."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

import allocators.daqp_ as daqp_mod
import allocators.quadprog_ as quadprog_mod
from allocators import AllocationProblem, Status, available, get
from allocators.checks import objective_gap, residuals
from allocators.exact import solve_exact
from allocators.osqp_ import Osqp
from allocators.proxqp_ import ProxQp
from allocators.testing import check_allocator, random_problems, seed_like_sequence
from allocators.verify import GAP_TOL, certify, finish

NATIVE = ["osqp", "clarabel", "proxqp", "daqp", "quadprog", "piqp"]
WRAPPED = [f"qpsolvers:{s}" for s in sorted(qpsolvers.available_solvers)]


@pytest.fixture(scope="module")
def seq() -> list[AllocationProblem]:
    return seed_like_sequence(150, 11) + random_problems(100, 12)


@pytest.fixture(scope="module")
def refs(seq: list[AllocationProblem]) -> list[np.ndarray]:
    return [solve_exact(p) for p in seq]


def test_every_backend_is_registered() -> None:
    names = set(available())
    for n in NATIVE + WRAPPED:
        assert n in names


@pytest.mark.parametrize("name", NATIVE + WRAPPED)
def test_conformance(name: str) -> None:
    report = check_allocator(get(name), count=100)
    assert report.max_bound_violation == 0.0  # we clip within tolerance: bound_tol 0 for all


@pytest.mark.parametrize("name", NATIVE + WRAPPED)
def test_gap_and_statuses_on_fresh_problems(name: str, seq, refs) -> None:
    """Every answer optimal; exact ones within 1e-9, approximate ones within 1e-6."""
    alloc = get(name)()
    limit = 1e-9 if alloc.exact else 1e-6
    failed = 0
    for p, uref in zip(seq, refs, strict=True):
        r = alloc.allocate(p)
        assert not r.flops_exact
        if name == "qpsolvers:highs" and r.status is Status.FAILED:
            # HiGHS reports "found" on 2 of these 250 at a natural residual of 1.6e-4 (any
            # tolerance or regularisation setting): our check rejects those, with a reason
            assert "gap" in r.extras["reason"] or "certificate" in r.extras["reason"]
            failed += 1
            continue
        assert r.status is Status.OPTIMAL, r.extras.get("reason")
        assert objective_gap(p, r.u, uref) <= limit
        assert r.extras["certified_gap"] <= GAP_TOL
    assert failed <= 5


@pytest.mark.parametrize("name", ["osqp", "clarabel", "proxqp", "daqp", "quadprog", "piqp"])
def test_iterations_and_flops_reported(name: str, seq) -> None:
    alloc = get(name)()
    res = [alloc.allocate(p) for p in seq[:30]]
    assert all(r.iterations >= 0 for r in res) and max(r.iterations for r in res) > 0
    assert all(r.flops > 0 for r in res)


def test_osqp_checks_every_iteration(seq) -> None:
    """check_termination = 1: iteration counts are not multiples of 25."""
    alloc = get("osqp")()
    its = [alloc.allocate(p).iterations for p in seq[:60]]
    assert any(i % 25 for i in its)


def test_loose_osqp_is_caught_not_trusted(seq, refs) -> None:
    """OSQP at its default tolerances says "solved" on answers our check rejects."""
    alloc = Osqp(eps_abs=1e-3, eps_rel=1e-3, polishing=False, check_termination=25)
    res = [alloc.allocate(p) for p in seq]
    caught = [r for r in res if r.status is Status.FAILED or r.extras.get("polished")]
    assert caught, "expected some loose OSQP answers to fail the certificate or need a polish"
    for r in caught:
        assert r.extras["solver_status"] == "solved"
        if r.extras.get("polished"):
            assert r.extras["raw_gap"] > GAP_TOL
        else:
            assert "gap" in r.extras["reason"] or "bound violation" in r.extras["reason"]
    # everything we call optimal is really close to the optimum
    for p, r, uref in zip(seq, res, refs, strict=True):
        if r.ok:
            assert objective_gap(p, r.u, uref) <= 1e-6


def test_osqp_iteration_cap_is_max_iter(seq) -> None:
    """Capped at 3 ADMM iterations: an answer is max_iter with a reason, or, when its active
    set was already right, the polished optimum (the solver's own gap kept)."""
    alloc = Osqp(max_iter=3, polishing=False)
    res = [alloc.allocate(p) for p in seq[:20]]
    capped = [r for r in res if r.status is Status.MAX_ITER]
    polished = [r for r in res if r.extras.get("polished")]
    assert capped or polished
    assert all(r.extras["reason"] for r in capped)
    assert all(r.extras["raw_gap"] > GAP_TOL and "maximum" in r.extras["solver_status"]
               for r in polished)


def _wrong_point(monkeypatch: pytest.MonkeyPatch, shift: float) -> None:
    real = quadprog_mod.quadprog.solve_qp

    def fake(G, a, C, b, meq):  # noqa: N803
        x, *rest = real(G, a, C, b, meq)
        return (x + shift, *rest)

    monkeypatch.setattr(quadprog_mod.quadprog, "solve_qp", fake)


def test_wrong_interior_answer_rejected(monkeypatch, seq) -> None:
    _wrong_point(monkeypatch, 1e-3)
    p = seq[3]
    r = get("quadprog")().allocate(p)
    # never returned as optimal: failed, or the certified optimum polished from its active set
    if r.status is Status.OPTIMAL:
        assert r.extras["polished"] and r.extras["raw_gap"] > GAP_TOL
        assert objective_gap(p, r.u, solve_exact(p)) <= 1e-9
    else:
        assert "gap" in r.extras["reason"] or "bound violation" in r.extras["reason"]


def test_out_of_box_answer_rejected(monkeypatch, seq) -> None:
    _wrong_point(monkeypatch, 1.0)  # far outside every box
    p = seq[3]
    r = get("quadprog")().allocate(p)
    assert r.status is Status.FAILED and "bound violation" in r.extras["reason"]
    assert np.all(r.u >= p.lb) and np.all(r.u <= p.ub)  # still feasible


def test_nan_answer_rejected(monkeypatch, seq) -> None:
    alloc = get("daqp")()
    alloc.allocate(seq[0])
    model = alloc._model

    class Fake:
        def update(self, **kw):
            return model.update(**kw)

        def solve(self):
            x, f, flag, info = model.solve()
            return np.full_like(x, np.nan), f, flag, info

    alloc._model = Fake()
    r = alloc.allocate(seq[1])
    assert r.status is Status.FAILED and "non-finite" in r.extras["reason"]
    assert np.all(np.isfinite(r.u))
    assert daqp_mod.Daqp.exact


def test_solver_failure_status_kept_even_when_point_is_good(seq) -> None:
    p = seq[0]
    u = solve_exact(p)
    # a certified point is optimal whatever the solver said; the solver's word is kept
    r = finish(p, u, False, "max iterations", 7, 0, max_iter_hit=True)
    assert r.status is Status.OPTIMAL and r.extras["solver_status"] == "max iterations"
    r = finish(p, u + 1e-3 * (p.ub - p.lb) * np.array([1, -1, 1, -1]), False, "max iterations",
               7, 0, max_iter_hit=True)
    assert r.status is not Status.OPTIMAL or r.extras.get("polished")
    r = finish(p, None, False, "crashed", 0, 0)
    assert r.status is Status.FAILED


def test_certificate_gap_matches_checks(seq, refs) -> None:
    """certify's gap is objective_gap against the exact optimum; its KKT point is the optimum."""
    rng = np.random.default_rng(0)
    for p, uref in zip(seq[:50], refs[:50], strict=True):
        u = rng.uniform(p.lb - 0.01, p.ub + 0.01)
        uc = u.copy()
        us = np.empty(p.n)
        code, bv, gap, _, _ = certify(p.data, p.H, p.f, uc, GAP_TOL, us)
        assert bv == pytest.approx(max(0.0, np.max(p.lb - u), np.max(u - p.ub)), abs=1e-15)
        assert code in (0, 1)
        assert objective_gap(p, us, uref) <= 1e-12
        assert gap == pytest.approx(objective_gap(p, np.clip(u, p.lb, p.ub), uref), rel=1e-6, abs=1e-12)


def test_certificate_catches_weak_direction_error() -> None:
    """The issue's defect: on an ill-conditioned H an answer off along a weak direction has a
    tiny Jacobi-scaled natural residual but a large gap; the certificate rejects it."""
    from allocators.generators import physical_problems

    caught = 0
    for p in physical_problems(40, 3):
        uref = solve_exact(p)
        lam, Q = np.linalg.eigh(p.H)
        w = Q[:, 0]  # the weakest direction
        u = np.clip(uref + 0.02 * float(np.max(p.ub - p.lb)) * w, p.lb, p.ub)
        if objective_gap(p, u, uref) <= 1e-4 or residuals(p, u).natural > 1e-7:
            continue  # only the cases the old check passed
        caught += 1
        r = finish(p, u, True, "solved", 1, 0)
        assert r.status is not Status.OPTIMAL or objective_gap(p, r.u, uref) <= 1e-9
    assert caught > 0


def test_proxqp_warm_start_is_safe_and_checked(seq, refs) -> None:
    """The warm-start mode never update()+solve()s before a first solve (0.8.0 segfault)."""
    alloc = ProxQp(warm_start=True)
    for p, uref in zip(seq, refs, strict=True):
        r = alloc.allocate(p)
        if r.ok:
            assert objective_gap(p, r.u, uref) <= 1e-9
        else:
            assert r.extras["reason"]
    alloc.reset()
    assert alloc.allocate(seq[0]).ok


def test_osqp_output_is_clean(capfd, seq) -> None:
    alloc = get("osqp")()
    for p in seq:
        alloc.allocate(p)
    out, _ = capfd.readouterr()
    assert out == ""


def test_wrapped_highs_and_scs_declared_approximate() -> None:
    for name in ("highs", "scs"):
        if name in qpsolvers.available_solvers:
            cls = get(f"qpsolvers:{name}")
            assert not cls.exact and cls.solution_tol <= 1e-6


def test_wrapped_osqp_and_highs_output_is_clean(capfd, seq) -> None:
    for name in ("qpsolvers:osqp", "qpsolvers:highs"):
        if name.split(":")[1] in qpsolvers.available_solvers:
            alloc = get(name)()
            for p in seq[:40]:
                alloc.allocate(p)
    out, _ = capfd.readouterr()
    assert out == ""


def test_missing_solver_package_skips_only_its_backend() -> None:
    """builtins' guard: a missing optional package drops its backend, nothing else."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'piqp':\n"
        "            raise ModuleNotFoundError(name, name=name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import allocators\n"
        "from allocators.builtins import SKIPPED\n"
        "names = allocators.available()\n"
        "assert 'piqp' not in names and 'osqp' in names and 'cvxpy_wls' in names, names\n"
        "assert [k for k in SKIPPED if k != 'cvxpygen_'] == ['piqp_'], SKIPPED  # an extra\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
