"""``alloc-bench export-c``: the embedded C allocator as files for an ECU project.

Writes into a new (or empty) directory: ``ab_active_set.h`` (``--solver fixed_point_newton``:
``ab_fixed_point_newton.h``) with the problem size (and the precision) fixed, the ``.c`` file
unchanged from ``allocators/c/``, ``README.md`` (the
interface) and ``example_main.c`` (a tiny program that solves one problem). The files are
written into a temporary directory beside the target and renamed into place, so a failure
leaves nothing half written.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

from allocators.c.build import C_DIR, MAX_SIZE

#: solvers with an embedded C port
SOLVERS = ("active_set", "fixed_point_newton")
FILES = ("ab_active_set.h", "ab_active_set.c", "README.md", "example_main.c")
#: solver -> the files written
FILES_BY_SOLVER = {
    "active_set": FILES,
    "fixed_point_newton": ("ab_fixed_point_newton.h", "ab_fixed_point_newton.c", "README.md",
                           "example_main.c"),
}


class ExportError(ValueError):
    """A bad solver, size or directory (one line)."""


def fixed_header(m: int, n: int, real: str, header: str = "ab_active_set.h") -> str:
    """The header with AB_M, AB_N (and AB_FLOAT for float) fixed in place of the defaults."""
    text = (C_DIR / header).read_text()
    block = re.compile(r"#ifndef AB_M\n#define AB_M \d+\n#endif\n#ifndef AB_N\n#define AB_N \d+\n#endif\n")
    if not block.search(text):  # pragma: no cover - guards an edit of the header
        raise RuntimeError(f"{header}: size block not found")
    fixed = (f"/* sizes fixed by alloc-bench export-c: {m} virtual controls, {n} actuators */\n"
             f"#define AB_M {m}\n#define AB_N {n}\n")
    if real == "float":
        fixed += "#ifndef AB_FLOAT\n#define AB_FLOAT\n#endif\n"
    return block.sub(fixed, text, count=1)


def readme(m: int, n: int, real: str) -> str:
    return f"""# ab_active_set: embedded active-set control allocation ({m} x {n}, {real})

Exported by `alloc-bench export-c --solver active_set --m {m} --n {n}`. C99, no dependency
but `<math.h>` (`sqrt{'f' if real == 'float' else ''}`), no dynamic memory, no recursion, no
global state: every buffer has a size fixed at compile time by `AB_M = {m}` (virtual controls)
and `AB_N = {n}` (actuators) in `ab_active_set.h`. `ab_real` is `{real}`.

## Problem

    min_u  1/2 (B u - v)' Wv (B u - v) + 1/2 (u - ud)' Wu (u - ud)   subject to  lb <= u <= ub

`B` is `AB_M x AB_N` row-major (`B[i*AB_N + j]`), `Wv` symmetric positive semidefinite,
`Wu` symmetric positive definite, `lb <= ub`. Diagonal weights are detected (exact zeros off
the diagonal) and used.

## Interface (`ab_active_set.h`)

    void ab_init(ab_state *s, const ab_problem *p);   /* cold start: u = ud, no bound active */
    int  ab_solve(const ab_problem *p, ab_state *s, int max_iter, ab_info *info);

- `ab_problem`: fields `B`, `v`, `Wv`, `Wu`, `ud`, `lb`, `ub` (arrays of `ab_real`).
- `ab_state`: `u` (the answer, and the next call's warm start) and `W` (working set: 0 free,
  -1 at `lb`, +1 at `ub`). Keep one `ab_state` per allocation loop and call `ab_init` once:
  in a control loop the previous call's working set makes most calls one or two iterations.
- `max_iter`: iteration cap (alloc-bench uses 100; at most `AB_N + 1` iterations are needed
  from a cold start on most problems). `info` (may be NULL): iterations and flops.
- Returns `AB_OPTIMAL` (0), `AB_MAX_ITER` (1: `u` is feasible but not proven optimal),
  `AB_PIVOT` (2: `H = B'WvB + Wu` not positive definite) or `AB_NONFINITE` (3). After 2 or 3
  call `ab_init` before the next solve and use a fallback for this sample.
- `ab_solve_packed` is the entry alloc-bench's Python backend uses (its packed float64 layout);
  an ECU project does not need it.

