"""The loop's guard around allocators (experiments/sim/alloc_guard.py): every result is checked,
whatever the allocator claims; failures fall back, are counted and their reasons kept."""

import os
import signal
import time

import numpy as np
import pytest

from allocators import AllocationProblem, AllocationResult, Allocator, Status
from experiments.sim.alloc_guard import AllocatorGuard, AllocatorTooSlow, watch_user_interrupt


def _problem():
    B = np.array([[1.0, 1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0]])
    ub = np.full(4, 0.1)
    return AllocationProblem(B, np.array([0.2, 0.0]), np.eye(2), 1e-3 * np.eye(4), -ub, ub)


class _Const(Allocator):
    name = "const"

    def __init__(self, u, status=Status.OPTIMAL, finite=False):
        self.u, self.st = u, status
        self.finite_by_construction = finite

    def _solve(self, p):
        return AllocationResult(u=np.array(self.u, dtype=float), status=self.st)


class _Raise(Allocator):
    name = "raiser"

    def __init__(self, exc):
        self.exc = exc

    def _solve(self, p):
        raise self.exc


def _guarded(alloc, **kw):
    g = AllocatorGuard(alloc, **kw)
    g.step = 0
    return g


def test_out_of_bounds_optimal_is_clipped_and_counted():
    g = _guarded(_Const([0.5, 0.0, 0.0, 0.0]))
    r = g.allocate(_problem())
    assert r.u[0] == pytest.approx(0.1) and r.status is Status.OPTIMAL
    assert g.clipped == 1 and g.last_raw_viol == pytest.approx(0.4)
    assert "outside the bounds by 0.4" in g.reasons[0]["reason"]


def test_within_tolerance_untouched():
    u = np.array([0.1 + 1e-9, 0.0, 0.0, 0.0])
    g = _guarded(_Const(u))
    r = g.allocate(_problem())
    assert r.u[0] == u[0] and g.clipped == 0 and g.failed == 0


@pytest.mark.parametrize("alloc, words", [
    (_Const([np.nan] * 4, finite=True), "non-finite u (status 'optimal')"),
    (_Const([np.nan, 0, 0, 0], status=Status.MAX_ITER, finite=True), "non-finite u (status 'max_iter')"),
    (_Const([0.0, 0.0, 0.0]), "u has shape (3,), expected (4,)"),
    (_Raise(RuntimeError("solver blew up")), "RuntimeError: solver blew up"),
    (_Raise(SystemExit(3)), "SystemExit(3) raised by the allocator"),
    (_Raise(KeyboardInterrupt()), "KeyboardInterrupt raised by the allocator"),
])
def test_bad_results_fail_with_a_reason(alloc, words):
    g = _guarded(alloc)
    with watch_user_interrupt():
        r = g.allocate(_problem())
    assert r.status is Status.FAILED and np.isfinite(r.u).all()
    assert g.failed == 1 and words in g.reasons[0]["reason"]
    assert words in g.warning()


def test_not_a_result_and_unknown_status_fail():
    class Weird(Allocator):
        name = "weird"

        def allocate(self, p):
            return "hello"

    g = _guarded(Weird())
    assert g.allocate(_problem()).status is Status.FAILED
    assert "returned str" in g.reasons[0]["reason"]
    g = _guarded(_Const([0.0] * 4, status="great"))
    assert g.allocate(_problem()).status is Status.FAILED
    assert "unknown status 'great'" in g.reasons[0]["reason"]


def test_reported_failure_counts_and_reasons_are_capped():
    g = _guarded(_Const([0.0] * 4, status=Status.INFEASIBLE))
    for k in range(12):
        g.step = k
        g.allocate(_problem())
    assert g.failed == 12 and len(g.reasons) == 5 and g.reasons[4]["step"] == 4


def test_hopelessly_slow_allocator_stops_the_run():
    class Slow(Allocator):
        name = "slow"

        def _solve(self, p):
            time.sleep(2e-3)
            return AllocationResult(u=np.zeros(4), status=Status.OPTIMAL)

    g = _guarded(Slow(), deadline_s=1e-3)
    with pytest.raises(AllocatorTooSlow, match=r"'slow' is too slow: 20 of 20 calls"):
        for k in range(100):
            g.step = k
            g.allocate(_problem())
    assert g.deadline_misses == 20


def test_warm_up_call_is_not_timed():
    class Slow(Allocator):
        name = "slow"

        def _solve(self, p):
            time.sleep(2e-3)
            return AllocationResult(u=np.zeros(4), status=Status.OPTIMAL)

    g = AllocatorGuard(Slow(), deadline_s=1e-3)  # step -1: the controller's reset call
    g.allocate(_problem())
    assert g.deadline_misses == 0 and g.warning() is None


def test_users_ctrl_c_still_interrupts():
    class SelfSignal(Allocator):
        name = "victim"

        def _solve(self, p):
            os.kill(os.getpid(), signal.SIGINT)  # the user's Ctrl-C arrives mid-solve
            time.sleep(1.0)
            return AllocationResult(u=np.zeros(4), status=Status.OPTIMAL)

    g = _guarded(SelfSignal())
    # A shell that starts the tests in the background (CI without a terminal) may hand them an
    # ignored SIGINT; the user's Ctrl-C is Python's default handler, so install it here.
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), watch_user_interrupt():
            g.allocate(_problem())
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)
