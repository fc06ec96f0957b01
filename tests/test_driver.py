"""Driver models: PID speed driver (Eq 10), look-ahead path driver with delay (Eq 11-13)."""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
import pytest
from numba import njit

from plant.driver import (
    PathDriver,
    PathDriverParams,
    SpeedDriver,
    SpeedDriverParams,
    _check_dt,
    load_driver,
    path_driver_kernel,
    py_hypot,
    py_square,
    speed_driver_kernel,
)
from plant.params import ParameterError, data_path
from plant.state import MI, N_CMD
from plant.vehicle import Vehicle

# --------------------------------------------------------------------------- references
# The pure-Python drivers as they were before the compiled kernels (commit 530e99d), verbatim
# but for the class names: the kernels must give bit for bit what they gave.


class RefSpeedDriver:
    """Eq 10 PID speed driver: ``update(v_des, v) -> (accelerator, brake)``, each in [0, 1]."""

    def __init__(self, params: SpeedDriverParams | None = None, dt: float = 1e-3) -> None:
        self.params = load_driver()[0] if params is None else params
        self.dt = _check_dt(dt)
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._e_prev: float | None = None
        self._de = 0.0

    def update(self, v_des: float, v: float) -> tuple[float, float]:
        p = self.params
        e = float(v_des) - float(v)
        if self._e_prev is not None:
            raw = (e - self._e_prev) / self.dt
            a = self.dt / (p.tau_d + self.dt)
            self._de += a * (raw - self._de)
        self._e_prev = e
        u_try = p.kp * e + p.ki * (self._integral + e * self.dt) + p.kd * self._de  # Eq 10
        # anti-windup: integrate unless saturated and the error pushes further out
        if not ((u_try >= 1.0 and e > 0.0) or (u_try <= -1.0 and e < 0.0)):
            self._integral += e * self.dt
        u = p.kp * e + p.ki * self._integral + p.kd * self._de
        return min(max(u, 0.0), 1.0), min(max(-u, 0.0), 1.0)


