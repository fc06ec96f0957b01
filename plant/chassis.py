"""4-DOF vehicle body (longitudinal, lateral, yaw, roll; seed Eq 41-52) and load transfer (53-56).

All in ISO 8855 axes (x forward, y left, z up; yaw positive turning left; roll positive = right
side down, which is what a left turn produces). The seed mixes a y-right frame into Eq 41-56;
the equations below are derived once in ISO axes for a sprung mass rolling about a fixed roll
axis (sprung CG at ``(0, -h_s sin(phi), h_s cos(phi))`` above the roll axis) and reduce to the
seed's forms:

* Eq 41: ``M (dVx/dt - Vy r) + 2 Ms hs r dphi/dt cos(phi) = sum Fx`` (the Coriolis term of the
  rolling sprung mass; the seed prints it with factor 1).
* Eq 43: ``M (dVy/dt + Vx r) - Ms hs (phi'' cos(phi) - phi'^2 sin(phi)) = sum Fy``.
* Eq 49: ``Izz dr/dt = sum Mz`` (Ixz neglected, as the seed does).
* Eq 50: ``Ixx phi'' = Ms hs cos(phi) (dVy/dt + Vx r) + Ms hs g sin(phi) + M_phi_f + M_phi_r``,
  with Eq 51-52 ``M_phi = -K_phi phi - C_phi dphi/dt``.
* Eq 42: aero drag ``1/2 rho Cd Af Vx|Vx|`` (= 0.047 Cd Af V^2 with V in kph).

Eq 43 and Eq 50 are solved together (a 2x2 linear system in dVy/dt and phi'').

Load transfer Eq 53-56 (ISO: a positive ay loads the right wheels) uses lagged accelerations
``ax_f, ay_f`` (states, time constant ``tau_load``) to break the algebraic loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant.params import ChassisParams, field_index

# indices into pack(ChassisParams)
P_M = field_index(ChassisParams, "mass")
P_MU = field_index(ChassisParams, "unsprung_mass")
P_H = field_index(ChassisParams, "h_cg")
P_HS = field_index(ChassisParams, "h_s")
P_A = field_index(ChassisParams, "a")
P_L = field_index(ChassisParams, "wheelbase")
P_T = field_index(ChassisParams, "track")
P_IZZ = field_index(ChassisParams, "Izz")
P_IXX = field_index(ChassisParams, "Ixx")
P_KF = field_index(ChassisParams, "K_phi_f")
P_KR = field_index(ChassisParams, "K_phi_r")
P_CF = field_index(ChassisParams, "C_phi_f")
P_CR = field_index(ChassisParams, "C_phi_r")
P_CD = field_index(ChassisParams, "Cd")
P_AF = field_index(ChassisParams, "Af")
P_RHO = field_index(ChassisParams, "rho_air")
P_FRR = field_index(ChassisParams, "f_rr")
P_G = field_index(ChassisParams, "g")
P_TAU = field_index(ChassisParams, "tau_load")
P_DRAG = field_index(ChassisParams, "drag_on")
P_RR = field_index(ChassisParams, "rr_on")
P_COMPL = field_index(ChassisParams, "steer_compliance")

# chassis state layout (offsets inside the vehicle state)
X, Y, PSI, VX, VY, R, PHI, P, AXF, AYF = range(10)
N_CHASSIS = 10


@njit(cache=True)
def normal_loads(pc: np.ndarray, phi: float, p: float, axf: float, ayf: float,
                 fz: np.ndarray) -> None:
    """Eq 53-56 in ISO axes, written into ``fz[4]`` (clamped at 0: a lifted wheel carries
    nothing)."""
    m = pc[P_M]
    g = pc[P_G]
    h = pc[P_H]
    a = pc[P_A]
    l = pc[P_L]
    t = pc[P_T]
    b = l - a
    m_phi_f = -pc[P_KF] * phi - pc[P_CF] * p  # Eq 51
    m_phi_r = -pc[P_KR] * phi - pc[P_CR] * p  # Eq 52
    dlong = m * axf * h / (2.0 * l)
    fz[0] = m * g * b / (2 * l) - dlong - m * ayf * b * h / (2 * l * t) + m_phi_f / t  # Eq 53
    fz[1] = m * g * b / (2 * l) - dlong + m * ayf * b * h / (2 * l * t) - m_phi_f / t  # Eq 54
    fz[2] = m * g * a / (2 * l) + dlong - m * ayf * a * h / (2 * l * t) + m_phi_r / t  # Eq 55
    fz[3] = m * g * a / (2 * l) + dlong + m * ayf * a * h / (2 * l * t) - m_phi_r / t  # Eq 56
    for i in range(4):
        if fz[i] < 0.0:
            fz[i] = 0.0


@njit(cache=True)
def body_forces(fx: np.ndarray, fy: np.ndarray, delta: float, a: float, b: float,
                track: float) -> tuple[float, float, float]:
    """Sum Fx (Eq 42 without drag), sum Fy (Eq 44) and sum Mz (Eq 49) in ISO axes from tire-frame
    forces; front wheels steered by ``delta``."""
    cd = math.cos(delta)
    sd = math.sin(delta)
    ht = 0.5 * track
    fxb0 = fx[0] * cd - fy[0] * sd
    fyb0 = fx[0] * sd + fy[0] * cd
    fxb1 = fx[1] * cd - fy[1] * sd
    fyb1 = fx[1] * sd + fy[1] * cd
    sfx = fxb0 + fxb1 + fx[2] + fx[3]  # Eq 42
    sfy = fyb0 + fyb1 + fy[2] + fy[3]  # Eq 44
    # Eq 49 in ISO axes: Mz = sum(x_i Fy_i - y_i Fx_i), left wheels at y = +t/2
    smz = a * (fyb0 + fyb1) - b * (fy[2] + fy[3]) + ht * (-fxb0 + fxb1 - fx[2] + fx[3])
    return sfx, sfy, smz


@njit(cache=True)
def aero_drag(pc: np.ndarray, vx: float) -> float:
    """Eq 42's drag term in SI: ``1/2 rho Cd Af Vx |Vx|`` (0.047 Cd Af V^2 with V in kph)."""
    return pc[P_DRAG] * 0.5 * pc[P_RHO] * pc[P_CD] * pc[P_AF] * vx * abs(vx)


