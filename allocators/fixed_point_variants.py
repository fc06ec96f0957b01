"""Fixed-point variants that converge at the seed's conditioning (issue 13).

``fixed_point`` (Appendix D corrected) contracts at ``1 - mu/L`` per iteration, about 0.9999
at the seed's weights, so its 200-iteration cap is hit on most calls. The remedies a
numerical-optimisation reader would try, each its own allocator, all warm-started from the
previous call's ``u`` and all stopping on the same rule:

- ``fixed_point_jacobi``: projected gradient with the diagonal (Jacobi) preconditioner
  ``D = diag(H)``: ``u <- clip(u - w D^-1 (Hu - f))``, ``w = 1/||D^-1/2 H D^-1/2||_F`` (the box
  projection commutes with a diagonal scaling). It removes bad column scaling, not the
  rank structure of ``B'WvB``.
- ``fixed_point_fista``: accelerated projected gradient (FISTA, Beck & Teboulle 2009) with
  the gradient adaptive restart of O'Donoghue & Candes (2015): momentum is reset whenever
  it points uphill. ``sqrt(L/mu)`` instead of ``L/mu`` iterations per decade.
- ``fixed_point_anderson``: Anderson acceleration (type II, memory 4) of the projected
  fixed-point map ``T(u) = clip(u - (Hu - f)/L)``, safeguarded: the extrapolated point
  (clipped into the box) is kept only when its fixed-point residual is below the plain
  step's; otherwise the plain step is taken and the memory cleared (Zhang, O'Donoghue &
  Boyd 2020 safeguard, simplified).
- ``fixed_point_newton``: projected Newton on the free set (Bertsekas 1982): components within
  ``1e-3`` of their box side of a bound with the gradient pushing outward take a diagonally
  scaled gradient step (projected: they land on the bound); the others take the Newton step of the
  reduced Hessian (a Cholesky of ``H_FF``), projected back into the box, with Armijo
  backtracking along the projection arc. Defence in a sentence: the fixed-point map is a
  gradient step, and a Newton step on the face it identifies is where an active-set method
  comes from; it keeps the fixed-point structure (a projected step from the previous iterate)
  and needs no working-set bookkeeping.

Stop rule (the same for all four, and what it guarantees): at the iterate ``u`` the
projected gradient step ``x = clip(u - g/L)`` (``g = Hu - f``, ``L >= lambda_max(H)``) has
gradient mapping ``G = L (u - x)``, and for a ``mu``-strongly convex cost
``J(x) - J* <= |G|^2 / (2 mu)`` (Beck 2017, Thm 10.29 with ``y = u*``). With ``mu`` the
least eigenvalue of ``Wu`` (a lower bound of ``lambda_min(H)``) or Gershgorin's bound,
whichever is larger, the method stops and returns ``x`` when ``|G|^2/(2 mu) <= tol (J(x) -
|G|^2/(2 mu))``: then ``(J(x) - J*)/J* <= tol``. So ``optimal`` means a *proved* relative
objective gap of at most ``tol`` (default 1e-7), not a small step.

Iterations: applications of the method's update (FISTA/Anderson/Newton steps). Flops:
counted as they run, including ``H``, ``f`` and the stop tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .fixed_point import FixedPoint, family_rule, lambda_min_wu, rule_finish, rule_start
from .kernel_abi import (
    I_BODY,
    O_MAX_ITER,
    O_TOL,
    ST_ZERO_DIV,
    _readcyclecounter,
)
from .layout import box as _box
from .layout import field_offsets
from .linalg import (
    all_finite,
    chol_solve_at,
    chol_solve_subset,
    cost_at,
    cost_packed,
    form_hf,
    form_hf_at,
)
from .registry import register

MEMORY = 4  # Anderson memory (n = 4 wheels: a full Krylov space)


@njit(cache=True)
def _cost_ws(data, x, r):
    """Eq 91 in the residual form (no cancellation, no allocation); ``r`` is unused scratch
    kept for the call sites' shape. Returns (cost, flops)."""
    m = int(data[0])
    n = int(data[1])
    return cost_packed(data, x, 0), 2 * m * n + 2 * m * m + 3 * n * n + 2


