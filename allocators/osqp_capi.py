"""OSQP 1.x's C API, called from compiled code (issue 14: the ``osqp`` backend's speed).

The ``osqp`` Python package ships its C library inside its pybind11 extension, whose
``osqp_*`` functions are exported. Through pybind11 one closed-loop call cost about 35 us
(``update_data_vec`` 10 us, ``update_data_mat`` 14 us, the solution copy 4 us, the info
namespace) around OSQP's own 10-12 us solve. Here the solver is set up with ``ctypes`` and
each call is one compiled function (:func:`osqp_call`): scale the problem, write P's values
(the pattern is fixed: the full upper triangle), update ``q, l, u`` and P, solve, read the
answer and the info straight from OSQP's memory, unscale and certify. The same C functions
are called in the same order with the same data as through pybind11, so the answers are the
same to the bit (``tests/test_backends.py``).

The struct layouts below are OSQP 1.0's ``osqp_api_types.h`` (``OSQPInt`` = int,
``OSQPFloat`` = double: the extension's ``OSQP_USE_LONG`` / ``OSQP_USE_FLOAT`` are 0). They are
checked when the library is loaded: the integer and float sizes, and every default setting
that ``osqp_set_default_settings`` writes into our struct against what it writes into the
extension's own ``OSQPSettings`` (a field out of place changes a value). Any mismatch (another
OSQP build) disables this path and :mod:`allocators.osqp_` uses the pybind11 calls.
"""

from __future__ import annotations

import ctypes
from ctypes import POINTER, Structure, byref, c_char, c_double, c_int, c_void_p

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .scaling import scale_packed
from .verify import CERTIFIED, certify_scaled

# ----------------------------------------------------------------------------------------------
# OSQP 1.0 structs (include/public/osqp_api_types.h)


class CscMatrix(Structure):
    _fields_ = [("m", c_int), ("n", c_int), ("p", POINTER(c_int)), ("i", POINTER(c_int)),
                ("x", POINTER(c_double)), ("nzmax", c_int), ("nz", c_int), ("owned", c_int)]


class Settings(Structure):
    _fields_ = [
        ("device", c_int), ("linsys_solver", c_int), ("allocate_solution", c_int),
        ("verbose", c_int), ("profiler_level", c_int), ("warm_starting", c_int),
        ("scaling", c_int), ("polishing", c_int),
        ("rho", c_double), ("rho_is_vec", c_int), ("sigma", c_double), ("alpha", c_double),
        ("cg_max_iter", c_int), ("cg_tol_reduction", c_int), ("cg_tol_fraction", c_double),
        ("cg_precond", c_int),
        ("adaptive_rho", c_int), ("adaptive_rho_interval", c_int),
        ("adaptive_rho_fraction", c_double), ("adaptive_rho_tolerance", c_double),
        ("max_iter", c_int), ("eps_abs", c_double), ("eps_rel", c_double),
        ("eps_prim_inf", c_double), ("eps_dual_inf", c_double),
        ("scaled_termination", c_int), ("check_termination", c_int), ("check_dualgap", c_int),
        ("time_limit", c_double), ("delta", c_double), ("polish_refine_iter", c_int),
    ]


class Info(Structure):
    _fields_ = [
        ("status", c_char * 32), ("status_val", c_int), ("status_polish", c_int),
        ("obj_val", c_double), ("dual_obj_val", c_double), ("prim_res", c_double),
        ("dual_res", c_double), ("duality_gap", c_double),
        ("iter", c_int), ("rho_updates", c_int), ("rho_estimate", c_double),
        ("setup_time", c_double), ("solve_time", c_double), ("update_time", c_double),
        ("polish_time", c_double), ("run_time", c_double),
        ("primdual_int", c_double), ("rel_kkt_error", c_double),
    ]


class Solution(Structure):
    _fields_ = [("x", POINTER(c_double)), ("y", POINTER(c_double)),
                ("prim_inf_cert", POINTER(c_double)), ("dual_inf_cert", POINTER(c_double))]


class Solver(Structure):
    _fields_ = [("settings", POINTER(Settings)), ("solution", POINTER(Solution)),
                ("info", POINTER(Info)), ("work", c_void_p)]


