"""Issue 13 (speed): ``fixed_point_newton``'s faster path and the in-house allocators' call
path change nothing they return.

``newton_rule`` now runs a flat kernel (buffers read by offset, scratch in the instance's
state) with the 2 x 4 sizes known to the compiler, and ``KernelAllocator`` calls the rule's
compiled entry point without numba's type dispatch. Checked bit for bit against the
array-view kernel it replaced (``newton_full`` as of main at 6ed7364, kept here, compiled,
under ``fixed_point.family_rule`` as before): u, status, iterations, flops and the state
left behind, warm and cold, at the iteration cap, on the three failures (non-finite answer,
non-positive pivot, zero divisor), for every size and both kinds of weight, and with state
too small for the scratch (allocated per call then).
"""

import numpy as np
import pytest
from kernel_problems import general_problems, poisoned
from numba import njit

import allocators as A
import allocators.fixed_point_variants as FV
from allocators import AllocationError, AllocationProblem, Status
from allocators import kernels as K
from allocators.fixed_point import family_rule
from allocators.generators import physical_problems, robustness_problems, well_scaled_problems
from allocators.kernel_abi import I_BODY, I_NS, ST_NONFINITE, ST_PIVOT, ST_ZERO_DIV
from allocators.linalg import chol_solve_subset, cost_at, cost_packed
from allocators.problem import AllocationContext
from allocators.testing import seed_like_sequence

# --- the reference: newton_full before the flat rewrite (its helpers _setup, _stop and
# _cost_ws are unchanged: jacobi, fista and anderson still use them)


@njit
def _ref_newton_full(data, u, mu, tol, max_iter):  # noqa: ANN001, ANN202
    m, n, ud, lb, ub = FV._box(data)
    H, f, L, mu, floor, c0, fl = FV._setup(data, mu)
    rs = np.empty(m)
    g = np.empty(n)
    x = np.empty(n)
    p = np.zeros(n)
    trial = np.empty(n)
    rhs = np.empty(n)
    sol = np.empty(n)
    Lc = np.empty((n, n))
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        u[i] = min(max(u[i], lb[i]), ub[i])
    for k in range(max_iter):
        ok, fs = FV._stop(data, H, f, lb, ub, u, L, mu, floor, tol, g, x, c0, rs)
        fl += fs
        if ok:
            for i in range(n):
                u[i] = x[i]
            return FV._done(u, 0), k, fl
        nf = 0
        for i in range(n):
            eps = 1e-3 * (ub[i] - lb[i])
            binding = (u[i] <= lb[i] + eps and g[i] > 0.0) or (u[i] >= ub[i] - eps and g[i] < 0.0)
            p[i] = -g[i] / H[i, i]
            if not binding:
                idx[nf] = i
                rhs[nf] = -g[i]
                nf += 1
        if nf == 0:
            for i in range(n):
                u[i] = x[i]
            continue
        solved, cf = chol_solve_subset(H, rhs, idx, nf, Lc, sol)
        fl += cf
        if not solved:
            return 2, k + 1, fl
        for a in range(nf):
            p[idx[a]] = sol[a]
        j0, fj = FV._cost_ws(data, u, rs)
        fl += fj
        alpha = 1.0
        accepted = False
        for _ in range(20):
            dec = 0.0
            for i in range(n):
                trial[i] = min(max(u[i] + alpha * p[i], lb[i]), ub[i])
                dec += g[i] * (trial[i] - u[i])
            jt, fj = FV._cost_ws(data, trial, rs)
            fl += fj + 6 * n
            if jt <= j0 + 1e-4 * dec:
                accepted = True
                break
            alpha *= 0.5
        for i in range(n):
            u[i] = trial[i] if accepted else x[i]
    return FV._done(u, 1), max_iter, fl


@njit
def _ref_rule(data, ctx, fs, is_, opts, u_out):  # noqa: ANN001, ANN202
    return family_rule(_ref_newton_full, data, fs, is_, opts, u_out)


