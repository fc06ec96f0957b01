"""The calling convention of the in-house compiled allocators (``kernels.solve_kernel``).

Every in-house allocator is one compiled *rule* ``rule(data, ctx, fs, is_, opts, u_out) ->
(status code, iterations, flops)``: its warm start, its solve, and its reset on failure, in
one function that both its Python ``_solve`` and a compiled caller (the closed loop) call.
The arrays (all C-contiguous, owned by the allocator instance: ``Allocator.kernel_state()``
returns the live ones):

- ``data``: the packed problem (``layout.py``), read only;
- ``ctx``: float64[3] ``[turn (-1, 0, 1), oversteer (1 / 0, -1 for None), delta [rad]]``
  (:data:`NO_CONTEXT` for allocators that do not read it);
- ``fs``: float64 state: ``fs[:n]`` the warm-start ``u`` where there is one, then workspace;
- ``is_``: int64 state: ``[cold, m, n, compute_ns, ...]`` (:data:`I_COLD` ... :data:`I_BODY`),
  then the allocator's own integers (``active_set``: working set (n), index scratch (n);
  ``wheel_select``: the number of braked wheels, then their indices);
- ``opts``: float64[:data:`N_OPTS`] options (:data:`O_MAX_ITER` ...);
- ``u_out``: float64[n], receives the answer: finite and within the bounds on every status
  (``clip(ud, lb, ub)`` on a failure).

Status codes: :data:`STATUS_OF_CODE` maps a code to its :class:`~allocators.problem.Status`,
:data:`REASON_OF_CODE` to the reason a failed result carries. A failure (code >= 2) sets
``is_[I_COLD]`` (the reset rule: the next problem is solved as if it came first).
The kernel's own compute time (its cycle counter times ``opts[O_NS_PER_TICK]``) is left in
``is_[I_NS]`` (-1 when the counter is not calibrated).
"""

from __future__ import annotations

import time
from time import perf_counter_ns
from typing import Any, ClassVar

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .base import Allocator
from .layout import field_offsets
from .problem import AllocationError, AllocationProblem, AllocationResult, Status

# --- status codes
(ST_OPTIMAL, ST_MAX_ITER, ST_PIVOT, ST_NONFINITE, ST_NO_FACE, ST_BAD_STATE, ST_BAD_PROBLEM,
 ST_ZERO_DIV) = range(8)
#: code -> Status
STATUS_OF_CODE: tuple[Status, ...] = (Status.OPTIMAL, Status.MAX_ITER, Status.FAILED,
                                      Status.FAILED, Status.FAILED, Status.FAILED, Status.FAILED,
                                      Status.FAILED)
#: code -> the reason a failed result gives ("" for the two successes)
REASON_OF_CODE: tuple[str, ...] = (
    "", "", "non-positive pivot", "non-finite solution", "no finite feasible face minimiser",
    "state arrays do not fit the problem (kernel_state(m, n) sizes them)",
    "problem outside the allocator's scope (exact: n <= 8; wheel_select: n == 4) or "
    "unknown kernel code",
    "zero divisor (ZeroDivisionError inside the kernel: L, mu or a diagonal of H is zero)")

# --- opts slots (float64)
O_MAX_ITER = 0  # max_iter; pinv_clip / cgi: the number of cascades (1 / 64)
O_WARM = 1  # 1.0: warm start from the previous call; 0.0: cold every call
O_TOL = 2  # fixed_point*: tol; fixed_point_seed: d_threshold
O_ASSIST = 3  # wheel_select: 1.0 the assist variant (two wheels)
O_BRAKE_ONLY = 4  # wheel_select: 1.0 braking only (u <= 0 on the chosen wheels)
O_NS_PER_TICK = 5  # ns per cycle-counter tick (0: do not time)
N_OPTS = 6

