"""ISO procedures of issue 16 (ISO 4138, ISO 3888-2, ISO 7975): every evaluation on synthetic
signals with closed-form answers, bad test files, and one short closed-loop run of each.

ISO 4138 method: constant radius with a slow continuous speed increase (not constant steer):
the path driver can hold a circle (checked below: the CG stays within decimetres of it), one
run covers the whole handling curve, and the Ackermann angle L/R stays constant, so the
understeer gradient is the slope of the steering alone."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.standards import signals_iso as sg
from experiments.standards.brake_in_turn import BrakeInTurn
from experiments.standards.iso3888 import ISO3888_2
from experiments.standards.iso4138 import ISO4138
from experiments.standards.procedure import REGISTRY, StandardError

BUILTIN = Path(__file__).resolve().parents[1] / "experiments" / "standards" / "tests"
G = sg.G
DEG_PER_G = 180.0 / math.pi * G


def builtin(name: str) -> dict:
    return tomllib.loads((BUILTIN / f"{name}.toml").read_text())


# ------------------------------------------------------------------ a closed loop driver
def _toml(v: object) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml(a) for a in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def _dumps(doc: dict) -> str:
    out = [f"{k} = {_toml(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            out += [f"[{k}]"] + [f"{a} = {_toml(b)}" for a, b in v.items()]
    return "\n".join(out) + "\n"


def drive(proc, tmp_path: Path, controller: str = "none", solver: str | None = None, **opt):
    """Run a procedure's stages with experiments.api.simulate until a stage is empty."""
    from experiments.api import simulate

    done: dict[str, dict[str, np.ndarray]] = {}
    for n in range(100):
        runs = proc.stage(n, done)
        if not runs:
            break
        for tr in runs:
            p = tmp_path / f"{tr.key}.toml"
            p.write_text(_dumps(tr.maneuver))
            res = simulate(p, controller, solver, **opt)
            done[tr.key] = {c: res.timeseries[c].to_numpy() for c in res.timeseries.columns}
    return proc.evaluate(done), done


# ------------------------------------------------------------------ ISO 4138
def bicycle_circle(K: float, Kb: float, R: float = 100.0, ratio: float = 18.0, L: float = 2.708,
                   ay_max: float = 7.0, b: float = 1.458) -> dict[str, np.ndarray]:
    """A car on the circle (centre (0, R)) whose a_y rises linearly: the linear handling
    curve delta = L/R + K a_y up to 4 m/s^2, a cubic rise beyond it (outside the linear range),
    sideslip b/R + Kb a_y; at a_y = ay_max it leaves the circle (radius grows)."""
    t = np.arange(0.0, 90.0, 0.01)
    ay = np.where(t < 5.0, 0.5, 0.5 + 0.1 * (t - 5.0))
    V = np.sqrt(R * ay)
    s = np.concatenate(([0.0], np.cumsum(0.5 * (V[1:] + V[:-1]) * np.diff(t))))
    rad = np.where(ay <= ay_max, R, R + 5.0 * (ay - ay_max) ** 2 * 10)
    th = s / R
    x, y = rad * np.sin(th), R - rad * np.cos(th)
    extra = np.where(ay > 4.0, 0.002 * (ay - 4.0) ** 3, 0.0)
    delta = L / R + K * ay + extra
    return {"t": t, "x": x, "y": y, "vx": V, "vy": np.zeros_like(t), "r": V / R, "ay": ay,
            "beta": b / R + Kb * ay, "delta_sw": ratio * delta}


