"""``linalg.chol_solve_at`` (the flat, by-offset Cholesky solve ``active_set`` and
``fixed_point_newton`` inline) is ``linalg.chol_solve_subset``'s arithmetic: the same answer to
the bit, the same flop count, and the same failure at a non-positive pivot."""

import numpy as np
import pytest
from numba import njit

from allocators.linalg import chol_solve_at, chol_solve_subset


@njit(cache=True)
def _flat(Hbuf, oH, n, idx, oi, k, ws, oL, ob, ox):  # noqa: ANN001, ANN202
    return chol_solve_at(Hbuf, oH, n, idx, oi, k, ws, oL, ws, ob, ws, ox)


def _case(rng: np.random.Generator, n: int, spd: bool) -> tuple:
    A = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-3, 3, n)
    H = A @ A.T + (1e-3 * np.eye(n) if spd else -5.0 * np.abs(A).max() ** 2 * np.eye(n))
    k = int(rng.integers(1, n + 1))
    free = np.sort(rng.permutation(n)[:k]).astype(np.int64)
    rhs = rng.standard_normal(n)
    return H, free, k, rhs


@pytest.mark.parametrize("spd", [True, False])
def test_flat_solve_is_the_array_solve_bit_for_bit(spd):
    rng = np.random.default_rng(7 if spd else 8)
    fails = 0
    for _ in range(200):
        n = int(rng.integers(1, 9))
        H, free, k, rhs = _case(rng, n, spd)
        L = np.empty((n, n))
        x = np.empty(n)
        ok, fl = chol_solve_subset(H, rhs, free, k, L, x)
        # the same problem at offsets in shared buffers, garbage around it
        oH, oi = 3, 2
        Hbuf = np.concatenate([np.full(oH, np.nan), H.ravel()])
        idx = np.concatenate([np.full(oi, -7), free, np.full(n - k, -7)]).astype(np.int64)
        ob, ox, oL = 1, 1 + n, 1 + 2 * n
        ws = np.full(oL + n * n + 2, np.nan)
        ws[ob:ob + k] = rhs[:k]
        ok2, fl2 = _flat(Hbuf, oH, n, idx, oi, k, ws, oL, ob, ox)
        assert (ok2, fl2) == (ok, fl)
        fails += not ok
        if ok:
            assert ws[ox:ox + k].tobytes() == x[:k].tobytes()
    assert (fails > 0) == (not spd)  # the indefinite cases do meet non-positive pivots
