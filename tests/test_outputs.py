"""Result files: atomic writes leave no half files, completion detection, NaN, round trips."""

from __future__ import annotations

import json
import math
import os
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from experiments.reporting import outputs
from experiments.reporting.outputs import (
    KPIS_NAME,
    TIMESERIES_NAME,
    OutputError,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    default_out_dir,
    is_complete,
    read_json,
    read_parquet,
    read_parquet_metadata,
    run_dir,
    write_csv,
    write_json,
    write_parquet,
    write_run,
)


def listing(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def columns(n: int = 50) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    return {
        "t": t,
        "vx": 25.0 + np.sin(t),
        "alloc_iter": np.arange(n, dtype=np.int64),
        "vsc_active": (np.arange(n) % 3) == 0,
        "alloc_status": np.array(["optimal", "max_iter"] * (n // 2), dtype=object),
        "alloc_gap": np.where(np.arange(n) % 7 == 0, np.nan, 1e-9),
    }


# -- atomic writes -------------------------------------------------------------------------


def test_atomic_write_bytes_and_text(tmp_path):
    p = atomic_write_bytes(tmp_path / "sub" / "a.bin", b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    atomic_write_text(p, "new\n")
    assert p.read_text() == "new\n"
    assert listing(p.parent) == ["a.bin"]


def test_exception_inside_writer_leaves_nothing(tmp_path):
    target = tmp_path / "x.parquet"
    with pytest.raises(RuntimeError, match="boom"), atomic_path(target) as tmp:
        tmp.write_bytes(b"PAR1 half a file")
        raise RuntimeError("boom")
    assert listing(tmp_path) == []


def test_exception_keeps_the_old_file(tmp_path):
    target = atomic_write_text(tmp_path / "k.json", '{"old": 1}\n')
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_text('{"new":')
        raise KeyboardInterrupt
    assert read_json(target) == {"old": 1}
    assert listing(tmp_path) == ["k.json"]


def test_failing_replace_leaves_no_file_and_no_temp(tmp_path, monkeypatch):
    def broken_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(outputs.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"):
        write_json(tmp_path / KPIS_NAME, {"a": 1.0})
    with pytest.raises(OSError):
        write_parquet(tmp_path / TIMESERIES_NAME, columns())
    with pytest.raises(OSError):
        write_csv(tmp_path / "summary.csv", [{"a": 1}])
    assert listing(tmp_path) == []


def test_failing_parquet_writer_midway(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    def half_writer(table, where, **kw):
        Path(where).write_bytes(b"PAR1\x00\x00")
        raise MemoryError("killed midway")

    monkeypatch.setattr(pq, "write_table", half_writer)
    d = tmp_path / "run"
    with pytest.raises(MemoryError):
        write_run(d, columns(), {"beta_max_deg": 1.0})
    assert listing(d) == []
    assert not is_complete(d)


def test_bad_columns_raise_before_writing(tmp_path):
    with pytest.raises(OutputError, match="'b' has 3 rows, expected 2"):
        write_parquet(tmp_path / "t.parquet", {"a": np.zeros(2), "b": np.zeros(3)})
    with pytest.raises(OutputError, match="1-D"):
        write_parquet(tmp_path / "t.parquet", {"a": np.zeros((2, 2))})
    with pytest.raises(OutputError, match="no columns"):
        write_parquet(tmp_path / "t.parquet", {})
    assert listing(tmp_path) == []


# -- JSON --------------------------------------------------------------------------------------


def test_json_nan_to_null_sorted_numpy(tmp_path):
    obj = {
        "z": float("nan"), "a": np.float64(1.5), "inf": float("inf"), "n": np.int64(3),
        "arr": np.array([1.0, np.nan]), "ok": np.bool_(True), "t": (1, 2), "s": None,
        "nested": {"y": -np.inf, "x": [np.float32(0.25)]},
    }
    p = write_json(tmp_path / "k.json", obj)
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = read_json(p)
    assert back == {
        "a": 1.5, "arr": [1.0, None], "inf": None, "n": 3, "nested": {"x": [0.25], "y": None},
        "ok": True, "s": None, "t": [1, 2], "z": None,
    }
    assert list(json.loads(text)) == sorted(obj)  # keys sorted
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard {c}"))


def test_json_rejects_unknown_types(tmp_path):
    with pytest.raises(OutputError, match="cannot write"):
        write_json(tmp_path / "k.json", {"a": object()})
    with pytest.raises(OutputError, match="keys must be strings"):
        write_json(tmp_path / "k.json", {1: 2})
    assert listing(tmp_path) == []


# -- Parquet -------------------------------------------------------------------------------


def test_parquet_round_trip(tmp_path):
    cols = columns()
    p = write_parquet(tmp_path / "ts.parquet", cols, metadata={"maneuver": "j_turn_dry"})
    back = read_parquet(p)
    assert list(back) == list(cols)  # order kept
    for k, v in cols.items():
        if v.dtype == object:
            assert back[k].tolist() == v.tolist()
        else:
            assert back[k].dtype == v.dtype
            np.testing.assert_array_equal(back[k], v)  # NaN == NaN here, bit-identical floats
    assert read_parquet_metadata(p) == {"maneuver": "j_turn_dry"}


def test_parquet_numpy_str_column(tmp_path):
    p = write_parquet(tmp_path / "s.parquet", {"s": np.array(["a", "bc"]), "x": [1.0, 2.0]})
    back = read_parquet(p)
    assert back["s"].tolist() == ["a", "bc"] and back["x"].tolist() == [1.0, 2.0]


# -- CSV ---------------------------------------------------------------------------------------


def test_csv(tmp_path):
    rows = [
        {"maneuver": "j_turn_dry", "controller": "proposed", "solver": "osqp", "e": 1.0 / 3.0},
        {"maneuver": "lane_change_dry", "controller": "none", "e": float("nan"), "x": True},
    ]
    p = write_csv(tmp_path / "summary.csv", rows, ["maneuver", "controller", "solver", "e", "x"])
    lines = p.read_text().splitlines()
    assert lines[0] == "maneuver,controller,solver,e,x"
    assert lines[1] == f"j_turn_dry,proposed,osqp,{1.0 / 3.0!r},"
    assert lines[2] == "lane_change_dry,none,,,true"
    assert float(lines[1].split(",")[3]) == 1.0 / 3.0  # full precision
    p2 = write_csv(tmp_path / "s2.csv", rows)  # default columns: first-seen order
    assert p2.read_text().splitlines()[0] == "maneuver,controller,solver,e,x"
    with pytest.raises(OutputError, match="'x' not in columns"):
        write_csv(tmp_path / "s3.csv", rows, ["maneuver", "controller", "solver", "e"])
    assert not (tmp_path / "s3.csv").exists()


# -- layout and completion ---------------------------------------------------------------------


def test_run_dir_layout(tmp_path):
    assert run_dir(tmp_path, "j_turn_dry", "proposed", "osqp") == (
        tmp_path / "j_turn_dry" / "proposed-osqp"
    )
    assert run_dir("out", "lane_change_wet", "stock") == Path("out/lane_change_wet/stock")
    assert run_dir("out", "m", "stock", powertrain="conventional") == Path(
        "out/m/stock@conventional"
    )
    assert not (tmp_path / "j_turn_dry").exists()  # not created
    for bad in ("", "..", "a/b"):
        with pytest.raises(OutputError, match="maneuver"):
            run_dir(tmp_path, bad, "none")


def test_rerun_detects_completion(tmp_path):
    d = run_dir(tmp_path, "j_turn_dry", "proposed", "fixed_point")
    assert not is_complete(d)  # nothing there
    write_run(d, columns(), {"beta_max_deg": 7.36, "beta_dev_max_deg": float("nan")})
    assert is_complete(d)
    assert read_json(d / KPIS_NAME)["beta_dev_max_deg"] is None
    assert listing(d) == [KPIS_NAME, TIMESERIES_NAME]


def test_incomplete_runs(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    write_parquet(d / TIMESERIES_NAME, columns())
    assert not is_complete(d)  # killed before kpis.json
    (d / KPIS_NAME).write_text('{"beta_max_deg": 1.')
    assert not is_complete(d)  # invalid JSON (hand-made half file)
    (d / KPIS_NAME).write_text("[1, 2]")
    assert not is_complete(d)  # not an object
    write_json(d / KPIS_NAME, {"a": 1})
    assert is_complete(d)
    data = (d / TIMESERIES_NAME).read_bytes()
    (d / TIMESERIES_NAME).write_bytes(data[: len(data) // 2])
    assert not is_complete(d)  # truncated parquet
    (d / TIMESERIES_NAME).unlink()
    assert not is_complete(d)


def test_write_run_removes_stale_kpis_first(tmp_path, monkeypatch):
    d = tmp_path / "r"
    write_run(d, columns(), {"old": 1})
    assert is_complete(d)

    def broken(*a, **kw):
        raise RuntimeError("killed while writing the new timeseries")

    monkeypatch.setattr(outputs, "write_parquet", broken)
    with pytest.raises(RuntimeError):
        write_run(d, columns(), {"new": 2})
    assert not is_complete(d)  # the old kpis.json no longer vouches for a run being redone


def test_default_out_dir():
    p = default_out_dir(now=datetime(2024, 3, 7, 9, 5, 1))
    assert p == Path("results") / "20240307-090501"
    q = default_out_dir("elsewhere")
    assert q.parent == Path("elsewhere")
    datetime.strptime(q.name, "%Y%m%d-%H%M%S")


def test_no_temp_files_after_many_writes(tmp_path):
    for i in range(5):
        write_json(tmp_path / "k.json", {"i": i, "x": math.nan})
        write_parquet(tmp_path / "t.parquet", {"i": np.full(3, i)})
    assert listing(tmp_path) == ["k.json", "t.parquet"]
    assert read_json(tmp_path / "k.json") == {"i": 4, "x": None}
    assert not [n for n in os.listdir(tmp_path) if n.endswith(".tmp")]


# --- refusing a results directory before anything runs; column metadata; provenance -------

def test_check_out_dir_refuses_without_creating(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for bad, words in ((f, "is a file"), (f / "sub" / "deeper", "is a file, not a directory"),
                       ("/proc/alloc_bench", "cannot write in /proc"), ("", "not a directory")):
        with pytest.raises(outputs.OutputError, match=words):
            outputs.check_out_dir(bad)
    new = tmp_path / "a" / "b"
    assert outputs.check_out_dir(new) == new
    assert not (tmp_path / "a").exists()  # checking creates nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # and leaves no probe


def test_parquet_field_metadata(tmp_path):
    from experiments.sim.columns import field_metadata

    p = outputs.write_parquet(tmp_path / "t.parquet", {"t": np.arange(3.0), "s_fl": np.zeros(3)},
                              {"run_hash": "abc"}, field_meta=field_metadata)
    import pyarrow.parquet as pq

    sch = pq.read_schema(p)
    assert sch.field("t").metadata == {b"unit": b"s",
                                       b"description": b"time at the end of the control step"}
    assert b"(fl)" in sch.field("s_fl").metadata[b"description"]
    assert outputs.read_parquet_metadata(p) == {"run_hash": "abc"}


def test_every_loop_column_is_described():
    from experiments.sim.columns import describe
    from experiments.sim.step_kernels import EXTRA_COLUMNS
    from plant.state import MEASUREMENT_NAMES

    for name in (*MEASUREMENT_NAMES, *EXTRA_COLUMNS, "alloc_status", "ctrl_ns", "bus_ns", "late"):
        unit, desc = describe(name)
        assert unit and len(desc) > 5, name
    with pytest.raises(KeyError, match="no unit"):
        describe("made_up_column")


def test_provenance_fields():
    p = outputs.provenance("0123")
    assert p["run_hash"] == "0123" and p["cores"] >= 1 and p["python"].count(".") == 2
    assert p["libraries"]["numpy"] == np.__version__
    line = outputs.provenance_line(p)
    assert line.startswith("Provenance: alloc-bench") and "run hash 0123" in line


def test_parquet_float_columns_byte_stream_split_and_bit_exact(tmp_path):
    """Float columns are written BYTE_STREAM_SPLIT (smaller, faster to write) and come back
    to the bit (-0.0, NaN, subnormals, extremes); the others keep their dictionary."""
    import pyarrow.parquet as pq

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.standard_normal(1000), [-0.0, np.nan, 5e-324, 1.7e308, -np.inf]])
    cols = {"x": x, "k": np.arange(x.size), "s": np.array(["a", "b"] * (x.size // 2) + ["a"])}
    p = write_parquet(tmp_path / "t.parquet", cols)
    assert read_parquet(p)["x"].tobytes() == x.tobytes()
    meta = pq.ParquetFile(p).metadata.row_group(0)
    enc = {meta.column(i).path_in_schema: meta.column(i).encodings for i in range(3)}
    assert "BYTE_STREAM_SPLIT" in enc["x"]
    assert "BYTE_STREAM_SPLIT" not in enc["k"] and "RLE_DICTIONARY" in enc["s"]
