"""Pacejka combined-slip tire (seed Eq 30-31) and its slip partials (seed App. C, errata fixed).

Conventions
-----------
* ``s`` is the longitudinal slip ``(r_w*omega - V)/V`` (traction positive).
* ``alpha`` is the seed's slip angle: ``alpha = delta - atan(v_y/v_x)`` at the wheel in ISO axes
  (y left), so a positive ``alpha`` gives a positive (leftward) ``Fy``. (ISO 8855's own slip angle
  is the negative of this; the seed's sign keeps Eq 30-31 and App. C as printed.)
* ``fz`` >= 0 is the normal load [N]; ``mu`` the adhesion coefficient of the wheel's surface.

Per-wheel coefficients
----------------------
A *coefficient row* is a float64 array of length :data:`NCOEF` (layout ``C_MU ... C_RBY2``),
built from a wheel's mu by :func:`coefficients` (vectorised: one row per wheel, so split-mu is
just different mu per wheel). Between the tabulated surfaces of App. B (ice 0.1, snow 0.2,
wet 0.5, dry 1.0) every coefficient is linearly interpolated in mu; outside that range the
nearest surface's coefficients are used with the actual mu. ``Bx = pKx/(mu*Cx)`` (App. B).

Load sensitivity (optional, ``[handling] model = "suv"`` of ``plant/data/vehicle.toml``; issue 11
item 9). App. B's forces are exactly proportional to Fz, which makes the plant neutral-steer
(front/rear cornering stiffness ratio = static load ratio). The Magic Formula's standard
degressive load terms (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed. 2012, Sections 4.3.2 and
App. 3) with ``dfz = (Fz - fz0)/fz0``:

* peak friction ``mu_x = mu (1 + pdx2 dfz)``, ``mu_y = mu (1 + pdy2 dfz)`` (MF's
  ``pDx1 + pDx2 dfz``, ``pDy1 + pDy2 dfz`` normalised by pDx1, pDy1);
* cornering stiffness ``K_y(Fz) = K_y,AppB(fz0) sin(2 atan(Fz/(pky2 fz0))) / sin(2 atan(1/pky2))``
  (MF's ``pKy1 Fz0 sin(2 atan(Fz/(pKy2 Fz0)))``, scaled to App. B's value at ``fz0``), by
  the factor on ``By`` that gives it at ``mu_y``;
* ``Bx`` unchanged (slip stiffness ``pKx Fz (1 + pdx2 dfz)``), so the shape of Fx(s) does not
  depend on Fz and neither does the allocation's slip bound.

A row with ``C_FZ0 = 0`` (the App. B default) skips all of it: forces and partials are
bit-identical to App. B. The App. C partials hold unchanged (Fz enters only through factors
constant in s); :func:`load_terms` gives the factors.

Every force function here is ``@njit(cache=True)`` and takes plain float64 arrays, so it is
callable both from numba code and from Python with numpy arrays (the controller builds its
allocation matrix from :func:`forces_and_partials`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant.params import HandlingParams, TireParams, data_path, load_vehicle

# Layout of a coefficient row.
(C_MU, C_BX, C_CX, C_EX, C_BY, C_CY, C_EY, C_RBX1, C_RBX2, C_RBY1, C_RBY2,
 C_FZ0, C_PDX2, C_PDY2, C_PKY2) = range(15)
NCOEF = 15
_T_LS = 11  # first load-sensitivity column of a surface table


def default_handling() -> HandlingParams:
    """The handling option of the package's vehicle (``plant/data/vehicle.toml``): what the
    controller's internal model shares with the plant (vsc imports plant.tire only)."""
    return _default_vehicle().handling


_DEFAULT: dict[tuple, object] = {}


def _default_vehicle():  # type: ignore[no-untyped-def]
    key = tuple(data_path(n).stat().st_mtime_ns for n in ("vehicle.toml", "tires.toml"))
    if key not in _DEFAULT:
        _DEFAULT.clear()
        _DEFAULT[key] = load_vehicle()
    return _DEFAULT[key]