# --- problems


def _sequences() -> list[tuple[str, list[AllocationProblem]]]:
    seed = seed_like_sequence(400, 0)
    bad = [seed[0], poisoned(seed[1], "ud"), seed[2], poisoned(seed[3], "pivot"), seed[4],
           poisoned(seed[5], "zero"), *seed[6:40]]
    gen = general_problems(240, 4)
    bad_gen = [gen[1], poisoned(gen[2], "zero"), gen[7], poisoned(gen[8], "pivot"), *gen[9:30]]
    return [("seed_like", seed), ("physical", physical_problems(120, 1)),
            ("well_scaled", well_scaled_problems(120, 2)), ("robustness", robustness_problems(120, 3)),
            ("general", gen), ("failures", bad), ("failures_general", bad_gen)]


SEQUENCES = _sequences()


def _run(rule, probs, max_iter: int, warm: bool, small: bool = False):  # noqa: ANN001, ANN202
    """``rule`` over ``probs`` on one instance's state (sized for the largest problem, or
    for ``u`` alone when ``small``); per call: u, status, iterations, flops, the warm start
    and the integer state left behind (not the timing)."""
    alloc = A.get("fixed_point_newton")(max_iter=max_iter, warm_start=warm)
    if small:
        fs, is_, opts = np.zeros(8), np.zeros(I_BODY, dtype=np.int64), alloc.kernel_state()[2]
        is_[0] = 1
    else:
        fs, is_, opts = alloc.kernel_state(4, 8)
    out = []
    for p in probs:
        u = np.full(p.n, 7.0)
        st, it, fl = rule(p.data, K.NO_CONTEXT, fs, is_, opts, u)
        # the warm start left behind; after a failure it is never read (the next call starts
        # cold), and a NaN there may carry another sign bit than the reference's
        warm_u = fs[:p.n].tobytes() if st < 2 else None
        out.append((u.tobytes(), int(st), int(it), int(fl), warm_u, is_[:I_NS].tobytes()))
    return out


@pytest.mark.parametrize("max_iter,warm", [(200, True), (200, False), (1, True), (2, True)],
                         ids=["warm", "cold", "cap1", "cap2"])
@pytest.mark.parametrize("name,probs", SEQUENCES, ids=[s[0] for s in SEQUENCES])
def test_rule_is_the_array_view_kernel_bit_for_bit(name, probs, max_iter, warm):
    """The specialised 2 x 4 path, the run-time-size path, ``solve_kernel`` and the path that
    allocates its scratch against the reference."""
    ref = _run(_ref_rule, probs, max_iter, warm)
    assert _run(FV.newton_rule, probs, max_iter, warm) == ref
    assert _run(FV.newton_rule_any, probs, max_iter, warm) == ref
    solve = lambda *a: K.solve_kernel(6, *a)  # noqa: E731
    assert _run(solve, probs, max_iter, warm) == ref
    assert _run(FV.newton_rule, probs, max_iter, warm, small=True) == _run(_ref_rule, probs, max_iter, warm, small=True)


def test_the_failures_reach_the_failure_codes():
    """The failure sequences do reach the failure codes (else the tests above prove nothing
    about them): a zero divisor, and a non-finite answer (the rule's code for a non-finite
    iterate and for a non-positive pivot alike)."""
    codes = {r[1] for name, probs in SEQUENCES if name.startswith("failures")
             for r in _run(FV.newton_rule, probs, 200, True)}
    assert ST_ZERO_DIV in codes and ST_NONFINITE in codes and ST_PIVOT not in codes


def test_newton_full_is_the_reference():
    """``newton_full`` (allocating its scratch: the function the C port mirrors) is the
    reference kernel, from clipped and from arbitrary starts."""
    for p in general_problems(60, 5) + seed_like_sequence(40, 2):
        for u0 in (p.ud.copy(), np.full(p.n, 0.3)):
            a, b = u0.copy(), u0.copy()
            ra = FV.newton_full(p.data, a, -1.0, 1e-7, 200)
            rb = _ref_newton_full(p.data, b, -1.0, 1e-7, 200)
            assert ra == rb and a.tobytes() == b.tobytes()