# --- is_ slots (int64)
I_COLD = 0  # != 0: no warm start (set by a failure and by reset_kernel)
I_M, I_N = 1, 2  # the shape the warm state belongs to (another shape starts cold)
I_NS = 3  # the kernel's own compute time of the last call [ns], -1 when not timed
I_BODY = 4  # first slot of the allocator's own integers

#: ctx of the allocators that do not read it
NO_CONTEXT = np.array([0.0, -1.0, 0.0])


@intrinsic
def _readcyclecounter(typingctx):  # type: ignore[no-untyped-def]
    """The CPU cycle counter (``rdtsc`` on x86-64): the one clock numba code can read."""
    sig = types.int64()

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])

    return sig, codegen


@njit(cache=True)
def ticks() -> int:
    """The cycle counter (compiled callers time a kernel with two of these)."""
    return _readcyclecounter()


@njit(inline="always")
def _stamp(is_, opts, t0):  # noqa: ANN001, ANN202
    k = opts[O_NS_PER_TICK]
    is_[I_NS] = int((_readcyclecounter() - t0) * k) if k > 0.0 else -1


@njit(inline="always")
def clip_ud(data, u_out):  # noqa: ANN001, ANN202
    """``u_out = clip(ud, lb, ub)``: the answer of every failure (finite whatever the buffer
    holds: a non-finite ``ud`` entry is read as 0, which a validated problem never has)."""
    m = int(data[0])
    n = int(data[1])
    ob, ov, owv, owu, oud, olb, oub, end = field_offsets(m, n)
    for i in range(n):
        x = data[oud + i]
        if not np.isfinite(x):
            x = 0.0
        u_out[i] = min(max(x, data[olb + i]), data[oub + i])


@njit(cache=True)
def reset_kernel(code, fs, is_):  # noqa: ANN001, ANN201
    """The reset rule of every in-house allocator (``code`` is for symmetry with
    ``solve_kernel``): drop the warm start, so the next problem is solved as if it came first."""
    is_[I_COLD] = 1


_NS_PER_TICK: list[float] = []


def ns_per_tick() -> float:
    """Nanoseconds per cycle-counter tick, measured once per process (about 2 ms against
    ``time.perf_counter_ns``; 0.0 when the counter does not advance: then nothing is timed)."""
    if not _NS_PER_TICK:
        c0, t0 = ticks(), time.perf_counter_ns()
        while time.perf_counter_ns() - t0 < 2_000_000:
            pass
        c1, t1 = ticks(), time.perf_counter_ns()
        _NS_PER_TICK.append((t1 - t0) / (c1 - c0) if c1 > c0 else 0.0)
    return _NS_PER_TICK[0]


def new_opts(max_iter: float = 0.0, warm: bool = False, tol: float = 0.0, assist: bool = False,
             brake_only: bool = False) -> np.ndarray:
    """An opts array (:data:`N_OPTS` slots) with the cycle counter's scale filled in."""
    o = np.zeros(N_OPTS)
    o[O_MAX_ITER], o[O_WARM], o[O_TOL] = max_iter, float(warm), tol
    o[O_ASSIST], o[O_BRAKE_ONLY], o[O_NS_PER_TICK] = float(assist), float(brake_only), ns_per_tick()
    return o


