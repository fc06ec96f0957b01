"""High-level sliding-mode controllers (seed Section 5.3.2, Eq 64-84).

Speed: S = c (Vx - Vx_des) + d int(Vx - Vx_des) dt (Eq 65), Sum Fx = -(M0/c) K sat(S/Phi)
(Eq 68 with the boundary layer of Eq 82), K from Eq 75.
Yaw:   S = c (r - r_des) + d int(r - r_des) dt (Eq 77), Sum M = -(Izz0/c) K sat(S/Phi)
(Eq 76 + Eq 82), K from Eq 81.

Errata. The printed Eq 83 reads ``-M0 (2 Vymax rmax + 2 wxmax 1 + g)``: substituting Eq 75 in
Eq 68 gives ``-(M0/c) K = -M0 (2 Vymax rmax + 1 + 2 wxmax + g) - rho Cd Af Vxmax^2
- (2 M0/c)(d emax + k)``, i.e. the "1" is a term (the bound of c hs Ms/M0 |r p| of Eq 74), not a
factor, and the "+" before it was lost. We implement that derived form (:func:`eq83_amplitude`)
and test it equals (M0/c) K with K from Eq 75. Eq 84 agrees with Eq 81 as printed
(:func:`eq84_amplitude`, tested against (Izz0/c) K). Eq 83/84 print ``sat[S]``; Eq 82 defines
``sat(S/Phi)``, which we use.

Anti-windup (ours, the seed has none): the integral is frozen while the output is saturated
(|S| >= Phi) and the error would drive it further the same way (conditional integration), and
it is clamped to |int e| <= i_max; the caller may also freeze it (``hold=True``), e.g. while the
allocator cannot deliver the demand.

Signs (ISO): Vx below Vx_des gives a positive (tractive) force; r below r_des (a left turn
under-yawing) gives a positive (counter-clockwise) yaw moment.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant.constants import G
from vsc.params import NominalVehicle, SpeedSMCParams, YawSMCParams

__all__ = [
    "SpeedSMC",
    "YawSMC",
    "eq75_gain",
    "eq81_gain",
    "eq83_amplitude",
    "eq84_amplitude",
    "sat",
    "smc_kernel",
]


@njit(cache=True)
def sat(x: float) -> float:
    """Eq 82: sat(x) = x clipped to [-1, 1]."""
    if x >= 1.0:
        return 1.0
    if x <= -1.0:
        return -1.0
    return x


@njit(cache=True)
def smc_kernel(p: np.ndarray, x: np.ndarray, e: float, dt: float, hold: bool) -> float:
    """Boundary-layer SMC u = -A sat((c e + d I)/Phi); p = [c, d, A, Phi, i_max], x = [I]."""
    c, d, amp, phi, imax = p[0], p[1], p[2], p[3], p[4]
    i_old = x[0]
    s_old = c * e + d * i_old
    if not hold and not (abs(s_old) >= phi and e * s_old > 0.0):  # conditional integration
        i_new = i_old + e * dt
        if i_new > imax:
            i_new = imax
        elif i_new < -imax:
            i_new = -imax
        x[0] = i_new
    s = c * e + d * x[0]  # Eq 65 / Eq 77
    return -amp * sat(s / phi)  # Eq 68 / 76 with Eq 82


def eq75_gain(p: SpeedSMCParams, m0: float, g: float = G) -> float:
    """K of Eq 75 [m/s^2 * c units]."""
    return (p.c * (2.0 * p.vy_max * p.r_max + p.rho_cd_af / m0 * p.vx_max**2 + p.hs_ms_term
                   + 2.0 * p.w_max + g)
            + 2.0 * p.d * p.e_max + 2.0 * p.k)  # Eq 75


def eq83_amplitude(p: SpeedSMCParams, m0: float, g: float = G) -> float:
    """Force amplitude of Eq 83 as derived from Eq 68 + Eq 75 (erratum fixed) [N]."""
    return (m0 * (2.0 * p.vy_max * p.r_max + 2.0 * p.w_max + p.hs_ms_term + g)
            + p.rho_cd_af * p.vx_max**2
            + 2.0 * m0 / p.c * (p.d * p.e_max + p.k))  # Eq 83 (corrected)


def eq81_gain(p: YawSMCParams) -> float:
    """K of Eq 81."""
    return 2.0 * (p.c * (p.rdot_des_max + p.w_max) + p.d * p.e_max + p.k)  # Eq 81


def eq84_amplitude(p: YawSMCParams, izz0: float) -> float:
    """Yaw-moment amplitude of Eq 84 [N m]."""
    return 2.0 * izz0 * (p.rdot_des_max + p.w_max + (p.d * p.e_max + p.k) / p.c)  # Eq 84


class _SurfaceSMC:
    """One sliding-mode loop on ``S = c e + d int(e)`` with the sat() law (Eq 82) and the
    amplitude of its subclass's gain equation; the integral is its only state."""

    def __init__(self, params: SpeedSMCParams | YawSMCParams, amplitude: float,
                 dt: float = 1e-3) -> None:
        self.params = params
        self.dt = float(dt)
        self.amplitude = amplitude
        self._p = np.array([params.c, params.d, self.amplitude, params.phi, params.i_max])
        self.state = np.zeros(1)

    def reset(self) -> None:
        self.state[0] = 0.0

    @property
    def integral(self) -> float:
        return float(self.state[0])

    def surface(self, e: float) -> float:
        """S for the error e (actual - desired) and the current integral."""
        return self.params.c * e + self.params.d * self.state[0]

    def step(self, actual: float, desired: float, hold: bool = False) -> float:
        return smc_kernel(self._p, self.state, actual - desired, self.dt, hold)


class SpeedSMC(_SurfaceSMC):
    """Speed SMC (Eq 65, 68, 75, 82, 83). ``step(vx, vx_des, hold=False) -> Sum Fx`` [N]."""

    def __init__(self, params: SpeedSMCParams, vehicle: NominalVehicle, dt: float = 1e-3) -> None:
        super().__init__(params, eq83_amplitude(params, vehicle.m0, vehicle.g), dt)  # (M0/c) K


class YawSMC(_SurfaceSMC):
    """Yaw-rate SMC (Eq 76, 77, 81, 82, 84). ``step(r, r_des, hold=False) -> Sum M`` [N m]."""

    def __init__(self, params: YawSMCParams, vehicle: NominalVehicle, dt: float = 1e-3) -> None:
        super().__init__(params, eq84_amplitude(params, vehicle.izz0), dt)  # (Izz0/c) K
