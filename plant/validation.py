"""The plant checks of the SPEC as data: :func:`run_checks` returns one :class:`CheckRow` each.

``alloc-bench validate`` prints them. Every check states its drive mode and strategy:

* tire partials: App. C (errata fixed) vs central differences on a combined-slip grid, all
  four App. B surfaces;
* yaw-rate gain: hybrid plant, steady cornering at ~0.25 g (speed held by a PI on the rear
  machine), r/delta vs the linear bicycle model (Eq 1/2 at s = 0, App. A) built from the same
  tires at static loads (axle cornering stiffness ``2 mu Fz Cy By``);
* handling (issue 11 item 9): understeer gradient and characteristic speed, ISO 4138's
  constant-speed method with a slowly increasing steer: hybrid plant at 80 km/h (speed held
  by a PI on the rear machine), handwheel ramp of 4 deg/s; ``K = d(delta - l r/V)/d(a_y)``
  fitted over a_y = 1..3 m/s^2 (the linear range), delta the road-wheel angle (handwheel /
  ratio); ``v_ch = sqrt(l/K)``. For the configured plant and, for reference, the other
  handling option, beside the linear bicycle model (Eq 2 with the tires' cornering stiffness
  at static loads and the steer compliance);
* ISO signs: left steer -> r > 0, ay > 0; left-side braking -> r > 0; drive torque -> s > 0;
* energy: hybrid plant with drag and rolling resistance off, no torque: translational +
  yaw + wheel + driveline kinetic energy over a 5 s coast; and in 2 s of EHB braking the lost
  kinetic energy equals the brake + tire-slip dissipation the plant integrates;
* longitudinal performance vs Table 2: 0-60 mph and 50-70 mph on the 103 kW rear machine alone
  (full-torque request, front machine off: the competition's acceleration events, SPEC); 60-0 mph
  with an *ideal slip-regulating brake* (``ideal`` powertrain: per-wheel brake torque by a fast
  PI on slip holding each wheel at the peak of its pure-slip Fx(s) curve, like a perfect ABS);
  and, for reference, the same stop with locked wheels;
* roll: steady roll angle per g (the cornering run) vs ``Ms hs / (K_phi - Ms hs g)``; the
  roll-over threshold of Eq 116 at 6 deg of roll vs the seed's 12.2 m/s^2;
* half-shaft static twist = torque / stiffness (hybrid, vehicle held by its brakes, rear machine
  torque on); EHB: 80 bar within 50 +- 20 ms of a 180 bar step (``plant.ehb``); battery:
  terminal energy = integral of V I over a cycle (``plant.battery``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np

from plant import chassis as ch
from plant import tire
from plant.params import HANDLING_MODELS, VehicleParams, load_vehicle
from plant.state import MI, N_CMD
from plant.vehicle import Vehicle, command_array

MPH = 0.44704


@dataclass(frozen=True)
class CheckRow:
    name: str
    value: float
    limit: str
    unit: str
    passed: bool
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


# --------------------------------------------------------------------------- tire

def tire_partials_error() -> float:
    """Largest relative error of the App. C partials (errata fixed) against central
    differences, over s in [-0.9, 0.9], alpha in [-0.25, 0.25] rad, on all four surfaces
    (relative to the local value, floored at 1e-3 of the grid's largest partial)."""
    s = np.linspace(-0.9, 0.9, 37)
    al = np.linspace(-0.25, 0.25, 21)
    S, A = (g.ravel() for g in np.meshgrid(s, al))
    fz = np.full(S.size, 5000.0)
    worst = 0.0
    h = 1e-6
    for mu in (1.0, 0.5, 0.2, 0.1):
        coef = np.repeat(tire.coefficients(mu), S.size, axis=0)
        _, _, dfx, dfy = tire.forces_and_partials(S, A, fz, coef)
        fxp, fyp = tire.forces(S + h, A, fz, coef)
        fxm, fym = tire.forces(S - h, A, fz, coef)
        for an, fd in ((dfx, (fxp - fxm) / (2 * h)), (dfy, (fyp - fym) / (2 * h))):
            floor = 1e-3 * np.max(np.abs(fd))
            worst = max(worst, float(np.max(np.abs(an - fd) / np.maximum(np.abs(fd), floor))))
    return worst


# --------------------------------------------------------------------------- helpers

def axle_stiffnesses(params: VehicleParams, mu: float = 1.0) -> tuple[float, float]:
    """Front and rear axle cornering stiffness [N/rad] of the plant's tires at static loads,
    the front one effective through the steer compliance D: ``C_f / (1 + D C_f)``."""
    c = params.chassis
    coef = tire.coefficients(mu, tire.surface_table(params.tires, params.handling))[0]
    fzf = c.mass * c.g * c.b / (2 * c.wheelbase)
    fzr = c.mass * c.g * c.a / (2 * c.wheelbase)
    cf = 2 * tire.cornering_stiffness(fzf, coef)
    cr = 2 * tire.cornering_stiffness(fzr, coef)
    return cf / (1.0 + c.steer_compliance * cf), cr


def bicycle_understeer(params: VehicleParams, mu: float = 1.0) -> float:
    """Understeer gradient of the linear bicycle model (Eq 2 at s = 0) [rad/(m/s^2)]:
    ``K = M (b/C_f - a/C_r) / l`` with :func:`axle_stiffnesses`."""
    c = params.chassis
    cf, cr = axle_stiffnesses(params, mu)
    return c.mass * (c.b / cf - c.a / cr) / c.wheelbase


def bicycle_yaw_gain(params: VehicleParams, speed: float, mu: float = 1.0) -> float:
    """Steady-state r/delta of the linear bicycle model (Eq 1, App. A) with the axle cornering
    stiffnesses of the plant's tires at static loads: ``V / (l + K V^2)``,
    ``K = M (b/C_f - a/C_r) / l`` (Eq 2 at s = 0, stiffness taken positive)."""
    k = bicycle_understeer(params, mu)
    return speed / (params.chassis.wheelbase + k * speed * speed)


def _speed_hold_run(v: Vehicle, speed: float, delta_sw: float, seconds: float) -> np.ndarray:
    """Hybrid plant at constant handwheel angle with the speed held by a PI on the rear machine
    (front machine off). Returns the measurement rows."""
    v.reset(speed=speed)
    n = int(round(seconds / v.dt))
    out = np.zeros((n, len(MI)))
    cmd = np.zeros(N_CMD)
    cmd[0] = delta_sw
    integ = 0.0
    m = v.reset(speed=speed).values
    for k in range(n):
        e = speed - m[MI["vx"]]
        integ += e * v.dt
        cmd[2] = 400.0 * e + 200.0 * integ  # Nm at the motor per m/s (chosen: ~1 s settling)
        m = v.step_array(cmd)
        out[k] = m
    return out


def understeer_gradient(params: VehicleParams, speed: float = 80 / 3.6,
                        rate_sw: float = math.radians(4.0), seconds: float = 16.0,
                        ay_fit: tuple[float, float] = (1.0, 3.0)) -> dict[str, float]:
    """ISO 4138 constant speed, slowly increasing steer (module docstring). Returns ``K``
    [rad/(m/s^2)], ``K_deg_g`` (road wheel), ``K_sw_deg_g`` (handwheel), ``v_char`` [m/s]
    (``sqrt(l/|K|)``: characteristic speed if K > 0, critical speed if K < 0)."""
    v = Vehicle(params, powertrain="hybrid")
    m = v.reset(speed=speed).values
    n = int(round(seconds / v.dt))
    cmd = np.zeros(N_CMD)
    integ = 0.0
    ay = np.empty(n)
    und = np.empty(n)
    lw = params.chassis.wheelbase
    for k in range(n):
        cmd[0] = rate_sw * k * v.dt
        e = speed - m[MI["vx"]]
        integ += e * v.dt
        cmd[2] = 400.0 * e + 200.0 * integ  # as _speed_hold_run
        m = v.step_array(cmd)
        ay[k] = m[MI["ay"]]
        und[k] = m[MI["delta"]] - lw * m[MI["r"]] / max(m[MI["vx"]], 1.0)
    sel = (ay >= ay_fit[0]) & (ay <= ay_fit[1])
    if sel.sum() < 100:
        raise RuntimeError("understeer_gradient: the ramp did not cover the fit range")
    kk = float(np.polyfit(ay[sel], und[sel], 1)[0])
    g = params.chassis.g
    return {"K": kk, "K_deg_g": math.degrees(kk * g),
            "K_sw_deg_g": math.degrees(kk * g) * params.steering.ratio,
            "v_char": math.sqrt(lw / abs(kk)) if kk != 0.0 else math.inf}


def with_handling(params: VehicleParams, model: str) -> VehicleParams:
    """``params`` with the handling option ``model`` (the [handling] values kept)."""
    hd = dataclasses.replace(params.handling, model=model)
    comp = hd.compliance_f if model == "suv" else 0.0
    return params.replace(handling=hd, chassis={"steer_compliance": comp})


def check_handling(params: VehicleParams) -> list[CheckRow]:
    rows = []
    models = [params.handling.model] + [m for m in HANDLING_MODELS
                                        if m != params.handling.model]
    for i, model in enumerate(models):
        p = with_handling(params, model)
        r = understeer_gradient(p)
        kb = bicycle_understeer(p)
        suffix = "" if i == 0 else f"_{model}_option"
        if model == "suv":
            lim, ok = "2..5 (SUV)", 2.0 <= r["K_deg_g"] <= 5.0
        else:
            lim, ok = "|x| <= 0.5 (neutral)", abs(r["K_deg_g"]) <= 0.5
        rows.append(CheckRow(f"understeer_gradient_80kph{suffix}", r["K_deg_g"], lim,
                             "deg/g", ok,
                             f"handling {model}: road wheel, ISO 4138 constant speed 80 km/h, "
                             f"a_y 1-3 m/s^2; {r['K_sw_deg_g']:.1f} deg/g at the handwheel; "
                             f"K = {r['K']:.2e} s^2/m (rad per m/s^2); linear bicycle model "
                             f"{math.degrees(kb * p.chassis.g):.2f} deg/g"))
        kind = "characteristic" if r["K"] > 0 else "critical"
        vch = 3.6 * r["v_char"]
        rows.append(CheckRow(f"characteristic_speed{suffix}", vch,
                             "60..110 (SUV)" if model == "suv" else "> 300 (neutral)", "kph",
                             (60.0 <= vch <= 110.0) if model == "suv" else vch > 300.0,
                             f"handling {model}: {kind} speed sqrt(l/|K|)"))
    return rows


def _energy(v: Vehicle, m: np.ndarray) -> float:
    """Kinetic energy [J]: body (translation + yaw), wheels, drivelines (Eq 20's inertia)."""
    p = v.params
    c = p.chassis
    e = 0.5 * c.mass * (m[MI["vx"]] ** 2 + m[MI["vy"]] ** 2) + 0.5 * c.Izz * m[MI["r"]] ** 2
    om = np.array([m[MI[f"omega_{w}"]] for w in ("fl", "fr", "rl", "rr")])
    e += 0.5 * p.wheel.I_w * float(np.sum(om**2))
    x = v.state
    from plant.state import S_DF, S_DR

    for key, s0 in (("drive_f", S_DF), ("drive_r", S_DR)):
        if key in v.components:
            i11, i12 = v.components[key].inertia_matrix
            wl, wr = x[s0], x[s0 + 1]
            e += 0.5 * (i11 * wl * wl + 2 * i12 * wl * wr + i11 * wr * wr)
    return float(e)


def _roll_energy(params: VehicleParams, m: np.ndarray) -> float:
    """Roll kinetic + potential energy and the lateral-roll cross term of Eq 43/50 [J]."""
    c = params.chassis
    ms_hs = (c.mass - c.unsprung_mass) * c.h_s
    phi, p, vy = m[MI["phi"]], m[MI["p"]], m[MI["vy"]]
    return (0.5 * c.Ixx * p * p - ms_hs * math.cos(phi) * p * vy
            + 0.5 * (c.K_phi_f + c.K_phi_r) * phi * phi + ms_hs * c.g * (math.cos(phi) - 1.0))


# --------------------------------------------------------------------------- checks

def check_cornering(params: VehicleParams) -> tuple[list[CheckRow], dict[str, float]]:
    rows = []
    info: dict[str, float] = {}
    c = params.chassis
    for speed in (15.0, 25.0):
        v = Vehicle(params, powertrain="hybrid")
        ay_target = 0.25 * c.g
        delta = ay_target / speed * c.wheelbase / speed  # neutral-steer estimate
        out = _speed_hold_run(v, speed, delta * params.steering.ratio, 6.0)
        last = out[-500:].mean(axis=0)
        gain = last[MI["r"]] / last[MI["delta"]]
        ref = bicycle_yaw_gain(params, last[MI["vx"]])
        err = gain / ref - 1.0
        rows.append(CheckRow(f"yaw_gain_{speed:.0f}mps_vs_bicycle", 100 * err, "|x| <= 5",
                             "%", abs(err) <= 0.05,
                             f"ay = {last[MI['ay']] / c.g:.2f} g, r/delta = {gain:.3f} 1/s"))
        info[f"phi_per_ay_{speed:.0f}"] = last[MI["phi"]] / last[MI["ay"]]
    grad = ch.roll_gradient(c)
    sim = info["phi_per_ay_25"]
    rows.append(CheckRow("roll_gradient_vs_stiffness", 100 * (sim / grad - 1.0), "|x| <= 5", "%",
                         abs(sim / grad - 1.0) <= 0.05,
                         f"{math.degrees(sim * c.g):.2f} deg/g simulated, "
                         f"{math.degrees(grad * c.g):.2f} deg/g from Ms hs/(K - Ms hs g)"))
    return rows, info


def check_signs(params: VehicleParams) -> CheckRow:
    v = Vehicle(params, powertrain="hybrid")
    ok = []
    v.reset(speed=20.0)
    o = v.run(np.tile(command_array(delta_sw=math.radians(30)), (800, 1)))[-1]
    ok.append(o[MI["r"]] > 0 and o[MI["ay"]] > 0)
    v.reset(speed=20.0)
    o = v.run(np.tile(command_array(T_ehb=[600.0, 0.0, 400.0, 0.0]), (800, 1)))[-1]
    ok.append(o[MI["r"]] > 0)
    v.reset(speed=20.0)
    o = v.run(np.tile(command_array(T_em_f=100.0, T_em_r=100.0), (300, 1)))[-1]
    ok.append(min(o[MI[f"s_{w}"]] for w in ("fl", "fr", "rl", "rr")) > 0)
    return CheckRow("iso_signs", float(sum(ok)), "= 3", "checks", all(ok),
                    "left steer: r, ay > 0; left brakes: r > 0; drive torque: s > 0")


def check_energy(params: VehicleParams) -> list[CheckRow]:
    p0 = params.replace(chassis={"drag_on": 0.0, "rr_on": 0.0})
    v = Vehicle(p0, powertrain="hybrid")
    m0 = v.reset(speed=25.0).values.copy()
    e0 = _energy(v, m0)
    o = v.run(np.zeros((5000, N_CMD)))
    e1 = _energy(v, o[-1])
    coast = abs(e1 - e0) / e0
    # braking: kinetic energy lost = brake + tire-slip dissipation
    m0 = v.reset(speed=25.0).values.copy()
    e0 = _energy(v, m0)
    o = v.run(np.tile(command_array(T_ehb=[1500.0, 1500.0, 700.0, 700.0]), (2000, 1)))
    e1 = _energy(v, o[-1])
    diss = o[-1][MI["e_brake"]] + o[-1][MI["e_tire"]]
    bal = abs((e0 - e1) - diss) / (e0 - e1)
    # cornering (roll damping off too): kinetic + roll energy + tire-slip dissipation
    p1 = params.replace(chassis={"drag_on": 0.0, "rr_on": 0.0, "C_phi_f": 0.0, "C_phi_r": 0.0})
    w = Vehicle(p1, powertrain="ideal")
    e0c = _energy(w, w.reset(speed=25.0).values) + _roll_energy(p1, w.reset(speed=25.0).values)
    n = 4000
    t = np.arange(n) * w.dt
    cmds = np.zeros((n, N_CMD))
    cmds[:, 0] = np.where(t < 2.5, math.radians(60) * np.sin(2 * np.pi * t / 2.5), 0.0)
    oc = w.run(cmds)
    worst = 0.0
    for m in oc[::100]:
        e = _energy(w, m) + _roll_energy(p1, m) + m[MI["e_tire"]]
        worst = max(worst, abs(e - e0c) / e0c)
    return [
        CheckRow("energy_coast_5s", 100 * coast, "<= 0.5", "%", coast <= 0.005,
                 "hybrid, drag and rolling resistance off, no torque, 25 m/s"),
        CheckRow("energy_balance_braking", 100 * bal, "<= 0.5", "%", bal <= 0.005,
                 f"lost {(e0 - e1) / 1e3:.1f} kJ vs brake + tire {diss / 1e3:.1f} kJ"),
        CheckRow("energy_balance_lane_change", 100 * worst, "<= 0.5", "%", worst <= 0.005,
                 f"25 m/s, 60 deg handwheel sine, roll damping off; tire slip dissipated "
                 f"{oc[-1][MI['e_tire']] / 1e3:.0f} kJ (residual: the seed's neglected "
                 f"yaw-roll coupling terms)"),
    ]


def _crossing_time(t: np.ndarray, v: np.ndarray, level: float) -> float:
    idx = np.nonzero(v >= level)[0]
    if idx.size == 0:
        return math.inf
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - v[k - 1]) * (t[k] - t[k - 1]) / (v[k] - v[k - 1]))


