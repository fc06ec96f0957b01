"""The allocator registry: built-ins, entry-point plugins and plugin files.

- ``@register("name")`` on an :class:`~allocators.base.Allocator` subclass adds it;
- installed distributions declare ``[project.entry-points."alloc_bench.allocators"]``
  ``name = "module:Class"`` (or a module whose import calls ``register``);
- ``load_plugin("path/to/file.py")`` or ``load_plugin("package.module")`` imports a file that
  calls ``register`` (the CLI's ``--plugin``).

A name registered twice is an error naming both sources. ``get("name@variant")`` passes
``variant=...`` to the class (for example ``cvxpy_wls@clarabel``). Names become folder names
of the outputs (``<maneuver>/proposed-<solver>/``), so a name with ``/``, ``.`` or ``..``, or
with surrounding whitespace, is refused. The registered name lives in the registry entry (a
class may be registered under two names); ``get(name)()`` gives an instance whose ``name``
is the one it was got by. An installed entry point that fails to load is reported with a
:class:`PluginWarning` and skipped; the others load, and it is retried (and warned about
again) on every later look-up.

The in-house allocators register on the first look-up; an external-solver backend module
(``allocators.osqp_``, ``allocators.cvxpy_``, ...: ``builtins.BACKEND_NAMES``) is imported only
when one of its names is asked for, or when the whole list is (``available``, ``entries``,
``load_plugin``), so resolving ``active_set`` imports no solver package.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from .base import Allocator

ENTRY_POINT_GROUP = "alloc_bench.allocators"


class RegistryError(ValueError):
    """Unknown allocator name, a name clash, or a plugin that cannot be loaded."""


class PluginWarning(UserWarning):
    """An installed entry-point plugin could not be loaded (it is skipped)."""


@dataclass(frozen=True)
class Entry:
    name: str
    cls: type[Allocator]
    source: str  # "built-in", "entry point <dist>", "plugin <file>"

    @property
    def description(self) -> str:
        return self.cls.description or (inspect.getdoc(self.cls) or "").split("\n")[0]

    @property
    def exact(self) -> bool:
        return bool(self.cls.exact)


class _Registry:
    """Holds the entries; one instance per process (``REGISTRY``), explicit and inspectable."""

    def __init__(self) -> None:
        self.entries: dict[str, Entry] = {}
        self._source_stack: list[str] = []
        self._entry_points_loaded = False
        self._builtins_loaded = False
        self._broken: set[str] = set()  # entry points that failed: retried on every look-up

    def current_source(self) -> str:
        return self._source_stack[-1] if self._source_stack else "built-in"

    def add(self, name: str, cls: type[Allocator], source: str | None = None) -> None:
        if not name or not isinstance(name, str) or "@" in name or "," in name:
            raise RegistryError(f"allocator name {name!r}: must be a non-empty string without '@' or ','")
        if name != name.strip() or "/" in name or "\\" in name or name in (".", ".."):
            raise RegistryError(f"allocator name {name!r}: no '/' or '\\', not '.' or '..', and no "
                                "surrounding whitespace (it names output folders)")
        if not (isinstance(cls, type) and issubclass(cls, Allocator)):
            raise RegistryError(f"allocator {name!r}: {cls!r} is not an Allocator subclass")
        if name not in self.entries:
            self.load_backend_of(name)  # a built-in's name: it keeps it (the clash is the newcomer's)
        src = source or ("built-in" if _builtin_backend(cls.__module__) else self.current_source())
        old = self.entries.get(name)
        if old is not None:
            if old.cls is cls:
                return
            raise RegistryError(
                f"allocator name {name!r} registered twice: by {old.source} "
                f"({old.cls.__module__}.{old.cls.__qualname__}) and by {src} "
                f"({cls.__module__}.{cls.__qualname__})"
            )
        self.entries[name] = Entry(name, cls, src)

    def load_backend_of(self, name: str) -> None:
        """Import the external backend module that registers ``name`` (if one does and it is
        not imported yet); a missing solver package skips it (``builtins.SKIPPED``)."""
        mod = sys.modules.get(f"{__package__}.builtins")
        if mod is None and not self._builtins_loaded:  # a name registered before any look-up
            self._builtins_loaded = True
            mod = importlib.import_module(f"{__package__}.builtins")
        load = getattr(mod, "load_backend_of", None)
        if load is not None:  # (None while builtins itself is being imported)
            load(name)

    def ensure_loaded(self, full: bool = True) -> None:
        """The in-house allocators and the entry points; with ``full`` every external backend too."""
        if not self._builtins_loaded:
            self._builtins_loaded = True
            importlib.import_module("allocators.builtins")
        if full:
            from . import builtins

            builtins.load_backends()
        if not self._entry_points_loaded or self._broken:
            retry = self._entry_points_loaded
            self._entry_points_loaded = True
            for ep in entry_points(group=ENTRY_POINT_GROUP):
                key = f"{ep.name}={ep.value}"
                if retry and key not in self._broken:
                    continue
                dist = getattr(ep, "dist", None)
                src = f"entry point {dist.name if dist else ep.value}"
                self._source_stack.append(src)
                try:
                    obj = ep.load()
                    if isinstance(obj, type) and issubclass(obj, Allocator):
                        self.load_backend_of(ep.name)
                    if isinstance(obj, type) and issubclass(obj, Allocator) and ep.name not in self.entries:
                        self.add(ep.name, obj, src)
                except Exception as exc:  # a broken plugin never hides the others
                    self._broken.add(key)
                    warnings.warn(f"plugin entry point {ep.name!r} ({ep.value}) skipped: "
                                  f"{type(exc).__name__}: {exc}", PluginWarning, stacklevel=3)
                else:
                    self._broken.discard(key)
                finally:
                    self._source_stack.pop()


REGISTRY = _Registry()


def _builtin_backend(module: str) -> bool:
    """True for a module of the lazily imported external backends (``allocators.osqp_``)."""
    pkg, _, mod = module.partition(".")
    return pkg == __package__ and mod in getattr(sys.modules.get(f"{pkg}.builtins"), "BACKEND_NAMES", ())


def register(name: str) -> Callable[[type[Allocator]], type[Allocator]]:
    """Class decorator adding an allocator under ``name``."""

    def deco(cls: type[Allocator]) -> type[Allocator]:
        REGISTRY.add(name, cls)
        return cls

    return deco


def _split(name: str) -> tuple[str, str | None]:
    if "@" in name:
        base, variant = name.split("@", 1)
        return base, variant
    return name, None


class Factory:
    """What :func:`get` returns: calling it makes a fresh instance of the entry's class whose
    ``name`` is the registered name; other attributes (``exact``, ``description``, ...) are
    the class's."""

    __slots__ = ("cls", "name")

    def __init__(self, cls: type[Allocator], name: str) -> None:
        self.cls = cls
        self.name = name

    def __call__(self, *args: Any, **kwargs: Any) -> Allocator:
        inst = self.cls(*args, **kwargs)
        inst.name = self.name
        return inst

    def __getattr__(self, attr: str) -> Any:
        return getattr(self.cls, attr)

    def __repr__(self) -> str:
        return f"<allocator {self.name!r}: {self.cls.__module__}.{self.cls.__qualname__}>"