def surface_table(params: TireParams | None = None,
                  handling: HandlingParams | None = None) -> np.ndarray:
    """Interpolation table, one row per App. B surface sorted by mu:
    ``[mu, pKx, By, Cx, Cy, Ex, Ey, rBx1, rBx2, rBy1, rBy2, fz0, pdx2, pdy2, pky2]`` (the last
    four: load sensitivity, ``fz0 = 0`` when off). Without arguments: the package vehicle's
    tires and handling option; with ``params`` alone: App. B without load sensitivity."""
    if params is None:
        veh = _default_vehicle()
        p = veh.tires
        hd = veh.handling if handling is None else handling
    else:
        p = params
        hd = HandlingParams() if handling is None else handling
    ls = ([hd.fz0, hd.pdx2, hd.pdy2, hd.pky2] if hd.load_sensitive else [0.0, 0.0, 0.0, 1.0])
    rows = []
    for srf in (p.ice, p.snow, p.wet, p.dry):
        rows.append([srf.mu, srf.pKx, srf.By, srf.Cx, srf.Cy, srf.Ex, srf.Ey,
                     p.combined.rBx1, p.combined.rBx2, p.combined.rBy1, p.combined.rBy2] + ls)
    tab = np.asarray(sorted(rows, key=lambda r: r[0]), dtype=np.float64)
    return tab


@njit(cache=True)
def coefficients_nb(mu: np.ndarray, table: np.ndarray) -> np.ndarray:
    """njit core of :func:`coefficients` (``mu`` 1-D, ``table`` from :func:`surface_table`)."""
    n = mu.shape[0]
    out = np.empty((n, NCOEF))
    m = table.shape[0]
    for i in range(n):
        u = mu[i]
        # linear interpolation in mu between tabulated surfaces, clamped at the ends
        if u <= table[0, 0]:
            j, w = 0, 0.0
        elif u >= table[m - 1, 0]:
            j, w = m - 2, 1.0
        else:
            j = 0
            while table[j + 1, 0] < u:
                j += 1
            w = (u - table[j, 0]) / (table[j + 1, 0] - table[j, 0])
        row = (1.0 - w) * table[j, 1:_T_LS] + w * table[j + 1, 1:_T_LS]
        pkx, by, cx, cy, ex, ey = row[0], row[1], row[2], row[3], row[4], row[5]
        out[i, C_MU] = u
        out[i, C_BX] = pkx / (u * cx)  # App. B: Bx = pKx/(mu*Cx)
        out[i, C_CX] = cx
        out[i, C_EX] = ex
        out[i, C_BY] = by
        out[i, C_CY] = cy
        out[i, C_EY] = ey
        out[i, C_RBX1] = row[6]
        out[i, C_RBX2] = row[7]
        out[i, C_RBY1] = row[8]
        out[i, C_RBY2] = row[9]
        for k in range(4):  # the same on every surface: copied, not interpolated
            out[i, C_FZ0 + k] = table[0, _T_LS + k]
    return out


def coefficients(mu: float | np.ndarray, table: np.ndarray | None = None) -> np.ndarray:
    """Coefficient rows for the given mu (scalar or one per wheel): shape ``(n, NCOEF)``.

    Raises ValueError for a non-positive or non-finite mu."""
    m = np.atleast_1d(np.asarray(mu, dtype=np.float64)).ravel()
    if not np.all(np.isfinite(m)) or np.any(m <= 0.0):
        raise ValueError(f"tire: mu must be finite and > 0, got {m.tolist()}")
    tab = surface_table() if table is None else table
    return coefficients_nb(m, tab)


# --------------------------------------------------------------------------- scalar kernels

