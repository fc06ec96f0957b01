"""The default campaign's wall time, engine overhead and memory (issues 6 and 14):
``alloc-bench`` (the default comparison, every built-in maneuver) through the CLI.

    python benchmarks/campaign_default.py [--jobs 2] [--solver fixed_point,fixed_point_newton,osqp]
        [--powertrain hybrid,conventional] [--cold]

Runs, each into a fresh results folder: (``--cold`` only) once with numba's cache cold (a fresh
cache directory, as on a clean clone); once to make sure the cache is warm (not reported);
once warm (the figure against the target: at most 10 s on 2 cores); and once more into the
warm run's folder, where every run is skipped (the engine's fixed cost: start-up, planning,
resume checks, summary and report).

Engine overhead = warm wall - (sum of the runs' simulation times, ``wall_s`` of summary.csv)
/ jobs: what the engine adds to an ideal split of the simulation over the workers (CLI
start-up, pool start-up, per-worker imports and numba cache loading, KPIs, writing, the
summary and report, and the load imbalance of the last runs).

Memory: the peak resident set of the parent and of the largest worker (getrusage); the peak
of the whole campaign is at most parent + jobs x worker, reported against the 2 GB target.
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import subprocess
import sys
import tempfile
import time

TARGET_WARM_S = 10.0  # issue 14: the default campaign warm on 2 cores
TARGET_COLD_S = 90.0  # issue 6


CPU: list[float] = []  # CPU seconds (user + sys) of each run(), the CLI and its workers


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(args: list[str], env: dict[str, str]) -> tuple[float, int]:
    c0 = _children_cpu()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "experiments.cli", *args], env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    CPU.append(_children_cpu() - c0)
    if p.returncode != 0:
        print(p.stderr[-2000:], file=sys.stderr)
    return wall, p.returncode


def sim_seconds(out: str) -> tuple[int, float, float]:
    """(runs, sum of their simulation wall times, of their simulation CPU times; NaN where
    summary.csv does not say) from summary.csv."""
    with open(os.path.join(out, "summary.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    cpu = (sum(float(r["sim_cpu_s"]) for r in rows) if rows and all(r.get("sim_cpu_s")
                                                                       for r in rows)
           else float("nan"))
    return len(rows), sum(float(r["wall_s"]) for r in rows if r.get("wall_s")), cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--solver", default=None, help="default: the CLI's default solvers")
    ap.add_argument("--powertrain", default=None,
                    help="the CLI's --powertrain (hybrid,conventional: the 63 runs of issue 14's "
                         "target, before proposed@hub was added)")
    ap.add_argument("--cold", action="store_true", help="also time a run with a cold numba cache")
    ap.add_argument("--no-warmup", action="store_true",
                    help="skip the warm-up run (numba's cache is known to be warm)")
    a = ap.parse_args()
    sol = ["--solver", a.solver] if a.solver else []
    sol += ["--powertrain", a.powertrain] if a.powertrain else []
    base = [*sol, "--jobs", str(a.jobs), "-q"]
    rows: list[tuple[str, float, int, str]] = []
    with tempfile.TemporaryDirectory() as out:
        if a.cold:
            with tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                wall, rc = run([*base, "--out", os.path.join(out, "cold")], env)
                rows.append(("cold numba cache (clean clone)", wall, rc,
                             f"target {TARGET_COLD_S:.0f} s"))
        env = dict(os.environ)
        if not a.no_warmup:
            run([*base, "--out", os.path.join(out, "warmup")], env)  # the cache as it is: warm it
        warm = os.path.join(out, "warm")
        wall, rc = run([*base, "--out", warm], env)
        warm_cpu = CPU[-1]
        rows.append(("warm numba cache", wall, rc, f"target {TARGET_WARM_S:.0f} s"))
        skip, rc2 = run([*base, "--out", warm], env)
        rows.append(("resume, every run skipped", skip, rc2, "engine fixed cost"))
        n, sim, sim_cpu = sim_seconds(warm)
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"default campaign ({' '.join(sol) or 'default solvers'}, --jobs {a.jobs}, {n} runs):")
    for label, w, r, target in rows:
        print(f"  {label:<32} {w:7.1f} s wall  (exit {r}; {target})")
    ideal = sim / a.jobs
    print(f"  simulation (sum of the runs' wall_s) {sim:7.1f} s; / {a.jobs} jobs = {ideal:.1f} s")
    print(f"  engine overhead (warm wall - simulation / jobs) {wall - ideal:7.1f} s "
          f"({(wall - ideal) / wall:.0%} of the warm wall)")
    # CPU seconds do not grow when other processes share the cores (wall seconds do)
    print(f"  CPU: warm campaign {warm_cpu:.1f} s (CLI + workers), of which simulation "
          f"{sim_cpu:.1f} s: engine {warm_cpu - sim_cpu:.1f} s CPU "
          f"({(warm_cpu - sim_cpu) / n:.2f} s per run); resume {CPU[-1]:.1f} s CPU")
    print(f"  load average now {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
          "(wall figures are only comparable at a load below the core count)")
    print(f"  peak RSS: largest process {child:.0f} MB; campaign at most "
          f"{me + (a.jobs + 1) * child:.0f} MB (parent CLI + {a.jobs} workers; target < 2048 MB)")
    return 0 if all(r == 0 for _, _, r, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
