"""Fuzzy1/Fuzzy2 (Section 2.3): surface vs direct skfuzzy Mamdani, symmetry, signs."""

import dataclasses

import numpy as np
import pytest
import skfuzzy
from numba import njit

from vsc.fuzzy import (
    FUZZY1_TABLE,
    FUZZY2_TABLE,
    LEVELS,
    Fuzzy1,
    Fuzzy2,
    FuzzySurface,
    bilinear_kernel,
    fuzzy1_kernel,
    fuzzy2_kernel,
    mamdani,
)
from vsc.params import FuzzyParams, ParameterError, load

FP = load(FuzzyParams)
CENTERS = np.linspace(-1, 1, 9)


def skfuzzy_point(table, u_row, u_col, n_out=int(FP.n_out)):
    """Independent Mamdani evaluation, one point, written with skfuzzy primitives only."""
    x = np.linspace(-1, 1, 801)
    y = np.linspace(-1, 1, n_out)
    in_mf = [skfuzzy.trimf(x, [c - 0.25, c, c + 0.25]) for c in CENTERS]
    out_mf = [skfuzzy.trimf(y, [c - 0.25, c, c + 0.25]) for c in CENTERS]
    mr = [skfuzzy.interp_membership(x, m, u_row) for m in in_mf]
    mc = [skfuzzy.interp_membership(x, m, u_col) for m in in_mf]
    agg = np.zeros_like(y)
    for i in range(9):
        for j in range(9):
            w = np.fmin(mr[i], mc[j])
            agg = np.fmax(agg, np.fmin(w, out_mf[LEVELS.index(table[i][j])]))
    return skfuzzy.defuzz(y, agg, "centroid")


@pytest.mark.parametrize("table", [FUZZY1_TABLE, FUZZY2_TABLE], ids=["fuzzy1", "fuzzy2"])
def test_surface_matches_direct_skfuzzy(table):
    surf = FuzzySurface(table, int(FP.n_grid), int(FP.n_out))
    rng = np.random.default_rng(7)
    pts = rng.uniform(-1, 1, (40, 2))
    direct = np.array([skfuzzy_point(table, a, b) for a, b in pts])
    interp = np.array([surf(a, b) for a, b in pts])
    # within the grid error: no worse than the surface's variation over the point's grid cell
    h = 2.0 / (surf.n_grid - 1)
    for (a, b), d, v in zip(pts, direct, interp, strict=True):
        i = min(int((a + 1) / h), surf.n_grid - 2)
        j = min(int((b + 1) / h), surf.n_grid - 2)
        cell = surf.z[i:i + 2, j:j + 2]
        assert abs(v - d) <= np.ptp(cell) + 1e-3
    assert np.max(np.abs(interp - direct)) < 0.05
    many = rng.uniform(-1, 1, (2000, 2))
    err = mamdani(table, many[:, 0], many[:, 1], int(FP.n_out)) - np.array(
        [surf(a, b) for a, b in many])
    assert np.mean(np.abs(err)) < 1e-3 and np.max(np.abs(err)) < 0.05
    # the vectorised construction equals the skfuzzy evaluation exactly (not just within grid)
    np.testing.assert_allclose(mamdani(table, pts[:8, 0], pts[:8, 1], int(FP.n_out)), direct[:8],
                               atol=1e-9)
    # at grid nodes the surface is the exact evaluation
    g = surf.grid
    for i, j in [(0, 0), (10, 33), (40, 40), (80, 5), (57, 71), (160, 160)]:
        assert surf(g[i], g[j]) == pytest.approx(skfuzzy_point(table, g[i], g[j]), abs=1e-9)


def test_fuzzy1_table_and_surface_are_odd():
    idx = np.array([[LEVELS.index(v) - 4 for v in row] for row in FUZZY1_TABLE])
    np.testing.assert_array_equal(idx, -idx[::-1, ::-1])
    z = Fuzzy1(FP).surface.z
    np.testing.assert_allclose(z, -z[::-1, ::-1], atol=1e-12)
    assert Fuzzy1(FP).step(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)