class RefPathDriver:
    """Eq 11-13 look-ahead path driver. ``update(x, y, psi, vx, vy) -> delta_sw`` [rad]."""

    def __init__(self, path_x: np.ndarray, path_y: np.ndarray,
                 params: PathDriverParams | None = None, dt: float = 1e-3,
                 steering_ratio: float = 18.0, look_ahead: float | None = None,
                 delay: float | None = None) -> None:
        p = load_driver()[1] if params is None else params
        if look_ahead is not None:
            if not look_ahead > 0:
                raise ValueError(f"driver: look_ahead must be > 0, got {look_ahead!r}")
            p = dataclasses.replace(p, look_ahead=float(look_ahead))
        if delay is not None:
            if not delay >= 0:
                raise ValueError(f"driver: delay must be >= 0, got {delay!r}")
            p = dataclasses.replace(p, tau=float(delay))
        self.params = p
        self.dt = _check_dt(dt)
        self.ratio = float(steering_ratio)
        px = np.asarray(path_x, dtype=np.float64).ravel()
        py = np.asarray(path_y, dtype=np.float64).ravel()
        if px.shape != py.shape or px.size < 2:
            raise ValueError("driver: path needs x and y of the same length >= 2")
        if not (np.all(np.isfinite(px)) and np.all(np.isfinite(py))):
            raise ValueError("driver: path has non-finite points")
        seg = np.hypot(np.diff(px), np.diff(py))
        if np.any(seg <= 0):
            raise ValueError("driver: path has repeated consecutive points")
        self._px, self._py, self._seg = px, py, seg
        self._nd = int(round(p.tau / self.dt))
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0
        self._e_prev: float | None = None
        self._de = 0.0
        self._hint = 0
        self._fifo: deque[float] = deque([0.0] * self._nd)
        self.last_error = 0.0

    def preview_point(self, x: float, y: float, psi: float, vx: float, vy: float
                      ) -> tuple[float, float]:
        """Eq 11-12: position ``L_look`` ahead along the velocity vector (earth frame)."""
        v = math.hypot(vx, vy)
        L = self.params.look_ahead
        if v < 1e-3:  # at rest: look along the heading
            return x + L * math.cos(psi), y + L * math.sin(psi)
        k = L / v
        xs = x + (vx * math.cos(psi) - vy * math.sin(psi)) * k  # Eq 11
        ys = y + (vx * math.sin(psi) + vy * math.cos(psi)) * k  # Eq 12
        return xs, ys

    def lateral_error(self, xs: float, ys: float) -> float:
        """Signed offset of the path from point (xs, ys): + when the path is to the left
        of the path's direction at the nearest point (i.e. the driver must steer left)."""
        px, py, seg = self._px, self._py, self._seg
        n = seg.size
        best = math.inf
        best_e = 0.0
        best_i = self._hint
        # search forward from the hint (paths are followed forwards); window keeps it O(1)
        lo = max(0, self._hint - 2)
        hi = n if self._hint == 0 else min(n, self._hint + 200)
        for i in range(lo, hi):
            dx, dy = px[i + 1] - px[i], py[i + 1] - py[i]
            u = ((xs - px[i]) * dx + (ys - py[i]) * dy) / (seg[i] * seg[i])
            u = min(max(u, 0.0), 1.0)
            cx, cy = px[i] + u * dx, py[i] + u * dy
            d2 = (xs - cx) ** 2 + (ys - cy) ** 2
            if d2 < best:
                best = d2
                best_i = i
                # left normal of the segment is (-dy, dx)/seg; error = (c - p*) . n
                best_e = ((cx - xs) * (-dy) + (cy - ys) * dx) / seg[i]
        self._hint = best_i
        return best_e

    def update(self, x: float, y: float, psi: float, vx: float, vy: float) -> float:
        p = self.params
        xs, ys = self.preview_point(x, y, psi, vx, vy)
        e = self.lateral_error(xs, ys)  # Eq 13 (signed)
        self.last_error = e
        if self._e_prev is not None:
            raw = (e - self._e_prev) / self.dt
            a = self.dt / (p.tau_d + self.dt)
            self._de += a * (raw - self._de)
        self._e_prev = e
        self._integral += e * self.dt
        delta = p.kp * e + p.ki * self._integral + p.kd * self._de  # road-wheel angle
        sw = delta * self.ratio
        sw = min(max(sw, -p.delta_sw_max), p.delta_sw_max)
        if self._nd > 0:  # Eq 13: e^{-tau s}
            self._fifo.append(sw)
            sw = self._fifo.popleft()
        return sw


def test_speed_driver_picks_the_pedal_by_the_sign() -> None:
    d = SpeedDriver()
    acc, brk = d.update(20.0, 15.0)
    assert acc > 0 and brk == 0
    d.reset()
    acc, brk = d.update(15.0, 20.0)
    assert acc == 0 and brk > 0
    # saturation and anti-windup: a long saturated error does not wind the integral up
    d.reset()
    for _ in range(20000):
        d.update(40.0, 0.0)
    acc, _ = d.update(10.0, 10.0)
    assert acc < 0.2
    # deterministic, reset restores the initial state
    d.reset()
    a = [d.update(20.0, 19.0 + 0.001 * k) for k in range(100)]
    d.reset()
    b = [d.update(20.0, 19.0 + 0.001 * k) for k in range(100)]
    assert a == b


