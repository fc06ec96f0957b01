"""Imports every built-in allocator module so that each registers itself.

The external-solver backends are imported guarded: a missing optional solver package (all
are declared dependencies, so this is for stripped-down installs) skips its backend only.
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

#: backends skipped because their solver package is missing: module -> reason
SKIPPED: dict[str, str] = {}
if active_set_c.MISSING:  # the embedded C allocators need a C compiler
    SKIPPED["active_set_c"] = active_set_c.MISSING
if fixed_point_newton_c.MISSING:
    SKIPPED["fixed_point_newton_c"] = fixed_point_newton_c.MISSING

for _mod, _pkg in OPTIONAL_BACKENDS.items():
    try:
        importlib.import_module(f"{__package__}.{_mod}")
    except ModuleNotFoundError as _exc:
        if _exc.name is None or _exc.name.split(".")[0] != _pkg.split(".")[0]:
            raise  # a bug in our module, not a missing solver package
        SKIPPED[_mod] = getattr(_exc, "alloc_bench_note", f"package {_pkg!r} not installed")
