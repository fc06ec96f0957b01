"""Result files: atomic writes and the result-directory layout (SPEC "Outputs").

Every writer goes through :func:`atomic_path`: the data goes to a temporary file in the target's
directory (``.<name>.<random>.tmp``), is flushed and fsynced, and is then renamed over the
target with ``os.replace`` (atomic on POSIX and Windows). An exception or a kill at any point
leaves either the old file or the new one, never half a file; on an exception the temporary
file is removed.

Layout: ``<out>/<maneuver>/<controller>[-<solver>][@<powertrain>]/`` holds ``timeseries.parquet``
and ``kpis.json``. A run is *complete* when ``kpis.json`` is valid JSON and
``timeseries.parquet`` is a whole Parquet file; :func:`write_run` writes ``kpis.json`` last
(and removes a stale one first), so a run killed midway is never complete and a re-run with the
same ``--out`` redoes exactly the incomplete runs.

JSON: keys sorted, two-space indent, NaN and +-inf written as ``null`` (JSON has neither), numpy
scalars and arrays converted to plain numbers and lists.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "KPIS_NAME",
    "TIMESERIES_NAME",
    "OutputError",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "default_out_dir",
    "is_complete",
    "read_json",
    "read_parquet",
    "read_parquet_metadata",
    "run_dir",
    "run_dir_name",
    "to_jsonable",
    "write_csv",
    "write_json",
    "write_parquet",
    "write_run",
]

TIMESERIES_NAME = "timeseries.parquet"
KPIS_NAME = "kpis.json"
TIMESTAMP_FORMAT = "%Y%m%d-%H%M%S"
_PARQUET_MAGIC = b"PAR1"


class OutputError(ValueError):
    """Bad arguments to a writer (names, shapes, types): a one-line message."""


# ---------------------------------------------------------------------------------------
# atomic writes


def _fsync_dir(d: Path) -> None:
    """Make the rename durable (best effort: not every platform can open a directory)."""
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Context manager yielding a temporary path next to ``path``; on a clean exit the file
    written there is fsynced and renamed to ``path``; on an exception it is removed.

    For writers that want a file name (``pq.write_table``, ``savefig``)::

        with atomic_path(out / "fig.png") as tmp:
            fig.savefig(tmp, format="png")
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
    try:
        yield tmp
        with open(tmp, "rb+") as fh:  # the writer may have closed it without fsync
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(target.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
    return Path(path)


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (newlines as given); returns the path."""
    return atomic_write_bytes(path, text.encode(encoding))


# ---------------------------------------------------------------------------------------
# JSON


def to_jsonable(obj: Any) -> Any:
    """Plain-Python copy of ``obj`` for JSON: NaN/inf -> None, numpy -> int/float/list,
    tuples -> lists, Paths -> str. Mapping keys must be strings."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise OutputError(f"JSON keys must be strings, got {k!r}")
            out[k] = to_jsonable(v)
        return out
    if isinstance(obj, np.ndarray):
        return [to_jsonable(x) for x in obj.tolist()]
    if isinstance(obj, list | tuple):
        return [to_jsonable(x) for x in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise OutputError(f"cannot write {type(obj).__name__} to JSON: {obj!r}")


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as JSON atomically: sorted keys, NaN/inf -> null."""
    text = json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def read_json(path: str | Path) -> Any:
    """Read a JSON file (``null`` stays None)."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


# ---------------------------------------------------------------------------------------
# Parquet


def _arrow_table(columns: Mapping[str, Any], metadata: Mapping[str, str] | None,
                 field_meta: Callable[[str], Mapping[bytes, bytes]] | None = None):
    import pyarrow as pa

    if not columns:
        raise OutputError("write_parquet: no columns")
    arrays = {}
    n = None
    for name, col in columns.items():
        if not isinstance(name, str) or not name:
            raise OutputError(f"write_parquet: column names must be non-empty strings: {name!r}")
        a = np.asarray(col)
        if a.ndim != 1:
            raise OutputError(f"write_parquet: column {name!r} must be 1-D, got shape {a.shape}")
        if n is None:
            n = a.shape[0]
        elif a.shape[0] != n:
            raise OutputError(
                f"write_parquet: column {name!r} has {a.shape[0]} rows, expected {n}"
            )
        if a.dtype.kind in "US" or a.dtype == object:
            arrays[name] = pa.array(a.tolist(), type=pa.string())
        else:
            arrays[name] = pa.array(a)
    table = pa.table(arrays)
    if field_meta is not None:
        table = table.cast(pa.schema([f.with_metadata(field_meta(f.name)) for f in table.schema]))
    if metadata:
        table = table.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    return table


def write_parquet(path: str | Path, columns: Mapping[str, Any],
                  metadata: Mapping[str, str] | None = None,
                  field_meta: Callable[[str], Mapping[bytes, bytes]] | None = None) -> Path:
    """Write equal-length 1-D columns (numbers, bools, strings) to Parquet atomically.

    Column order is kept; ``metadata`` goes into the schema's key-value metadata;
    ``field_meta(name)`` (e.g. :func:`experiments.sim.columns.field_metadata`) into each field's.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = _arrow_table(columns, metadata, field_meta)
    # dictionary encoding only for the text and flag columns: on the float columns of a time
    # series it costs 40% of the write time and makes the file larger (campaign engine, issue 14)
    dict_cols = [f.name for f in table.schema if not pa.types.is_floating(f.type)]
    # the float columns byte-stream-split (Parquet's BYTE_STREAM_SPLIT: the bytes of each
    # value's place together, which zstd compresses better): on a 10 s time series of 128
    # columns the file is 22% smaller and the write 15% faster (session 7); lossless, read
    # by pyarrow, pandas and polars alike
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", use_dictionary=dict_cols,
                       use_byte_stream_split=floats or False)
    return Path(path)


