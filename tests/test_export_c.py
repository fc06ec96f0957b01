"""``alloc-bench export-c``: the files an ECU project copies compile, run and are the tested
solver at the fixed size; bad sizes, solvers and directories are refused in one line."""

import shutil
import subprocess
from pathlib import Path

import pytest

from allocators.c import build as cbuild
from experiments.cli import main
from experiments.offline.export_c import FILES, FILES_BY_SOLVER

ROOT = Path(__file__).resolve().parents[1]
CC = cbuild.compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler ('cc' or $CC) on PATH")


def _cc(d: Path, *sources: str, out: str = "a.out") -> Path:
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", *sources, "-lm", "-o", out]
    res = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return d / out


@needs_cc
@pytest.mark.parametrize("m,n,flt", [(2, 4, False), (3, 6, True)])
def test_export_compiles_and_runs(tmp_path, capsys, m, n, flt):
    d = tmp_path / "ecu"
    argv = ["export-c", "--solver", "active_set", "--m", str(m), "--n", str(n), str(d)]
    assert main(argv + (["--float"] if flt else [])) == 0
    assert sorted(p.name for p in d.iterdir()) == sorted(FILES)
    h = (d / "ab_active_set.h").read_text()
    assert f"#define AB_M {m}\n" in h and f"#define AB_N {n}\n" in h and ("#define AB_FLOAT" in h) == flt
    assert "ab_solve(const ab_problem *p" in (d / "README.md").read_text()
    run = subprocess.run([str(_cc(d, "example_main.c", "ab_active_set.c"))], capture_output=True, text=True)
    assert run.returncode == 0 and "status 0" in run.stdout, run.stdout
    # the repository's C unit tests pass against the exported files, with no -D flags
    shutil.copy(ROOT / "allocators" / "c" / "test_ab_active_set.c", d)
    run = subprocess.run([str(_cc(d, "test_ab_active_set.c", "ab_active_set.c", out="t"))],
                         capture_output=True, text=True, timeout=60)
    kind = "float" if flt else "double"
    assert run.returncode == 0 and f"{m}x{n} {kind}: ok" in run.stdout, run.stdout[-1000:]


@needs_cc
@pytest.mark.parametrize("m,n,flt", [(2, 4, False), (3, 6, True)])
def test_export_fixed_point_newton_compiles_and_runs(tmp_path, m, n, flt):
    d, other = tmp_path / "ecu", tmp_path / "as"
    size = ["--m", str(m), "--n", str(n)] + (["--float"] if flt else [])
    assert main(["export-c", "--solver", "fixed_point_newton", *size, str(d)]) == 0
    assert sorted(p.name for p in d.iterdir()) == sorted(FILES_BY_SOLVER["fixed_point_newton"])
    h = (d / "ab_fixed_point_newton.h").read_text()
    assert f"#define AB_M {m}\n" in h and f"#define AB_N {n}\n" in h and ("#define AB_FLOAT" in h) == flt
    assert "ab_fpn_solve(const ab_problem *p" in (d / "README.md").read_text()
    run = subprocess.run([str(_cc(d, "example_main.c", "ab_fixed_point_newton.c"))], capture_output=True,
                         text=True)
    assert run.returncode == 0 and "status 0" in run.stdout, run.stdout
    # the C unit tests (they link the active set, exported at the same size) pass, no -D flags
    assert main(["export-c", "--solver", "active_set", *size, str(other)]) == 0
    for f in ("ab_active_set.h", "ab_active_set.c"):
        shutil.copy(other / f, d)
    shutil.copy(ROOT / "allocators" / "c" / "test_ab_fixed_point_newton.c", d)
    exe = _cc(d, "test_ab_fixed_point_newton.c", "ab_fixed_point_newton.c", "ab_active_set.c", out="t")
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    kind = "float" if flt else "double"
    assert run.returncode == 0 and f"{m}x{n} {kind}: ok" in run.stdout, run.stdout[-1000:]


@pytest.mark.parametrize("args,msg", [
    (["--m", "0"], "--m 0: must be from 1 to 64"),
    (["--n", "65"], "--n 65: must be from 1 to 64"),
    (["--solver", "osqp"], "no C port; available: active_set, fixed_point_newton"),
    (["--m", "two"], "invalid int value"),
])
def test_bad_arguments_one_line(tmp_path, capsys, args, msg):
    d = tmp_path / "out"
    assert main(["export-c", *args, str(d)]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and not d.exists()


def test_bad_directories_refused_and_untouched(tmp_path, capsys):
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.c").write_text("keep")
    assert main(["export-c", str(full)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert [p.name for p in full.iterdir()] == ["mine.c"]
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["export-c", str(f)]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert main(["export-c", str(tmp_path / "no" / "such" / "dir")]) == 2
    assert "does not exist" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["export-c", str(empty)]) == 0  # an empty directory is fine
    assert sorted(p.name for p in empty.iterdir()) == sorted(FILES)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dir left
