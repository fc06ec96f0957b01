"""AllocationProblem validation: every bad field raises AllocationError naming it."""

import numpy as np
import pytest

from allocators import (
    AllocationContext,
    AllocationError,
    AllocationProblem,
    AllocationResult,
    Status,
)

B = np.array([[6e4, 5e4, 6e4, 5e4], [-4e4, 4e4, -4e4, 4e4]])
V = np.array([1e3, 2e3])
WV = np.diag([1e-8, 1e-6])
WU = 20.0 * np.eye(4)
LB, UB = -0.1 * np.ones(4), 0.1 * np.ones(4)


def make(**kw):
    args = dict(B=B, v=V, Wv=WV, Wu=WU, lb=LB, ub=UB)
    args.update(kw)
    return AllocationProblem(**args)


@pytest.mark.parametrize(
    "field,kw",
    [
        ("B", {"B": np.array([[np.nan, 1, 1, 1], [1, 1, 1, 1]])}),
        ("B", {"B": np.ones(4)}),
        ("v", {"v": np.zeros(3)}),
        ("v", {"v": np.array([np.inf, 0])}),
        ("lb", {"lb": np.zeros(3)}),
        ("ub", {"ub": np.zeros(5)}),
        ("lb > ub", {"lb": UB, "ub": LB}),
        ("Wv", {"Wv": -WV}),
        ("Wv", {"Wv": np.array([[1.0, 2.0], [0.0, 1.0]])}),
        ("Wu", {"Wu": np.zeros((4, 4))}),
        ("Wu", {"Wu": np.eye(3)}),
        ("Wu", {"Wu": np.eye(4) + 2 * np.eye(4, k=1) + 2 * np.eye(4, k=-1)}),
        ("ud", {"ud": np.zeros(2)}),
        ("B", {"B": "abc"}),
    ],
)
def test_bad_field_named(field, kw):
    with pytest.raises(AllocationError, match=field.split()[0]):
        make(**kw)


def test_one_line_message():
    with pytest.raises(AllocationError) as exc:
        make(lb=UB, ub=LB)
    assert "\n" not in str(exc.value)


def test_diagonal_weights_as_vectors_and_h_f():
    p = make(Wv=np.diagonal(WV), Wu=np.diagonal(WU), ud=np.full(4, 0.01))
    np.testing.assert_allclose(p.H, B.T @ WV @ B + WU)
    np.testing.assert_allclose(p.f, B.T @ WV @ V + WU @ np.full(4, 0.01))
    u = np.linspace(-0.05, 0.05, 4)
    # objective = 1/2 u'Hu - f'u + const
    const = 0.5 * V @ WV @ V + 0.5 * 0.01**2 * 4 * 20.0
    assert p.objective(u) == pytest.approx(0.5 * u @ p.H @ u - p.f @ u + const, rel=1e-12)


def test_psd_wv_and_context():
    p = make(Wv=np.zeros((2, 2)), context=AllocationContext(turn=-1, oversteer=False))
    assert p.context.turn == -1
    with pytest.raises(AllocationError, match="turn"):
        AllocationContext(turn=2)
    with pytest.raises(AllocationError, match="context"):
        make(context="left")


def test_status_strings():
    assert str(Status.OPTIMAL) == "optimal"
    assert {s.value for s in Status} == {"optimal", "max_iter", "infeasible", "failed"}
    r = AllocationResult(np.zeros(4), Status.MAX_ITER)
    assert not r.ok and r.status == "max_iter"


def test_field_views_made_on_first_use_read_only_and_pickled():
    """The fields are read-only views of the packed buffer, made when first read (a caller
    that takes the buffer whole never pays for them); a pickled problem is the same problem."""
    import pickle

    p = make(ud=np.full(4, 0.01))
    q = AllocationProblem.from_packed(p.data, 2, 4)
    assert q._views is None and (q.m, q.n) == (2, 4)
    for name, want in (("B", B), ("v", V), ("Wv", WV), ("Wu", WU), ("lb", LB), ("ub", UB),
                       ("ud", np.full(4, 0.01))):
        got = getattr(q, name)
        assert np.array_equal(got, want) and got.base is not None
        assert not got.flags.writeable
        with pytest.raises(ValueError):
            got[...] = 0.0
    assert np.shares_memory(q.B, q.data)
    r = pickle.loads(pickle.dumps(q))
    assert np.array_equal(r.data, q.data) and np.array_equal(r.H, q.H)
    assert np.array_equal(r.Wu, WU) and not r.data.flags.writeable


def test_guard_and_osqp_take_the_buffer_whole():
    """The Python driver's call with OSQP's C API path: neither the guard nor the backend
    makes the field views (2 us of a 30 us step)."""
    pytest.importorskip("osqp")
    from allocators import get
    from experiments.sim.alloc_guard import AllocatorGuard

    g = AllocatorGuard(get("osqp")())
    for _ in range(2):  # the set-up call, then a warm one
        q = AllocationProblem.from_packed(make().data, 2, 4)
        res = g.allocate(q)
        assert res.status is Status.OPTIMAL
    if g.inner._cs is None:
        pytest.skip("OSQP's C API path is not available with this build")
    assert q._views is None