def check_acceleration(params: VehicleParams) -> list[CheckRow]:
    v = Vehicle(params, powertrain="hybrid")
    v.reset(speed=0.0, soc=0.8)
    n = 25000
    o = v.run(np.tile(command_array(T_em_r=1.0e4), (n, 1)))  # full request, clipped by the plant
    t = o[:, MI["t"]]
    vx = o[:, MI["vx"]]
    t060 = _crossing_time(t, vx, 60 * MPH)
    t5070 = _crossing_time(t, vx, 70 * MPH) - _crossing_time(t, vx, 50 * MPH)
    return [
        CheckRow("accel_0_60mph", t060, "10 +- 1", "s", abs(t060 - 10.0) <= 1.0,
                 "103 kW rear machine alone, full torque (Table 2 actual: 10 s)"),
        CheckRow("accel_50_70mph", t5070, "5.8 +- 0.8", "s", abs(t5070 - 5.8) <= 0.8,
                 "103 kW rear machine alone, full torque (Table 2 actual: 5.8 s)"),
    ]


def _peak_slip(mu: float, fz: float = 5000.0) -> float:
    c = tire.coefficients(mu)[0]
    s = np.linspace(0.0, 1.0, 2001)
    return float(s[np.argmax(tire.fx_curve(s, 0.0, fz, c))])