# ----------------------------------------------------------------------------------------------
# calls through a function address (a run-time argument, so the kernel caches)

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_PTR = ir.IntType(8).as_pointer()


def _ccall(builder, fptr, argtys, args):
    fnty = ir.FunctionType(_I32, argtys)
    fn = builder.inttoptr(fptr, fnty.as_pointer())
    return builder.sext(builder.call(fn, args), _I64)


@intrinsic
def call_p(typingctx, fptr, p0):
    """``int f(void*)`` at address ``fptr`` (int64 addresses)."""
    sig = types.int64(types.int64, types.int64)

    def codegen(context, builder, signature, args):
        return _ccall(builder, args[0], [_PTR], [builder.inttoptr(args[1], _PTR)])

    return sig, codegen


@intrinsic
def call_pppp(typingctx, fptr, p0, p1, p2, p3):
    """``int f(void*, void*, void*, void*)`` at address ``fptr``."""
    sig = types.int64(types.int64, types.int64, types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        return _ccall(builder, args[0], [_PTR] * 4,
                      [builder.inttoptr(a, _PTR) for a in args[1:]])

    return sig, codegen


@intrinsic
def call_pppipi(typingctx, fptr, p0, p1, p2, i3, p4, p5, i6):
    """``int f(void*, void*, void*, int, void*, void*, int)`` at address ``fptr``
    (``osqp_update_data_mat``)."""
    sig = types.int64(types.int64, types.int64, types.int64, types.int64, types.int64,
                      types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        a = args[1:]
        vals = [builder.inttoptr(a[0], _PTR), builder.inttoptr(a[1], _PTR),
                builder.inttoptr(a[2], _PTR), builder.trunc(a[3], _I32),
                builder.inttoptr(a[4], _PTR), builder.inttoptr(a[5], _PTR),
                builder.trunc(a[6], _I32)]
        return _ccall(builder, args[0], [_PTR, _PTR, _PTR, _I32, _PTR, _PTR, _I32], vals)

    return sig, codegen


@intrinsic
def load_i32(typingctx, addr):
    """The C ``int`` at address ``addr``."""
    sig = types.int64(types.int64)

    def codegen(context, builder, signature, args):
        ptr = builder.inttoptr(args[0], _I32.as_pointer())
        return builder.sext(builder.load(ptr), _I64)

    return sig, codegen


@intrinsic
def load_f64(typingctx, addr):
    """The C ``double`` at address ``addr``."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))

    return sig, codegen


# addrs (int64): [solver, osqp_update_data_vec, osqp_update_data_mat, osqp_solve, the
# solver's OSQPInfo, its solution's x, update flag (0: the first solve after set-up)]
A_SOLVER, A_VEC, A_MAT, A_SOLVE, A_INFO, A_X, A_UPDATE = range(7)
N_ADDRS = 7
# work (float64): [res (R_*), Px, q, l, u, x] with
# res: [code, raw bound violation, gap, width, certificate iterations, status_val,
#       iterations, solve time [s], polish status, C error code, OSQP's infinity]
R_CODE, R_BV, R_GAP, R_WIDTH, R_CERT_IT, R_STATUS, R_ITER, R_TIME, R_POLISH, R_ERR, R_INF = \
    range(11)
N_RES = 11
#: ``R_CODE`` when H has a non-positive diagonal (nothing solved)
BAD_H = -1
_STATUS_VAL = Info.status_val.offset
_STATUS_POLISH = Info.status_polish.offset
_ITER = Info.iter.offset
_SOLVE_TIME = Info.solve_time.offset


def work_size(n: int) -> int:
    return N_RES + n * (n + 1) // 2 + 4 * n


@njit(cache=True)
def certified_fast(work, tol):
    """Whether the last :func:`osqp_call` ended in the common case: certified, no C error,
    and OSQP's own answer inside the bounds to ``tol`` x max(1, width) (``verify.scaled_result``'s
    first branch). The one statement of the test, for the Python reader and the compiled driver."""
    w = work[R_WIDTH]
    return (work[R_CODE] == CERTIFIED and work[R_ERR] == 0.0
            and work[R_BV] <= tol * (w if w > 1.0 else 1.0))


@njit(cache=True, error_model="numpy")
def osqp_call(data, buf, work, addrs, out, gap_tol):
    """One ``osqp`` call: scale ``data`` into ``buf`` (:func:`allocators.scaling.scale_packed`),
    write P's values (the full upper triangle, column by column: the set-up's CSC order) and
    ``q = -fs``, ``l``, ``u`` (clipped to OSQP's infinity) into ``work``, hand them to OSQP
    (``osqp_update_data_vec``, then ``osqp_update_data_mat``: the pybind11 path's order)
    unless this is the first solve after set-up, solve, copy OSQP's answer, and unscale and
    certify it into ``out`` = [u, KKT point] (:func:`allocators.verify.certify_scaled`).
    Writes the figures into ``work[:N_RES]`` (``R_*``)."""
    n = int(data[1])
    if not scale_packed(data, buf):
        work[R_CODE] = BAD_H
        return
    nn = n * n
    nnz = n * (n + 1) // 2
    k = N_RES
    for j in range(n):
        for i in range(j + 1):
            work[k] = buf[i * n + j]
            k += 1
    inf = work[R_INF]
    q0 = N_RES + nnz
    for i in range(n):
        work[q0 + i] = buf[nn + n + i]  # -fs
        work[q0 + n + i] = max(buf[nn + 2 * n + i], -inf)
        work[q0 + 2 * n + i] = min(buf[nn + 3 * n + i], inf)
    err = 0
    solver = addrs[A_SOLVER]
    if addrs[A_UPDATE] != 0:
        p = np.int64(work.ctypes.data)
        err = call_pppp(addrs[A_VEC], solver, p + 8 * q0, p + 8 * (q0 + n), p + 8 * (q0 + 2 * n))
        if err == 0:
            err = call_pppipi(addrs[A_MAT], solver, p + 8 * N_RES, 0, nnz, 0, 0, 0)
    if err == 0:
        err = call_p(addrs[A_SOLVE], solver)
    addrs[A_UPDATE] = 1
    info = addrs[A_INFO]
    work[R_ERR] = err
    work[R_STATUS] = load_i32(info + _STATUS_VAL)
    work[R_POLISH] = load_i32(info + _STATUS_POLISH)
    work[R_ITER] = load_i32(info + _ITER)
    work[R_TIME] = load_f64(info + _SOLVE_TIME)
    x = work[q0 + 3 * n:q0 + 4 * n]
    xa = addrs[A_X]
    for i in range(n):
        x[i] = load_f64(xa + 8 * i) if err == 0 else np.nan
    code, bv, gap, width, cert_it = certify_scaled(data, buf, x, out, gap_tol)
    work[R_CODE] = code
    work[R_BV] = bv
    work[R_GAP] = gap
    work[R_WIDTH] = width
    work[R_CERT_IT] = cert_it


# ----------------------------------------------------------------------------------------------
# the library


class Library:
    """The extension's OSQP functions (ctypes for set-up and clean-up, addresses for the
    kernel). :func:`load` returns None when the layout check fails."""

    def __init__(self, path: str) -> None:
        lib = ctypes.CDLL(path)
        self.setup = lib.osqp_setup
        self.setup.restype = c_int
        self.setup.argtypes = [POINTER(POINTER(Solver)), POINTER(CscMatrix), c_void_p,
                               POINTER(CscMatrix), c_void_p, c_void_p, c_int, c_int,
                               POINTER(Settings)]
        self.cleanup = lib.osqp_cleanup
        self.cleanup.restype = c_int
        self.cleanup.argtypes = [POINTER(Solver)]
        self.defaults = lib.osqp_set_default_settings
        self.defaults.restype = None
        self.defaults.argtypes = [POINTER(Settings)]
        import osqp.ext_builtin as ext

        self.infty = float(ext.OSQP_INFTY)
        self.addrs = np.array([0] + [ctypes.cast(getattr(lib, f), c_void_p).value for f in
                                     ("osqp_update_data_vec", "osqp_update_data_mat",
                                      "osqp_solve")], dtype=np.int64)

    def default_settings(self) -> Settings:
        s = Settings()
        self.defaults(byref(s))
        return s


def _layout_ok(lib: Library, ext: object) -> bool:
    if int(ext.OSQP_USE_LONG) != 0 or int(ext.OSQP_USE_FLOAT) != 0:  # type: ignore[attr-defined]
        return False
    mine = lib.default_settings()
    theirs = ext.OSQPSettings()  # type: ignore[attr-defined]
    ext.osqp_set_default_settings(theirs)  # type: ignore[attr-defined]
    names = [f for f, _ in Settings._fields_ if hasattr(theirs, f)]
    if len(names) < 25:
        return False
    for f in names:
        a, b = getattr(mine, f), getattr(theirs, f)
        try:
            b = int(b) if isinstance(a, int) else float(b)
        except (TypeError, ValueError):
            return False
        if a != b:
            return False
    return True


_LIB: list[Library | None] = []


def load() -> Library | None:
    """The library, once per process; None when this OSQP build's layout is not OSQP 1.0's."""
    if not _LIB:
        try:
            import osqp.ext_builtin as ext

            lib = Library(ext.__file__)
            _LIB.append(lib if _layout_ok(lib, ext) else None)
        except (ImportError, OSError, AttributeError):
            _LIB.append(None)
    return _LIB[0]


class CSolver:
    """One OSQP solver set up through the C API (``P`` upper triangle in CSC, ``A`` the
    identity: the box), freed on :meth:`close` or when collected. ``addrs`` and ``work`` are
    :func:`osqp_call`'s; the addresses (OSQP's info and solution) are valid while the solver
    lives. The P pattern must be the full upper triangle in column order."""

    def __init__(self, lib: Library, P_indptr: np.ndarray, P_indices: np.ndarray,  # noqa: N803
                 P_data: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                 settings: dict[str, float]) -> None:
        n = q.shape[0]
        self._lib = lib
        st = lib.default_settings()
        for k, v in settings.items():
            if not hasattr(st, k) or k.startswith("_"):
                raise ValueError(f"osqp: unknown setting {k!r}")
            setattr(st, k, type(getattr(st, k))(v))
        # the arrays OSQP reads at set-up (it copies them)
        self._keep = keep = [np.ascontiguousarray(P_indptr, dtype=np.int32),
                             np.ascontiguousarray(P_indices, dtype=np.int32),
                             np.ascontiguousarray(P_data, dtype=np.float64),
                             np.arange(n + 1, dtype=np.int32), np.arange(n, dtype=np.int32),
                             np.ones(n), np.ascontiguousarray(q, dtype=np.float64),
                             np.ascontiguousarray(lo, dtype=np.float64),
                             np.ascontiguousarray(hi, dtype=np.float64)]
        ip = POINTER(c_int)
        dp = POINTER(c_double)
        P = CscMatrix(n, n, keep[0].ctypes.data_as(ip), keep[1].ctypes.data_as(ip),
                      keep[2].ctypes.data_as(dp), keep[2].shape[0], -1, 0)
        A = CscMatrix(n, n, keep[3].ctypes.data_as(ip), keep[4].ctypes.data_as(ip),
                      keep[5].ctypes.data_as(dp), n, -1, 0)
        ptr = POINTER(Solver)()
        err = lib.setup(byref(ptr), byref(P), keep[6].ctypes.data, byref(A), keep[7].ctypes.data,
                        keep[8].ctypes.data, n, n, byref(st))
        if err != 0 or not ptr:
            if ptr:
                lib.cleanup(ptr)
            raise RuntimeError(f"osqp_setup failed (error {err})")
        self._ptr = ptr
        s = ptr.contents
        self._info = s.info.contents
        self.addrs = np.zeros(N_ADDRS, dtype=np.int64)
        self.addrs[:4] = lib.addrs
        self.addrs[A_SOLVER] = ctypes.cast(ptr, c_void_p).value
        self.addrs[A_INFO] = ctypes.addressof(self._info)
        self.addrs[A_X] = ctypes.cast(s.solution.contents.x, c_void_p).value
        self.work = np.zeros(work_size(n))
        self.work[R_INF] = lib.infty
        self._statuses: dict[int, str] = {}

    def status_text(self, val: int) -> str:
        """OSQP's status string (read from its info once per status value)."""
        s = self._statuses.get(val)
        if s is None:
            s = self._statuses[val] = self._info.status.decode()
        return s

    def close(self) -> None:
        if self._ptr:
            self.addrs[:] = 0
            self._lib.cleanup(self._ptr)
            self._ptr = POINTER(Solver)()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
