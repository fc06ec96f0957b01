"""Imports every in-house allocator module so that each registers itself; the external-solver
backends on demand.

An external backend module is imported (:func:`load_backend`) when one of its names
(:data:`BACKEND_NAMES`) is looked up, or when the registry lists everything: resolving an
in-house allocator imports no solver package. The import is guarded: a missing optional solver
package (all are declared dependencies, so this is for stripped-down installs) skips its
backend only (:data:`SKIPPED`).
"""

import importlib

from . import (  # noqa: F401
    active_set,
    active_set_c,
    exact,
    fixed_point,
    fixed_point_newton_c,
    fixed_point_variants,
    pseudo_inverse,
    wheel_select,
)

#: backend module -> the solver package it needs
OPTIONAL_BACKENDS = {
    "osqp_": "osqp",
    "clarabel_": "clarabel",
    "proxqp_": "proxsuite",
    "daqp_": "daqp",
    "quadprog_": "quadprog",
    "piqp_": "piqp",
    "qpsolvers_": "qpsolvers",
    "cvxpy_": "cvxpy",
    "cvxpygen_": "cvxpygen",  # the alloc-bench[codegen] extra, and a C compiler
}

#: backend module -> the names it registers ("prefix:*": every name with that prefix)
BACKEND_NAMES = {
    "osqp_": ("osqp",),
    "clarabel_": ("clarabel",),
    "proxqp_": ("proxqp",),
    "daqp_": ("daqp",),
    "quadprog_": ("quadprog",),
    "piqp_": ("piqp",),
    "qpsolvers_": ("qpsolvers:*",),
    "cvxpy_": ("cvxpy_wls", "cvxpy_l1", "cvxpy_linf", "cvxpy_lex"),
    "cvxpygen_": ("cvxpygen_qocogen", "cvxpygen_osqp"),
}

#: backends skipped because their solver package is missing: module -> reason (a backend
#: appears here once its import was tried)
SKIPPED: dict[str, str] = {}
if active_set_c.MISSING:  # the embedded C allocators need a C compiler
    SKIPPED["active_set_c"] = active_set_c.MISSING
if fixed_point_newton_c.MISSING:
    SKIPPED["fixed_point_newton_c"] = fixed_point_newton_c.MISSING

_TRIED: set[str] = set()


def load_backend(mod: str) -> None:
    """Import the external backend ``mod`` once (guarded: a missing solver package skips it)."""
    if mod in _TRIED:
        return
    _TRIED.add(mod)
    pkg = OPTIONAL_BACKENDS[mod]
    try:
        importlib.import_module(f"{__package__}.{mod}")
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.split(".")[0] != pkg.split(".")[0]:
            raise  # a bug in our module, not a missing solver package
        SKIPPED[mod] = getattr(exc, "alloc_bench_note", f"package {pkg!r} not installed")


def load_backend_of(name: str) -> None:
    """Import the backend that registers ``name``, if any."""
    for mod, names in BACKEND_NAMES.items():
        if any(name == n or (n.endswith("*") and name.startswith(n[:-1])) for n in names):
            load_backend(mod)


def load_backends() -> None:
    """Import every external backend (in :data:`OPTIONAL_BACKENDS` order)."""
    for mod in OPTIONAL_BACKENDS:
        load_backend(mod)
