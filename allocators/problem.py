"""The allocation problem, its result, the status enum and the error type.

Problem (Eq 91 of the seed, generalised with a preferred control ``ud``)::

    minimise   1/2 (B u - v)' Wv (B u - v) + 1/2 (u - ud)' Wu (u - ud)
    subject to lb <= u <= ub                                    (Eq 92)

Equivalently ``1/2 u' H u - f' u + const`` with ``H = B' Wv B + Wu`` and
``f = B' Wv v + Wu ud``. ``Wu`` positive definite makes ``H`` positive definite, so the
optimum is unique whatever ``B`` is (zero columns and rank deficiency included).

Nothing here knows about vehicles: ``B`` is any (m, n) matrix.
"""

from __future__ import annotations

import enum
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import layout
from .layout import check_packed
from .linalg import form_hf


class AllocationError(ValueError):
    """A problem that no allocator should be asked to solve (raised before any solver runs)."""


class Status(enum.StrEnum):
    """Outcome of one allocation call."""

    OPTIMAL = "optimal"  # converged, and our own residual checks pass
    MAX_ITER = "max_iter"  # iteration cap reached; ``u`` is the last (feasible) iterate
    INFEASIBLE = "infeasible"  # the solver reports the constraints cannot be met
    FAILED = "failed"  # anything else: solver error, residual check failed, NaN

    def __str__(self) -> str:  # "optimal", not "Status.OPTIMAL"
        return self.value


@dataclass(frozen=True, slots=True)
class AllocationContext:
    """Vehicle context for allocators that need it (the wheel-selection heuristic).

    ``turn``: +1 turning left (positive yaw rate, ISO 8855), -1 turning right, 0 straight.
    ``oversteer``: True when the vehicle yaws more than desired (|r| > |r_des|, same sign),
    False when it yaws less (understeer), None when undecided.
    ``delta``: road-wheel steer angle [rad]. Columns of ``B`` are wheels in the order
    fl, fr, rl, rr for allocators that use this context.
    """

    turn: int = 0
    oversteer: bool | None = None
    delta: float = 0.0

    def __post_init__(self) -> None:
        if self.turn not in (-1, 0, 1):
            raise AllocationError(f"context.turn: must be -1, 0 or +1, got {self.turn!r}")
        if not np.isfinite(self.delta):
            raise AllocationError("context.delta: must be finite")


_FIELDS = layout.FIELDS


def _to_float(name: str, x: Any) -> np.ndarray:
    """``x`` as a float64 array; complex input is refused (a cast would drop the imaginary
    part with only a warning), as is anything not numeric."""
    if np.iscomplexobj(x):
        raise AllocationError(f"{name}: complex values are not allowed")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", np.exceptions.ComplexWarning)
            return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError, np.exceptions.ComplexWarning):
        raise AllocationError(f"{name}: not a real numeric array") from None


def _as_array(name: str, x: Any, ndim: int) -> np.ndarray:
    if type(x) is np.ndarray and x.dtype == np.float64:
        a = x
    else:
        a = _to_float(name, x)
    if a.ndim != ndim:
        raise AllocationError(f"{name}: expected {ndim}-D array, got shape {a.shape}")
    return a


def _weight(name: str, w: Any, k: int) -> np.ndarray:
    """A (k, k) weight; a 1-D array of length k is read as a diagonal."""
    if type(w) is np.ndarray and w.dtype == np.float64:
        a = w
    else:
        a = _to_float(name, w)
    if a.ndim == 1:
        if a.shape != (k,):
            raise AllocationError(f"{name}: expected shape ({k},) or ({k}, {k}), got {a.shape}")
        return np.diag(a)
    if a.shape != (k, k):
        raise AllocationError(f"{name}: expected shape ({k}, {k}), got {a.shape}")
    return a


def _check_definite(name: str, a: np.ndarray, definite: bool) -> None:
    # relative to the matrix's own scale, as the diagonal test in layout.check_packed is, so
    # a weight and the same weight times 1e-13 get the same verdict
    lam = np.linalg.eigvalsh(a)
    tol = layout.DEFINITE_RTOL * float(np.max(np.abs(a)))
    if definite and lam[0] <= tol:
        raise AllocationError(f"{name}: must be positive definite (min eigenvalue {lam[0]:.3g})")
    if lam[0] < -tol:
        raise AllocationError(f"{name}: must be positive semidefinite (min eigenvalue {lam[0]:.3g})")


#: what a problem whose H or f overflows once formed is told (layout's check codes)
_FORMED_ERRORS = {
    layout.H_NONFINITE: "H = B'WvB + Wu: overflows double precision (not finite once formed); "
                        "rescale B, Wv or Wu",
    layout.F_NONFINITE: "f = B'Wv v + Wu ud: overflows double precision (not finite once formed); "
                        "rescale v, ud or the weights",
}


