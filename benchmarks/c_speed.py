"""Pure-C time per solve of the embedded active set and projected Newton (issue 18), beside
cvxpygen's QOCOGEN and OSQP code on the same problems in the same run.

    python benchmarks/c_speed.py [--count 2000] [--repeat 30] [--no-codegen]

Two problem sets of the 2x4 allocation problem: the smooth seed-like sequence (as a closed
loop produces it; the active set and the Newton warm-started along it, OSQP warm-starting itself) and the
well-scaled generator set solved cold (the problems of the issue's own measurement). Each C
program is compiled at ``-O2`` and loops over problems held in memory; the figure is the
mean time per solve of the best of ``--repeat`` passes (and of the median pass). Every
answer is checked against the numba ``active_set`` (max |du| / box width, max relative
objective gap; for the generated solvers over the calls whose status said solved, which are
counted). The generated solvers' time includes their parameter updates (as an ECU pays
it). Target: at most 0.3 us per solve for the active set in C.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import allocators as A  # noqa: E402
from allocators.c.build import C_DIR, compiler  # noqa: E402
from allocators.checks import objective_gap  # noqa: E402
from allocators.generators import well_scaled_problems  # noqa: E402
from allocators.testing import seed_like_sequence  # noqa: E402

HERE = Path(__file__).resolve().parent / "c"
TARGET_NS = 300.0
#: (label, cvxpygen solver, extra C flags of our main)
CPG_VARIANTS = (("QOCOGEN default", "QOCOGEN", ""),
                ("OSQP default", "OSQP", "-DCPG_OSQP"),
                ("OSQP eps=1e-8", "OSQP", "-DCPG_OSQP -DCPG_OSQP_EPS=1e-8"))


def _run(cmd: list[str], cwd: Path | None = None) -> str:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:3])}...: exit {res.returncode}: "
                           f"{(res.stderr or res.stdout).strip().splitlines()[-1:]}")
    return res.stdout


def _reference(problems, warm: bool) -> np.ndarray:
    alloc = A.get("active_set")(warm_start=warm)
    return np.array([alloc.allocate(p).u for p in problems])


def _err(problems, u: np.ndarray, ref: np.ndarray) -> str:
    """max |du| / box width and max relative objective gap to the numba active set (the
    generated solvers' answers are clipped into the box first: a bound violation is not a gain)."""
    w = np.array([np.max(p.ub - p.lb) for p in problems])
    du = float(np.max(np.max(np.abs(u - ref), axis=1) / w))
    gap = max(objective_gap(p, np.clip(x, p.lb, p.ub), r) for p, x, r in zip(problems, u, ref, strict=True))
    return f"{du:>13.2e} {gap:>9.1e}"


def bench_active_set(work: Path, problems, cold: bool, repeat: int, real: str,
                     kernel: str = "active_set") -> dict:
    """Time the embedded ``kernel`` (``active_set`` or ``fixed_point_newton``: its default tol
    1e-7 in double, 1e-5 in float, and max_iter; see ``c/bench_fixed_point_newton.c``)."""
    m, n = problems[0].B.shape
    exe = work / f"bench_{kernel}_{real}"
    if not exe.exists():
        flags = ["-DAB_FLOAT"] if real == "float" else []
        _run([compiler() or "cc", "-std=c99", "-O2", "-ffp-contract=off", f"-DAB_M={m}", f"-DAB_N={n}",
              *flags, f"-I{C_DIR}", str(HERE / f"bench_{kernel}.c"), str(C_DIR / f"ab_{kernel}.c"),
              "-lm", "-o", str(exe)])
    f = work / "problems.bin"
    with open(f, "wb") as fh:
        fh.write(np.array([len(problems), int(cold)], dtype=np.int32).tobytes())
        for p in problems:
            fh.write(np.ascontiguousarray(p.data, dtype=np.float64).tobytes())
    out = _run([str(exe), str(f), str(work / "u.bin"), str(repeat)]).split()
    u = np.fromfile(work / "u.bin").reshape(len(problems), n)
    return {"best": float(out[1]), "median": float(out[2]), "iters": float(out[4]), "u": u}


def _cpg_params(problems) -> bytes:
    m, n = problems[0].B.shape
    rows = [np.array([len(problems), m, n], dtype=np.int32).tobytes()]
    for p in problems:
        d, V = np.linalg.eigh(p.Wv)
        S = V @ np.diag(np.sqrt(np.maximum(d, 0.0))) @ V.T  # Wv^(1/2): Bs = S B, vs = S v
        ws = np.sqrt(np.diag(p.Wu))
        rows.append(np.concatenate([(S @ p.B).ravel(order="F"), S @ p.v, ws, ws * p.ud, p.lb, p.ub]).tobytes())
    return b"".join(rows)


def generate_cpg(work: Path, solver: str, m: int, n: int, tag: str) -> Path:
    """Generate cvxpygen code for the DPP form (Bs = Wv^(1/2) B, vs = Wv^(1/2) v, ws = diag
    Wu^(1/2), cs = ws ud, lb, ub as parameters); returns its C directory."""
    import contextlib
    import io

    import cvxpy as cp
    from cvxpygen import cpg

    u = cp.Variable(n, name="u")
    Bs, vs = cp.Parameter((m, n), name="Bs"), cp.Parameter(m, name="vs")
    ws, cs = cp.Parameter(n, name="ws", nonneg=True), cp.Parameter(n, name="cs")
    lb, ub = cp.Parameter(n, name="lb"), cp.Parameter(n, name="ub")
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(Bs @ u - vs) + 0.5 * cp.sum_squares(cp.multiply(ws, u) - cs)),
                      [u >= lb, u <= ub])
    for par, val in ((Bs, np.ones((m, n))), (vs, np.ones(m)), (ws, np.ones(n)), (cs, np.zeros(n)),
                     (lb, -np.ones(n)), (ub, np.ones(n))):
        par.value = val
    code = work / f"cpg_{tag}"
    cwd = os.getcwd()
    os.chdir(work)
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            cpg.generate_code(prob, code_dir=code.name, solver=solver, wrapper=False)
    finally:
        os.chdir(cwd)
    c = code / "c"
    shutil.copy(HERE / "bench_cpg.c", c / "src" / "cpg_example.c")  # our timing main
    cm = c / "CMakeLists.txt"  # cvxpygen adds -O3; -O2 as for the active set
    cm.write_text(re.sub(r"\$\{CMAKE_C_FLAGS\} -O3", "${CMAKE_C_FLAGS} -O2", cm.read_text()))
    return c