def stopping_distance(params: VehicleParams, strategy: str = "peak_slip",
                      speed: float = 60 * MPH, mu: float = 1.0) -> float:
    """60-0 mph [m] on the ``ideal`` powertrain. ``peak_slip``: per-wheel PI on slip holding
    the peak of the pure-slip Fx(s) curve (an ideal ABS); ``locked``: 4500 Nm on every wheel
    (well over r_w mu Fz)."""
    v = Vehicle(params, powertrain="ideal", mu=mu)
    m = v.reset(speed=speed).values
    s_star = -_peak_slip(mu)
    r_w = params.wheel.r_w
    tb = np.zeros(4)
    integ = np.zeros(4)
    cmd = np.zeros(N_CMD)
    x0 = m[MI["x"]]
    for _ in range(20000):
        if m[MI["vx"]] < 0.05:
            break
        if strategy == "locked":
            tb[:] = 4500.0
        else:
            s = m[MI["s_fl"]:MI["s_fl"] + 4]
            fz = m[MI["Fz_fl"]:MI["Fz_fl"] + 4]
            e = s - s_star  # > 0: too little braking
            integ += e * v.dt
            # feed-forward mu Fz r_w (the peak force), PI on the slip error (chosen gains)
            tb = np.clip(mu * fz * r_w + 2.0e4 * e + 4.0e5 * integ, 0.0, 6000.0)
        cmd[3:7] = tb
        m = v.step_array(cmd)
    return float(m[MI["x"]] - x0)


