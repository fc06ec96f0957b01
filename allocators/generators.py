"""Problem generators over the whole well-posed range (issue 13), shared by tests and benchmarks.

``physical_problems``: the seed's allocation in physical units, as a new user writes it:
``B`` in newtons per unit slip (force-slip stiffnesses 2e4-7e4 N, the yaw row their lever
arms, Eq 93 in ISO axes), ``Wv = diag(1, 10..1000)`` (yaw over force, Eq 94), ``Wu`` from
1e3 to 1e7 times I, a symmetric slip box of +-0.02 to +-0.15, and condition numbers of
``H = B'WvB + Wu`` from about 1e2 to 1e8 (draws above 1e8 are redrawn). Demands are the image
of a slip vector up to 1.6 times the box, so about half the problems have an active bound.

``well_scaled_problems``: the other end of the range: ``B`` about 1 (standard normal),
``Wv = diag(1, 1..10)``, ``Wu`` about 1e-3, the same boxes.

``robustness_problems``: both mixed (four physical to one well-scaled), what the
acceptance test and ``benchmarks/robustness.py`` use. No vehicle code is imported: the
numbers are synthetic, of the orders of magnitude named above (chosen).
"""

from __future__ import annotations

import numpy as np

from .problem import AllocationProblem

_A, _B, _HALF_T = 1.3, 1.4, 0.785  # CG to axles, half track [m] (chosen: a compact SUV)
COND_MAX = 1e8


def b_matrix(k: np.ndarray, ky: np.ndarray, delta: float) -> np.ndarray:
    """Eq 93 in ISO 8855 axes: columns fl, fr, rl, rr; rows dFx/ds [N], dMz/ds [Nm]."""
    x = np.array([_A, _A, -_B, -_B])
    y = np.array([_HALF_T, -_HALF_T, _HALF_T, -_HALF_T])
    c = np.array([np.cos(delta), np.cos(delta), 1.0, 1.0])
    s = np.array([np.sin(delta), np.sin(delta), 0.0, 0.0])
    dfx = k * c - ky * s
    dfy = k * s + ky * c
    return np.vstack([dfx, x * dfy - y * dfx])


def _b_physical(rng: np.random.Generator) -> np.ndarray:
    k = rng.uniform(2e4, 7e4, size=4)  # dFx/ds [N per unit slip]
    ky = -0.15 * k * rng.uniform(-1.0, 1.0)  # a small lateral coupling (dFy/ds)
    delta = rng.uniform(-0.1, 0.1)  # road-wheel steer [rad]
    return b_matrix(k, ky, delta)


def _cond(B: np.ndarray, Wv: np.ndarray, Wu: np.ndarray) -> float:
    lam = np.linalg.eigvalsh(B.T @ Wv @ B + Wu)
    return float(lam[-1] / lam[0])


def physical_problems(count: int = 300, seed: int = 0) -> list[AllocationProblem]:
    """``count`` problems in physical units (see the module docstring), seeded."""
    rng = np.random.default_rng(seed)
    out: list[AllocationProblem] = []
    while len(out) < count:
        B = _b_physical(rng)
        Wv = np.diag([1.0, 10.0 ** rng.uniform(1.0, 3.0)])
        Wu = 10.0 ** rng.uniform(3.0, 7.0) * np.eye(4)
        if _cond(B, Wv, Wu) > COND_MAX:
            continue
        out.append(_with_demand(rng, B, Wv, Wu))
    return out


def well_scaled_problems(count: int = 60, seed: int = 0) -> list[AllocationProblem]:
    """``count`` well-scaled problems (B about 1, Wu about 1e-3), seeded."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        B = rng.standard_normal((2, 4))
        Wv = np.diag([1.0, 10.0 ** rng.uniform(0.0, 1.0)])
        Wu = 10.0 ** rng.uniform(-3.5, -2.5) * np.eye(4)
        out.append(_with_demand(rng, B, Wv, Wu))
    return out


def _with_demand(rng: np.random.Generator, B: np.ndarray, Wv: np.ndarray,
                 Wu: np.ndarray) -> AllocationProblem:
    bound = rng.uniform(0.02, 0.15)
    ub = np.full(4, bound)
    u_t = rng.uniform(-1.6, 1.6, size=4) * bound
    v = B @ u_t
    ud = None
    if rng.uniform() < 0.25:
        ud = rng.uniform(-0.3, 0.3, size=4) * bound
    return AllocationProblem(B, v, Wv, Wu, -ub, ub, ud)


def robustness_problems(count: int = 300, seed: int = 0) -> list[AllocationProblem]:
    """Four physical-unit problems to one well-scaled, interleaved, seeded."""
    n_well = count // 5
    phys = physical_problems(count - n_well, seed)
    well = well_scaled_problems(n_well, seed + 1)
    out: list[AllocationProblem] = []
    for i in range(count):
        if i % 5 == 4 and well:
            out.append(well.pop(0))
        elif phys:
            out.append(phys.pop(0))
        else:
            out.append(well.pop(0))
    return out
