"""Vehicle body derivative: chassis (Eq 41-56) + four wheels (Eq 29, 32-40) + tires (Eq 30-31).

One njit function, :func:`body_deriv`, maps the body state and the wheel torques (half-shaft
torque and brake-torque magnitude per wheel, from whatever powertrain) to the state
derivatives and the auxiliary outputs (forces, loads, speeds). ``plant.vehicle`` composes it
with the powertrain and brake components and integrates the whole.

Steer compliance (plant option ``[handling] model = "suv"``, issue 11 item 9): the front
road wheels give way to their lateral force, ``delta_eff = delta - D (Fy_fl + Fy_fr)`` with
``D = ChassisParams.steer_compliance`` [rad/N], from the forces of the present state (no
algebraic loop: Fy depends on the transient slip angle, a state). ``delta_eff`` drives the
wheel kinematics and the force resolution; the measured ``delta`` stays the commanded
road-wheel angle (handwheel / ratio), as a steering-angle sensor reports. D = 0 (App. B
default) leaves everything as before.

Body state layout (ISO axes, SI): ``X, Y, psi, vx, vy, r, phi, p, ax_f, ay_f`` (chassis, see
``plant.chassis``), then ``omega[4]`` (wheel spin), ``s[4]`` (transient slip, Eq 36),
``alpha[4]`` (transient slip angle).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant import chassis as ch
from plant import tire
from plant import wheel as wh
from plant.params import WheelParams, field_index

W_RW = field_index(WheelParams, "r_w")
W_IW = field_index(WheelParams, "I_w")
W_SX = field_index(WheelParams, "sigma_x")
W_SY = field_index(WheelParams, "sigma_y")
W_VLOW = field_index(WheelParams, "v_low")
W_VREL = field_index(WheelParams, "v_relax")
W_CLOW = field_index(WheelParams, "c_low")
W_OMB = field_index(WheelParams, "omega_brake")

OM = ch.N_CHASSIS  # omega[4]
SL = OM + 4  # s[4]
AL = SL + 4  # alpha[4]
N_BODY = AL + 4

# auxiliary outputs written by body_deriv
A_FX = 0  # [4] tire-frame longitudinal force
A_FY = 4  # [4] tire-frame lateral force
A_FZ = 8  # [4] normal load (Eq 53-56)
A_V = 12  # [4] wheel-plane speed (Eq 37-40)
A_VLAT = 16  # [4] contact lateral speed in the wheel frame
A_TB = 20  # [4] brake torque actually acting (signed, opposing the spin)
A_AX = 24
A_AY = 25
A_PBRAKE = 26  # power dissipated in the brakes [W] (>= 0)
A_PSHAFT = 27  # power delivered by the half-shafts to the wheels [W]
A_PTIRE = 28  # power dissipated in the contact patches (slip) [W] (>= 0 in steady slip)
N_AUX = 29


@njit(cache=True)
def body_deriv(x: np.ndarray, delta: float, t_shaft: np.ndarray, t_brake: np.ndarray,
               pc: np.ndarray, pw: np.ndarray, coef: np.ndarray,
               dx: np.ndarray, aux: np.ndarray, rates: bool = True) -> None:
    """Derivatives of the body states ``x[0:N_BODY]`` into ``dx[0:N_BODY]``.

    ``delta`` road-wheel angle of both front wheels [rad, + left]; ``t_shaft[4]`` half-shaft
    torque on each wheel (+ drives forward); ``t_brake[4]`` brake torque magnitudes >= 0;
    ``pc = pack(ChassisParams)``, ``pw = pack(WheelParams)``, ``coef`` tire rows (4, NCOEF).
    ``rates=False``: the auxiliaries only (forces, loads, speeds, ``ax, ay``, powers; what the
    measurements need), ``dx`` untouched: no slip, spin or chassis rates."""
    a = pc[ch.P_A]
    b = pc[ch.P_L] - a
    track = pc[ch.P_T]
    r_w = pw[W_RW]
    i_w = pw[W_IW]
    v_low = pw[W_VLOW]
    v_rel = pw[W_VREL]
    omb = pw[W_OMB]
    vp = aux[A_V:A_V + 4]
    vl = aux[A_VLAT:A_VLAT + 4]
    fx = aux[A_FX:A_FX + 4]
    fy = aux[A_FY:A_FY + 4]
    fz = aux[A_FZ:A_FZ + 4]
    ch.normal_loads(pc, x[ch.PHI], x[ch.P], x[ch.AXF], x[ch.AYF], fz)  # Eq 53-56
    for i in range(4):  # Eq 30-31 (state only: slip, slip angle, load)
        fx[i], fy[i] = tire.fx_fy(x[SL + i], x[AL + i], fz[i], coef[i])
    dc = pc[ch.P_COMPL]
    if dc != 0.0:
        # lumped front steer compliance (plant option "suv"): the road wheels give way to
        # their lateral force, delta_eff = delta - D (Fy_fl + Fy_fr)
        delta = delta - dc * (fy[0] + fy[1])
    wh.kinematics(x[ch.VX], x[ch.VY], x[ch.R], delta, a, b, track, vp, vl)  # Eq 37-40
    f_rr = pc[ch.P_FRR] * pc[ch.P_RR]
    pbrake = 0.0
    pshaft = 0.0
    ptire = 0.0
    for i in range(4):
        s = x[SL + i]
        al = x[AL + i]
        om = x[OM + i]
        fxi = fx[i]
        fyi = fy[i]
        # low-speed contact damping (zero above v_relax), total force kept within mu Fz
        cl = pw[W_CLOW] * max(0.0, 1.0 - abs(vp[i]) / v_rel)
        if cl > 0.0:
            fmax = coef[i, tire.C_MU] * fz[i]
            fxi = min(max(fxi + cl * (r_w * om - vp[i]), -fmax), fmax)
            fyi = min(max(fyi - cl * vl[i], -fmax), fmax)
        fx[i] = fxi
        fy[i] = fyi
        sg = wh.friction_sign(om, omb)
        tb = t_brake[i] * sg
        aux[A_TB + i] = tb
        pbrake += tb * om
        pshaft += t_shaft[i] * om
        # power lost at the contact: wheel gives -r Fx omega, body takes Fx V + Fy v_lat
        ptire += fxi * (r_w * om - vp[i]) - fyi * vl[i]
        if rates:
            t_roll = f_rr * fz[i] * r_w  # rolling resistance as a contact moment
            dx[OM + i] = (t_shaft[i] - tb - t_roll * sg - r_w * fxi) / i_w  # Eq 29
            dx[SL + i] = wh.slip_rate(s, om, vp[i], r_w, pw[W_SX], v_low, v_rel)  # Eq 36
            dx[AL + i] = wh.alpha_rate(al, vp[i], vl[i], pw[W_SY], v_low, v_rel)  # Eq 32-35
    sfx, sfy, smz = ch.body_forces(fx, fy, delta, a, b, track)  # Eq 42, 44, 49
    if rates:
        ax, ay = ch.chassis_deriv(pc, x, sfx, sfy, smz, dx)  # Eq 41, 43, 47-52
    else:  # chassis_deriv's ax, ay alone
        ax = (sfx - ch.aero_drag(pc, x[ch.VX])) / pc[ch.P_M]
        ay = sfy / pc[ch.P_M]
    aux[A_AX] = ax
    aux[A_AY] = ay
    aux[A_PBRAKE] = pbrake
    aux[A_PSHAFT] = pshaft
    aux[A_PTIRE] = ptire
