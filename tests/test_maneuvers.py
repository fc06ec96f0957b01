"""Maneuver files: built-ins, every steering kind, errors, interpolation, determinism."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.sim.maneuvers import (
    KINDS,
    SURFACE_MU,
    ManeuverError,
    builtin_maneuvers,
    builtin_path,
    load_maneuver,
)

SEED_BUILTINS = [
    "lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet",
    "lane_change_snow", "j_turn_snow", "lane_change_ice", "split_mu_brake",
]

BASE = 'name = "u"\nsurface = "dry"\nspeed_kph = 80.0\nduration_s = 6.0\n'


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def grid(m, n: int = 6001) -> np.ndarray:
    return np.linspace(0.0, m.duration_s, n)


# -- built-ins ---------------------------------------------------------------------------


def test_builtin_names_are_the_contract():
    names = builtin_maneuvers()
    assert names[: len(SEED_BUILTINS)] == SEED_BUILTINS
    assert len(names) == len(set(names))


@pytest.mark.parametrize("name", builtin_maneuvers())
def test_builtin_loads_and_evaluates(name):
    m = load_maneuver(name)
    assert m.name == name == builtin_path(name).stem
    assert m.description and "\n" not in m.description
    # SPEC: every built-in is a table; sine_dwell_dry (beyond the seed) is the FMVSS formula
    assert m.steering_kind == ("sine_dwell" if name == "sine_dwell_dry" else "table")
    t = grid(m)
    sw = m.steering_wheel_angle(t)
    assert sw.shape == t.shape and np.all(np.isfinite(sw))
    assert np.all(np.isfinite(m.road_wheel_angle(t)))
    for ti in t[::50]:
        p = m.pedals(float(ti))
        assert p is None or (all(0.0 <= x <= 1.0 for x in p) and all(map(math.isfinite, p)))
        assert (p is None) == (m.speed_hold(float(ti)) is not None)
    assert len(m.mu_per_wheel()) == 4 and all(0 < x <= 1.5 for x in m.mu_per_wheel())
    assert all(s in SURFACE_MU for s in m.surface_per_wheel())
    assert m.speed > 0 and m.duration_s > 0 and m.steering_ratio == 18.0
    assert m.path() is None and m.driver == "open_loop"
    # the file says where its numbers come from
    text = builtin_path(name).read_text()
    assert "seed" in text or "SPEC" in text or "FMVSS" in text


@pytest.mark.parametrize("name", builtin_maneuvers())
def test_builtin_finite_any_kind(name):
    m = load_maneuver(name)
    sw = m.steering_wheel_angle(grid(m))
    assert np.all(np.isfinite(sw))


def test_seed_numbers():
    peaks = {
        "lane_change_dry": (90.0, 90.0, 1.0), "lane_change_wet": (90.0, 50.0, 0.5),
        "j_turn_dry": (90.0, 90.0, 1.0), "j_turn_wet": (90.0, 50.0, 0.5),
        "lane_change_snow": (50.0, 50.0, 0.2), "j_turn_snow": (50.0, 50.0, 0.2),
        "lane_change_ice": (50.0, 50.0, 0.1),
    }
    for name, (kph, peak, mu) in peaks.items():
        m = load_maneuver(name)
        assert m.speed_kph == pytest.approx(kph)
        sw = np.rad2deg(m.steering_wheel_angle(grid(m)))
        assert np.max(np.abs(sw)) == pytest.approx(peak)
        assert np.max(sw) == pytest.approx(peak)  # left first (positive, ISO 8855)
        assert m.mu_per_wheel() == (mu,) * 4


def test_lane_change_net_steering_zero_and_counter_steer():
    for name in ("lane_change_dry", "lane_change_wet", "lane_change_snow", "lane_change_ice"):
        m = load_maneuver(name)
        t = grid(m, 80001)
        sw = m.steering_wheel_angle(t)
        peak = np.max(np.abs(sw))
        assert abs(np.trapezoid(sw, t)) < 1e-6 * peak * m.duration_s
        assert np.min(sw) == pytest.approx(-peak)  # counter-steer
        assert sw[-1] == 0.0  # return
        assert m.pedals(2.0) is None and m.speed_hold(2.0) == "initial"


def test_j_turns_brake_while_steering_snow_only_lifts_off():
    """The asphalt J-turn drivers brake by the Eq 10 PID following a desired-speed profile
    (Section 2.4 reading, see the files), not by an open-loop pedal."""
    for name in ("j_turn_dry", "j_turn_wet"):
        m = load_maneuver(name)
        assert m.pedal_t is None and m.speed_t is not None
        for t in (0.5, 2.0, 5.0):
            assert m.pedals(t) is None and m.speed_hold(t) == "initial"
        assert m.speed_target(0.5) == pytest.approx(m.speed)
        assert m.speed_target(2.0) == pytest.approx(80.0 / 3.6)  # braking at 0.28 g
        assert m.speed_target(5.0) == pytest.approx(70.0 / 3.6)  # then held
        assert m.steering_wheel_angle(2.0) > 0
    m = load_maneuver("j_turn_snow")
    assert m.pedals(0.5) is None
    for t in (1.0, 2.0, 9.9):
        assert m.pedals(t) == (0.0, 0.0)
    assert m.pedal_brake is not None and max(m.pedal_brake) == 0.0


def test_split_mu():
    m = load_maneuver("split_mu_brake")
    assert m.mu_per_wheel() == (1.0, 0.2, 1.0, 0.2)
    assert m.surface_per_wheel() == ("dry", "snow", "dry", "snow")
    assert m.is_split_mu
    assert np.all(m.steering_wheel_angle(grid(m)) == 0.0)
    assert m.pedals(2.0)[1] > 0


def test_sine_dwell_builtin_shape():
    m = load_maneuver("sine_dwell_dry")
    a = math.radians(180.0)
    f = 0.7
    t0 = 1.0
    assert m.steering_wheel_angle(t0 + 0.25 / f) == pytest.approx(a, rel=1e-5)
    # dwell at -A for 0.5 s from the second peak
    for dt in (0.0, 0.25, 0.5):
        assert m.steering_wheel_angle(t0 + 0.75 / f + dt) == pytest.approx(-a)
    assert m.steering_wheel_angle(t0 + 1.0 / f + 0.5) == pytest.approx(0.0, abs=1e-9)
    assert m.steering_wheel_angle(4.9) == 0.0
    assert m.speed_kph == pytest.approx(80.0)


# -- kinds from user files -----------------------------------------------------------------


KIND_FILES = {
    "table": '[steering]\nkind = "table"\nt = [0.0, 1.0, 2.0]\ndeg = [0.0, 30.0, 10.0]\n',
    "step": '[steering]\nkind = "step"\namplitude_deg = 40.0\nt_start = 1.0\nrise_s = 0.2\n',
    "ramp": '[steering]\nkind = "ramp"\nrate_degs = 10.0\nt_start = 0.5\nlimit_deg = 30.0\n',
    "sine": '[steering]\nkind = "sine"\namplitude_deg = 20.0\nfrequency_hz = 0.5\n',
    "sine_dwell": '[steering]\nkind = "sine_dwell"\namplitude_deg = 100.0\n',
    "lane_change": '[steering]\nkind = "lane_change"\namplitude_deg = 60.0\n',
    "j_turn": '[steering]\nkind = "j_turn"\namplitude_deg = 70.0\nt_start = 0.0\n',
    "path": '[steering]\nkind = "path"\nx = [0.0, 50.0, 100.0]\ny = [0.0, 0.0, 3.5]\n',
}


def test_every_kind_has_a_file():
    assert set(KIND_FILES) == set(KINDS)


@pytest.mark.parametrize("kind", list(KIND_FILES))
def test_kind_from_user_file(tmp_path, kind):
    m = load_maneuver(write(tmp_path, BASE + KIND_FILES[kind]))
    assert m.steering_kind == kind
    if kind == "path":
        assert m.driver == "path"
        x, y = m.path()
        np.testing.assert_array_equal(x, [0.0, 50.0, 100.0])
        np.testing.assert_array_equal(y, [0.0, 0.0, 3.5])
        with pytest.raises(ManeuverError, match="closed-loop"):
            m.steering_wheel_angle(1.0)
        return
    t = grid(m)
    sw = np.rad2deg(m.steering_wheel_angle(t))
    assert np.all(np.isfinite(sw))
    ts, ys = m.steering_table()
    assert np.all(np.diff(ts) > 0)
    at = lambda x: math.degrees(m.steering_wheel_angle(x))  # noqa: E731
    if kind == "step":
        assert at(0.99) == 0.0 and at(1.1) == pytest.approx(20.0) and at(5.0) == pytest.approx(40.0)
    elif kind == "ramp":
        assert at(0.5) == 0.0 and at(1.5) == pytest.approx(10.0)
        assert at(5.0) == pytest.approx(30.0)
    elif kind == "sine":
        assert at(1.5) == pytest.approx(20.0, rel=1e-6)  # quarter period of 0.5 Hz after 1 s
        assert at(2.0) == pytest.approx(0.0, abs=1e-6)
        assert at(0.5) == 0.0
    elif kind == "sine_dwell":
        assert np.max(sw) == pytest.approx(100.0, rel=1e-5)
        assert np.min(sw) == pytest.approx(-100.0)
    elif kind == "lane_change":
        assert np.trapezoid(sw, t) == pytest.approx(0.0, abs=1e-9)
        knots = [(1.5, 60.0), (2.0, 60.0), (3.0, -60.0), (3.5, -60.0), (4.0, 0.0), (5.9, 0.0)]
        for x, want in knots:
            assert at(x) == pytest.approx(want, abs=1e-12)
    elif kind == "j_turn":
        assert at(0.0) == 0.0 and at(0.25) == pytest.approx(35.0) and at(5.0) == pytest.approx(70.0)


def test_table_interpolates_linearly(tmp_path):
    m = load_maneuver(write(tmp_path, BASE + KIND_FILES["table"]))
    for t, want in [(0.0, 0.0), (0.25, 7.5), (0.5, 15.0), (1.0, 30.0), (1.5, 20.0),
                    (2.0, 10.0), (5.0, 10.0)]:
        assert math.degrees(m.steering_wheel_angle(t)) == pytest.approx(want)
    assert isinstance(m.steering_wheel_angle(0.3), float)


def test_pedal_table_and_speed_driver_modes(tmp_path):
    ped = '[pedals]\nt = [1.0, 2.0]\naccelerator = [0.4, 0.0]\nbrake = [0.0, 0.8]\n'
    m = load_maneuver(write(tmp_path, BASE + KIND_FILES["step"] + ped))
    assert m.pedals(0.0) == pytest.approx((0.4, 0.0))  # "none": end values held
    assert m.pedals(1.5) == pytest.approx((0.2, 0.4))
    assert m.pedals(3.0) == pytest.approx((0.0, 0.8))
    for mode, before, after in [("before", "initial", None), ("after", None, "reached"),
                                ("both", "initial", "reached"), ("none", None, None)]:
        m = load_maneuver(write(tmp_path, BASE + KIND_FILES["step"] + ped
                                + f'speed_driver = "{mode}"\n'))
        assert m.speed_hold(0.5) == before and m.speed_hold(3.0) == after
        assert m.speed_hold(1.5) is None and m.pedals(1.5) is not None
    only_brake = '[pedals]\nt = [0.0, 1.0]\nbrake = [0.0, 1.0]\n'
    m = load_maneuver(write(tmp_path, BASE + KIND_FILES["step"] + only_brake))
    assert m.pedals(0.5) == (0.0, 0.5)


def test_mu_forms(tmp_path):
    body = 'speed_kph = 50.0\nduration_s = 2.0\n' + KIND_FILES["step"]
    m = load_maneuver(write(tmp_path, 'mu = 0.8\n' + body))
    assert m.mu_per_wheel() == (0.8,) * 4 and m.surface == "dry"  # nearest nominal surface
    m = load_maneuver(write(tmp_path, 'mu = [1.0, 0.15, 1.0, 0.15]\n' + body))
    assert m.surface_per_wheel() == ("dry", "ice", "dry", "ice")  # 0.15: tie -> lower mu
    m = load_maneuver(write(tmp_path, 'surface = "snow"\nmu = 0.3\n' + body))
    assert m.surface == "snow" and m.mu_per_wheel() == (0.3,) * 4
    m = load_maneuver(write(tmp_path, 'surface = "wet"\n' + body))
    assert m.mu_per_wheel() == (0.5,) * 4 and not m.is_split_mu


def test_speed_units_and_ratio(tmp_path):
    m = load_maneuver(write(tmp_path, BASE + "steering_ratio = 16.0\n" + KIND_FILES["step"]))
    assert m.speed == pytest.approx(80.0 / 3.6) and m.speed_kph == pytest.approx(80.0)
    assert m.road_wheel_angle(5.0) == pytest.approx(math.radians(40.0) / 16.0)


def test_name_defaults_to_stem(tmp_path):
    text = BASE.replace('name = "u"\n', "") + KIND_FILES["step"]
    assert load_maneuver(write(tmp_path, text, "my_case.toml")).name == "my_case"


def test_determinism_and_equality(tmp_path):
    for name in builtin_maneuvers():
        a, b = load_maneuver(name), load_maneuver(name)
        assert a == b and hash(a) == hash(b)
        t = grid(a)
        np.testing.assert_array_equal(a.steering_wheel_angle(t), b.steering_wheel_angle(t))
    p = write(tmp_path, BASE + KIND_FILES["sine_dwell"])
    a, b = load_maneuver(p), load_maneuver(str(p))
    assert a == b
    np.testing.assert_array_equal(a.steering_table()[1], b.steering_table()[1])


def test_arrays_are_read_only():
    m = load_maneuver("lane_change_dry")
    with pytest.raises(ValueError):
        m._sw_rad[0] = 1.0
    t, y = m.steering_table()
    y[0] = 5.0  # a copy
    assert m.steering_wheel_angle(0.0) == 0.0


# -- errors --------------------------------------------------------------------------------


ERRORS = [
    # (replacement file text, field named, words in the message)
    (BASE.replace('"dry"', '"gravel"') + KIND_FILES["step"], "surface", "unknown surface"),
    (BASE.replace('surface = "dry"', "mu = 2.0") + KIND_FILES["step"], "mu", "out of"),
    (BASE.replace('surface = "dry"', "mu = 0.0") + KIND_FILES["step"], "mu", "out of"),
    (BASE.replace('surface = "dry"', "mu = [1.0, 0.2, 1.0]") + KIND_FILES["step"], "mu",
     "4 values"),
    (BASE.replace('surface = "dry"', "mu = [1.0, 0.2, 1.0, -1]") + KIND_FILES["step"], "mu[3]",
     "out of"),
    (BASE.replace('surface = "dry"\n', "") + KIND_FILES["step"], "surface", "missing"),
    (BASE + '[steering]\nkind = "table"\nt = [0.0, 2.0, 1.0]\ndeg = [0.0, 1.0, 2.0]\n',
     "steering.t[2]", "not increasing"),
    (BASE + '[steering]\nkind = "table"\nt = [0.0, 1.0, 2.0]\ndeg = [0.0, 1.0]\n',
     "steering.deg", "lengths differ"),
    (BASE.replace("duration_s = 6.0", "duration_s = -1.0") + KIND_FILES["step"], "duration_s",
     "negative duration"),
    (BASE + '[steering]\nkind = "zigzag"\n', "steering.kind", "lane_change"),
    (BASE + '[steering]\nkind = "step"\n', "steering.amplitude_deg", "missing"),
    (BASE.replace("speed_kph = 80.0\n", "") + KIND_FILES["step"], "speed_kph", "missing"),
    (BASE, "steering", "missing"),
    (BASE + "top_speed = 3\n" + KIND_FILES["step"], "top_speed", "unknown field"),
    (BASE + KIND_FILES["step"] + "ampl = 3\n", "steering.ampl", "unknown field"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [0.0, 1.0]\nbrake = [0.0, 1.2]\n',
     "pedals.brake[1]", "out of 0..1"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [0.0, 1.0]\naccelerator = [-0.1, 0.0]\n',
     "pedals.accelerator[0]", "out of 0..1"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [0.0, 1.0]\nbrake = [0.0]\n',
     "pedals.brake", "lengths differ"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [1.0, 1.0]\nbrake = [0.0, 0.1]\n',
     "pedals.t[1]", "not increasing"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [0.0]\nbrake = [0.0]\nspeed_driver = "x"\n',
     "pedals.speed_driver", "modes"),
    (BASE + KIND_FILES["step"] + '[pedals]\nt = [0.0]\nclutch = [0.0]\n', "pedals.clutch",
     "unknown field"),
    (BASE + KIND_FILES["step"].replace("rise_s = 0.2", "rise_s = 0.0"), "steering.rise_s",
     "> 0"),
    (BASE + KIND_FILES["step"].replace("40.0", '"big"'), "steering.amplitude_deg",
     "expected a number"),
    (BASE + KIND_FILES["step"] + 'driver = "robot"\n', "steering.driver", "unknown field"),
    (BASE.replace('name = "u"', 'name = "u"\ndriver = "robot"') + KIND_FILES["step"], "driver",
     "unknown driver"),
    (BASE.replace('name = "u"', 'name = "u"\ndriver = "path"') + KIND_FILES["step"], "driver",
     "does not match"),
    (BASE.replace('name = "u"', 'name = "a/b"') + KIND_FILES["step"], "name", "expected a name"),
    (BASE + '[steering]\nkind = "path"\nx = [0.0, 0.0]\ny = [1.0, 1.0]\n', "steering.x[1]",
     "repeated point"),
    (BASE + KIND_FILES["ramp"].replace("10.0", "0.0"), "steering.rate_degs", "!= 0"),
    (BASE.replace("speed_kph = 80.0", "speed_kph = nan") + KIND_FILES["step"], "speed_kph",
     "finite"),
    (BASE + "[steering\nkind = 1\n", "not valid TOML", "line"),
]


@pytest.mark.parametrize(("text", "fld", "words"), ERRORS, ids=[e[1] for e in ERRORS])
def test_errors_are_one_line_and_name_the_field(tmp_path, text, fld, words):
    p = write(tmp_path, text, "bad.toml")
    with pytest.raises(ManeuverError) as ei:
        load_maneuver(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(str(p))
    assert f": {fld}" in msg or fld in msg
    assert words in msg
    assert isinstance(ei.value, ValueError)


def test_unknown_builtin_lists_builtins():
    with pytest.raises(ManeuverError) as ei:
        load_maneuver("lane_change_mars")
    msg = str(ei.value)
    assert "\n" not in msg and "lane_change_mars" in msg
    for n in builtin_maneuvers():
        assert n in msg


def test_missing_file():
    with pytest.raises(ManeuverError, match="file not found"):
        load_maneuver("/nonexistent/where/m.toml")


def test_builtins_are_valid_toml_with_name_equal_stem():
    for name in builtin_maneuvers():
        with builtin_path(name).open("rb") as fh:
            doc = tomllib.load(fh)
        assert doc["name"] == name


def test_stock_vsc_field(tmp_path):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    assert load_maneuver("j_turn_wet").stock_vsc == "fuzzy2"
    assert load_maneuver("lane_change_wet").stock_vsc == "fuzzy1"
    f = tmp_path / "bad_stock.toml"
    f.write_text('surface = "dry"\nspeed_kph = 50.0\nduration_s = 2.0\nstock_vsc = "fuzzy3"\n'
                 '[steering]\nkind = "step"\namplitude_deg = 10.0\n')
    import pytest as _pytest

    with _pytest.raises(ManeuverError, match="stock_vsc"):
        load_maneuver(f)


# --- names, encodings and durations that cannot be used (issue 12) --------------------------

@pytest.mark.parametrize("name, words", [(".", "not a usable name"), ("..", "not a usable name"),
                                         ("x ", "expected a name"), ("a/b", "expected a name")])
def test_names_that_would_leave_the_results_directory(tmp_path, name, words):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    f = tmp_path / "m.toml"
    f.write_text(f'name = "{name}"\nsurface = "dry"\nspeed_kph = 50.0\nduration_s = 1.0\n'
                 '[steering]\nkind = "step"\namplitude_deg = 10.0\n')
    with pytest.raises(ManeuverError, match=words):
        load_maneuver(f)


def test_non_utf8_file_is_one_line(tmp_path):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    f = tmp_path / "m.toml"
    f.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ManeuverError, match="not a UTF-8 text file"):
        load_maneuver(f)


@pytest.mark.parametrize("duration, words", [(1e5, "longer than the maximum 300"),
                                             (1e-4, "shorter than one control step")])
def test_duration_bounds(tmp_path, duration, words):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    f = tmp_path / "m.toml"
    f.write_text(f'surface = "dry"\nspeed_kph = 50.0\nduration_s = {duration!r}\n'
                 '[steering]\nkind = "step"\namplitude_deg = 10.0\n')
    with pytest.raises(ManeuverError, match=words):
        load_maneuver(f)


def test_kind_not_a_string(tmp_path):
    from experiments.sim.maneuvers import ManeuverError, load_maneuver

    f = tmp_path / "m.toml"
    f.write_text('surface = "dry"\nspeed_kph = 50.0\nduration_s = 1.0\n[steering]\nkind = []\n')
    with pytest.raises(ManeuverError, match="unknown kind"):
        load_maneuver(f)


def test_speed_profile_table(tmp_path):
    st = '[steering]\nkind = "table"\nt = [0.0, 6.0]\ndeg = [0.0, 0.0]\n'
    m = load_maneuver(write(tmp_path, BASE + st + "[speed]\nt = [1.0, 3.0]\nkph = [80.0, 60.0]\n"))
    assert m.speed_target(0.0) == pytest.approx(80.0 / 3.6)
    assert m.speed_target(2.0) == pytest.approx(70.0 / 3.6)
    assert m.speed_target(9.0) == pytest.approx(60.0 / 3.6)
    t, v = m.speed_table()
    np.testing.assert_allclose(v, [80.0 / 3.6, 60.0 / 3.6])
    plain = load_maneuver(write(tmp_path, BASE + st, "p.toml"))
    assert plain.speed_target(3.0) == plain.speed and plain.speed_table()[1][0] == plain.speed
    for bad, msg in (("t = [1.0, 1.0]\nkph = [1.0, 2.0]", "speed.t"),
                     ("t = [1.0, 2.0]\nkph = [1.0]", "lengths differ"),
                     ("t = [1.0]\nkph = [-1.0]", "speed.kph"),
                     ("t = [1.0]", "speed.kph: missing"),
                     ("t = [1.0]\nkph = [1.0]\nv = 2", "unknown")):
        with pytest.raises(ManeuverError, match=msg):
            load_maneuver(write(tmp_path, BASE + st + "[speed]\n" + bad + "\n", "b.toml"))


@pytest.mark.parametrize("name", ["lane_change_dry", "lane_change_wet", "lane_change_snow"])
def test_lane_changes_move_the_desired_path_one_lane(name):
    """A lane change ends one lane (about 3.5 m) to the side: the nominal Eq 4/5 yaw rate of
    the steering profile, integrated at the initial speed (the former dry file: 15.9 m)."""
    from vsc import params as vp
    from vsc.reference import ReferenceGenerator

    m = load_maneuver(name)
    b = vp.load_all()
    g = ReferenceGenerator(b["reference"], b["desired_speed"], vp.load(vp.NominalVehicle),
                           v0=m.speed, adapt=False)
    psi = y = 0.0
    dt = 1e-3
    mu = float(np.mean(m.mu_per_wheel()))
    for k in range(int(m.duration_s / dt)):
        r = g.step(float(m.road_wheel_angle(k * dt)), m.speed, mu, 0.0, 0.0, 0.0)[0]
        psi += r * dt
        y += m.speed * math.sin(psi) * dt
    assert abs(psi) < 0.02  # heading back to straight (within the reference's saturation)
    assert 3.0 < y < 4.2