@njit(cache=True)
def _grad(H, f, u, g):
    n = u.shape[0]
    for i in range(n):
        t = -f[i]
        for j in range(n):
            t += H[i, j] * u[j]
        g[i] = t
    return 2 * n * n


@njit(cache=True)
def _stop(data, H, f, lb, ub, u, L, mu, floor, tol, g, x, c0, r):
    """The guaranteed-gap stop test at ``u`` (module docstring); writes ``x = clip(u - g/L)``
    and, when the test passes, ``u = x`` (the answer the variants return).

    ``J(x)`` is first taken from the quadratic form plus the constant ``c0`` (cheap); only
    when that passes is it recomputed in the residual form (exact, no cancellation), which
    decides. Returns (stop, flops)."""
    n = u.shape[0]
    fl = _grad(H, f, u, g)
    s = 0.0
    for i in range(n):
        x[i] = min(max(u[i] - g[i] / L, lb[i]), ub[i])
        d = L * (u[i] - x[i])
        s += d * d
    fl += 6 * n
    bound = s / (2.0 * mu)
    q = 0.0
    for i in range(n):
        t = 0.5 * H[i, i] * x[i] - f[i]
        for j in range(i + 1, n):
            t += H[i, j] * x[j]
        q += t * x[i]
    fl += n * n + 3 * n + 4
    if bound > tol * max(q + c0 - bound, floor) * (1.0 + 1e-6):
        return False, fl
    j, fj = _cost_ws(data, x, r)
    fl += fj + 3
    ok = bound <= tol * max(j - bound, floor)
    if ok:
        for i in range(n):
            u[i] = x[i]
    return ok, fl


@njit(cache=True)
def _setup(data, mu):
    """H, f, L (>= lambda_max), mu (<= lambda_min), the cost floor; flops."""
    m, n, ud, lb, ub = _box(data)
    H = np.empty((n, n))
    f = np.empty(n)
    fl = form_hf(data, H, f)
    L, mu, floor, c0, fb = _bounds_at(data, m, n, H.reshape(n * n), 0, mu)
    return H, f, L, mu, floor, c0, fl + fb


@njit(inline="always")
def _bounds_at(data, m, n, H, oH, mu):
    """The stop rule's constants from ``H`` (row-major n x n at ``H[oH:]``): ``L >=
    lambda_max`` (the least of the Frobenius and row-sum norms, both bound it from above),
    ``mu <= lambda_min`` (the ``mu`` given, or Wu's least diagonal entry when it is negative,
    raised to Gershgorin's bound), the cost floor ``max(1e-12 J(clip(ud)), 1e-300)`` and
    ``c0 = J(u) - (1/2 u'Hu - f'u) = J(0) = 1/2 v'Wv v + 1/2 ud'Wu ud``. One source for
    :func:`_setup` (array views) and :func:`_newton_at` (flat buffers, sizes that may be
    constant). Returns (L, mu, floor, c0, flops)."""
    owu = field_offsets(m, n)[3]
    fro = 0.0
    row = 0.0
    g_lo = np.inf
    for i in range(n):
        r = 0.0
        off = 0.0
        for j in range(n):
            h = H[oH + i * n + j]
            fro += h * h
            r += abs(h)
            if j != i:
                off += abs(h)
        row = max(row, r)
        g_lo = min(g_lo, H[oH + i * n + i] - off)
    L = min(np.sqrt(fro), row)
    fl = 5 * n * n + 1
    if mu < 0.0:  # diagonal Wu: its least diagonal entry
        mu = data[owu]
        for i in range(1, n):
            mu = min(mu, data[owu + i * n + i])
    mu = max(mu, g_lo)
    # cost_at reads its u argument only at 0: data stands in for it
    j0 = cost_at(data, m, n, data, 0, 1)  # at clip(ud)
    c0 = cost_at(data, m, n, data, 0, 2)  # at 0
    fl += 2 * (2 * m * n + 2 * m * m + 3 * n * n + 2)
    return L, mu, max(1e-12 * j0, 1e-300), c0, fl


