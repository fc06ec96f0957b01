"""``alloc-bench static`` logic: rows, success rule, sgm, errors."""

from __future__ import annotations

import numpy as np
import pytest

from allocators import RegistryError, available
from experiments.cli import main
from experiments.offline.static import (
    PENALTY_US,
    expand_solvers,
    format_static_table,
    run_static,
    shifted_geometric_mean,
)


@pytest.fixture(scope="module")
def rows():
    return run_static(["active_set", "osqp", "daqp", "fixed_point", "pinv_clip"], count=60, seed=3)


def test_rows_have_the_columns(rows) -> None:
    keys = {"allocator", "exact", "calls", "success", "success_rate", "time_us_median",
            "time_us_p99", "time_us_max", "iter_median", "iter_max", "flops_median",
            "flops_exact", "viol_max", "err_max", "gap_median", "gap_max", "sgm", "warmup_us"}
    for r in rows:
        assert keys <= set(r)
        assert r["calls"] == 60
    names = ["active_set", "osqp", "daqp", "fixed_point", "pinv_clip"]
    assert [r["allocator"] for r in rows] == names


def test_success_and_gaps(rows) -> None:
    by = {r["allocator"]: r for r in rows}
    for n in ("active_set", "osqp", "daqp"):
        assert by[n]["success_rate"] == 1.0
        assert by[n]["gap_max"] <= 1e-9
        assert by[n]["viol_max"] == 0.0
    assert by["osqp"]["flops_exact"] is False and by["active_set"]["flops_exact"] is True
    # the fixed-point method at the seed's weights stops on its cap: never counted a success
    assert by["fixed_point"]["success_rate"] < 0.5


def test_sgm_relative_to_fastest(rows) -> None:
    sg = [r["sgm"] for r in rows]
    assert min(sg) == pytest.approx(1.0)
    assert all(s >= 1.0 for s in sg)


def test_shifted_geometric_mean() -> None:
    assert shifted_geometric_mean(np.array([5.0, 5.0])) == pytest.approx(5.0)
    t = np.array([1.0, PENALTY_US])
    assert shifted_geometric_mean(t) == pytest.approx(np.sqrt(11.0 * (PENALTY_US + 10.0)) - 10.0)


def test_random_problems_and_table() -> None:
    rows = run_static(["exact", "quadprog"], count=20, seed=1, problems="random")
    text = format_static_table(rows)
    assert "quadprog" in text and "sgm" in text and "random" in text


def test_all_and_unknown() -> None:
    assert expand_solvers(["all"]) == available()
    with pytest.raises(RegistryError, match="available"):
        run_static(["no_such_solver"], count=5)
    with pytest.raises(ValueError, match="problems"):
        run_static(["exact"], count=5, problems="other")


def test_cli_static(capsys) -> None:
    assert main(["static", "--solver", "active_set,daqp", "--count", "15"]) == 0
    assert "daqp" in capsys.readouterr().out
    assert main(["static", "--solver", "nope", "--count", "5"]) == 2


def test_static_command_prints_a_rich_table(capsys):
    """issue 15: terminal tables are rich tables (static used to print fixed-width text)."""
    from experiments.cli import main

    assert main(["static", "--solver", "active_set,exact", "--count", "5"]) == 0
    out = capsys.readouterr().out
    head = next(line for line in out.splitlines() if "allocator" in line)
    assert head.startswith(" allocator") and "gap_max" in head  # rich pads a cell, text did not
    assert "5 recorded problems" in out
