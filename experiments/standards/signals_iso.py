"""Pure evaluation functions of the ISO procedures (issue 16) on arrays: no simulation here.

- ISO 4138 (steady-state circular driving): the understeer angle and its gradient against
  lateral acceleration, the sideslip gradient, the maximum steady lateral acceleration;
- ISO 3888-2 (obstacle avoidance): the cone course for a vehicle width, the body rectangle
  from the CG track, the cones the body touches;
- ISO 7975 (braking in a turn): values at a time after brake onset, the signed lateral
  deviation from a reference path, the stopping distance, the mean deceleration.

SI units and ISO 8855 axes (x forward, y left, yaw positive turning left) throughout; the
tests (``tests/test_standards_iso.py``) check each function on signals with closed-form answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from experiments.standards.procedure import StandardError

__all__ = [
    "ConeCourse", "body_corners", "cones_hit", "iso3888_2_course", "lateral_deviation",
    "linear_gradient", "max_steady", "mean_deceleration", "stopping_distance",
    "understeer_angle", "value_at", "circle_path", "series",
]

G = 9.81  # m/s^2: deg/g conversions (plant/data/vehicle.toml [chassis] g)


# --------------------------------------------------------------------------------- ISO 4138
def understeer_angle(delta_sw: np.ndarray, curvature: np.ndarray, ratio: float,
                     wheelbase: float) -> np.ndarray:
    """Road-wheel steer minus the Ackermann angle, ``delta_sw / i_s - L kappa`` [rad].

    ISO 4138 / ISO 8855: the understeer gradient is the slope of this angle against lateral
    acceleration. ``curvature`` is the path curvature 1/R [1/m] (the nominal 1/R of a
    constant-radius test, or the measured ``r / v`` where the driver does not hold the radius
    exactly); with a linear bicycle model (Gillespie Eq 6-15) ``delta = L/R + K a_y``."""
    return np.asarray(delta_sw, float) / ratio - wheelbase * np.asarray(curvature, float)


def linear_gradient(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """Least-squares line ``y = slope x + intercept`` over the samples with ``lo <= x <= hi``:
    ``(slope, intercept)``. StandardError when fewer than 3 samples or no spread in x."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    m = (x >= lo) & (x <= hi) & np.isfinite(x) & np.isfinite(y)
    if m.sum() < 3 or np.ptp(x[m]) <= 0.0:
        raise StandardError(f"linear fit: fewer than 3 samples with {lo:g} <= x <= {hi:g}")
    slope, intercept = np.polyfit(x[m], y[m], 1)
    return float(slope), float(intercept)


def max_steady(t: np.ndarray, sig: np.ndarray, window_s: float) -> float:
    """Largest moving average of ``sig`` over ``window_s`` (quasi-steady maximum, e.g. the
    maximum lateral acceleration of ISO 4138 without the transient peaks)."""
    t = np.asarray(t, float)
    s = np.asarray(sig, float)
    if len(t) < 2:
        raise StandardError("max_steady: fewer than 2 samples")
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(window_s / dt)))
    if n >= len(s):
        return float(np.mean(s))
    c = np.cumsum(np.insert(s, 0, 0.0))
    return float(np.max((c[n:] - c[:-n]) / n))


# --------------------------------------------------------------------------------- ISO 3888-2
@dataclass(frozen=True)
class ConeCourse:
    """The cone lines of a course: ``lines[k] = (x0, x1, y)``, the boundary at lateral position
    ``y`` from ``x0`` to ``x1``; ``side[k]`` +1 for a left boundary, -1 for a right one;
    ``path`` the lane centres (x, y) the driver follows; ``cones`` (n, 2) the cone positions
    and ``cone_line`` the line of each cone."""

    lines: tuple[tuple[float, float, float], ...]
    side: tuple[int, ...]
    path_x: np.ndarray
    path_y: np.ndarray
    cones: np.ndarray
    cone_line: np.ndarray
    length: float


