"""Driver models: PID speed driver (seed Eq 10) and look-ahead path driver with delay (Eq 11-13).

Both are deterministic objects stepped once per control step (``dt``, 1 ms by default) with
an explicit :meth:`reset`. Open-loop steering and pedal profiles are the maneuver code's.

* :class:`SpeedDriver` - Eq 10: ``u = kp e + ki int(e) + kd de/dt`` with ``e = V_des - V``; the
  accelerator is ``clip(u, 0, 1)`` and the brake ``clip(-u, 0, 1)`` (the sign of the PID output
  picks the pedal, as the seed says). The integral stops while the output is saturated in
  the direction the error pushes (anti-windup); the derivative is filtered (time constant
  ``tau_d``) so a step in V_des does not kick the pedal.
* :class:`PathDriver` - Eq 11-12 predict the position ``L_look`` ahead along the velocity
  vector; Eq 13's error is taken *signed*: the lateral offset of the desired path from the
  predicted point, positive when the path lies to the left (the printed Eq 13 uses the
  unsigned distance, which cannot tell left from right). A PID on it gives the road-wheel
  angle, delayed by ``tau`` (a pure transport delay ``e^{-tau s}``, a FIFO of
  ``round(tau/dt)`` steps); the output is the handwheel angle (times the steering ratio).

Each step is a compiled kernel over the driver's own arrays (:func:`speed_driver_kernel`,
:func:`path_driver_kernel`; layouts in their docstrings and the ``SP_/SX_/PP_/PX_`` index
constants); the classes own the arrays (``p``, ``x``, and the path driver's ``path`` and
``fifo``) and call the kernels, so a compiled loop stepping the same arrays gives the same run.
The kernels give bit for bit what the former pure-Python drivers gave (tests keep those as the
reference), which takes restating Python's ``math.hypot`` and ``** 2`` (:func:`py_hypot`,
:func:`py_square`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from plant.params import ParameterError, data_path, from_table, read_toml


@dataclass(frozen=True)
class SpeedDriverParams:
    kp: float      # pedal per m/s of speed error
    ki: float      # pedal per (m/s * s)
    kd: float      # pedal per m/s^2
    tau_d: float   # derivative filter time constant [s]


@dataclass(frozen=True)
class PathDriverParams:
    look_ahead: float  # L_look [m] (Eq 11-12)
    kp: float          # road-wheel angle per m of lateral error [rad/m]
    ki: float          # [rad/(m s)]
    kd: float          # [rad s/m]
    tau: float         # human response delay [s] (Eq 13's e^{-tau s})
    tau_d: float       # derivative filter time constant [s]
    delta_sw_max: float  # handwheel angle limit [rad]


def load_driver(path: str | FilePath | None = None) -> tuple[SpeedDriverParams, PathDriverParams]:
    """``[speed_driver]`` and ``[path_driver]`` of ``plant/data/vehicle.toml`` (or ``path``)."""
    p = data_path("vehicle.toml") if path is None else FilePath(path)
    doc = read_toml(p)
    out = []
    for name, cls, pos in (("speed_driver", SpeedDriverParams, ("tau_d",)),
                           ("path_driver", PathDriverParams,
                            ("look_ahead", "tau_d", "delta_sw_max"))):
        if name not in doc:
            raise ParameterError(f"{p} [{name}]: missing table")
        nonneg = tuple(f.name for f in dataclasses.fields(cls) if f.name not in pos)
        out.append(from_table(cls, doc[name], f"{p} [{name}]", positive=pos, nonnegative=nonneg))
    return out[0], out[1]  # type: ignore[return-value]


def _check_dt(dt: float) -> float:
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"driver: dt must be > 0, got {dt!r}")
    return float(dt)


# --------------------------------------------------------------------------- Python's arithmetic
# The kernels give bit for bit what the pure-Python drivers gave. Two of Python's operations are
# not what numba compiles them to: ``math.hypot`` (CPython's own correctly rounded vector_norm,
# not C's hypot) and ``x ** 2`` (C's ``pow(x, 2.0)``, which LLVM would fold into ``x * x``; the
# two differ in the last bit for about 1 in 1000 arguments). Both are restated here.

_DBL_MIN = 2.2250738585072014e-308


@njit(cache=True, inline="always")
def _dl_mul(x: float, y: float) -> tuple[float, float]:
    """Dekker's exact product ``x * y = hi + lo`` (CPython's dl_mul, Veltkamp splitting)."""
    t = x * 134217729.0  # 2**27 + 1
    xh = t - (t - x)
    xl = x - xh
    t = y * 134217729.0
    yh = t - (t - y)
    yl = y - yh
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(cache=True)
def py_hypot(a: float, b: float) -> float:
    """Python's ``math.hypot(a, b)`` bit for bit (CPython's vector_norm of two coordinates:
    scaled, squared and summed without loss, one differential correction of the root)."""
    x0 = abs(a)
    x1 = abs(b)
    m = 0.0
    if x0 > m:
        m = x0
    if x1 > m:
        m = x1
    if math.isinf(m):
        return m
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    if m == 0.0:
        return m
    e = math.frexp(m)[1]
    factor = 1.0
    if e < -1023:  # subnormal: to normals first, as CPython does
        x0 /= _DBL_MIN
        x1 /= _DBL_MIN
        m /= _DBL_MIN
        factor = _DBL_MIN
        e = math.frexp(m)[1]
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (x0 * scale, x1 * scale):
        hi, lo = _dl_mul(x, x)
        sm = csum + hi
        frac2 += (csum - sm) + hi
        csum = sm
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _dl_mul(-h, h)
    sm = csum + hi
    frac2 += (csum - sm) + hi
    csum = sm
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return factor * (h / scale)


@intrinsic
def _libm_pow(typingctx, x, y):  # type: ignore[no-untyped-def]
    """C's ``pow`` called as a plain function (``nobuiltin``: LLVM may not fold it)."""
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        mod = builder.module
        fn = mod.globals.get("pow")
        if fn is None:
            fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType(), ir.DoubleType()])
            fn = ir.Function(mod, fnty, "pow")
        fn.attributes.add("nobuiltin")
        return builder.call(fn, args)

    return sig, codegen


