"""``alloc-bench static``: the allocators alone, on allocation problems without the plant.

Problems: ``"recorded"`` is the smooth, closed-loop-like sequence of the conformance suite
(:func:`allocators.testing.seed_like_sequence`: seed-shaped 2x4 problems, yaw-weighted, about
30% with an active bound, drifting step to step, so warm starts matter); ``"random"`` is i.i.d.
problems of the same shape (:func:`allocators.testing.random_problems`). One instance per
allocator solves the whole sequence in order (as in a closed loop).

Warm-up: each instance first solves problem 0 once and is then ``reset()``; that call's time
is reported apart (``warmup_us``: numba JIT or cache load, cvxpy compilation, solver set-up)
and is not in the statistics. ``reset()`` forgets warm-start state only (cvxpy keeps its
compiled problem; the native backends set up again on the first counted call, which is part
of the per-call cost).

Per allocator (one row):

- ``success``: calls whose status is ``optimal`` *and* that pass our own checks: the bound
  violation is within the allocator's declared ``bound_tol``, and, for allocators that
  declare ``converges`` (they claim the Eq 91 optimum), the Jacobi-scaled natural residual
  of :mod:`allocators.checks` is within ``max(solution_tol, 1e-7) * max(1, box width)``.
  Heuristics and the non-WLS criteria (``converges = False``) are judged on bounds only;
- ``time_us`` median/p99/max (``AllocationResult.solve_ns``), ``iter`` median/max, ``flops``
  median (``flops_exact`` says counted, else estimated from a model; ``-`` in the table when
  the solver does not report iterations, as some do not through qpsolvers), ``viol_max`` (bound
  violation), ``err_max`` (``|Bu - v|_2``), ``gap`` median/max (relative objective gap to
  :func:`allocators.exact.solve_exact`, :func:`allocators.checks.objective_gap`);
- ``sgm``: the shifted geometric mean of the solve time relative to the fastest allocator of
  the run (qpbenchmark's method): ``exp(mean(log(t_i + s))) - s`` with shift ``s = 10 us``
  and every unsuccessful call counted at a fixed penalty of ``PENALTY_US = 10 ms`` (the same
  for every allocator, above any successful solve we measured, the way qpbenchmark counts a
  failure at its time limit). 1.0 is the fastest; a failure-free fast solver scores low.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from allocators import AllocationProblem, RegistryError, available, get
from allocators.checks import allocation_error, bound_violation, objective_gap, residuals
from allocators.exact import solve_exact
from allocators.testing import random_problems, seed_like_sequence
from experiments.sim.gaps import defined_gap, gap_applies

SHIFT_US = 10.0
PENALTY_US = 10_000.0
NATURAL_TOL = 1e-7
PROBLEM_SETS = ("recorded", "random")


def make_problems(count: int, seed: int, problems: str = "recorded") -> list[AllocationProblem]:
    """The problem set of ``alloc-bench static``."""
    if problems == "recorded":
        return seed_like_sequence(count, seed)
    if problems == "random":
        return random_problems(count, seed)
    raise ValueError(f"problems: expected one of {', '.join(PROBLEM_SETS)}, got {problems!r}")


def expand_solvers(solvers: list[str]) -> list[str]:
    """``all`` expands to every registered allocator; unknown names raise RegistryError."""
    out: list[str] = []
    for name in solvers:
        names = available() if name == "all" else [name]
        for n in names:
            get(n)  # raises RegistryError listing what exists
            if n not in out:
                out.append(n)
    if not out:
        raise RegistryError(f"no allocator named; available: {', '.join(available())}")
    return out


def shifted_geometric_mean(times_us: np.ndarray, shift: float = SHIFT_US) -> float:
    """``exp(mean(log(t + shift))) - shift`` (qpbenchmark)."""
    return float(np.exp(np.mean(np.log(np.asarray(times_us) + shift))) - shift)


def _row(name: str, probs: list[AllocationProblem], refs: list[np.ndarray]) -> dict[str, Any]:
    alloc = get(name)()
    warm = alloc.allocate(probs[0])
    alloc.reset()
    results = [alloc.allocate(p) for p in probs]
    cls_tol = max(float(alloc.solution_tol), NATURAL_TOL)
    t_us = np.array([r.solve_ns for r in results], dtype=float) / 1e3
    ok = np.zeros(len(probs), dtype=bool)
    viol = np.zeros(len(probs))
    err = np.zeros(len(probs))
    gap = np.full(len(probs), np.nan)
    applies = gap_applies(name)  # the Eq 91 gap means nothing for another criterion
    statuses: dict[str, int] = {}
    for i, (p, r, uref) in enumerate(zip(probs, results, refs, strict=True)):
        statuses[str(r.status)] = statuses.get(str(r.status), 0) + 1
        viol[i] = bound_violation(p, r.u)
        err[i] = allocation_error(p, r.u)
        if applies:
            gap[i] = defined_gap(p.data, objective_gap(p, r.u, uref))
        good = r.ok and viol[i] <= alloc.bound_tol + 1e-12
        if good and alloc.converges:
            width = float(np.max(p.ub - p.lb))
            good = residuals(p, r.u).natural <= cls_tol * max(1.0, width)
        ok[i] = good
    its = np.array([r.iterations for r in results])
    fl = np.array([r.flops for r in results], dtype=float)
    penalised = np.where(ok, t_us, PENALTY_US)
    return {
        "allocator": name,
        "exact": bool(alloc.exact),
        "calls": len(probs),
        "success": int(ok.sum()),
        "success_rate": float(ok.mean()),
        "statuses": statuses,
        "time_us_median": float(np.median(t_us)),
        "time_us_p99": float(np.percentile(t_us, 99)),
        "time_us_max": float(np.max(t_us)),
        "warmup_us": warm.solve_ns / 1e3,
        "iter_known": bool(all(r.extras.get("iterations_known", True) for r in results)),
        "iter_median": float(np.median(its)),
        "iter_max": int(np.max(its)),
        "flops_median": float(np.median(fl)),
        "flops_exact": bool(all(r.flops_exact for r in results)),
        "viol_max": float(np.max(viol)),
        "err_max": float(np.max(err)),
        "gap_median": float(np.median(gap[np.isfinite(gap)])) if np.isfinite(gap).any() else None,
        "gap_max": float(np.max(gap[np.isfinite(gap)])) if np.isfinite(gap).any() else None,
        "sgm_us": shifted_geometric_mean(penalised),
        "sgm": float("nan"),  # relative, filled in by run_static
    }


def run_static(solvers: list[str], count: int = 300, seed: int = 0,
               problems: str = "recorded") -> list[dict[str, Any]]:
    """One row per allocator (see the module docstring); ``solvers`` may contain ``all``."""
    if count < 1:
        raise ValueError(f"count: must be >= 1, got {count}")
    names = expand_solvers(list(solvers))
    probs = make_problems(count, seed, problems)
    refs = [solve_exact(p) for p in probs]
    rows = [_row(n, probs, refs) for n in names]
    best = min(r["sgm_us"] for r in rows)
    for r in rows:
        r["sgm"] = r["sgm_us"] / best if best > 0 else float("nan")
        r["problems"] = problems
        r["seed"] = seed
    return rows


def _e(x: float | None) -> str:
    return "-" if x is None else f"{x:.1e}"


STATIC_HEAD = ("allocator", "exact", "ok%", "t_med", "t_p99", "t_max", "it_med", "it_max",
               "flops_med", "viol_max", "err_max", "gap_med", "gap_max", "sgm")


def static_cells(rows: list[dict[str, Any]]) -> tuple[list[tuple[str, ...]], str]:
    """The cells of :func:`run_static` rows (columns :data:`STATIC_HEAD`) and the legend line."""
    table = []
    for r in rows:
        known = r.get("iter_known", True)
        fl = f"{r['flops_median']:.3g}" + ("" if r["flops_exact"] else "~") if known else "-"
        table.append((
            r["allocator"], "yes" if r["exact"] else "no", f"{100 * r['success_rate']:.1f}",
            f"{r['time_us_median']:.1f}", f"{r['time_us_p99']:.1f}", f"{r['time_us_max']:.1f}",
            f"{r['iter_median']:g}" if known else "-",
            f"{r['iter_max']:d}" if known else "-", fl, f"{r['viol_max']:.1e}",
            f"{r['err_max']:.3g}", _e(r["gap_median"]), _e(r["gap_max"]),
            f"{r['sgm']:.2f}",
        ))
    legend = ""
    if rows:
        r0 = rows[0]
        legend = (
            f"{r0['calls']} {r0['problems']} problems (seed {r0['seed']}); times in us; "
            "ok% = status optimal and our checks pass; flops '~' = estimated; "
            "gap = relative objective gap to exact, '-' where undefined (another criterion); "
            f"sgm = shifted geometric mean of time (shift {SHIFT_US:g} us, failures at "
            f"{PENALTY_US / 1e3:g} ms) relative to the fastest"
        )
    return table, legend


def format_static_table(rows: list[dict[str, Any]]) -> str:
    """A fixed-width text table of :func:`run_static` rows (flops: ``~`` marks an estimate)."""
    table, legend = static_cells(rows)
    widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(STATIC_HEAD)]

    def line(cells: tuple[str, ...]) -> str:
        return "  ".join(c.rjust(w) if i else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True)))

    lines = [line(STATIC_HEAD)] + [line(t) for t in table] + ([legend] if legend else [])
    return "\n".join(lines)


def print_static_table(rows: list[dict[str, Any]]) -> None:
    """:func:`run_static` rows as a ``rich`` table on stdout (the CLI's ``static``)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    table, legend = static_cells(rows)
    t = Table(box=None, caption=escape(legend) or None, caption_justify="left")
    for i, h in enumerate(STATIC_HEAD):
        t.add_column(h, justify="left" if i == 0 else "right", no_wrap=i == 0)
    for cells in table:
        t.add_row(*(escape(c) for c in cells))
    Console(width=None if sys.stdout.isatty() else 200, soft_wrap=False).print(t)
