"""The loop logs what the solver delivered, not only what the certificate made of it: a call
whose answer is the certificate's polished KKT point is flagged (``alloc_polished``) and keeps
the solver's own gap (``alloc_raw_gap``); the KPIs count them (``alloc_polished_calls``,
``alloc_raw_gap_max``) and the report's allocator table shows both."""

from __future__ import annotations

import numpy as np

from allocators import AllocationResult, Allocator, Status, get, register
from allocators.registry import REGISTRY
from experiments.reporting import report
from experiments.sim.kpis import compute_kpis
from experiments.sim.loop import simulate
from experiments.sim.spec import RunSpec

SHORT = """
name = "short_polish"
surface = "wet"
speed_kph = 60.0
duration_s = 0.5
[steering]
kind = "step"
amplitude_deg = 40.0
t_start = 0.1
rise_s = 0.1
"""


class _PolishedExact(Allocator):
    """The exact answer, reported as polished from a raw answer of gap 1e-3 on odd calls."""

    description = "test: exact answers, every other one flagged as polished"
    n = 0

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self._exact = get("exact")()

    def _solve(self, p):
        r = self._exact.allocate(p)
        self.n += 1
        ex = {"polished": True, "raw_gap": 1e-3} if self.n % 2 else {}
        return AllocationResult(u=r.u.copy(), status=Status.OPTIMAL, extras=ex)


def test_polished_calls_and_raw_gaps_are_logged(tmp_path):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    register("test_polished_exact")(_PolishedExact)
    try:
        res = simulate(RunSpec(str(f), "proposed", "test_polished_exact", driver="python"))
    finally:
        REGISTRY.entries.pop("test_polished_exact", None)
    ts = res.timeseries
    calls = np.isfinite(ts["alloc_iter"])
    pol = ts["alloc_polished"]
    assert pol.dtype == bool and calls.sum() > 100
    assert pol[calls].sum() == (calls.sum() + 1) // 2  # the odd calls
    assert not pol[~calls].any()
    g, raw = ts["alloc_gap"], ts["alloc_raw_gap"]
    fin = calls & np.isfinite(g)
    assert np.all(raw[fin & pol] == 1e-3)  # the solver's own gap, kept
    assert np.array_equal(raw[fin & ~pol], g[fin & ~pol])  # not polished: the same gap
    assert np.nanmax(g[calls]) < 1e-9  # what the loop used is the optimum
    k = compute_kpis(ts, res.meta)
    assert k["alloc_polished_calls"] == int(pol.sum())
    assert k["alloc_raw_gap_max"] == 1e-3
    row = {"maneuver": "m", "controller": "proposed", "powertrain": "hybrid",
           "solver": "test_polished_exact", **k}
    head, body = report._alloc_table([row])
    assert body[0][head.index("polished")] == str(k["alloc_polished_calls"])
    assert body[0][head.index("raw gap max")] == "0.001"


def test_an_allocator_that_does_not_polish_logs_its_own_gap(tmp_path):
    f = tmp_path / "short.toml"
    f.write_text(SHORT)
    for driver in ("python", "compiled"):
        ts = simulate(RunSpec(str(f), "proposed", "fixed_point", driver=driver)).timeseries
        calls = np.isfinite(ts["alloc_iter"])
        assert not ts["alloc_polished"].any()
        assert np.array_equal(ts["alloc_raw_gap"][calls], ts["alloc_gap"][calls], equal_nan=True)
        assert compute_kpis(ts, {})["alloc_polished_calls"] == 0