def test_path_driver_preview_and_error_sign() -> None:
    px = np.array([0.0, 1000.0])
    d = PathDriver(px, np.array([2.0, 2.0]), delay=0.0)
    # Eq 11-12: heading along x at 20 m/s -> preview L_look ahead
    xs, ys = d.preview_point(0.0, 0.0, 0.0, 20.0, 0.0)
    assert xs == pytest.approx(d.params.look_ahead) and ys == pytest.approx(0.0)
    xs, ys = d.preview_point(0.0, 0.0, math.pi / 2, 20.0, 0.0)
    assert xs == pytest.approx(0.0, abs=1e-12) and ys == pytest.approx(d.params.look_ahead)
    # the path lies 2 m to the left: positive error, steer left
    assert d.lateral_error(15.0, 0.0) == pytest.approx(2.0)
    assert d.update(0.0, 0.0, 0.0, 20.0, 0.0) > 0
    d2 = PathDriver(px, np.array([-2.0, -2.0]), delay=0.0)
    assert d2.update(0.0, 0.0, 0.0, 20.0, 0.0) < 0


def test_path_driver_delay_is_a_transport_delay() -> None:
    px, py = np.array([0.0, 1000.0]), np.array([2.0, 2.0])
    d0 = PathDriver(px, py, delay=0.0)
    d1 = PathDriver(px, py, delay=0.1)
    out0 = [d0.update(0.0, 0.0, 0.0, 20.0, 0.0) for _ in range(300)]
    out1 = [d1.update(0.0, 0.0, 0.0, 20.0, 0.0) for _ in range(300)]
    assert out1[:100] == [0.0] * 100
    assert out1[100:] == pytest.approx(out0[:200])


def test_path_driver_follows_an_offset_line_closed_loop() -> None:
    v = Vehicle(powertrain="ideal")
    v.reset(speed=20.0)
    px = np.linspace(0.0, 400.0, 81)
    d = PathDriver(px, np.full(px.size, 3.0))
    sd = SpeedDriver()
    cmd = np.zeros(N_CMD)
    m = v.reset(speed=20.0).values
    ys = []
    for _ in range(10000):
        cmd[0] = d.update(m[MI["x"]], m[MI["y"]], m[MI["psi"]], m[MI["vx"]], m[MI["vy"]])
        acc, brk = sd.update(20.0, m[MI["vx"]])
        cmd[10:12] = 800.0 * acc  # rear wheels (ideal drive)
        cmd[3:7] = 1500.0 * brk
        m = v.step_array(cmd)
        ys.append(m[MI["y"]])
    ys = np.array(ys)
    assert np.all(np.isfinite(ys))
    assert abs(ys[-1] - 3.0) < 0.2
    assert ys.max() < 4.0  # no large overshoot
    assert abs(m[MI["vx"]] - 20.0) < 0.5


def test_driver_parameters_load_and_fail_clearly(tmp_path) -> None:
    sp, pp = load_driver()
    assert sp.kp > 0 and pp.look_ahead > 0
    bad = tmp_path / "vehicle.toml"
    bad.write_text(data_path("vehicle.toml").read_text().replace("look_ahead = 15.0",
                                                                 "look_ahead = -1.0"))
    with pytest.raises(ParameterError, match=r"\[path_driver\]\.look_ahead: must be > 0"):
        load_driver(bad)
    with pytest.raises(ValueError, match="repeated"):
        PathDriver(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.int64)


