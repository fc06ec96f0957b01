"""Issue 13 (speed): ``active_set``'s faster path changes nothing it returns.

The rule now reads its buffers by offset, runs the 2 x 4 problem with the sizes known to the
compiler, and ``ActiveSet.allocate`` calls the compiled entry point without numba's type
dispatch. Everything is checked bit for bit against the array-view kernel it replaced (kept
here, compiled, as the reference): u, status, iterations, flops and the state left behind,
warm and cold, at the iteration cap, on failures, for every size and both kinds of weight.
"""

import numpy as np
import pytest
from kernel_problems import general_problems, poisoned
from numba import njit

import allocators as A
import allocators.active_set as AS
from allocators import AllocationError, AllocationProblem, Status
from allocators import kernels as K
from allocators.generators import physical_problems, robustness_problems, well_scaled_problems
from allocators.kernel_abi import (
    I_BODY,
    I_COLD,
    I_M,
    I_N,
    I_NS,
    O_MAX_ITER,
    O_WARM,
    ST_BAD_STATE,
    ST_NONFINITE,
    clip_ud,
)
from allocators.layout import field_offsets
from allocators.linalg import all_finite, chol_solve_subset, form_hf_ws, reduced_rhs
from allocators.testing import seed_like_sequence

# --- the reference: the kernel as it was before the flat rewrite (allocators/active_set.py
# at b0a1999), compiled here without its timing


