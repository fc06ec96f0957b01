"""Where numba keeps its compiled machine code: one directory per version of our sources.

numba's on-disk cache (``@njit(cache=True)``) keys each function on its own source file only:
a kernel that compiles in a kernel of another file (``plant.vehicle`` inlines ``plant.tire``,
``allocators.active_set`` calls ``allocators.linalg``, ``vsc`` calls ``plant.tire``) keeps its
stale machine code when only that other file changes. Instead of tracking who compiles in
whom, the entry points point numba at a directory named by a hash of *all* our package
sources, before numba is imported::

    ~/.cache/alloc-bench/numba/<key>/        ($XDG_CACHE_HOME/alloc-bench/numba/<key>/)

so any edit of any ``.py`` file of ``allocators/``, ``plant/``, ``vsc/`` or ``experiments/``
starts a fresh, empty cache (one full compile, about 30 s on 2 cores) and an unchanged tree
always finds its own. When a new directory is created, all but the :data:`KEEP` most
recently used ones are deleted (never one used in the last :data:`GRACE_S` seconds: another
checkout on the same machine may be running from it).

What the key hashes (:func:`source_key`): the relative path and bytes of every ``*.py`` file
of the four packages, and the interpreter's cache tag. Not the data TOMLs: no kernel reads a
TOML-derived global (parameters reach the kernels as packed arrays at run time), so a
parameter edit needs no recompile. numba's own version is checked by numba itself (its index
records it).

Who calls :func:`configure`: the ``alloc-bench`` console script (:mod:`experiments.launcher`),
``python -m experiments`` and ``python -m experiments.cli``, ``tests/conftest.py`` and the
scripts in ``benchmarks/``. Importing a package module sets nothing: a notebook that wants
the same cache calls ``experiments.numba_cache.configure()`` before importing the toolkit (or
sets ``NUMBA_CACHE_DIR`` itself). A ``NUMBA_CACHE_DIR`` the user set always wins.

This module imports only the standard library (it must run before numba is imported).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import time
import warnings
from collections.abc import MutableMapping
from pathlib import Path

PACKAGES = ("allocators", "plant", "vsc", "experiments")  # every package with numba kernels
KEEP = 3  # chosen: the current tree plus the two before it (a branch switch back and forth)
GRACE_S = 3600.0  # chosen: a directory used within the last hour may serve a running process
ENV = "NUMBA_CACHE_DIR"
_KEY_RE = re.compile(r"^[0-9a-f]{16}$")
_ROOT = Path(__file__).resolve().parents[1]  # the folder holding the four packages


def source_key(root: str | Path | None = None) -> str:
    """16 hex digits of the SHA-256 of every ``*.py`` file (relative path and bytes) of
    :data:`PACKAGES` under ``root`` (default: this installation), with the interpreter's
    cache tag."""
    base = Path(root) if root is not None else _ROOT
    h = hashlib.sha256(f"{sys.implementation.cache_tag}\n".encode())
    for pkg in PACKAGES:
        for f in sorted((base / pkg).rglob("*.py")):
            if "__pycache__" in f.parts:
                continue
            h.update(f.relative_to(base).as_posix().encode() + b"\0")
            h.update(f.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def cache_root(environ: MutableMapping[str, str] | None = None) -> Path:
    """``$XDG_CACHE_HOME/alloc-bench/numba`` (``~/.cache/alloc-bench/numba`` by default)."""
    env = os.environ if environ is None else environ
    xdg = env.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "alloc-bench" / "numba"


def prune(root: Path, keep: int = KEEP, grace_s: float = GRACE_S, now: float | None = None) -> list[Path]:
    """Delete all but the ``keep`` most recently used key directories under ``root`` (a
    directory used within ``grace_s`` seconds is kept). Returns the deleted ones."""
    now = time.time() if now is None else now
    try:
        dirs = [d for d in root.iterdir() if d.is_dir() and _KEY_RE.match(d.name)]
    except OSError:
        return []
    dirs.sort(key=lambda d: d.stat().st_mtime, reverse=True)
    gone = []
    for d in dirs[keep:]:
        if now - d.stat().st_mtime < grace_s:
            continue
        shutil.rmtree(d, ignore_errors=True)
        gone.append(d)
    return gone


def configure(environ: MutableMapping[str, str] | None = None, root: str | Path | None = None) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` in ``environ`` (default ``os.environ``, inherited by worker
    processes) to this source tree's key directory, unless it is already set. Returns the
    directory numba will use (None when the cache folder cannot be created: numba then keeps
    its default, ``__pycache__`` next to each source)."""
    env = os.environ if environ is None else environ
    if env.get(ENV):
        return env[ENV]
    if environ is None and "numba" in sys.modules:
        warnings.warn("experiments.numba_cache.configure() called after numba was imported: "
                      "the modules already imported keep numba's default cache", stacklevel=2)
    top = cache_root(env)
    d = top / source_key(root)
    try:
        try:
            d.mkdir(parents=True)
            (d / "KEY.txt").write_text(f"numba cache of the alloc-bench sources in {root or _ROOT}\n"
                                       f"(key: the *.py files of {', '.join(PACKAGES)}; "
                                       "see experiments/numba_cache.py)\n")
            prune(top)
        except FileExistsError:
            os.utime(d)  # its last use: what prune() orders by
    except OSError:  # read-only home: leave numba's default
        return None
    env[ENV] = str(d)
    return str(d)


def cold(package: str = "plant", stem: str = "vehicle") -> bool:
    """True when numba's cache holds no compiled function of ``package/stem.py`` (by default
    the plant step: the first run then compiles everything, about 30 s). Asks numba where it
    caches (``NUMBA_CACHE_DIR`` or ``__pycache__`` next to the source); imports numba."""
    from importlib import util

    from numba.core import caching, config

    spec = util.find_spec(f"{package}.{stem}")
    if spec is None or not spec.origin:
        return True
    src = Path(spec.origin).resolve()
    if config.CACHE_DIR:  # numba's UserProvidedCacheLocator: <dir>/<parent>_<sha1 of the folder>
        loc = getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator
        where = Path(config.CACHE_DIR) / loc.get_suitable_cache_subpath(str(src))
    else:
        where = src.parent / "__pycache__"
    return not any(where.glob(f"{stem}.*.nbi"))
