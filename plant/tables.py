"""Lookup tables and packed-parameter layouts shared by the powertrain and brake components.

- :func:`offsets` gives, for a frozen dataclass whose tuple fields have a fixed length, where
  each field lands in ``plant.params.pack(obj)``; modules turn these into module-level integer
  constants that numba freezes at compile time.
- :func:`interp1` is ``np.interp`` (clamped linear interpolation) for short tables, about
  15 ns a call in numba where ``np.interp`` of a scalar costs about 200 ns (issue 14: 28 such
  look-ups per plant step in the EHB alone were a third of the step).
- :func:`interp2` is a clamped bilinear interpolation on a rectangular grid stored row-major in
  a flat float64 array (what ``pack`` makes of a 2-D map written as one TOML list).
"""

from __future__ import annotations

import dataclasses
from typing import get_args, get_origin, get_type_hints

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def interp1(x: float, xp: np.ndarray, fp: np.ndarray) -> float:
    """``np.interp(x, xp, fp)`` for a scalar ``x`` and increasing ``xp`` (clamped at both
    ends, NaN in NaN out), by a linear scan: the tables here have 5-20 points."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    k = 1
    while xp[k] < x:
        k += 1
    j = k - 1
    return (fp[k] - fp[j]) / (xp[k] - xp[j]) * (x - xp[j]) + fp[j]


def offsets(cls: type) -> dict[str, tuple[int, int]]:
    """``{field: (start, length)}`` of ``pack(cls(...))``; tuple fields must have fixed length."""
    hints = get_type_hints(cls)
    out: dict[str, tuple[int, int]] = {}
    i = 0
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        h = hints[f.name]
        if h is str:
            continue
        if get_origin(h) is tuple:
            args = get_args(h)
            if len(args) == 2 and args[1] is Ellipsis:
                raise TypeError(f"{cls.__name__}.{f.name}: a variable-length tuple has no offset")
            n = len(args)
        else:
            n = 1
        out[f.name] = (i, n)
        i += n
    return out


@njit(cache=True)
def interp2(xg: np.ndarray, yg: np.ndarray, z: np.ndarray, x: float, y: float) -> float:
    """Bilinear interpolation of ``z[i*len(yg) + j] = f(xg[i], yg[j])``, clamped at the edges.

    ``xg`` and ``yg`` must increase strictly."""
    nx = xg.shape[0]
    ny = yg.shape[0]
    if x <= xg[0]:
        i = 0
        tx = 0.0
    elif x >= xg[nx - 1]:
        i = nx - 2
        tx = 1.0
    else:
        i = 0  # = searchsorted(xg, x) - 1, by a scan (short grids; 10x faster in numba)
        while xg[i + 1] < x:
            i += 1
        tx = (x - xg[i]) / (xg[i + 1] - xg[i])
    if y <= yg[0]:
        j = 0
        ty = 0.0
    elif y >= yg[ny - 1]:
        j = ny - 2
        ty = 1.0
    else:
        j = 0
        while yg[j + 1] < y:
            j += 1
        ty = (y - yg[j]) / (yg[j + 1] - yg[j])
    z00 = z[i * ny + j]
    z01 = z[i * ny + j + 1]
    z10 = z[(i + 1) * ny + j]
    z11 = z[(i + 1) * ny + j + 1]
    return ((1.0 - tx) * ((1.0 - ty) * z00 + ty * z01)
            + tx * ((1.0 - ty) * z10 + ty * z11))


def check_increasing(values: tuple[float, ...], where: str) -> None:
    """Raise ParameterError unless ``values`` increase strictly (a lookup-table axis)."""
    from plant.params import ParameterError

    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ParameterError(f"{where}: must increase strictly")