def _speed_inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Maneuver-like speed targets and speeds: steps, ramps, long saturated stretches (the
    anti-windup branch), exact zero errors and noise."""
    v_des = np.repeat(rng.choice([0.0, 5.0, 20.0, 27.8, 40.0], size=n // 500 + 1), 500)[:n]
    v_des = v_des + np.where(rng.random(n) < 0.3, rng.normal(0, 3.0, n), 0.0)
    v = np.cumsum(rng.normal(0, 0.05, n)) + 15.0
    same = rng.random(n) < 0.02
    v[same] = v_des[same]  # e = 0 exactly
    return v_des, v


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_speed_driver_kernel_is_bit_identical_to_the_python_driver(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sp = load_driver()[0]
    params = [sp, dataclasses.replace(sp, kp=0.5, ki=2.0, kd=0.05, tau_d=0.02)]
    n = 20000
    v_des, v = _speed_inputs(rng, n)
    for prm in params:
        for dt in (1e-3, 0.01):
            ref, new = RefSpeedDriver(prm, dt), SpeedDriver(prm, dt)
            out_ref = np.array([ref.update(a, b) for a, b in zip(v_des, v, strict=True)])
            out_new = np.array([new.update(a, b) for a, b in zip(v_des, v, strict=True)])
            np.testing.assert_array_equal(_bits(out_new), _bits(out_ref))
            assert np.any(out_ref[:, 0] == 1.0) and np.any(out_ref[:, 1] == 1.0)  # saturated
            assert np.any((out_ref[:, 0] > 0) & (out_ref[:, 0] < 1))
            x = new.x
            assert (x[0], x[1], x[2]) == (ref._integral, ref._e_prev, ref._de)
            new.reset()
            ref.reset()
            assert np.all(new.x == 0.0)
            assert new.update(v_des[5], v[5]) == ref.update(v_des[5], v[5])


def test_speed_driver_arrays_are_live() -> None:
    d = SpeedDriver()
    sp = d.params
    np.testing.assert_array_equal(d.p, [sp.kp, sp.ki, sp.kd, sp.tau_d])
    d.update(20.0, 10.0)
    x1 = d.x.copy()
    # a compiled loop stepping the same arrays continues the driver's own sequence
    a = speed_driver_kernel(d.p, d.x, 20.0, 10.5, d.dt)
    d.x[:] = x1
    assert d.update(20.0, 10.5) == a
    assert d.x[3] == 1.0 and d.x[1] == 9.5


def _path(kind: str) -> tuple[np.ndarray, np.ndarray]:
    if kind == "line":
        return np.array([0.0, 1000.0]), np.array([2.0, 2.0])
    if kind == "lane_change":  # ISO double lane change like, dense points (the hint window)
        x = np.linspace(0.0, 400.0, 2001)
        y = 3.5 / (1 + np.exp(-(x - 60.0) / 4.0)) - 3.5 / (1 + np.exp(-(x - 130.0) / 4.0))
        return x, y
    th = np.linspace(0.0, 1.5 * np.pi, 600)  # a circle of 40 m, then back the other way
    return 40.0 * np.sin(th), 40.0 * (1.0 - np.cos(th))


@pytest.mark.parametrize("kind", ["line", "lane_change", "circle"])
@pytest.mark.parametrize("delay", [0.0, 0.001, 0.2])
def test_path_driver_kernel_is_bit_identical_to_the_python_driver(kind: str, delay: float) -> None:
    px, py = _path(kind)
    pp = load_driver()[1]
    for prm, dt in ((pp, 1e-3), (dataclasses.replace(pp, delta_sw_max=0.2, ki=0.5), 5e-3)):
        ref = RefPathDriver(px, py, prm, dt=dt, delay=delay)
        new = PathDriver(px, py, prm, dt=dt, delay=delay)
        assert new.p[7] == ref._nd and new.p[7] == round(delay / dt)
        poses = _poses(px, py, 1500, np.random.default_rng(3))
        r = np.array([(ref.update(*q), ref.last_error, ref._hint) for q in poses])
        o = np.array([(new.update(*q), new.last_error, new.x[4]) for q in poses])
        np.testing.assert_array_equal(_bits(o), _bits(r))
        if kind != "line":
            assert np.ptp(r[:, 2]) > 200  # the hint moved along, beyond one window
        if prm.delta_sw_max == 0.2:
            assert np.any(np.abs(r[:, 0]) == 0.2)  # saturated
        # reset restores the initial state, the FIFO included
        ref.reset()
        new.reset()
        assert new.last_error == 0.0 and new.x[4] == 0.0
        r2 = [ref.update(*q) for q in poses[:300]]
        o2 = [new.update(*q) for q in poses[:300]]
        assert r2 == o2
        if ref._nd > 1:
            assert o2[:ref._nd] == [0.0] * ref._nd
        # preview_point and lateral_error (which moves the hint) agree too
        for q in poses[::97]:
            xs, ys = ref.preview_point(*q)
            assert new.preview_point(*q) == (xs, ys)
            assert new.lateral_error(xs, ys) == ref.lateral_error(xs, ys)
            assert new.x[4] == ref._hint


def _poses(px: np.ndarray, py: np.ndarray, n: int, rng: np.random.Generator) -> list:
    """Poses that run along the path (so the hint window slides), off it to both sides, at rest
    and backwards, with a jump ahead beyond the window now and then."""
    t = np.clip(np.cumsum(rng.uniform(0.0, 2.0 * px.size / n, n)), 0, px.size - 1.001)
    t[n // 2: n // 2 + 50] = t[n // 2] - np.linspace(0, 3, 50)  # back up a little
    t = np.clip(t, 0.0, px.size - 1.001)
    i = t.astype(int)
    f = t - i
    x = px[i] + f * (px[i + 1] - px[i])
    y = py[i] + f * (py[i + 1] - py[i])
    hd = np.arctan2(py[i + 1] - py[i], px[i + 1] - px[i])
    off = rng.normal(0.0, 1.5, n)
    out = []
    for k in range(n):
        psi = hd[k] + rng.normal(0, 0.05)
        vx = 0.0 if k < 10 or k % 501 == 0 else rng.uniform(5.0, 30.0)
        vy = 0.0 if k % 3 == 0 else rng.normal(0, 0.5)
        out.append((x[k] - off[k] * math.sin(hd[k]), y[k] + off[k] * math.cos(hd[k]), psi, vx, vy))
    return out


def test_path_driver_arrays_are_live_and_fifo_is_a_ring() -> None:
    px, py = _path("lane_change")
    d = PathDriver(px, py, delay=0.005)
    assert d.path.shape == (3, px.size)
    np.testing.assert_array_equal(d.path[0], px)
    np.testing.assert_array_equal(d.path[2, :-1], np.hypot(np.diff(px), np.diff(py)))
    assert d.path[2, -1] == 0.0
    assert d.fifo.shape == (5,) and d.p[7] == 5.0
    outs = [d.update(0.0, 0.0, 0.0, 20.0, 0.0) for _ in range(12)]
    assert outs[:5] == [0.0] * 5 and outs[5] != 0.0
    assert d.x[5] == 12 % 5  # head
    # one kernel call on the live arrays is one update
    state = (d.x.copy(), d.fifo.copy())
    a = path_driver_kernel(d.p, d.x, d.path, d.fifo, 1.0, 0.1, 0.01, 20.0, 0.2, d.dt)
    d.x[:], d.fifo[:] = state
    assert d.update(1.0, 0.1, 0.01, 20.0, 0.2) == a


@njit(cache=False)
def _drive_compiled(sp, sx, pp, px_, path, fifo, v_des, v, poses, dt):
    n = v.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        out[k, 0], out[k, 1] = speed_driver_kernel(sp, sx, v_des[k], v[k], dt)
        out[k, 2] = path_driver_kernel(pp, px_, path, fifo, poses[k, 0], poses[k, 1],
                                       poses[k, 2], poses[k, 3], poses[k, 4], dt)
    return out


def test_driver_kernels_run_inside_a_compiled_loop() -> None:
    rng = np.random.default_rng(5)
    v_des, v = _speed_inputs(rng, 3000)
    px, py = _path("lane_change")
    poses = np.array(_poses(px, py, 3000, rng))
    sd, pd = SpeedDriver(), PathDriver(px, py, delay=0.05)
    got = _drive_compiled(sd.p, sd.x, pd.p, pd.x, pd.path, pd.fifo, v_des, v, poses, 1e-3)
    rs, rp = RefSpeedDriver(), RefPathDriver(px, py, delay=0.05)
    want = np.array([(*rs.update(a, b), rp.update(*q))
                     for a, b, q in zip(v_des, v, poses, strict=True)])
    np.testing.assert_array_equal(_bits(got), _bits(want))



def _vertex_wedge_points(rng: np.random.Generator, n_pts: int = 1500
                         ) -> tuple[np.ndarray, np.ndarray, list]:
    """A zig-zag path with points in the outer wedge of its vertices, where both neighbouring
    segments clip to the vertex: their distances differ by rounding only, so which segment
    wins (and the error with its normal) rests on the last bit of Python's ``** 2``."""
    ang = np.cumsum(rng.choice([-1.0, 1.0], n_pts) * rng.uniform(0.3, 1.2, n_pts))
    step = rng.uniform(0.05, 0.3, n_pts)
    px = np.concatenate([[0.0], np.cumsum(step * np.cos(ang))])
    py = np.concatenate([[0.0], np.cumsum(step * np.sin(ang))])
    px -= px.mean()
    py -= py.mean()
    pts = []
    for i in range(1, n_pts):
        d_in = np.array([px[i] - px[i - 1], py[i] - py[i - 1]])
        d_out = np.array([px[i + 1] - px[i], py[i + 1] - py[i]])
        bis = d_in / np.linalg.norm(d_in) - d_out / np.linalg.norm(d_out)  # outward bisector
        bis /= np.linalg.norm(bis)
        for r in rng.uniform(0.01, 30.0, 8):
            pts.append((px[i] + r * bis[0], py[i] + r * bis[1]))
    return px, py, pts


