"""Issue 14: each in-house allocator's warm-start and reset rule exists once (``kernels``), the
packed layout once (``Layout``), and ``AllocationProblem.from_packed`` checks without re-packing."""

import numpy as np
import pytest
from kernel_problems import poisoned
from numba import njit

import allocators as A
from allocators import AllocationError, AllocationProblem, Status
from allocators import kernels as K
from allocators.layout import (
    FIELDS,
    WU_DIAG,
    WV_DIAG,
    Layout,
    check_packed,
    field_offsets,
    packed_size,
    unpack,
)
from allocators.testing import seed_like_sequence
from allocators.wheel_select import context_array


def _sequence() -> list[AllocationProblem]:
    seq = seed_like_sequence(40, 3)
    return seq[:15] + [poisoned(seq[15], "ud")] + seq[16:27] + [poisoned(seq[27], "pivot")] + seq[28:]


@njit(cache=True)
def _drive(code, datas, ctxs, fs, is_, opts, U, out):
    """The smallest compiled caller: solve_kernel over a sequence of packed problems."""
    for k in range(datas.shape[0]):
        st, it, fl = K.solve_kernel(code, datas[k], ctxs[k], fs, is_, opts, U[k])
        out[k, 0] = st
        out[k, 1] = it
        out[k, 2] = fl


def test_kernel_codes_name_every_in_house_allocator():
    assert set(K.KERNEL_CODES.values()) == set(range(len(K.KERNEL_CODES)))
    for name, code in K.KERNEL_CODES.items():
        assert A.get(name).kernel_code == code, name
    assert K.STATUS_OF_CODE[0] is Status.OPTIMAL and K.STATUS_OF_CODE[1] is Status.MAX_ITER
    assert all(s is Status.FAILED for s in K.STATUS_OF_CODE[2:])
    assert len(K.REASON_OF_CODE) == len(K.STATUS_OF_CODE)


@pytest.mark.parametrize("name", list(K.KERNEL_CODES))
def test_python_and_compiled_callers_agree(name):
    """The Python ``allocate`` and ``solve_kernel`` in a compiled loop, on the same sequence
    with two failing problems (a non-finite answer, a non-positive pivot) in it: identical
    u, status, iterations and flops (the reset rule fires in both)."""
    seq = _sequence()
    py = A.get(name)()
    res = [py.allocate(p) for p in seq]
    comp = A.get(name)()
    fs, is_, opts = comp.kernel_state(2, 4)
    datas = np.stack([p.data for p in seq])
    ctxs = np.stack([context_array(p.context) for p in seq])
    U = np.zeros((len(seq), 4))
    out = np.zeros((len(seq), 3), dtype=np.int64)
    _drive(comp.kernel_code, datas, ctxs, fs, is_, opts, U, out)
    assert any(r.status is Status.FAILED for r in res), "the sequence must make it fail"
    for k, r in enumerate(res):
        assert K.STATUS_OF_CODE[out[k, 0]] is r.status, k
        np.testing.assert_array_equal(U[k], r.u, err_msg=f"problem {k}")
        assert (out[k, 1], out[k, 2]) == (r.iterations, r.flops), k
        assert np.all(np.isfinite(U[k])) and np.all(U[k] >= seq[k].lb) and np.all(U[k] <= seq[k].ub)
        if r.status is Status.FAILED:  # clip(ud), a non-finite ud entry read as 0
            ud = np.where(np.isfinite(seq[k].ud), seq[k].ud, 0.0)
            np.testing.assert_array_equal(U[k], np.clip(ud, seq[k].lb, seq[k].ub))
            assert r.extras["reason"] == K.REASON_OF_CODE[out[k, 0]]


@pytest.mark.parametrize("name", ["active_set", "fixed_point", "fixed_point_newton"])
def test_kernel_state_is_live(name):
    """A compiled caller on the instance's own arrays continues its warm start: Python calls,
    then compiled ones, then Python again give what Python calls alone give."""
    seq = seed_like_sequence(30, 5)
    alone = A.get(name)()
    ref = [alone.allocate(p) for p in seq]
    mixed = A.get(name)()
    fs, is_, opts = mixed.kernel_state(2, 4)
    got = [mixed.allocate(p).u for p in seq[:10]]
    for p in seq[10:20]:
        u = np.empty(4)
        K.solve_kernel(mixed.kernel_code, p.data, K.NO_CONTEXT, fs, is_, opts, u)
        got.append(u)
    got += [mixed.allocate(p).u for p in seq[20:]]
    assert mixed.kernel_state()[0] is fs
    for k in range(len(seq)):
        np.testing.assert_array_equal(got[k], ref[k].u, err_msg=f"problem {k}")
    mixed.reset()
    assert is_[K.I_COLD] == 1