def iso3888_2_course(width: float, *, x0: float = 0.0, lengths: tuple[float, ...] = (
        12.0, 13.5, 11.0, 12.5, 12.0), offset: float = 1.0, cone_spacing: float = 3.0,
        lane1: tuple[float, float] = (1.1, 0.25), lane3: tuple[float, float] = (1.0, 1.0),
        lane5: tuple[float, float] = (1.3, 0.25), lane5_min: float = 3.0) -> ConeCourse:
    """ISO 3888-2:2011 Table 1 course for a vehicle of body width ``width`` [m], entry gate at
    ``x = x0``, entry lane centred on ``y = 0``, the lane change to the left.

    Section widths ``a W + b`` (Table 1): lane 1 (entry) ``1.1 W + 0.25``, lane 3 (side lane)
    ``W + 1``, lane 5 (exit) ``1.3 W + 0.25`` but at least 3 m; sections 2 and 4 have no cones.
    The side lane's right line is ``offset`` (1 m) to the left of lane 1's left line (Figure 1);
    lane 5 shares lane 1's right line. Cones: both ends of every line and at most
    ``cone_spacing`` apart between them (chosen: the standard's Figure 3 cone points are not
    reproduced; a body between two cones 3 m apart touches the line anyway on this course)."""
    if not width > 0:
        raise StandardError(f"vehicle width must be > 0 m, got {width!r}")
    if len(lengths) != 5 or min(lengths) <= 0:
        raise StandardError("course: five section lengths > 0 expected")
    w1 = lane1[0] * width + lane1[1]
    w3 = lane3[0] * width + lane3[1]
    w5 = max(lane5[0] * width + lane5[1], lane5_min)
    e = np.cumsum((x0,) + tuple(lengths))  # section edges x0 .. x5
    y3_lo = w1 / 2 + offset
    y3 = y3_lo + w3 / 2
    y5 = -w1 / 2 + w5 / 2
    lines = ((e[0], e[1], -w1 / 2), (e[0], e[1], w1 / 2),
             (e[2], e[3], y3_lo), (e[2], e[3], y3_lo + w3),
             (e[4], e[5], -w1 / 2), (e[4], e[5], -w1 / 2 + w5))
    side = (-1, 1, -1, 1, -1, 1)
    cones, which = [], []
    for k, (a, b, y) in enumerate(lines):
        n = max(1, math.ceil((b - a) / cone_spacing))
        for xc in np.linspace(a, b, n + 1):
            cones.append((xc, y))
            which.append(k)
    # lane centres: straight in the coned sections, joined across sections 2 and 4 by
    # half-cosine S-curves (zero heading at both ends, so a car following the path exactly
    # enters each coned lane straight), sampled every 0.5 m
    px_l, py_l = [e[0]], [0.0]
    for (xa, xb, ya, yb) in ((e[1], e[2], 0.0, y3), (e[3], e[4], y3, y5)):
        s_ = np.linspace(0.0, 1.0, max(2, int(math.ceil((xb - xa) / 0.5))) + 1)
        px_l += list(xa + (xb - xa) * s_)
        py_l += list(ya + (yb - ya) * (1 - np.cos(math.pi * s_)) / 2)
    px_l.append(e[5])
    py_l.append(y5)
    px, py = np.array(px_l), np.array(py_l)
    return ConeCourse(tuple((float(a), float(b), float(y)) for a, b, y in lines), side, px, py,
                      np.array(cones, float), np.array(which, int), float(e[5] - e[0]))


def body_corners(x: np.ndarray, y: np.ndarray, psi: np.ndarray, front: float, rear: float,
                 width: float) -> np.ndarray:
    """Earth-frame corners of the body rectangle, shape (n, 4, 2): front-left, front-right,
    rear-right, rear-left; ``front``/``rear`` the CG-to-bumper distances [m]."""
    x, y, psi = (np.atleast_1d(np.asarray(v, float)) for v in (x, y, psi))
    c, s = np.cos(psi), np.sin(psi)
    local = np.array([(front, width / 2), (front, -width / 2), (-rear, -width / 2),
                      (-rear, width / 2)])
    out = np.empty((len(x), 4, 2))
    for k, (u, v) in enumerate(local):
        out[:, k, 0] = x + u * c - v * s
        out[:, k, 1] = y + u * s + v * c
    return out


def cones_hit(x: np.ndarray, y: np.ndarray, psi: np.ndarray, cones: np.ndarray, *,
              front: float, rear: float, width: float, cone_radius: float = 0.0) -> np.ndarray:
    """Which cones the body rectangle touches at any sample: a bool per cone.

    A cone (a point, or a disc of ``cone_radius``, approximated by growing the rectangle by
    the radius) is hit when at some sample it lies inside the body rectangle whose corners
    :func:`body_corners` gives (the cone in body coordinates within ``[-rear, front]`` by
    ``[-width/2, width/2]``)."""
    x, y, psi = (np.asarray(v, float) for v in (x, y, psi))
    cones = np.asarray(cones, float).reshape(-1, 2)
    hit = np.zeros(len(cones), bool)
    c, s = np.cos(psi), np.sin(psi)
    for k, (cx, cy) in enumerate(cones):
        dx, dy = cx - x, cy - y
        u = dx * c + dy * s
        v = -dx * s + dy * c
        inside = ((u <= front + cone_radius) & (u >= -rear - cone_radius)
                  & (np.abs(v) <= width / 2 + cone_radius))
        hit[k] = bool(np.any(inside))
    return hit