def _validate(data: np.ndarray, lay: layout.Layout) -> None:
    """Run the compiled check on a packed buffer, write its diagonal flags into the header,
    and raise :class:`AllocationError` naming the field of the first defect."""
    code, where, wv_diag, wu_diag = check_packed(data)
    data[layout.WV_DIAG] = 1.0 if wv_diag else 0.0
    data[layout.WU_DIAG] = 1.0 if wu_diag else 0.0
    if code == layout.OK:
        return
    if code == layout.NONFINITE:
        raise AllocationError(f"{_FIELDS[where]}: contains NaN or inf")
    if code == layout.LB_GT_UB:
        lb, ub = data[lay.slices["lb"]], data[lay.slices["ub"]]
        raise AllocationError(f"lb > ub at index {where} ({lb[where]:.6g} > {ub[where]:.6g})")
    if code == layout.WV_ASYM:
        raise AllocationError("Wv: must be symmetric")
    if code == layout.WU_ASYM:
        raise AllocationError("Wu: must be symmetric")
    if code == layout.WV_NEG:
        raise AllocationError("Wv: must be positive semidefinite (negative diagonal entry)")
    if code == layout.WU_NONPOS:
        raise AllocationError("Wu: must be positive definite (diagonal entry <= 0, or "
                              f"below {layout.DEFINITE_RTOL:g} of the largest)")
    if code in _FORMED_ERRORS:
        raise AllocationError(_FORMED_ERRORS[code])
    if code == layout.NEEDS_EIG:
        views = lay.views(data)
        if not wv_diag:
            _check_definite("Wv", views.Wv, definite=False)
        if not wu_diag:
            _check_definite("Wu", views.Wu, definite=True)
        code, _ = layout.check_formed(data)
        if code in _FORMED_ERRORS:
            raise AllocationError(_FORMED_ERRORS[code])


