"""ISO 7401:2011 lateral transient response, step steer input.

Per configuration:

1. **Steady-state determination**: a slow handwheel ramp at the test speed (the standard
   allows the steer angle to come from steady-state circular driving or a preliminary run);
   the handwheel angle at the test's steady lateral acceleration (4 m/s^2) by linear regression
   of the angle on the lateral acceleration around it, per direction.
2. **Step steer** to that angle, left and right, at 80 km/h.
3. **Correction** (optional, once): a run whose steady lateral acceleration misses the target
   by more than the tolerance is repeated with the angle scaled by target / measured.
4. **Evaluation** per direction and averaged: yaw-rate response time (t0, the 50 % steer
   instant, to 90 % of the steady yaw rate), peak response time, overshoot; the same response
   time of the lateral acceleration; the steady yaw-rate gain. ISO 7401 sets no limits: these
   are characteristic values, reported without pass/fail.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from experiments.standards import signals as sg
from experiments.standards.procedure import (
    DIRECTIONS,
    Evaluation,
    Measured,
    Procedure,
    Series,
    StandardError,
    TestRun,
    directions,
    number,
    probe_maneuvers,
    register,
    road,
    table,
    unknown_fields,
)

_TOP = {"kind", "name", "description", "surface", "mu", "speed_kph", "ay_mps2", "ramp", "step",
        "evaluation"}
_RAMP = {"rate_degs", "max_deg", "t_start", "fit_low_mps2", "fit_high_mps2"}
_STEP = {"rise_s", "t_start", "duration_s", "directions", "correct_tol_mps2", "corrections"}
_EVAL = {"steady_from_s", "level", "steer_level"}


@register
class ISO7401(Procedure):
    kind = "iso7401"
    title = "ISO 7401 step steer"
    columns: ClassVar[tuple[str, ...] | None] = ("t", "r", "ay", "vx", "delta_sw", "beta")

    def __init__(self, doc: Mapping[str, Any], name: str, where: str = "<test file>") -> None:
        super().__init__(doc, name)
        self.where = w = where
        unknown_fields(doc, _TOP, w)
        self.surface = doc.get("surface", "dry")
        self.mu = doc.get("mu")
        self.speed_kph = number(doc, "speed_kph", w, 80.0, positive=True)
        self.ay = number(doc, "ay_mps2", w, 4.0, positive=True)
        rp, st, ev = table(doc, "ramp", w), table(doc, "step", w), table(doc, "evaluation", w)
        unknown_fields(rp, _RAMP, w, "ramp.")
        unknown_fields(st, _STEP, w, "step.")
        unknown_fields(ev, _EVAL, w, "evaluation.")
        self.ramp_rate = number(rp, "rate_degs", w, 5.0, positive=True, prefix="ramp.")
        self.ramp_max = number(rp, "max_deg", w, 60.0, positive=True, prefix="ramp.")
        self.ramp_t0 = number(rp, "t_start", w, 1.0, lo=0.0, prefix="ramp.")
        self.fit_low = number(rp, "fit_low_mps2", w, 0.5 * self.ay, lo=0.0, prefix="ramp.")
        self.fit_high = number(rp, "fit_high_mps2", w, 1.25 * self.ay, positive=True, prefix="ramp.")
        if not self.fit_low < self.ay <= self.fit_high:
            raise StandardError(f"{w}: ay_mps2: must lie in (ramp.fit_low_mps2, ramp.fit_high_mps2]")
        self.rise = number(st, "rise_s", w, 0.1, positive=True, prefix="step.")
        self.step_t0 = number(st, "t_start", w, 1.0, lo=0.0, prefix="step.")
        self.duration = number(st, "duration_s", w, 5.0, positive=True, prefix="step.")
        self.tol = number(st, "correct_tol_mps2", w, 0.2, positive=True, prefix="step.")
        self.corrections = int(number(st, "corrections", w, 1, lo=0, hi=5, prefix="step."))
        self.directions = directions(st, w, "step.")
        self.steady_from = number(ev, "steady_from_s", w, self.duration - 1.0, positive=True,
                                  prefix="evaluation.")
        if not self.step_t0 + self.rise < self.steady_from < self.duration:
            raise StandardError(f"{w}: evaluation.steady_from_s: must lie between the end of the "
                                "step and the end of the run")
        self.level = number(ev, "level", w, 0.9, positive=True, hi=1.0, prefix="evaluation.")
        self.steer_level = number(ev, "steer_level", w, 0.5, positive=True, hi=1.0,
                                  prefix="evaluation.")
        probe_maneuvers([self._ramp(self.directions[0]), self._step(self.directions[0], 10.0, 1)], w)

    def _road(self) -> dict[str, Any]:
        return road(self.surface, self.mu)

    def _ramp(self, d: str) -> TestRun:
        dur = round(self.ramp_t0 + self.ramp_max / self.ramp_rate + 0.5, 3)
        doc = {"name": f"ramp_{d}", "speed_kph": self.speed_kph, "duration_s": dur, **self._road(),
               "description": f"ISO 7401 steady-state determination: handwheel ramp, {d}",
               "steering": {"kind": "ramp", "rate_degs": DIRECTIONS[d] * self.ramp_rate,
                            "t_start": self.ramp_t0, "limit_deg": self.ramp_max}}
        return TestRun(f"ramp_{d}", doc, {"stage": "ramp", "direction": d})

    def _step(self, d: str, amp: float, attempt: int) -> TestRun:
        amp = round(amp, 2)
        key = f"step_{d}_{amp:.2f}deg"  # the key names the maneuver: its amplitude
        doc = {"name": key, "speed_kph": self.speed_kph, "duration_s": self.duration, **self._road(),
               "description": f"ISO 7401 step steer, {d}, {amp:.2f} deg",
               "steering": {"kind": "step", "amplitude_deg": DIRECTIONS[d] * amp,
                            "t_start": self.step_t0, "rise_s": self.rise}}
        return TestRun(key, doc, {"stage": "step", "direction": d, "amplitude_deg": amp,
                                  "attempt": attempt})

    def _chain(self, done: Mapping[str, Series], d: str) -> tuple[list[TestRun], TestRun | None]:
        """(the step runs of direction ``d`` done so far, in order; the next one to run or
        None): the first from the ramp, each correction from the run before."""
        ts = done.get(f"ramp_{d}")
        if ts is None:
            raise StandardError(f"{self.name}: the steady-state run ramp_{d} is missing")
        try:
            a = sg.angle_at_lateral_acceleration(ts["t"], np.rad2deg(ts["delta_sw"]), ts["ay"],
                                                 self.ay, self.fit_low, self.fit_high)
        except sg.SignalError as exc:
            raise StandardError(f"{self.name}: ramp_{d}: {exc}") from None
        run = self._step(d, a, 1)
        chain: list[TestRun] = []
        while run.key in done:
            chain.append(run)
            k = int(run.params["attempt"])
            if k > self.corrections:
                return chain, None
            st = done[run.key]
            ay_ss = abs(_steady(st, "ay", self.steady_from))
            if not (abs(ay_ss - self.ay) > self.tol and ay_ss > 0):
                return chain, None
            amp = abs(_steady(st, "delta_sw", self.steady_from, deg=True)) * self.ay / ay_ss
            run = self._step(d, amp, k + 1)
            if run.key in {c.key for c in chain}:  # the same angle again: converged
                return chain, None
        return chain, run

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        if n == 0:
            return [self._ramp(d) for d in self.directions]
        out = []
        for d in self.directions:
            _, nxt = self._chain(done, d)
            if nxt is not None:
                out.append(nxt)
        return out

    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        rows: list[dict[str, Any]] = []
        traces: list[dict[str, Any]] = []
        notes: list[str] = []
        for d in self.directions:
            chain, _ = self._chain(done, d)
            if not chain:
                raise StandardError(f"{self.name}: no step-steer run to the {d}")
            k, key = int(chain[-1].params["attempt"]), chain[-1].key
            ts = done[key]
            t, dsw = ts["t"], np.rad2deg(ts["delta_sw"])
            try:
                yr = sg.step_response(t, ts["r"], dsw, self.steady_from, self.level, self.steer_level)
                la = sg.step_response(t, ts["ay"], dsw, self.steady_from, self.level, self.steer_level)
            except sg.SignalError as exc:
                raise StandardError(f"{self.name}: {key}: {exc}") from None
            ay_ss = abs(la.steady)
            if abs(ay_ss - self.ay) > self.tol:
                notes.append(f"{d}: steady lateral acceleration {ay_ss:.2f} m/s^2, target "
                             f"{self.ay:g} +- {self.tol:g}")
            rows.append({"direction": d, "attempt": k, "amplitude_deg": abs(yr.steer_deg),
                         "ay_ss_mps2": ay_ss, "r_ss_degs": abs(math.degrees(yr.steady)),
                         "yaw_gain_1ps": abs(yr.steady / math.radians(yr.steer_deg)),
                         "r_response_s": yr.response_s, "r_peak_response_s": yr.peak_response_s,
                         "r_overshoot_pct": 100.0 * yr.overshoot, "ay_response_s": la.response_s,
                         "ay_peak_response_s": la.peak_response_s,
                         "ay_overshoot_pct": 100.0 * la.overshoot})
            sel = (t >= yr.t0_s - 0.5) & (t <= yr.t0_s + 3.0)
            idx = np.nonzero(sel)[0][::10]
            traces.append({"direction": d, "t": (t[idx] - yr.t0_s).round(4).tolist(),
                           "r_norm": (ts["r"][idx] / yr.steady).round(4).tolist(),
                           "ay_norm": (ts["ay"][idx] / la.steady).round(4).tolist()})

        def mean(k: str) -> float:
            v = [r[k] for r in rows]
            return float(np.mean(v)) if all(math.isfinite(x) for x in v) else math.nan

        measured = [
            Measured("steer amplitude", mean("amplitude_deg"), "deg", note="handwheel, mean of directions"),
            Measured("steady lateral acceleration", mean("ay_ss_mps2"), "m/s^2",
                     note=f"target {self.ay:g}"),
            Measured("steady yaw-rate gain", mean("yaw_gain_1ps"), "1/s",
                     note="yaw rate / handwheel angle"),
            Measured("yaw-rate response time", mean("r_response_s"), "s",
                     note=f"t0 (50 % steer) to {100 * self.level:.0f} % of steady"),
            Measured("yaw-rate peak response time", mean("r_peak_response_s"), "s",
                     note="t0 to the yaw-rate maximum (- : no overshoot)"),
            Measured("yaw-rate overshoot", mean("r_overshoot_pct"), "%",
                     note="(max - steady) / steady"),
            Measured("lateral acceleration response time", mean("ay_response_s"), "s"),
        ]
        data = {"rows": rows, "traces": traces, "ay_target": self.ay}
        return Evaluation(self.name, self.kind, {}, rows, measured, data, notes)

    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        from experiments.standards.plots import iso7401_figure

        return iso7401_figure(evals, path, self.title)


def _steady(ts: Series, col: str, t_from: float, deg: bool = False) -> float:
    x = np.asarray(ts[col])[np.asarray(ts["t"]) >= t_from]
    v = float(x.mean())
    return math.degrees(v) if deg else v