def get(name: str) -> Callable[..., Allocator]:
    """The factory for ``name`` (``get(name)()`` is a fresh instance). Unknown names list the known."""
    REGISTRY.ensure_loaded(full=False)
    base, variant = _split(name)
    REGISTRY.load_backend_of(base)
    entry = REGISTRY.entries.get(base)
    if entry is None:
        raise RegistryError(f"unknown allocator {name!r}; available: {', '.join(available())}")
    factory = Factory(entry.cls, base)
    if variant is None:
        return factory
    params = inspect.signature(entry.cls.__init__).parameters
    if "variant" not in params:
        raise RegistryError(f"allocator {base!r} takes no '@variant' (got {name!r})")
    return functools.partial(factory, variant=variant)


def available() -> list[str]:
    """Names of every registered allocator (built-ins, entry points, loaded plugins), sorted."""
    REGISTRY.ensure_loaded()
    return sorted(REGISTRY.entries)


def entries() -> list[Entry]:
    """Every registry entry, sorted by name."""
    REGISTRY.ensure_loaded()
    return [REGISTRY.entries[k] for k in sorted(REGISTRY.entries)]


def load_plugin(spec: str) -> list[str]:
    """Import a plugin file (``path/to/file.py``) or module (``package.module``).

    Returns the names it registered. Errors are one-line :class:`RegistryError` messages.
    """
    REGISTRY.ensure_loaded()
    before = set(REGISTRY.entries)
    path = Path(spec)
    if spec.endswith(".py") or path.exists():
        if not path.is_file():
            raise RegistryError(f"plugin file {spec!r} not found")
        modname = f"alloc_bench_plugin_{path.stem}_{abs(hash(str(path.resolve()))) % 10**8}"
        if modname in sys.modules:
            return sorted(e.name for e in REGISTRY.entries.values() if e.source == f"plugin {spec}")
        src = f"plugin {spec}"
        mod_spec = importlib.util.spec_from_file_location(modname, path)
        if mod_spec is None or mod_spec.loader is None:
            raise RegistryError(f"plugin file {spec!r} cannot be imported")
        module = importlib.util.module_from_spec(mod_spec)
        REGISTRY._source_stack.append(src)
        try:
            sys.modules[modname] = module
            mod_spec.loader.exec_module(module)
        except RegistryError:
            sys.modules.pop(modname, None)
            raise
        except Exception as exc:
            sys.modules.pop(modname, None)
            raise RegistryError(f"plugin file {spec!r} failed to import: {type(exc).__name__}: {exc}") from None
        finally:
            REGISTRY._source_stack.pop()
    else:
        src = f"plugin {spec}"
        REGISTRY._source_stack.append(src)
        try:
            importlib.import_module(spec)
        except ModuleNotFoundError as exc:
            raise RegistryError(f"plugin module {spec!r} not found ({exc})") from None
        except RegistryError:
            raise
        except Exception as exc:
            raise RegistryError(f"plugin module {spec!r} failed to import: {type(exc).__name__}: {exc}") from None
        finally:
            REGISTRY._source_stack.pop()
    added = sorted(set(REGISTRY.entries) - before)
    return added


def describe(name: str) -> dict[str, Any]:
    """Name, description, exactness and source of one allocator."""
    REGISTRY.ensure_loaded(full=False)
    base, _ = _split(name)
    REGISTRY.load_backend_of(base)
    e = REGISTRY.entries.get(base)
    if e is None:
        raise RegistryError(f"unknown allocator {name!r}; available: {', '.join(available())}")
    return {"name": e.name, "description": e.description, "exact": e.exact, "source": e.source}