class KernelAllocator(Allocator):
    """An in-house allocator whose solve is one compiled rule (module docstring).

    A subclass sets ``kernel_code`` (``kernels.KERNEL_CODES``), ``_rule`` (its compiled rule,
    as a staticmethod), fills ``self._opts`` in ``__init__`` (after ``super().__init__()``)
    and, when it keeps state beyond ``is_[:I_BODY]``, ``_state_size``. ``_solve`` calls the
    rule on the live arrays; ``reset`` applies the reset rule to them.
    """

    kernel_code: ClassVar[int | None] = -1
    finite_by_construction = True  # the rules return clip(ud) on every failure
    uses_context: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        # opts and fs are views of one buffer (a fast path may pass it whole: one argument)
        self._buf = np.zeros(N_OPTS)
        self._buf[:] = new_opts()
        self._opts = self._buf[:N_OPTS]
        self._fs = self._buf[N_OPTS:]
        self._is = np.zeros(I_BODY, dtype=np.int64)
        self._is[I_COLD] = 1
        self._is[I_NS] = -1
        self._cap = (0, 0)
        self._call: Any = None  # the rule's entry point (rule_entry), bound on the first call
        self._plain = type(self)._solve is KernelAllocator._solve  # allocate's short path

    @staticmethod
    def _state_size(m: int, n: int) -> tuple[int, int]:
        """(float slots, int slots) of the state for an (m, n) problem."""
        return n, I_BODY

    def _fit(self, m: int, n: int) -> None:
        nf, ni = self._state_size(m, n)
        if self._fs.shape[0] < nf:
            buf = np.zeros(N_OPTS + nf)
            buf[:N_OPTS] = self._opts
            self._buf, self._opts, self._fs = buf, buf[:N_OPTS], buf[N_OPTS:]
        if self._is.shape[0] < ni:
            old = self._is
            self._is = np.zeros(ni, dtype=np.int64)
            self._is[:I_BODY] = old[:I_BODY]
            self._is[I_COLD] = 1
        self._cap = (max(self._cap[0], m), max(self._cap[1], n))
        self._n = n

    _n = 0  # the size of the answer _solve allocates (the last problem's n)

    def kernel_state(self, m: int | None = None, n: int | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The LIVE (fs, is_, opts) this allocator's ``_solve`` uses, sized for an (m, n)
        problem when given (arrays only grow: after ``kernel_state(m, n)`` the same objects
        serve every problem up to that size, in Python and in a compiled caller alike). ``opts``
        and ``fs`` are views of one buffer (``opts`` first)."""
        if m is not None and n is not None:
            self._fit(int(m), int(n))
        return self._fs, self._is, self._opts

    def reset(self) -> None:
        reset_kernel(self.kernel_code, self._fs, self._is)

    def _context(self, p: AllocationProblem) -> np.ndarray:
        return NO_CONTEXT

    def allocate(self, problem: AllocationProblem) -> AllocationResult:
        """:meth:`Allocator.allocate` in fewer steps for the allocators whose ``_solve`` is
        this class's (the others, ``exact`` and ``wheel_select``, and an instance whose
        ``_solve`` was replaced, take the base class's path):
        the same checks, rule (through its entry point, :func:`rule_entry`), timing, reset on
        failure and result, about 1.5 us less per call here (``active_set`` has its own)."""
        if not self._plain or "_solve" in self.__dict__:  # (a test may replace _solve)
            return super().allocate(problem)
        if type(problem) is not AllocationProblem and not isinstance(problem, AllocationProblem):
            raise AllocationError("problem: expected an AllocationProblem")
        if self.needs_context and problem.context is None:
            raise AllocationError(f"{self.name or type(self).__name__}: needs problem.context")
        data = problem.data
        if data.ndim != 1:  # the entry point would read a larger array header out of bounds
            raise AllocationError("problem.data: expected the packed 1-D buffer")
        call = self._call
        if call is None:
            call = self._call = rule_entry(self._rule)
        t0 = perf_counter_ns()
        u = _empty(self._n)
        try:
            ctx = self._context(problem) if self.uses_context else NO_CONTEXT
            st, it, fl = call(data, ctx, self._fs, self._is, self._opts, u)
        except AllocationError:
            raise
        except Exception:  # as Allocator.allocate: a solver's own failure is a result
            return super().allocate(problem)
        if st < 2:
            t1 = perf_counter_ns()
            r = _new(AllocationResult)  # the dataclass's fields, without its __init__ call
            r.u = u
            r.status = _OPTIMAL if st == 0 else _MAX_ITER
            r.iterations = it
            r.flops = fl
            r.flops_exact = True
            r.solve_ns = t1 - t0
            r.extras = {}
            r.compute_ns = int(self._is[I_NS])
            return r
        return self._failed(problem, u, st, it, fl, t0)

    def _failed(self, problem: AllocationProblem, u: np.ndarray, st: int, it: int, fl: int,
                t0: int) -> AllocationResult:
        """The close of :meth:`allocate` (and ``ActiveSet.allocate``) on a failure code: state
        that does not fit the problem is sized once and the call repeated; any other failure
        is the result (timed from ``t0``) and the reset rule."""
        if st == ST_BAD_STATE:  # first call, or another size: size the state, once
            m, n = problem.B.shape
            if n != self._n or m > self._cap[0] or n > self._cap[1]:
                self._fit(m, n)
                return self.allocate(problem)
        res = self._result(u, st, it, fl)
        res.solve_ns = perf_counter_ns() - t0
        self.reset()
        return res

    def _solve(self, p: AllocationProblem) -> AllocationResult:
        data = p.data
        if data.ndim != 1:  # the entry point would read a larger array header out of bounds
            raise AllocationError("problem.data: expected the packed 1-D buffer")
        u = _empty(self._n)
        ctx = self._context(p) if self.uses_context else NO_CONTEXT
        call = self._call
        if call is None:
            call = self._call = rule_entry(self._rule)
        st, it, fl = call(data, ctx, self._fs, self._is, self._opts, u)
        if st == ST_BAD_STATE:  # first call, or another size: size the state, once
            m, n = p.B.shape
            if n != self._n or m > self._cap[0] or n > self._cap[1]:
                self._fit(m, n)
                return self._solve(p)
        return self._result(u, st, it, fl)

    def _result(self, u: np.ndarray, st: int, it: int, fl: int) -> AllocationResult:
        r = _new(AllocationResult)  # the dataclass's fields, without its __init__ call
        r.u = u
        r.status = STATUS_OF_CODE[st]
        r.iterations = it
        r.flops = fl
        r.flops_exact = True
        r.solve_ns = 0  # Allocator.allocate times the call
        r.extras = {} if st < 2 else {"reason": REASON_OF_CODE[st]}
        r.compute_ns = int(self._is[I_NS])
        return r

    _rule = None  # a subclass's compiled rule (staticmethod)


_new = object.__new__
_empty = np.empty
_OPTIMAL, _MAX_ITER = Status.OPTIMAL, Status.MAX_ITER

#: the one specialisation of a rule the Python path calls: the problem's packed buffer
#: (read-only, as ``AllocationProblem`` owns it), ctx, the instance's fs, is_, opts, and a
#: fresh answer (all 1-D C-ordered)
RULE_SIG = (types.Array(types.float64, 1, "C", readonly=True), types.float64[::1],
            types.float64[::1], types.int64[::1], types.float64[::1], types.float64[::1])

_ENTRIES: dict[Any, Any] = {}


def rule_entry(rule: Any) -> Any:
    """The compiled entry point of ``rule`` (a ``kernel_abi`` rule) for :data:`RULE_SIG`,
    loaded (or compiled) once per process and rule: calling it skips numba's type dispatch
    (about 0.1-0.4 us per call here, most of it typing the read-only ``data``, which misses
    the dispatcher's fast path for writeable arrays; ``active_set.active_set_call`` does the
    same). The entry point unboxes its arguments as :data:`RULE_SIG` says without checking
    their types: :meth:`KernelAllocator._solve` passes the problem's 1-D float64 C-ordered
    buffer (it checks the rank; an itemsize other than 8 is a ``TypeError``), the instance's
    own arrays and a fresh ``np.empty(n)``; ``ctx`` is :data:`NO_CONTEXT` or a fresh
    ``context_array``."""
    e = _ENTRIES.get(rule)
    if e is None:
        e = _ENTRIES[rule] = rule.compile(RULE_SIG)
    return e