@njit(inline="always")
def _start(data, mu):
    """The opening of the array-view variants (jacobi, fista, anderson): the box (n, lb, ub),
    :func:`_setup`'s H, f, L, mu, floor, c0 and flops, and the stop test's scratch rs (m),
    g, x (n)."""
    m, n, ud, lb, ub = _box(data)
    H, f, L, mu, floor, c0, fl = _setup(data, mu)
    return n, lb, ub, H, f, L, mu, floor, c0, fl, np.empty(m), np.empty(n), np.empty(n)


@njit(cache=True)
def jacobi_full(data, u, mu, tol, max_iter):
    n, lb, ub, H, f, L, mu, floor, c0, fl, rs, g, x = _start(data, mu)
    s = 0.0
    for i in range(n):
        for j in range(n):
            s += H[i, j] * H[i, j] / (H[i, i] * H[j, j])
    w = 1.0 / np.sqrt(s)
    fl += 4 * n * n + 2
    for i in range(n):
        u[i] = min(max(u[i], lb[i]), ub[i])
    for k in range(max_iter):
        ok, fs = _stop(data, H, f, lb, ub, u, L, mu, floor, tol, g, x, c0, rs)
        fl += fs
        if ok:  # (u = x)
            return _done(u, 0), k, fl
        for i in range(n):  # g is the gradient at u (from the stop test)
            u[i] = min(max(u[i] - w * g[i] / H[i, i], lb[i]), ub[i])
        fl += 4 * n
    return _done(u, 1), max_iter, fl


@njit(cache=True)
def _done(u, code):
    return code if all_finite(u) else 2


@njit(cache=True)
def fista_full(data, u, mu, tol, max_iter):
    n, lb, ub, H, f, L, mu, floor, c0, fl, rs, g, x = _start(data, mu)
    y = np.empty(n)
    un = np.empty(n)
    for i in range(n):
        u[i] = min(max(u[i], lb[i]), ub[i])
        y[i] = u[i]
    t = 1.0
    for k in range(max_iter):
        ok, fs = _stop(data, H, f, lb, ub, u, L, mu, floor, tol, g, x, c0, rs)
        fl += fs
        if ok:  # (u = x)
            return _done(u, 0), k, fl
        fl += _grad(H, f, y, g)
        for i in range(n):
            un[i] = min(max(y[i] - g[i] / L, lb[i]), ub[i])
        fl += 3 * n
        # gradient restart: momentum pointing uphill, (y - u+)'(u+ - u) > 0
        r = 0.0
        for i in range(n):
            r += (y[i] - un[i]) * (un[i] - u[i])
        fl += 4 * n
        if r > 0.0:
            t = 1.0
        tn = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
        beta = (t - 1.0) / tn
        fl += 7
        for i in range(n):
            y[i] = un[i] + beta * (un[i] - u[i])
            u[i] = un[i]
        fl += 3 * n
        t = tn
    return _done(u, 1), max_iter, fl