Memory: `sizeof(ab_problem) + sizeof(ab_state)` wherever you keep them, and inside
`ab_solve` about `2*AB_N*AB_N + AB_M*AB_N + AB_M + 3*AB_N` `ab_real`s and `AB_N` ints of
stack (fixed at compile time).

## Build

    cc -std=c99 -O2 -ffp-contract=off -c ab_active_set.c
    cc -std=c99 -O2 example_main.c ab_active_set.c -lm -o example && ./example

`-ffp-contract=off` keeps the double build bit-identical to alloc-bench's `active_set`
(numba); without it a compiler may fuse multiply-adds and round differently (still correct).
The float build (`AB_FLOAT`) solves in single precision: on seed-like problems u is within
1e-4 of the box width of the double answer; on ill-conditioned problems (cond(H) > 1e4) the
float answer can differ along directions where the cost is nearly flat.
"""


_FILL_PROBLEM = """    for (i = 0; i < AB_M; i++) {
        for (j = 0; j < AB_N; j++) /* an effectiveness matrix: each actuator moves each output */
            p.B[i * AB_N + j] = (ab_real)(((i + j) % 2 ? -1.0 : 1.0) * (1.0 + 0.25 * j));
        p.v[i] = (ab_real)(4.0 - 3.0 * i); /* the demand: more than the box gives */
        for (j = 0; j < AB_M; j++)
            p.Wv[i * AB_M + j] = (ab_real)(i == j ? 1.0 : 0.0);
    }
    for (i = 0; i < AB_N; i++) {
        for (j = 0; j < AB_N; j++)
            p.Wu[i * AB_N + j] = (ab_real)(i == j ? 0.01 : 0.0);
        p.ud[i] = 0;
        p.lb[i] = (ab_real)-0.5;
        p.ub[i] = (ab_real)0.5;
    }
"""  # the examples' problem (C), shared by both ports


def example_main(m: int, n: int) -> str:
    return f"""/* example_main.c: solve one {m} x {n} allocation problem, then again warm-started. */
#include <stdio.h>

#include "ab_active_set.h"

int main(void)
{{
    ab_problem p;
    ab_state s;
    ab_info info;
    int i, j, st;
{_FILL_PROBLEM}    ab_init(&s, &p);
    st = ab_solve(&p, &s, 100, &info);
    printf("status %d after %d iterations:", st, info.iterations);
    for (i = 0; i < AB_N; i++)
        printf(" %.6f", (double)s.u[i]);
    printf("\\n");
    st = ab_solve(&p, &s, 100, &info); /* the next sample: warm-started */
    printf("warm-started: status %d after %d iteration(s)\\n", st, info.iterations);
    return st == AB_OPTIMAL ? 0 : 1;
}}
"""


def readme_newton(m: int, n: int, real: str) -> str:
    return f"""# ab_fixed_point_newton: embedded projected-Newton control allocation ({m} x {n}, {real})

Exported by `alloc-bench export-c --solver fixed_point_newton --m {m} --n {n}`. C99, no
dependency but `<math.h>` (`sqrt{'f' if real == 'float' else ''}`), no dynamic memory, no
recursion, no global state: every buffer has a size fixed at compile time by `AB_M = {m}`
(virtual controls) and `AB_N = {n}` (actuators) in `ab_fixed_point_newton.h`. `ab_real` is
`{real}`. The port of alloc-bench's `fixed_point_newton` (projected Newton on the free set,
Bertsekas 1982, Armijo search along the projection arc).

## Problem

    min_u  1/2 (B u - v)' Wv (B u - v) + 1/2 (u - ud)' Wu (u - ud)   subject to  lb <= u <= ub

`B` is `AB_M x AB_N` row-major (`B[i*AB_N + j]`), `Wv` symmetric positive semidefinite,
`Wu` symmetric positive definite, `lb <= ub`. Diagonal weights are detected and used.

## Interface (`ab_fixed_point_newton.h`)

    void ab_fpn_init(ab_fpn_state *s, const ab_problem *p);   /* cold start: u = ud */
    int  ab_fpn_solve(const ab_problem *p, ab_fpn_state *s, ab_real mu_wu, ab_real tol,
                      int max_iter, ab_fpn_info *info);

