"""``alloc-bench mil``: the same maneuver in SIL (no bus) and MIL (every signal over the CAN
bus of Appendix E, ``experiments/mil``), their largest differences, the controller-step
deadline figures, and an overlay figure like the seed's Fig 63-66.

The differences are what the bus does to the loop: the quantisation and ranges of Table 3
(wheel speed 0.0125 rad/s, yaw rate 0.001 deg/s within +-32.8 deg/s, accelerations 0.001
m/s^2, steering 0.025 deg, motor torque 0.01 Nm within +-327.67 Nm, EHB torque 0.03 Nm
within 0..1966 Nm). Signals that Table 3 does not carry (vx, vy, slip angles, wheel loads,
friction: the seed's controller takes them as estimated) reach the controller directly in
both modes, and the engine torque of the conventional powertrain is passed directly too.

Deadline: the wall time of each controller step (reference, high level, allocation, slip
control, distribution) against the 1 ms budget; ``--realtime`` paces the loop to the wall
clock and counts the steps that ended after their slot.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.reporting import outputs
from experiments.sim.loop import RunResult, simulate
from experiments.sim.spec import RunSpec
from plant.params import load_vehicle
from plant.state import C_TEHB, C_TEMF, C_TEMR
from vsc import controllers as vc


class CanLoopBus:
    """The CAN bus of Appendix E between the closed loop's kernels (``experiments.sim.loop.Bus``)."""

    def __init__(self, steering_ratio: float) -> None:
        from experiments.mil import CanCodec
        from experiments.mil.bus import SENSOR_SIGNALS

        self.codec = CanCodec()
        self.sens_in = {nm: vc.IX[nm] for nm in SENSOR_SIGNALS if nm not in ("accelerator",
                                                                              "brake")}
        self.ratio = float(steering_ratio)
        self.clamp_counts = self.codec.clamp_counts

    def sensors(self, inp: np.ndarray) -> None:
        """Sensor frames: plant -> controller, in place on the input vector."""
        seen = self.codec.through_bus({**{nm: float(inp[i]) for nm, i in self.sens_in.items()},
                                       "accelerator": float(inp[vc.I_ACC]),
                                       "brake": float(inp[vc.I_BRK])}, "sensors")
        for nm, i in self.sens_in.items():
            inp[i] = seen[nm]
        inp[vc.I_ACC] = seen["accelerator"]
        inp[vc.I_BRK] = seen["brake"]
        inp[vc.I_DELTA] = seen["delta_sw"] / self.ratio  # the controller's own road-wheel angle

    def commands(self, cmd: np.ndarray) -> None:
        """Command frames: controller -> plant, in place on the command vector."""
        got = self.codec.through_bus({"T_em_f": float(cmd[C_TEMF]), "T_em_r": float(cmd[C_TEMR]),
                                      **{f"T_ehb_{w}": float(cmd[C_TEHB + i])
                                         for i, w in enumerate(vc.W4)}}, "commands")
        cmd[C_TEMF] = got["T_em_f"]
        cmd[C_TEMR] = got["T_em_r"]
        for i, w in enumerate(vc.W4):
            cmd[C_TEHB + i] = got[f"T_ehb_{w}"]


def simulate_mil(spec: RunSpec) -> RunResult:
    """``experiments.sim.loop.simulate`` with every plant <-> controller signal over the CAN bus."""
    if not spec.mil:
        spec = RunSpec(**{**spec.__dict__, "mil": True})
    ratio = load_vehicle(spec.vehicle_file).steering.ratio
    return simulate(spec, bus=CanLoopBus(ratio))


COMPARED = ("vx", "r", "beta", "T_em_f", "T_em_r", "T_ehb_fl", "T_ehb_fr", "T_ehb_rl", "T_ehb_rr")
UNITS = {"vx": ("kph", 3.6), "r": ("deg/s", 180 / np.pi), "beta": ("deg", 180 / np.pi)}


def compare(sil: dict[str, np.ndarray], mil: dict[str, np.ndarray]) -> dict[str, float]:
    """Largest |SIL - MIL| per compared signal, in report units (kph, deg/s, deg, Nm)."""
    out = {}
    for c in COMPARED:
        unit, scale = UNITS.get(c, ("Nm", 1.0))
        out[f"{c}_max_diff_{unit.replace('/', 'p')}"] = float(np.max(np.abs(sil[c] - mil[c])) * scale)
    return out