@njit(cache=True)
def anderson_full(data, u, mu, tol, max_iter):
    n, lb, ub, H, f, L, mu, floor, c0, fl, rs, g, x = _start(data, mu)
    M = MEMORY
    dX = np.zeros((M, n))  # differences of iterates
    dR = np.zeros((M, n))  # differences of residuals r = T(u) - u
    r_old = np.empty(n)
    u_old = np.empty(n)
    r = np.empty(n)
    cand = np.empty(n)
    tx = np.empty(n)
    G = np.empty((M, M))
    rhs = np.empty(M)
    gam = np.empty(M)
    Lc = np.empty((M, M))
    idx = np.arange(M)
    have = 0
    head = 0
    for i in range(n):
        u[i] = min(max(u[i], lb[i]), ub[i])
    for k in range(max_iter):
        ok, fs = _stop(data, H, f, lb, ub, u, L, mu, floor, tol, g, x, c0, rs)
        fl += fs
        if ok:  # (u = x)
            return _done(u, 0), k, fl
        rn = 0.0
        for i in range(n):  # x = T(u) from the stop test
            r[i] = x[i] - u[i]
            rn += r[i] * r[i]
        fl += 3 * n
        if k > 0:
            for i in range(n):
                dX[head, i] = u[i] - u_old[i]
                dR[head, i] = r[i] - r_old[i]
            fl += 2 * n
            head = (head + 1) % M
            have = min(have + 1, M)
        for i in range(n):
            u_old[i] = u[i]
            r_old[i] = r[i]
        accepted = False
        if have > 0:
            # gamma = argmin |r - dR' gamma|: normal equations, regularised (Tikhonov 1e-12)
            for a in range(have):
                s = 0.0
                for i in range(n):
                    s += dR[a, i] * r[i]
                rhs[a] = s
                for b in range(have):
                    s = 0.0
                    for i in range(n):
                        s += dR[a, i] * dR[b, i]
                    G[a, b] = s
            fl += 2 * n * have * (have + 1)
            tr = 0.0
            for a in range(have):
                tr += G[a, a]
            for a in range(have):
                G[a, a] += 1e-12 * tr + 1e-300
            solved, cf = chol_solve_subset(G, rhs, idx, have, Lc, gam)
            fl += cf + 2 * have
            if solved:
                for i in range(n):
                    c = x[i]  # u + r
                    for a in range(have):
                        c -= gam[a] * (dX[a, i] + dR[a, i])
                    cand[i] = min(max(c, lb[i]), ub[i])
                fl += 4 * n * have + 2 * n
                # safeguard: keep the candidate only if its fixed-point residual is smaller
                fl += _grad(H, f, cand, g)
                cn = 0.0
                for i in range(n):
                    tx[i] = min(max(cand[i] - g[i] / L, lb[i]), ub[i])
                    d = tx[i] - cand[i]
                    cn += d * d
                fl += 6 * n
                if cn < rn:
                    accepted = True
                    for i in range(n):
                        u[i] = cand[i]
        if not accepted:
            have = 0
            head = 0
            for i in range(n):
                u[i] = x[i]
    return _done(u, 1), max_iter, fl


def newton_ws_size(m: int, n: int) -> int:
    """Float scratch of :func:`_newton_at`: H (n^2), f (n), form scratch (m n + m), g, x, p,
    trial, rhs, sol (n each), the Cholesky factor (n^2)."""
    return 2 * n * n + 7 * n + m * n + m


@njit(cache=True)
def newton_full(data, u, mu, tol, max_iter):
    """Projected Newton from the start ``u`` (in/out; module docstring), its scratch
    allocated here: :func:`_newton_at` at run-time sizes. Returns (code, iterations, flops):
    0 the stop rule fired, 1 iteration cap, 2 non-positive pivot or non-finite answer."""
    m = int(data[0])
    n = int(data[1])
    return _newton_at(data, m, n, u, np.empty(2 * n * n + 7 * n + m * n + m), 0,
                      np.empty(n, dtype=np.int64), 0, mu, tol, max_iter)