# --------------------------------------------------------------------------------- ISO 7975
def value_at(t: np.ndarray, sig: np.ndarray, tq: float) -> float:
    """``sig`` linearly interpolated at time ``tq``; StandardError outside the record."""
    t = np.asarray(t, float)
    if not (t[0] <= tq <= t[-1]):
        raise StandardError(f"time {tq:g} s is outside the run ({t[0]:g}..{t[-1]:g} s)")
    return float(np.interp(tq, t, np.asarray(sig, float)))


def lateral_deviation(px: float, py: float, ref_x: np.ndarray, ref_y: np.ndarray) -> float:
    """Signed distance of point (px, py) from the reference polyline (ref_x, ref_y), positive
    when the point is to the left of the reference's direction of travel (inside a left
    turn). Uses the nearest segment."""
    rx = np.asarray(ref_x, float)
    ry = np.asarray(ref_y, float)
    dx, dy = np.diff(rx), np.diff(ry)
    seg2 = dx * dx + dy * dy
    ok = seg2 > 0
    if not ok.any():
        raise StandardError("lateral deviation: the reference path has no length")
    dx, dy, seg2, x0, y0 = dx[ok], dy[ok], seg2[ok], rx[:-1][ok], ry[:-1][ok]
    u = np.clip(((px - x0) * dx + (py - y0) * dy) / seg2, 0.0, 1.0)
    cx, cy = x0 + u * dx, y0 + u * dy
    d2 = (px - cx) ** 2 + (py - cy) ** 2
    i = int(np.argmin(d2))
    cross = dx[i] * (py - cy[i]) - dy[i] * (px - cx[i])
    return float(math.copysign(math.sqrt(d2[i]), cross)) if cross != 0 else 0.0


def stopping_distance(t: np.ndarray, x: np.ndarray, y: np.ndarray, speed: np.ndarray,
                      t_onset: float, v_stop: float = 0.1) -> float:
    """Distance travelled by the CG (arc length of its track) from ``t_onset`` to the first
    sample after it with ``speed < v_stop``; NaN if the vehicle does not stop in the run."""
    t, x, y, v = (np.asarray(a, float) for a in (t, x, y, speed))
    after = t >= t_onset
    if not after.any():
        raise StandardError(f"brake onset {t_onset:g} s is after the run's end")
    i0 = int(np.argmax(after))
    stopped = np.nonzero((v < v_stop) & after)[0]
    if len(stopped) == 0:
        return math.nan
    i1 = int(stopped[0])
    # from the onset itself: the first step interpolated
    x0, y0 = np.interp(t_onset, t, x), np.interp(t_onset, t, y)
    xs = np.concatenate(([x0], x[i0:i1 + 1]))
    ys = np.concatenate(([y0], y[i0:i1 + 1]))
    return float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))


def mean_deceleration(t: np.ndarray, speed: np.ndarray, t0: float, t1: float) -> float:
    """Mean deceleration ``(v(t0) - v(t1)) / (t1 - t0)`` [m/s^2], positive when slowing."""
    if not t1 > t0:
        raise StandardError(f"mean deceleration: t1 {t1:g} s must be after t0 {t0:g} s")
    return (value_at(t, speed, t0) - value_at(t, speed, t1)) / (t1 - t0)


# --------------------------------------------------------------------------------- test files
# (their fields are read by procedure.number / increasing_numbers / unknown_fields)


def circle_path(radius: float, length: float, ds: float = 2.0) -> tuple[list[float], list[float]]:
    """A left-hand circle of ``radius`` tangent to the x axis at the origin (centre (0, R)),
    ``length`` metres of it (several laps if longer than a lap), points ``ds`` apart."""
    n = max(2, int(math.ceil(length / ds)) + 1)
    th = np.arange(n) * (ds / radius)
    # Each lap a little inside the one before (a spiral): with coincident laps the path
    # driver's first nearest-segment search (over the whole path, plant/driver.py) may pick a
    # segment of a later lap (chords of different laps lie up to the sagitta ds^2 / 8R inside
    # the circle at different places), and the driver then runs off the end of the path laps
    # early. The preview point of a car on the circle lies outside it, so with laps farther
    # apart than the sagitta the outermost, first lap is always the nearest. Step: 4 sagittas,
    # at least 2 cm (chosen: far below any path tolerance).
    step = max(0.02, 4.0 * ds * ds / (8.0 * radius))
    rr = radius - step * th / (2 * math.pi)
    return ([round(float(v), 6) for v in rr * np.sin(th)],
            [round(float(v), 6) for v in radius - rr * np.cos(th)])


def series(ts: dict, *names: str, where: str = "run") -> list[np.ndarray]:
    """The named columns of a run as float arrays; StandardError naming a missing one."""
    out = []
    for n in names:
        if n not in ts:
            raise StandardError(f"{where}: time series has no column {n!r}")
        out.append(np.asarray(ts[n], float))
    return out