@pytest.mark.parametrize("k_deg_g", [0.0, 2.9, -1.0])
def test_iso4138_linear_bicycle_gradients(k_deg_g: float) -> None:
    proc = ISO4138({"kind": "iso4138"}, "iso4138")
    proc.ratio, proc.wheelbase = 18.0, 2.708
    K = k_deg_g / DEG_PER_G
    Kb = -5.0 / DEG_PER_G
    ev = proc.evaluate({"circle": bicycle_circle(K, Kb)})
    m = {mm.name: mm.value for mm in ev.measured}
    assert m["understeer_gradient"] == pytest.approx(k_deg_g, abs=1e-6)
    assert m["steering_wheel_angle_gradient"] == pytest.approx(18.0 * k_deg_g, abs=1e-5)
    assert m["sideslip_gradient"] == pytest.approx(-5.0, abs=1e-6)
    # leaves the circle (2 m tolerance) shortly after a_y = 7: the max is the 1 s mean there
    assert 6.9 < m["ay_max"] < 7.5
    assert ev.notes and "left the circle" in ev.notes[0]
    assert ev.passed is None  # ISO 4138 characterises, no limits


def test_understeer_angle_and_fit_closed_form() -> None:
    ay = np.linspace(0.0, 8.0, 81)
    d = sg.understeer_angle(18.0 * (2.7 / 50.0 + 0.004 * ay), np.full_like(ay, 1 / 50.0), 18.0, 2.7)
    slope, icpt = sg.linear_gradient(ay, d, 0.5, 4.0)
    assert slope == pytest.approx(0.004) and icpt == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(StandardError, match="fewer than 3 samples"):
        sg.linear_gradient(ay, d, 9.0, 10.0)


def test_max_steady_is_the_best_window_mean() -> None:
    t = np.arange(0.0, 10.0, 0.001)
    s = np.where((t >= 4.0) & (t < 5.0), 3.0, 1.0)  # a 1 s plateau of 3
    assert sg.max_steady(t, s, 1.0) == pytest.approx(3.0)
    assert sg.max_steady(t, s, 2.0) == pytest.approx(2.0, abs=1e-3)  # half plateau, half 1


# ------------------------------------------------------------------ ISO 3888-2
def test_course_dimensions_follow_table_1() -> None:
    c = sg.iso3888_2_course(1.85)
    (e0, e1, yr), (_, _, yl) = c.lines[0], c.lines[1]
    assert (e0, e1) == (0.0, 12.0) and yl - yr == pytest.approx(1.1 * 1.85 + 0.25)
    assert c.lines[3][2] - c.lines[2][2] == pytest.approx(1.85 + 1.0)  # side lane W + 1
    assert c.lines[2][2] - yl == pytest.approx(1.0)  # offset 1 m
    assert c.lines[2][:2] == (25.5, 36.5) and c.lines[4][:2] == (49.0, 61.0)
    assert c.lines[5][2] - c.lines[4][2] == pytest.approx(3.0)  # 1.3 W + 0.25 = 2.655 < 3 m
    assert c.lines[4][2] == yr  # exit lane shares the entry lane's right line
    assert c.length == pytest.approx(61.0)
    wide = sg.iso3888_2_course(2.2)
    assert wide.lines[5][2] - wide.lines[4][2] == pytest.approx(1.3 * 2.2 + 0.25)
    # the path passes through the lane centres
    for k in (0, 2, 4):
        xm = 0.5 * (c.lines[k][0] + c.lines[k][1])
        assert np.interp(xm, c.path_x, c.path_y) == pytest.approx(
            0.5 * (c.lines[k][2] + c.lines[k + 1][2]))


def _straight(offset: float, x0: float = -10.0, x1: float = 80.0) -> dict[str, np.ndarray]:
    x = np.arange(x0, x1, 0.05)
    return {"x": x, "y": np.full_like(x, offset), "psi": np.zeros_like(x)}


def test_straight_drive_hits_nothing_and_a_drift_hits_the_known_cones() -> None:
    W, front, rear = 1.85, 2.18, 2.395
    c = sg.iso3888_2_course(W, cone_spacing=3.0)  # 12 m lines: 5 cones each
    kw = {"front": front, "rear": rear, "width": W}

    def hits(off: float) -> np.ndarray:
        s = _straight(off)
        return sg.cones_hit(s["x"], s["y"], s["psi"], c.cones, **kw)

    assert not hits(0.0).any()
    # 0.3 m left: body edge at 1.225 > entry left line 1.1425, < exit left line 1.8575
    h = hits(0.3)
    assert h.sum() == 5 and set(c.cone_line[h]) == {1}
    # 1.0 m left: also the exit lane's left line (1.925 > 1.8575)
    h = hits(1.0)
    assert h.sum() == 10 and set(c.cone_line[h]) == {1, 5}
    # 0.3 m right: entry and exit right lines (the same y)
    h = hits(-0.3)
    assert h.sum() == 10 and set(c.cone_line[h]) == {0, 4}
    # just inside: 0.2175 m is the clearance of lane 1
    assert not hits(0.217).any() and hits(0.218).sum() == 5


