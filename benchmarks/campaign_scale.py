"""Campaign scale benchmark (issue 8): an N-run campaign of 10 s maneuvers with the local executor,
and the Dask LocalCluster speed-up of 2 workers over 1.

    /work/venv/bin/python benchmarks/campaign_scale.py [--runs 1000] [--jobs 2]
        [--solver active_set] [--dask-runs 40] [--skip-local] [--skip-dask] [--out DIR]

Reports wall time, runs/s, the parent process's peak RSS (``resource.getrusage``: the parent
only samples, submits and writes KPI rows; the workers hold the simulations) and the Dask
speed-up. Targets: 1000 runs within 10 min on a 2-core machine, speed-up >= 1.7x, parent memory
< 1 GB. The maneuver is ``j_turn_dry`` (10 s at 1 ms) with noise and parameter scatter.
The machine's cores may be shared: the load average at the start is printed with the numbers.
"""

from __future__ import annotations

from experiments.numba_cache import configure

configure()  # numba's cache for this source tree, before anything imports numba

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from experiments import campaign as cp

CAMPAIGN = """
name = "scale_{tag}"
seed = 8
runs = {runs}
maneuvers = ["j_turn_dry"]
controllers = ["proposed"]
solvers = ["{solver}"]
[vehicle]
mass_scale = {{ dist = "normal", mean = 1.0, std = 0.05, clip = [0.85, 1.2] }}
cg_shift_m = {{ dist = "normal", mean = 0.0, std = 0.05, clip = [-0.15, 0.15] }}
izz_scale = {{ dist = "uniform", lo = 0.9, hi = 1.1 }}
[friction]
mu_scale = {{ dist = "normal", mean = 1.0, std = 0.05, clip = [0.8, 1.2] }}
[driver]
speed_offset_kph = {{ dist = "uniform", lo = -10.0, hi = 10.0 }}
steer_scale = {{ dist = "uniform", lo = 0.9, hi = 1.1 }}
[noise]
r_std_degs = 0.2
r_bias_degs = {{ dist = "normal", mean = 0.0, std = 0.3 }}
ay_std_ms2 = 0.05
omega_std_rpm = 0.5
"""


def _campaign(d: Path, tag: str, runs: int, solver: str) -> cp.Campaign:
    p = d / f"{tag}.toml"
    p.write_text(CAMPAIGN.format(tag=tag, runs=runs, solver=solver))
    return cp.load_campaign(p)


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def bench_local(d: Path, runs: int, jobs: int, solver: str) -> dict:
    c = _campaign(d, "local", runs, solver)
    out = d / "local"
    t0 = time.perf_counter()
    res = cp.run_campaign(c, out, executor="local", jobs=jobs)
    t_run = time.perf_counter() - t0
    t1 = time.perf_counter()
    cp.write_report(out, c)
    t_rep = time.perf_counter() - t1
    cols = cp.read_results(out)
    sim = float(sum(x for x in cols.get("sim_cpu_s", []) if x == x))  # NaN: failed runs
    return {"runs": runs, "ok": res.ok, "failed": res.failed, "wall_s": t_run,
            "runs_per_s": (res.ok + res.failed) / t_run, "report_s": t_rep,
            "start_s": res.start_s, "sim_cpu_s": sim,
            "parent_peak_rss_mb": _rss_mb(), "out": str(out)}


def _warm(client) -> None:
    def warm() -> int:
        from experiments.sim.loop import simulate
        from experiments.sim.spec import RunSpec

        simulate(RunSpec("split_mu_brake", "proposed", "active_set", exact_gap=False))
        return os.getpid()

    client.run(warm)


def bench_dask(d: Path, runs: int, solver: str) -> dict:
    from distributed import Client, LocalCluster

    times = {}
    for n in (1, 2):
        c = _campaign(d, f"dask{n}", runs, solver)
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=40) as cluster, \
                Client(cluster) as client:
            _warm(client)  # imports and numba caches loaded before the clock starts
            t0 = time.perf_counter()
            res = cp.run_campaign(c, d / f"dask{n}", executor="dask", client=client, quiet=True)
            times[n] = time.perf_counter() - t0
            assert res.complete, res.message
    return {"runs": runs, "t_1worker_s": times[1], "t_2workers_s": times[2],
            "speedup": times[1] / times[2]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--solver", default="active_set")
    ap.add_argument("--dask-runs", type=int, default=40)
    ap.add_argument("--skip-local", action="store_true")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--out", default=None, help="keep results here (default: a temp dir)")
    a = ap.parse_args()
    d = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="campaign_scale_"))
    d.mkdir(parents=True, exist_ok=True)
    print(f"load average at start: {os.getloadavg()}  cores: {os.cpu_count()}", flush=True)
    try:
        if not a.skip_local:
            r = bench_local(d, a.runs, a.jobs, a.solver)
            print(f"local: {r['runs']} runs of j_turn_dry (10 s) with {a.solver}, "
                  f"{a.jobs} workers: {r['wall_s']:.1f} s wall, {r['runs_per_s']:.2f} runs/s, "
                  f"{r['ok']} ok, {r['failed']} failed; report {r['report_s']:.1f} s; "
                  f"parent peak RSS {r['parent_peak_rss_mb']:.0f} MB "
                  f"(targets: 1000 runs < 600 s, parent < 1024 MB)", flush=True)
            print(f"  1000-run projection: {1000 / r['runs_per_s']:.0f} s", flush=True)
            print(f"  engine: pool start-up {r['start_s']:.2f} s; simulation {r['sim_cpu_s']:.0f} s "
                  f"CPU = {r['sim_cpu_s'] / a.jobs:.0f} s on {a.jobs} workers of the "
                  f"{r['wall_s']:.0f} s wall", flush=True)
        if not a.skip_dask:
            r = bench_dask(d, a.dask_runs, a.solver)
            print(f"dask LocalCluster, {r['runs']} runs: 1 worker {r['t_1worker_s']:.1f} s, "
                  f"2 workers {r['t_2workers_s']:.1f} s, speed-up {r['speedup']:.2f}x "
                  f"(target >= 1.7x)", flush=True)
    finally:
        if not a.out:
            shutil.rmtree(d, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