@njit(cache=True, inline="always")
def py_square(x: float) -> float:
    """Python's ``x ** 2`` of a float bit for bit: C's ``pow(x, 2.0)`` (not ``x * x``)."""
    return _libm_pow(x, 2.0)


# --------------------------------------------------------------------------- speed driver

# SpeedDriver.p: parameters; SpeedDriver.x: state
SP_KP, SP_KI, SP_KD, SP_TAU_D = range(4)
SP_N = 4
SX_INTEGRAL, SX_E_PREV, SX_DE, SX_HAVE_PREV = range(4)
SX_N = 4


@njit(cache=True)
def speed_driver_kernel(p: np.ndarray, x: np.ndarray, v_des: float, v: float,
                        dt: float) -> tuple[float, float]:
    """One step of the Eq 10 PID speed driver: ``(accelerator, brake)``, each in [0, 1].

    ``p = [kp, ki, kd, tau_d]``; ``x = [integral, e_prev, de, have_prev]`` (updated in place;
    ``have_prev`` is 0.0 before the first step, 1.0 after)."""
    kp, ki, kd, tau_d = p[SP_KP], p[SP_KI], p[SP_KD], p[SP_TAU_D]
    e = v_des - v
    if x[SX_HAVE_PREV] != 0.0:
        raw = (e - x[SX_E_PREV]) / dt
        a = dt / (tau_d + dt)
        x[SX_DE] += a * (raw - x[SX_DE])  # derivative filter (time constant tau_d)
    x[SX_E_PREV] = e
    x[SX_HAVE_PREV] = 1.0
    u_try = kp * e + ki * (x[SX_INTEGRAL] + e * dt) + kd * x[SX_DE]  # Eq 10
    # anti-windup: integrate unless saturated and the error pushes further out
    if not ((u_try >= 1.0 and e > 0.0) or (u_try <= -1.0 and e < 0.0)):
        x[SX_INTEGRAL] += e * dt
    u = kp * e + ki * x[SX_INTEGRAL] + kd * x[SX_DE]
    return min(max(u, 0.0), 1.0), min(max(-u, 0.0), 1.0)


