"""Issue 18: cvxpygen-generated solvers (QOCOGEN, embedded OSQP) as allocator backends
(allocators/cvxpygen_.py). The tests that generate and compile code are marked ``slow``
(about 40 s together from a cold cache on the 2-core machine); they run by default."""

import importlib.util
import subprocess
import sys

import numpy as np
import pytest

HAVE = importlib.util.find_spec("cvxpygen") is not None
need = pytest.mark.skipif(not HAVE, reason="cvxpygen not installed (pip install 'alloc-bench[codegen]')")
NAMES = ["cvxpygen_qocogen", "cvxpygen_osqp"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A fresh code cache for this module (ALLOC_BENCH_CODEGEN_CACHE), so the build path runs."""
    root = tmp_path_factory.mktemp("codegen")
    mp = pytest.MonkeyPatch()
    mp.setenv("ALLOC_BENCH_CODEGEN_CACHE", str(root))
    yield root
    mp.undo()


def _run(code: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=180, env=env)


def test_missing_cvxpygen_drops_the_backends_with_a_note():
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] == 'cvxpygen':\n"
        "            raise ModuleNotFoundError(name, name=name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import allocators\n"
        "from allocators.builtins import SKIPPED\n"
        "assert not any(n.startswith('cvxpygen') for n in allocators.available())\n"
        "print(SKIPPED['cvxpygen_'])\n"
        "from experiments.cli import main\n"
        "main(['list'])\n"
    )
    r = _run(code)
    assert r.returncode == 0, r.stderr
    assert "package 'cvxpygen' not installed" in r.stdout
    assert "(cvxpygen_: absent, " in r.stdout
    assert "Traceback" not in r.stderr


@need
def test_missing_compiler_drops_the_backends_with_a_note(tmp_path):
    import os

    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env["PATH"] = str(tmp_path)  # no cc, gcc or clang on it
    r = _run("import allocators\nfrom allocators.builtins import SKIPPED\n"
             "assert 'cvxpygen_qocogen' not in allocators.available()\n"
             "print(SKIPPED['cvxpygen_'])\n", env)
    assert r.returncode == 0, r.stderr
    assert "no C compiler" in r.stdout


@need
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_conformance(name, cache):
    from allocators import get
    from allocators.testing import check_allocator

    report = check_allocator(get(name), count=100)
    assert report.max_bound_violation == 0.0


@need
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_statuses_and_gap_on_the_seed_like_sequence(name, cache):
    from allocators import get
    from allocators.checks import objective_gap
    from allocators.exact import solve_exact
    from allocators.testing import seed_like_sequence

    alloc = get(name)()
    seq = seed_like_sequence(200, 5)
    res = [alloc.allocate(p) for p in seq]
    assert all(str(r.status) == "optimal" for r in res), {str(r.status) for r in res}
    assert max(objective_gap(p, r.u, solve_exact(p)) for p, r in zip(seq, res, strict=True)) <= 1e-9
    solver_said = {r.extras["solver_status"] for r in res}
    assert solver_said == {f"{alloc.solver} status 1"}  # the generated solver's own status
    assert np.median([r.iterations for r in res]) >= 1  # iterations come back from C


@need
@pytest.mark.slow
def test_full_weights_take_the_general_path(cache):
    """Non-diagonal Wv and Wu: the symmetric square roots (not the compiled diagonal fill)."""
    from allocators import AllocationProblem, get
    from allocators.checks import objective_gap
    from allocators.exact import solve_exact
    from allocators.testing import random_problems

    rng = np.random.default_rng(1)
    alloc = get("cvxpygen_qocogen")()
    for p in random_problems(20, 2):
        Q = np.linalg.qr(rng.standard_normal((p.n, p.n)))[0]
        Wu = Q @ np.diag(rng.uniform(0.5, 2.0, p.n)) @ Q.T
        Wv = np.array([[2.0, 0.5], [0.5, 1.0]])
        q = AllocationProblem(p.B, p.v, Wv, 0.5 * (Wu + Wu.T), p.lb, p.ub, p.ud)
        r = alloc.allocate(q)
        assert str(r.status) == "optimal"
        assert objective_gap(q, r.u, solve_exact(q)) <= 1e-9


@need
@pytest.mark.slow
def test_code_is_generated_once_per_size_and_cached(cache, monkeypatch):
    from allocators import cvxpygen_ as cg

    lib = cg.build("QOCOGEN", 2, 4)  # built by the tests above, or now
    assert lib.exists() and lib.parent.parent == cache
    assert (lib.parent / "key.json").exists()
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]  # no half builds left

    def no_build(*a, **k):
        raise AssertionError("rebuilt a cached library")

    monkeypatch.setattr(cg.subprocess, "run", no_build)
    assert cg.build("QOCOGEN", 2, 4) == lib
    key = cg.cache_key("QOCOGEN", 2, 4)
    assert {"cvxpygen", "cvxpy", "qocogen", "osqp"} <= set(key["versions"])
    assert cg.cache_key("QOCOGEN", 2, 5) != key and "-O2" in key["cflags"]


@need
@pytest.mark.slow
def test_closed_loop_equals_active_set(cache, tmp_path):
    """In the closed loop the certified generated solver gives active_set's slips."""
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    man = tmp_path / "tiny.toml"
    man.write_text('name = "tiny"\nsurface = "wet"\nspeed_kph = 60.0\nduration_s = 0.3\n'
                   '[steering]\nkind = "step"\namplitude_deg = 60.0\nt_start = 0.05\n'
                   'rise_s = 0.1\n')
    a = simulate(RunSpec(str(man), "proposed", "active_set", exact_gap=False)).timeseries
    b = simulate(RunSpec(str(man), "proposed", "cvxpygen_qocogen", exact_gap=False)).timeseries
    assert np.all(b["alloc_status"][b["alloc_status"] != ""] == "optimal")
    for w in ("fl", "fr", "rl", "rr"):
        assert np.max(np.abs(a[f"s_des_{w}"] - b[f"s_des_{w}"])) <= 1e-6