@njit(inline="always")
def _newton_at(data, m, n, u, ws, ow, idx, oi, mu, tol, max_iter):
    """The projected Newton iteration on flat buffers read by offset: ``u`` at ``u[:n]``,
    float scratch ``ws[ow:ow + newton_ws_size(m, n)]``, index scratch ``idx[oi:oi + n]``.
    Inlined where it is called, so constant sizes (the 2 x 4 problem, :func:`newton_rule`)
    unroll. The operations and their order are those of the array-view kernel it replaced
    (``_setup``, ``_stop``, ``chol_solve_subset``, ``_cost_ws``; the C port
    ``allocators/c/ab_fixed_point_newton.c`` is that kernel line for line): bit-identical,
    tested in ``tests/test_fixed_point_newton_speed.py``. The default (Python) error model is
    kept on purpose: a zero L, mu or diagonal of H raises ZeroDivisionError at the same point,
    which the rule turns into its code."""
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    oH = ow
    of = oH + n * n
    osc = of + n
    og = osc + m * n + m
    ox = og + n
    op = ox + n
    otr = op + n
    orhs = otr + n
    osol = orhs + n
    oL = osol + n
    # _setup: H, f; L >= lambda_max, mu <= lambda_min, the cost floor, c0 = J(0)
    fl = form_hf_at(data, m, n, ws, oH, of, osc)
    L, mu, floor, c0, fb = _bounds_at(data, m, n, ws, oH, mu)
    fl += fb
    fcost = 2 * m * n + 2 * m * m + 3 * n * n + 2  # _cost_ws's count
    for i in range(n):
        u[i] = min(max(u[i], data[olb + i]), data[oub + i])
    for k in range(max_iter):
        # _stop: the guaranteed-gap test at u (module docstring), x = clip(u - g/L)
        for i in range(n):
            t = -ws[of + i]
            for j in range(n):
                t += ws[oH + i * n + j] * u[j]
            ws[og + i] = t
        fl += 2 * n * n
        s = 0.0
        for i in range(n):
            xi = min(max(u[i] - ws[og + i] / L, data[olb + i]), data[oub + i])
            ws[ox + i] = xi
            d = L * (u[i] - xi)
            s += d * d
        fl += 6 * n
        bound = s / (2.0 * mu)
        q = 0.0
        for i in range(n):
            t = 0.5 * ws[oH + i * n + i] * ws[ox + i] - ws[of + i]
            for j in range(i + 1, n):
                t += ws[oH + i * n + j] * ws[ox + j]
            q += t * ws[ox + i]
        fl += n * n + 3 * n + 4
        ok = False
        if not bound > tol * max(q + c0 - bound, floor) * (1.0 + 1e-6):
            jx = cost_at(data, m, n, ws, ox, 0)
            fl += fcost + 3
            ok = bound <= tol * max(jx - bound, floor)
        if ok:
            for i in range(n):
                u[i] = ws[ox + i]
            return _done_at(u, n, 0), k, fl
        # binding set (Bertsekas): within eps of a bound with the gradient outward
        nf = 0
        for i in range(n):
            lbi = data[olb + i]
            ubi = data[oub + i]
            gi = ws[og + i]
            eps = 1e-3 * (ubi - lbi)  # Bertsekas' eps0, per component (chosen)
            binding = (u[i] <= lbi + eps and gi > 0.0) or (u[i] >= ubi - eps and gi < 0.0)
            ws[op + i] = -gi / ws[oH + i * n + i]  # binding: a diagonally scaled gradient step
            if not binding:
                idx[oi + nf] = i
                ws[orhs + nf] = -gi
                nf += 1
        if nf == 0:  # everything held: the projected gradient step
            for i in range(n):
                u[i] = ws[ox + i]
            continue
        # H_FF sol = rhs by Cholesky, factor row-major n x n (linalg.chol_solve_subset)
        solved, cf = chol_solve_at(ws, oH, n, idx, oi, nf, ws, oL, ws, orhs, ws, osol)
        fl += cf
        if not solved:
            return 2, k + 1, fl
        for a in range(nf):
            ws[op + idx[oi + a]] = ws[osol + a]
        # Armijo along the projection arc: J(u(a)) <= J(u) + 1e-4 g'(u(a) - u)
        ju = cost_at(data, m, n, u, 0, 0)
        fl += fcost
        alpha = 1.0
        accepted = False
        for _ in range(20):
            dec = 0.0
            for i in range(n):
                ti = min(max(u[i] + alpha * ws[op + i], data[olb + i]), data[oub + i])
                ws[otr + i] = ti
                dec += ws[og + i] * (ti - u[i])
            jt = cost_at(data, m, n, ws, otr, 0)
            fl += fcost + 6 * n
            if jt <= ju + 1e-4 * dec:
                accepted = True
                break
            alpha *= 0.5
        for i in range(n):  # no Armijo point: the projected gradient step (always descends)
            u[i] = ws[otr + i] if accepted else ws[ox + i]
    return _done_at(u, n, 1), max_iter, fl


