"""FMVSS 126 (49 CFR 571.126) and UN ECE R140 Annex 3: the sine-with-dwell test of an ESC.

The whole procedure, per configuration (controller, allocator):

1. **Slowly increasing steer** (S7.6): at a constant 80 km/h the handwheel turns at 13.5 deg/s
   until about 0.5 g, once to each side. A is the handwheel angle at 0.3 g by linear regression
   of the angle on the lateral acceleration, to 0.1 deg per run; the two |A| are averaged and
   rounded to 0.1 deg (S7.6.1 asks for three runs per side: the simulation is deterministic,
   so the repetitions would be the same run).
2. **Sine with dwell** (S7.9): 0.7 Hz, a 500 ms dwell at the second peak, coasting from the
   start of the steer; two series (first half-cycle to the left, then to the right) from 1.5A
   in steps of 0.5A to the final amplitude of S7.9.4: the greater of 6.5A and 270 deg, or 300 deg
   when 6.5A is above 300 deg.
3. **Evaluation**: the yaw-rate ratio at 1.00 s and 1.75 s after the completion of steer
   (S5.2.1 <= 35 %, S5.2.2 <= 20 %) on every run; the lateral displacement of the CG at 1.07 s
   after the beginning of steer (S5.2.3: >= 1.83 m at GVWR <= 3500 kg, 1.52 m above) on every
   run at 5A and above. The vehicle passes when every run passes.

Every number comes from the test file (``experiments/standards/tests/fmvss126.toml``), each
with the clause it comes from. Handwheel angles in degrees (the maneuver's steering ratio).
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

_TOP = {"kind", "name", "description", "surface", "mu", "speed_kph", "gvwr_kg", "sis",
        "sine_dwell", "limits"}
_SIS = {"rate_degs", "max_deg", "t_start", "ay_target_g", "fit_low_g", "fit_high_g",
        "round_deg"}
_SD = {"frequency_hz", "dwell_s", "t_start", "first_A", "step_A", "final_A", "final_min_deg",
       "final_cap_deg", "run_out_s", "amplitudes_A", "directions"}
_LIM = {"bos_deg", "yrr_at_s", "yrr_max", "lat_after_s", "lat_min_m", "lat_min_heavy_m",
        "gvwr_heavy_kg", "lat_from_A"}


def _pair(doc: Mapping[str, Any], key: str, where: str, default: tuple[float, float]) -> tuple[float, float]:
    v = doc.get(key, list(default))
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                       for x in v)):
        raise StandardError(f"{where}: limits.{key}: expected 2 numbers, got {v!r}")
    return float(v[0]), float(v[1])


def final_amplitude(a_deg: float, final_A: float = 6.5, min_deg: float = 270.0,
                    cap_deg: float = 300.0) -> float:
    """S7.9.4: the greater of 6.5A and 270 deg, provided 6.5A <= 300 deg; else 300 deg."""
    big = final_A * a_deg
    return max(big, min_deg) if big <= cap_deg else cap_deg


def amplitude_series(a_deg: float, first_A: float = 1.5, step_A: float = 0.5,
                     final_deg: float = 270.0) -> list[float]:
    """S7.9.3-S7.9.4: 1.5A, 2.0A, ... in 0.5A steps, none above the final run's amplitude,
    then the final run (deg, rounded to 0.01 deg)."""
    out: list[float] = []
    k = 0
    while True:
        amp = (first_A + k * step_A) * a_deg
        if amp > final_deg - 1e-9:
            break
        out.append(round(amp, 2))
        k += 1
    out.append(round(final_deg, 2))
    return out


@register
class FMVSS126(Procedure):
    kind = "fmvss126"
    title = "FMVSS 126 / UN ECE R140 sine with dwell"
    columns: ClassVar[tuple[str, ...] | None] = (
        "t", "x", "y", "psi", "vx", "r", "ay", "beta", "delta_sw", "vsc_active")

    def __init__(self, doc: Mapping[str, Any], name: str, where: str = "<test file>") -> None:
        super().__init__(doc, name)
        self.where = w = where
        unknown_fields(doc, _TOP, w)
        self.surface = doc.get("surface", "dry")
        self.mu = doc.get("mu")
        self.speed_kph = number(doc, "speed_kph", w, 80.0, positive=True)
        self.gvwr_kg = number(doc, "gvwr_kg", w, positive=True)
        sis, sd, lim = table(doc, "sis", w), table(doc, "sine_dwell", w), table(doc, "limits", w)
        unknown_fields(sis, _SIS, w, "sis.")
        unknown_fields(sd, _SD, w, "sine_dwell.")
        unknown_fields(lim, _LIM, w, "limits.")
        p = "sis."
        self.sis_rate = number(sis, "rate_degs", w, 13.5, positive=True, prefix=p)
        self.sis_max = number(sis, "max_deg", w, 90.0, positive=True, prefix=p)
        self.sis_t0 = number(sis, "t_start", w, 1.0, lo=0.0, prefix=p)
        self.ay_target = number(sis, "ay_target_g", w, 0.3, positive=True, prefix=p) * sg.G
        self.fit_low = number(sis, "fit_low_g", w, 0.1, lo=0.0, prefix=p) * sg.G
        self.fit_high = number(sis, "fit_high_g", w, 0.375, positive=True, prefix=p) * sg.G
        if not self.fit_low < self.ay_target <= self.fit_high:
            raise StandardError(f"{w}: sis.ay_target_g: must lie in (fit_low_g, fit_high_g]")
        self.round_deg = number(sis, "round_deg", w, 0.1, positive=True, prefix=p)
        p = "sine_dwell."
        self.freq = number(sd, "frequency_hz", w, 0.7, positive=True, prefix=p)
        self.dwell = number(sd, "dwell_s", w, 0.5, lo=0.0, prefix=p)
        self.sd_t0 = number(sd, "t_start", w, 1.0, lo=0.0, prefix=p)
        self.first_A = number(sd, "first_A", w, 1.5, positive=True, prefix=p)
        self.step_A = number(sd, "step_A", w, 0.5, positive=True, prefix=p)
        self.final_A = number(sd, "final_A", w, 6.5, positive=True, prefix=p)
        self.final_min = number(sd, "final_min_deg", w, 270.0, lo=0.0, prefix=p)
        self.final_cap = number(sd, "final_cap_deg", w, 300.0, positive=True, prefix=p)
        self.run_out = number(sd, "run_out_s", w, 0.5, lo=0.0, prefix=p)
        self.amplitudes_A: list[float] | None = None
        if "amplitudes_A" in sd:  # a reduced series (tests, quick looks): multiples of A
            v = sd["amplitudes_A"]
            if (not isinstance(v, list) or not v or not all(
                    isinstance(x, int | float) and not isinstance(x, bool) and 0 < x < 100
                    for x in v)):
                raise StandardError(f"{w}: sine_dwell.amplitudes_A: expected a list of "
                                    f"positive multiples of A, got {v!r}")
            self.amplitudes_A = [float(x) for x in v]
        self.directions = directions(sd, w, "sine_dwell.")
        p = "limits."
        self.bos_deg = number(lim, "bos_deg", w, 5.0, positive=True, prefix=p)
        self.yrr_at = _pair(lim, "yrr_at_s", w, (1.0, 1.75))
        self.yrr_max = _pair(lim, "yrr_max", w, (0.35, 0.20))
        self.lat_after = number(lim, "lat_after_s", w, 1.07, positive=True, prefix=p)
        light = number(lim, "lat_min_m", w, 1.83, positive=True, prefix=p)
        heavy = number(lim, "lat_min_heavy_m", w, 1.52, positive=True, prefix=p)
        self.gvwr_heavy = number(lim, "gvwr_heavy_kg", w, 3500.0, positive=True, prefix=p)
        self.lat_min = light if self.gvwr_kg <= self.gvwr_heavy else heavy
        self.lat_from_A = number(lim, "lat_from_A", w, 5.0, lo=0.0, prefix=p)
        probe_maneuvers([self._sis(self.directions[0]),
                         self._sine_dwell(self.directions[0], 10.0, 5.0)], w)

    # -- maneuvers -------------------------------------------------------------------------
    def _road(self) -> dict[str, Any]:
        return road(self.surface, self.mu)

    def _sis(self, direction: str) -> TestRun:
        s = DIRECTIONS[direction]
        dur = self.sis_t0 + self.sis_max / self.sis_rate + 0.5
        doc = {"name": f"sis_{direction}", "speed_kph": self.speed_kph, "duration_s": round(dur, 3),
               "description": f"FMVSS 126 S7.6 slowly increasing steer, {direction}",
               **self._road(),
               "steering": {"kind": "ramp", "rate_degs": s * self.sis_rate,
                            "t_start": self.sis_t0, "limit_deg": self.sis_max}}
        return TestRun(f"sis_{direction}", doc, {"stage": "sis", "direction": direction})

    def _sine_dwell(self, direction: str, amp: float, a_deg: float) -> TestRun:
        s = DIRECTIONS[direction]
        t_end = self.sd_t0 + 1.0 / self.freq + self.dwell  # completion of steer
        dur = round(t_end + max(self.yrr_at) + self.run_out, 3)
        key = f"sdw_{direction}_{amp:.2f}deg"
        doc = {"name": key, "speed_kph": self.speed_kph, "duration_s": dur,
               "description": f"FMVSS 126 S7.9 sine with dwell, {direction} first, {amp:.2f} deg",
               **self._road(),
               "steering": {"kind": "sine_dwell", "amplitude_deg": s * amp,
                            "frequency_hz": self.freq, "dwell_s": self.dwell,
                            "t_start": self.sd_t0},
               # S7.9.2: steer from coasting: the throttle is released at the start of steer
               "pedals": {"t": [self.sd_t0, dur], "accelerator": [0.0, 0.0], "brake": [0.0, 0.0],
                          "speed_driver": "before"}}
        return TestRun(key, doc, {"stage": "sine_dwell", "direction": direction,
                                  "amplitude_deg": amp, "multiple_A": round(amp / a_deg, 3)})

    def a_of(self, done: Mapping[str, Series]) -> tuple[float, dict[str, float]]:
        """(A [deg], per SIS run A [deg]) from the slowly increasing steer runs (S7.6)."""
        per: dict[str, float] = {}
        for d in self.directions:
            ts = done.get(f"sis_{d}")
            if ts is None:
                raise StandardError(f"{self.name}: the slowly increasing steer run sis_{d} is missing")
            try:
                a = sg.angle_at_lateral_acceleration(
                    ts["t"], np.rad2deg(ts["delta_sw"]), ts["ay"], self.ay_target, self.fit_low,
                    self.fit_high)
            except sg.SignalError as exc:
                raise StandardError(f"{self.name}: sis_{d}: {exc}") from None
            per[d] = _round(a, self.round_deg)
        return _round(float(np.mean(list(per.values()))), self.round_deg), per

    def series(self, a_deg: float) -> list[float]:
        if self.amplitudes_A is not None:
            return [round(k * a_deg, 2) for k in self.amplitudes_A]
        fin = final_amplitude(a_deg, self.final_A, self.final_min, self.final_cap)
        return amplitude_series(a_deg, self.first_A, self.step_A, fin)

    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        if n == 0:
            return [self._sis(d) for d in self.directions]
        if n == 1:
            a, _ = self.a_of(done)
            return [self._sine_dwell(d, amp, a) for d in self.directions for amp in self.series(a)]
        return []

    # -- evaluation ------------------------------------------------------------------------
    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        a, per = self.a_of(done)
        rows: list[dict[str, Any]] = []
        notes: list[str] = []
        for d in self.directions:
            for amp in self.series(a):
                key = f"sdw_{d}_{amp:.2f}deg"
                ts = done.get(key)
                row: dict[str, Any] = {"direction": d, "amplitude_deg": amp,
                                       "multiple_A": round(amp / a, 3)}
                if ts is None:
                    raise StandardError(f"{self.name}: run {key} is missing")
                try:
                    res = sg.sine_dwell(ts["t"], ts["r"], np.rad2deg(ts["delta_sw"]), ts["x"],
                                        ts["y"], ts["psi"], self.yrr_at, self.lat_after,
                                        self.bos_deg)
                    row.update({"bos_s": res.bos_s, "cos_s": res.cos_s,
                                "peak_yaw_rate_degs": math.degrees(res.peak_r),
                                "yrr_1": res.yrr[0], "yrr_2": res.yrr[1],
                                "lateral_m": res.lateral_m})
                except sg.SignalError as exc:
                    notes.append(f"{key}: {exc}")
                    row.update({"bos_s": math.nan, "cos_s": math.nan, "peak_yaw_rate_degs": math.nan,
                                "yrr_1": math.nan, "yrr_2": math.nan, "lateral_m": math.nan})
                row["beta_max_deg"] = float(np.degrees(np.max(np.abs(ts["beta"]))))
                judged_lat = amp >= self.lat_from_A * a - 1e-9
                row["pass"] = bool(row["yrr_1"] <= self.yrr_max[0] and row["yrr_2"] <= self.yrr_max[1]
                                   and (not judged_lat or row["lateral_m"] >= self.lat_min))
                rows.append(row)
        y1 = [r["yrr_1"] for r in rows]
        y2 = [r["yrr_2"] for r in rows]
        lat = [r["lateral_m"] for r in rows if r["amplitude_deg"] >= self.lat_from_A * a - 1e-9]
        t1, t2 = self.yrr_at
        measured = [
            Measured("A", a, "deg", note="S7.6: handwheel angle at 0.3 g, "
                     + ", ".join(f"{k} {v:.1f}" for k, v in per.items())),
            Measured("runs", float(len(rows)), "", note="sine-with-dwell runs (both series)"),
            Measured(f"max YRR at {t1:.2f} s", _worst(y1) * 100.0, "%", self.yrr_max[0] * 100.0,
                     "<=", "S5.2.1"),
            Measured(f"max YRR at {t2:.2f} s", _worst(y2) * 100.0, "%", self.yrr_max[1] * 100.0,
                     "<=", "S5.2.2"),
        ]
        if lat:
            measured.append(Measured(f"min lateral displacement at {self.lat_after:.2f} s",
                                     _least(lat), "m", self.lat_min, ">=",
                                     f"S5.2.3, runs >= {self.lat_from_A:g}A"))
        else:
            measured.append(Measured(f"min lateral displacement at {self.lat_after:.2f} s",
                                     math.nan, "m", note=f"no run at >= {self.lat_from_A:g}A"))
            notes.append(f"no run at {self.lat_from_A:g}A or more: responsiveness not judged")
        data = {"A_deg": a, "rows": rows, "yrr_max": list(self.yrr_max), "yrr_at_s": list(self.yrr_at),
                "lat_min_m": self.lat_min, "lat_from_deg": self.lat_from_A * a,
                "lat_after_s": self.lat_after}
        return Evaluation(self.name, self.kind, {}, rows, measured, data, notes)

    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        from experiments.standards.plots import fmvss126_figure

        return fmvss126_figure(evals, path, self.title)


def _round(x: float, step: float) -> float:
    return round(math.floor(x / step + 0.5) * step, 6)


def _worst(xs: list[float]) -> float:
    """The largest ratio; nan (a failed evaluation) counts as a failure."""
    return math.nan if any(not math.isfinite(x) for x in xs) or not xs else max(xs)


def _least(xs: list[float]) -> float:
    return math.nan if any(not math.isfinite(x) for x in xs) or not xs else min(xs)