def deadline(ts: dict[str, np.ndarray], budget_ns: int = 1_000_000) -> dict[str, Any]:
    c = ts["ctrl_ns"].astype(float)
    d = {"ctrl_us_median": float(np.median(c) / 1e3), "ctrl_us_p99": float(np.percentile(c, 99) / 1e3),
         "ctrl_us_max": float(c.max() / 1e3), "overruns": int(np.count_nonzero(c > budget_ns))}
    if "bus_ns" in ts:
        d["bus_us_median"] = float(np.median(ts["bus_ns"]) / 1e3)
        d["overruns_with_bus"] = int(np.count_nonzero(c + ts["bus_ns"] > budget_ns))
    if "late" in ts:
        d["late_steps"] = int(np.count_nonzero(ts["late"]))
    return d


def run_pair(maneuver: str, controller: str, solver: str | None,
             realtime: bool = False) -> dict[str, Any]:
    sil = simulate(RunSpec(maneuver, controller, solver, exact_gap=False))
    mil = simulate_mil(RunSpec(maneuver, controller, solver, exact_gap=False, mil=True,
                               realtime=realtime))
    row: dict[str, Any] = {"maneuver": sil.meta["maneuver"], "controller": controller,
                           "solver": solver or ""}
    row.update(compare(sil.timeseries, mil.timeseries))
    row.update({f"sil_{k}": v for k, v in deadline(sil.timeseries).items()})
    row.update({f"mil_{k}": v for k, v in deadline(mil.timeseries).items()})
    row["can_clamps"] = mil.meta.get("can_clamps", {})
    row["_series"] = (sil.timeseries, mil.timeseries)
    return row


def overlay_figure(row: dict[str, Any], path: Path) -> Path:
    from matplotlib import rc_context

    from experiments.reporting.figure_style import COL2_IN, STYLE

    with rc_context(STYLE):
        return _overlay_figure(row, path, COL2_IN)


def _overlay_figure(row: dict[str, Any], path: Path, width: float) -> Path:
    from experiments.reporting.figure_style import subplots  # a bare Figure: no pyplot, no matplotlib.use

    sil, mil = row["_series"]
    fig, axs = subplots(2, 2, figsize=(width, 4.2), sharex=True)
    t = sil["t"]
    for ax, (c, lab, scale) in zip(axs.flat, [("vx", "$V_x$ [km/h]", 3.6),
                                               ("r", "yaw rate [deg/s]", 180 / np.pi),
                                               ("beta", r"sideslip $\beta$ [deg]", 180 / np.pi),
                                               ("T_em_r", "rear motor torque [N m]", 1.0)], strict=True):
        ax.plot(t, sil[c] * scale, label="SIL", lw=1.4)
        ax.plot(t, mil[c] * scale, "--", label="MIL (CAN)", lw=1.0)
        ax.set_ylabel(lab)
    for ax in axs[1]:
        ax.set_xlabel("t [s]")
    h, lab_ = axs[0, 0].get_legend_handles_labels()
    fig.legend(h, lab_, loc="outside lower center", ncol=2, frameon=False)
    fig.suptitle(f"SIL vs MIL: {row['maneuver']}, {row['controller']} {row['solver']}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with outputs.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=150)
    return path


def cmd_mil(args: argparse.Namespace) -> int:
    from allocators import RegistryError, get
    from experiments.errors import UsageError
    from experiments.sim.maneuvers import ManeuverError, builtin_maneuvers, load_maneuver

    if args.controller == "proposed":
        try:
            get(args.solver)
        except RegistryError as exc:
            raise UsageError(str(exc)) from None
    names = args.maneuver or builtin_maneuvers()
    for n in names:
        try:
            load_maneuver(n)
        except ManeuverError as exc:
            raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else outputs.default_out_dir() / "mil"
    rows = []
    for n in names:
        row = run_pair(n, args.controller, args.solver if args.controller == "proposed" else None,
                       args.realtime)
        overlay_figure(row, out / f"mil_{row['maneuver']}.png")
        row.pop("_series")
        rows.append(row)
        if not args.json:
            print(f"{row['maneuver']:<18} max |SIL-MIL|: vx {row['vx_max_diff_kph']:.3f} kph, "
                  f"r {row['r_max_diff_degps']:.3f} deg/s, beta {row['beta_max_diff_deg']:.3f} deg, "
                  f"T_em_r {row['T_em_r_max_diff_Nm']:.1f} Nm; controller step median "
                  f"{row['mil_ctrl_us_median']:.0f} us, p99 {row['mil_ctrl_us_p99']:.0f} us, "
                  f"overruns {row['mil_overruns']}; CAN clamps {row['can_clamps'] or 'none'}",
                  flush=True)
    outputs.write_json(out / "mil.json", rows)
    if args.json:
        import json

        print(json.dumps(rows, indent=1, default=outputs.to_jsonable))
    else:
        print(f"results: {out}", file=sys.stderr)
    return 0
