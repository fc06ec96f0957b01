"""OSQP's warm start never makes a call worse than a cold one (issue 13's robustness sequence).

One OSQP instance solving unrelated problems in a row keeps its iterates and its adapted rho
from one solve to the next. On the physical-unit sequence of benchmarks/robustness.py
(seed 0), problem 43 met that way stops at OSQP's iteration cap, refused by the certificate
(gap 4.9e-2), while a fresh instance solves it in 844 iterations: a warm-started call that is
not certified is solved again from a fresh set-up, once.
"""

import numpy as np

import allocators as A
from allocators import Status
from allocators.exact import solve_exact
from allocators.generators import robustness_problems


def test_a_failed_warm_solve_is_retried_cold():
    probs = robustness_problems(300, seed=0)
    a = A.get("osqp")()
    for p in probs[:43]:
        a.allocate(p)
    r = a.allocate(probs[43])
    assert r.status is Status.OPTIMAL, r.extras.get("reason")
    assert r.extras.get("cold_retry") == "max_iter"  # what the warm solve ended with
    assert r.iterations > 4000  # both solves are counted
    u_ref = solve_exact(probs[43])
    p = probs[43]
    assert abs(p.objective(r.u) - p.objective(u_ref)) <= 1e-6 * max(abs(p.objective(u_ref)), 1e-300)
    # and the next call warm-starts from the fresh set-up as usual
    r2 = a.allocate(probs[44])
    assert r2.status is Status.OPTIMAL and "cold_retry" not in r2.extras


def test_a_certified_warm_solve_is_not_retried():
    probs = robustness_problems(20, seed=1)
    a = A.get("osqp")()
    for p in probs:
        r = a.allocate(p)
        assert r.status is Status.OPTIMAL and "cold_retry" not in r.extras
        assert np.all(np.isfinite(r.u))