@njit(cache=True)
def chassis_deriv(pc: np.ndarray, xc: np.ndarray, sfx: float, sfy: float, smz: float,
                  dx: np.ndarray) -> tuple[float, float]:
    """Derivatives of the chassis states ``xc[0:10]`` into ``dx[0:10]`` given the tire-force sums
    (drag is added here). Returns the CG accelerations ``(ax, ay)`` = sum F / M."""
    m = pc[P_M]
    ms = m - pc[P_MU]
    hs = pc[P_HS]
    g = pc[P_G]
    psi = xc[PSI]
    vx = xc[VX]
    vy = xc[VY]
    r = xc[R]
    phi = xc[PHI]
    p = xc[P]
    fxt = sfx - aero_drag(pc, vx)
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    # Eq 43 + Eq 50 as one 2x2 system in (dVy/dt, phi'')
    k_roll = pc[P_KF] + pc[P_KR]
    c_roll = pc[P_CF] + pc[P_CR]
    a11 = m
    a12 = -ms * hs * cphi
    a22 = pc[P_IXX]
    b1 = sfy - m * vx * r - ms * hs * sphi * p * p  # Eq 43
    b2 = ms * hs * cphi * vx * r + ms * hs * g * sphi - k_roll * phi - c_roll * p  # Eq 50-52
    det = a11 * a22 - a12 * a12
    dvy = (a22 * b1 - a12 * b2) / det
    dp = (a11 * b2 - a12 * b1) / det
    dvx = fxt / m + vy * r - 2.0 * (ms * hs / m) * r * p * cphi  # Eq 41
    dr = smz / pc[P_IZZ]  # Eq 49
    ax = fxt / m
    ay = sfy / m
    dx[X] = vx * math.cos(psi) - vy * math.sin(psi)
    dx[Y] = vx * math.sin(psi) + vy * math.cos(psi)
    dx[PSI] = r
    dx[VX] = dvx
    dx[VY] = dvy
    dx[R] = dr
    dx[PHI] = p
    dx[P] = dp
    tau = pc[P_TAU]
    dx[AXF] = (ax - xc[AXF]) / tau
    dx[AYF] = (ay - xc[AYF]) / tau
    return ax, ay


def rollover_ay(params: ChassisParams, phi: float) -> float:
    """Eq 116: lateral acceleration that starts roll-over at roll angle ``phi`` [m/s^2]."""
    t = params.track
    h = params.h_cg
    return params.g * (0.5 * t - h * math.sin(phi)) / (h * math.cos(phi))


def roll_gradient(params: ChassisParams) -> float:
    """Steady-state roll angle per unit lateral acceleration [rad per m/s^2], linearised Eq 50:
    ``phi/ay = Ms hs / (K_f + K_r - Ms hs g)``."""
    ms_hs = (params.mass - params.unsprung_mass) * params.h_s
    return ms_hs / (params.K_phi_f + params.K_phi_r - ms_hs * params.g)