- `ab_fpn_state`: `u` (the answer, and the next call's warm start). Keep one per allocation
  loop and call `ab_fpn_init` once.
- `mu_wu`: a positive lower bound of the least eigenvalue of `Wu`, or `-1` to take it from `Wu`
  (its least diagonal entry when diagonal, else Gershgorin's bound). The stop rule uses it.
- `tol`: the relative objective gap the stop rule proves (`AB_FPN_TOL` = 1e-7, alloc-bench's
  default; in float choose about 1e-5: 1e-7 is below float rounding of the cost).
  `max_iter`: `AB_FPN_MAX_ITERATIONS` (200). `info` (may be NULL): iterations and flops.
- Returns `AB_FPN_OPTIMAL` (0: gap <= tol proved), `AB_FPN_MAX_ITER` (1: `u` in the box, gap
  not proved), `AB_FPN_FAILED` (2: non-positive pivot or non-finite iterate) or
  `AB_FPN_ZERO_DIVISOR` (3: degenerate weights). After 2 or 3 call `ab_fpn_init` and use a
  fallback for this sample.
- `ab_fpn_solve_packed` is the entry alloc-bench's Python backend uses; an ECU project does
  not need it.

## Build

    cc -std=c99 -O2 -ffp-contract=off example_main.c ab_fixed_point_newton.c -lm -o example

`-ffp-contract=off` keeps the double build bit-identical to alloc-bench's `fixed_point_newton`
(numba).
"""


def example_main_newton(m: int, n: int) -> str:
    return f"""/* example_main.c: solve one {m} x {n} allocation problem, then again warm-started. */
#include <stdio.h>

#include "ab_fixed_point_newton.h"

#ifdef AB_FLOAT
#define TOL 1e-5f /* AB_FPN_TOL (1e-7) is below float rounding of the cost */
#else
#define TOL AB_FPN_TOL
#endif

int main(void)
{{
    ab_problem p;
    ab_fpn_state s;
    ab_fpn_info info;
    int i, j, st;
{_FILL_PROBLEM}    ab_fpn_init(&s, &p);
    st = ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info);
    printf("status %d after %d iterations:", st, info.iterations);
    for (i = 0; i < AB_N; i++)
        printf(" %.6f", (double)s.u[i]);
    printf("\\n");
    st = ab_fpn_solve(&p, &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info); /* the next sample */
    printf("warm-started: status %d after %d iteration(s)\\n", st, info.iterations);
    return st == AB_FPN_OPTIMAL ? 0 : 1;
}}
"""


def export_c(solver: str, m: int, n: int, out: Path, real: str = "double") -> list[Path]:
    """Write the files into ``out`` (new or empty). Returns their paths."""
    if solver not in SOLVERS:
        raise ExportError(f"--solver {solver!r}: no C port; available: {', '.join(SOLVERS)}")
    for label, k in (("--m", m), ("--n", n)):
        if not 1 <= k <= MAX_SIZE:
            raise ExportError(f"{label} {k}: must be from 1 to {MAX_SIZE}")
    if real not in ("double", "float"):
        raise ExportError(f"real {real!r}: expected double or float")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        raise ExportError(f"{out}: directory is not empty (give a new or empty one)")
    parent = out.resolve().parent
    if not parent.is_dir():
        raise ExportError(f"{out}: parent directory {parent} does not exist")
    files = FILES_BY_SOLVER[solver]
    if solver == "active_set":
        texts = {"README.md": readme(m, n, real), "example_main.c": example_main(m, n)}
    else:
        texts = {"README.md": readme_newton(m, n, real), "example_main.c": example_main_newton(m, n)}
    texts[files[0]] = fixed_header(m, n, real, files[0])
    texts[files[1]] = (C_DIR / files[1]).read_text()
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}."))
    try:
        for name in files:
            (tmp / name).write_text(texts[name])
        os.chmod(tmp, 0o755)
        os.replace(tmp, out)  # an empty target directory is replaced whole
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / name for name in files]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR", help="new or empty directory for the C files")
    p.add_argument("--solver", default="active_set", help=f"one of {', '.join(SOLVERS)}")
    p.add_argument("--m", type=int, default=2, help="virtual controls (default 2)")
    p.add_argument("--n", type=int, default=4, help="actuators (default 4)")
    p.add_argument("--float", action="store_true", help="single-precision build (AB_FLOAT)")


def cmd_export_c(args: argparse.Namespace) -> int:
    try:
        files = export_c(args.solver, args.m, args.n, Path(args.dir), "float" if args.float else "double")
    except ExportError as exc:
        print(f"alloc-bench export-c: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0