class AllocationProblem:
    """One box-constrained weighted least-squares allocation problem (validated on construction).

    Parameters are numpy arrays: ``B`` (m, n), ``v`` (m,), ``Wv`` (m, m) symmetric PSD,
    ``Wu`` (n, n) symmetric PD, ``lb``/``ub`` (n,) with ``lb <= ub``, ``ud`` (n,) the preferred
    control (default zeros), ``context`` an optional :class:`AllocationContext`.
    A 1-D weight is read as a diagonal. Any problem raises :class:`AllocationError` naming
    the field. The data live in one packed buffer (``data``, see ``layout.py``) that the
    compiled allocators take whole; ``B``, ``v``, ... are read-only views into it.
    """

    __slots__ = ("data", "context", "_lay", "_views", "_H", "_f")

    def __init__(
        self,
        B: Any,
        v: Any,
        Wv: Any,
        Wu: Any,
        lb: Any,
        ub: Any,
        ud: Any = None,
        context: AllocationContext | None = None,
    ) -> None:
        B = _as_array("B", B, 2)
        m, n = B.shape
        if m < 1 or n < 1:
            raise AllocationError(f"B: must have at least one row and one column, got {B.shape}")
        v = _as_array("v", v, 1)
        if v.shape != (m,):
            raise AllocationError(f"v: expected shape ({m},) to match B {B.shape}, got {v.shape}")
        lb = _as_array("lb", lb, 1)
        ub = _as_array("ub", ub, 1)
        if lb.shape != (n,):
            raise AllocationError(f"lb: expected shape ({n},), got {lb.shape}")
        if ub.shape != (n,):
            raise AllocationError(f"ub: expected shape ({n},), got {ub.shape}")
        if ud is None:
            ud = np.zeros(n)
        else:
            ud = _as_array("ud", ud, 1)
            if ud.shape != (n,):
                raise AllocationError(f"ud: expected shape ({n},), got {ud.shape}")
        Wv = _weight("Wv", Wv, m)
        Wu = _weight("Wu", Wu, n)
        if context is not None and not isinstance(context, AllocationContext):
            raise AllocationError("context: must be an AllocationContext or None")
        lay = layout.layout(m, n)
        data = lay.pack(B, v, Wv, Wu, ud, lb, ub)
        _validate(data, lay)
        self._own(data, lay)
        self.context = context
        self._H: np.ndarray | None = None
        self._f: np.ndarray | None = None

    def _own(self, data: np.ndarray, lay: layout.Layout) -> None:
        data.flags.writeable = False
        self.data = data
        self._lay = lay
        self._views: layout.Views | None = None  # made on first use (_fields)

    def _fields(self) -> layout.Views:
        """The field views, made on first use: a caller that takes the packed buffer whole
        (the compiled kernels, OSQP's C API path, the guard) never pays for the seven views
        (about 2 us, a tenth of a closed-loop step of the Python driver)."""
        v = self._views
        if v is None:
            v = self._views = self._lay.views(self.data)
        return v

    B = property(lambda self: self._fields().B, doc="(m, n) matrix (read-only view)")
    v = property(lambda self: self._fields().v, doc="(m,) demand (read-only view)")
    Wv = property(lambda self: self._fields().Wv, doc="(m, m) demand weight (read-only view)")
    Wu = property(lambda self: self._fields().Wu, doc="(n, n) control weight (read-only view)")
    ud = property(lambda self: self._fields().ud, doc="(n,) preferred control (read-only view)")
    lb = property(lambda self: self._fields().lb, doc="(n,) lower bounds (read-only view)")
    ub = property(lambda self: self._fields().ub, doc="(n,) upper bounds (read-only view)")

    def __getstate__(self) -> tuple[np.ndarray, AllocationContext | None]:
        return self.data, self.context

    def __setstate__(self, state: tuple[np.ndarray, AllocationContext | None]) -> None:
        data, context = state
        data = np.array(data, dtype=np.float64)
        self._own(data, layout.layout(int(data[0]), int(data[1])))
        self.context = context
        self._H = None
        self._f = None

    @classmethod
    def from_packed(cls, data: Any, m: int, n: int,
                    context: AllocationContext | None = None) -> AllocationProblem:
        """A problem from an already packed buffer (``layout.py``; a compiled caller builds it).

        The buffer is copied (the problem owns a read-only copy: the caller may keep writing
        its own), not re-packed; the compiled check runs once and its diagonal flags are
        written into the copy's header. Bad data raise the same :class:`AllocationError`
        messages as the constructor.
        """
        m, n = int(m), int(n)
        if m < 1 or n < 1:
            raise AllocationError(f"B: must have at least one row and one column, got ({m}, {n})")
        lay = layout.layout(m, n)
        if type(data) is not np.ndarray or data.dtype != np.float64:
            data = _to_float("data", data)
        if data.shape != (lay.size,):
            raise AllocationError(f"data: expected a packed buffer of shape ({lay.size},) for "
                                  f"m = {m}, n = {n}, got {data.shape}")
        if data[0] != m or data[1] != n:
            raise AllocationError(f"data: header says ({data[0]:g}, {data[1]:g}), expected ({m}, {n})")
        if context is not None and not isinstance(context, AllocationContext):
            raise AllocationError("context: must be an AllocationContext or None")
        data = data.copy()
        _validate(data, lay)
        self = cls.__new__(cls)
        self._own(data, lay)
        self.context = context
        self._H = None
        self._f = None
        return self

    @property
    def m(self) -> int:
        return self._lay.m

    @property
    def n(self) -> int:
        return self._lay.n

    def _form(self) -> None:
        # the compiled kernel the in-house allocators use (about 10x cheaper than numpy's
        # three products here); exactly symmetric for a diagonal Wv, symmetrised otherwise
        n = self._lay.n
        H = np.empty((n, n))
        f = np.empty(n)
        form_hf(self.data, H, f)
        if self.data[layout.WV_DIAG] == 0.0:
            H = np.ascontiguousarray(0.5 * (H + H.T))
        self._H, self._f = H, f

    @property
    def H(self) -> np.ndarray:
        """Hessian ``B' Wv B + Wu`` (positive definite)."""
        if self._H is None:
            self._form()
        return self._H

    @property
    def f(self) -> np.ndarray:
        """Linear term ``B' Wv v + Wu ud`` (cost is ``1/2 u'Hu - f'u + const``)."""
        if self._f is None:
            self._form()
        return self._f

    def objective(self, u: np.ndarray) -> float:
        """Eq 91 (generalised): ``1/2 |Bu-v|^2_Wv + 1/2 |u-ud|^2_Wu``."""
        r = self.B @ u - self.v
        e = u - self.ud
        return 0.5 * float(r @ self.Wv @ r) + 0.5 * float(e @ self.Wu @ e)

    def with_bounds(self, lb: np.ndarray, ub: np.ndarray) -> AllocationProblem:
        """Same problem with other bounds (validated)."""
        return AllocationProblem(self.B, self.v, self.Wv, self.Wu, lb, ub, self.ud, self.context)

    def __repr__(self) -> str:
        return f"AllocationProblem(m={self.m}, n={self.n})"


@dataclass(slots=True)
class AllocationResult:
    """What an allocator returns.

    ``iterations`` means what the method's literature means by it (each allocator documents
    it); ``flops`` is its floating-point operation count, ``flops_exact`` says whether that was
    counted as it ran (True) or estimated from a model (False); ``solve_ns`` is the wall time
    of the solve in nanoseconds (``Allocator._solve``, Python included); ``compute_ns`` the
    allocator's own compute time: for the in-house kernels the time of the compiled kernel
    itself (its cycle counter, converted), for an external solver the solve time it reports
    (OSQP, Clarabel, ProxQP, PIQP, DAQP), -1 where there is none; ``extras`` holds
    allocator-specific details (residuals, the reason for a failure, dual values).
    """

    u: np.ndarray
    status: Status
    iterations: int = 0
    flops: int = 0
    flops_exact: bool = True
    solve_ns: int = 0
    extras: dict[str, Any] = field(default_factory=dict)
    compute_ns: int = -1

    @property
    def ok(self) -> bool:
        return self.status is Status.OPTIMAL
