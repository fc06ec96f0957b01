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

from .layout import WV_DIAG, box
from .linalg import form_hf_ws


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
def scale_packed(data, buf):
    """Form H and f from the packed problem and scale them, all into ``buf`` (layout of
    :class:`Scaler`): [Hs (n*n), fs, -fs, lbs, ubs, d, H (n*n), f, scratch (m*n + m)].
    One compiled call with two arguments (dispatch costs about 0.1 us per argument)."""
    m = int(data[0])
    n = int(data[1])
    nn = n * n
    Hs = buf[:nn].reshape((n, n))
    k = nn
    fs = buf[k:k + n]
    mfs = buf[k + n:k + 2 * n]
    lbs = buf[k + 2 * n:k + 3 * n]
    ubs = buf[k + 3 * n:k + 4 * n]
    d = buf[k + 4 * n:k + 5 * n]
    k += 5 * n
    H = buf[k:k + nn].reshape((n, n))
    f = buf[k + nn:k + nn + n]
    k += nn + n
    form_hf_ws(data, H, f, buf[k:k + m * n + m])
    if data[WV_DIAG] == 0.0:  # a full Wv: symmetrise, as AllocationProblem.H does
        for i in range(n):
            for j in range(i + 1, n):
                a = 0.5 * (H[i, j] + H[j, i])
                H[i, j] = a
                H[j, i] = a
    m, n, ud, lb, ub = box(data)
    ok = scale_qp(H, f, lb, ub, Hs, fs, lbs, ubs, d)
    for i in range(n):
        mfs[i] = -fs[i]
    return ok


def buffer_size(m: int, n: int) -> int:
    return 2 * n * n + 6 * n + m * n + m


class Scaler:
    """Buffers for one backend instance (reused call to call; solvers that keep pointers to
    their input, DAQP's model, see the same arrays every call): ``Hs``, ``fs``, ``mfs``
    (``-fs``, the solvers' linear term), ``lbs``, ``ubs``, ``d``, and the unscaled ``H``,
    ``f`` (for the certificate), all views of one array ``buf``."""

    __slots__ = ("n", "shape", "buf", "Hs", "fs", "mfs", "lbs", "ubs", "d", "H", "f")

    def __init__(self) -> None:
        self.n = -1
        self.shape: tuple[int, ...] = ()

    def __call__(self, p: object) -> bool:
        """Scale problem ``p`` (an AllocationProblem) into the buffers; False when H has a
        non-positive diagonal entry."""
        shape = p.B.shape  # type: ignore[attr-defined]
        if shape != self.shape:
            m, n = shape
            self.shape, self.n = shape, n
            self.buf = b = np.empty(buffer_size(m, n))
            nn = n * n
            self.Hs = b[:nn].reshape(n, n)
            self.fs, self.mfs = b[nn:nn + n], b[nn + n:nn + 2 * n]
            self.lbs, self.ubs = b[nn + 2 * n:nn + 3 * n], b[nn + 3 * n:nn + 4 * n]
            self.d = b[nn + 4 * n:nn + 5 * n]
            k = nn + 5 * n
            self.H = b[k:k + nn].reshape(n, n)
            self.f = b[k + nn:k + nn + n]
        return bool(scale_packed(p.data, self.buf))  # type: ignore[attr-defined]