def test_path_driver_vertex_near_ties_are_bit_identical() -> None:
    rng = np.random.default_rng(11)
    px, py, pts = _vertex_wedge_points(rng)
    ref, new = RefPathDriver(px, py), PathDriver(px, py)
    a = [(ref.lateral_error(*q), ref._hint) for q in pts]
    b = [(new.lateral_error(*q), new.x[4]) for q in pts]
    assert a == b
    assert ref._hint > px.size - 10


@njit(cache=False)
def _square_and_hypot(a, b, out):
    for i in range(a.shape[0]):  # as the loop will call them: inside another compiled function
        out[i, 0] = py_square(a[i])
        out[i, 1] = py_hypot(a[i], b[i])
        out[i, 2] = math.pow(a[i], 2.0)  # numba's own, folded into a * a


def test_python_square_and_hypot_are_bit_identical() -> None:
    """``x ** 2`` is C's pow (not x * x: about 1 in 1000 differ) and math.hypot is CPython's
    vector_norm (not C's hypot); the kernels restate both."""
    rng = np.random.default_rng(2)
    n = 200000
    a = rng.uniform(-40, 40, n) * 10.0 ** rng.integers(-9, 9, n)
    b = rng.normal(0, 1, n) * 10.0 ** rng.integers(-9, 9, n)
    a[:8] = [0.0, -0.0, 5e-324, -3e-310, 1e-300, math.inf, 1.0, 3.0]
    b[:8] = [0.0, 2.0, 7e-320, 1e-309, -1e-305, 1.0, math.nan, -4.0]
    out = np.empty((n, 3))
    _square_and_hypot(a, b, out)
    sq = np.array([float(x) ** 2 for x in a])
    hy = np.array([math.hypot(x, y) for x, y in zip(a, b, strict=True)])
    np.testing.assert_array_equal(_bits(out[:, 0]), _bits(sq))
    np.testing.assert_array_equal(_bits(out[:, 1]), _bits(hy))
    assert np.sum(out[:, 2] != sq) > 20  # the trap the restatement avoids
    assert np.sum(np.array([math.sqrt(x * x + y * y) for x, y in zip(a[8:], b[8:], strict=True)])
                  != hy[8:]) > 1000
    assert py_hypot(3.0, 4.0) == 5.0 and py_square(-3.0) == 9.0  # from Python too