def test_fuzzy2_table_rows_are_even_not_odd():
    idx = np.array([[LEVELS.index(v) - 4 for v in row] for row in FUZZY2_TABLE])
    np.testing.assert_array_equal(idx, idx[:, ::-1])  # every row even in its column variable
    assert not np.array_equal(idx, -idx[::-1, ::-1])  # as printed, not odd
    z = Fuzzy2(FP).surface.z
    np.testing.assert_allclose(z, z[:, ::-1], atol=1e-12)
    assert Fuzzy2(FP).step(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)


def test_signs_oversteer_left_turn_gives_clockwise_moment():
    f1, f2 = Fuzzy1(FP), Fuzzy2(FP)
    # left turn, r above r_des (oversteer): e_r = r_des - r < 0, sideslip negative (ISO)
    for e_r in (-0.02, -0.05, -0.1, -0.2):
        for e_rdot in (-0.5, 0.0, 0.3):
            assert f1.step(e_r, e_rdot) < 0
        for beta in (-0.03, -0.08, -0.2):
            assert f2.step(e_r, beta) < 0
    # understeer in a left turn: r below r_des -> counter-clockwise (Fuzzy1)
    assert f1.step(0.05, 0.0) > 0
    # mirror: oversteer in a right turn -> counter-clockwise
    assert f1.step(0.05, 0.2) > 0
    assert f2.step(0.05, 0.2, -1.0) > 0


def test_scaling_and_saturation():
    f1 = Fuzzy1(FP)
    full = f1.step(10.0, 10.0)  # clipped inputs
    assert full == pytest.approx(FP.m_max * (1 - 0.25 / 3), rel=1e-3)  # centroid of an edge set
    assert f1.step(FP.e_r_max, 0.0) == pytest.approx(f1.surface(1.0, 0.0) * FP.m_max)
    f2 = Fuzzy2(FP)
    # rows: yaw-rate error (the default reading of Fig 11)
    assert f2.step(0.3 * FP.e_r_max, 0.5 * FP.beta_full) == pytest.approx(
        f2.surface(0.3, 0.5) * FP.m_max)


def test_bad_table():
    with pytest.raises(ParameterError, match="9 x 9"):
        FuzzySurface((("N4",) * 9,) * 8)
    bad = tuple(tuple("P5" if (i, j) == (0, 0) else v for j, v in enumerate(r))
                for i, r in enumerate(FUZZY1_TABLE))
    with pytest.raises(ParameterError, match="unknown level"):
        FuzzySurface(bad)


def test_fuzzy2_treats_mirrored_turns_alike():
    """Read relative to the turn, a right turn is the mirror image of a left one."""
    from vsc.fuzzy import Fuzzy2
    from vsc.params import FuzzyParams, load

    f = Fuzzy2(load(FuzzyParams))
    rng = np.random.default_rng(1)
    for e, b in rng.uniform(-0.2, 0.2, size=(50, 2)):
        assert f.step(e, b, 1.0) == pytest.approx(-f.step(-e, -b, -1.0), abs=1e-9)


def test_fuzzy2_rows_are_the_yaw_rate_error_as_in_fig9():
    """Section 2.3: Fuzzy2 is Fuzzy1's scheme with the sideslip in place of the yaw-acceleration
    error, so the yaw-rate error labels Fig 11's rows, as it does Fig 9's: a full under-yaw at
    zero sideslip asks a pro-cornering moment (row P4, column ZERO: P2), a full over-yaw a
    contra-cornering one (row N4: N2). The transposed reading (rows = sideslip) gives N4 for both."""
    import dataclasses

    f = Fuzzy2(FP)
    assert FP.fig11_rows == "yaw_rate_error"
    for turn in (1.0, -1.0):
        assert turn * f.step(turn * FP.e_r_max, 0.0, turn) > 0.3 * FP.m_max  # under-yaw: pro
        assert turn * f.step(-turn * FP.e_r_max, 0.0, turn) < -0.3 * FP.m_max  # over-yaw: contra
    other = Fuzzy2(dataclasses.replace(FP, fig11_rows="sideslip"))
    assert other.step(FP.e_r_max, 0.0) < -0.8 * FP.m_max  # the transposed reading's N4
    assert other.step(0.3 * FP.e_r_max, 0.5 * FP.beta_full) == pytest.approx(
        other.surface(0.5, 0.3) * FP.m_max)


