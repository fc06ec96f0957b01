"""Start-up of ``alloc-bench run``: process start to the first closed-loop step, numba's cache warm.

    .venv/bin/python benchmarks/startup.py [--repeat 5] [--solver active_set]
        [--maneuver lane_change_dry] [--controller proposed] [--keep-env]
        [--compare OTHER_TREE [--compare-cache DIR]]

Target (issue 14): under 0.5 s from process start to the first closed-loop step when numba's
cache is warm. Each repeat starts a fresh interpreter that runs exactly what the console script
runs (``experiments.launcher.main``) for ``alloc-bench run --maneuver M --controller C
--solver S``; a post-import hook notes when numpy, numba, the CLI and the loop modules finish
importing, and the first step is the first call of the controllers' or the plant's ``step``
(or ``step_array``), or the end of ``experiments.sim.loop.setup`` where the loop has one (the
set-up both drivers share: the compiled driver runs every step in one compiled call); then
the child exits (the run itself is ``benchmarks/loop_speed.py``'s business). One warm-up
run first fills numba's cache (this tree's key directory, ``experiments/numba_cache.py``) and
Python's bytecode cache. ``PYTHONDONTWRITEBYTECODE`` is dropped from the children's
environment unless ``--keep-env`` (a user's machine writes ``.pyc`` files; without them every
start compiles our sources again, about 0.2 s). The machine is shared: the load average is
printed; the figure is the median of the repeats, the breakdown that of the fastest.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

TARGET_S = 0.5

# The child: timestamps (time.time(), comparable with the parent's) as modules finish importing
CHILD = r"""
import os, sys, time, json, importlib.abc, importlib.machinery
marks = {"python + site": time.time()}
WATCH = {"numpy": "numpy", "numba": "numba", "experiments.cli": "CLI module",
         "allocators.builtins": "registry (in-house allocators)", "plant.vehicle": "plant",
         "vsc.controllers": "controllers", "experiments.sim.loop": "loop module",
         "experiments.harness": "harness"}
STEP_MODULES = ("vsc.controllers", "plant.vehicle", "experiments.sim.loop")
out_fd = int(os.environ["_STARTUP_FD"])

def first_step():
    marks["first closed-loop step"] = time.time()
    marks["_modules"] = sorted(sys.modules)
    os.write(out_fd, json.dumps(marks).encode())
    os._exit(0)

BUILT = {"vsc.controllers": "controller built", "plant.vehicle": "plant built (first kernel calls)"}

def wrap_steps(mod):
    if mod.__name__ == "experiments.sim.loop":
        # one loop, two drivers (issue 14): the end of the shared set-up is the first step of
        # either driver (the compiled one runs its steps inside one compiled call)
        if callable(vars(mod).get("setup")):
            def setup(*a, _orig=mod.setup, **k):
                _orig(*a, **k)
                first_step()
            mod.setup = setup
        return
    for obj in list(vars(mod).values()):
        if not (isinstance(obj, type) and obj.__module__ == mod.__name__):
            continue
        for meth in ("step", "step_array"):
            if meth in vars(obj):
                def step(self, *a, **k):
                    first_step()
                setattr(obj, meth, step)
        if "__init__" in vars(obj):
            def init(self, *a, _orig=vars(obj)["__init__"], _label=BUILT[mod.__name__], **k):
                _orig(self, *a, **k)
                marks.setdefault(_label, time.time())
            obj.__init__ = init

class Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name not in WATCH:
            return None
        for f in sys.meta_path:
            if f is self:
                continue
            spec = f.find_spec(name, path, target) if hasattr(f, "find_spec") else None
            if spec is not None:
                break
        else:
            return None
        loader = spec.loader
        orig = loader.exec_module
        def exec_module(module, _orig=orig, _name=name):
            _orig(module)
            marks[WATCH[_name]] = time.time()
            if _name in STEP_MODULES:
                wrap_steps(module)
        loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, Hook())
try:
    from experiments.launcher import main
except ImportError:  # --compare: an older checkout, before the launcher
    from experiments.cli import main
rc = main(sys.argv[1:])
os.write(out_fd, json.dumps({"_error": f"exit {rc} before any closed-loop step"}).encode())
os._exit(1)
"""


# numba's own floor: a fresh interpreter, numpy and numba imported, one trivial cached kernel called
FLOOR = r"""
import os, sys, time, json
sys.path.insert(0, os.environ["_FLOOR_DIR"])
import numpy
t_np = time.time()
import numba
t_nb = time.time()
import floor_kernel
floor_kernel.f(1.0)
os.write(int(os.environ["_STARTUP_FD"]), json.dumps({"numpy": t_np, "numba": t_nb,
         "first cached call": time.time()}).encode())
