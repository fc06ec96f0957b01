"""The store: one interface, two layouts.

- :class:`RunDirStore`, the default comparison's (SPEC "Outputs", a public contract): one
  folder per run, ``<out>/<maneuver>/<controller>[-<solver>][@<powertrain>]/`` holding
  ``timeseries.parquet`` then ``kpis.json`` (written last: it marks the run complete); a run
  is done when it is complete *from the same inputs* (the run hash of :func:`run_inputs` in
  its ``kpis.json``); an unreadable ``kpis.json`` is a run to redo.
- :class:`ParquetStore` (alias :class:`KpiStore`), the Monte Carlo one: ``campaign.json``
  (the resolved campaign and its fingerprint), ``kpis/part-<seq>.parquet`` (one file per
  batch of finished runs, each written atomically), ``kpis/_index.json``, ``runs/...parquet``
  (time series, only with ``timeseries = true``). The parts are the truth: the run ids found
  in them are done, the latest row of a run id wins, parts are compacted into one at the end,
  and a part that cannot be read is named, kept untouched and its runs re-run.

Both: :meth:`done` (a case needs no re-run, or why it is re-run), :meth:`write_run` (in the
worker: the run's own files), :meth:`add` / :meth:`flush` (in the parent: the rows),
:meth:`finish`, :meth:`rows`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.campaign.spec import Campaign, CampaignError
from experiments.reporting import outputs

KPI_DIR = "kpis"


# ---------------------------------------------------------------------------------------
# the run hash of a comparison run


def _param_files() -> list[Path]:
    """The parameter files every run reads (plant/data/*.toml, vsc/data/*.toml)."""
    from importlib import resources

    files: list[Path] = []
    for pkg in ("plant", "vsc"):
        d = Path(str(resources.files(pkg) / "data"))
        files += sorted(d.glob("*.toml"))
    return files


def _plugin_digest(spec: str) -> str:
    p = Path(spec)
    if p.is_file():
        return outputs.file_digest(p)
    import importlib.util

    try:
        found = importlib.util.find_spec(spec)
    except (ImportError, ValueError):
        found = None
    if found is not None and found.origin and Path(found.origin).is_file():
        return outputs.file_digest(found.origin)
    return spec


def run_inputs(sp: Any, plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """Everything that defines a run, each item as a value or a file digest (SPEC "Outputs"):
    maneuver file content, controller, powertrain, allocator and options, friction source,
    parameter files, plugin files, package version (and the loop's own settings)."""
    from experiments.campaign.plan import maneuver_info
    from plant.params import toml_digest

    _, src = maneuver_info(sp.maneuver)
    params = {f"{f.parent.parent.name}/{f.name}": outputs.file_digest(f) for f in _param_files()}
    return {
        "maneuver_file": outputs.file_digest(src), "controller": sp.controller,
        "powertrain": sp.powertrain, "allocator": sp.solver or "", "mu_source": sp.mu_source,
        "exact_gap": sp.exact_gap, "dt": sp.dt, "alloc_deadline_s": sp.alloc_deadline_s,
        "variation": repr(sp.variation), "parameter_files": params,
        # a parameter file's content with its base chain merged (a variant's base counts)
        **({"vehicle_file": toml_digest(sp.vehicle_file)} if sp.vehicle_file else {}),
        **({"vsc_file": toml_digest(sp.vsc_file)} if sp.vsc_file else {}),
        "plugins": {pl: _plugin_digest(pl) for pl in plugins},
        "version": outputs.package_version(),
    } | ({"record_problems": True} if sp.record_problems else {})


def run_hash(inputs: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:16]


def run_dir_of(out: Path, sp: Any, maneuver_name: str) -> Path:
    """The run's directory; a name that would leave ``out`` is refused (OutputError)."""
    pt = sp.powertrain if sp.powertrain != "hybrid" else None
    d = outputs.run_dir(out, maneuver_name, sp.controller, sp.solver, pt, sp.variant)
    if not d.resolve().is_relative_to(out.resolve()):
        raise outputs.OutputError(f"run directory {d} would be outside --out {out}")
    return d


def stored_state(d: Path, inputs: dict[str, Any]) -> tuple[bool, str]:
    """(complete from the same inputs, why not): compares the stored run hash and names
    which inputs changed."""
    if not d.exists():
        return False, ""
    if not outputs.is_complete(d):
        return False, "incomplete on disk"
    try:
        k = outputs.read_json(d / "kpis.json")
    except (OSError, ValueError):
        return False, "kpis.json unreadable"
    if k.get("run_hash") == run_hash(inputs):
        return True, ""
    old = k.get("run_inputs")
    if not isinstance(old, dict):
        return False, "stored without a run hash (older version)"
    changed = sorted(key for key in set(old) | set(inputs) if old.get(key) != inputs.get(key))
    return False, "inputs changed: " + (", ".join(changed) or "run hash")


# ---------------------------------------------------------------------------------------
# the interface


class Store:
    """What the engine asks of a layout (see the module docstring)."""

    def done(self, case: Mapping[str, Any]) -> tuple[bool, str]:
        """(the case is on disk and needs no re-run, why it is re-run: "" when there is
        nothing to say, e.g. never run)."""
        raise NotImplementedError

    def write_run(self, case: Mapping[str, Any], res: Any, row: dict[str, Any]) -> None:
        """In the worker: the run's own files (nothing by default)."""

    def add(self, row: dict[str, Any]) -> None:
        """In the parent: one finished row."""

    def flush(self, force: bool = False) -> None:
        """Write what :meth:`add` collected (when due, or now with ``force``)."""

    def finish(self) -> None:
        """After the last run (compaction, index)."""


# ---------------------------------------------------------------------------------------
# the default comparison: one folder per run


_NOT_ON_DISK = ("status", "error", "worker_pid", "case_s")


class RunDirStore(Store):
    """The SPEC's per-run folders under ``out`` (see the module docstring). Cases come from
    :func:`experiments.campaign.plan.comparison_plan` (``run_dir``, ``run_inputs``,
    ``run_hash``)."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)

    def done(self, case):
        return stored_state(Path(case["run_dir"]), case["run_inputs"])

    def write_run(self, case, res, row) -> None:
        from experiments.sim.columns import field_metadata
        from experiments.sim.problem_log import PROBLEMS_NAME, write_problems

        h = case["run_hash"]
        d = Path(case["run_dir"])
        disk_row = {k: v for k, v in row.items() if k not in _NOT_ON_DISK}
        prov = outputs.provenance(h)
        if res.problems is not None:  # before kpis.json: a run cut short stays incomplete
            d.mkdir(parents=True, exist_ok=True)
            write_problems(d / PROBLEMS_NAME, res.problems, res.timeseries["t"], {"run_hash": h})
        else:  # a stale recording of an earlier run must not pass for this one's
            (d / PROBLEMS_NAME).unlink(missing_ok=True)
        kpis = {k: v for k, v in disk_row.items()
                if k not in ("maneuver", "controller", "powertrain", "solver", "variant",
                             "mu_source", "run_hash")}
        outputs.write_run(d, res.timeseries,
                          kpis | {"run": {"spec": _asdict(case["spec"]), "meta": res.meta},
                                  "row": disk_row, "run_hash": h,
                                  "run_inputs": case["run_inputs"], "provenance": prov,
                                  "alloc_guard": res.meta.get("alloc_guard") or {},
                                  "alloc_warning": res.meta.get("alloc_warning")},
                          {"run_hash": h, "provenance": json.dumps(prov, sort_keys=True)},
                          field_meta=field_metadata)

    def row(self, case: Mapping[str, Any]) -> dict[str, Any] | None:
        """The summary row of a case complete on disk from the same inputs (else None)."""
        d = Path(case["run_dir"])
        if not stored_state(d, case["run_inputs"])[0]:
            return None
        k = outputs.read_json(d / "kpis.json")
        if isinstance(k.get("row"), dict):
            return k["row"]
        for key in ("run", "run_hash", "run_inputs", "provenance", "alloc_guard", "alloc_warning"):
            k.pop(key, None)
        return {"maneuver": case["maneuver_name"], "controller": case["controller"],
                "controller_used": k.get("controller_used", case["controller"]),
                "powertrain": case["powertrain"], "solver": case["solver"],
                "variant": case.get("variant") or "", "mu_source": case["mu_source"], **k}

    def rows(self, cases: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
        """The rows of every case complete on disk (read back: a summary has the same
        columns whether its runs were skipped or just run)."""
        return [r for r in (self.row(c) for c in cases) if r is not None]

    def warning(self, case: Mapping[str, Any]) -> str | None:
        """The run's one warning line (its allocator failed, was clipped or was late)."""
        try:
            return outputs.read_json(Path(case["run_dir"]) / "kpis.json").get("alloc_warning")
        except (OSError, ValueError):
            return None


def _asdict(sp: Any) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(sp)


# ---------------------------------------------------------------------------------------
# Monte Carlo: streaming Parquet


def _kpi_schema_types() -> dict[str, Any]:
    import pyarrow as pa

    from experiments.sim.kpis import KPI_KEYS

    types: dict[str, Any] = {k: pa.float64() for k in KPI_KEYS}
    types["alloc_flops_exact"] = pa.bool_()
    types["alloc_status_counts"] = pa.string()
    for k in ("run_id", "maneuver", "controller", "solver", "powertrain", "status", "error",
              "controller_used", "p_split_side", "alloc_first_failure"):
        types[k] = pa.string()
    types["alloc_suspect"] = pa.bool_()
    types["sample"] = pa.int64()
    types["worker_pid"] = pa.int64()
    types["driver"] = pa.string()
    types["wall_s"] = pa.float64()
    return types


def _rows_table(rows: Sequence[Mapping[str, Any]]):
    import pyarrow as pa

    types = _kpi_schema_types()
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    arrays = {}
    for k in cols:
        vals = [r.get(k) for r in rows]
        vals = [None if isinstance(v, float) and not math.isfinite(v) else
                json.dumps(v, sort_keys=True) if isinstance(v, dict) else v for v in vals]
        t = types.get(k)
        if t is None:
            if all(v is None or isinstance(v, str) for v in vals):
                t = pa.string()
            elif all(v is None or isinstance(v, bool) for v in vals):
                t = pa.bool_()
            else:
                t = pa.float64()
                vals = [None if v is None or isinstance(v, str) else float(v) for v in vals]
        if t == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        arrays[k] = pa.array(vals, type=t)
    return pa.table(arrays)


class ParquetStore(Store):
    """Append-only Parquet dataset of KPI rows under ``out/kpis/`` (see the module docstring).

    Every part carries ``alloc_bench_kpis = "1"`` (and the campaign fingerprint) in its
    schema metadata. A file named like a part that is not one of ours (no ``run_id`` string
    column, or another campaign's fingerprint) is refused with :class:`CampaignError`; a part
    that cannot be read is reported by name in :attr:`damaged`, kept on disk untouched, and
    its runs count as not done (they are re-run). Compaction removes only the parts it read.
    """

    def __init__(self, out: str | Path, fingerprint: str | None = None,
                 create: bool = True, batch: int = 0, retry_failed: bool = False) -> None:
        self.out = Path(out)
        self.dir = self.out / KPI_DIR
        self.fingerprint = fingerprint
        if create:
            self.dir.mkdir(parents=True, exist_ok=True)
        self._seq = max((self._seq_of(p) for p in self.parts()), default=-1) + 1
        self.damaged: dict[str, str] = {}
        self.batch, self.retry_failed = batch, retry_failed
        self._buf: list[dict[str, Any]] = []
        self._last_flush = time.perf_counter()

    def __getstate__(self) -> dict[str, Any]:  # what a worker gets: no rows, no damage notes
        return {**self.__dict__, "_buf": [], "damaged": {}}

    # the engine's interface
    def load(self) -> None:
        """Read the run ids on disk (foreign parts: CampaignError; damaged ones noted)."""
        self.done_ids = done_run_ids(self.out, self.retry_failed, store=self)

    def done(self, case: Mapping[str, Any]) -> tuple[bool, str]:
        if not hasattr(self, "done_ids"):
            self.load()
        return case["run_id"] in self.done_ids, ""

    def write_run(self, case, res, row) -> None:
        if case.get("timeseries_path"):
            from experiments.sim.columns import field_metadata

            outputs.write_parquet(case["timeseries_path"], res.timeseries,
                                  {"run_id": case["run_id"], "provenance": json.dumps(
                                      outputs.provenance(case["run_id"]), sort_keys=True)},
                                  field_meta=field_metadata)

    def add(self, row: dict[str, Any]) -> None:
        self._buf.append(row)

    def flush(self, force: bool = False) -> None:
        """Append the collected rows as one part: every batch of finished runs (or every
        ``batch`` rows), at least every 5 s; compacted when the parts pass 256."""
        if self._buf and (force or not self.batch or len(self._buf) >= self.batch
                          or time.perf_counter() - self._last_flush > 5.0):
            self.append(self._buf)
            self._buf = []
            self._last_flush = time.perf_counter()
            if len(self.parts()) > 256:
                self.compact()

    def finish(self) -> None:
        self.flush(force=True)
        self.compact()
        self.write_index()

    @staticmethod
    def _seq_of(p: Path) -> int:
        try:
            return int(p.stem.split("-")[1])
        except (IndexError, ValueError):
            return -1

    def parts(self) -> list[Path]:
        if not self.dir.is_dir():
            return []
        return sorted((p for p in self.dir.glob("part-*.parquet")), key=self._seq_of)

    def _metadata(self) -> dict[bytes, bytes]:
        md = {b"alloc_bench_kpis": b"1",
              b"provenance": json.dumps(outputs.provenance(self.fingerprint),
                                        sort_keys=True).encode()}
        if self.fingerprint:
            md[b"fingerprint"] = self.fingerprint.encode()
        return md

    def append(self, rows: Sequence[Mapping[str, Any]]) -> Path | None:
        if not rows:
            return None
        import pyarrow.parquet as pq

        path = self.dir / f"part-{self._seq:08d}.parquet"
        self._seq += 1
        t = _rows_table(rows)
        t = t.replace_schema_metadata(self._metadata())
        with outputs.atomic_path(path) as tmp:
            pq.write_table(t, tmp, compression="zstd")
        return path

    def write_index(self) -> None:
        import pyarrow.parquet as pq

        parts = {}
        for p in self.parts():
            with contextlib.suppress(Exception):
                parts[p.name] = pq.read_metadata(p).num_rows
        outputs.write_json(self.dir / "_index.json",
                           {"parts": parts, "rows": sum(parts.values()),
                            "damaged": dict(self.damaged)})

    def _read_part(self, p: Path):
        """The part's table, or None when it is damaged (recorded); foreign: CampaignError."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            t = pq.read_table(p)
        except Exception as exc:  # torn, truncated, not Parquet at all
            msg = str(exc).splitlines()[0] if str(exc) else ""
            self.damaged[p.name] = f"{type(exc).__name__}: {msg}"[:200]
            return None
        md = t.schema.metadata or {}
        rel = f"{KPI_DIR}/{p.name}"
        if "run_id" not in t.column_names or not pa.types.is_string(t.schema.field("run_id").type):
            raise CampaignError(f"{rel}: not a KPI part of alloc-bench (no run_id text column); "
                                "move it out of the results directory")
        fp = md.get(b"fingerprint")
        if self.fingerprint and fp is not None and fp.decode() != self.fingerprint:
            raise CampaignError(f"{rel}: belongs to another campaign (fingerprint "
                                f"{fp.decode()}); move it out of the results directory")
        if t.column("run_id").null_count:
            raise CampaignError(f"{rel}: has rows without a run_id; not written by alloc-bench")
        return t

    def read(self, columns: Sequence[str] | None = None, with_parts: bool = False):
        """All rows as one pyarrow Table, the latest row per run id (None when empty)."""
        import pyarrow as pa

        tables, read_parts = [], []
        for p in self.parts():
            t = self._read_part(p)
            if t is None:
                continue
            read_parts.append(p)
            if columns is not None:
                t = t.select([c for c in columns if c in t.column_names])
            tables.append(t.replace_schema_metadata(None))
        if not tables:
            return (None, read_parts) if with_parts else None
        t = pa.concat_tables(tables, promote_options="permissive")
        ids = t.column("run_id").to_pylist()
        last: dict[str, int] = {}
        for k, rid in enumerate(ids):
            last[rid] = k
        if len(last) != len(ids):
            t = t.take(pa.array(sorted(last.values())))
        return (t, read_parts) if with_parts else t

    def compact(self) -> None:
        """Merge every readable part into one (written before those parts are removed: a
        kill in between leaves duplicates, which :meth:`read` resolves). Damaged parts are
        left where they are."""
        import pyarrow.parquet as pq

        if len(self.parts()) <= 1:
            return
        t, read_parts = self.read(with_parts=True)
        if t is None or len(read_parts) <= 1:
            return
        path = self.dir / f"part-{self._seq:08d}.parquet"
        self._seq += 1
        t = t.replace_schema_metadata(self._metadata())
        with outputs.atomic_path(path) as tmp:
            pq.write_table(t, tmp, compression="zstd")
        for p in read_parts:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()

    def damage_note(self) -> str:
        if not self.damaged:
            return ""
        names = ", ".join(f"{KPI_DIR}/{k} ({v})" for k, v in sorted(self.damaged.items()))
        return (f"damaged KPI part(s) kept untouched and not read: {names}; the runs they held "
                "are not counted as done and are re-run")


KpiStore = ParquetStore  # the name of campaign.py


def done_run_ids(out: str | Path, retry_failed: bool = False,
                 store: ParquetStore | None = None) -> set[str]:
    """Run ids recorded under ``out`` (ok and failed; only ok ones with ``retry_failed``)."""
    store = store or KpiStore(out, create=False)
    t = store.read(["run_id", "status"])
    if t is None:
        return set()
    ids, st = t.column("run_id").to_pylist(), t.column("status").to_pylist()
    return {i for i, s in zip(ids, st, strict=True) if s == "ok" or not retry_failed}


def read_results(out: str | Path) -> dict[str, np.ndarray]:
    """The KPI rows under ``out`` as ``{column: numpy array}`` (latest row per run id)."""
    t = KpiStore(out, create=False).read()
    if t is None:
        return {}
    return {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}



def check_out(c: Campaign, out: Path) -> None:
    """Refuse an ``out`` that holds a different campaign or an unreadable ``campaign.json``
    (nothing is written here)."""
    meta = out / "campaign.json"
    fp = c.fingerprint()
    if meta.exists() or meta.is_symlink():
        try:
            old = outputs.read_json(meta)
        except (OSError, ValueError) as exc:
            raise CampaignError(f"--out {out}: campaign.json is unreadable ({type(exc).__name__}"
                                "); it records which campaign the results belong to: restore "
                                "it or use another --out") from None
        if not isinstance(old, dict) or not isinstance(old.get("fingerprint"), str):
            raise CampaignError(f"--out {out}: campaign.json has no fingerprint; restore it or "
                                "use another --out")
        if old["fingerprint"] != fp:
            raise CampaignError(f"--out {out}: holds results of a different campaign (seed, "
                                f"maneuvers, configs or distributions changed); use another --out")


def write_meta(c: Campaign, out: Path) -> None:
    """Write ``campaign.json`` (the resolved campaign and its fingerprint)."""
    outputs.write_json(out / "campaign.json", {
        "name": c.name, "source": c.source, "seed": c.seed, "samples": c.samples,
        "fingerprint": c.fingerprint(), "maneuvers": list(c.maneuver_names),
        "configs": [list(x) for x in c.configs], "powertrain": c.powertrain,
        "dists": {k: d.describe() for k, d in c.dists.items()},
        "noise": [[p, w, d.describe()] for p, w, d in c.noise], "criteria": c.criteria,
        "exact_gap": c.exact_gap, "timeseries": c.timeseries,
    })
