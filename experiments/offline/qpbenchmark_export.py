"""``alloc-bench export-qpbenchmark``: the closed-loop allocation problems as a qpbenchmark
test set.

Reads the ``problems.parquet`` files of a results directory (written by ``alloc-bench run
--record-problems``, :mod:`experiments.sim.problem_log`), and writes into ``DIR``:

- ``alloc_closed_loop.parquet``: a qpbenchmark ``ProblemList`` file (qpbenchmark 2.x,
  ``qpbenchmark/problem_list.py``): one row per problem, columns ``P, q, G, h, A, b, lb, ub,
  name``, matrices flattened row-major, absent constraints as nulls;
- ``alloc_closed_loop.py``: the ``ParquetTestSet`` subclass qpbenchmark loads (qpbenchmark
  imports the file and takes the class named after the file in TitleCase:
  ``AllocClosedLoop``), reading the Parquet file beside it;
- ``README.md``: where the problems come from and how to run qpbenchmark on them.

Each problem is the Eq 91 cost in qpsolvers' form, ``min 1/2 u'Pu + q'u``, ``lb <= u <= ub``
with ``P = B'WvB + Wu`` and ``q = -(B'Wv v + Wu ud)`` (the constant is dropped). ``scaled``
writes instead the scaled copy every external backend of ours solves
(:mod:`allocators.scaling`: ``x = u / d``, unit diagonal, box in [-1, 1]): qpbenchmark's
residual tolerances are absolute, and on the problems as recorded (H entries up to 1e13) an
absolute dual residual of 1e-9 is out of reach of double precision.

Names are ``<run>_<step>``, ``<run>`` the run's directory relative to the results directory
with ``/`` and ``@`` as ``_``, ``<step>`` the control step of the call.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from experiments.sim.problem_log import PROBLEMS_NAME, read_problems

__all__ = ["TEST_SET_NAME", "ExportError", "collect", "export_qpbenchmark"]

TEST_SET_NAME = "alloc_closed_loop"  # the file name; the class name is its TitleCase
CLASS_NAME = TEST_SET_NAME.title().replace("_", "")  # qpbenchmark.benchmark.load_test_set
KEYS = ("P", "q", "G", "h", "A", "b", "lb", "ub", "name")  # qpbenchmark ProblemList.KEYS


class ExportError(ValueError):
    """A results directory or an option that cannot be exported (one line)."""


def _run_label(rel: Path) -> str:
    return str(rel).replace("/", "_").replace("\\", "_").replace("@", "_") or "run"


def collect(src: Path) -> list[tuple[str, int, Any]]:
    """Every recorded call under ``src`` (a run directory or a results directory), in a
    fixed order: ``(run label, step, AllocationProblem)``."""
    if not src.exists():
        raise ExportError(f"--from {src}: no such directory")
    if not src.is_dir():
        raise ExportError(f"--from {src}: is a file, not a results directory")
    files = sorted(src.rglob(PROBLEMS_NAME))
    if not files:
        raise ExportError(f"--from {src}: no {PROBLEMS_NAME} in it; record the problems with "
                          "'alloc-bench run --record-problems ...'")
    out: list[tuple[str, int, Any]] = []
    for f in files:
        try:
            steps, _t, probs = read_problems(f)
        except (OSError, ValueError) as exc:
            raise ExportError(f"{f}: unreadable ({exc})") from None
        label = _run_label(f.parent.relative_to(src))
        out.extend((label, int(k), p) for k, p in zip(steps, probs, strict=True))
    if not out:
        raise ExportError(f"--from {src}: the recorded runs made no allocation call")
    return out


def _qp(p: Any, scaled: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if not scaled:
        return np.array(p.H), -np.array(p.f), np.array(p.lb), np.array(p.ub)
    from allocators.scaling import Scaler

    s = Scaler()
    if not s(p):
        raise ExportError("a recorded problem has a non-positive diagonal of H: cannot scale")
    return s.Hs.copy(), s.mfs.copy(), s.lbs.copy(), s.ubs.copy()


def export_qpbenchmark(src: str | Path, dest: str | Path, sample: int | None = None,
                       seed: int = 0, scaled: bool = False) -> dict[str, Any]:
    """Write the test set (module docstring) into ``dest``; ``sample`` keeps that many calls
    drawn without replacement (seeded, in recorded order). Returns a summary."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from experiments.reporting.outputs import atomic_path, atomic_write_text, check_out_dir

    src, dest = Path(src), Path(dest)
    if sample is not None and sample < 1:
        raise ExportError(f"--sample must be >= 1, got {sample}")
    try:
        check_out_dir(dest, "export-qpbenchmark DIR")
    except ValueError as exc:
        raise ExportError(str(exc)) from None
    calls = collect(src)
    total = len(calls)
    if sample is not None and sample < total:
        keep = np.sort(np.random.default_rng(seed).choice(total, size=sample, replace=False))
        calls = [calls[i] for i in keep]
    rows: dict[str, list[Any]] = {k: [] for k in KEYS}
    for label, step, p in calls:
        P, q, lb, ub = _qp(p, scaled)
        rows["P"].append(P.ravel())
        rows["q"].append(q)
        for k in ("G", "h", "A", "b"):
            rows[k].append(None)
        rows["lb"].append(lb)
        rows["ub"].append(ub)
        rows["name"].append(f"{label}_{step:06d}")
    lst = pa.list_(pa.float64())
    table = pa.table({k: pa.array(rows[k], type=pa.string() if k == "name" else lst)
                      for k in KEYS})
    dest.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest / f"{TEST_SET_NAME}.parquet") as tmp:
        pq.write_table(table, tmp)
    n = int(calls[0][2].n)
    atomic_write_text(dest / f"{TEST_SET_NAME}.py", _test_set_source(len(calls), total, scaled, n))
    atomic_write_text(dest / "README.md", _readme(src, len(calls), total, sample, seed, scaled))
    return {"problems": len(calls), "recorded": total, "scaled": scaled,
            "parquet": str(dest / f"{TEST_SET_NAME}.parquet"),
            "test_set": str(dest / f"{TEST_SET_NAME}.py")}