def read_parquet(path: str | Path) -> dict[str, np.ndarray]:
    """Read a Parquet file into ``{column: array}`` in file order (strings as object arrays)."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {
        name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names
    }


def read_parquet_metadata(path: str | Path) -> dict[str, str]:
    """The key-value metadata written by :func:`write_parquet` (pandas/arrow keys dropped)."""
    import pyarrow.parquet as pq

    md = pq.read_schema(path).metadata or {}
    return {k.decode(): v.decode() for k, v in md.items() if not k.startswith(b"ARROW:")}


# ---------------------------------------------------------------------------------------
# CSV


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, float | np.floating):
        x = float(v)
        return repr(x) if math.isfinite(x) else ""
    if isinstance(v, int | np.integer):
        return str(int(v))
    return str(v)


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]],
              columns: Sequence[str] | None = None) -> Path:
    """Write rows as CSV atomically: a header of ``columns`` (default: every key, first-seen
    order), one line per row; a missing key, None, NaN or inf is an empty cell; floats in full
    precision. A key not in ``columns`` is an error."""
    if columns is None:
        seen: dict[str, None] = {}
        for r in rows:
            for k in r:
                seen.setdefault(k, None)
        columns = list(seen)
    cols = list(columns)
    if len(set(cols)) != len(cols):
        raise OutputError("write_csv: repeated column name")
    colset = set(cols)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for i, r in enumerate(rows):
        extra = [k for k in r if k not in colset]
        if extra:
            raise OutputError(f"write_csv: row {i} has key {extra[0]!r} not in columns")
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    return atomic_write_text(path, buf.getvalue())


# ---------------------------------------------------------------------------------------
# layout


def _component(value: str, what: str) -> str:
    if not isinstance(value, str) or not value or value in (".", "..") or any(
        c in value for c in "/\\\0"
    ):
        raise OutputError(f"run_dir: bad {what} name {value!r} (must be a plain directory name)")
    return value


def run_dir_name(controller: str, solver: str | None = None,
                 powertrain: str | None = None, variant: str | None = None) -> str:
    """``<controller>[-<solver>][@<powertrain>][+<variant>]``."""
    name = _component(controller, "controller")
    if solver:
        name += "-" + _component(solver, "solver")
    if powertrain:
        name += "@" + _component(powertrain, "powertrain")
    if variant:
        name += "+" + _component(variant, "variant")
    return name


def run_dir(out: str | Path, maneuver: str, controller: str, solver: str | None = None,
            powertrain: str | None = None, variant: str | None = None) -> Path:
    """``<out>/<maneuver>/<controller>[-<solver>][@<powertrain>][+<variant>]/`` (not created).

    ``powertrain`` is an extension of the SPEC layout: the default campaign runs ``stock`` with
    both powertrains, which would otherwise share one directory; leave it None where the
    controller implies the powertrain. ``variant`` is another: the label of a run's
    non-default parameter files (experiments/sim/variants.py), so that it sits beside the
    default run.
    """
    return Path(out) / _component(maneuver, "maneuver") / run_dir_name(controller, solver,
                                                                        powertrain, variant)


def _is_parquet_file(p: Path) -> bool:
    try:
        size = p.stat().st_size
        if size < 12:
            return False
        with open(p, "rb") as fh:
            head = fh.read(4)
            fh.seek(-4, os.SEEK_END)
            tail = fh.read(4)
    except OSError:
        return False
    return head == _PARQUET_MAGIC and tail == _PARQUET_MAGIC


def is_complete(run_dir: str | Path) -> bool:
    """True when ``run_dir`` holds a valid ``kpis.json`` (a JSON object) and a whole
    ``timeseries.parquet`` (Parquet magic at both ends)."""
    d = Path(run_dir)
    try:
        kpis = read_json(d / KPIS_NAME)
    except (OSError, ValueError):
        return False
    return isinstance(kpis, dict) and _is_parquet_file(d / TIMESERIES_NAME)


def write_run(run_dir: str | Path, timeseries: Mapping[str, Any], kpis: Mapping[str, Any],
              metadata: Mapping[str, str] | None = None,
              field_meta: Callable[[str], Mapping[bytes, bytes]] | None = None) -> Path:
    """Write one run: remove a stale ``kpis.json``, write ``timeseries.parquet``, then
    ``kpis.json`` LAST, each atomically. Returns the run directory."""
    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):
        (d / KPIS_NAME).unlink()
    write_parquet(d / TIMESERIES_NAME, timeseries, metadata, field_meta)
    write_json(d / KPIS_NAME, kpis)
    return d


def default_out_dir(base: str | Path = "results", now: datetime | None = None) -> Path:
    """``<base>/<YYYYmmdd-HHMMSS>/`` for the local time ``now`` (default: now); not created."""
    stamp = (now or datetime.now()).strftime(TIMESTAMP_FORMAT)
    return Path(base) / stamp


# ---------------------------------------------------------------------------------------
# where results go: refused before anything runs


def check_out_dir(out: str | Path, what: str = "--out") -> Path:
    """Refuse, in one line (:class:`OutputError`), a results directory that cannot be used:
    a file, a path under a file, a directory where no file can be created (read-only,
    ``/proc``, no permission). Nothing is created: the probe file goes in the nearest
    existing directory and is removed at once."""
    p = Path(out)
    if str(out) == "" or "\0" in str(out):
        raise OutputError(f"{what} {str(out)!r}: not a directory name")
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p}: is a file, not a directory")
    probe_dir = p
    while not probe_dir.exists():
        if probe_dir.is_symlink():
            raise OutputError(f"{what} {p}: {probe_dir} is a dangling symbolic link")
        parent = probe_dir.parent
        if parent == probe_dir:
            break
        probe_dir = parent
    if not probe_dir.is_dir():
        raise OutputError(f"{what} {p}: {probe_dir} is a file, not a directory")
    try:
        fd, name = tempfile.mkstemp(prefix=".alloc-bench-probe.", dir=probe_dir)
    except OSError as exc:
        raise OutputError(f"{what} {p}: cannot write in {probe_dir} "
                          f"({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(name)
    return p


# ---------------------------------------------------------------------------------------
# provenance


def _git_commit() -> str:
    import subprocess

    here = Path(__file__).resolve().parents[2]  # the source tree
    try:
        r = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                           text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    commit = r.stdout.strip() if r.returncode == 0 else ""
    if commit:
        d = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, timeout=5, check=False)
        if d.returncode == 0 and d.stdout.strip():
            commit += "+dirty"
    return commit


def _cpu_model() -> str:
    import platform

    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


_PROVENANCE_LIBS = ("numpy", "numba", "pyarrow", "osqp", "clarabel", "proxsuite", "daqp",
                    "quadprog", "piqp", "qpsolvers", "cvxpy")
_static_provenance: dict[str, Any] | None = None


def package_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("alloc-bench")
    except metadata.PackageNotFoundError:
        return "unknown"


def provenance(run_hash: str | None = None) -> dict[str, Any]:
    """Where a result comes from: package version and git commit, Python and library
    versions (solvers, numba, numpy, pyarrow), CPU model and cores, date (UTC), run hash."""
    global _static_provenance
    import platform
    from importlib import metadata

    if _static_provenance is None:
        libs = {}
        for lib in _PROVENANCE_LIBS:
            try:
                libs[lib] = metadata.version(lib)
            except metadata.PackageNotFoundError:
                libs[lib] = ""
        _static_provenance = {
            "package": "alloc-bench", "version": package_version(), "commit": _git_commit(),
            "python": platform.python_version(), "libraries": libs,
            "cpu": _cpu_model(), "cores": os.cpu_count() or 0,
            "platform": platform.platform(),
        }
    out = dict(_static_provenance)
    out["libraries"] = dict(out["libraries"])
    out["date"] = datetime.now().astimezone().isoformat(timespec="seconds")
    if run_hash is not None:
        out["run_hash"] = run_hash
    return out


def provenance_line(prov: Mapping[str, Any]) -> str:
    """One line of Markdown for the head of a report."""
    libs = prov.get("libraries", {})
    solv = ", ".join(f"{k} {v}" for k, v in libs.items() if v)
    commit = prov.get("commit") or "unknown"
    h = f", run hash {prov['run_hash']}" if prov.get("run_hash") else ""
    return (f"Provenance: alloc-bench {prov.get('version')} (commit {commit}), Python "
            f"{prov.get('python')}, {solv}; CPU {prov.get('cpu')} ({prov.get('cores')} cores); "
            f"{prov.get('date')}{h}.")


def file_digest(path: str | Path) -> str:
    """sha256 of a file's bytes (hex)."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
