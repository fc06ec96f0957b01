"""The embedded C projected Newton (allocators/c/ab_fixed_point_newton.c): its own C unit
tests, the Python backend's conformance, bit-for-bit agreement with the numba kernel
(``fixed_point_newton``: u, status, iterations, flops on every call), the closed loop, the
build cache keyed by kernel, and a machine without a C compiler."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import allocators as A
from allocators import Status
from allocators.c import build as cbuild
from allocators.fixed_point_newton_c import F32_TOL
from allocators.generators import robustness_problems, well_scaled_problems
from allocators.testing import check_allocator, seed_like_sequence

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "allocators" / "c"
CC = cbuild.compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler ('cc' or $CC) on PATH")


@needs_cc
@pytest.mark.parametrize("flags", [[], ["-DAB_FLOAT"], ["-DAB_M=3", "-DAB_N=6"],
                                   ["-DAB_FLOAT", "-DAB_M=1", "-DAB_N=3"]],
                         ids=["double-2x4", "float-2x4", "double-3x6", "float-1x3"])
def test_c_unit_tests(tmp_path, flags):
    """Optimality against the active set's optimum (linked into the same program), KKT,
    closed form, iteration cap, a zero and an indefinite H, packed entry = struct entry."""
    exe = tmp_path / "test_fpn"
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", *flags, f"-I{C_DIR}",
           str(C_DIR / "test_ab_fixed_point_newton.c"), str(C_DIR / "ab_fixed_point_newton.c"),
           str(C_DIR / "ab_active_set.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "ok (0 failures)" in run.stdout, run.stdout[-2000:]


@needs_cc
@pytest.mark.parametrize("name,tol", [("fixed_point_newton_c", 1e-7), ("fixed_point_newton_c_f32", 1e-5)])
def test_conformance(name, tol):
    report = check_allocator(A.get(name))
    assert "bounds held on the smooth sequence" in report.checks
    assert report.gap_max <= tol * (1 + 1e-6)  # what the stop rule proves


@needs_cc
def test_float_agrees_to_stated_tolerance():
    problems = seed_like_sequence(300)
    dbl, flt = A.get("fixed_point_newton_c")(), A.get("fixed_point_newton_c_f32")()
    active = 0
    for p in problems:
        a, f = dbl.allocate(p), flt.allocate(p)
        assert f.status is Status.OPTIMAL
        assert np.all(f.u >= p.lb) and np.all(f.u <= p.ub)  # back in the double box
        assert float(np.max(np.abs(a.u - f.u))) <= F32_TOL * float(np.max(p.ub - p.lb))
        active += int(np.any((a.u == p.lb) | (a.u == p.ub)))
    assert active > 30  # the bounds matter in this sequence


def _same_on_every_call(problems, **options):
    ref, got = A.get("fixed_point_newton")(**options), A.get("fixed_point_newton_c")(**options)
    for k, p in enumerate(problems):
        a, c = ref.allocate(p), got.allocate(p)
        assert (a.status, a.iterations, a.flops) == (c.status, c.iterations, c.flops), k
        assert np.array_equal(a.u, c.u), (k, a.u - c.u)


@needs_cc
@pytest.mark.parametrize("problems", [seed_like_sequence(300), well_scaled_problems(150),
                                      robustness_problems(150)], ids=["seed_like", "well_scaled", "robustness"])
def test_double_agrees_with_numba_bit_for_bit(problems):
    """Same stop rule, warm start and arithmetic order (-ffp-contract=off): same status,
    iterations, flops and u (bit for bit) on every call."""
    _same_on_every_call(problems)


@needs_cc
def test_options_agree_and_validate():
    p = seed_like_sequence(60)
    _same_on_every_call(p, max_iter=1)
    _same_on_every_call(p, tol=1e-3, warm_start=False)
    capped = [A.get("fixed_point_newton_c")(max_iter=1).allocate(q).status for q in p]
    assert Status.MAX_ITER in capped  # the cap is reached on this sequence
    for bad in ({"max_iter": 0}, {"tol": 0.0}, {"tol": 1.0}):
        with pytest.raises(ValueError, match="tol"):
            A.get("fixed_point_newton_c")(**bad)


@needs_cc
def test_full_weights_and_other_sizes():
    """Non-diagonal Wv and Wu (mu from eigvalsh, as numba) and a 3 x 6 problem (its own
    library): bit for bit as the numba kernel."""
    rng = np.random.default_rng(5)
    problems = []
    for m, n in ((2, 4), (3, 6)):
        for _ in range(25):
            B = rng.normal(size=(m, n))
            Q = rng.normal(size=(n, n))
            Wu = 0.05 * np.eye(n) + 0.002 * (Q @ Q.T)
            Wv = np.diag(rng.uniform(0.5, 2, m)) + 0.1 * (np.ones((m, m)) - np.eye(m))
            problems.append(A.AllocationProblem(B, rng.normal(size=m) * 3, Wv, Wu,
                                                -0.4 * np.ones(n), 0.4 * np.ones(n)))
    assert problems[0].data[2] == 0.0 and problems[0].data[3] == 0.0  # full weights indeed
    _same_on_every_call(problems)


@needs_cc
def test_singular_problem_fails_cleanly_and_resets():
    n = 4
    sing = A.AllocationProblem(np.zeros((2, n)), np.ones(2), np.eye(2), 1e-300 * np.eye(n),
                               -np.ones(n), np.ones(n), ud=np.full(n, 0.5))
    ref, got = A.get("fixed_point_newton")(), A.get("fixed_point_newton_c")()
    a, c = ref.allocate(sing), got.allocate(sing)  # L = 0: numba raises ZeroDivisionError
    assert a.status is c.status is Status.FAILED and np.array_equal(a.u, c.u)
    assert "ZeroDivisionError" in a.extras["reason"] and "zero divisor" in c.extras["reason"]
    good = seed_like_sequence(3)
    for q in good:  # the next calls as from a cold start on both
        a, c = ref.allocate(q), got.allocate(q)
        assert (a.status, a.iterations) == (c.status, c.iterations) and np.array_equal(a.u, c.u)


SHORT = """
name = "short_c"
surface = "wet"
speed_kph = 60.0
duration_s = 1.5
[steering]
kind = "step"
amplitude_deg = 60.0
t_start = 0.3
rise_s = 0.2
"""


@needs_cc
def test_closed_loop_kpis_equal(tmp_path):
    from experiments.sim.kpis import compute_kpis
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    f = tmp_path / "short_c.toml"
    f.write_text(SHORT)
    a = simulate(RunSpec(str(f), "proposed", "fixed_point_newton", exact_gap=False))
    c = simulate(RunSpec(str(f), "proposed", "fixed_point_newton_c", exact_gap=False))
    calls = np.isfinite(c.timeseries["alloc_call_ns"].astype(float))
    assert calls.sum() > 100  # the C allocator ran on every control step of the VSC
    ka, kc = compute_kpis(a.timeseries, a.meta), compute_kpis(c.timeseries, c.meta)
    compared = 0
    for k, va in ka.items():
        if k.startswith(("alloc_call_ns", "alloc_compute_ns")) or not isinstance(va, float):
            continue
        assert abs(kc[k] - va) <= 1e-9 * max(1.0, abs(va)), k
        compared += 1
    assert compared > 5
    for col in ("vx", "r", "beta", "s_des_fl", "s_des_rr"):
        assert np.array_equal(a.timeseries[col], c.timeseries[col]), col


@needs_cc
def test_build_cache_keyed_by_kernel(tmp_path, monkeypatch):
    monkeypatch.setenv(cbuild.CACHE_ENV, str(tmp_path / "cache"))
    a = cbuild.library_path(2, 4)
    b = cbuild.library_path(2, 4, kernel="fixed_point_newton")
    assert a != b and b.name.startswith("ab_fixed_point_newton_2x4_double_")
    out = cbuild.build(2, 4, "float", "fixed_point_newton")
    assert out.is_file() and [p.name for p in (tmp_path / "cache").iterdir()] == [out.name]
    with pytest.raises(ValueError, match="kernel"):
        cbuild.library_path(2, 4, kernel="nope")


@needs_cc
def test_compiler_failure_is_a_failed_result(monkeypatch):
    import allocators.active_set_c as shared  # the ctypes base that binds every C port
    import allocators.fixed_point_newton_c as mod

    def broken(*a, **k):
        raise cbuild.BuildError("C build failed (test)")

    monkeypatch.setattr(shared, "load", broken)
    r = mod.FixedPointNewtonC().allocate(seed_like_sequence(1)[0])
    assert r.status is Status.FAILED and "C build failed" in r.extras["reason"]


def test_no_compiler_backend_absent_with_note():
    env = {**os.environ, "CC": "/nonexistent/cc"}
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "list"], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(fixed_point_newton_c: absent, no C compiler" in res.stdout
    assert "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "list", "--json"], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=300)
    out = json.loads(res.stdout)
    names = [a["name"] for a in out["allocators"]]
    assert "fixed_point_newton" in names
    assert "fixed_point_newton_c" not in names and "fixed_point_newton_c_f32" not in names
    assert any(u["module"] == "fixed_point_newton_c" and "no C compiler" in u["reason"]
               for u in out["unavailable"])
