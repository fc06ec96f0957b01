"""Issue 17's closing figures: allocation error under each fault, roll margin with and without
the roll row, per allocator.

    .venv/bin/python examples/faults_and_roll.py [--solvers active_set,osqp,fixed_point]
                                                 [--w-roll 100]

Runs the proposed VSC on the fault built-ins (and their fault-free maneuvers, for reference)
and on the NHTSA fishhook with ``[allocation] roll_row`` off and on (a variant of the package's
vsc.toml's gains with ``roll_row = true`` and the given ``w_roll``), and prints two Markdown tables.
The same runs from the CLI: ``alloc-bench --maneuver lane_change_dry_motor_r_lost,
j_turn_wet_brake_fl_stuck,fishhook_dry --controller proposed --powertrain hybrid --solver
active_set,osqp``, ``alloc-bench --maneuver lane_change_dry_hub_motor_rl_stuck --controller
proposed --powertrain hub --solver active_set,osqp`` and, for the row, ``--vsc
default,roll_row,roll_row_strong`` (the built-in variants; the report's "Parameter variants"
table compares them per allocator).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from experiments import numba_cache

numba_cache.configure()

from experiments.sim.kpis import compute_kpis  # noqa: E402
from experiments.sim.loop import simulate  # noqa: E402
from experiments.sim.spec import RunSpec  # noqa: E402

FAULTS = (("lane_change_dry_motor_r_lost", "lane_change_dry", "hybrid"),
          ("j_turn_wet_brake_fl_stuck", "j_turn_wet", "hybrid"),
          ("lane_change_dry_hub_motor_rl_stuck", "lane_change_dry", "hub"))


def _k(man: str, solver: str, vsc: str | None = None, faults_of: dict | None = None,
       powertrain: str = "hybrid") -> dict:
    """KPIs of one run; ``faults_of``: another run's meta whose fault window the fault KPIs
    of this (fault-free) run use, for the reference."""
    r = simulate(RunSpec(man, "proposed", solver, powertrain, exact_gap=False, vsc_file=vsc))
    meta = r.meta if faults_of is None else dict(r.meta, faults=faults_of["faults"])
    k = compute_kpis(r.timeseries, meta)
    k["meta"] = r.meta
    return k


def _f(x: float | None, spec: str = "{:.2f}") -> str:
    return "-" if x is None else spec.format(x)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", default="active_set,osqp,fixed_point")
    ap.add_argument("--w-roll", default="100.0")
    a = ap.parse_args()
    solvers = a.solvers.split(",")
    print("| maneuver | allocator | Fx err rms [N] (no fault) | Mz err rms [N m] (no fault) | "
          "alloc err rms (no fault) | r err rms [deg/s] (no fault) | beta max [deg] (no fault) |")
    print("|---|---|---|---|---|---|---|")
    for man, base, pt in FAULTS:
        for sv in solvers:
            k = _k(man, sv, powertrain=pt)
            k0 = _k(base, sv, faults_of=k["meta"], powertrain=pt)
            cells = [f"{_f(k[c], '{:.0f}')} ({_f(k0[c], '{:.0f}')})" for c in
                     ("fault_fx_err_rms", "fault_mz_err_rms", "fault_alloc_err_rms")]
            print(f"| {man} | {sv} | {' | '.join(cells)} | "
                  f"{_f(k['r_err_rms_degs'])} ({_f(k0['r_err_rms_degs'])}) | "
                  f"{_f(k['beta_max_deg'])} ({_f(k0['beta_max_deg'])}) |")
    # a variant of the built-in gains: the roll row on at the given weight
    text = (f'base = "vsc:variants/roll_row.toml"\n[allocation]\n'
            f"w_roll = {float(a.w_roll)!r}\n")
    with tempfile.TemporaryDirectory() as d:
        vsc = str(Path(d) / "vsc_roll.toml")
        Path(vsc).write_text(text)
        print()
        print("| allocator | roll row | roll-over margin [-] | ay max [m/s^2] | phi max [deg] | "
              "r err rms [deg/s] | vx err max [kph] | beta max [deg] |")
        print("|---|---|---|---|---|---|---|---|")
        for sv in solvers:
            for row, f in (("off", None), (f"on (w_roll {a.w_roll})", vsc)):
                k = _k("fishhook_dry", sv, f)
                print(f"| {sv} | {row} | {_f(k['rollover_margin'], '{:.3f}')} | "
                      f"{_f(k['ay_max'])} | {_f(k['phi_max_deg'])} | {_f(k['r_err_rms_degs'])} | "
                      f"{_f(k['vx_err_max_kph'])} | {_f(k['beta_max_deg'])} |")


if __name__ == "__main__":
    main()
