"""``osqp``: OSQP 1.x (ADMM, sparse KKT with QDLDL), set up once and updated every call.

Formulation: ``min 1/2 u'Hu + q'u, l <= Au <= u`` with ``P = triu(H)`` (dense pattern, all
n(n+1)/2 entries stored so ``update(Px=...)`` never changes the structure), ``q = -f``,
``A = I`` (the box), ``l = lb``, ``u = ub``.

Set-up once (first call, or when ``n`` changes); every later call ``update(Px, q, l, u)``
(``Px`` forces a refactorisation of the 8x8 KKT matrix: cheap at this size) then ``solve``,
all in one compiled call through OSQP's C API (:mod:`allocators.osqp_capi`; the pybind11
wrappers serve another OSQP build, with the same answers).

Settings, and why:

- ``eps_abs = eps_rel = 1e-9``: the defaults (1e-3) leave errors up to 2.5e-2 against a
  bound of 0.1 and bound violations of 3e-4 (SPEC hazards). The certificate decides
  ``optimal``, but OSQP's tolerance must keep the raw bound violation inside the
  certificate's 1e-7 x max(1, width): at 1e-8 (20 % fewer iterations) the hybrid car's
  split-mu braking failed 208 of 4001 calls on it (1.2e-7), at 1e-9 none
  (``tests/test_osqp_capi.py``);
- ``polishing = False``: OSQP's own polish (guess the active set, solve the reduced KKT
  system) is replaced by the certificate's (:mod:`allocators.verify`), which does the same
  from the unscaled answer and runs for every backend; OSQP's polish also prints (below);
- ``check_termination = 1``: OSQP checks convergence every 25 iterations by default, so a
  solve that has converged runs up to 24 iterations too many and iteration counts come in
  steps of 25; at n = 4 the check is cheaper than an iteration;
- ``warm_starting = True``: the previous primal and dual solution start the next ADMM run
  (the closed-loop sequence drifts slowly); ``reset()`` forgets it;
- ``scaling = 0``: :mod:`allocators.scaling` has already equilibrated the problem (unit
  diagonal of ``Hs``, box in [-1, 1]); OSQP's Ruiz scaling on top changes the iteration
  counts little (j-turn 20.5 both, hybrid sine dwell 72 instead of 67, split-mu braking
  179 both: mean per call), and with it every ``update_data_mat`` unscales,
  re-runs Ruiz and rescales (2.5 of its 2.8 us per call, OSQP's own ``update_time``);
- ``max_iter = 4000``, ``adaptive_rho = True`` (OSQP's default), ``verbose = False``.

Output: OSQP's C code prints "Polishing not needed - no active set detected at optimal
point" even with ``verbose = False`` whenever polishing is on (SPEC hazards). With polishing
off (above) nothing is printed, so nothing is silenced: no swap of ``sys.stdout`` or file
descriptor 1 around a solve (that was not safe beside the compiled loop's metrics thread or
the MIL threads). ``quiet`` is kept for compatibility and does nothing.

Iterations: ADMM iterations from ``info.iter`` (polish is not counted).
Flops (estimate, ``flops_exact=False``): ``flops.qp_estimate(n, n, iter, "solve",
setup="kkt")``: one LDL' of the (2n)x(2n) KKT system plus per ADMM iteration two triangular
solves and the products with A and P; polish adds about one more factorisation (included).
Status: never trusted, see :mod:`allocators.verify`.
"""

from __future__ import annotations

import ctypes
import os
import sys

import numpy as np
import osqp
import scipy.sparse as sp

from . import osqp_capi
from .base import Allocator
from .flops import cholesky_flops
from .problem import AllocationProblem, AllocationResult, Status
from .registry import register
from .scaling import Scaler
from .verify import DEFAULT_TOL, GAP_TOL, FlopModel, finish, finish_scaled, ns_of, scaled_result

SETTINGS = dict(
    eps_abs=1e-9,
    eps_rel=1e-9,
    scaling=0,
    polishing=False,
    check_termination=1,
    warm_starting=True,
    max_iter=4000,
    verbose=False,
)

_SOLVED = osqp.SolverStatus.OSQP_SOLVED
_MAX_ITER = osqp.SolverStatus.OSQP_MAX_ITER_REACHED
_MAX_ITER_VAL = int(osqp.ext_builtin.OSQP_MAX_ITER_REACHED)
_NR = osqp_capi.N_RES


_LIBC = ctypes.CDLL(None)


class _NullWriter:
    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass


_NULL_WRITER = _NullWriter()


class _StdoutSilencer:
    """Silence OSQP's messages for the duration of a ``with`` block.

    OSQP's Python build prints through ``PySys_WriteStdout`` (that is, ``sys.stdout``), so
    swapping ``sys.stdout`` for a null writer is enough and costs well under a microsecond.
    """

    def __enter__(self) -> None:
        self._saved = sys.stdout
        sys.stdout = _NULL_WRITER

    def __exit__(self, *exc: object) -> None:
        sys.stdout = self._saved