def _pow_decided_ties(n_cases: int = 12) -> list:
    """Point and two segments tangent to one circle around it, where ``** 2`` (C's pow) and
    ``x * x`` disagree on which segment is nearer (about 1 draw in 3000)."""
    rng = np.random.default_rng(21)
    cases = []
    while len(cases) < n_cases:
        xs, ys = rng.uniform(-1, 1, 2)
        r = rng.uniform(0.5, 3.0)
        segs = []
        for th in rng.uniform(0, 2 * np.pi, 2):
            tx, ty = xs + r * math.cos(th), ys + r * math.sin(th)
            ex, ey = -math.sin(th), math.cos(th)
            segs.append(np.array([[tx - 2 * ex, ty - 2 * ey], [tx + 2 * ex, ty + 2 * ey]]))
        d = []
        for sg in segs:
            (x0, y0), (x1, y1) = sg
            dx, dy = x1 - x0, y1 - y0
            seg = float(np.hypot(dx, dy))
            u = min(max(((xs - x0) * dx + (ys - y0) * dy) / (seg * seg), 0.0), 1.0)
            ax, ay = xs - (x0 + u * dx), ys - (y0 + u * dy)
            d.append((ax ** 2 + ay ** 2, ax * ax + ay * ay))
        if (d[1][0] < d[0][0]) != (d[1][1] < d[0][1]):
            cases.append((xs, ys, segs))
    return cases