@njit(cache=True, inline="always")
def load_terms(fz: float, c: np.ndarray) -> tuple[float, float, float]:
    """``(mu_x, mu_y, By)`` at load ``fz`` for row ``c``: App. B's ``(mu, mu, By)`` when the row
    has no load sensitivity (``C_FZ0 = 0``), else the MF degressive terms (module docstring)."""
    mu = c[C_MU]
    if c[C_FZ0] <= 0.0:
        return mu, mu, c[C_BY]
    fz0 = c[C_FZ0]
    f = max(fz, 1.0)
    dfz = (f - fz0) / fz0
    fx_ = max(1.0 + c[C_PDX2] * dfz, 0.1)
    fy_ = max(1.0 + c[C_PDY2] * dfz, 0.1)
    k = c[C_PKY2]
    g = math.sin(2.0 * math.atan(f / (k * fz0))) / math.sin(2.0 * math.atan(1.0 / k))
    # K_y = mu_y Fz Cy By' = mu Fz0 Cy By g  =>  By' = By g (Fz0/Fz) / (1 + pdy2 dfz)
    return mu * fx_, mu * fy_, c[C_BY] * g * (fz0 / f) / fy_

@njit(cache=True, inline="always")
def fx_fy(s: float, alpha: float, fz: float, c: np.ndarray) -> tuple[float, float]:
    """Combined-slip forces of one wheel (Eq 30, 31) for coefficient row ``c``.

    Uses ``cos(atan(x)) = 1/sqrt(1 + x^2)`` (exact) to save transcendental calls."""
    mu, muy, by = load_terms(fz, c)
    bx, cx, ex = c[C_BX], c[C_CX], c[C_EX]
    cy, ey = c[C_CY], c[C_EY]
    bxs = bx * s
    phx = bxs - ex * (bxs - math.atan(bxs))
    u = c[C_RBX2] * s
    gxa = c[C_RBX1] * alpha / math.sqrt(1.0 + u * u)  # rBx1 cos(atan(rBx2 s)) alpha
    gx = 1.0 / math.sqrt(1.0 + gxa * gxa)  # cos(atan(gxa))
    fx = mu * fz * math.sin(cx * math.atan(phx)) * gx  # Eq 30
    bya = by * alpha
    phy = bya - ey * (bya - math.atan(bya))
    v = c[C_RBY2] * alpha
    hs = c[C_RBY1] * s / math.sqrt(1.0 + v * v)  # rBy1 cos(atan(rBy2 alpha)) s
    gy = 1.0 / math.sqrt(1.0 + hs * hs)
    fy = muy * fz * math.sin(cy * math.atan(phy)) * gy  # Eq 31
    return fx, fy


@njit(cache=True, inline="always")
def fx_fy_dslip(s: float, alpha: float, fz: float, c: np.ndarray
                ) -> tuple[float, float, float, float]:
    """Forces and their slip partials ``(Fx, Fy, dFx/ds, dFy/ds)`` of one wheel.

    App. C with its two errata fixed: N1 uses ``1/(1 + Bx^2 s^2)`` (printed ``1 - ...``), and
    the argument of N5 carries the factor ``alpha`` (printed without it). Forces are computed
    exactly as in :func:`fx_fy` (bit-identical)."""
    mu, muy, by = load_terms(fz, c)
    bx, cx, ex = c[C_BX], c[C_CX], c[C_EX]
    cy, ey = c[C_CY], c[C_EY]
    rbx1, rbx2, rby1, rby2 = c[C_RBX1], c[C_RBX2], c[C_RBY1], c[C_RBY2]
    mf = mu * fz
    bxs = bx * s
    phx = bxs - ex * (bxs - math.atan(bxs))
    ax_ = cx * math.atan(phx)
    u = rbx2 * s
    su = math.sqrt(1.0 + u * u)
    gxa = rbx1 * alpha / su  # rBx1 cos(atan(rBx2 s)) alpha
    sg = math.sqrt(1.0 + gxa * gxa)
    gx = 1.0 / sg  # cos(atan(gxa))
    sin_ax = math.sin(ax_)
    fx = mu * fz * sin_ax * gx  # Eq 30
    bya = by * alpha
    phy = bya - ey * (bya - math.atan(bya))
    v = rby2 * alpha
    h = rby1 / math.sqrt(1.0 + v * v)  # rBy1 cos(atan(rBy2 alpha))
    hs = h * s
    sh = math.sqrt(1.0 + hs * hs)
    sy = math.sin(cy * math.atan(phy))
    fy = muy * fz * sy * (1.0 / sh)  # Eq 31
    # App. C, Eq C.1-C.9 (N1 and N5 corrected)
    d1 = 1.0 + phx * phx  # C.2
    d2 = (sg * sg) * (su * su)  # C.3
    n1 = bx * cx * (1.0 - ex * (1.0 - 1.0 / (1.0 + bxs * bxs)))  # C.4, erratum: 1 + Bx^2 s^2
    n2 = math.cos(ax_)  # C.5
    n3 = gx  # C.6
    n4 = sin_ax  # C.7
    n5 = gxa / sg  # C.8 = sin(atan(gxa)), erratum: the argument carries alpha
    n6 = rbx2 * rbx1 * alpha * (u / su)  # C.9, sin(atan(rBx2 s)) = u/sqrt(1+u^2)
    dfx = mf * (n1 * n2 * n3 / d1 + n4 * n5 * n6 / d2)  # C.1
    # App. C, Eq C.10-C.14
    d3 = sh * sh  # C.11
    n7 = -h  # C.12
    n8 = sy  # C.13
    n9 = hs / sh  # C.14 = sin(atan(h s))
    dfy = muy * fz * n7 * n8 * n9 / d3  # C.10
    return fx, fy, dfx, dfy