def build_cpg(c: Path, flags: str, tag: str) -> Path:
    """Build the generated code with our main through its own CMake (no wrapper, nothing
    fetched), at -O2."""
    b = c / f"build_{tag}"
    _run(["cmake", "-S", str(c), "-B", str(b), "-DCMAKE_BUILD_TYPE=", f"-DCMAKE_C_FLAGS=-O2 {flags}"])
    _run(["cmake", "--build", str(b), "--target", "cpg_example", "-j", "1"])
    return next(b.rglob("cpg_example"))


def bench_cpg(exe: Path, work: Path, problems, repeat: int) -> dict:
    f = work / "params.bin"
    f.write_bytes(_cpg_params(problems))
    out = _run([str(exe), str(f), str(work / "u_cpg.bin"), str(repeat)]).split()
    n = problems[0].B.shape[1]
    u = np.fromfile(work / "u_cpg.bin").reshape(len(problems), n + 1)
    return {"best": float(out[1]), "median": float(out[2]), "ok": int(out[4]), "u": u[:, :n],
            "solved": u[:, n] == 1.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--no-codegen", action="store_true", help="skip the cvxpygen solvers")
    args = ap.parse_args()
    if compiler() is None:
        print("c_speed: no C compiler ('cc' or $CC): nothing to time")
        return 1
    sets = [("seed-like sequence, warm", seed_like_sequence(args.count), False),
            ("well-scaled set, cold", well_scaled_problems(args.count), True)]
    cpg_exes: dict[str, Path | str] = {}
    with tempfile.TemporaryDirectory(prefix="c_speed_") as tmp:
        work = Path(tmp)
        if not args.no_codegen:
            try:
                import cvxpygen  # noqa: F401
            except ImportError:
                cpg_exes = {v[0]: "cvxpygen not installed (pip install cvxpygen)" for v in CPG_VARIANTS}
            else:
                for label, solver, flags in CPG_VARIANTS:
                    try:
                        tag = re.sub(r"\W", "_", label)
                        cpg_exes[label] = build_cpg(generate_cpg(work, solver, 2, 4, tag), flags, tag)
                    except Exception as exc:  # report why, time the others
                        cpg_exes[label] = f"{type(exc).__name__}: {exc}"
        print(f"pure-C time per solve, 2x4 allocation problem, {args.count} problems, best (median) "
              f"of {args.repeat} passes, -O2; target for active_set: {TARGET_NS / 1000:.1f} us")
        print(f"{'set':<26} {'solver':<20} {'us/solve':>9} {'(median)':>9} {'iters':>6} "
              f"{'max|du|/width':>14} {'max gap':>9} {'solved':>7}")
        for label, probs, cold in sets:
            ref = _reference(probs, warm=not cold)
            for real in ("double", "float"):
                r = bench_active_set(work, probs, cold, args.repeat, real)
                mark = "  <= target" if r["best"] <= TARGET_NS else "  > target"
                print(f"{label:<26} {'active_set C ' + real:<20} {r['best'] / 1e3:>9.3f} "
                      f"{r['median'] / 1e3:>9.3f} {r['iters']:>6.2f} {_err(probs, r['u'], ref)} "
                      f"{'':>7}{mark}")
            for real in ("double", "float"):
                r = bench_active_set(work, probs, cold, args.repeat, real, "fixed_point_newton")
                print(f"{label:<26} {'fp_newton C ' + real:<20} {r['best'] / 1e3:>9.3f} "
                      f"{r['median'] / 1e3:>9.3f} {r['iters']:>6.2f} {_err(probs, r['u'], ref)}")
            for name, exe in cpg_exes.items():
                if isinstance(exe, str):
                    print(f"{label:<26} {name:<20} not timed: {exe}")
                    continue
                r = bench_cpg(exe, work, probs, max(1, args.repeat // 6))
                ok = r["solved"]  # accuracy over the calls whose status said solved
                print(f"{label:<26} {name:<20} {r['best'] / 1e3:>9.3f} {r['median'] / 1e3:>9.3f} "
                      f"{'':>6} {_err([p for p, k in zip(probs, ok, strict=True) if k], r['u'][ok], ref[ok])} "
                      f"{r['ok']:>4}/{len(probs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
