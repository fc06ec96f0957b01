"""The two drivers of the closed loop give the same logs and KPIs, bit for bit.

The Python driver (any allocator, called from Python) and the compiled driver (in-house
allocators, the whole run compiled) run the same kernels in the same order
(experiments/sim/loop.py, experiments/sim/compiled_loop.py). Tolerance: none, on every logged column
but the timing ones, for every controller, both friction sources, the axle-split rows, every
maneuver kind, variations, and a run where the allocator fails and the fallback acts.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from allocators.kernels import KERNEL_CODES
from experiments.sim.kpis import compute_kpis
from experiments.sim.loop import SimulationError, compiled_supported, simulate
from experiments.sim.spec import RunSpec, Variation

TIMING = ("alloc_call_ns", "alloc_compute_ns", "ctrl_ns")

SHORT = """
name = "short_lane_change"
surface = "{surface}"  # chosen: a short run for the driver comparison
speed_kph = 70.0       # chosen
duration_s = 2.0       # chosen: through the first steer and counter-steer
[steering]
kind = "lane_change"
amplitude_deg = 80.0   # chosen: saturates slips on wet
t_start = 0.3
rise_s = 0.3
hold_s = 0.2
cross_s = 0.6
[pedals]
t = [0.0, 1.0, 1.2, 1.6]
accelerator = [0.0, 0.0, 0.0, 0.0]
brake = [0.0, 0.0, 0.4, 0.0]
speed_driver = "both"
"""


def _pair(spec: RunSpec):
    return (simulate(dataclasses.replace(spec, driver="python")),
            simulate(dataclasses.replace(spec, driver="compiled")))


def _same_error(spec: RunSpec, exc_type: type[Exception]) -> None:
    """Both drivers stop ``spec`` with the same error and message."""
    msgs = []
    for driver in ("python", "compiled"):
        with pytest.raises(exc_type) as exc:
            simulate(dataclasses.replace(spec, driver=driver))
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]


def assert_same_run(a, b) -> None:
    ta, tb = a.timeseries, b.timeseries
    assert set(ta) == set(tb)
    for name, x in ta.items():
        y = tb[name]
        assert x.dtype == y.dtype and x.shape == y.shape, name
        if name in TIMING:
            continue
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.array_equal(x, y), name
    assert a.meta.pop("driver") == "python" and b.meta.pop("driver") == "compiled"
    a.meta.pop("setup_s"), b.meta.pop("setup_s")
    ga, gb = a.meta.pop("alloc_guard", None), b.meta.pop("alloc_guard", None)
    a.meta.pop("alloc_warning", None), b.meta.pop("alloc_warning", None)
    if ga is not None:  # the same calls and failures; the reasons' texts differ
        assert gb is not None
        for k in ("calls", "failed", "clipped"):
            assert ga[k] == gb[k], k
    assert a.meta == b.meta
    ka, kb = compute_kpis(ta, a.meta), compute_kpis(tb, b.meta)
    assert set(ka) == set(kb)
    for k, va in ka.items():
        vb = kb[k]
        if k.startswith(("alloc_call_ns", "alloc_compute_ns")):
            continue
        if isinstance(va, float) and isinstance(vb, float) and math.isfinite(va):
            assert vb == va, k
        else:
            assert va == vb or (va != va and vb != vb), k
    # the clocks are not pooled: the compiled driver has no Python call time
    assert np.isnan(tb["alloc_call_ns"]).all()


@pytest.fixture(scope="module")
def short_wet(tmp_path_factory):
    p = tmp_path_factory.mktemp("drivers") / "short_lane_change.toml"
    p.write_text(SHORT.format(surface="wet"))
    return str(p)


@pytest.mark.parametrize("controller", ["proposed", "fuzzy1", "fuzzy2", "stock", "none"])
def test_every_controller(short_wet, controller):
    spec = RunSpec(short_wet, controller)
    assert compiled_supported(spec)
    a, b = _pair(spec)
    assert_same_run(a, b)


@pytest.mark.parametrize("solver", sorted(set(KERNEL_CODES) - {"wheel_select"}))
def test_every_in_house_allocator(short_wet, solver):
    a, b = _pair(RunSpec(short_wet, "proposed", solver))
    assert_same_run(a, b)
    assert (b.timeseries["alloc_status"] != "").all()
    assert (b.timeseries["alloc_compute_ns"] >= 0).all()


PATH = """
name = "path_test"
surface = "dry"
speed_kph = 50.0
duration_s = 1.5
[steering]
kind = "path"
x = [0.0, 20.0, 40.0, 60.0, 80.0]
y = [0.0, 0.0, 1.0, 2.0, 2.0]
look_ahead_m = 8.0
delay_s = {delay}
"""


@pytest.mark.parametrize("delay", [0.0, 0.05])
@pytest.mark.parametrize("controller", ["proposed", "fuzzy2"])
def test_path_driver(tmp_path, controller, delay):
    f = tmp_path / "path.toml"
    f.write_text(PATH.format(delay=delay))
    a, b = _pair(RunSpec(str(f), controller))
    assert_same_run(a, b)
    assert a.timeseries["delta_sw"].max() > 0  # steers left


def test_builtin_j_turn():
    a, b = _pair(RunSpec("j_turn_wet", "proposed"))
    assert_same_run(a, b)


def test_estimated_friction(short_wet):
    a, b = _pair(RunSpec(short_wet, "proposed", mu_source="estimated"))
    assert_same_run(a, b)
    assert not np.array_equal(a.timeseries["beta_max"], a.timeseries["beta_max_ctrl"])


def test_axle_split_rows(short_wet, tmp_path):
    from pathlib import Path

    import vsc

    src = (Path(vsc.__file__).parent / "data" / "vsc.toml").read_text()
    assert "w_split = 0.0" in src
    f = tmp_path / "vsc.toml"
    f.write_text(src.replace("w_split = 0.0", "w_split = 1.0"))
    a, b = _pair(RunSpec(short_wet, "proposed", vsc_file=str(f)))
    assert_same_run(a, b)


@pytest.mark.parametrize("controller", ["proposed", "none"])
def test_conventional_powertrain(short_wet, controller):
    a, b = _pair(RunSpec(short_wet, controller, powertrain="conventional"))
    assert_same_run(a, b)


@pytest.mark.parametrize("controller", ["proposed", "fuzzy1", "stock", "none"])
def test_hub_powertrain(short_wet, controller):
    """The four hub motors (issue 17): the same logs from both drivers, and the motors work."""
    a, b = _pair(RunSpec(short_wet, controller, powertrain="hub"))
    assert_same_run(a, b)
    tm = np.stack([a.timeseries[f"T_em_{w}"] for w in ("fl", "fr", "rl", "rr")])
    assert np.abs(tm).max() > 10.0


def test_variation_noise_and_no_gap(short_wet):
    var = Variation(mass_scale=1.1, cg_shift=0.05, mu_scale=(0.9, 0.9, 1.0, 1.0),
                    speed_kph=60.0, steer_scale=0.8,
                    noise=(("r", 0.002, 0.001), ("vx", 0.05, 0.0), ("r", 0.001, 0.0)), seed=3)
    a, b = _pair(RunSpec(short_wet, "proposed", variation=var, exact_gap=False))
    assert_same_run(a, b)
    assert np.isnan(b.timeseries["alloc_gap"]).all()


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_allocator_failure_and_fallback(short_wet, solver):
    """A wildly noisy wheel-load signal makes some steps' problems overflow double precision:
    the Python driver's AllocationProblem refuses them, the compiled driver's kernel fails on
    them; both count a failed call, the fallback acts, and the logs agree."""
    var = Variation(noise=(("Fz_fl", 1e156, 0.0),), seed=1)  # 275 of 2000 steps overflow
    a, b = _pair(RunSpec(short_wet, "proposed", solver, variation=var))
    assert_same_run(a, b)
    fb = a.timeseries["alloc_fallback"]
    assert fb.any() and not fb.all()
    assert (a.timeseries["alloc_status"][fb] == "failed").all()


def test_external_solvers_but_osqp_are_python_only(short_wet):
    spec = RunSpec(short_wet, "proposed", "clarabel")
    assert not compiled_supported(spec)
    assert not compiled_supported(RunSpec(short_wet, "proposed", mil=True))
    with pytest.raises(ValueError, match="not an in-house compiled kernel"):
        simulate(RunSpec(short_wet, "proposed", "clarabel", driver="compiled"))


def test_osqp_on_both_drivers(short_wet):
    """OSQP through its C API on the compiled driver: the same logs and guard counts as the
    Python driver's calls, every step's call logged, OSQP's own solve time kept."""
    spec = RunSpec(short_wet, "proposed", "osqp")
    assert compiled_supported(spec)
    a, b = _pair(spec)
    assert_same_run(a, b)
    assert (b.timeseries["alloc_status"] == "optimal").all()
    assert (b.timeseries["alloc_compute_ns"] > 0).all()


