"""Scaling of a box QP before an external solver sees it, and back (issue 13).

The caller's problem ``min 1/2 u'Hu - f'u, lb <= u <= ub`` may come in any units (B in
newtons per unit slip, Wu up to 1e7: H entries up to 1e13, u about 0.1). Solvers' absolute
tolerances then mean nothing, and their default equilibration does not fix it (measured:
OSQP, Clarabel and PIQP "solved" up to 0.77 relative objective gap from the optimum;
quadprog "constraints are inconsistent" on a fifth of the problems). So every external
backend solves, in the variables ``x = u / d``,

    minimise  1/2 x' Hs x - fs' x   subject to  lbs <= x <= ubs,
    Hs = D H D,  fs = c D f (times c, as is Hs),  lbs = lb / d,  ubs = ub / d,

with ``d_i = s / sqrt(H_ii)`` (diagonal equilibration of H: ``D H D`` has a constant
diagonal) and the scalar ``s`` chosen so the box fits in [-1, 1] (``s = max_i max(|lb_i|,
|ub_i|) sqrt(H_ii)``; 1 when every bound is 0: variables scaled to the box), and ``c =
1 / s^2`` (objective normalisation: the diagonal of ``Hs`` is 1). The minimiser is the same
(``u* = d x*``); the answer is checked in the caller's units (:mod:`allocators.verify`).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def scale_qp(H, f, lb, ub, Hs, fs, lbs, ubs, d):  # noqa: N803
    """Fill ``Hs, fs, lbs, ubs, d`` (see the module docstring). Returns False when a diagonal
    entry of H is not positive (H not positive definite: nothing is written)."""
    n = H.shape[0]
    s = 0.0
    for i in range(n):
        h = H[i, i]
        if not h > 0.0:
            return False
        r = np.sqrt(h)
        d[i] = 1.0 / r
        b = max(abs(lb[i]), abs(ub[i])) * r
        if b > s:
            s = b
    if not (s > 0.0 and np.isfinite(s)):
        s = 1.0
    inv = 1.0 / s
    for i in range(n):
        di = d[i]
        for j in range(n):
            Hs[i, j] = di * H[i, j] * d[j]
        fs[i] = inv * di * f[i]
    for i in range(n):
        d[i] = s * d[i]
        lbs[i] = lb[i] / d[i]
        ubs[i] = ub[i] / d[i]
    return True


@njit(cache=True)
def unscale(x, d, u):
    """``u = d * x`` (``u`` written in place)."""
    for i in range(x.shape[0]):
        u[i] = d[i] * x[i]


class Scaler:
    """Buffers for one backend instance (reused call to call; solvers that keep pointers to
    their input, DAQP's model, see the same arrays every call)."""

    __slots__ = ("n", "Hs", "fs", "lbs", "ubs", "d", "u")

    def __init__(self) -> None:
        self.n = -1

    def __call__(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> bool:
        n = H.shape[0]
        if n != self.n:
            self.n = n
            self.Hs = np.empty((n, n))
            self.fs = np.empty(n)
            self.lbs = np.empty(n)
            self.ubs = np.empty(n)
            self.d = np.empty(n)
        return bool(scale_qp(H, f, lb, ub, self.Hs, self.fs, self.lbs, self.ubs, self.d))

    def back(self, x: object) -> np.ndarray | None:
        """The answer in the caller's units (a new array), or None when there is none."""
        if x is None:
            return None
        xa = np.asarray(x, dtype=np.float64)
        if xa.shape != (self.n,):
            return None
        u = np.empty(self.n)
        unscale(xa, self.d, u)
        return u
