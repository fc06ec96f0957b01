"""The packed problem layout: one float64 buffer holding a whole problem, for compiled kernels.

Passing one array to a compiled kernel costs about 0.1 us of dispatch per argument on this
kind of machine; a problem packed once at construction lets every in-house allocator take
a single array. Layout (row-major; the C ports in ``allocators/c`` read the same buffer)::

    [m, n, wv_diagonal, wu_diagonal, B (m*n), v (m), Wv (m*m), Wu (n*n), ud (n), lb (n), ub (n)]

The offsets are stated once, in :func:`_field_offsets`; :class:`Layout` (Python: packing,
views, slices) and :func:`field_offsets` (the same function compiled, for kernels that read
the buffer by offset) both use it. ``AllocationProblem`` exposes ``B``, ``v``, ... as views
into its buffer (``Layout.views``).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np
from numba import njit

HEADER = 4
#: header slots holding the diagonal flags (1.0: the weight is diagonal), set from the check
WV_DIAG, WU_DIAG = 2, 3
#: the fields in buffer order
FIELDS = ("B", "v", "Wv", "Wu", "ud", "lb", "ub")


def _field_offsets(m, n):  # noqa: ANN001, ANN202  (compiled too: no annotations)
    """(oB, ov, oWv, oWu, oud, olb, oub, size): start of each field and the buffer size."""
    ob = 4  # HEADER
    ov = ob + m * n
    owv = ov + m
    owu = owv + m * m
    oud = owu + n * n
    olb = oud + n
    oub = olb + n
    return ob, ov, owv, owu, oud, olb, oub, oub + n


#: :func:`_field_offsets` compiled (inlined into the kernels that read by offset)
field_offsets = njit(inline="always", cache=True)(_field_offsets)


class Views(NamedTuple):
    """Views of a packed buffer's fields (no copies)."""

    B: np.ndarray
    v: np.ndarray
    Wv: np.ndarray
    Wu: np.ndarray
    ud: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


@functools.lru_cache(maxsize=64)
def layout(m: int, n: int) -> Layout:
    """The (shared, immutable by convention) :class:`Layout` of an (m, n) problem."""
    return Layout(m, n)


class Layout:
    """Where each field of an (m, n) problem lives in its packed buffer.

    ``Layout(2, 4).size`` is the buffer length, ``.slices[name]`` / ``.offsets[name]`` the
    (start, end) of a field, ``.pack(B, v, Wv, Wu, ud, lb, ub)`` a new buffer (flags 0: the
    check sets them), ``.views(data)`` the fields of a buffer as arrays of their shapes.
    """

    __slots__ = ("m", "n", "size", "offsets", "slices", "shapes", "_spans")

    def __init__(self, m: int, n: int) -> None:
        m, n = int(m), int(n)
        if m < 1 or n < 1:
            raise ValueError(f"Layout: need m >= 1 and n >= 1, got ({m}, {n})")
        o = _field_offsets(m, n)
        self.m, self.n, self.size = m, n, o[-1]
        self.offsets: dict[str, tuple[int, int]] = {f: (o[i], o[i + 1])
                                                    for i, f in enumerate(FIELDS)}
        self.slices = {f: slice(a, b) for f, (a, b) in self.offsets.items()}
        self._spans = tuple(self.offsets[f] for f in FIELDS)
        self.shapes = {"B": (m, n), "v": (m,), "Wv": (m, m), "Wu": (n, n), "ud": (n,),
                       "lb": (n,), "ub": (n,)}

    @classmethod
    def of(cls, data: np.ndarray) -> Layout:
        """The layout a buffer's header declares."""
        return cls(int(data[0]), int(data[1]))

    def pack(self, B: Any, v: Any, Wv: Any, Wu: Any, ud: Any, lb: Any, ub: Any) -> np.ndarray:  # noqa: N803
        """A new buffer holding the fields (float64 arrays of the fields' sizes; the flags are
        0 until the check's are written)."""
        return np.concatenate((np.array([self.m, self.n, 0.0, 0.0]), np.ravel(B), v,
                               np.ravel(Wv), np.ravel(Wu), ud, lb, ub))

    def views(self, data: np.ndarray) -> Views:
        """The fields of ``data`` (views; read-only when ``data`` is)."""
        (b0, b1), (v0, v1), (x0, x1), (w0, w1), (d0, d1), (l0, l1), (u0, u1) = self._spans
        m, n = self.m, self.n
        return Views(data[b0:b1].reshape(m, n), data[v0:v1], data[x0:x1].reshape(m, m),
                     data[w0:w1].reshape(n, n), data[d0:d1], data[l0:l1], data[u0:u1])

    def __repr__(self) -> str:
        return f"Layout(m={self.m}, n={self.n}, size={self.size})"


