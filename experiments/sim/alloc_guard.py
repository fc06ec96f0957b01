"""The closed loop's guard around an allocator: it trusts no result, whatever the allocator says.

:class:`AllocatorGuard` wraps the allocator a controller calls (``experiments.sim.loop`` installs it
on every run of the Python loop). Every call is checked, in this order:

1. **the call itself**: any exception the allocator raises, ``SystemExit`` and a
   ``KeyboardInterrupt`` raised by the allocator's own code included, is the allocator's
   failure, not the program's exit. A real Ctrl-C from the user still interrupts: while a run
   is under :func:`watch_user_interrupt` a SIGINT handler records that the signal arrived, and
   only a ``KeyboardInterrupt`` without that record is taken for the plugin's. (Off the main
   thread no handler can be installed; there every ``KeyboardInterrupt`` is the user's.)
2. **type and status**: an :class:`~allocators.AllocationResult` whose ``status`` is one of
   :class:`~allocators.Status`;
3. **shape**: ``u`` converts to float64 of shape ``(n,)``;
4. **finiteness**: every entry of ``u`` is finite, whatever the status (``max_iter`` too, and for
   allocators that declare ``finite_by_construction``);
5. **bounds**: a violation of ``lb <= u <= ub`` beyond :data:`BOUND_TOL` is clipped into the box
   and counted (``clipped``); the violation as returned is kept (``last_raw_viol``) so the
   logged ``alloc_viol`` shows what the allocator did, not what the guard repaired.

A failed check returns a ``failed`` result (``u`` = ``ud`` clipped into the box, the reason in
``extras["reason"]``); the controller then takes its documented fallback (``vsc.controllers``:
the previous allocation clipped into the new bounds, integrators held), counted in the
``alloc_fallback`` column. A ``failed`` or ``infeasible`` status the allocator reports itself is
counted as a failure too. The first :data:`MAX_REASONS` reasons are kept with their step.

Deadline: a call that takes longer than ``deadline_s`` (default :data:`DEFAULT_DEADLINE_S`,
50 control periods of 1 ms) is a counted deadline miss. Its result is still used when it
passes the checks: the simulated plant does not wait for the wall clock, and using a late result
keeps runs deterministic whatever the load of the machine. A run whose allocator misses the
deadline on :data:`TOO_SLOW_MISSES` calls and on more than :data:`TOO_SLOW_SHARE` of its calls
is stopped with :class:`AllocatorTooSlow` (at 1 s per call that is about 20 s, not hours).
The warm-up call a controller makes in ``reset`` (numba compilation, a solver's first set-up)
is checked but not timed against the deadline.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from numba import njit

from allocators import AllocationProblem, AllocationResult, Status
from allocators.layout import box

__all__ = [
    "BOUND_TOL",
    "DEFAULT_DEADLINE_S",
    "FAILED_SHARE_FLAG",
    "AllocatorGuard",
    "AllocatorTooSlow",
    "user_interrupted",
    "watch_user_interrupt",
]

# chosen: slips are bounded near 0.1-0.4 (vsc/allocation_step.py); 1e-6 of slip is four orders
# below any bound and above every in-house allocator's own bound_tol (1e-9), so in-house results
# are never touched (the compiled loop stays bit-identical)
BOUND_TOL = 1e-6
DEFAULT_DEADLINE_S = 0.05  # chosen: 50 control periods of 1 ms (seed Section 5.5)
TOO_SLOW_MISSES = 20  # chosen: a few GC pauses or a busy machine never add up to 20 misses
TOO_SLOW_SHARE = 0.05  # chosen: and the misses are more than 5% of the calls so far
MAX_REASONS = 5
FAILED_SHARE_FLAG = 0.01  # chosen: the summary flags a run whose allocator failed on > 1% of calls


class AllocatorTooSlow(RuntimeError):
    """The allocator misses its deadline so often that the run is stopped (one-line message)."""


# ---------------------------------------------------------------------------------------
# the user's Ctrl-C versus a plugin's KeyboardInterrupt

_sigint_seen = False


def user_interrupted() -> bool:
    """True when a real SIGINT arrived while :func:`watch_user_interrupt` was active."""
    return _sigint_seen


@contextlib.contextmanager
def watch_user_interrupt() -> Iterator[bool]:
    """Record real SIGINTs for the duration (main thread only); yields whether it could.

    The handler sets the record and then behaves as the one it replaces (Python's default
    raises ``KeyboardInterrupt``); an ignored SIGINT stays ignored.
    """
    global _sigint_seen
    if threading.current_thread() is not threading.main_thread():
        yield False
        return
    prev = signal.getsignal(signal.SIGINT)
    if prev in (signal.SIG_IGN, None):
        yield False
        return

    def handler(signum: int, frame: Any) -> None:
        global _sigint_seen
        _sigint_seen = True
        if callable(prev):
            prev(signum, frame)
        else:  # SIG_DFL: what the default action would do to a Python program
            raise KeyboardInterrupt

    _sigint_seen = False
    signal.signal(signal.SIGINT, handler)
    try:
        yield True
    finally:
        signal.signal(signal.SIGINT, prev)


# ---------------------------------------------------------------------------------------
# the guard


@njit(cache=True)
def finite_and_violation(u: np.ndarray, data: np.ndarray) -> tuple[bool, float]:
    """(every entry finite, largest bound violation against the bounds of the packed problem
    ``data``) in one pass (no temporaries, no views made on the Python side)."""
    _, _, _, lb, ub = box(data)
    viol = 0.0
    for i in range(u.shape[0]):
        x = u[i]
        if not np.isfinite(x):
            return False, 0.0
        d = max(lb[i] - x, x - ub[i])
        if d > viol:
            viol = d
    return True, viol


_STATUSES = {s.value: s for s in Status}


class AllocatorGuard:
    """Wraps ``inner`` (an :class:`~allocators.Allocator` instance); see the module docstring.

    Other attributes (``name``, ``exact``, options) are the inner allocator's. Set ``step``
    before each control step so reasons name it; it is -1 (warm-up) until then.
    """

    def __init__(self, inner: Any, deadline_s: float = DEFAULT_DEADLINE_S,
                 bound_tol: float = BOUND_TOL) -> None:
        self.inner = inner
        self.deadline_s = float(deadline_s)
        self.bound_tol = float(bound_tol)
        self.step = -1
        self.calls = 0
        self.failed = 0
        self.clipped = 0
        self.deadline_misses = 0
        self.reasons: list[dict[str, Any]] = []
        self.last_raw_viol = 0.0
        self.last_call_ns = 0  # the time of the last ``inner.allocate`` call [ns]
        self._timed_calls = 0
        self._slow_ns: list[int] = []

    def __getattr__(self, item: str) -> Any:  # name, exact, options of the inner allocator
        inner = self.__dict__.get("inner")
        if inner is None or item.startswith("__"):
            raise AttributeError(item)
        return getattr(inner, item)

    @property
    def label(self) -> str:
        if "label_" in self.__dict__:
            return self.__dict__["label_"]
        return str(getattr(self.inner, "name", "") or type(self.inner).__name__)

    # -- bookkeeping ---------------------------------------------------------------------
    def _reason(self, text: str) -> None:
        if len(self.reasons) < MAX_REASONS:
            self.reasons.append({"step": int(self.step), "reason": text[:300]})

    def _fail(self, p: AllocationProblem, reason: str) -> AllocationResult:
        self.failed += 1
        self._reason(reason)
        self.last_raw_viol = 0.0
        return AllocationResult(u=np.clip(p.ud, p.lb, p.ub), status=Status.FAILED,
                                extras={"reason": reason, "guard": True})

    def stats(self) -> dict[str, Any]:
        """Counts for ``kpis.json``: calls, failed, clipped, deadline misses, first reasons."""
        return {"allocator": self.label, "calls": self.calls, "failed": self.failed,
                "clipped": self.clipped, "deadline_misses": self.deadline_misses,
                "deadline_ms": self.deadline_s * 1e3, "reasons": list(self.reasons)}

    def warning(self) -> str | None:
        """One line for the end of the run when anything went wrong, else None."""
        if not (self.failed or self.clipped or self.deadline_misses):
            return None
        first = self.reasons[0] if self.reasons else None
        where = f"; first at step {first['step']}: {first['reason']}" if first else ""
        return (f"allocator {self.label!r}: {self.failed} of {self.calls} calls failed, "
                f"{self.clipped} clipped into the bounds, {self.deadline_misses} over the "
                f"{self.deadline_s * 1e3:g} ms deadline{where}")

    # -- the allocator interface -----------------------------------------------------------
    def reset(self) -> None:
        try:
            self.inner.reset()
        except KeyboardInterrupt:
            if user_interrupted():
                raise
            self._reason("reset() raised KeyboardInterrupt")
        except BaseException as exc:  # noqa: BLE001 - a plugin's reset is not trusted either
            if isinstance(exc, (GeneratorExit,)):
                raise
            self._reason(f"reset() raised {type(exc).__name__}: {exc}")

    def allocate(self, p: AllocationProblem) -> AllocationResult:
        return self._guarded(p, self.inner.allocate, p)

    def allocate_after_call(self, p: AllocationProblem, out: np.ndarray) -> AllocationResult:
        """The guarded result of a call a compiled caller has already made (the inner
        allocator's ``allocate_after_call``; experiments/sim/compiled_loop.py): checked and
        counted as :meth:`allocate` checks and counts a call."""
        return self._guarded(p, self.inner.allocate_after_call, p, out)

    def _guarded(self, p: AllocationProblem, call: Any, *args: Any) -> AllocationResult:
        self.calls += 1
        t0 = time.perf_counter_ns()
        try:
            res = call(*args)
        except KeyboardInterrupt as exc:
            if user_interrupted():
                raise
            return self._fail(p, f"KeyboardInterrupt raised by the allocator: {exc}")
        except SystemExit as exc:
            return self._fail(p, f"SystemExit({exc.code!r}) raised by the allocator")
        except Exception as exc:  # noqa: BLE001 - any error of the allocator is its failure
            return self._fail(p, f"{type(exc).__name__}: {exc}".splitlines()[0])
        finally:
            elapsed = time.perf_counter_ns() - t0
            self.last_call_ns = elapsed
            if self.step >= 0:
                self._timed_calls += 1
                if elapsed > self.deadline_s * 1e9:
                    self.deadline_misses += 1
                    self._slow_ns.append(elapsed)
        self._check_too_slow()
        return self._check(p, res)

    def refused(self, reason: str) -> None:
        """Count a call whose problem the controller could not even pose (AllocationError:
        a non-finite or overflowing problem from bad inputs): a failure, as the compiled
        driver's kernel reports on the same data."""
        self.calls += 1
        self.failed += 1
        self._reason(f"invalid problem: {reason}")
        self.last_raw_viol = 0.0
        self.last_call_ns = 0

    def _check_too_slow(self) -> None:
        m = self.deadline_misses
        if m >= TOO_SLOW_MISSES and m > TOO_SLOW_SHARE * self._timed_calls:
            med = float(np.median(self._slow_ns)) / 1e9
            raise AllocatorTooSlow(
                f"allocator {self.label!r} is too slow: {m} of {self._timed_calls} calls over "
                f"the {self.deadline_s * 1e3:g} ms deadline (median of those {med * 1e3:.0f} ms)"
                f"; stopped at step {self.step} (raise --alloc-deadline-ms to allow it)")

    def _check(self, p: AllocationProblem, res: Any) -> AllocationResult:
        if not isinstance(res, AllocationResult):
            return self._fail(p, f"returned {type(res).__name__}, not an AllocationResult")
        st = res.status
        status = st if isinstance(st, Status) else _STATUSES.get(st) if isinstance(st, str) else None
        if status is None:
            return self._fail(p, f"unknown status {st!r} (known: {', '.join(_STATUSES)})")
        try:
            u = np.asarray(res.u, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            return self._fail(p, f"u is not an array of numbers ({type(exc).__name__}: {exc})")
        n = p.n
        if u.shape != (n,):
            return self._fail(p, f"u has shape {u.shape}, expected ({n},)")
        finite, viol = finite_and_violation(u, p.data)
        if not finite:
            return self._fail(p, f"non-finite u (status {status.value!r})")
        self.last_raw_viol = viol
        if status in (Status.FAILED, Status.INFEASIBLE):
            self.failed += 1
            self._reason(f"status {status.value!r}: {res.extras.get('reason', 'no reason given')}"
                         if isinstance(res.extras, dict) else f"status {status.value!r}")
        if u is not res.u or status is not st:
            res.u, res.status = u, status
        if viol > self.bound_tol and status not in (Status.FAILED, Status.INFEASIBLE):
            self.clipped += 1
            self._reason(f"u outside the bounds by {viol:.3g} with status {status.value!r}: "
                         "clipped")
            res.u = np.clip(u, p.lb, p.ub)
        return res


def stats_from_log(name: str, status: np.ndarray, alloc_call_ns: np.ndarray, deadline_s: float,
                   warmup_calls: int = 1) -> tuple[dict[str, Any], str | None]:
    """The guard's counts for a run of the compiled loop (``experiments/sim/compiled_loop.py``), whose
    in-house kernels return finite, clipped results by construction: failures are the
    ``failed``/``infeasible`` statuses of the log (their reasons are not recorded there), misses
    the logged solve times over the deadline. Returns ``(stats, warning)``."""
    g = AllocatorGuard(None, deadline_s=deadline_s)
    g.__dict__["label_"] = name
    st = np.asarray(status).astype(str)
    called = st != ""
    g.calls = int(np.count_nonzero(called)) + warmup_calls
    for k in np.flatnonzero((st == "failed") | (st == "infeasible")):
        g.step = int(k)
        g.failed += 1
        g._reason(f"status {st[k]!r} (compiled loop: the allocator's reason is not recorded)")
    ns = np.asarray(alloc_call_ns, dtype=np.float64)[called]
    g.deadline_misses = int(np.count_nonzero(ns > deadline_s * 1e9))
    return g.stats(), g.warning()