class SpeedDriver:
    """Eq 10 PID speed driver: ``update(v_des, v) -> (accelerator, brake)``, each in [0, 1].

    A thin owner of the arrays of :func:`speed_driver_kernel`: ``p`` (parameters) and ``x``
    (state), both live (the compiled loop steps the same arrays)."""

    def __init__(self, params: SpeedDriverParams | None = None, dt: float = 1e-3) -> None:
        self.params = load_driver()[0] if params is None else params
        self.dt = _check_dt(dt)
        sp = self.params
        self.p = np.array([sp.kp, sp.ki, sp.kd, sp.tau_d], dtype=np.float64)
        self.x = np.zeros(SX_N)

    def reset(self) -> None:
        self.x[:] = 0.0

    def update(self, v_des: float, v: float) -> tuple[float, float]:
        return speed_driver_kernel(self.p, self.x, float(v_des), float(v), self.dt)


# --------------------------------------------------------------------------- path driver

# PathDriver.p: parameters
PP_KP, PP_KI, PP_KD, PP_TAU_D, PP_LOOK_AHEAD, PP_DELTA_SW_MAX, PP_RATIO, PP_ND = range(8)
PP_N = 8
# PathDriver.x: state (hint = index of the last nearest segment; head = next FIFO slot)
PX_INTEGRAL, PX_E_PREV, PX_HAVE_PREV, PX_DE, PX_HINT, PX_HEAD, PX_LAST_ERROR = range(7)
PX_N = 7
# PathDriver.path rows: x, y, length of the segment starting at the point (0.0 at the last)
PATH_X, PATH_Y, PATH_SEG = range(3)
# nearest-segment search window around the hint (paths are followed forwards)
WINDOW_BACK = 2
WINDOW_AHEAD = 200


@njit(cache=True)
def path_preview_point(p: np.ndarray, xpos: float, ypos: float, psi: float, vx: float,
                       vy: float) -> tuple[float, float]:
    """Eq 11-12: position ``L_look`` ahead along the velocity vector (earth frame)."""
    v = py_hypot(vx, vy)  # math.hypot, as Python computes it
    L = p[PP_LOOK_AHEAD]
    if v < 1e-3:  # at rest: look along the heading
        return xpos + L * math.cos(psi), ypos + L * math.sin(psi)
    k = L / v
    xs = xpos + (vx * math.cos(psi) - vy * math.sin(psi)) * k  # Eq 11
    ys = ypos + (vx * math.sin(psi) + vy * math.cos(psi)) * k  # Eq 12
    return xs, ys


@njit(cache=True, inline="always")
def _closest(path: np.ndarray, i: int, xs: float, ys: float
             ) -> tuple[float, float, float, float, float]:
    """Closest point (cx, cy) of segment i to (xs, ys), with the segment's dx, dy, length."""
    x0, y0, seg = path[PATH_X, i], path[PATH_Y, i], path[PATH_SEG, i]
    dx, dy = path[PATH_X, i + 1] - x0, path[PATH_Y, i + 1] - y0
    u = ((xs - x0) * dx + (ys - y0) * dy) / (seg * seg)
    u = min(max(u, 0.0), 1.0)
    return x0 + u * dx, y0 + u * dy, dx, dy, seg


@njit(cache=True)
def path_lateral_error(x: np.ndarray, path: np.ndarray, xs: float, ys: float) -> float:
    """Signed offset of the path from point (xs, ys), + when the path is to the left; searches
    the segments ``[hint - 2, hint + 200)`` (all of them while ``hint == 0``) and moves the hint
    ``x[PX_HINT]`` to the nearest one (the first of equally near ones).

    The nearest segment is the one Python's ``(xs - cx) ** 2 + (ys - cy) ** 2`` picks. C's pow
    costs ~20 ns, so a segment is compared with pow only when its ``x * x`` distance is within
    rounding (relative 1e-12; the two differ by an ulp or two) of the least ``x * x`` distance
    so far: any other is farther than an earlier segment by either measure, so Python's
    first-nearest pick cannot be it."""
    n = path.shape[1] - 1
    hint = int(x[PX_HINT])
    lo = max(0, hint - WINDOW_BACK)
    hi = n if hint == 0 else min(n, hint + WINDOW_AHEAD)
    least = math.inf
    best = math.inf
    best_e = 0.0
    best_i = hint
    for i in range(lo, hi):
        cx, cy, dx, dy, seg = _closest(path, i, xs, ys)
        ax, ay = xs - cx, ys - cy
        d2 = ax * ax + ay * ay
        if d2 < least:
            least = d2
        elif d2 > least * (1.0 + 1e-12) + 1e-300:  # (False for NaN: compared the Python way)
            continue
        d2 = py_square(ax) + py_square(ay)  # Python's ** 2: it decides near-ties at vertices
        if d2 < best:
            best = d2
            best_i = i
            # left normal of the segment is (-dy, dx)/seg; error = (c - p*) . n
            best_e = ((cx - xs) * (-dy) + (cy - ys) * dx) / seg
    x[PX_HINT] = best_i
    return best_e


