"""The stock fuzzy VSC of seed Section 2.3: Fuzzy1 (Fig 9 rules) and Fuzzy2 (Fig 11 rules).

Mamdani inference (AND = min, implication = min, aggregation = max), centroid defuzzification,
nine levels N4..N1, ZERO, P1..P4, as in the seed (MATLAB Fuzzy Toolbox defaults). Built at
construction on a grid of ``n_grid`` x ``n_grid`` normalised inputs with scikit-fuzzy's
primitives restated in numpy (``trimf`` as ``skfuzzy.trimf``, the centroid vectorised with
``skfuzzy.defuzz``'s piecewise-linear formula; tests check both against scikit-fuzzy, which
is a test dependency only), and evaluated at run time by bilinear interpolation of that control surface
(njit; ~0.3 us per call).

Universes (ours; the seed prints none). Inputs are normalised to [-1, 1] and clipped there;
the nine input and output membership functions are triangles with peaks at -1, -0.75, ..., 1
and feet one step (0.25) either side (N4 and P4 are therefore shoulders at the universe edges).
Scaling (``FuzzyParams``): yaw-rate error / e_r_max, yaw-acceleration error / e_rdot_max,
sideslip / beta_full; the output times m_max is a corrective yaw moment [N m]. The centroid of a
fully fired edge level is -1 + 0.25/3, so the largest output is about 0.92 m_max.

Reading of the printed tables (both are printed in text form in the seed; nothing reconstructed).
Fig 9's header cell reads "YAW ACCELERATION ERROR/YAW RATE ERROR": the level row under it labels
the columns with the yaw-acceleration error and the row labels are the yaw-rate error (the
yaw-rate error dominates: rows N4 and P4 are constant). Fig 11's header reads "YAW RATE ERROR
SIDESLIP ANGLE" (no slash, a different cell layout, so its word order does not settle which
variable labels the rows). Section 2.3 does: Fuzzy2 is "the same scheme as the yaw controlled
Fuzzy PI, with the only difference being the sideslip angle instead of the yaw acceleration
error", so by default (``FuzzyParams.fig11_rows = "yaw_rate_error"``) the rows of Fig 11 are
the yaw-rate error, as in Fig 9, and its columns the sideslip. Read so, the full-error rows keep
one sign (P4: pro-cornering for any sideslip; N4: contra-cornering) and the sideslip decides
the small-error rows ("giving the priority to vehicle sideslip angle"). ``fig11_rows =
"sideslip"`` is the transposed reading, kept selectable: its zero-sideslip row answers any large
yaw-rate error, under-yaw included, with a contra-cornering moment.

Signs (ISO 8855): e_r = r_des - r, e_rdot = rdot_des - rdot, beta = atan(Vy/Vx); a positive
output is a counter-clockwise (left) corrective yaw moment. Oversteer in a left turn (r > r_des,
and beta < 0) gives a negative moment in both controllers. Symmetry: the Fig 9 table is odd
(rule(-i, -j) = -rule(i, j)), so Fuzzy1's surface is odd; the printed Fig 11 table is *not* odd
(its rows are even in the sideslip in one reading, in the yaw-rate error in the other), so
Fuzzy2 reads its signs relative to the turn (see :meth:`Fuzzy2.step`), which makes a left turn
and its mirror image get mirrored corrections in either reading.
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit

from vsc.params import FuzzyParams, ParameterError

__all__ = [
    "FUZZY1_TABLE",
    "FUZZY2_TABLE",
    "LEVELS",
    "Fuzzy1",
    "Fuzzy2",
    "FuzzySurface",
    "bilinear_kernel",
    "fuzzy1_kernel",
    "fuzzy2_kernel",
    "mamdani",
]

LEVELS = ("N4", "N3", "N2", "N1", "ZERO", "P1", "P2", "P3", "P4")

# Fig 9 (rows: yaw-rate error N4..P4; columns: yaw-acceleration error N4..P4), as printed.
FUZZY1_TABLE = (
    ("N4", "N4", "N4", "N4", "N4", "N4", "N4", "N4", "N4"),
    ("N4", "N4", "N4", "N4", "N3", "N3", "N3", "N3", "N3"),
    ("N3", "N3", "N3", "N3", "N3", "N3", "N2", "N2", "N2"),
    ("N3", "N3", "N2", "N2", "N2", "N2", "N1", "N1", "N1"),
    ("N2", "N2", "N1", "N1", "ZERO", "P1", "P1", "P2", "P2"),
    ("P1", "P1", "P1", "P2", "P2", "P2", "P2", "P3", "P3"),
    ("P2", "P2", "P2", "P3", "P3", "P3", "P3", "P3", "P3"),
    ("P3", "P3", "P3", "P3", "P3", "P4", "P4", "P4", "P4"),
    ("P4", "P4", "P4", "P4", "P4", "P4", "P4", "P4", "P4"),
)

# Fig 11 as printed: the first column of each line is the row label (N4..P4), the nine levels
# after it the columns N4..P4. Which input labels the rows: FuzzyParams.fig11_rows.
FUZZY2_TABLE = (
    ("N4", "N4", "N4", "N3", "N2", "N3", "N4", "N4", "N4"),
    ("N4", "N4", "N3", "N3", "N2", "N3", "N3", "N4", "N4"),
    ("N4", "N3", "N3", "N3", "N2", "N3", "N3", "N3", "N4"),
    ("N4", "N3", "N3", "N2", "N1", "N2", "N3", "N3", "N4"),
    ("N4", "N4", "N3", "N1", "ZERO", "N1", "N3", "N4", "N4"),
    ("N3", "N3", "N2", "P1", "P1", "P1", "N2", "N3", "N3"),
    ("N2", "N1", "ZERO", "P1", "P2", "P1", "ZERO", "N1", "N2"),
    ("P4", "P3", "P3", "P2", "P2", "P2", "P3", "P3", "P4"),
    ("P4", "P4", "P3", "P3", "P2", "P3", "P3", "P4", "P4"),
)

CENTERS = np.linspace(-1.0, 1.0, 9)
_STEP = 0.25


def _level_index(table: tuple[tuple[str, ...], ...]) -> np.ndarray:
    if len(table) != 9 or any(len(r) != 9 for r in table):
        raise ParameterError("fuzzy table: expected 9 x 9 levels")
    try:
        return np.array([[LEVELS.index(v) for v in row] for row in table], dtype=np.int64)
    except ValueError as exc:
        raise ParameterError(f"fuzzy table: unknown level ({exc})") from None


def trimf(x: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """The triangle with feet ``a``, ``c`` and peak ``b`` at ``x``: ``skfuzzy.trimf``'s
    arithmetic, operation for operation (the surfaces are the same to the bit; tests compare).
    Ours, so that building a surface does not import scikit-fuzzy (which loads
    scipy.linalg and scipy.spatial: 0.25 s of every process that builds a fuzzy VSC)."""
    y = np.zeros(x.shape[0])
    if a != b:
        s = (a < x) & (x < b)
        y[s] = (x[s] - a) / float(b - a)
    if b != c:
        s = (b < x) & (x < c)
        y[s] = (c - x[s]) / float(c - b)
    y[x == b] = 1.0
    return y


def memberships(u: np.ndarray) -> np.ndarray:
    """Degrees of the nine triangular sets at the normalised inputs u: shape (len(u), 9)."""
    u = np.clip(np.atleast_1d(np.asarray(u, dtype=np.float64)), -1.0, 1.0)
    return np.stack([trimf(u, c - _STEP, c, c + _STEP) for c in CENTERS], axis=1)


def mamdani(table: tuple[tuple[str, ...], ...], u_row: np.ndarray, u_col: np.ndarray,
            n_out: int = 401, chunk: int = 512) -> np.ndarray:
    """Direct Mamdani/centroid evaluation at normalised points (vectorised), in [-1, 1].

    The aggregation max over the nine levels of min(strength, output set) visits each level
    only where its output set is positive (a quarter of the universe): elsewhere the term is
    min(strength, 0) = 0 and the aggregate is at least 0, so the maximum is the same number
    (max and min are exact), at a quarter of the work."""
    lev = _level_index(table)
    u_row = np.atleast_1d(np.asarray(u_row, dtype=np.float64))
    u_col = np.atleast_1d(np.asarray(u_col, dtype=np.float64))
    y = np.linspace(-1.0, 1.0, int(n_out))
    out_mf = np.stack([trimf(y, c - _STEP, c, c + _STEP) for c in CENTERS])  # (9, ny)
    support = []  # per level: the slice of y where its output set is positive
    for lv in range(9):
        nz = np.flatnonzero(out_mf[lv] > 0.0)
        support.append(slice(int(nz[0]), int(nz[-1]) + 1) if nz.size else slice(0, 0))
    masks = [lev == lv for lv in range(9)]
    res = np.empty(u_row.size)
    for s0 in range(0, u_row.size, chunk):
        m1 = memberships(u_row[s0:s0 + chunk])  # (n, 9) rows
        m2 = memberships(u_col[s0:s0 + chunk])  # (n, 9) columns
        w = np.minimum(m1[:, :, None], m2[:, None, :])  # rule firing (AND = min)
        agg = np.zeros((m1.shape[0], y.size))
        for lv in range(9):
            if masks[lv].any():
                st = w[:, masks[lv]].max(axis=1)  # OR of rules with the same consequent
                sl = support[lv]
                np.maximum(agg[:, sl], np.minimum(st[:, None], out_mf[lv, sl][None, :]),
                           out=agg[:, sl])  # min-implication, max-aggregation
        res[s0:s0 + agg.shape[0]] = _centroid(y, agg)
    return res


def _centroid(y: np.ndarray, agg: np.ndarray) -> np.ndarray:
    """Row-wise ``skfuzzy.defuzz(y, agg_row, "centroid")`` (same piecewise-linear exact areas):
    area 0.5 h (y1 + y2), moment 0.5 h (y (y1 + y2) + h (y1 + 2 y2) / 3), in place (the same
    operations in the same order as the formula written out, without its temporaries)."""
    h = np.diff(y)[None, :]
    hh = 0.5 * h
    y1 = agg[:, :-1]
    y2 = agg[:, 1:]
    s = y1 + y2
    area = hh * s
    m = np.multiply(y[None, :-1], s, out=s)
    t = np.multiply(y2, 2.0)
    np.add(y1, t, out=t)
    np.multiply(h, t, out=t)
    np.divide(t, 3.0, out=t)
    np.add(m, t, out=m)
    np.multiply(hh, m, out=m)
    return m.sum(axis=1) / np.maximum(area.sum(axis=1), np.finfo(float).eps)


#: what a stored surface is keyed on besides its arguments: this module's own source (the
#: inference code), so an edit of it never reads a surface built by the old code
_SOURCE_DIGEST = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()


def _stored_surface_path(table: tuple[tuple[str, ...], ...], n_grid: int,
                         n_out: int) -> Path | None:
    """Where a surface is kept between processes: beside numba's compiled code (the entry
    points point ``NUMBA_CACHE_DIR`` at a folder keyed by our sources,
    experiments/numba_cache.py), named by a hash of the rule table, the grid, the output
    universe and this module's source. None when ``NUMBA_CACHE_DIR`` is not set."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        return None
    key = hashlib.sha256(repr((table, n_grid, n_out, _SOURCE_DIGEST)).encode()).hexdigest()[:24]
    return Path(root) / "fuzzy_surfaces" / f"{key}.npy"