def test_body_corners_and_a_turned_body() -> None:
    cor = sg.body_corners(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]), 3.0, 1.0, 2.0)
    np.testing.assert_allclose(cor[0], [[0.0, 5.0], [2.0, 5.0], [2.0, 1.0], [0.0, 1.0]], atol=1e-12)
    # a body turned 90 deg covers a cone 2.5 m ahead of the CG along y, not one 2.5 m along x
    hit = sg.cones_hit(np.array([1.0]), np.array([2.0]), np.array([math.pi / 2]),
                       np.array([[1.0, 4.5], [3.5, 2.0]]), front=3.0, rear=1.0, width=2.0)
    assert hit.tolist() == [True, False]


def test_iso3888_series_stops_at_first_failure_and_at_the_cap() -> None:
    doc = builtin("iso3888_2") | {"speed_start_kph": 50.0, "speed_step_kph": 5.0, "speed_max_kph": 60.0}
    p = ISO3888_2(doc, "iso3888_2")
    assert p.speeds() == [50.0, 55.0, 60.0]
    first = p.stage(0, {})
    assert [r.key for r in first] == ["v50"] and first[0].params == {"speed_kph": 50.0}
    ped = first[0].maneuver["pedals"]
    assert ped["speed_driver"] == "before" and ped["accelerator"] == [0.0, 0.0]
    assert ped["t"][0] == pytest.approx((30.0 - p.front) / (50 / 3.6), abs=1e-4)

    def run(off: float, kph: float) -> dict[str, np.ndarray]:
        s = _straight(off, -5.0, 120.0)
        v = kph / 3.6
        return s | {"t": (s["x"] + 5.0) / v, "vx": np.full_like(s["x"], v), "vy": 0 * s["x"]}

    ok = {"v50": run(0.0, 50.0)}
    assert [r.key for r in p.stage(1, ok)] == ["v55"]
    bad = {"v50": run(0.5, 50.0)}
    assert p.stage(1, bad) == []
    ok |= {"v55": run(0.0, 55.0), "v60": run(0.0, 60.0)}
    assert p.stage(3, ok) == []  # the cap
    ev = p.evaluate(ok)
    best = next(m for m in ev.measured if m.name == "max_entry_speed_passed")
    assert best.value == pytest.approx(60.0) and best.passed is False  # judged against 80 km/h
    ev = p.evaluate(ok | {"v55": run(-0.5, 55.0)})
    assert ev.rows[1]["lines_hit"] == "entry right, exit right"


# ------------------------------------------------------------------ ISO 7975
def test_stopping_distance_and_mean_deceleration_closed_form() -> None:
    v0, a, tb = 22.0, 6.0, 2.0
    t = np.arange(0.0, 8.0, 0.001)
    tau = np.clip(t - tb, 0.0, v0 / a)
    v = v0 - a * tau
    x = v0 * np.minimum(t, tb) + v0 * tau - 0.5 * a * tau ** 2
    d = sg.stopping_distance(t, x, np.zeros_like(t), v, tb, v_stop=1e-9)
    assert d == pytest.approx(v0 ** 2 / (2 * a), abs=1e-3)
    assert sg.mean_deceleration(t, v, tb, tb + 1.0) == pytest.approx(a)
    assert math.isnan(sg.stopping_distance(t, x, 0 * t, v + 1.0, tb))  # never stops


