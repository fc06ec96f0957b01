"""Unit and one-line description of every time-series column (Parquet field metadata).

:func:`describe` answers for every column the closed loop writes (``plant.vehicle``'s
measurements, ``experiments.sim.step_kernels.EXTRA_COLUMNS``, ``alloc_status``, ``ctrl_ns``, ``bus_ns``,
``late``); ``*`` stands for a wheel (fl, fr, rl, rr) or an axle (f, r). An unknown column is
an error, so a new column cannot reach a file undocumented (``tests/test_outputs.py``).
SI units and radians (SPEC "Outputs"); ``1`` = dimensionless. The columns of a run's
``problems.parquet`` (``alloc-bench run --record-problems``) are in
``experiments.sim.problem_log.COLUMNS``.
"""

from __future__ import annotations

__all__ = ["COLUMNS", "describe", "field_metadata"]

WHEELS = ("fl", "fr", "rl", "rr")
AXLES = ("f", "r")

# name -> (unit, description); a name ending in "_*" is per wheel, "_@" per axle
COLUMNS: dict[str, tuple[str, str]] = {
    "t": ("s", "time at the end of the control step"),
    "x": ("m", "CG position, earth x (ISO 8855)"),
    "y": ("m", "CG position, earth y (left positive)"),
    "psi": ("rad", "yaw angle"),
    "vx": ("m/s", "longitudinal speed of the CG, body frame"),
    "vy": ("m/s", "lateral speed of the CG, body frame"),
    "r": ("rad/s", "yaw rate (positive turning left)"),
    "beta": ("rad", "sideslip angle at the CG, atan(vy/vx)"),
    "ax": ("m/s^2", "longitudinal acceleration of the CG, sum(F)/M"),
    "ay": ("m/s^2", "lateral acceleration of the CG, sum(F)/M"),
    "phi": ("rad", "roll angle"),
    "p": ("rad/s", "roll rate"),
    "delta_sw": ("rad", "handwheel angle (positive left)"),
    "delta": ("rad", "road-wheel angle, handwheel / steering ratio"),
    "s_*": ("1", "longitudinal slip (r_w omega - V) / V, traction positive"),
    "Fx_*": ("N", "tire longitudinal force, wheel frame"),
    "Fy_*": ("N", "tire lateral force, wheel frame"),
    "Fz_*": ("N", "tire normal load"),
    "omega_*": ("rad/s", "wheel spin speed"),
    "T_ehb_*": ("N m", "EHB disc torque magnitude (Eq 28)"),
    "p_*": ("Pa", "EHB caliper pressure, gauge"),
    "T_em_@": ("N m", "actual axle motor torque (Eq 18; hub: the sum of the axle's two wheel "
               "motors, at the wheels)"),
    "T_em_*": ("N m", "actual torque of the wheel's hub motor (Eq 18, at the wheel; 0 unless "
               "the powertrain is hub)"),
    "T_em_cmd_*": ("N m", "hub motor torque request after the envelope and battery clip (0 "
                   "unless hub)"),
    "I_inv_*": ("A", "DC current of the hub motor's inverter, its electrical power over the pack "
                "voltage, positive discharging (0 unless hub)"),
    "I_batt": ("A", "battery current, positive discharging"),
    "soc": ("1", "battery state of charge"),
    "twist_@": ("rad", "mean half-shaft twist of the axle (0 for hub: no half-shafts)"),
    "alpha_*": ("rad", "tire slip angle"),
    "V_*": ("m/s", "wheel-plane speed (Eq 37-40)"),
    "mu_*": ("1", "true road adhesion coefficient under the wheel"),
    "T_hs_*": ("N m", "half-shaft torque on the wheel (hub: the wheel motor's)"),
    "T_b_*": ("N m", "brake torque acting, signed against the spin"),
    "twist_*": ("rad", "half-shaft twist of the wheel's shaft"),
    "T_em_@_cmd": ("N m", "motor torque request after the envelope and battery clip (hub: the "
                   "axle's two wheel motors' sum)"),
    "omega_em_@": ("rad/s", "motor speed (engine speed in omega_em_f for the conventional car; "
                   "hub: the faster wheel of the axle)"),
    "V_batt": ("V", "battery terminal voltage"),
    "P_batt": ("W", "battery power, positive discharging"),
    "p_acc": ("Pa", "EHB accumulator pressure, gauge"),
    "T_eng": ("N m", "actual engine torque"),
    "e_brake": ("J", "brake heat since the start"),
    "e_batt": ("J", "battery energy, integral of V I since the start"),
    "e_fuel": ("J", "fuel energy since the start (Eq 8 integrand)"),
    "e_tire": ("J", "tire slip losses since the start"),
    "gear": ("-", "gear of the conventional car's automatic (1..6, steps at shifts); 0 otherwise"),
    "r_des": ("rad/s", "desired yaw rate of the nominal reference (Eq 4-5): what every controller's KPIs use"),
    "r_des_ctrl": ("rad/s", "the controller's own yaw-rate target (the proposed VSC raises k_us while |beta| > Eq 7)"),
    "vx_des": ("m/s", "desired speed (the driver's target or Eq 63)"),
    "beta_max": ("rad", "Eq 7 sideslip limit of the true road (the KPIs' limit)"),
    "beta_max_ctrl": ("rad", "Eq 7 sideslip limit as the controller sees it"),
    "vsc_active": ("bool", "the stability controller intervenes this step"),
    "accelerator": ("1", "accelerator pedal, 0..1"),
    "brake": ("1", "brake pedal, 0..1"),
    "kpi_window": ("bool", "step inside the KPI window (from the first departure from cruising)"),
    "Fx_des": ("N", "demanded net longitudinal force of the high-level SMC"),
    "Mz_des": ("N m", "demanded yaw moment of the high-level SMC"),
    "s_des_*": ("1", "wheel slip the allocation asks for (the result used)"),
    "slip_bound_*": ("1", "allocation slip bound u_thr (Eq 92 as defined in vsc/allocation_step)"),
    "alloc_call_ns": ("ns", "wall time of the Python Allocator.allocate call (Python driver; "
                      "NaN from the compiled driver)"),
    "alloc_compute_ns": ("ns", "the allocator's own compute time: the in-house kernel's time, "
                         "an external solver's reported solve time (-1: none reported)"),
    "alloc_iter": ("1", "iterations of the allocation call (the allocator's own definition)"),
    "alloc_flops": ("1", "floating-point operations of the allocation call"),
    "alloc_gap": ("1", "relative objective gap of the result to the exact reference"),
    "alloc_viol": ("1", "bound violation of the result as the allocator returned it"),
    "alloc_err": ("N or N m", "allocation error |B u - v| of the result used"),
    "alloc_fallback": ("bool", "the call failed a check or reported failure: fallback used"),
    "alloc_polished": ("bool", "the answer is the certificate's KKT point from the solver's "
                       "active set, not the solver's own (allocators/verify.py)"),
    "alloc_raw_gap": ("1", "relative objective gap of the solver's own answer (alloc_gap unless "
                      "alloc_polished)"),
    "alloc_status": ("text", "status of the allocation call (optimal, max_iter, infeasible, "
                     "failed; empty: no call)"),
    "ctrl_ns": ("ns", "wall time of the controller step"),
    "bus_ns": ("ns", "wall time of the CAN encode/decode of the step (MIL)"),
    "late": ("bool", "the step ended after its wall-clock slot (realtime)"),
}


def describe(name: str) -> tuple[str, str]:
    """``(unit, description)`` of a time-series column; KeyError for an unknown one."""
    hit = COLUMNS.get(name)
    if hit is not None:
        return hit
    for w in WHEELS:
        if name.endswith("_" + w):
            hit = COLUMNS.get(name[: -len(w)] + "*")
            if hit is not None:
                return hit[0], f"{hit[1]} ({w})"
    for a in AXLES:
        for suffix in ("", "_cmd"):
            tail = f"_{a}{suffix}"
            if name.endswith(tail):
                hit = COLUMNS.get(name[: -len(tail)] + "_@" + suffix)
                if hit is not None:
                    return hit[0], f"{hit[1]} ({'front' if a == 'f' else 'rear'} axle)"
    raise KeyError(f"column {name!r} has no unit and description in experiments/sim/columns.py")


def field_metadata(name: str) -> dict[bytes, bytes]:
    """Parquet field metadata of a column: ``unit`` and ``description``."""
    unit, desc = describe(name)
    return {b"unit": unit.encode(), b"description": desc.encode()}