class _Fd1Silencer:
    """Redirect the C-level stdout (fd 1) to /dev/null for the duration of a ``with`` block.

    For C code that ``printf``s (HiGHS's banner). C's ``stdout`` is fully buffered when fd 1
    is a pipe or a file, so the C buffer is flushed (``fflush(NULL)``) before fd 1 is
    restored; otherwise the text would surface later, on the restored descriptor.
    ``sys.stdout`` is swapped too (for code printing through Python).
    """

    def __init__(self) -> None:
        self._null = os.open(os.devnull, os.O_WRONLY)

    def __enter__(self) -> None:
        sys.stdout.flush()
        _LIBC.fflush(None)
        self._py = sys.stdout
        sys.stdout = _NULL_WRITER
        self._saved = os.dup(1)
        os.dup2(self._null, 1)

    def __exit__(self, *exc: object) -> None:
        _LIBC.fflush(None)
        os.dup2(self._saved, 1)
        os.close(self._saved)
        sys.stdout = self._py


def triu_pattern(n: int) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """A CSC upper triangle with every entry stored, and the (row, col) of its data order."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    P = sp.csc_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
    return P, r, c


@register("osqp")
class Osqp(Allocator):
    """OSQP 1.x ADMM, set up once, updated each call, eps 1e-9, certified (polished by the certificate)."""

    finite_by_construction = True  # verify.finish returns a finite u
    description = "OSQP 1.x ADMM (eps 1e-9, check every iteration), C API, warm start, scaled"
    exact = True
    bound_tol = 0.0
    solution_tol = 1e-7
    #: call OSQP through its C API from compiled code (allocators/osqp_capi.py); False, or a
    #: build whose layout is not OSQP 1.0's, uses the pybind11 wrappers (same answers)
    c_api = True

    def __init__(self, quiet: bool = True, warm_start: bool = True, **settings: float) -> None:
        super().__init__()
        self._flops = FlopModel()
        self.settings = {**SETTINGS, **settings, "warm_starting": bool(warm_start)}
        self.quiet = bool(quiet)  # nothing prints with polishing off (module docstring)
        self._solver: osqp.OSQP | None = None
        self._cs: osqp_capi.CSolver | None = None
        self._dshape: tuple[float, float] = (0.0, 0.0)
        self._n = -1
        self._setups = 0  # set-ups so far (_solve: was a call solved warm?)
        self._scaler = Scaler()

    def reset(self) -> None:
        if self._cs is not None:
            self._cs.close()
        self._cs = None
        self._solver = None
        self._n = -1
        self._dshape = (0.0, 0.0)

    def _setup(self, p: AllocationProblem) -> None:
        n = p.n
        sc = self._scaler
        P, r, c = triu_pattern(n)
        self._r, self._c = r, c
        P.data[:] = sc.Hs[r, c]
        self._polish_flops = cholesky_flops(2 * n)
        self._n = n
        self._setups += 1
        self._updates = False  # the first solve uses the set-up data
        lib = osqp_capi.load() if self.c_api else None
        if lib is not None:
            if not (np.array_equal(r, P.indices) and np.array_equal(c, np.repeat(
                    np.arange(n), np.diff(P.indptr)))):  # the kernel writes P in this order
                raise RuntimeError("osqp: the upper triangle's CSC order is not column-major")
            self._cs = osqp_capi.CSolver(lib, P.indptr, P.indices, P.data, sc.mfs, sc.lbs,
                                         sc.ubs, self.settings)
            return
        s = osqp.OSQP()
        s.setup(P, sc.mfs, sp.identity(n, format="csc"), sc.lbs, sc.ubs, **self.settings)
        self._solver = s
        self._inf = float(s.constant("OSQP_INFTY"))

    def _solve(self, p: AllocationProblem, called: np.ndarray | None = None) -> AllocationResult:
        """One call; a warm-started solve that is not certified is solved again, once, from a
        fresh set-up (OSQP keeps its iterates and its adapted rho between solves: after
        unrelated problems they can stall it at its iteration cap where a fresh solver
        converges; tests/test_osqp_cold_retry.py). Both solves' iterations, flops and solve
        times are counted; ``extras["cold_retry"]`` is the warm solve's status.
        ``called``: the answer of an ``osqp_call`` a compiled caller already made on this
        instance's arrays for ``p`` (:meth:`allocate_after_call`)."""
        setups = self._setups
        existed = self._cs is not None or self._solver is not None
        r = self._solve_once(p, called)
        if r.status is Status.OPTIMAL or not existed or self._setups != setups or \
                not self.settings.get("warm_starting"):
            return r  # certified, or this call was already solved from a fresh set-up
        first = r
        self.reset()
        r = self._solve_once(p)
        r.iterations += first.iterations
        r.flops += first.flops
        if r.compute_ns >= 0 and first.compute_ns >= 0:
            r.compute_ns += first.compute_ns
        r.extras["cold_retry"] = first.status.value
        return r

    def allocate_after_call(self, p: AllocationProblem, out: np.ndarray) -> AllocationResult:
        """What :meth:`allocate` returns for ``p`` when a compiled caller (the closed loop's
        compiled driver, experiments/sim/compiled_loop.py) has already made this call's
        ``osqp_call`` on :meth:`compiled_state`'s arrays, into ``out``: the answer read and
        judged, the cold retry and the reset after a failure exactly as :meth:`allocate`
        would have done them (the same C calls in the same order: the same numbers)."""
        return self._allocate_with(p, (out,))

    def compiled_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """``(scaler buffer, work, addrs, figures)`` for a compiled caller of ``osqp_call``,
        with figures = [m, n, base flops, flops per iteration] of the set-up; None before a
        set-up through the C API (after a reset, or on the pybind11 path). The arrays are
        this set-up's: a new set-up makes new ones."""
        cs = self._cs
        if cs is None:
            return None
        figs = np.array([self._dshape[0], self._dshape[1], float(self._fl0), float(self._fl1)])
        return self._scaler.buf, cs.work, cs.addrs, figs

    def _solve_once(self, p: AllocationProblem, called: np.ndarray | None = None) -> AllocationResult:
        cs = self._cs
        data = p.data
        if called is not None:  # the compiled caller made the call on our arrays
            return self._read(p, called)
        if cs is None or self._dshape != (data[0], data[1]):
            if not self.c_api or osqp_capi.load() is None:
                return self._solve_pybind(p)
            if not self._scaler(p):
                return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
            self.reset()
            self._setup(p)
            cs = self._cs
            self._dshape = (data[0], data[1])
            fm = self._flops
            fm(p.n, p.n, 0, "solve", setup="kkt")
            self._fl0, self._fl1 = fm.base + self._polish_flops, fm.per_iter
        # one compiled call: scale, update, solve, unscale, certify (allocators/osqp_capi.py)
        out = np.empty(2 * self._n)
        osqp_capi.osqp_call(data, self._scaler.buf, cs.work, cs.addrs, out, GAP_TOL)
        return self._read(p, out)

    def _read(self, p: AllocationProblem, out: np.ndarray) -> AllocationResult:
        """The result of the ``osqp_call`` that wrote ``out`` and the work figures
        (:func:`allocators.osqp_capi.certified_fast` is the common case's test)."""
        cs = self._cs
        code, bv, gap, width, cert_it, sv, it, t, polish, err, _ = cs.work[:_NR].tolist()
        it = int(it)
        fl = self._fl0 + it * self._fl1 if it > 0 else self._fl0
        if osqp_capi.certified_fast(cs.work, DEFAULT_TOL):
            # the common case, in as few Python steps as possible (scaled_result's first branch)
            r = AllocationResult(out[:self._n], Status.OPTIMAL, it, fl, False, 0,
                                 {"polish_status": int(polish),
                                  "solver_status": cs.status_text(int(sv)),
                                  "raw_bound_violation": bv, "certified_gap": gap})
        elif code == osqp_capi.BAD_H:
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        else:
            status = cs.status_text(int(sv)) if err == 0.0 else f"C API error {int(err)}"
            r = scaled_result(p, out, int(code), bv, gap, width, int(cert_it), status, it, fl,
                              DEFAULT_TOL, int(sv) == _MAX_ITER_VAL,
                              {"polish_status": int(polish)}, GAP_TOL)
        r.compute_ns = int(t * 1e9) if 0.0 <= t < 1e6 else -1  # OSQP's own solve time (ns_of)
        return r

    def _solve_pybind(self, p: AllocationProblem) -> AllocationResult:
        """The same call through the pybind11 wrappers (when :mod:`allocators.osqp_capi`
        cannot be used: another OSQP build)."""
        sc = self._scaler
        if not sc(p):
            return finish(p, None, False, "H has a non-positive diagonal", 0, 0)
        if self._solver is None or self._n != p.n:
            self.reset()
            self._setup(p)
        # the compiled solver object itself (osqp.OSQP's update/solve wrappers rebuild a
        # namespace of every info field and a derivative cache on each call: about 40 us of
        # the 115 us a closed-loop call took); the same update and solve calls they make
        ext = self._solver._solver
        if self._updates:
            ext.update_data_vec(q=sc.mfs, l=np.maximum(sc.lbs, -self._inf),
                                u=np.minimum(sc.ubs, self._inf))
            ext.update_data_mat(P_x=sc.Hs[self._r, self._c], P_i=None, A_x=None, A_i=None)
        self._updates = True
        ext.solve()
        info = ext.info
        x = np.array(ext.solution.x)
        it = int(info.iter)
        n = p.n
        fl = self._flops(n, n, it, "solve", setup="kkt", extra=self._polish_flops)
        out = finish_scaled(p, sc, x, info.status_val == _SOLVED, str(info.status), it, fl,
                            tol=DEFAULT_TOL, max_iter_hit=info.status_val == _MAX_ITER,
                            extras={"polish_status": int(info.status_polish)})
        out.compute_ns = ns_of(info.solve_time)  # OSQP's own solve time [s] (polish included)
        return out