def test_lateral_deviation_signs() -> None:
    th = np.linspace(0, 1.0, 200)
    rx, ry = 100 * np.sin(th), 100 * (1 - np.cos(th))  # left turn about (0, 100)
    p = (95 * np.sin(0.5), 100 - 95 * np.cos(0.5))  # 5 m inside
    assert sg.lateral_deviation(*p, rx, ry) == pytest.approx(5.0, abs=2e-3)
    p = (103 * np.sin(0.5), 100 - 103 * np.cos(0.5))
    assert sg.lateral_deviation(*p, rx, ry) == pytest.approx(-3.0, abs=2e-3)


def test_brake_in_turn_deviations_on_a_known_response() -> None:
    p = BrakeInTurn(builtin("brake_in_turn") | {"decelerations": [4.0]}, "bit")
    t = np.arange(0.0, 20.0, 0.001)
    R, V = 100.0, p.v0
    ref = {"t": t, "x": R * np.sin(V * t / R), "y": R - R * np.cos(V * t / R),
           "psi": V * t / R, "r": np.full_like(t, V / R), "vx": np.full_like(t, V),
           "vy": 0 * t, "ay": np.full_like(t, V * V / R)}
    # braked: the same circle, yaw rate rising by 0.1 rad/s^2 after onset, 4 m/s^2 braking
    tau = np.clip(t - p.t_b, 0.0, V / 4.0)
    s = V * np.minimum(t, p.t_b) + V * tau - 2.0 * tau ** 2
    rb = V / R + 0.1 * np.clip(t - p.t_b, 0.0, None)
    brk = ref | {"x": R * np.sin(s / R), "y": R - R * np.cos(s / R), "r": rb,
                 "psi": V * t / R + 0.05 * np.clip(t - p.t_b, 0.0, None) ** 2,
                 "vx": V - 4.0 * tau}
    j = p.judge_run(brk, ref)
    assert j["yaw_rate_dev"] == pytest.approx(0.1 * 180 / math.pi, rel=1e-6)
    assert j["yaw_angle_dev"] == pytest.approx(0.05 * 180 / math.pi, rel=1e-6)
    assert j["path_dev"] == pytest.approx(0.0, abs=1e-3)  # still on the reference circle
    assert j["decel_mean"] == pytest.approx(4.0)
    # to the first sample below v_stop (0.5 m/s in the built-in file)
    assert j["stopping_distance"] == pytest.approx((V * V - p.v_stop ** 2) / 8.0, abs=0.01)
    assert j["yaw_rate_ratio"] == pytest.approx(1 + 0.1 * R / V)


# ------------------------------------------------------------------ bad test files
@pytest.mark.parametrize(("cls", "doc", "msg"), [
    (ISO4138, {"radius_m": -5}, "radius_m: must be >= 10"),
    (ISO4138, {"radius": 100}, "radius: unknown field"),
    (ISO4138, {"ay_rate": "slow"}, "ay_rate: expected a finite number"),
    (ISO4138, {"linear_ay_max": 8.0, "ay_end": 6.0}, "above ay_end"),
    (ISO4138, {"surface": "gravel"}, "surface must be"),
    (ISO3888_2, {}, "vehicle_width_m: missing field"),
    (ISO3888_2, {"vehicle_width_m": 1.85, "vehicle_length_m": 2.0}, "shorter than the wheelbase"),
    (ISO3888_2, {"vehicle_width_m": 1.85, "vehicle_length_m": 4.5, "speed_step_kph": 0},
     "speed_step_kph: must be > 0"),
    (BrakeInTurn, {"decelerations": [4.0, 2.0]}, "decelerations: expected increasing numbers"),
    (BrakeInTurn, {"decelerations": 4.0}, "decelerations: expected a non-empty list"),
    (BrakeInTurn, {"ay_initial": True}, "finite number"),
])
def test_bad_test_file_is_one_line_standard_error(cls, doc, msg) -> None:
    with pytest.raises(StandardError, match=msg) as e:
        cls({"kind": cls.kind, **doc}, "t")
    assert "\n" not in str(e.value)