def check_braking(params: VehicleParams) -> list[CheckRow]:
    d = stopping_distance(params, "peak_slip")
    dl = stopping_distance(params, "locked")
    return [
        CheckRow("brake_60_0mph_peak_slip", d, "37 +- 4", "m", abs(d - 37.0) <= 4.0,
                 "ideal slip-regulating brake at the dry peak slip (Table 2 actual: 37 m)"),
        CheckRow("brake_60_0mph_locked", dl, "44 +- 4", "m", abs(dl - 44.0) <= 4.0,
                 "all wheels locked (SPEC: ~0.83 g, ~44 m on the App. B dry tire)"),
    ]


def check_rollover(params: VehicleParams) -> CheckRow:
    ay = ch.rollover_ay(params.chassis, math.radians(6.0))
    return CheckRow("rollover_ay_eq116_6deg", ay, "12.2 +- 0.5", "m/s^2", abs(ay - 12.2) <= 0.5,
                    "Eq 116 at 6 deg roll; seed Section 5.6: 12.2 m/s^2")


def check_shaft_twist(params: VehicleParams) -> CheckRow:
    v = Vehicle(params, powertrain="hybrid")
    v.reset(speed=0.0)
    t_em = 150.0
    o = v.run(np.tile(command_array(T_em_r=t_em, T_ehb=[3000.0] * 4), (2000, 1)))[-1]
    dp = v.components["drive_r"]
    from plant.driveline import static_twist

    expected = static_twist(0.5 * dp.i_main * o[MI["T_em_r"]], dp)
    err = o[MI["twist_rl"]] / expected - 1.0
    return CheckRow("halfshaft_static_twist", 100 * err, "|x| <= 1", "%", abs(err) <= 0.01,
                    f"rear machine {t_em:.0f} Nm against held brakes: "
                    f"{math.degrees(o[MI['twist_rl']]):.3f} deg vs T/k_hs")