@njit(inline="always")
def _newton_sized(data, m, n, u, ws, ow, idx, oi, mu, tol, max_iter):
    """:func:`_newton_at` as a call, not inlined code (its ZeroDivisionError is then caught by
    the rule's ``try``), on the 2 x 4 problem with the sizes known to the compiler."""
    if m == 2 and n == 4:
        return _newton_2x4(data, u, ws, ow, idx, oi, mu, tol, max_iter)
    return _newton_mn(data, m, n, u, ws, ow, idx, oi, mu, tol, max_iter)


@njit(cache=True)
def _newton_2x4(data, u, ws, ow, idx, oi, mu, tol, max_iter):
    """:func:`_newton_at` for the seed's 2 x 4 problem (constant sizes: loops unrolled)."""
    return _newton_at(data, 2, 4, u, ws, ow, idx, oi, mu, tol, max_iter)


@njit(cache=True)
def _newton_mn(data, m, n, u, ws, ow, idx, oi, mu, tol, max_iter):
    """:func:`_newton_at` at run-time sizes."""
    return _newton_at(data, m, n, u, ws, ow, idx, oi, mu, tol, max_iter)


@njit(inline="always")
def _done_at(u, n, code):
    """:func:`_done` on ``u[:n]``."""
    for i in range(n):
        if not np.isfinite(u[i]):
            return 2
    return code


@njit(cache=True)
def jacobi_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point_jacobi``'s call (``kernel_abi``): fixed_point's warm start and reset."""
    return family_rule(jacobi_full, data, fs, is_, opts, u_out)


@njit(cache=True)
def fista_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point_fista``'s call (``kernel_abi``): fixed_point's warm start and reset."""
    return family_rule(fista_full, data, fs, is_, opts, u_out)