def packed_size(m: int, n: int) -> int:
    return _field_offsets(m, n)[-1]


def offsets(m: int, n: int) -> dict[str, tuple[int, int]]:
    """Start and end of each field in the buffer (``Layout(m, n).offsets``)."""
    return Layout(m, n).offsets


@njit(cache=True)
def unpack(data):
    """Views (m, n, B, v, Wv, Wu, ud, lb, ub) of a packed problem (no copies)."""
    m = int(data[0])
    n = int(data[1])
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    return (m, n, data[ob:ov].reshape((m, n)), data[ov:owv], data[owv:owu].reshape((m, m)),
            data[owu:oud].reshape((n, n)), data[oud:olb], data[olb:oub], data[oub:end])


@njit(cache=True)
def box(data):
    """(m, n, ud, lb, ub) of a packed problem: three views, not the nine of :func:`unpack`."""
    m = int(data[0])
    n = int(data[1])
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    return m, n, data[oud:olb], data[olb:oub], data[oub:end]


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
    """Validate a packed problem. Returns (code, field or index, wv_diagonal, wu_diagonal).

    For NONFINITE the second value is the field number (0 B, 1 v, 2 Wv, 3 Wu, 4 ud, 5 lb,
    6 ub); for LB_GT_UB the index. The flags say whether each weight is diagonal (False
    until the symmetry tests ran); the caller writes them into the header (``data[WV_DIAG]``,
    ``data[WU_DIAG]``: the kernels read them there). NEEDS_EIG: a weight is not diagonal, so
    its definiteness needs an eigenvalue test (done by the caller), then :func:`check_formed`.
    The buffer is not written.
    """
    m, n, B, v, Wv, Wu, ud, lb, ub = unpack(data)
    fields = (B.ravel(), v, Wv.ravel(), Wu.ravel(), ud, lb, ub)
    for fi in range(7):
        a = fields[fi]
        for i in range(a.shape[0]):
            if not np.isfinite(a[i]):
                return NONFINITE, fi, False, False
    for i in range(n):
        if lb[i] > ub[i]:
            return LB_GT_UB, i, False, False
    wv_asym, wv_diag = _symmetry(Wv)
    if wv_asym:
        return WV_ASYM, 0, False, False
    wu_asym, wu_diag = _symmetry(Wu)
    if wu_asym:
        return WU_ASYM, 0, wv_diag, False
    for i in range(m):
        if Wv[i, i] < 0.0:
            return WV_NEG, i, wv_diag, wu_diag
    wu_max = 0.0
    for i in range(n):
        for j in range(n):
            wu_max = max(wu_max, abs(Wu[i, j]))
    for i in range(n):
        if Wu[i, i] <= DEFINITE_RTOL * wu_max:
            return WU_NONPOS, i, wv_diag, wu_diag
    if not (wv_diag and wu_diag):
        return NEEDS_EIG, 0, wv_diag, wu_diag
    code, where = check_formed(data)
    return code, where, wv_diag, wu_diag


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