# Three draws (of ~700000) where x * x puts A nearer and ** 2 puts B nearer, strictly: the
# kernel's rounding margin on its x * x screen is what lets B be compared with pow at all.
_STRICT_POW_TIES = (
    (-0.9567680140760875, 0.6976740457918107,
     ((-0.6568330049019357, 4.130781947997933, -4.103976521498849, 2.101693094353553),
      (-1.910382460686849, -2.613943438932788, 1.862253116118488, -1.2845748652773623))),
    (0.7536374920087421, -0.9360773591058857,
     ((0.5066386124162464, 1.2173023447876035, -0.6045802109942066, -2.6252479446033226),
      (-0.7118310684687312, -2.53309160259667, 2.919661018169681, -0.8561106174085278))),
    (0.8249400432552556, 0.7621642451094026,
     ((1.2986839730691127, 2.913178730073251, -1.118927199476665, -0.27353685472276723),
      (-0.6747621002214242, 2.375294774983293, 0.5711213232602764, -1.4257280472441027))),
)


def test_path_driver_ties_decided_by_pythons_square_are_bit_identical() -> None:
    """The kernel's screen of segments by x * x must not change which segment Python picks."""
    picked = set()
    strict = [(xs, ys, [np.array(s).reshape(2, 2) for s in sg]) for xs, ys, sg in _STRICT_POW_TIES]
    for xs, ys, (a, b) in _pow_decided_ties() + strict:
        # A, then out to a circle of 100 m, around it in steps of at most 60 deg, back in to
        # B: no other segment comes near (the hint check below says so)
        th0, th1 = (math.atan2(q[1] - ys, q[0] - xs) for q in (a[1], b[0]))
        arc = np.linspace(th0, th0 + (th1 - th0) % (2 * np.pi), 8)
        ring = np.column_stack([xs + 100.0 * np.cos(arc), ys + 100.0 * np.sin(arc)])
        pts = np.vstack([a, ring, b])
        ref, new = RefPathDriver(pts[:, 0], pts[:, 1]), PathDriver(pts[:, 0], pts[:, 1])
        e_ref = ref.lateral_error(xs, ys)
        assert new.lateral_error(xs, ys) == e_ref
        assert new.x[4] == ref._hint and ref._hint in (0, pts.shape[0] - 2)
        picked.add(ref._hint != 0)
    assert picked == {False, True}