def _test_set_source(count: int, total: int, scaled: bool, n: int) -> str:
    form = "scaled (alloc-bench allocators/scaling.py)" if scaled else "as recorded (SI units)"
    return textwrap.dedent(f'''\
        """Closed-loop control-allocation problems of alloc-bench as a qpbenchmark test set.

        Written by ``alloc-bench export-qpbenchmark``: {count} of {total} recorded calls,
        box-constrained QPs with {n} variables, {form}. Run with
        ``qpbenchmark {TEST_SET_NAME}.py --results-path results.csv run --author NAME``.
        """

        from pathlib import Path

        from qpbenchmark.parquet_test_set import ParquetTestSet


        class {CLASS_NAME}(ParquetTestSet):
            """alloc-bench closed-loop allocation problems (box-constrained weighted least squares)."""

            @property
            def description(self) -> str:
                return ("Control-allocation QPs recorded call by call in alloc-bench's closed "
                        "loop (vehicle stability control, 2 virtual controls, {n} wheel slips, "
                        "{form}).")

            @property
            def title(self) -> str:
                return "alloc-bench closed-loop allocation test set"

            @property
            def sparse_only(self) -> bool:
                return False

            def __init__(self):
                super().__init__(Path(__file__).with_suffix(".parquet"))
        ''')


def _readme(src: Path, count: int, total: int, sample: int | None, seed: int,
            scaled: bool) -> str:
    how = (f"a sample of {count} of the {total} recorded calls (seed {seed})"
           if sample is not None and count < total else f"all {total} recorded calls")
    form = ("scaled as alloc-bench's external backends solve them (x = u / d, unit diagonal, "
            "box within [-1, 1])" if scaled else "as recorded, in SI units (H entries up to "
            "about 1e13: qpbenchmark's absolute residual tolerances are hard to meet)")
    return textwrap.dedent(f"""\
        # alloc-bench closed-loop allocation problems (qpbenchmark test set)

        Written by `alloc-bench export-qpbenchmark --from {src}`: {how}, {form}.

        Each problem is `min 1/2 u'Pu + q'u` subject to `lb <= u <= ub`, with
        `P = B'WvB + Wu`, `q = -(B'Wv v + Wu ud)` (the seed's Eq 91), `u` the four wheel slips.

            pip install qpbenchmark
            qpbenchmark {TEST_SET_NAME}.py --results-path results.csv run --author NAME

        qpbenchmark solves every problem with every solver qpsolvers finds, at four settings,
        through qpsolvers, and judges success by residuals (primal, dual, duality gap), not by
        the distance to the optimum. On problems this small its times are mostly the
        wrapper's (conversion and set-up per call), not the solvers'.
        """)


def cmd_export_qpbenchmark(args: Any) -> int:
    """The subcommand (``experiments/cli.py``)."""
    import json
    import sys

    try:
        info = export_qpbenchmark(args.from_dir, args.dir, sample=args.sample, seed=args.seed,
                                  scaled=args.scaled)
    except ExportError as exc:
        print(f"alloc-bench export-qpbenchmark: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "json", False):
        print(json.dumps(info, indent=2))
    else:
        print(f"{info['problems']} problems (of {info['recorded']} recorded) -> {info['test_set']}")
    return 0


def add_arguments(p: Any) -> None:
    """The subcommand's options (added to its parser by ``experiments/cli.py``)."""
    p.add_argument("dir", metavar="DIR", help="where the test set goes")
    p.add_argument("--from", dest="from_dir", required=True,
                   help="results directory (or one run's) holding problems.parquet files")
    p.add_argument("--sample", type=int, default=None, help="keep N calls drawn at random")
    p.add_argument("--seed", type=int, default=0, help="seed of --sample (default 0)")
    p.add_argument("--scaled", action="store_true",
                   help="export the scaled problems the external backends solve")
