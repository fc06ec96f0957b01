"""Parameter variants: the same comparison with other vehicle or controller parameter files.

``--vehicle`` and ``--vsc`` take a comma-separated list; each item is ``default`` (the package's
``plant/data/vehicle.toml`` / ``vsc/data/vsc.toml``), a built-in variant (a file in
``plant/data/variants/`` / ``vsc/data/variants/``, named by its stem: ``suv_handling``,
``roll_row``) or a path to a TOML file (usually a few lines starting from a built-in one with
``base = "vsc:vsc.toml"``, see :func:`plant.params.read_toml`). The comparison runs every
vehicle x vsc pair; a run whose files are not the defaults is a *variant*, labelled by the
files' stems (``roll_row``, ``suv_handling``, ``suv_handling.roll_row``), and its run folder is
``<controller>[-<solver>][@<powertrain>]+<variant>`` so that it sits beside the default run in
one results folder and the report compares them.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

KINDS = {"vehicle": "plant", "vsc": "vsc"}  # flag -> package whose data/variants/ it reads
DEFAULT = "default"
_BAD = re.compile(r"[^A-Za-z0-9_.-]")


class VariantError(ValueError):
    """An unknown variant name, a missing file, or two files with one label."""


def variants_dir(kind: str) -> Path:
    return Path(str(resources.files(KINDS[kind]) / "data" / "variants"))


def builtin_variants(kind: str) -> dict[str, Path]:
    """``{name: file}`` of the built-in variants of ``kind`` (``vehicle`` or ``vsc``)."""
    d = variants_dir(kind)
    return {p.stem: p for p in sorted(d.glob("*.toml"))} if d.is_dir() else {}


def resolve(kind: str, item: str) -> str | None:
    """One ``--vehicle``/``--vsc`` item as a file path (None for ``default``)."""
    item = item.strip()
    if item.lower() == DEFAULT:
        return None
    known = builtin_variants(kind)
    if item in known:
        return str(known[item].resolve())
    p = Path(item)
    if p.is_file():
        return str(p.resolve())
    if item.endswith(".toml") or "/" in item or "\\" in item:
        raise VariantError(f"--{kind}: {item}: file not found")
    names = ", ".join([DEFAULT, *known]) or DEFAULT
    raise VariantError(f"--{kind}: {item!r} is neither a file nor a built-in variant "
                       f"(built-in: {names})")


def resolve_list(kind: str, arg: str | None) -> list[str | None]:
    """A comma-separated ``--vehicle``/``--vsc`` argument as distinct files (None = default),
    in the order given; None or "" is ``[None]``."""
    if not arg:
        return [None]
    items = [s for s in arg.split(",")]
    if not all(s.strip() for s in items):
        raise VariantError(f"--{kind}: {arg!r}: empty item in the list")
    return list(dict.fromkeys(resolve(kind, s) for s in items))


def file_label(path: str | None) -> str | None:
    """The label of one file: its stem, with anything but letters, digits, ``_.-`` as ``_``."""
    if not path:
        return None
    return _BAD.sub("_", Path(path).stem) or "file"


def label(vehicle_file: str | None, vsc_file: str | None) -> str | None:
    """The variant label of a run (None for the default files)."""
    parts = [x for x in (file_label(vehicle_file), file_label(vsc_file)) if x]
    return ".".join(parts) or None


def describe(path: Path) -> str:
    """A built-in variant's description: its first comment paragraph, on one line."""
    lines = []
    for ln in path.read_text(encoding="utf-8").splitlines():
        if not ln.startswith("#"):
            break
        lines.append(ln.lstrip("#").strip())
    return " ".join(lines).split(". ")[0].rstrip(".")
