"""ISO 7975 braking in a turn (open loop), with the ABS of the baseline controllers.

Initial condition (ISO 7975): steady-state circular driving on a radius of ``radius_m``
(100 m) at the lateral acceleration ``ay_initial`` (5 m/s^2), i.e. at ``V = sqrt(R a_y)``.
Then, the steering wheel held where it was, the car brakes at a series of decelerations.

Runs, one configuration at a time:

1. ``calib``: the path driver (seed Eq 11-13) drives the circle at ``V``; the steering-wheel
   angle it settles at (mean over the last 2 s) is the angle the open-loop runs hold;
2. ``ref``: the unbraked reference: that angle, open loop (ramped in over 1 s from straight
   ahead), speed held at ``V`` by the speed driver;
   ``a<d>``: the same, and from ``brake_s`` on the speed driver (Eq 10, accelerator or brake)
   follows a desired speed falling at ``d`` m/s^2 to standstill: braking at a controlled
   deceleration (the mean deceleration actually reached is measured and reported).

Evaluation per braked run, at ``t_eval_s`` (1 s) after brake onset, each against the
unbraked reference at the same time (ISO 7975's characteristic values are taken relative to
the values the car would have without braking): yaw-rate deviation, yaw-angle deviation,
lateral path deviation (signed distance of the CG from the reference's track, positive to the
inside of the turn), the yaw-rate ratio ``r(t1) / r(t0)``, the mean deceleration over
``[t0, t1]`` and the stopping distance. ISO 7975 sets no pass/fail limits: it characterises.

:class:`SplitMuBrake` (``kind = "split_mu_brake"``) is the straight-line alternative the issue
names: the built-in ``split_mu_brake`` maneuver (left wheels mu 1, right 0.2, handwheel held
straight), run to standstill; measured: the steering-free yaw angle 1 s after brake onset and
its largest value to the stop, the largest yaw rate, the lateral drift at the stop, the mean
deceleration and the stopping distance (no limits: with the steering held, UN ECE R13-H's
split-mu steering-correction limits do not apply).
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
    increasing_numbers,
    number,
    register,
    surface,
)

RAD2DEG = 180.0 / math.pi
_FIELDS = {"radius_m", "ay_initial", "decelerations", "brake_s", "t_eval_s", "calib_s",
           "surface", "look_ahead_m", "steering_ratio", "v_stop"}


@register
class BrakeInTurn(Procedure):
    kind = "brake_in_turn"
    title = "ISO 7975 braking in a turn"

    def __init__(self, doc: Mapping[str, Any], name: str) -> None:
        super().__init__(doc, name)
        d, w = self.fields(_FIELDS)
        self.radius = number(d, "radius_m", w, 100.0, lo=10.0)
        self.ay0 = number(d, "ay_initial", w, 5.0, gt=0.0, hi=12.0)
        self.decels = increasing_numbers(d, "decelerations", w, [2.0, 4.0, 6.0, 8.0, 10.0])
        self.t_b = number(d, "brake_s", w, 6.0, lo=2.0)
        self.t_eval = number(d, "t_eval_s", w, 1.0, gt=0.0)
        self.calib_s = number(d, "calib_s", w, 8.0, lo=3.0)
        self.look = number(d, "look_ahead_m", w, 15.0, gt=0.0)
        self.v_stop = number(d, "v_stop", w, 0.1, gt=0.0)
        from plant.params import load_vehicle

        self.ratio = number(d, "steering_ratio", w, float(load_vehicle().steering.ratio), gt=0.0)
        self.surface = surface(d, w)
        self.v0 = math.sqrt(self.radius * self.ay0)  # m/s: V^2 / R = a_y

    @staticmethod
    def key(a: float) -> str:
        return f"a{a:g}"

    # ---------------------------------------------------------------- plan
    def _base(self, name: str, duration: float) -> dict[str, Any]:
        return {"name": f"{self.name}_{name}", "surface": self.surface,
                "speed_kph": round(self.v0 * 3.6, 6), "duration_s": round(duration, 3),
                "steering_ratio": self.ratio}

    def calib_maneuver(self) -> dict[str, Any]:
        m = self._base("calib", self.calib_s)
        px, py = sg.circle_path(self.radius, self.v0 * self.calib_s + 100.0)
        m["description"] = f"ISO 7975 initial circle R = {self.radius:g} m at {self.ay0:g} m/s^2"
        m["steering"] = {"kind": "path", "x": px, "y": py, "look_ahead_m": self.look}
        return m

    def open_loop(self, delta_deg: float, decel: float | None) -> dict[str, Any]:
        if decel is None:
            m = self._base("ref", self.t_b + self.t_eval + 2.0)
            m["description"] = "ISO 7975 unbraked reference: steering held, speed held"
        else:
            t_stop = self.t_b + self.v0 / decel
            m = self._base(self.key(decel), t_stop + 4.0)
            m["description"] = f"ISO 7975 braking in a turn at {decel:g} m/s^2, steering held"
            m["speed"] = {"t": [0.0, self.t_b, round(t_stop, 6)],
                          "kph": [m["speed_kph"], m["speed_kph"], 0.0]}
        m["steering"] = {"kind": "table", "t": [0.0, 1.0], "deg": [0.0, round(delta_deg, 6)]}
        return m

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        if n == 0:
            return [TestRun("calib", self.calib_maneuver(), {"radius_m": self.radius})]
        if n > 1:
            return []
        delta = self.held_angle(done) * RAD2DEG
        runs = [TestRun("ref", self.open_loop(delta, None), {"decel_target": 0.0})]
        runs += [TestRun(self.key(a), self.open_loop(delta, a), {"decel_target": a})
                 for a in self.decels]
        return runs

    def held_angle(self, done: Mapping[str, Series]) -> float:
        """The steady steering-wheel angle of the calibration run [rad]."""
        if "calib" not in done:
            raise StandardError(f"{self.name}: the calibration run is missing")
        t, dsw = sg.series(done["calib"], "t", "delta_sw", where="calib")
        m = t >= t[-1] - 2.0
        return float(np.mean(dsw[m]))

    # ---------------------------------------------------------------- evaluate
    def judge_run(self, ts: Series, ref: Series) -> dict[str, float]:
        t, x, y, psi, r, vx, vy, ay = sg.series(ts, "t", "x", "y", "psi", "r", "vx", "vy", "ay")
        tr, xr, yr, psr, rr = sg.series(ref, "t", "x", "y", "psi", "r", where="ref")
        t0, t1 = self.t_b, self.t_b + self.t_eval
        V = np.hypot(vx, vy)
        r0 = sg.value_at(t, r, t0)
        return {
            "decel_mean": sg.mean_deceleration(t, V, t0, t1),
            "yaw_rate_dev": (sg.value_at(t, r, t1) - sg.value_at(tr, rr, t1)) * RAD2DEG,
            "yaw_angle_dev": (sg.value_at(t, psi, t1) - sg.value_at(tr, psr, t1)) * RAD2DEG,
            "path_dev": sg.lateral_deviation(sg.value_at(t, x, t1), sg.value_at(t, y, t1),
                                             xr, yr),
            "yaw_rate_ratio": sg.value_at(t, r, t1) / r0 if r0 != 0 else math.nan,
            "ay_initial": sg.value_at(t, ay, t0),
            "stopping_distance": sg.stopping_distance(t, x, y, V, t0, self.v_stop),
        }

    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        if "ref" not in done:
            raise StandardError(f"{self.name}: the unbraked reference run is missing")
        rows, meas = [], []
        for a in self.decels:
            k = self.key(a)
            if k not in done:
                continue
            j = self.judge_run(done[k], done["ref"])
            rows.append({"decel_target": a, **j})
            tag = f"[{a:g} m/s^2]"
            meas += [Measured(f"yaw_rate_dev_1s{tag}", j["yaw_rate_dev"], "deg/s"),
                     Measured(f"yaw_angle_dev_1s{tag}", j["yaw_angle_dev"], "deg"),
                     Measured(f"path_dev_1s{tag}", j["path_dev"], "m", note="+ inside the turn"),
                     Measured(f"stopping_distance{tag}", j["stopping_distance"], "m")]
        if not rows:
            raise StandardError(f"{self.name}: no braked runs to evaluate")
        delta = self.held_angle(done) * RAD2DEG if "calib" in done else math.nan
        notes = [f"initial circle: R = {self.radius:g} m, V = {self.v0 * 3.6:.1f} km/h, "
                 f"steering wheel held at {delta:.1f} deg; ISO 7975 sets no pass/fail limits"]
        data = {"rows": rows}
        return Evaluation(self.name, self.kind, {}, rows, meas, data, notes)

    # ---------------------------------------------------------------- figure
    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        from experiments.standards.plots import config_label, pyplot_subplots, save_pyplot

        cols = (("yaw_rate_dev", "yaw-rate deviation at 1 s [deg/s]"),
                ("yaw_angle_dev", "yaw-angle deviation at 1 s [deg]"),
                ("path_dev", "path deviation at 1 s [m]"),
                ("stopping_distance", "stopping distance [m]"))
        fig, axs = pyplot_subplots(1, 4, figsize=(14, 3.6))
        for ev in evals:
            lab = config_label(ev)
            rows = ev.data.get("rows", [])
            ax_ = [r["decel_mean"] for r in rows]
            for a, (k, _) in zip(axs, cols, strict=True):
                a.plot(ax_, [r[k] for r in rows], "o-", ms=3, label=lab)
        for a, (_, title) in zip(axs, cols, strict=True):
            a.set_xlabel("mean deceleration [m/s^2]")
            a.set_title(title, fontsize=9)
            a.grid(True, alpha=0.3)
        axs[0].legend(fontsize=7)
        fig.suptitle(f"ISO 7975 braking in a turn, R = {self.radius:g} m, a_y0 = {self.ay0:g} m/s^2")
        return save_pyplot(fig, path)


_SPLIT_FIELDS = {"maneuver", "duration_s", "t_eval_s", "v_stop"}


@register
class SplitMuBrake(Procedure):
    kind = "split_mu_brake"
    title = "Split-mu straight-line braking, steering held"

    def __init__(self, doc: Mapping[str, Any], name: str) -> None:
        super().__init__(doc, name)
        d, w = self.fields(_SPLIT_FIELDS)
        self.base = d.get("maneuver", "split_mu_brake")
        if not isinstance(self.base, str):
            raise StandardError(f"{w}: maneuver must be a built-in maneuver name, got {self.base!r}")
        self.duration = number(d, "duration_s", w, 8.0, lo=1.0, hi=60.0)
        self.t_eval = number(d, "t_eval_s", w, 1.0, gt=0.0)
        self.v_stop = number(d, "v_stop", w, 0.5, gt=0.0)

    def maneuver(self) -> dict[str, Any]:
        import tomllib

        from experiments.sim.maneuvers import ManeuverError, builtin_path

        try:
            m = tomllib.loads(builtin_path(self.base).read_text())
        except ManeuverError as e:
            raise StandardError(f"{self.name} (split_mu_brake): {e}") from None
        m["name"] = f"{self.name}_{self.base}"
        m["duration_s"] = self.duration  # to standstill: the tables' end values are held
        return m

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        return [] if n > 0 else [TestRun("brake", self.maneuver(), {"maneuver": self.base})]

    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        if "brake" not in done:
            raise StandardError(f"{self.name}: the braking run is missing")
        return self.evaluate_arrays(done["brake"])

    def evaluate_arrays(self, ts: Series) -> Evaluation:
        t, x, y, psi, r, vx, vy, brake = sg.series(ts, "t", "x", "y", "psi", "r", "vx", "vy",
                                                   "brake", where=self.name)
        on = np.nonzero(brake > 0.0)[0]
        if len(on) == 0:
            raise StandardError(f"{self.name}: the driver never brakes in the run")
        t0 = float(t[on[0]])
        V = np.hypot(vx, vy)
        stopped = np.nonzero((V < self.v_stop) & (t >= t0))[0]
        i1 = int(stopped[0]) if len(stopped) else len(t) - 1
        seg = slice(int(on[0]), i1 + 1)
        psi0, y0 = sg.value_at(t, psi, t0), sg.value_at(t, y, t0)
        dpsi = (psi[seg] - psi0) * RAD2DEG
        meas = [
            Measured("yaw_angle_1s", (sg.value_at(t, psi, t0 + self.t_eval) - psi0) * RAD2DEG,
                     "deg", note=f"{self.t_eval:g} s after brake onset, steering held"),
            Measured("yaw_angle_max", float(dpsi[np.argmax(np.abs(dpsi))]), "deg",
                     note="largest to the stop"),
            Measured("yaw_rate_max", float(np.max(np.abs(r[seg]))) * RAD2DEG, "deg/s"),
            Measured("lateral_drift", float(y[i1] - y0), "m", note="at the stop, + left"),
            Measured("decel_mean", float(V[int(on[0])] - V[i1]) / max(float(t[i1]) - t0, 1e-9), "m/s^2",
                     note="brake onset to the stop"),
            Measured("stopping_distance", sg.stopping_distance(t, x, y, V, t0, self.v_stop), "m"),
        ]
        row = {"maneuver": self.base, **{m.name: m.value for m in meas}}
        notes = [] if len(stopped) else [f"not stopped by {t[-1]:g} s (v = {V[-1]:.1f} m/s)"]
        return Evaluation(self.name, self.kind, {}, [row], meas, {}, notes)
