"""ISO 3888-2 obstacle avoidance (severe lane change), closed loop, by a speed series.

Course (ISO 3888-2:2011 Table 1, built by :func:`signals_iso.iso3888_2_course` for the
test file's vehicle width): entry lane 12 m long and ``1.1 W + 0.25`` wide, 13.5 m
transition, side lane 11 m long and ``W + 1`` wide offset 1 m to the left, 12.5 m transition,
exit lane 12 m long and ``1.3 W + 0.25`` (at least 3 m) wide; 61 m in all.

Each run: the path driver (seed Eq 11-13) follows the lane centres; the speed driver holds the
entry speed up to the moment the front of the car reaches the entry gate, where the
accelerator is released and the car coasts through the course, nothing on the pedals
(``[pedals]`` with ``speed_driver = "before"``), as the standard's entry condition says.

Evaluation per run: the entry speed (CG speed when the front passes the gate) and the cones
the body rectangle touches (:func:`signals_iso.cones_hit`, from the CG track, yaw angle,
length and width). The series ascends from ``speed_start_kph`` by ``speed_step_kph`` and stops
at the first run that hits a cone or at ``speed_max_kph``; the result is the highest entry
speed passed, judged against ``speed_nominal_kph``.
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

_FIELDS = {"vehicle_width_m", "vehicle_length_m", "front_overhang_m", "surface",
           "speed_start_kph", "speed_step_kph", "speed_max_kph", "speed_nominal_kph",
           "lead_in_m", "run_out_m", "look_ahead_m", "delay_s", "aim_lead_s", "driver_gain",
           "cone_spacing_m", "cone_radius_m",
           "steering_ratio"}
LINE_NAMES = ("entry right", "entry left", "side right", "side left", "exit right", "exit left")


def _chassis() -> tuple[float, float, float]:
    """CG-to-front-axle a, wheelbase and steering ratio of plant/data/vehicle.toml."""
    from plant.params import load_vehicle

    v = load_vehicle()
    return float(v.chassis.a), float(v.chassis.wheelbase), float(v.steering.ratio)


@register
class ISO3888_2(Procedure):
    kind = "iso3888_2"
    title = "ISO 3888-2 obstacle avoidance (severe lane change)"

    def __init__(self, doc: Mapping[str, Any], name: str) -> None:
        super().__init__(doc, name)
        d, w = self.fields(_FIELDS)
        self.width = number(d, "vehicle_width_m", w, lo=1.0, hi=3.0)
        self.length = number(d, "vehicle_length_m", w, lo=2.0, hi=8.0)
        a, L, ratio = _chassis()
        over = number(d, "front_overhang_m", w, (self.length - L) / 2, lo=0.0)
        if L + over > self.length:
            raise StandardError(f"{w}: vehicle_length_m {self.length:g} is shorter than the "
                                f"wheelbase {L:g} plus front_overhang_m {over:g}")
        self.front = a + over  # CG to front bumper
        self.rear = self.length - self.front
        self.v0 = number(d, "speed_start_kph", w, 50.0, lo=10.0)
        self.dv = number(d, "speed_step_kph", w, 2.0, gt=0.0)
        self.vmax = number(d, "speed_max_kph", w, 120.0, lo=self.v0)
        self.v_nom = number(d, "speed_nominal_kph", w, 80.0, gt=0.0)
        self.lead = number(d, "lead_in_m", w, 30.0, lo=self.front + 1.0)
        self.run_out = number(d, "run_out_m", w, 30.0, lo=0.0)
        self.look = number(d, "look_ahead_m", w, 8.0, gt=0.0)
        self.delay = number(d, "delay_s", w, 0.1, lo=0.0, hi=1.0)
        self.aim_lead = number(d, "aim_lead_s", w, 0.0, lo=-2.0, hi=2.0)
        self.gain = number(d, "driver_gain", w, 4.0, gt=0.0, hi=20.0)
        self.spacing = number(d, "cone_spacing_m", w, 3.0, gt=0.0)
        self.cone_r = number(d, "cone_radius_m", w, 0.0, lo=0.0, hi=0.5)
        self.ratio = number(d, "steering_ratio", w, ratio, gt=0.0)
        self.surface = surface(d, w)
        self.course = sg.iso3888_2_course(self.width, x0=self.lead, cone_spacing=self.spacing)

    # ---------------------------------------------------------------- plan
    def t_gate(self, kph: float) -> float:
        """When the front bumper reaches the entry gate at the held entry speed."""
        return (self.lead - self.front) / (kph / 3.6)

    def maneuver(self, kph: float) -> dict[str, Any]:
        c = self.course
        end = self.lead + c.length + self.run_out
        lead = self.aim_lead * kph / 3.6  # the driver aims this far ahead of the lane centres
        px = [0.0, *(float(v) - lead for v in c.path_x), end + 50.0]
        py = [0.0, *map(float, c.path_y), float(c.path_y[-1])]
        tg = round(self.t_gate(kph), 4)
        duration = round(end / (kph / 3.6) + 1.0, 3)
        return {
            "name": f"{self.name}_{kph:g}kph",
            "description": f"ISO 3888-2 obstacle avoidance, entry {kph:g} kph, coasting from the gate",
            "surface": self.surface,
            "speed_kph": kph,
            "duration_s": duration,
            "steering_ratio": self.ratio,
            "steering": {"kind": "path", "x": [round(v, 6) for v in px],
                         "y": [round(v, 6) for v in py], "look_ahead_m": self.look,
                         "delay_s": self.delay, "gain": self.gain},
            "pedals": {"t": [tg, duration], "accelerator": [0.0, 0.0], "brake": [0.0, 0.0],
                       "speed_driver": "before"},
        }

    def speeds(self) -> list[float]:
        n = int(math.floor((self.vmax - self.v0) / self.dv + 1e-9))
        return [round(self.v0 + k * self.dv, 6) for k in range(n + 1)]

    @staticmethod
    def key(kph: float) -> str:
        return f"v{kph:g}"

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        sp = self.speeds()
        if n >= len(sp):
            return []
        if n > 0:
            prev = self.key(sp[n - 1])
            if prev not in done:
                raise StandardError(f"{self.name}: run {prev} is missing")
            if self.judge_run(sp[n - 1], done[prev])["cones_hit"] > 0:
                return []
        kph = sp[n]
        return [TestRun(self.key(kph), self.maneuver(kph), {"speed_kph": kph})]

    # ---------------------------------------------------------------- evaluate
    def judge_run(self, kph: float, ts: Series) -> dict[str, Any]:
        t, x, y, psi, vx, vy = sg.series(ts, "t", "x", "y", "psi", "vx", "vy", where=self.key(kph))
        hit = sg.cones_hit(x, y, psi, self.course.cones, front=self.front, rear=self.rear,
                           width=self.width, cone_radius=self.cone_r)
        tg = self.t_gate(kph)
        V = np.hypot(vx, vy)
        entry = sg.value_at(t, V, tg) * 3.6
        i_end = np.searchsorted(x + self.front * np.cos(psi), self.lead + self.course.length)
        exit_kph = float(V[min(i_end, len(V) - 1)] * 3.6)
        lines = sorted({LINE_NAMES[k] for k in self.course.cone_line[hit]})
        return {"speed_kph": kph, "entry_kph": entry, "exit_kph": exit_kph,
                "cones_hit": int(hit.sum()), "lines_hit": ", ".join(lines),
                "passed": bool(hit.sum() == 0),
                "reached_exit": bool(i_end < len(V))}

    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        rows = [self.judge_run(kph, done[self.key(kph)]) for kph in self.speeds()
                if self.key(kph) in done]
        if not rows:
            raise StandardError(f"{self.name}: no runs to evaluate")
        passed = [r for r in rows if r["passed"] and r["reached_exit"]]
        failed = [r for r in rows if not r["passed"]]
        best = max((r["entry_kph"] for r in passed), default=math.nan)
        meas = [Measured("max_entry_speed_passed", best, "km/h", self.v_nom, ">=",
                         note="highest entry speed with no cone hit")]
        notes = []
        if failed:
            f = failed[0]
            meas.append(Measured("first_failure_entry_speed", f["entry_kph"], "km/h",
                                 note=f"{f['cones_hit']} cones hit ({f['lines_hit']})"))
        else:
            notes.append(f"no cone hit up to the cap {self.vmax:g} km/h")
        data = {"cones": self.course.cones.tolist(), "front": self.front, "rear": self.rear,
                "width": self.width, "tracks": {}}
        for r in rows[-2:]:
            ts = done[self.key(r["speed_kph"])]
            x, y = np.asarray(ts["x"]), np.asarray(ts["y"])
            m = (x > self.lead - 10) & (x < self.lead + self.course.length + 10)
            step = max(1, int(m.sum()) // 300)
            data["tracks"][f"{r['entry_kph']:.1f} km/h"] = [x[m][::step].tolist(),
                                                           y[m][::step].tolist()]
        return Evaluation(self.name, self.kind, {}, rows, meas, data, notes)

    # ---------------------------------------------------------------- figure
    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        from experiments.standards.plots import config_label, pyplot_subplots, save_pyplot

        fig, ax = pyplot_subplots(figsize=(11, 3.6))
        c = self.course
        for (a, b, yl) in c.lines:
            ax.plot([a, b], [yl, yl], "-", color="orange", lw=1)
        ax.plot(c.cones[:, 0], c.cones[:, 1], "^", color="orange", ms=5)
        for ev in evals:
            lab = config_label(ev)
            for k, (x, y) in ev.data.get("tracks", {}).items():
                ax.plot(x, y, lw=1, label=f"{lab} {k}")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m] (CG track)")
        ax.set_title(f"ISO 3888-2 course for W = {self.width:g} m: CG tracks of the last two runs")
        ax.legend(fontsize=6, ncol=2)
        ax.grid(True, alpha=0.3)
        return save_pyplot(fig, path)