def test_cost_at_is_cost_packed():
    """The sized cost is :func:`cost_packed`'s arithmetic (both weights, all three points)."""

    @njit
    def sized(data, u, at):  # noqa: ANN001, ANN202
        return cost_at(data, int(data[0]), int(data[1]), u, 0, at)

    for p in general_problems(30, 7):
        u = np.clip(p.ud + 0.1, p.lb, p.ub)
        for at in (0, 1, 2):
            assert sized(p.data, u, at) == cost_packed(p.data, u, at)


@pytest.mark.parametrize("name", ["fixed_point", "fixed_point_jacobi", "fixed_point_newton",
                                  "pinv_clip", "cgi", "exact", "fixed_point_seed"])
def test_allocate_is_the_rule(name):
    """``Allocator.allocate`` through the rule's entry point returns what the rule returns
    (u, status, iterations, flops, reason) and resets on a failure."""
    probs = dict(SEQUENCES)["failures"]
    alloc = A.get(name)()
    ref_alloc = A.get(name)()
    fs, is_, opts = ref_alloc.kernel_state(2, 4)
    for p in probs:
        u = np.empty(p.n)
        st, it, fl = K.solve_kernel(alloc.kernel_code, p.data, K.NO_CONTEXT, fs, is_, opts, u)
        r = alloc.allocate(p)
        assert (r.u.tobytes(), r.iterations, r.flops) == (u.tobytes(), it, fl)
        assert r.status is K.STATUS_OF_CODE[st]
        assert type(r.iterations) is int and type(r.flops) is int and type(r.compute_ns) is int
        assert r.u.flags.writeable and r.u.flags.owndata and r.u.dtype == np.float64
        assert (r.extras == {}) if st < 2 else (r.extras["reason"] == K.REASON_OF_CODE[st])
        assert r.solve_ns > 0


def test_wheel_select_through_the_entry_point():
    """The one allocator that reads ``ctx``: the same answer and chosen wheels as the rule."""
    ctxs = [AllocationContext(t, o, d) for t in (-1, 0, 1) for o in (True, False, None)
            for d in (0.0, 0.05)]
    probs = [AllocationProblem(p.B, p.v, p.Wv, p.Wu, p.lb, p.ub, p.ud, ctxs[k % len(ctxs)])
             for k, p in enumerate(seed_like_sequence(72, 6))]
    alloc = A.get("wheel_select")()
    ref = A.get("wheel_select")()
    fs, is_, opts = ref.kernel_state(2, 4)
    for p in probs:
        u = np.empty(4)
        st, it, fl = K.solve_kernel(10, p.data, K.context_array(p.context), fs, is_, opts, u)
        r = alloc.allocate(p)
        assert (r.u.tobytes(), r.iterations, r.flops, r.status) == (u.tobytes(), it, fl, K.STATUS_OF_CODE[st])


@pytest.mark.parametrize("name", ["fixed_point_newton", "fixed_point", "exact", "wheel_select"])
def test_a_buffer_of_another_rank_is_an_error_not_a_crash(name):
    """The entry point trusts the argument types: a ``data`` of rank 2 would be read out of
    bounds. ``allocate`` refuses it with a one-line error."""
    q = seed_like_sequence(2, 0)[0]
    p = AllocationProblem(q.B, q.v, q.Wv, q.Wu, q.lb, q.ub, q.ud, AllocationContext(1, True, 0.0))
    alloc = A.get(name)()
    assert alloc.allocate(p).status in (Status.OPTIMAL, Status.MAX_ITER)
    p.data = p.data.reshape(1, -1)
    with pytest.raises(AllocationError, match="data"):
        alloc.allocate(p)
