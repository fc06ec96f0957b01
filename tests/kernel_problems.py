"""Problems shared by the tests of the in-house kernels (tests/test_kernels.py,
tests/test_active_set_speed.py, tests/test_fixed_point_newton_speed.py)."""

import numpy as np

from allocators import AllocationProblem
from allocators.layout import Layout


def poisoned(p: AllocationProblem, how: str) -> AllocationProblem:
    """``p`` with a buffer the constructor would refuse, so the failure paths run: ``"ud"`` a
    NaN ud (non-finite answer), ``"pivot"`` a negative weight (non-positive pivot), ``"zero"``
    zero weights (H = 0: a zero divisor)."""
    if how not in ("ud", "pivot", "zero"):
        raise ValueError(f"poisoned: unknown kind {how!r}")
    q = AllocationProblem(p.B, p.v, p.Wv, p.Wu, p.lb, p.ub, p.ud, p.context)
    q.data.flags.writeable = True
    lay = Layout(p.m, p.n)
    if how == "ud":
        q.data[lay.offsets["ud"][0] + 1] = np.nan
    elif how == "pivot":
        q.data[lay.offsets["Wu"][0]] = -1e9
    else:
        for f in ("Wv", "Wu"):
            a, b = lay.offsets[f]
            q.data[a:b] = 0.0
    q.data.flags.writeable = False
    return q


def general_problems(count: int, seed: int) -> list[AllocationProblem]:
    """Other sizes, full (non-diagonal) weights, a preferred control, equal bounds."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        m, n = [(2, 4), (3, 6), (1, 3), (2, 2), (4, 8), (1, 1)][k % 6]
        a = rng.normal(size=(m, m))
        Wv = a @ a.T + 0.1 * np.eye(m) if k % 2 else np.diag(rng.uniform(0.5, 3.0, m))
        b = rng.normal(size=(n, n)) * 0.1
        Wu = b @ b.T + 0.05 * np.eye(n) if k % 3 else np.diag(rng.uniform(0.01, 0.2, n))
        lb = -rng.uniform(0.05, 0.4, n)
        ub = rng.uniform(0.05, 0.4, n)
        if k % 5 == 0:
            ub[0] = lb[0]
        out.append(AllocationProblem(rng.normal(size=(m, n)) * 5, rng.normal(size=m) * 4, Wv, Wu,
                                     lb, ub, rng.normal(size=n) * 0.05))
    return out
