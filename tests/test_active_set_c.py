"""The embedded C active set (allocators/c/): its own C unit tests, the Python backend's
conformance, agreement with the numba kernel (double: to rounding; float: F32_TOL), the
closed loop, the build cache, and a machine without a C compiler."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import allocators as A
from allocators import Status
from allocators.active_set_c import F32_TOL
from allocators.c import build as cbuild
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
    exe = tmp_path / "test_ab"
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", *flags, f"-I{C_DIR}",
           str(C_DIR / "test_ab_active_set.c"), str(C_DIR / "ab_active_set.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "ok (0 failures)" in run.stdout, run.stdout[-2000:]


@needs_cc
@pytest.mark.parametrize("name", ["active_set_c", "active_set_c_f32"])
def test_conformance(name):
    report = check_allocator(A.get(name))
    assert "bounds held on the smooth sequence" in report.checks
    if A.get(name).exact:
        assert report.gap_max <= 1e-9


def _run(name, problems):
    alloc = A.get(name)()
    return [alloc.allocate(p) for p in problems]


@needs_cc
@pytest.mark.parametrize("problems", [seed_like_sequence(300), well_scaled_problems(150),
                                      robustness_problems(150)], ids=["seed_like", "well_scaled", "robustness"])
def test_double_agrees_with_numba_to_rounding(problems):
    """Same working-set rules and warm start: same status, iterations and flops on every
    call, u to rounding (bit for bit on this machine with -ffp-contract=off)."""
    ref, got = _run("active_set", problems), _run("active_set_c", problems)
    worst = 0.0
    for p, a, c in zip(problems, ref, got, strict=True):
        assert (a.status, a.iterations, a.flops) == (c.status, c.iterations, c.flops)
        width = max(float(np.max(p.ub - p.lb)), 1e-300)
        worst = max(worst, float(np.max(np.abs(a.u - c.u))) / width)
    assert worst <= 1e-12


@needs_cc
def test_float_agrees_to_stated_tolerance():
    problems = seed_like_sequence(300)
    ref, got = _run("active_set_c", problems), _run("active_set_c_f32", problems)
    active = 0
    for p, a, f in zip(problems, ref, got, strict=True):
        assert f.status is Status.OPTIMAL
        assert np.all(f.u >= p.lb) and np.all(f.u <= p.ub)  # back in the double box
        assert float(np.max(np.abs(a.u - f.u))) <= F32_TOL * float(np.max(p.ub - p.lb))
        active += int(np.any((a.u == p.lb) | (a.u == p.ub)))
    assert active > 30  # the bounds matter in this sequence


@needs_cc
def test_max_iter_and_cold_start_options():
    p = seed_like_sequence(40)
    capped = A.get("active_set_c")(max_iter=1)
    ref = A.get("active_set")(max_iter=1)
    for q in p:
        a, c = ref.allocate(q), capped.allocate(q)
        assert (a.status, a.iterations) == (c.status, c.iterations) and np.array_equal(a.u, c.u)
    cold = A.get("active_set_c")(warm_start=False)
    cref = A.get("active_set")(warm_start=False)
    assert [cold.allocate(q).iterations for q in p] == [cref.allocate(q).iterations for q in p]
    with pytest.raises(ValueError, match="max_iter"):
        A.get("active_set_c")(max_iter=0)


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
    a = simulate(RunSpec(str(f), "proposed", "active_set", exact_gap=False))
    c = simulate(RunSpec(str(f), "proposed", "active_set_c", exact_gap=False))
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
        assert np.allclose(a.timeseries[col], c.timeseries[col], rtol=0, atol=1e-12), col


@needs_cc
def test_build_cache_keyed_and_atomic(tmp_path, monkeypatch):
    monkeypatch.setenv(cbuild.CACHE_ENV, str(tmp_path / "cache"))
    paths = {cbuild.library_path(2, 4), cbuild.library_path(2, 4, "float"), cbuild.library_path(3, 6)}
    assert len(paths) == 3 and all(p.parent == tmp_path / "cache" for p in paths)
    assert ROOT not in cbuild.library_path(2, 4).parents
    out: list[Path] = []
    threads = [threading.Thread(target=lambda: out.append(cbuild.build(3, 5))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 3 and len(set(out)) == 1 and out[0].is_file()
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [out[0].name]  # no temp files left
    mtime = out[0].stat().st_mtime_ns
    assert cbuild.build(3, 5) == out[0] and out[0].stat().st_mtime_ns == mtime  # cached
    with pytest.raises(ValueError, match="m = 0"):
        cbuild.library_path(0, 4)


@needs_cc
def test_compiler_failure_is_a_failed_result(tmp_path, monkeypatch):
    monkeypatch.setenv(cbuild.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", "false")
    with pytest.raises(cbuild.BuildError, match="C build failed"):
        cbuild.build(2, 3)
    assert not any((tmp_path / "cache").iterdir())
    import allocators.active_set_c as mod

    def broken(*a, **k):
        raise cbuild.BuildError("C build failed (test)")

    monkeypatch.setattr(mod, "load", broken)
    r = mod.ActiveSetC().allocate(seed_like_sequence(1)[0])
    assert r.status is Status.FAILED and "C build failed" in r.extras["reason"]


def test_no_compiler_backend_absent_with_note():
    env = {**os.environ, "CC": "/nonexistent/cc"}
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "list"], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(active_set_c: absent, no C compiler" in res.stdout
    assert "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "-m", "experiments.cli", "list", "--json"], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=300)
    out = json.loads(res.stdout)
    names = [a["name"] for a in out["allocators"]]
    assert "active_set" in names and "active_set_c" not in names and "active_set_c_f32" not in names
    assert any(u["module"] == "active_set_c" and "no C compiler" in u["reason"] for u in out["unavailable"])


@needs_cc
def test_other_sizes_compile_on_first_use():
    """A 3 x 6 problem gets its own library; answers as the numba kernel's."""
    rng = np.random.default_rng(3)
    ref, got = A.get("active_set")(), A.get("active_set_c")()
    for _ in range(30):
        B = rng.normal(size=(3, 6))
        p = A.AllocationProblem(B, rng.normal(size=3) * 3, np.diag(rng.uniform(0.5, 2, 3)),
                                0.05 * np.eye(6), -0.4 * np.ones(6), 0.4 * np.ones(6))
        a, c = ref.allocate(p), got.allocate(p)
        assert (a.status, a.iterations, a.flops) == (c.status, c.iterations, c.flops)
        assert np.max(np.abs(a.u - c.u)) <= 1e-12