def _load_stored(path: Path, n_grid: int) -> np.ndarray | None:
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError):  # absent, or a damaged file: build it again
        return None
    ok = z.shape == (n_grid, n_grid) and z.dtype == np.float64 and bool(np.isfinite(z).all())
    return z if ok else None


def _store(path: Path, z: np.ndarray) -> None:
    """Write atomically (a temporary file renamed over the name); a read-only or full disk
    only costs the next process the build."""
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(tmp, z, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


@lru_cache(maxsize=8)
def _surface(table: tuple[tuple[str, ...], ...], n_grid: int, n_out: int) -> np.ndarray:
    """The surface on the grid: built once per process (0.2-0.3 s for 81 x 81 points), and
    once per version of the sources when numba's cache folder is set (read back: 0.1 ms;
    the same numbers, saved in binary)."""
    path = _stored_surface_path(table, n_grid, n_out)
    z = _load_stored(path, n_grid) if path is not None else None
    if z is None:
        g = np.linspace(-1.0, 1.0, n_grid)
        ur, uc = np.meshgrid(g, g, indexing="ij")
        z = mamdani(table, ur.ravel(), uc.ravel(), n_out).reshape(n_grid, n_grid)
        if path is not None:
            _store(path, z)
    z.setflags(write=False)
    return z


@njit(cache=True)
def bilinear_kernel(z: np.ndarray, u_row: float, u_col: float) -> float:
    """Bilinear interpolation of the surface z on the uniform grid [-1, 1]^2 (inputs clipped)."""
    n = z.shape[0]
    fr = (min(max(u_row, -1.0), 1.0) + 1.0) * 0.5 * (n - 1)
    fc = (min(max(u_col, -1.0), 1.0) + 1.0) * 0.5 * (n - 1)
    i = min(int(fr), n - 2)
    j = min(int(fc), n - 2)
    tr = fr - i
    tc = fc - j
    return ((1.0 - tr) * ((1.0 - tc) * z[i, j] + tc * z[i, j + 1])
            + tr * ((1.0 - tc) * z[i + 1, j] + tc * z[i + 1, j + 1]))


class FuzzySurface:
    """A precomputed Mamdani control surface over normalised (row, column) inputs in [-1, 1]."""

    def __init__(self, table: tuple[tuple[str, ...], ...], n_grid: int = 81,
                 n_out: int = 401) -> None:
        _level_index(table)
        self.table = tuple(tuple(r) for r in table)
        self.n_grid = int(n_grid)
        self.n_out = int(n_out)
        self.z = _surface(self.table, self.n_grid, self.n_out)
        self.grid = np.linspace(-1.0, 1.0, self.n_grid)

    def __call__(self, u_row: float, u_col: float) -> float:
        """Surface value at normalised inputs (interpolated), in [-1, 1]."""
        return bilinear_kernel(self.z, u_row, u_col)

    def direct(self, u_row: np.ndarray, u_col: np.ndarray) -> np.ndarray:
        """Exact Mamdani evaluation (slow; for checks)."""
        return mamdani(self.table, u_row, u_col, self.n_out)


# Fuzzy1.p: input scalings 1/e_r_max, 1/e_rdot_max and the output scaling m_max
F1_SR, F1_SC, F1_M = range(3)
F1_N = 3
# Fuzzy2.p: 1/e_r_max, 1/beta_full, m_max, 1.0 when Fig 11's rows are the yaw-rate error
F2_SE, F2_SB, F2_M, F2_ROWS_ER = range(4)
F2_N = 4


@njit(cache=True)
def fuzzy1_kernel(p: np.ndarray, z: np.ndarray, e_r: float, e_rdot: float) -> float:
    """Fuzzy1's corrective yaw moment [N m]: ``p = [1/e_r_max, 1/e_rdot_max, m_max]``, ``z``
    the Fig 9 surface (rows: yaw-rate error)."""
    return p[F1_M] * bilinear_kernel(z, e_r * p[F1_SR], e_rdot * p[F1_SC])


@njit(cache=True)
def fuzzy2_kernel(p: np.ndarray, z: np.ndarray, e_r: float, beta: float, turn: float) -> float:
    """Fuzzy2's corrective yaw moment [N m], read relative to the turn (:meth:`Fuzzy2.step`):
    ``p = [1/e_r_max, 1/beta_full, m_max, rows_er]`` (``rows_er`` 1.0: Fig 11's rows are the
    yaw-rate error, 0.0: the sideslip), ``z`` the Fig 11 surface."""
    s = 1.0 if turn >= 0.0 else -1.0
    ue = s * e_r * p[F2_SE]
    ub = s * beta * p[F2_SB]
    if p[F2_ROWS_ER] != 0.0:
        return s * p[F2_M] * bilinear_kernel(z, ue, ub)
    return s * p[F2_M] * bilinear_kernel(z, ub, ue)


class Fuzzy1:
    """Fuzzy PI VSC (Fig 7, Fig 9 rules). ``step(e_r, e_rdot) -> M_corr`` [N m, ISO].

    e_r = r_des - r [rad/s], e_rdot = rdot_des - rdot [rad/s^2]. Stateless (no reset needed).
    A thin owner of :func:`fuzzy1_kernel`'s arrays ``p`` and ``z`` (a writable copy of the
    surface).
    """

    def __init__(self, params: FuzzyParams) -> None:
        self.params = params
        self.surface = FuzzySurface(FUZZY1_TABLE, int(params.n_grid), int(params.n_out))
        self.z = np.array(self.surface.z, dtype=np.float64)
        self.p = np.array([1.0 / params.e_r_max, 1.0 / params.e_rdot_max, params.m_max],
                          dtype=np.float64)

    def reset(self) -> None:
        pass

    def step(self, e_r: float, e_rdot: float) -> float:
        return fuzzy1_kernel(self.p, self.z, e_r, e_rdot)

    __call__ = step


class Fuzzy2:
    """Sideslip-corrected fuzzy VSC (Fig 11 rules). ``step(e_r, beta) -> M_corr`` [N m, ISO].

    e_r = r_des - r [rad/s], beta = vehicle sideslip [rad] (ISO sign). Stateless. The table's
    rows are the yaw-rate error (``fig11_rows = "yaw_rate_error"``, default) or the sideslip.
    A thin owner of :func:`fuzzy2_kernel`'s arrays ``p`` and ``z``.
    """

    def __init__(self, params: FuzzyParams) -> None:
        self.params = params
        self.surface = FuzzySurface(FUZZY2_TABLE, int(params.n_grid), int(params.n_out))
        self.z = np.array(self.surface.z, dtype=np.float64)
        rows_er = getattr(params, "fig11_rows", "yaw_rate_error") == "yaw_rate_error"
        self.p = np.array([1.0 / params.e_r_max, 1.0 / params.beta_full, params.m_max,
                           1.0 if rows_er else 0.0], dtype=np.float64)

    def reset(self) -> None:
        pass

    def step(self, e_r: float, beta: float, turn: float = 1.0) -> float:
        """``turn``: +1 turning left, -1 turning right. The Fig 11 table is not odd, so it is
        not consistent in a fixed left-positive frame: a left and a mirrored right turn would
        get different corrections. We read its signs relative to the turn (inputs and output
        multiplied by ``turn``; positive = pro-cornering), the one frame in which it treats
        both turn directions alike."""
        return fuzzy2_kernel(self.p, self.z, e_r, beta, turn)

    __call__ = step