@njit(cache=True)
def anderson_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point_anderson``'s call (``kernel_abi``): fixed_point's warm start and reset."""
    return family_rule(anderson_full, data, fs, is_, opts, u_out)


@njit(cache=True)
def newton_rule(data, ctx, fs, is_, opts, u_out):
    """``fixed_point_newton``'s call (``kernel_abi``): fixed_point's warm start and reset
    (``fixed_point.rule_start`` and ``rule_finish``, as in ``family_rule``, around the flat
    kernel). ``fs``: the warm-start ``u`` (n), then the kernel's scratch
    (:func:`newton_ws_size`); ``is_``: the common slots, then index scratch (n). State too
    small for the scratch (a caller that sized it for ``u`` alone) is not an error: the
    scratch is then allocated per call. The seed's 2 x 4
    problem runs :func:`_newton_2x4` (sizes known to the compiler). Bit-identical to
    ``family_rule(newton_full, ...)`` on every input (``tests/test_fixed_point_newton_speed.py``)."""
    t0 = _readcyclecounter()
    return _newton_rule_at(data, int(data[0]), int(data[1]), fs, is_, opts, u_out, t0, False)


@njit(cache=True)
def newton_rule_any(data, ctx, fs, is_, opts, u_out):
    """:func:`newton_rule` with the sizes read at run time on every problem (the 2 x 4 one
    too): what its specialised path is tested against."""
    t0 = _readcyclecounter()
    return _newton_rule_at(data, int(data[0]), int(data[1]), fs, is_, opts, u_out, t0, True)


@njit(inline="always")
def _newton_rule_at(data, m, n, fs, is_, opts, u_out, t0, any_size):
    """The body of :func:`newton_rule` for an (m, n) problem (``family_rule``'s opening and
    close, ``fixed_point.rule_start``/``rule_finish``); ``any_size``: run-time sizes for the
    2 x 4 problem too (:func:`newton_rule_any`)."""
    st = rule_start(data, m, n, fs, is_, opts, u_out, t0)
    if st >= 0:
        return st, 0, 0
    nws = 2 * n * n + 7 * n + m * n + m  # newton_ws_size
    try:  # (numba catches what a called function raises, not what inlined code raises)
        if any_size:
            code, it, fl = _newton_mn(data, m, n, fs, fs, n, is_, I_BODY, lambda_min_wu(data),
                                      opts[O_TOL], int(opts[O_MAX_ITER]))
        elif fs.shape[0] >= n + nws and is_.shape[0] >= I_BODY + n:
            code, it, fl = _newton_sized(data, m, n, fs, fs, n, is_, I_BODY, lambda_min_wu(data),
                                         opts[O_TOL], int(opts[O_MAX_ITER]))
        else:
            code, it, fl = _newton_sized(data, m, n, fs, np.empty(nws), 0,
                                         np.empty(n, dtype=np.int64), 0, lambda_min_wu(data),
                                         opts[O_TOL], int(opts[O_MAX_ITER]))
    except Exception:  # numba raises ZeroDivisionError (L, mu or a diagonal of H zero)
        code, it, fl = ST_ZERO_DIV, 0, 0
    return rule_finish(data, n, fs, code, it, fl, is_, opts, u_out, t0)


class _Variant(FixedPoint):
    """The variants share fixed_point's warm start and reset; only the kernel and the meaning
    of ``tol`` (a relative objective gap their stop rule proves) differ."""

    solution_tol = 1e-6
    _rule = staticmethod(jacobi_rule)
    _tol_max = 1.0

    def __init__(self, tol: float = 1e-7, max_iter: int = 200, warm_start: bool = True) -> None:
        # tol: relative objective gap the stop rule proves (a tenth of the 1e-6;
        # chosen). max_iter: the same real-time budget as fixed_point (200; chosen).
        super().__init__(tol, max_iter, warm_start)


@register("fixed_point_jacobi")
class FixedPointJacobi(_Variant):
    """Jacobi-preconditioned projected gradient, warm start, proved-gap stop."""

    description = "Jacobi-preconditioned projected gradient, warm start, stop proves gap <= tol"
    kernel_code = 3
    _rule = staticmethod(jacobi_rule)


@register("fixed_point_fista")
class FixedPointFista(_Variant):
    """FISTA with gradient adaptive restart, warm start, proved-gap stop."""

    description = "accelerated projected gradient (FISTA, adaptive restart), stop proves gap <= tol"
    kernel_code = 4
    _rule = staticmethod(fista_rule)


@register("fixed_point_anderson")
class FixedPointAnderson(_Variant):
    """Safeguarded Anderson acceleration (memory 4) of the projected fixed point."""

    description = "safeguarded Anderson acceleration (memory 4) of the projected fixed point"
    kernel_code = 5
    _rule = staticmethod(anderson_rule)


@register("fixed_point_newton")
class FixedPointNewton(_Variant):
    """Projected Newton on the free set (Bertsekas), Armijo arc search, proved-gap stop."""

    description = "projected Newton step on the free set (Bertsekas), stop proves gap <= tol"
    kernel_code = 6
    _rule = staticmethod(newton_rule)

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        return n + newton_ws_size(m, n), I_BODY + n
