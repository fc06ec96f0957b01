"""One numba cache strategy (issue 14): NUMBA_CACHE_DIR keyed by a hash of our sources, set by
the entry points only (experiments/numba_cache.py)."""

import os
import subprocess
import sys
import time
from importlib.metadata import entry_points
from pathlib import Path

from experiments import numba_cache as nc

ROOT = Path(__file__).resolve().parents[1]


def _tree(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    for rel in ("allocators/a.py", "plant/b.py", "vsc/c.py", "experiments/mil/d.py"):
        f = root / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(f"X = {rel!r}\n")
    (root / "plant" / "data").mkdir()
    (root / "plant" / "data" / "vehicle.toml").write_text("g = 9.81\n")
    (root / "docs").mkdir()
    (root / "docs" / "x.py").write_text("pass\n")
    return root


def _env(tmp_path: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != nc.ENV}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env.update(extra)
    return env


def test_key_changes_with_any_package_source(tmp_path):
    root = _tree(tmp_path)
    k0 = nc.source_key(root)
    assert len(k0) == 16 and k0 == nc.source_key(root)
    for rel in ("plant/b.py", "experiments/mil/d.py"):
        f = root / rel
        old = f.read_text()
        f.write_text(old + "Y = 1\n")
        assert nc.source_key(root) != k0, rel
        f.write_text(old)
        assert nc.source_key(root) == k0
    (root / "vsc" / "new.py").write_text("")  # a new module counts too
    assert nc.source_key(root) != k0


def test_key_ignores_data_and_other_folders(tmp_path):
    """The TOMLs reach the kernels as run-time arrays (no recompile); docs/ is no package."""
    root = _tree(tmp_path)
    k0 = nc.source_key(root)
    (root / "plant" / "data" / "vehicle.toml").write_text("g = 9.80665\n")
    (root / "docs" / "x.py").write_text("changed\n")
    assert nc.source_key(root) == k0


def test_configure_sets_keyed_dir_under_xdg(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    d = nc.configure(env, root=_tree(tmp_path))
    assert d == env[nc.ENV]
    assert Path(d).parent == tmp_path / "xdg" / "alloc-bench" / "numba"
    assert Path(d).is_dir() and Path(d).name == nc.source_key(tmp_path / "src")


def test_users_own_cache_dir_wins(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg"), nc.ENV: str(tmp_path / "mine")}
    assert nc.configure(env) == str(tmp_path / "mine")
    assert env[nc.ENV] == str(tmp_path / "mine")
    assert not (tmp_path / "xdg").exists()


def test_new_dir_prunes_all_but_newest(tmp_path):
    top = tmp_path / "xdg" / "alloc-bench" / "numba"
    for i in range(5):
        d = top / f"{i:016x}"
        d.mkdir(parents=True)
        t = time.time() - 86400 * (10 - i)  # days ago
        os.utime(d, (t, t))
    recent = []
    for i, c in enumerate("abc"):  # used minutes ago (another checkout may be running from it)
        d = top / (c * 16)
        d.mkdir()
        t = time.time() - 60 * (i + 1)
        os.utime(d, (t, t))
        recent.append(d)
    (top / "not-a-key").mkdir()
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    new = Path(nc.configure(env, root=_tree(tmp_path)))
    left = sorted(p.name for p in top.iterdir())
    # the newest KEEP (new, aaa, bbb) stay, ccc is within the grace time, the old ones go
    assert nc.KEEP == 3
    assert left == sorted([new.name, *(d.name for d in recent), "not-a-key"])
    # a second configure of the same tree creates nothing and prunes nothing
    (top / ("e" * 16)).mkdir()
    assert nc.configure({"XDG_CACHE_HOME": str(tmp_path / "xdg")}, root=tmp_path / "src") == str(new)
    assert (top / ("e" * 16)).exists()


def _run(code: str, env: dict[str, str]) -> str:
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


LAUNCH = ("import sys, experiments.cli as c\n"
          "def fake(argv=None):\n"
          "    import numba.core.config as nb\n"
          "    print(nb.CACHE_DIR)\n"
          "    return 0\n"
          "c.main = fake\n"
          "from experiments.launcher import main\n"
          "sys.exit(main([]))\n")


def test_launcher_sets_cache_dir_before_numba(tmp_path):
    out = _run(LAUNCH, _env(tmp_path))
    assert out == str(tmp_path / "xdg" / "alloc-bench" / "numba" / nc.source_key())


def test_launcher_respects_users_cache_dir(tmp_path):
    out = _run(LAUNCH, _env(tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "mine")))
    assert out == str(tmp_path / "mine")
    assert not (tmp_path / "xdg").exists()


def test_console_script_is_the_launcher():
    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "alloc-bench"]
    assert ep.value == "experiments.launcher:main"


def test_importing_packages_sets_nothing(tmp_path):
    code = ("import os, allocators, plant, plant.vehicle, vsc, vsc.controllers, experiments.sim.loop\n"
            "import numba.core.config as nb\n"
            "print(repr(os.environ.get('NUMBA_CACHE_DIR')), repr(nb.CACHE_DIR))\n")
    assert _run(code, _env(tmp_path)) == "None ''"
    assert not (tmp_path / "xdg").exists()


def test_cli_module_imports_no_numba(tmp_path):
    """``python -m experiments.cli`` configures the cache in its __main__ block: that works only
    while importing the CLI module imports no numba."""
    code = "import sys, experiments.cli\nprint('numba' in sys.modules)\n"
    assert _run(code, _env(tmp_path)) == "False"


def test_cold_asks_numba_where_it_caches(tmp_path, monkeypatch):
    """With NUMBA_CACHE_DIR numba caches under <dir>/<folder>_<sha1>/, not under the source's
    path: the warm plant step is seen as warm (the old check announced a 30 s compile on every
    run once the launcher set the directory)."""
    from numba.core import config

    from plant.vehicle import Vehicle

    v = Vehicle()
    v.reset(speed=20.0)
    v.step()  # the plant step is compiled or loaded, hence in the cache
    assert config.CACHE_DIR  # conftest chose it
    from experiments import harness

    assert not nc.cold() and not harness.numba_cache_cold()
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "empty"))
    assert nc.cold() and harness.numba_cache_cold()