def test_fig11_rows_is_checked():
    from vsc.params import load

    with pytest.raises(ParameterError, match="fig11_rows"):
        load(FuzzyParams, table={"fuzzy": {**{k: getattr(FP, k) for k in (
            "e_r_max", "e_rdot_max", "beta_full", "m_max", "n_grid", "n_out")},
            "fig11_rows": "columns"}})


# --------------------------------------------------------------------------- reference
# Fuzzy1/Fuzzy2 as they were before the compiled step kernels (commit 530e99d), verbatim but for
# the names: the kernels must give bit for bit what they gave.

class RefFuzzy1:
    """Fuzzy PI VSC (Fig 7, Fig 9 rules). ``step(e_r, e_rdot) -> M_corr`` [N m, ISO].

    e_r = r_des - r [rad/s], e_rdot = rdot_des - rdot [rad/s^2]. Stateless (no reset needed).
    """

    def __init__(self, params: FuzzyParams) -> None:
        self.params = params
        self.surface = FuzzySurface(FUZZY1_TABLE, int(params.n_grid), int(params.n_out))
        self._z = self.surface.z
        self._sr = 1.0 / params.e_r_max
        self._sc = 1.0 / params.e_rdot_max
        self._m = params.m_max

    def reset(self) -> None:
        pass

    def step(self, e_r: float, e_rdot: float) -> float:
        return self._m * bilinear_kernel(self._z, e_r * self._sr, e_rdot * self._sc)

    __call__ = step


class RefFuzzy2:
    """Sideslip-corrected fuzzy VSC (Fig 11 rules). ``step(e_r, beta) -> M_corr`` [N m, ISO].

    e_r = r_des - r [rad/s], beta = vehicle sideslip [rad] (ISO sign). Stateless. The table's
    rows are the yaw-rate error (``fig11_rows = "yaw_rate_error"``, default) or the sideslip.
    """

    def __init__(self, params: FuzzyParams) -> None:
        self.params = params
        self.surface = FuzzySurface(FUZZY2_TABLE, int(params.n_grid), int(params.n_out))
        self._z = self.surface.z
        self._rows_er = getattr(params, "fig11_rows", "yaw_rate_error") == "yaw_rate_error"
        self._se = 1.0 / params.e_r_max
        self._sb = 1.0 / params.beta_full
        self._m = params.m_max

    def reset(self) -> None:
        pass

    def step(self, e_r: float, beta: float, turn: float = 1.0) -> float:
        """``turn``: +1 turning left, -1 turning right. The Fig 11 table is not odd, so it is
        not consistent in a fixed left-positive frame: a left and a mirrored right turn would
        get different corrections. We read its signs relative to the turn (inputs and output
        multiplied by ``turn``; positive = pro-cornering), the one frame in which it treats
        both turn directions alike."""
        s = 1.0 if turn >= 0.0 else -1.0
        ue = s * e_r * self._se
        ub = s * beta * self._sb
        if self._rows_er:
            return s * self._m * bilinear_kernel(self._z, ue, ub)
        return s * self._m * bilinear_kernel(self._z, ub, ue)

    __call__ = step


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.int64)


def _inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    """Errors inside and beyond the universes (clipped), exact zeros, grid nodes, both turns."""
    a = rng.normal(0, 0.15, (n, 3)) * rng.choice([0.1, 1.0, 10.0], (n, 3))
    a[rng.random(n) < 0.05, 0] = 0.0
    a[rng.random(n) < 0.05, 1] = -0.0
    a[:, 2] = rng.choice([1.0, -1.0, 0.0, -0.0, 0.3], n)
    return a


