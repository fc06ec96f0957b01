"""The packed problem layout: one float64 buffer holding a whole problem, for numba kernels.

Passing one array to a compiled kernel costs about 0.1 us of dispatch per argument on this
kind of machine; a problem packed once at construction lets every in-house allocator take
a single array. Layout (row-major)::

    [m, n, wv_diagonal, wu_diagonal, B (m*n), v (m), Wv (m*m), Wu (n*n), ud (n), lb (n), ub (n)]

``AllocationProblem`` exposes ``B``, ``v``, ... as views into this buffer.
"""

from __future__ import annotations

import numpy as np
from numba import njit

HEADER = 4


def packed_size(m: int, n: int) -> int:
    return HEADER + m * n + m + m * m + n * n + 3 * n


def offsets(m: int, n: int) -> dict[str, tuple[int, int]]:
    """Start and end of each field in the buffer."""
    o: dict[str, tuple[int, int]] = {}
    k = HEADER
    for name, size in (("B", m * n), ("v", m), ("Wv", m * m), ("Wu", n * n), ("ud", n),
                       ("lb", n), ("ub", n)):
        o[name] = (k, k + size)
        k += size
    return o


@njit(cache=True)
def unpack(data):
    """Views (m, n, B, v, Wv, Wu, ud, lb, ub) of a packed problem (no copies)."""
    m = int(data[0])
    n = int(data[1])
    k = HEADER
    B = data[k:k + m * n].reshape((m, n))
    k += m * n
    v = data[k:k + m]
    k += m
    Wv = data[k:k + m * m].reshape((m, m))
    k += m * m
    Wu = data[k:k + n * n].reshape((n, n))
    k += n * n
    ud = data[k:k + n]
    k += n
    lb = data[k:k + n]
    k += n
    ub = data[k:k + n]
    return m, n, B, v, Wv, Wu, ud, lb, ub


# validation codes returned by check_packed (index in the second value where relevant)
OK, NONFINITE, LB_GT_UB, WV_ASYM, WU_ASYM, WV_NEG, WU_NONPOS, NEEDS_EIG = 0, 1, 2, 3, 4, 5, 6, 7
H_NONFINITE, F_NONFINITE = 8, 9

#: a weight's least eigenvalue (or diagonal entry) must exceed this fraction of its largest
#: entry to count as positive definite: the same relative test on the diagonal and the
#: eigenvalue paths, so scaling a weight never changes the verdict
DEFINITE_RTOL = 1e-12


@njit(cache=True)
def _symmetry(W):
    """(asymmetric beyond 1e-12 of its largest entry (at least 1), diagonal) of a square W."""
    k = W.shape[0]
    scale = 1.0
    for i in range(k):
        for j in range(k):
            if abs(W[i, j]) > scale:
                scale = abs(W[i, j])
    diag = True
    for i in range(k):
        for j in range(i + 1, k):
            if abs(W[i, j] - W[j, i]) > 1e-12 * scale:
                return True, False
            if W[i, j] != 0.0 or W[j, i] != 0.0:
                diag = False
    return False, diag


@njit(cache=True)
def check_packed(data):
    """Validate a packed problem. Returns (code, field or index).

    For NONFINITE the second value is the field number (0 B, 1 v, 2 Wv, 3 Wu, 4 ud, 5 lb,
    6 ub); for LB_GT_UB the index. Sets the diagonal flags. NEEDS_EIG: a weight is not
    diagonal, so its definiteness needs an eigenvalue test (done by the caller).
    """
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    fields = (B.ravel(), v, Wv.ravel(), Wu.ravel(), ud, lb, ub)
    for fi in range(7):
        a = fields[fi]
        for i in range(a.shape[0]):
            if not np.isfinite(a[i]):
                return NONFINITE, fi
    for i in range(n):
        if lb[i] > ub[i]:
            return LB_GT_UB, i
    wv_asym, wv_diag = _symmetry(Wv)
    if wv_asym:
        return WV_ASYM, 0
    wu_asym, wu_diag = _symmetry(Wu)
    if wu_asym:
        return WU_ASYM, 0
    for i in range(m):
        if Wv[i, i] < 0.0:
            return WV_NEG, i
    wu_max = 0.0
    for i in range(n):
        for j in range(n):
            wu_max = max(wu_max, abs(Wu[i, j]))
    for i in range(n):
        if Wu[i, i] <= DEFINITE_RTOL * wu_max:
            return WU_NONPOS, i
    data[2] = 1.0 if wv_diag else 0.0
    data[3] = 1.0 if wu_diag else 0.0
    if not (wv_diag and wu_diag):
        return NEEDS_EIG, 0
    return check_formed(data)


@njit(cache=True)
def check_formed(data):
    """H = B'WvB + Wu and f = B'Wv v + Wu ud finite once formed (no storage: entry by entry).

    Returns (OK | H_NONFINITE | F_NONFINITE, 0). A problem whose H or f overflows double
    precision cannot be solved by any allocator; it is refused at construction."""
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    for i in range(n):
        for j in range(n):
            s = Wu[i, j]
            for k in range(m):
                t = 0.0
                for q in range(m):
                    t += Wv[k, q] * B[q, j]
                s += B[k, i] * t
            if not np.isfinite(s):
                return H_NONFINITE, 0
        s = 0.0
        for j in range(n):
            s += Wu[i, j] * ud[j]
        for k in range(m):
            t = 0.0
            for q in range(m):
                t += Wv[k, q] * v[q]
            s += B[k, i] * t
        if not np.isfinite(s):
            return F_NONFINITE, 0
    return OK, 0
