"""Compiling the embedded C allocators into shared libraries on first use, cached by content.

One library per kernel (``KERNELS``: the active set, the projected Newton), problem size
(m, n) and precision, compiled with the system C compiler (``$CC``, default ``cc``) as
``cc -std=c99 -O2 -ffp-contract=off -shared -fPIC`` into a cache directory:
``$ALLOC_BENCH_C_CACHE``, else ``$XDG_CACHE_HOME/alloc-bench/c``, else ``~/.cache/alloc-bench/c``
(never inside the package). Its file name is a hash of the C
sources, the size, the precision, the flags and the compiler (path and ``--version``), so a
changed source or compiler builds afresh. Compilation goes to a temporary file in the same
directory that is renamed into place: concurrent threads and processes never load a half
written library. ``-ffp-contract=off`` keeps ``a*b + c`` unfused, so the double build rounds
as the numba kernel does.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

C_DIR = Path(__file__).resolve().parent
SOURCES = ("ab_active_set.h", "ab_active_set.c")  # the active set's (the default kernel)
_VP = ctypes.c_void_p
#: kernel -> (sources: header, C file; packed entry point and its ctypes argtypes; config entry)
KERNELS: dict[str, tuple[tuple[str, str], str, tuple, str]] = {
    "active_set": (SOURCES, "ab_solve_packed", (_VP, _VP, _VP, ctypes.c_int, _VP), "ab_config"),
    "fixed_point_newton": (("ab_fixed_point_newton.h", "ab_fixed_point_newton.c"),
                           "ab_fpn_solve_packed",
                           (_VP, _VP, ctypes.c_double, ctypes.c_double, ctypes.c_int, _VP),
                           "ab_fpn_config"),
}
CACHE_ENV = "ALLOC_BENCH_C_CACHE"
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off")
REALS = {"double": "", "float": "-DAB_FLOAT"}
MAX_SIZE = 64  # the header's own limit on AB_M and AB_N

_lock = threading.Lock()
_loaded: dict[tuple[int, int, str, str], ctypes.CDLL] = {}


class BuildError(RuntimeError):
    """The C compiler is missing or failed (the message names the command)."""


def compiler_command() -> list[str]:
    """``$CC`` split into words (default ``cc``)."""
    return shlex.split(os.environ.get("CC", "cc")) or ["cc"]


def compiler() -> str | None:
    """Full path of the C compiler, or None when there is none on PATH."""
    return shutil.which(compiler_command()[0])


def cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "alloc-bench" / "c"


@functools.lru_cache(maxsize=8)
def _compiler_id(path: str) -> str:
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
        return out.stdout.splitlines()[0] if out.stdout else path
    except (OSError, subprocess.SubprocessError):
        return path


def check_size(m: int, n: int) -> None:
    for label, k in (("m", m), ("n", n)):
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= MAX_SIZE:
            raise ValueError(f"{label} = {k!r}: must be an integer from 1 to {MAX_SIZE}")


def _sources(kernel: str) -> tuple[str, str]:
    if kernel not in KERNELS:
        raise ValueError(f"kernel = {kernel!r}: expected one of {', '.join(KERNELS)}")
    return KERNELS[kernel][0]


def library_path(m: int, n: int, real: str = "double", kernel: str = "active_set") -> Path:
    """Where the library for (m, n, real) of ``kernel`` is (or will be) cached."""
    check_size(m, n)
    if real not in REALS:
        raise ValueError(f"real = {real!r}: expected one of {', '.join(REALS)}")
    sources = _sources(kernel)
    cc = compiler()
    h = hashlib.sha256()
    for name in sources:
        h.update((C_DIR / name).read_bytes())
    cmd = compiler_command()
    h.update(repr((m, n, real, CFLAGS, cmd[1:], cc, _compiler_id(cc) if cc else None)).encode())
    stem = sources[1].removesuffix(".c")
    return cache_dir() / f"{stem}_{m}x{n}_{real}_{h.hexdigest()[:16]}.so"


def build(m: int, n: int, real: str = "double", kernel: str = "active_set") -> Path:
    """Compile (if not cached) and return the library's path. Raises :class:`BuildError`."""
    out = library_path(m, n, real, kernel)
    if out.exists():
        return out
    cc = compiler()
    if cc is None:
        raise BuildError(f"no C compiler: {compiler_command()[0]!r} not found on PATH (set $CC)")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=out.stem + ".", suffix=".tmp")
    os.close(fd)
    cmd = [cc, *compiler_command()[1:], *CFLAGS, "-shared", "-fPIC", f"-DAB_M={m}", f"-DAB_N={n}"]
    if REALS[real]:
        cmd.append(REALS[real])
    cmd += [str(C_DIR / _sources(kernel)[1]), "-o", tmp, "-lm"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if res.returncode != 0:
            first = (res.stderr.strip().splitlines() or ["(no message)"])[0]
            raise BuildError(f"C build failed ({' '.join(cmd)}): {first}")
        os.replace(tmp, out)  # atomic: a concurrent loader sees the old state or the whole file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def load(m: int, n: int, real: str = "double", kernel: str = "active_set") -> ctypes.CDLL:
    """The loaded library for (m, n, real) of ``kernel``, built on first use (thread-safe, one
    per process); its packed entry point has its ctypes signature set."""
    key = (m, n, real, kernel)
    lib = _loaded.get(key)
    if lib is not None:
        return lib
    with _lock:
        lib = _loaded.get(key)
        if lib is None:
            _, entry, argtypes, config = KERNELS[kernel]
            lib = ctypes.CDLL(str(build(m, n, real, kernel)))
            f = getattr(lib, entry)
            f.argtypes = argtypes
            f.restype = ctypes.c_int
            cm, cn = ctypes.c_int(), ctypes.c_int()
            size = getattr(lib, config)(ctypes.byref(cm), ctypes.byref(cn))
            if (cm.value, cn.value, size) != (m, n, 8 if real == "double" else 4):
                raise BuildError(f"library {build(m, n, real, kernel)} is built for {cm.value}x{cn.value}")
            _loaded[key] = lib
    return lib
