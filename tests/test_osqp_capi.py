"""``osqp`` through OSQP's C API (allocators/osqp_capi.py) against the pybind11 calls."""

from __future__ import annotations

import numpy as np
import pytest

from allocators import AllocationProblem, Status, osqp_capi
from allocators.osqp_ import Osqp
from allocators.testing import random_problems, seed_like_sequence


@pytest.fixture(scope="module")
def seq() -> list[AllocationProblem]:
    return seed_like_sequence(120, 21) + random_problems(60, 22)


def _both(seq: list[AllocationProblem], **settings: float) -> tuple[list, list]:
    c, py = Osqp(**settings), Osqp(**settings)
    py.c_api = False
    return [c.allocate(p) for p in seq], [py.allocate(p) for p in seq]


def test_layout_check_accepts_this_build() -> None:
    assert osqp_capi.load() is not None


@pytest.mark.parametrize("settings", [
    {}, {"eps_abs": 1e-3, "eps_rel": 1e-3, "check_termination": 25}, {"max_iter": 3},
])
def test_same_answers_as_pybind(seq, settings) -> None:
    """The same C calls in the same order: the same answers to the bit, the same statuses,
    iterations and certificate figures (failures and resets included)."""
    rc, rp = _both(seq, **settings)
    for a, b in zip(rc, rp, strict=True):
        assert np.array_equal(a.u, b.u)
        assert a.status is b.status and a.iterations == b.iterations and a.flops == b.flops
        assert a.extras == b.extras
        assert a.compute_ns > 0
    if "max_iter" in settings:
        assert any("maximum" in r.extras["solver_status"] for r in rc)  # the cap was hit


def test_unknown_setting_is_named(seq) -> None:
    r = Osqp(no_such_thing=1.0).allocate(seq[0])
    assert r.status is Status.FAILED and "no_such_thing" in r.extras["reason"]


def test_reset_frees_and_sets_up_again(seq) -> None:
    a = Osqp()
    first = a.allocate(seq[0])
    cs = a._cs
    a.reset()
    assert a._cs is None and not cs.addrs.any()  # freed: the kernel cannot reach it
    again = a.allocate(seq[0])
    assert np.array_equal(first.u, again.u) and first.iterations == again.iterations


def test_results_do_not_share_memory(seq) -> None:
    a = Osqp()
    r0 = a.allocate(seq[0])
    u0 = r0.u.copy()
    a.allocate(seq[1])
    assert np.array_equal(r0.u, u0)


def test_settings_keep_the_hardest_closed_loop_certified() -> None:
    """The hybrid car's split-mu braking, the closed loop whose answers sit closest to the
    certificate's raw bound tolerance: no call fails (at eps 1e-8, 208 of 4001 did)."""
    from experiments.sim.loop import simulate
    from experiments.sim.spec import RunSpec

    r = simulate(RunSpec("split_mu_brake", "proposed", "osqp", driver="python",
                         powertrain="hybrid", exact_gap=False))
    st = r.timeseries["alloc_status"]
    assert (st == "optimal").sum() == (st != "").sum() > 3000
