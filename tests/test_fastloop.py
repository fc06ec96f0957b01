"""The compiled closed loop (experiments.fastloop) reproduces experiments.loop.simulate.

Tolerance: none. Every logged column but the two timing columns is bit-identical (the compiled
loop calls the same kernels in the same order, and numba's ``B @ s0`` is the same BLAS call as
numpy's); the KPIs are then identical too, except the solve-time ones (``alloc_ns_*``), which
are measurements of different things (see the fastloop docstring).
"""

import math

import numpy as np
import pytest

from experiments.fastloop import FAST_SOLVERS, fast_path_supported, simulate_fast
from experiments.kpis import compute_kpis
from experiments.loop import RunSpec, SimulationError, Variation, simulate

TIMING = ("alloc_call_ns", "ctrl_ns")

SHORT = """
name = "short_lane_change"
surface = "{surface}"  # chosen: a short run for the allocator sweep
speed_kph = 70.0       # chosen
duration_s = 2.5       # chosen: through the first steer and counter-steer
[steering]
kind = "lane_change"
amplitude_deg = 80.0   # chosen: saturates slips on wet
t_start = 0.3
rise_s = 0.3
hold_s = 0.2
cross_s = 0.6
[pedals]
t = [0.0, 1.0, 1.2, 1.8]
accelerator = [0.0, 0.0, 0.0, 0.0]
brake = [0.0, 0.0, 0.4, 0.0]
speed_driver = "both"
"""


def _assert_same_run(a, b):
    ta, tb = a.timeseries, b.timeseries
    assert set(ta) == set(tb)
    for name, x in ta.items():
        y = tb[name]
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if name in TIMING:
            assert np.array_equal(np.isfinite(x.astype(float)), np.isfinite(y.astype(float)))
            continue
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name
    assert b.meta.pop("fast_path") is True
    assert a.meta == b.meta
    ka, kb = compute_kpis(ta, a.meta), compute_kpis(tb, b.meta)
    assert set(ka) == set(kb)
    for k, va in ka.items():
        vb = kb[k]
        if k.startswith("alloc_call_ns"):
            assert (va is None) == (vb is None), k
        elif isinstance(va, float) and isinstance(vb, float) and math.isfinite(va):
            assert vb == pytest.approx(va, rel=1e-6, abs=0.0), k
        else:
            assert va == vb or (va != va and vb != vb), k


@pytest.mark.parametrize("maneuver", ["lane_change_dry", "j_turn_wet", "lane_change_snow"])
@pytest.mark.parametrize("controller", ["proposed", "none"])
def test_fast_loop_reproduces_simulate(maneuver, controller):
    spec = RunSpec(maneuver, controller, "active_set" if controller == "proposed" else None)
    assert fast_path_supported(spec)
    _assert_same_run(simulate(spec), simulate_fast(spec))


@pytest.fixture(scope="module")
def short_maneuver(tmp_path_factory):
    p = tmp_path_factory.mktemp("fastloop") / "short_lane_change.toml"
    p.write_text(SHORT.format(surface="wet"))
    return str(p)


@pytest.mark.parametrize("solver", sorted(FAST_SOLVERS))
def test_every_fast_allocator(short_maneuver, solver):
    spec = RunSpec(short_maneuver, "proposed", solver)
    a, b = simulate(spec), simulate_fast(spec)
    _assert_same_run(a, b)
    assert np.isfinite(b.timeseries["alloc_call_ns"]).all()
    assert (b.timeseries["alloc_status"] != "").all()


def test_variation_noise_and_no_gap(short_maneuver):
    var = Variation(mass_scale=1.1, cg_shift=0.05, mu_scale=(0.9, 0.9, 1.0, 1.0),
                    speed_kph=60.0, steer_scale=0.8,
                    noise=(("r", 0.002, 0.001), ("vx", 0.05, 0.0), ("r", 0.001, 0.0)), seed=3)
    spec = RunSpec(short_maneuver, "proposed", None, variation=var, exact_gap=False)
    a, b = simulate(spec), simulate_fast(spec)
    _assert_same_run(a, b)
    assert np.isnan(b.timeseries["alloc_gap"]).all()


def test_supported_specs(short_maneuver):
    assert fast_path_supported(RunSpec(short_maneuver, "proposed"))
    assert fast_path_supported(RunSpec(short_maneuver, "none", powertrain="conventional"))
    assert not fast_path_supported(RunSpec(short_maneuver, "proposed", "osqp"))
    assert not fast_path_supported(RunSpec(short_maneuver, "stock"))
    assert not fast_path_supported(RunSpec(short_maneuver, "fuzzy1"))
    assert not fast_path_supported(RunSpec(short_maneuver, "proposed", mil=True))
    assert not fast_path_supported(RunSpec(short_maneuver, "proposed", realtime=True))
    assert not fast_path_supported(RunSpec("no_such_maneuver", "proposed"))
    with pytest.raises(ValueError, match="not supported by the fast path"):
        simulate_fast(RunSpec(short_maneuver, "proposed", "osqp"))


@pytest.mark.parametrize("controller", ["proposed", "none"])
def test_conventional_powertrain(short_maneuver, controller):
    spec = RunSpec(short_maneuver, controller, powertrain="conventional")
    _assert_same_run(simulate(spec), simulate_fast(spec))


def test_bad_friction_from_noise_is_the_same_error():
    spec = RunSpec("lane_change_snow", "proposed",
                   variation=Variation(noise=(("mu_fl", 0.0, -5.0),)))
    with pytest.raises(ValueError) as ref:
        simulate(spec)
    with pytest.raises(ValueError) as fast:
        simulate_fast(spec)
    assert str(fast.value) == str(ref.value)


def test_non_finite_state_is_the_same_error():
    spec = RunSpec("lane_change_snow", "none", variation=Variation(mass_scale=1e-3))
    with pytest.raises(SimulationError) as ref:
        simulate(spec)
    with pytest.raises(SimulationError) as fast:
        simulate_fast(spec)
    assert str(fast.value) == str(ref.value)