@njit(cache=True)
def path_driver_kernel(p: np.ndarray, x: np.ndarray, path: np.ndarray, fifo: np.ndarray,
                       xpos: float, ypos: float, psi: float, vx: float, vy: float,
                       dt: float) -> float:
    """One step of the Eq 11-13 look-ahead path driver: the handwheel angle [rad].

    ``p = [kp, ki, kd, tau_d, look_ahead, delta_sw_max, ratio, nd]`` (``nd`` the delay in steps);
    ``x = [integral, e_prev, have_prev, de, hint, head, last_error]`` (updated in place);
    ``path`` (3, N) rows x, y, segment length (``path[2, i]`` = length of segment i, 0.0 at
    i = N - 1); ``fifo`` the delay ring buffer of at least ``nd`` slots (0.0 after reset)."""
    xs, ys = path_preview_point(p, xpos, ypos, psi, vx, vy)
    e = path_lateral_error(x, path, xs, ys)  # Eq 13 (signed)
    x[PX_LAST_ERROR] = e
    if x[PX_HAVE_PREV] != 0.0:
        raw = (e - x[PX_E_PREV]) / dt
        a = dt / (p[PP_TAU_D] + dt)
        x[PX_DE] += a * (raw - x[PX_DE])
    x[PX_E_PREV] = e
    x[PX_HAVE_PREV] = 1.0
    x[PX_INTEGRAL] += e * dt
    delta = p[PP_KP] * e + p[PP_KI] * x[PX_INTEGRAL] + p[PP_KD] * x[PX_DE]  # road-wheel angle
    sw = delta * p[PP_RATIO]
    sw = min(max(sw, -p[PP_DELTA_SW_MAX]), p[PP_DELTA_SW_MAX])
    nd = int(p[PP_ND])
    if nd > 0:  # Eq 13: e^{-tau s}, a FIFO of nd steps
        h = int(x[PX_HEAD])
        out = fifo[h]
        fifo[h] = sw
        x[PX_HEAD] = h + 1 if h + 1 < nd else 0
        sw = out
    return sw


class PathDriver:
    """Eq 11-13 look-ahead path driver. ``update(x, y, psi, vx, vy) -> delta_sw`` [rad].

    A thin owner of the arrays of :func:`path_driver_kernel`: ``p``, ``x``, ``path`` and
    ``fifo``, all live (the compiled loop steps the same arrays)."""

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
        self.path = np.zeros((3, px.size))
        self.path[PATH_X] = px
        self.path[PATH_Y] = py
        self.path[PATH_SEG, :-1] = seg
        nd = int(round(p.tau / self.dt))
        self.p = np.array([p.kp, p.ki, p.kd, p.tau_d, p.look_ahead, p.delta_sw_max, self.ratio,
                           float(nd)], dtype=np.float64)
        self.x = np.zeros(PX_N)
        self.fifo = np.zeros(max(nd, 1))

    def reset(self) -> None:
        self.x[:] = 0.0
        self.fifo[:] = 0.0

    @property
    def last_error(self) -> float:
        """Eq 13's signed lateral error of the last :meth:`update` [m] (0.0 after reset)."""
        return float(self.x[PX_LAST_ERROR])

    def preview_point(self, x: float, y: float, psi: float, vx: float, vy: float
                      ) -> tuple[float, float]:
        """Eq 11-12: position ``L_look`` ahead along the velocity vector (earth frame)."""
        return path_preview_point(self.p, float(x), float(y), float(psi), float(vx), float(vy))

    def lateral_error(self, xs: float, ys: float) -> float:
        """Signed offset of the path from point (xs, ys): + when the path is to the left
        of the path's direction at the nearest point (i.e. the driver must steer left).
        Moves the search hint, as :meth:`update` does."""
        return path_lateral_error(self.x, self.path, float(xs), float(ys))

    def update(self, x: float, y: float, psi: float, vx: float, vy: float) -> float:
        return path_driver_kernel(self.p, self.x, self.path, self.fifo, float(x), float(y),
                                  float(psi), float(vx), float(vy), self.dt)