# --------------------------------------------------------------------------- array API

@njit(cache=True)
def forces(s: np.ndarray, alpha: np.ndarray, fz: np.ndarray, coef: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Eq 30-31 for n wheels: 1-D ``s, alpha, fz`` of length n, ``coef`` of shape (n, NCOEF).
    Returns ``(Fx, Fy)``."""
    n = s.shape[0]
    fx = np.empty(n)
    fy = np.empty(n)
    for i in range(n):
        fx[i], fy[i] = fx_fy(s[i], alpha[i], fz[i], coef[i])
    return fx, fy


@njit(cache=True)
def forces_and_partials(s: np.ndarray, alpha: np.ndarray, fz: np.ndarray, coef: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(Fx, Fy, dFx/ds, dFy/ds)`` for n wheels (App. C, errata fixed); shapes as
    :func:`forces`."""
    n = s.shape[0]
    fx = np.empty(n)
    fy = np.empty(n)
    dfx = np.empty(n)
    dfy = np.empty(n)
    for i in range(n):
        fx[i], fy[i], dfx[i], dfy[i] = fx_fy_dslip(s[i], alpha[i], fz[i], coef[i])
    return fx, fy, dfx, dfy


@njit(cache=True)
def fx_curve(s: np.ndarray, alpha: float, fz: float, c: np.ndarray) -> np.ndarray:
    """Fx of one wheel (coefficient row ``c``) on a grid of slips ``s`` at fixed alpha, Fz:
    cheap enough for a slip-bound search at every control step."""
    out = np.empty(s.shape[0])
    for k in range(s.shape[0]):
        out[k] = fx_fy(s[k], alpha, fz, c)[0]
    return out


@njit(cache=True)
def cornering_stiffness(fz: float, c: np.ndarray) -> float:
    """dFy/dalpha at s = alpha = 0 (Eq 31): ``mu*Fz*Cy*By`` [N/rad] (with the row's load
    sensitivity, if any)."""
    _mux, muy, by = load_terms(fz, c)
    return muy * fz * c[C_CY] * by


@njit(cache=True)
def slip_stiffness(fz: float, c: np.ndarray) -> float:
    """dFx/ds at s = alpha = 0 (Eq 30): ``mu*Fz*Cx*Bx = pKx*Fz`` [N] (times ``1 + pdx2 dfz``
    with load sensitivity)."""
    mux, _muy, _by = load_terms(fz, c)
    return mux * fz * c[C_CX] * c[C_BX]