@pytest.mark.parametrize("rows", ["yaw_rate_error", "sideslip"])
def test_fuzzy_kernels_are_bit_identical_to_the_python_steps(rows: str) -> None:
    fp = dataclasses.replace(FP, fig11_rows=rows)
    rng = np.random.default_rng(3)
    a = _inputs(rng, 20000)
    g = np.linspace(-1, 1, int(FP.n_grid))
    a[:g.size, 0] = g * FP.e_r_max  # on grid nodes
    a[:g.size, 1] = g[::-1] * FP.beta_full
    r1, n1 = RefFuzzy1(fp), Fuzzy1(fp)
    r2, n2 = RefFuzzy2(fp), Fuzzy2(fp)
    want1 = [r1.step(e, d) for e, d, _ in a]
    got1 = [n1.step(e, d) for e, d, _ in a]
    want2 = [r2.step(e, b, t) for e, b, t in a]
    got2 = [n2.step(e, b, t) for e, b, t in a]
    np.testing.assert_array_equal(_bits(got1), _bits(want1))
    np.testing.assert_array_equal(_bits(got2), _bits(want2))
    assert n2.step(0.05, 0.02) == r2.step(0.05, 0.02)  # turn defaults to +1
    assert n1(0.05, 0.02) == r1(0.05, 0.02) and n2(0.05, 0.02, -1.0) == r2(0.05, 0.02, -1.0)
    assert n2.p[3] == (1.0 if rows == "yaw_rate_error" else 0.0)


def test_fuzzy_arrays() -> None:
    f1, f2 = Fuzzy1(FP), Fuzzy2(FP)
    np.testing.assert_array_equal(f1.z, f1.surface.z)
    assert f1.z.flags.writeable and f1.z.flags.c_contiguous
    np.testing.assert_array_equal(f1.p, [1.0 / FP.e_r_max, 1.0 / FP.e_rdot_max, FP.m_max])
    np.testing.assert_array_equal(f2.p, [1.0 / FP.e_r_max, 1.0 / FP.beta_full, FP.m_max, 1.0])
    assert fuzzy1_kernel(f1.p, f1.z, 0.1, 0.2) == f1.step(0.1, 0.2)
    assert fuzzy2_kernel(f2.p, f2.z, 0.1, 0.2, -1.0) == f2.step(0.1, 0.2, -1.0)
    # the live arrays: a changed scaling is the step's
    f1.p[2] = 2.0 * FP.m_max
    assert f1.step(0.1, 0.2) == 2.0 * FP.m_max * bilinear_kernel(f1.z, 0.1 / FP.e_r_max,
                                                                 0.2 / FP.e_rdot_max)


@njit(cache=False)
def _fuzzy_compiled(p1, z1, p2, z2, a):
    out = np.empty((a.shape[0], 2))
    for k in range(a.shape[0]):
        out[k, 0] = fuzzy1_kernel(p1, z1, a[k, 0], a[k, 1])
        out[k, 1] = fuzzy2_kernel(p2, z2, a[k, 0], a[k, 1], a[k, 2])
    return out


def test_fuzzy_kernels_run_inside_a_compiled_loop() -> None:
    a = _inputs(np.random.default_rng(8), 5000)
    f1, f2 = Fuzzy1(FP), Fuzzy2(FP)
    got = _fuzzy_compiled(f1.p, f1.z, f2.p, f2.z, a)
    r1, r2 = RefFuzzy1(FP), RefFuzzy2(FP)
    want = np.array([(r1.step(e, d), r2.step(e, d, t)) for e, d, t in a])
    np.testing.assert_array_equal(_bits(got), _bits(want))


def _mamdani_skfuzzy(table, u_row, u_col, n_out):
    """The surface construction as it was written with scikit-fuzzy (session 5): the
    reference of vsc.fuzzy.mamdani's restated primitives, to the bit."""
    lev = np.array([[LEVELS.index(v) for v in row] for row in table])
    y = np.linspace(-1.0, 1.0, n_out)
    out_mf = np.stack([skfuzzy.trimf(y, [c - 0.25, c, c + 0.25]) for c in CENTERS])

    def mem(u):
        u = np.clip(np.atleast_1d(np.asarray(u, dtype=np.float64)), -1.0, 1.0)
        return np.stack([skfuzzy.trimf(u, [c - 0.25, c, c + 0.25]) for c in CENTERS], axis=1)

    m1, m2 = mem(u_row), mem(u_col)
    w = np.minimum(m1[:, :, None], m2[:, None, :])
    strength = np.zeros((m1.shape[0], 9))
    for lv in range(9):
        mask = lev == lv
        if mask.any():
            strength[:, lv] = w[:, mask].max(axis=1)
    agg = np.minimum(strength[:, :, None], out_mf[None, :, :]).max(axis=1)
    h = np.diff(y)[None, :]
    y1, y2 = agg[:, :-1], agg[:, 1:]
    area = 0.5 * h * (y1 + y2)
    moment_area = 0.5 * h * (y[None, :-1] * (y1 + y2) + h * (y1 + 2.0 * y2) / 3.0)
    return moment_area.sum(axis=1) / np.maximum(area.sum(axis=1), np.finfo(float).eps)


