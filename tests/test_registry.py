"""Registry, plugins (file, module, entry point) and the example package."""

import subprocess
import sys
from pathlib import Path

import pytest

import allocators as A
from allocators.registry import REGISTRY, RegistryError
from allocators.testing import check_allocator

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def scratch_names():
    names: list[str] = []
    yield names
    for n in names:
        entry = REGISTRY.entries.pop(n, None)
        if entry is not None:
            sys.modules.pop(entry.cls.__module__, None)


def test_builtins_listed():
    names = A.available()
    for n in ["exact", "active_set", "fixed_point", "fixed_point_seed", "pinv_clip", "cgi", "wheel_select"]:
        assert n in names
    inst = A.get("active_set")()
    assert isinstance(inst, A.Allocator) and inst is not A.get("active_set")()


def test_unknown_name_lists_available():
    with pytest.raises(RegistryError, match="available: .*active_set"):
        A.get("no_such_solver")


def test_clash_names_both_sources(scratch_names):
    scratch_names.append("clash_test")

    @A.register("clash_test")
    class One(A.Allocator):
        pass

    with pytest.raises(RegistryError, match="registered twice.*built-in.*One.*Two"):
        @A.register("clash_test")
        class Two(A.Allocator):
            pass


def test_variant_rejected_when_unsupported():
    with pytest.raises(RegistryError, match="variant"):
        A.get("exact@fast")


def test_plugin_file(scratch_names):
    scratch_names.append("equal_split")
    added = A.load_plugin(str(ROOT / "examples" / "plugin_file.py"))
    assert added == ["equal_split"]
    assert A.describe("equal_split")["source"].startswith("plugin ")
    check_allocator(A.get("equal_split"), count=50)


def test_plugin_errors():
    with pytest.raises(RegistryError, match="not found"):
        A.load_plugin("no/such/file.py")
    with pytest.raises(RegistryError, match="not found"):
        A.load_plugin("no_such_module_xyz")


def test_plugin_import_error(tmp_path):
    bad = tmp_path / "bad_plugin.py"
    bad.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(RegistryError, match="failed to import.*boom"):
        A.load_plugin(str(bad))


def test_entry_point_example_package(tmp_path):
    """The examples/ package registers through its entry point. We expose it to a fresh
    interpreter the way an install would: its source on the path and a dist-info folder
    carrying the entry_points.txt that pip writes from its pyproject.toml."""
    dist = tmp_path / "my_allocator-0.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: my-allocator\nVersion: 0.1.0\n")
    (dist / "entry_points.txt").write_text(
        "[alloc_bench.allocators]\nscaled_gradient = my_allocator:ScaledGradient\n")
    src = ROOT / "examples" / "my_allocator" / "src"
    code = (
        "import allocators as A\n"
        "from allocators.testing import check_allocator\n"
        "d = A.describe('scaled_gradient')\n"
        "assert d['source'] == 'entry point my-allocator', d\n"
        "print(check_allocator(A.get('scaled_gradient'), count=60))\n"
    )
    env_path = f"{tmp_path}:{src}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"}, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "checks passed" in out.stdout
    # and the plugin's own test passes
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(ROOT / "examples" / "my_allocator" / "tests")],
                         capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("bad", ["a/b", "..", ".", " padded", "padded ", "back\\slash"])
def test_names_that_are_not_folder_names_refused(bad):
    """Issue 12/13: a registered name becomes an output folder; '/' or '..' would escape it."""
    with pytest.raises(RegistryError, match="surrounding whitespace"):
        A.register(bad)(A.get("exact").cls)
    assert bad not in A.available()


def test_class_registered_under_two_names_keeps_each(scratch_names):
    class Twice(A.Allocator):
        def _solve(self, p):
            return A.AllocationResult(p.lb.copy(), A.Status.OPTIMAL)

    A.register("twice_a")(Twice)
    A.register("twice_b")(Twice)
    scratch_names += ["twice_a", "twice_b"]
    assert A.get("twice_a")().name == "twice_a"
    assert A.get("twice_b")().name == "twice_b"
    assert A.describe("twice_a")["name"] == "twice_a"
    assert not Twice.name  # nothing written onto the class


def test_broken_entry_point_warns_every_time_and_others_load(tmp_path):
    dist = tmp_path / "two_plugins-0.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: two-plugins\nVersion: 0.1.0\n")
    (dist / "entry_points.txt").write_text(
        "[alloc_bench.allocators]\naaa_broken = no_such_module_xyz:Nope\n"
        "scaled_gradient = my_allocator:ScaledGradient\n")
    src = ROOT / "examples" / "my_allocator" / "src"
    code = (
        "import warnings\n"
        "import allocators as A\n"
        "from allocators.registry import PluginWarning\n"
        "for _ in range(2):\n"
        "    with warnings.catch_warnings(record=True) as w:\n"
        "        warnings.simplefilter('always')\n"
        "        names = A.available()\n"
        "    assert 'scaled_gradient' in names and 'active_set' in names, names\n"
        "    assert any(issubclass(x.category, PluginWarning) and 'aaa_broken' in str(x.message)\n"
        "               for x in w), [str(x.message) for x in w]\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": f"{tmp_path}:{src}", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert "ok" in out.stdout