def test_unknown_code_and_wrong_state_fail_in_bounds():
    p = seed_like_sequence(1)[0]
    u = np.full(4, np.nan)
    st, _, _ = K.solve_kernel(99, p.data, K.NO_CONTEXT, np.zeros(0), np.zeros(4, np.int64),
                              np.zeros(K.N_OPTS), u)
    assert K.STATUS_OF_CODE[st] is Status.FAILED
    np.testing.assert_array_equal(u, np.clip(p.ud, p.lb, p.ub))
    st, _, _ = K.solve_kernel(0, p.data, K.NO_CONTEXT, np.zeros(3), np.zeros(4, np.int64),
                              np.zeros(K.N_OPTS), u)  # active_set with a too-small state
    assert st == K.ST_BAD_STATE and np.all(np.isfinite(u))


def test_compute_ns_is_the_kernels_own_time():
    seq = seed_like_sequence(20)
    for name in K.KERNEL_CODES:
        a = A.get(name)()
        for p in seq:
            r = a.allocate(p)
            assert 0 <= r.compute_ns <= r.solve_ns + 2000, (name, r.compute_ns, r.solve_ns)


# --- Layout ------------------------------------------------------------------------------

def test_layout_packs_and_views_one_way():
    p = seed_like_sequence(1)[0]
    lay = Layout(2, 4)
    assert lay.size == packed_size(2, 4) == p.data.shape[0] == field_offsets(2, 4)[-1]
    starts = [lay.offsets[f][0] for f in FIELDS]
    assert starts == list(field_offsets(2, 4)[:7])
    data = lay.pack(p.B, p.v, p.Wv, p.Wu, p.ud, p.lb, p.ub)
    data[WV_DIAG], data[WU_DIAG] = p.data[WV_DIAG], p.data[WU_DIAG]
    np.testing.assert_array_equal(data, p.data)
    views = lay.views(p.data)
    compiled = unpack(p.data)[2:]
    for f, a, b in zip(FIELDS, views, compiled, strict=True):
        np.testing.assert_array_equal(a, getattr(p, f))
        np.testing.assert_array_equal(a, b)
    assert Layout.of(p.data).size == lay.size


def test_check_returns_the_flags_and_writes_nothing():
    p = seed_like_sequence(1)[0]
    data = p.data.copy()
    data[WV_DIAG] = data[WU_DIAG] = 0.0
    before = data.copy()
    code, _, wv_diag, wu_diag = check_packed(data)
    assert code == 0 and wv_diag and wu_diag
    np.testing.assert_array_equal(data, before)
    full = AllocationProblem(p.B, p.v, p.Wv + 1e-9, p.Wu, p.lb, p.ub)
    code, _, wv_diag, wu_diag = check_packed(full.data.copy())
    assert not wv_diag and wu_diag


# --- from_packed -------------------------------------------------------------------------

def test_from_packed_round_trip_does_not_alias():
    p = seed_like_sequence(1)[0]
    buf = p.data.copy()
    buf[WV_DIAG] = buf[WU_DIAG] = 0.0  # a compiled builder need not know the flags
    q = AllocationProblem.from_packed(buf, 2, 4, p.context)
    np.testing.assert_array_equal(q.data, p.data)
    buf[4] = 123.0
    assert q.B[0, 0] == p.B[0, 0] and not q.data.flags.writeable
    assert q.context is p.context
    np.testing.assert_array_equal(A.get("active_set")().allocate(q).u,
                                  A.get("active_set")().allocate(p).u)


def _msg(fn):
    with pytest.raises(AllocationError) as e:
        fn()
    return str(e.value)


@pytest.mark.parametrize("field", ["B", "lb", "Wu", "Wv", "H"])
def test_from_packed_refuses_with_the_constructors_messages(field):
    p = seed_like_sequence(1)[0]
    B, v, Wv, Wu, lb, ub = p.B.copy(), p.v.copy(), p.Wv.copy(), p.Wu.copy(), p.lb.copy(), p.ub.copy()
    if field == "B":
        B[0, 1] = np.nan
    elif field == "lb":
        lb[2] = ub[2] + 1.0
    elif field == "Wu":
        Wu = np.eye(4) + 2.0 * np.eye(4, k=1) + 2.0 * np.eye(4, k=-1)
    elif field == "Wv":
        Wv = -Wv
    else:
        B = B * 1e160
    want = _msg(lambda: AllocationProblem(B, v, Wv, Wu, lb, ub))
    buf = Layout(2, 4).pack(B, v, Wv, Wu, np.zeros(4), lb, ub)
    assert _msg(lambda: AllocationProblem.from_packed(buf, 2, 4)) == want


def test_from_packed_refuses_a_wrong_buffer():
    p = seed_like_sequence(1)[0]
    assert "shape" in _msg(lambda: AllocationProblem.from_packed(p.data[:-1], 2, 4))
    assert "header" in _msg(lambda: AllocationProblem.from_packed(p.data, 4, 2)) or \
        "shape" in _msg(lambda: AllocationProblem.from_packed(p.data, 4, 2))
    bad = p.data.copy()
    bad[1] = 5.0
    assert "header" in _msg(lambda: AllocationProblem.from_packed(bad, 2, 4))
    assert "complex" in _msg(lambda: AllocationProblem.from_packed(p.data.astype(complex), 2, 4))