def test_trimf_is_skfuzzy_trimf_to_the_bit():
    from vsc.fuzzy import trimf

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-1.5, 1.5, 5000), np.linspace(-1.0, 1.0, 801), CENTERS,
                        CENTERS + 0.25, CENTERS - 0.25])
    for c in CENTERS:
        np.testing.assert_array_equal(trimf(x, c - 0.25, c, c + 0.25),
                                      skfuzzy.trimf(x, [c - 0.25, c, c + 0.25]))
    for a, b, c in [(0.0, 0.0, 0.5), (-0.5, 0.0, 0.0), (0.2, 0.2, 0.2)]:  # shoulders, a spike
        np.testing.assert_array_equal(trimf(x, a, b, c), skfuzzy.trimf(x, [a, b, c]))


@pytest.mark.parametrize("table", [FUZZY1_TABLE, FUZZY2_TABLE], ids=["fuzzy1", "fuzzy2"])
def test_surface_construction_is_the_skfuzzy_one_to_the_bit(table):
    """mamdani's restated trimf, support-limited aggregation and in-place centroid give the
    numbers of the scikit-fuzzy construction exactly, on a grid and at random points."""
    g = np.linspace(-1.0, 1.0, 61)
    ur, uc = np.meshgrid(g, g, indexing="ij")
    rng = np.random.default_rng(11)
    pts = rng.uniform(-1.2, 1.2, (700, 2))
    u_row = np.concatenate([ur.ravel(), pts[:, 0]])
    u_col = np.concatenate([uc.ravel(), pts[:, 1]])
    for n_out in (int(FP.n_out), 57):
        np.testing.assert_array_equal(mamdani(table, u_row, u_col, n_out, chunk=300),
                                      _mamdani_skfuzzy(table, u_row, u_col, n_out))


def test_building_a_fuzzy_vsc_does_not_import_scikit_fuzzy():
    """scikit-fuzzy (and the scipy.spatial it loads) cost 0.25 s of every process that built a
    fuzzy VSC; it is the tests' reference only."""
    import subprocess
    import sys

    code = ("import sys; from vsc.fuzzy import Fuzzy1, Fuzzy2; from vsc.params import FuzzyParams, "
            "load; p = load(FuzzyParams); Fuzzy1(p); Fuzzy2(p); "
            "print(sorted(m for m in sys.modules if m.startswith(('skfuzzy', 'scipy.spatial'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_surface_is_stored_beside_numbas_cache_and_read_back_to_the_bit(tmp_path, monkeypatch):
    """A surface is built once per version of the sources: stored under NUMBA_CACHE_DIR,
    read back (the same bits, no inference run), rebuilt when its file is damaged, and not
    stored at all when no cache folder is set."""
    import vsc.fuzzy as fz

    table, n_grid, n_out = FUZZY1_TABLE, 21, 101
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    fz._surface.cache_clear()
    built = fz._surface(table, n_grid, n_out)
    path = fz._stored_surface_path(table, n_grid, n_out)
    assert path is not None and path.is_file() and path.parent.parent == tmp_path
    assert not list(path.parent.glob("*.tmp.npy"))

    def no_inference(*a, **k):
        raise AssertionError("the stored surface should have been read")

    fz._surface.cache_clear()
    monkeypatch.setattr(fz, "mamdani", no_inference)
    read = fz._surface(table, n_grid, n_out)
    assert read.tobytes() == built.tobytes() and not read.flags.writeable
    monkeypatch.undo()

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    path.write_bytes(b"not an npy file")
    fz._surface.cache_clear()
    again = fz._surface(table, n_grid, n_out)
    assert again.tobytes() == built.tobytes()
    assert np.load(path).tobytes() == built.tobytes()  # rewritten

    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert fz._stored_surface_path(table, n_grid, n_out) is None
    fz._surface.cache_clear()
