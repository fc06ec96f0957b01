"""Small dense kernels shared by the in-house allocators, counting their flops (numba).

Every kernel returns its flop count, counted operation by operation (see ``flops.py`` for the
convention). They work on index subsets so active-set methods need no copies.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .layout import WU_DIAG, WV_DIAG, field_offsets


@njit(cache=True)
def form_hf(data, H, f):
    """H = B'WvB + Wu, f = B'Wv v + Wu ud from a packed problem, exploiting diagonal weights
    (flags set by the problem's validation). Returns flops."""
    m = int(data[0])
    n = int(data[1])
    return form_hf_ws(data, H, f, np.empty(m * n + m))


@njit(cache=True, error_model="numpy")
def form_hf_ws(data, H, f, scratch):
    """:func:`form_hf` with caller-supplied scratch of at least m*n + m (no allocation); ``H``
    a C-contiguous n x n array.

    Reads the packed buffer by offset (``layout.py``) instead of through array views: on
    these 2x4 problems creating the views cost more than the arithmetic. The arithmetic is
    :func:`form_hf_at`'s (one source, :func:`_form_hf_into`)."""
    m = int(data[0])
    n = int(data[1])
    return _form_hf_into(data, m, n, H.reshape(n * n), 0, f, 0, scratch, 0)


@njit(inline="always", error_model="numpy")
def form_hf_at(data, m, n, out, oH, of, osc):
    """:func:`form_hf_ws` (H = B'WvB + Wu, f = B'Wv v + Wu ud, seed eq 91's normal
    equations, diagonal weights exploited) writing H row-major at ``out[oH:]``, f at
    ``out[of:]`` with scratch ``out[osc:osc + m n + m]``, for sizes the caller gives (constant
    ones unroll). The same operations in the same order (one source, :func:`_form_hf_into`;
    tested bit for bit against it); returns flops."""
    return _form_hf_into(data, m, n, out, oH, out, of, out, osc)


@njit(inline="always", error_model="numpy")
def _form_hf_into(data, m, n, Hb, oH, fb, of, sb, osc):
    """The arithmetic of :func:`form_hf_ws` and :func:`form_hf_at`: H row-major at
    ``Hb[oH:oH + n n]``, f at ``fb[of:of + n]``, scratch ``sb[osc:osc + m n + m]`` (flat
    buffers, possibly the same one). Returns flops."""
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    fl = 0
    wv_diag = data[WV_DIAG] != 0.0
    wu_diag = data[WU_DIAG] != 0.0
    if wv_diag:  # WB = Wv B (row-major at sb[osc:])
        for i in range(m):
            w = data[owv + i * m + i]
            for j in range(n):
                sb[osc + i * n + j] = w * data[ob + i * n + j]
        fl += m * n
    else:
        for i in range(m):
            for j in range(n):
                s = data[owv + i * m] * data[ob + j]
                for k in range(1, m):
                    s += data[owv + i * m + k] * data[ob + k * n + j]
                sb[osc + i * n + j] = s
        fl += m * n * (2 * m - 1)
    for i in range(n):  # H = B' (Wv B)
        for j in range(n):
            s = data[ob + i] * sb[osc + j]
            for k in range(1, m):
                s += data[ob + k * n + i] * sb[osc + k * n + j]
            Hb[oH + i * n + j] = s
    fl += n * n * (2 * m - 1)
    if wu_diag:
        for i in range(n):
            Hb[oH + i * n + i] += data[owu + i * n + i]
        fl += n
    else:
        for i in range(n):
            for j in range(n):
                Hb[oH + i * n + j] += data[owu + i * n + j]
        fl += n * n
    o2 = osc + m * n  # Wvv = Wv v; f = B' Wvv + Wu ud
    if wv_diag:
        for i in range(m):
            sb[o2 + i] = data[owv + i * m + i] * data[ov + i]
        fl += m
    else:
        for i in range(m):
            s = data[owv + i * m] * data[ov]
            for k in range(1, m):
                s += data[owv + i * m + k] * data[ov + k]
            sb[o2 + i] = s
        fl += m * (2 * m - 1)
    for i in range(n):
        s = data[ob + i] * sb[o2]
        for k in range(1, m):
            s += data[ob + k * n + i] * sb[o2 + k]
        fb[of + i] = s
    fl += n * (2 * m - 1)
    if wu_diag:
        for i in range(n):
            fb[of + i] += data[owu + i * n + i] * data[oud + i]
        fl += 2 * n
    else:
        for i in range(n):
            s = data[owu + i * n] * data[oud]
            for k in range(1, n):
                s += data[owu + i * n + k] * data[oud + k]
            fb[of + i] += s
        fl += n * (2 * n - 1) + n
    return fl


@njit(cache=True, error_model="numpy")
def reduced_rhs(H, f, u, fixed, idx, k, rhs):
    """rhs[a] = f_i - sum_{j fixed} H_ij u_j for the k free variables i = idx[a] (``fixed[j]``
    nonzero marks a variable held at a bound). Returns flops."""
    n = H.shape[0]
    fl = 0
    for a in range(k):
        i = idx[a]
        t = f[i]
        for j in range(n):
            if fixed[j] != 0:
                t -= H[i, j] * u[j]
                fl += 2
        rhs[a] = t
    return fl


@njit(cache=True, error_model="numpy")
def chol_solve_subset(H, rhs, idx, k, L, x):
    """Solve H[idx,idx] x[:k] = rhs[:k] by Cholesky (L is k x k scratch, at least).

    Returns (ok, flops); ok is False when the factorisation meets a non-positive pivot.
    """
    fl = 0
    for j in range(k):
        s = H[idx[j], idx[j]]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        fl += 2 * j
        if s <= 0.0:
            return False, fl
        d = np.sqrt(s)
        fl += 1
        L[j, j] = d
        for i in range(j + 1, k):
            t = H[idx[i], idx[j]]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / d
        fl += (k - 1 - j) * (2 * j + 1)
    # forward: L y = rhs
    for i in range(k):
        t = rhs[i]
        for p in range(i):
            t -= L[i, p] * x[p]
        x[i] = t / L[i, i]
        fl += 2 * i + 1
    # back: L' x = y
    for i in range(k - 1, -1, -1):
        t = x[i]
        for p in range(i + 1, k):
            t -= L[p, i] * x[p]
        x[i] = t / L[i, i]
        fl += 2 * (k - 1 - i) + 1
    return True, fl


@njit(inline="always")
def chol_solve_at(H, oH, n, idx, oi, k, L, oL, b, ob, x, ox):
    """:func:`chol_solve_subset` on flat buffers read by offset, for sizes the caller gives
    (constant ones unroll): solve ``H[F, F] x = b`` for the ``k`` variables ``F = idx[oi:oi +
    k]``, ``H`` row-major n x n at ``H[oH:]``, the factor row-major with row stride ``n`` at
    ``L[oL:]``, ``b`` at ``b[ob:]``, ``x`` written at ``x[ox:ox + k]`` (the buffers may be the
    same one). The same operations in the same order as :func:`chol_solve_subset`; one source
    for ``active_set`` and ``fixed_point_newton``. Returns (ok, flops); ok is False when the
    factorisation meets a non-positive pivot (the flops counted up to it)."""
    fl = 0
    for j in range(k):
        ij = idx[oi + j]
        s = H[oH + ij * n + ij]
        for q in range(j):
            s -= L[oL + j * n + q] * L[oL + j * n + q]
        fl += 2 * j
        if s <= 0.0:
            return False, fl
        d = np.sqrt(s)
        fl += 1
        L[oL + j * n + j] = d
        for r in range(j + 1, k):
            t = H[oH + idx[oi + r] * n + ij]
            for q in range(j):
                t -= L[oL + r * n + q] * L[oL + j * n + q]
            L[oL + r * n + j] = t / d
        fl += (k - 1 - j) * (2 * j + 1)
    for r in range(k):  # forward: L y = b
        t = b[ob + r]
        for q in range(r):
            t -= L[oL + r * n + q] * x[ox + q]
        x[ox + r] = t / L[oL + r * n + r]
        fl += 2 * r + 1
    for r in range(k - 1, -1, -1):  # back: L' x = y
        t = x[ox + r]
        for q in range(r + 1, k):
            t -= L[oL + q * n + r] * x[ox + q]
        x[ox + r] = t / L[oL + r * n + r]
        fl += 2 * (k - 1 - r) + 1
    return True, fl


@njit(cache=True)
def quad_value(H, f, u):
    """1/2 u'Hu - f'u and its flop count."""
    n = u.shape[0]
    s = 0.0
    for i in range(n):
        t = 0.0
        for j in range(n):
            t += H[i, j] * u[j]
        s += u[i] * (0.5 * t - f[i])
    return s, n * (2 * n + 4)


@njit(cache=True, error_model="numpy")
def all_finite(u):
    """True when every entry of ``u`` is finite (the in-house kernels' own check: an answer
    that is not finite is never returned as anything but ``failed``)."""
    for i in range(u.shape[0]):
        if not np.isfinite(u[i]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def cost_packed(data, u, at):
    """Eq 91 (generalised) from the packed problem, in the residual form (no cancellation),
    read by offset with no allocation. ``at``: 0 evaluate at ``u``, 1 at ``clip(ud)``, 2 at 0."""
    return cost_at(data, int(data[0]), int(data[1]), u, 0, at)


@njit(inline="always", error_model="numpy")
def cost_at(data, m, n, u, ou, at):
    """:func:`cost_packed` for sizes the caller gives (constant ones unroll) at
    ``u[ou:ou + n]``: one source, the same operations in the same order."""
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)

    def x(j):
        if at == 1:
            return min(max(data[oud + j], data[olb + j]), data[oub + j])
        if at == 2:
            return 0.0
        return u[ou + j]

    def r(i):
        t = -data[ov + i]
        for j in range(n):
            t += data[ob + i * n + j] * x(j)
        return t

    s = 0.0
    if data[WV_DIAG] != 0.0:
        for i in range(m):
            ri = r(i)
            s += data[owv + i * m + i] * ri * ri
    else:
        for i in range(m):
            ri = r(i)
            for k in range(m):
                s += ri * data[owv + i * m + k] * r(k)
    if data[WU_DIAG] != 0.0:
        for i in range(n):
            e = x(i) - data[oud + i]
            s += data[owu + i * n + i] * e * e
    else:
        for i in range(n):
            ei = x(i) - data[oud + i]
            for k in range(n):
                s += ei * data[owu + i * n + k] * (x(k) - data[oud + k])
    return 0.5 * s