def test_registered_and_builtin_files_parse() -> None:
    from experiments.standards.brake_in_turn import SplitMuBrake

    for name, cls in (("iso4138", ISO4138), ("iso3888_2", ISO3888_2), ("brake_in_turn", BrakeInTurn),
                      ("split_mu_brake", SplitMuBrake)):
        doc = builtin(name)
        assert REGISTRY[doc["kind"]] is cls
        cls(doc, name)


def test_missing_runs_and_columns() -> None:
    p = ISO4138({"kind": "iso4138"}, "iso4138")
    with pytest.raises(StandardError, match="circle run is missing"):
        p.evaluate({})
    with pytest.raises(StandardError, match="no column 'delta_sw'"):
        p.evaluate({"circle": {k: v for k, v in bicycle_circle(0, 0).items() if k != "delta_sw"}})
    b = BrakeInTurn({"kind": "brake_in_turn"}, "bit")
    with pytest.raises(StandardError, match="calibration run is missing"):
        b.stage(1, {})


# ------------------------------------------------------------------ closed loop, short
def test_iso4138_closed_loop_short(tmp_path: Path) -> None:
    doc = builtin("iso4138") | {"ay_end": 4.5, "ay_rate": 0.5}
    ev, done = drive(ISO4138(doc, "iso4138"), tmp_path)
    m = {mm.name: mm.value for mm in ev.measured}
    # the path driver holds the circle within decimetres
    assert m["radius_error_max"] < 1.0
    # app_b plant: neutral steer (validate: 0.06 deg/g); the quasi-steady ramp adds a little
    assert abs(m["understeer_gradient"]) < 1.0
    assert m["sideslip_gradient"] < 0.0
    assert m["ay_max"] > 4.0


def test_iso3888_closed_loop_short(tmp_path: Path) -> None:
    doc = builtin("iso3888_2") | {"speed_start_kph": 50.0, "speed_max_kph": 50.0}
    ev, done = drive(ISO3888_2(doc, "iso3888_2"), tmp_path)
    assert list(done) == ["v50"]
    row = ev.rows[0]
    assert row["entry_kph"] == pytest.approx(50.0, abs=0.5)
    assert row["exit_kph"] < row["entry_kph"]  # coasting
    assert row["cones_hit"] == 0 and row["passed"]


def test_brake_in_turn_closed_loop_short(tmp_path: Path) -> None:
    doc = builtin("brake_in_turn") | {"decelerations": [6.0]}
    ev, done = drive(BrakeInTurn(doc, "bit"), tmp_path)
    assert sorted(done) == ["a6", "calib", "ref"]
    row = ev.rows[0]
    v0 = math.sqrt(500.0)
    assert row["ay_initial"] == pytest.approx(5.0, abs=0.3)
    assert 2.0 < row["decel_mean"] < 7.0
    # braking to standstill at no more than the 6 m/s^2 target plus the ramp lag
    assert v0 ** 2 / (2 * 6.0) < row["stopping_distance"] < v0 ** 2 / (2 * 3.0) + 10.0
    assert abs(row["path_dev"]) < 5.0


def test_path_driver_gain_scales_kp_kd_in_both_drivers(tmp_path: Path) -> None:
    """[steering] gain (added for ISO 3888-2): a bad value is a one-line error; gain 3 steers
    differently from gain 1, and the Python and compiled drivers agree bit for bit."""
    from experiments.api import simulate
    from experiments.sim.maneuvers import ManeuverError

    base = {"name": "g", "surface": "dry", "speed_kph": 60.0, "duration_s": 1.5,
            "steering": {"kind": "path", "x": [0.0, 20.0, 40.0, 200.0],
                         "y": [0.0, 0.0, 2.0, 2.0]}}
    p1 = tmp_path / "g1.toml"
    p1.write_text(_dumps(base))
    p3 = tmp_path / "g3.toml"
    p3.write_text(_dumps(base | {"steering": base["steering"] | {"gain": 3.0}}))
    p0 = tmp_path / "g0.toml"
    p0.write_text(_dumps(base | {"steering": base["steering"] | {"gain": 0.0}}))
    with pytest.raises(ManeuverError, match="gain") as e:
        simulate(p0, "none", None)
    assert "\n" not in str(e.value)
    d1 = simulate(p1, "none", None).timeseries["delta_sw"].to_numpy()
    d3c = simulate(p3, "none", None, driver="compiled").timeseries["delta_sw"].to_numpy()
    d3p = simulate(p3, "none", None, driver="python").timeseries["delta_sw"].to_numpy()
    assert np.array_equal(d3c, d3p)
    i = int(np.argmax(d1 != 0.0))  # the first steering output: the same error, 3x the gain
    assert d1[i] != 0.0 and d3c[i] == pytest.approx(3.0 * d1[i], rel=1e-9)