@njit(error_model="numpy")
def _ref_ws(H, f, lb, ub, u, W, max_iter, ws, idx):  # noqa: ANN001, ANN202
    n = H.shape[0]
    fl = 0
    width = 0.0
    for i in range(n):
        if lb[i] == ub[i]:
            W[i] = -1
        if W[i] == -1:
            u[i] = lb[i]
        elif W[i] == 1:
            u[i] = ub[i]
        else:
            u[i] = min(max(u[i], lb[i]), ub[i])
        w = ub[i] - lb[i]
        if w > width:
            width = w
    tol = 1e-12 * max(width, 1e-300)
    rhs = ws[:n]
    x = ws[n:2 * n]
    L = ws[3 * n:3 * n + n * n].reshape((n, n))
    for it in range(1, max_iter + 1):
        k = 0
        for i in range(n):
            if W[i] == 0:
                idx[k] = i
                k += 1
        feasible = True
        alpha = 1.0
        block = -1
        side = 0
        if k > 0:
            fl += reduced_rhs(H, f, u, W, idx, k, rhs)
            ok, cf = chol_solve_subset(H, rhs, idx, k, L, x)
            fl += cf
            if not ok:
                return 2, it, fl
            for a in range(k):
                i = idx[a]
                if x[a] < lb[i] - tol or x[a] > ub[i] + tol:
                    feasible = False
            if not feasible:
                for a in range(k):
                    i = idx[a]
                    p = x[a] - u[i]
                    fl += 1
                    if p < 0.0 and x[a] < lb[i] - tol:
                        s = (lb[i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, -1
                    elif p > 0.0 and x[a] > ub[i] + tol:
                        s = (ub[i] - u[i]) / p
                        fl += 2
                        if s < alpha:
                            alpha, block, side = s, i, 1
                if alpha < 0.0:
                    alpha = 0.0
                for a in range(k):
                    i = idx[a]
                    u[i] = u[i] + alpha * (x[a] - u[i])
                    fl += 3
                    u[i] = min(max(u[i], lb[i]), ub[i])
                W[block] = side
                u[block] = lb[block] if side == -1 else ub[block]
                continue
            for a in range(k):
                i = idx[a]
                u[i] = min(max(x[a], lb[i]), ub[i])
        worst = -1
        worst_val = -1e-11 * max(width, 1e-300)
        for i in range(n):
            if W[i] != 0 and lb[i] < ub[i]:
                g = -f[i]
                for j in range(n):
                    g += H[i, j] * u[j]
                fl += 2 * n + 1
                lam = g / H[i, i] if W[i] == -1 else -g / H[i, i]
                fl += 1
                if lam < worst_val:
                    worst_val = lam
                    worst = i
        if worst < 0:
            return 0, it, fl
        W[worst] = 0
    return 1, max_iter, fl


@njit(error_model="numpy")
def _ref_rule(data, ctx, fs, is_, opts, u_out):  # noqa: ANN001, ANN202
    m = int(data[0])
    n = int(data[1])
    if u_out.shape[0] != n:
        return ST_BAD_STATE, 0, 0
    if fs.shape[0] < n + AS.workspace_size_nb(m, n) or is_.shape[0] < I_BODY + 2 * n:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
        return ST_BAD_STATE, 0, 0
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    u = fs[:n]
    W = is_[I_BODY:I_BODY + n]
    if is_[I_COLD] != 0 or opts[O_WARM] == 0.0 or is_[I_M] != m or is_[I_N] != n:
        for i in range(n):
            u[i] = data[oud + i]
            W[i] = 0
        is_[I_M] = m
        is_[I_N] = n
        is_[I_COLD] = 0
    H = fs[n:n + n * n].reshape((n, n))
    k = n + n * n
    f = fs[k:k + n]
    k += n
    fl = form_hf_ws(data, H, f, fs[k:k + m * n + m])
    k += m * n + m
    st, it, fl2 = _ref_ws(H, f, data[olb:oub], data[oub:end], u, W, int(opts[O_MAX_ITER]),
                          fs[k:], is_[I_BODY + n:I_BODY + 2 * n])
    if st < 2 and not all_finite(u):
        st = ST_NONFINITE
    if st < 2:
        for i in range(n):
            u_out[i] = u[i]
    else:
        clip_ud(data, u_out)
        is_[I_COLD] = 1
    return st, it, fl + fl2


# --- problems


def _sequences() -> list[tuple[str, list[AllocationProblem]]]:
    seed = seed_like_sequence(400, 0)
    bad = [seed[0], poisoned(seed[1], "ud"), seed[2], poisoned(seed[3], "pivot"), seed[4],
           *seed[5:40]]
    return [("seed_like", seed), ("physical", physical_problems(120, 1)),
            ("well_scaled", well_scaled_problems(120, 2)), ("robustness", robustness_problems(120, 3)),
            ("general", general_problems(240, 4)), ("failures", bad)]


SEQUENCES = _sequences()


def _run(rule, probs, max_iter: int, warm: bool):  # noqa: ANN001, ANN202
    alloc = A.get("active_set")(max_iter=max_iter, warm_start=warm)
    fs, is_, opts = alloc.kernel_state(4, 8)
    out = []
    for p in probs:
        u = np.full(p.n, 7.0)
        st, it, fl = rule(p.data, K.NO_CONTEXT, fs, is_, opts, u)
        state = np.concatenate((is_[:I_NS], is_[I_BODY:I_BODY + 2 * p.n]))  # not the timing
        out.append((u.tobytes(), int(st), int(it), int(fl), state.tobytes()))
    return out


@pytest.mark.parametrize("max_iter,warm", [(100, True), (100, False), (1, True), (2, True)],
                         ids=["warm", "cold", "cap1", "cap2"])
@pytest.mark.parametrize("name,probs", SEQUENCES, ids=[s[0] for s in SEQUENCES])
def test_rule_is_the_array_view_kernel_bit_for_bit(name, probs, max_iter, warm):
    """u, status, iterations, flops and the working set after every call, against the
    reference: the specialised 2 x 4 path, the run-time-size path, and ``solve_kernel``."""
    ref = _run(_ref_rule, probs, max_iter, warm)
    assert _run(AS.active_set_rule, probs, max_iter, warm) == ref
    assert _run(AS.active_set_rule_any, probs, max_iter, warm) == ref
    solve = lambda *a: K.solve_kernel(0, *a)  # noqa: E731
    assert _run(solve, probs, max_iter, warm) == ref


@pytest.mark.parametrize("name,probs", SEQUENCES, ids=[s[0] for s in SEQUENCES])
def test_allocate_is_the_rule(name, probs):
    """``ActiveSet.allocate`` (entry point, Python result) returns what the rule returns."""
    ref = _run(_ref_rule, probs, 100, True)
    alloc = A.get("active_set")()
    for p, (u, st, it, fl, _) in zip(probs, ref, strict=True):
        r = alloc.allocate(p)
        assert (r.u.tobytes(), r.iterations, r.flops) == (u, it, fl)
        assert r.status is K.STATUS_OF_CODE[st]
        assert type(r.iterations) is int and type(r.flops) is int and type(r.compute_ns) is int
        assert r.u.flags.writeable and r.u.flags.owndata and r.u.dtype == np.float64
        assert (r.extras == {}) if st < 2 else ("reason" in r.extras)
        assert r.solve_ns > 0


def test_form_is_linalg_form_bit_for_bit():
    """The flat H, f formation is ``linalg.form_hf_ws``'s arithmetic, every size and weight."""

    @njit
    def flat(data, out):  # noqa: ANN001, ANN202
        m, n = int(data[0]), int(data[1])
        return AS._form_hf_at(data, m, n, out, 0, n * n, n * n + n)

    for p in general_problems(60, 9) + seed_like_sequence(20, 1):
        m, n = p.m, p.n
        H, f, sc = np.empty((n, n)), np.empty(n), np.empty(m * n + m)
        out = np.empty(n * n + n + m * n + m)
        assert flat(p.data, out) == form_hf_ws(p.data, H, f, sc)
        assert out[:n * n].tobytes() == H.tobytes() and out[n * n:n * n + n].tobytes() == f.tobytes()


def test_active_set_ws_is_the_reference():
    """The standalone kernel (the certificate's, ``verify.py``) on the same flat code."""
    for p in general_problems(60, 5):
        n = p.n
        H = np.ascontiguousarray(p.H)
        f = np.ascontiguousarray(p.f)
        for W0 in (np.zeros(n, dtype=np.int64), np.where(np.arange(n) % 2, 1, -1).astype(np.int64)):
            got = [np.clip(p.ud, p.lb, p.ub), W0.copy(), np.zeros(3 * n + n * n), np.zeros(n, dtype=np.int64)]
            ref = [x.copy() for x in got]
            a = AS.active_set_ws(H, f, p.lb, p.ub, got[0], got[1], 50, got[2], got[3])
            b = _ref_ws(H, f, p.lb, p.ub, ref[0], ref[1], 50, ref[2], ref[3])
            assert a == b and got[0].tobytes() == ref[0].tobytes() and np.array_equal(got[1], ref[1])


def test_a_buffer_of_another_rank_is_an_error_not_a_crash():
    """The entry point trusts the argument types: a ``data`` of rank 2 would be read out of
    bounds. ``allocate`` refuses it with a one-line error (numba's dispatch raised a typing
    error before)."""
    p = seed_like_sequence(2, 0)[0]
    alloc = A.get("active_set")()
    assert alloc.allocate(p).status is Status.OPTIMAL
    p.data = p.data.reshape(1, -1)
    with pytest.raises(AllocationError, match="data"):
        alloc.allocate(p)