"""


def floor(env: dict[str, str], repeat: int) -> tuple[float, dict[str, float]]:
    """Median start-up of the trivial kernel (numba's own cost) and the best run's marks."""
    with tempfile.TemporaryDirectory() as d:
        with open(os.path.join(d, "floor_kernel.py"), "w") as fh:
            fh.write("from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + 1.0\n")
        env = dict(env, _FLOOR_DIR=d, NUMBA_CACHE_DIR=os.path.join(d, "cache"))
        runs = [one([], env, FLOOR) for _ in range(repeat + 1)][1:]
    totals = [m["first cached call"] - m["_t0"] for m in runs]
    return statistics.median(totals), runs[totals.index(min(totals))]


def one(argv: list[str], env: dict[str, str], code: str = CHILD) -> dict[str, float]:
    r, w = os.pipe()
    env = dict(env, _STARTUP_FD=str(w))
    t0 = time.time()
    p = subprocess.Popen([sys.executable, "-c", code, *argv], env=env, pass_fds=(w,), cwd=tempfile.gettempdir(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(w)
    with os.fdopen(r) as fh:
        data = fh.read()
    err = p.communicate()[1].decode(errors="replace")
    marks = json.loads(data) if data else {"_error": err[-1500:]}
    if "_error" in marks:
        raise SystemExit(f"startup: the child failed: {marks['_error']}\n{err[-1500:]}")
    marks["_t0"] = t0
    return marks


def report(label: str, runs: list[dict[str, float]], warm: float) -> float:
    totals = [m["first closed-loop step"] - m["_t0"] for m in runs]
    best = runs[totals.index(min(totals))]
    med = statistics.median(totals)
    print(f"{label}: warm-up run {warm:.1f} s")
    print(f"  start-up, process start -> first closed-loop step: median {med:.3f} s, best "
          f"{min(totals):.3f} s of {len(totals)}  (target < {TARGET_S} s: "
          f"{'met' if med < TARGET_S else 'NOT met'})")
    print("  breakdown of the fastest run (each phase ends at the named event):")
    prev = best["_t0"]
    for v, k in sorted((v, k) for k, v in best.items() if not k.startswith("_")):
        print(f"    {k:<36} {1e3 * (v - prev):7.1f} ms   (at {1e3 * (v - best['_t0']):6.1f} ms)")
        prev = v
    heavy = ("scipy", "pandas", "pyarrow", "matplotlib", "rich", "cvxpy", "qpsolvers", "osqp",
             "clarabel", "proxsuite", "daqp", "quadprog", "piqp", "skfuzzy", "dask", "cantools",
             "can", "cvxpygen")
    loaded = [h for h in heavy if h in best["_modules"]]
    print(f"  heavy packages loaded by the first step: {', '.join(loaded) or 'none'}"
          + ("  (scipy: numba imports it)" if "scipy" in loaded else ""))
    return med


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--solver", default="active_set")
    ap.add_argument("--maneuver", default="lane_change_dry")
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--keep-env", action="store_true", help="keep PYTHONDONTWRITEBYTECODE if set")
    ap.add_argument("--compare", metavar="TREE",
                    help="also measure another checkout, interleaved run by run (its folder first "
                    "on PYTHONPATH, its own numba cache in a temporary folder), e.g. an export of "
                    "main: git archive main | tar -x -C /tmp/main")
    ap.add_argument("--compare-cache", metavar="DIR", help="NUMBA_CACHE_DIR of --compare's tree "
                    "(default: a temporary folder, so its warm-up compiles everything once)")
    a = ap.parse_args()
    env = dict(os.environ)
    if not a.keep_env:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    argv = ["run", "--maneuver", a.maneuver, "--controller", a.controller]
    if a.controller == "proposed":
        argv += ["--solver", a.solver]
    n = max(1, a.repeat)
    with tempfile.TemporaryDirectory() as out:
        subjects = {"this tree": env}
        if a.compare:
            subjects[a.compare] = dict(env, NUMBA_CACHE_DIR=a.compare_cache or os.path.join(out, "cc"),
                                       PYTHONPATH=os.path.abspath(a.compare) + os.pathsep
                                       + env.get("PYTHONPATH", ""))
        warm: dict[str, float] = {}
        runs: dict[str, list[dict[str, float]]] = {k: [] for k in subjects}
        for k, e in subjects.items():
            t = time.perf_counter()
            one([*argv, "--out", os.path.join(out, f"warm-{len(warm)}")], e)  # numba cache, .pyc
            warm[k] = time.perf_counter() - t
        for i in range(n):  # interleaved: the shared machine's load hits every subject alike
            for j, (k, e) in enumerate(subjects.items()):
                runs[k].append(one([*argv, "--out", os.path.join(out, f"{j}-{i}")], e))
        floor_med, fb = floor(env, n)
    print("alloc-bench " + " ".join(argv))
    print(f"  load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (the figures scale "
          "with it: compare ratios); NUMBA_CACHE_DIR "
          f"{os.environ.get('NUMBA_CACHE_DIR', '(this tree key, experiments/numba_cache.py)')}")
    meds = {k: report(k, r, warm[k]) for k, r in runs.items()}
    if a.compare:
        print(f"  ratio {a.compare} / this tree: {meds[a.compare] / meds['this tree']:.2f}x")
    print(f"numba's own floor (fresh interpreter, numpy + numba imported, one trivial cached kernel "
          f"called): median {floor_med:.3f} s; fastest: numpy at {1e3 * (fb['numpy'] - fb['_t0']):.0f} ms, "
          f"numba at {1e3 * (fb['numba'] - fb['_t0']):.0f} ms, the first call done at "
          f"{1e3 * (fb['first cached call'] - fb['_t0']):.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