def check_ehb() -> CheckRow:
    from plant.ehb import ehb_step_response, time_to_pressure

    t, p = ehb_step_response(180.0, t_end=0.25, dt=1e-4, wheel=0)
    t80 = 1e3 * time_to_pressure(t, p, 80.0)
    return CheckRow("ehb_80bar_after_180bar_step", t80, "50 +- 20", "ms", abs(t80 - 50.0) <= 20.0,
                    "front caliper, Fig 30 (plant.ehb)")


def check_battery() -> CheckRow:
    from plant.battery import battery_energy_check

    rng = np.random.default_rng(7)
    dt = 0.05
    n = int(600 / dt)
    power = np.repeat(rng.uniform(-80e3, 150e3, n // 100), 100) + rng.normal(0.0, 5e3, n)
    r = battery_energy_check(power, dt, soc0=0.9)
    err = r["rel_err_stored"]
    return CheckRow("battery_energy_vs_int_VI", err, "<= 1e-6", "rel", err <= 1e-6,
                    "10 min seeded cycle: SOC-swing energy = int V I + int R I^2 (plant.battery)")


def run_checks(params: VehicleParams | None = None) -> list[CheckRow]:
    """All plant checks, in the SPEC's order."""
    p = load_vehicle() if params is None else params
    err = tire_partials_error()
    rows = [CheckRow("tire_partials_vs_fd", err, "<= 1e-5", "rel", err <= 1e-5,
                     "App. C with N1 and N5 fixed, 4 surfaces")]
    corner, _ = check_cornering(p)
    rows += corner[:2]
    rows.append(check_signs(p))
    rows += check_energy(p)
    rows += check_acceleration(p)
    rows += check_braking(p)
    rows.append(corner[2])
    rows += check_handling(p)
    rows.append(check_rollover(p))
    rows.append(check_shaft_twist(p))
    rows.append(check_ehb())
    rows.append(check_battery())
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run_checks():
        print(f"{r.name:<32} {r.value:>12.6g}  {r.limit:<14} {r.unit:<6} "
              f"{'pass' if r.passed else 'FAIL'}  {r.note}")
