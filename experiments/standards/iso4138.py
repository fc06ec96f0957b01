"""ISO 4138 steady-state circular driving, constant-radius method, continuous slow speed increase.

One run: the path driver (seed Eq 11-13) holds a circle of ``radius_m`` while the speed driver
(Eq 10) follows a speed profile that raises the lateral acceleration ``V^2 / R`` linearly at
``ay_rate`` from ``ay_start`` to ``ay_end`` (quasi-steady state). Evaluation (ISO 4138 /
ISO 8855 definitions):

- steering-wheel angle gradient ``d delta_H / d a_y`` and understeer gradient
  ``d(delta_H / i_s - L/R) / d a_y`` [deg/g] by a least-squares line over the linear range
  ``ay_fit_min <= a_y <= linear_ay_max`` (the Ackermann angle ``L/R`` uses the measured path
  curvature ``r / V``: the path driver holds the radius only within a few decimetres);
- sideslip gradient ``d beta / d a_y`` [deg/g] over the same range;
- maximum lateral acceleration: the largest 1 s mean of ``a_y`` while the CG stays within
  ``path_tolerance_m`` of the circle.

Why the constant-radius method (ISO 4138 allows constant radius, constant steering-wheel angle
and constant speed): the path driver exists and follows a circle closed loop, the test needs a
single run, and the Ackermann term ``L/R`` stays (nearly) constant, so the understeer gradient
is the slope of the handwheel angle alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.standards import signals_iso as sg
from experiments.standards.procedure import (
    Evaluation,
    Measured,
    Procedure,
    Series,
    StandardError,
    TestRun,
    number,
    register,
    surface,
)

RAD2DEG = 180.0 / math.pi
_FIELDS = {"radius_m", "surface", "ay_start", "ay_end", "ay_rate", "settle_s", "ay_fit_min",
           "linear_ay_max", "path_tolerance_m", "steady_window_s", "steering_ratio",
           "look_ahead_m", "driver_gain"}


def _vehicle() -> tuple[float, float]:
    """Wheelbase [m] and steering ratio of the default vehicle (plant/data/vehicle.toml)."""
    from plant.params import load_vehicle

    v = load_vehicle()
    return float(v.chassis.wheelbase), float(v.steering.ratio)


@register
class ISO4138(Procedure):
    kind = "iso4138"
    title = "ISO 4138 steady-state circular driving (constant radius)"

    def __init__(self, doc: Mapping[str, Any], name: str) -> None:
        super().__init__(doc, name)
        d, w = self.fields(_FIELDS)
        self.radius = number(d, "radius_m", w, 100.0, lo=10.0)
        self.ay_start = number(d, "ay_start", w, 0.5, gt=0.0)
        self.ay_end = number(d, "ay_end", w, 9.5, gt=self.ay_start, hi=15.0)
        self.ay_rate = number(d, "ay_rate", w, 0.1, gt=0.0, hi=5.0)
        self.settle = number(d, "settle_s", w, 5.0, lo=0.5)
        self.fit_lo = number(d, "ay_fit_min", w, 0.5, lo=0.0)
        self.fit_hi = number(d, "linear_ay_max", w, 4.0, gt=self.fit_lo)
        self.tol = number(d, "path_tolerance_m", w, 2.0, gt=0.0)
        self.window = number(d, "steady_window_s", w, 1.0, gt=0.0)
        self.look = number(d, "look_ahead_m", w, 15.0, gt=0.0)
        self.gain = number(d, "driver_gain", w, 1.0, gt=0.0, hi=20.0)
        self.wheelbase, ratio = _vehicle()
        self.ratio = number(d, "steering_ratio", w, ratio, gt=0.0)
        self.surface = surface(d, w)
        if self.ay_start > self.fit_lo and self.fit_lo > 0:
            self.fit_lo = self.ay_start
        if self.fit_hi > self.ay_end:
            raise StandardError(f"{w}: linear_ay_max {self.fit_hi:g} is above ay_end {self.ay_end:g}")

    # ---------------------------------------------------------------- plan
    def maneuver(self) -> dict[str, Any]:
        R = self.radius
        ramp = (self.ay_end - self.ay_start) / self.ay_rate
        duration = self.settle + ramp + 1.0
        # speed profile: V = sqrt(R a_y(t)), a_y rising linearly after the settling time
        tk = np.linspace(0.0, ramp, max(2, int(math.ceil(ramp)) + 1))
        kph = [round(math.sqrt(R * (self.ay_start + self.ay_rate * s)) * 3.6, 4) for s in tk]
        t = [0.0] + [round(self.settle + s, 4) for s in tk]
        kph = [kph[0]] + kph
        dist = sum(0.5 * (a + b) / 3.6 * (tb - ta)
                   for a, b, ta, tb in zip(kph, kph[1:], t, t[1:], strict=False))
        px, py = sg.circle_path(R, dist + 2 * math.pi * R + 100.0)
        return {
            "name": f"{self.name}_R{R:g}",
            "description": f"ISO 4138 constant radius R = {R:g} m, a_y {self.ay_start:g} to "
                           f"{self.ay_end:g} m/s^2 at {self.ay_rate:g} m/s^2/s",
            "surface": self.surface,
            "speed_kph": kph[0],
            "duration_s": round(duration, 3),
            "steering_ratio": self.ratio,
            "steering": {"kind": "path", "x": px, "y": py, "look_ahead_m": self.look,
                         "gain": self.gain},
            "speed": {"t": t, "kph": kph},
        }

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        if n > 0:
            return []
        return [TestRun("circle", self.maneuver(), {"radius_m": self.radius})]

    # ---------------------------------------------------------------- evaluate
    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        if "circle" not in done:
            raise StandardError(f"{self.name}: the circle run is missing")
        ts = done["circle"]
        t, x, y, vx, vy, r, ay, beta, dsw = sg.series(
            ts, "t", "x", "y", "vx", "vy", "r", "ay", "beta", "delta_sw", where=self.name)
        return self.evaluate_arrays(t, x, y, vx, vy, r, ay, beta, dsw)

    def evaluate_arrays(self, t: np.ndarray, x: np.ndarray, y: np.ndarray, vx: np.ndarray,
                        vy: np.ndarray, r: np.ndarray, ay: np.ndarray, beta: np.ndarray,
                        dsw: np.ndarray) -> Evaluation:
        R = self.radius
        rho = np.hypot(x, y - R)  # distance from the circle's centre (0, R)
        on = np.abs(rho - R) <= self.tol
        after = t >= self.settle
        # the test ends at the first departure from the circle after settling
        off = np.nonzero(after & ~on)[0]
        end = int(off[0]) if len(off) else len(t)
        m = np.zeros(len(t), bool)
        m[:end] = after[:end]
        if m.sum() < 3:
            raise StandardError(f"{self.name}: the vehicle left the circle before the test began")
        V = np.hypot(vx, vy)
        kappa = np.where(V > 0.5, r / np.maximum(V, 0.5), 1.0 / R)
        dus = sg.understeer_angle(dsw, kappa, self.ratio, self.wheelbase)
        ays = ay[m]
        k_us, _ = sg.linear_gradient(ays, dus[m], self.fit_lo, self.fit_hi)
        k_sw, _ = sg.linear_gradient(ays, dsw[m], self.fit_lo, self.fit_hi)
        k_b, _ = sg.linear_gradient(ays, beta[m], self.fit_lo, self.fit_hi)
        tm = t[m]
        ay_max = sg.max_steady(tm, ays, self.window)
        per_g = RAD2DEG * sg.G
        meas = [
            Measured("understeer_gradient", k_us * per_g, "deg/g",
                     note=f"road wheel, linear range {self.fit_lo:g}..{self.fit_hi:g} m/s^2"),
            Measured("steering_wheel_angle_gradient", k_sw * per_g, "deg/g"),
            Measured("sideslip_gradient", k_b * per_g, "deg/g"),
            Measured("ay_max", ay_max, "m/s^2", note=f"largest {self.window:g} s mean on the circle"),
            Measured("radius_error_max", float(np.max(np.abs(rho[m] - R))), "m",
                     note="CG distance from the circle over the evaluated part"),
        ]
        row = {"radius_m": R, **{mm.name: mm.value for mm in meas}}
        idx = np.nonzero(m)[0]
        step = max(1, len(idx) // 400)
        sel = idx[::step]
        data = {"ay": [float(v) for v in ay[sel]],
                "delta_sw_deg": [float(v) for v in dsw[sel] * RAD2DEG],
                "beta_deg": [float(v) for v in beta[sel] * RAD2DEG],
                "fit_range": [self.fit_lo, self.fit_hi]}
        notes = [] if end == len(t) else [f"left the circle (> {self.tol:g} m) at t = {t[end]:.1f} s, "
                                          f"a_y {ay[end]:.2f} m/s^2"]
        return Evaluation(self.name, self.kind, {}, [row], meas, data, notes)

    # ---------------------------------------------------------------- figure
    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        from experiments.standards.plots import config_label, pyplot_subplots, save_pyplot

        fig, (a1, a2) = pyplot_subplots(1, 2, figsize=(10, 4))
        for ev in evals:
            d = ev.data
            if not d.get("ay"):
                continue
            lab = config_label(ev)
            k = next((m.value for m in ev.measured if m.name == "understeer_gradient"), math.nan)
            a1.plot(d["ay"], d["delta_sw_deg"], ".", ms=2, label=f"{lab} ({k:.2f} deg/g)")
            a2.plot(d["ay"], d["beta_deg"], ".", ms=2, label=lab)
        for a in (a1, a2):
            a.axvspan(*evals[0].data.get("fit_range", [0, 0]), color="0.9", zorder=0)
            a.set_xlabel("lateral acceleration a_y [m/s^2]")
            a.grid(True, alpha=0.3)
        a1.set_ylabel("steering-wheel angle [deg]")
        a2.set_ylabel("sideslip angle [deg]")
        a1.set_title(f"ISO 4138 handling curve, R = {self.radius:g} m")
        a1.legend(fontsize=7)
        return save_pyplot(fig, path)