def test_circle_path_first_lap_is_nearest_to_the_start_preview() -> None:
    """A multi-lap circle: the path driver's first search (all segments) must pick the first
    lap; with coincident laps (or laps closer than the chord sagitta) it picked lap 4 and the
    ISO 4138 car ran off the path's end after one lap."""
    from plant.driver import PX_HINT, PathDriver

    x, y = sg.circle_path(100.0, 4 * 2 * math.pi * 100.0)
    d = PathDriver(np.array(x), np.array(y), look_ahead=15.0)
    d.update(0.0, 0.0, 0.0, 7.0, 0.0)
    assert d.x[PX_HINT] < 20
    r = np.hypot(np.array(x), np.array(y) - 100.0)
    assert r.max() - r.min() < 0.1  # still the circle within 10 cm


# ------------------------------------------------------------------ split-mu braking
def test_split_mu_evaluation_closed_form() -> None:
    from experiments.standards.brake_in_turn import SplitMuBrake

    p = SplitMuBrake(builtin("split_mu_brake"), "smb")
    t = np.arange(0.0, 8.0, 0.001)
    v0, a, t0, c = 25.0, 5.0, 1.0, 0.05  # yaw rate c rad/s from onset to the stop
    tau = np.clip(t - t0, 0.0, v0 / a)
    v = v0 - a * tau
    x = v0 * np.minimum(t, t0) + v0 * tau - 0.5 * a * tau ** 2
    moving = (t >= t0) & (v > 0)
    ts = {"t": t, "x": x, "y": 0.1 * tau, "psi": c * tau, "r": np.where(moving, c, 0.0), "vx": v,
          "vy": 0 * t, "brake": np.where(t >= t0, 0.6, 0.0)}
    ev = p.evaluate({"brake": ts})
    m = {mm.name: mm.value for mm in ev.measured}
    t_stop = (v0 - p.v_stop) / a
    assert m["yaw_angle_1s"] == pytest.approx(c * 180 / math.pi, rel=1e-3)
    assert m["yaw_angle_max"] == pytest.approx(c * t_stop * 180 / math.pi, rel=1e-3)
    assert m["yaw_rate_max"] == pytest.approx(c * 180 / math.pi)
    assert m["lateral_drift"] == pytest.approx(0.1 * t_stop, rel=1e-3)
    assert m["decel_mean"] == pytest.approx(a, rel=1e-3)
    assert m["stopping_distance"] == pytest.approx((v0 ** 2 - p.v_stop ** 2) / (2 * a), abs=0.01)
    with pytest.raises(StandardError, match="never brakes"):
        p.evaluate({"brake": ts | {"brake": 0 * t}})
    with pytest.raises(StandardError, match="unknown maneuver 'nope'"):
        SplitMuBrake({"kind": "split_mu_brake", "maneuver": "nope"}, "smb").stage(0, {})


def test_split_mu_closed_loop_short(tmp_path: Path) -> None:
    from experiments.standards.brake_in_turn import SplitMuBrake

    ev, done = drive(SplitMuBrake(builtin("split_mu_brake") | {"duration_s": 2.5}, "smb"), tmp_path)
    m = {mm.name: mm.value for mm in ev.measured}
    assert ev.notes and "not stopped" in ev.notes[0]  # 1.5 s of braking from 90 km/h
    assert math.isnan(m["stopping_distance"])
    assert m["decel_mean"] > 2.0
    # the uncontrolled car yaws toward the high-mu (left) side
    assert m["yaw_angle_1s"] > 0.0
