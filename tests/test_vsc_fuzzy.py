"""Fuzzy1/Fuzzy2 (Section 2.3): surface vs direct skfuzzy Mamdani, symmetry, signs."""

import numpy as np
import pytest
import skfuzzy

from vsc.fuzzy import (
    FUZZY1_TABLE,
    FUZZY2_TABLE,
    LEVELS,
    Fuzzy1,
    Fuzzy2,
    FuzzySurface,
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