def test_osqp_uncommon_answers_finish_in_python(short_wet, monkeypatch):
    """With an iteration cap OSQP cannot meet, answers are refused by the certificate,
    retried cold, polished or failed: each such step stops the compiled loop and is finished
    by the Python driver's calls; the logs still agree to the bit."""
    from allocators import osqp_

    monkeypatch.setitem(osqp_.SETTINGS, "max_iter", 12)
    a, b = _pair(RunSpec(short_wet, "proposed", "osqp"))
    assert_same_run(a, b)
    st = a.timeseries["alloc_status"]
    assert (st == "optimal").any() and (st != "optimal").any()


def test_bad_friction_from_noise_is_the_same_error():
    _same_error(RunSpec("lane_change_snow", "proposed",
                        variation=Variation(noise=(("mu_fl", 0.0, -5.0),))), ValueError)


def test_non_finite_state_is_the_same_error():
    _same_error(RunSpec("lane_change_snow", "none", variation=Variation(mass_scale=1e-3)),
                SimulationError)


FAULTS = """
[[faults]]
at_s = 0.4
actuator = "motor_r"
kind = "lost"
[[faults]]
at_s = 0.5
actuator = "brake_fr"
kind = "stuck"
until_s = 1.5
[[faults]]
at_s = 0.6
actuator = "motor_f"
kind = "limited"
value = 40.0
[[faults]]
at_s = 1.0
actuator = "brake_rl"
kind = "limited"
value = 200.0
"""


