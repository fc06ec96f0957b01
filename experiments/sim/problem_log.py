"""The allocation problems of a closed-loop run, call by call: ``problems.parquet``.

With ``RunSpec(record_problems=True)`` (``alloc-bench run --record-problems``) the Python loop
keeps the packed problem (``allocators/layout.py``) of every allocation call, and the run
directory gets ``problems.parquet`` beside ``timeseries.parquet``, written before
``kpis.json`` (so a run cut short is incomplete and re-runs). One row per call:

- ``step`` (int) the control-step index of the call, ``t`` [s] the time at the end of that
  step (the ``t`` of the time series' row ``step``);
- ``m``, ``n`` the problem size;
- ``B`` (m*n, row-major), ``v`` (m), ``Wv`` (m*m), ``Wu`` (n*n), ``ud``, ``lb``, ``ub`` (n)
  as lists of float64, in the units of the problem as the controller built it (B in N or N m
  per unit slip, v in N and N m, u a slip). The Eq 91 cost is
  ``1/2 (Bu-v)' Wv (Bu-v) + 1/2 (u-ud)' Wu (u-ud)``, ``lb <= u <= ub``.

The compiled driver (``experiments/sim/compiled_loop.py``) does not record problems: a run
with ``record_problems`` takes the Python driver.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from allocators import AllocationProblem
from allocators.layout import offsets

__all__ = ["COLUMNS", "FIELDS", "PROBLEMS_NAME", "read_problems", "write_problems"]

PROBLEMS_NAME = "problems.parquet"
FIELDS = ("B", "v", "Wv", "Wu", "ud", "lb", "ub")
# column -> (unit, description): Parquet field metadata, as experiments/sim/columns.py does for the
# time series
COLUMNS = {
    "step": ("1", "control-step index of the call (row of timeseries.parquet)"),
    "t": ("s", "time at the end of that control step"),
    "m": ("1", "virtual controls (rows of B)"),
    "n": ("1", "actuators (wheel slips)"),
    "B": ("N or N m per unit slip", "control effectiveness, row-major (m*n)"),
    "v": ("N or N m", "demanded virtual control"),
    "Wv": ("weight", "virtual-control weight, row-major (m*m)"),
    "Wu": ("weight", "effort weight, row-major (n*n)"),
    "ud": ("1", "preferred slips"),
    "lb": ("1", "lower slip bounds"),
    "ub": ("1", "upper slip bounds"),
}


def write_problems(path: str | Path, calls: Sequence[tuple[int, np.ndarray]],
                   t: np.ndarray, metadata: dict[str, str] | None = None) -> Path:
    """Write the recorded calls (``(step, packed data)``) atomically; ``t`` is the time
    series' time column (for each call's ``t``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from experiments.reporting.outputs import atomic_path

    steps = np.array([k for k, _ in calls], dtype=np.int64)
    cols: dict[str, list] = {f: [] for f in FIELDS}
    ms, ns = [], []
    for _, data in calls:
        m, n = int(data[0]), int(data[1])
        ms.append(m)
        ns.append(n)
        for f, (a, b) in offsets(m, n).items():
            cols[f].append(np.asarray(data[a:b], dtype=np.float64))
    arrays = [pa.array(steps), pa.array(np.asarray(t, dtype=float)[steps] if len(steps) else
                                        np.zeros(0)),
              pa.array(np.array(ms, dtype=np.int64)), pa.array(np.array(ns, dtype=np.int64))]
    names = ["step", "t", "m", "n"]
    for f in FIELDS:
        arrays.append(pa.array(cols[f], type=pa.list_(pa.float64())))
        names.append(f)
    fields = [pa.field(nm, arr.type, metadata={b"unit": COLUMNS[nm][0].encode(),
                                               b"description": COLUMNS[nm][1].encode()})
              for nm, arr in zip(names, arrays, strict=True)]
    schema = pa.schema(fields, metadata={k.encode(): v.encode()
                                         for k, v in (metadata or {}).items()})
    table = pa.Table.from_arrays(arrays, schema=schema)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return Path(path)


def read_problems(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[AllocationProblem]]:
    """``(step, t, problems)`` of a ``problems.parquet``."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    missing = [c for c in ("step", "t", "m", "n", *FIELDS) if c not in table.column_names]
    if missing:
        raise ValueError(f"{path}: not a problems file (missing columns {', '.join(missing)})")
    d = table.to_pydict()
    probs = []
    for i in range(table.num_rows):
        m, n = int(d["m"][i]), int(d["n"][i])
        probs.append(AllocationProblem(
            np.asarray(d["B"][i]).reshape(m, n), d["v"][i],
            np.asarray(d["Wv"][i]).reshape(m, m), np.asarray(d["Wu"][i]).reshape(n, n),
            d["lb"][i], d["ub"][i], d["ud"][i]))
    return np.asarray(d["step"], dtype=np.int64), np.asarray(d["t"], dtype=float), probs