@pytest.mark.parametrize("controller", ["proposed", "fuzzy2"])
def test_actuator_faults(tmp_path, controller):
    """Issue 17: the plant's faults and the controller's flags, the same in both drivers."""
    f = tmp_path / "faults.toml"
    f.write_text(SHORT.format(surface="wet") + FAULTS)
    a, b = _pair(RunSpec(str(f), controller))
    assert_same_run(a, b)
    ts = a.timeseries
    late = ts["t"] > 0.45
    assert np.all(ts["T_em_r"][late] == 0.0)
    assert np.all(np.abs(ts["T_em_f"][ts["t"] > 0.65]) <= 40.0)


def test_roll_row(short_wet, tmp_path):
    from pathlib import Path

    import vsc

    src = (Path(vsc.__file__).parent / "data" / "vsc.toml").read_text()
    assert "roll_row = false" in src
    f = tmp_path / "vsc.toml"
    f.write_text(src.replace("roll_row = false", "roll_row = true").replace(
        "ltr_max = 0.8 ", "ltr_max = 0.3 "))  # low: the row acts on this short run
    a, b = _pair(RunSpec(short_wet, "proposed", vsc_file=str(f)))
    assert_same_run(a, b)
    assert a.timeseries["alloc_status"][5] != ""


HUB_FAULTS = """
[[faults]]
at_s = 0.4
actuator = "motor_rl"
kind = "stuck"
value = 1250.0
[[faults]]
at_s = 0.5
actuator = "motor_fr"
kind = "lost"
until_s = 1.5
[[faults]]
at_s = 0.6
actuator = "brake_fl"
kind = "limited"
value = 300.0
"""


@pytest.mark.parametrize("controller", ["proposed", "stock"])
def test_hub_motor_faults(tmp_path, controller):
    """Issue 17: a hub motor stuck at full torque, another lost, a brake limited: the plant's
    faults and the proposed VSC's per-wheel reaction (vsc/faults.py item 3), both drivers."""
    f = tmp_path / "hub_faults.toml"
    f.write_text(SHORT.format(surface="dry") + HUB_FAULTS)
    a, b = _pair(RunSpec(str(f), controller, powertrain="hub"))
    assert_same_run(a, b)
    ts = a.timeseries
    assert np.all(ts["T_em_rl"][ts["t"] > 0.405] == 1250.0)
    lost = (ts["t"] > 0.505) & (ts["t"] < 1.5)
    assert np.all(ts["T_em_fr"][lost] == 0.0)
    assert np.all(ts["T_ehb_fl"][ts["t"] > 0.605] <= 300.0 + 1e-9)


def test_a_fault_on_a_missing_actuator_is_refused(tmp_path):
    from experiments.harness import impossible

    f = tmp_path / "hub_faults.toml"
    f.write_text(SHORT.format(surface="dry") + HUB_FAULTS)
    with pytest.raises(ValueError, match="motor_fr, motor_rl: no such actuator on the hybrid"):
        simulate(RunSpec(str(f), "none"))
    assert "names no actuator of the hybrid" in impossible(RunSpec(str(f), "none"))
    assert impossible(RunSpec(str(f), "none", powertrain="hub")) is None
