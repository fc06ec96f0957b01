"""Standard test procedures (issue 16): a maneuver series plus an evaluation that yields
measured values and pass/fail against the published limits.

A procedure is read from a *test file* (TOML) whose ``kind`` names the procedure class::

    kind = "fmvss126"        # a key of REGISTRY
    name = "fmvss126"        # optional, defaults to the file stem
    # ... the standard's numbers, each with a comment citing the clause

The runner (:mod:`experiments.standards.runner`) asks the procedure for its runs stage by
stage, for one configuration (controller, solver, powertrain) at a time:

1. ``stage(0, {})`` gives the first runs (e.g. FMVSS 126's slowly increasing steer);
2. the runner simulates them and calls ``stage(1, done)`` with every finished run's time
   series so far (``done[key]``), and so on, until a stage returns ``[]``
   (e.g. the sine-with-dwell series needs A from the first stage; ISO 3888-2's speed
   series goes on until an entry speed fails);
3. ``evaluate(done)`` turns all the runs into an :class:`Evaluation`.

Time series are the loop's columns (``experiments/sim/columns.py``: ``t``, ``r``, ``ay``,
``x``, ``y``, ``psi``, ``delta_sw``, ...), SI units, as ``dict[str, np.ndarray]``.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

Series = Mapping[str, np.ndarray]

_KEY = re.compile(r"^[A-Za-z0-9_.-]+$")


class StandardError(ValueError):
    """A bad test file or a procedure that cannot go on; the message is one line."""


@dataclass(frozen=True)
class TestRun:
    """One run of a procedure's series."""

    #: unique within the procedure and configuration; the run's maneuver name ([A-Za-z0-9_.-]+)
    key: str
    #: a maneuver document, as :func:`experiments.sim.maneuvers.parse_maneuver` takes it
    maneuver: dict[str, Any]
    #: what the series varies (amplitude_deg, direction, speed_kph, ...): the table's columns
    params: dict[str, float | str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not _KEY.match(self.key):
            raise StandardError(f"test run key {self.key!r}: use letters, digits, '_', '.', '-'")


@dataclass(frozen=True)
class Measured:
    """One measured value beside its limit: ``passed`` is None where the standard sets none."""

    name: str
    value: float
    unit: str
    limit: float | None = None
    sense: str | None = None  # ">=" or "<=": how value must compare with limit
    note: str = ""

    @property
    def passed(self) -> bool | None:
        if self.limit is None or self.sense is None:
            return None
        if not np.isfinite(self.value):
            return False
        return bool(self.value >= self.limit) if self.sense == ">=" else bool(self.value <= self.limit)


@dataclass
class Evaluation:
    """A procedure's result for one configuration."""

    procedure: str  # the test file's name
    kind: str
    config: dict[str, str]  # controller, solver, powertrain
    #: one row per test run: its params then its measured values (name -> value)
    rows: list[dict[str, Any]]
    #: the values the standard judges (with limits) and the headline figures (without)
    measured: list[Measured]
    #: anything the procedure's figure needs (curves), JSON-serialisable
    data: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool | None:
        """All judged values pass; None where nothing is judged."""
        judged = [m.passed for m in self.measured if m.passed is not None]
        return all(judged) if judged else None


class Procedure(ABC):
    """A standard test: built from a test file's document, plans runs, evaluates them."""

    kind: ClassVar[str]
    title: ClassVar[str]  # e.g. "FMVSS 126 sine with dwell"
    #: the time-series columns ``stage``/``evaluate`` read (the runner keeps only these in
    #: memory; None: every column)
    columns: ClassVar[tuple[str, ...] | None] = None

    def __init__(self, doc: Mapping[str, Any], name: str) -> None:
        self.doc = dict(doc)
        self.name = name

    @abstractmethod
    def stage(self, n: int, done: Mapping[str, Series]) -> list[TestRun]:
        """The runs of stage ``n`` given every finished run so far; ``[]`` when complete."""

    @abstractmethod
    def evaluate(self, done: Mapping[str, Series]) -> Evaluation:
        """Measured values and pass/fail from every finished run (``config`` filled by the runner)."""

    def figure(self, evals: Sequence[Evaluation], path: Path) -> Path | None:
        """The standard's own figure for these configurations, written to ``path`` (PNG)."""
        return None

    def fields(self, allowed: set[str] | frozenset[str]) -> tuple[dict[str, Any], str]:
        """The test file's document and the name its errors start with (``<name> (<kind>)``),
        once it is known to hold no field outside ``allowed`` and :data:`DESCRIPTIVE`."""
        where = f"{self.name} ({self.kind})"
        unknown_fields(self.doc, allowed | DESCRIPTIVE, where)
        return self.doc, where


REGISTRY: dict[str, type[Procedure]] = {}


def register(cls: type[Procedure]) -> type[Procedure]:
    """Class decorator: make a procedure available as ``kind = cls.kind``."""
    REGISTRY[cls.kind] = cls
    return cls


# ---------------------------------------------------------------------------------------
# reading test files: one-line errors naming the file and the field


def unknown_fields(doc: Mapping[str, Any], allowed: set[str] | frozenset[str], where: str,
                   prefix: str = "") -> None:
    """StandardError naming the first field of ``doc`` not in ``allowed``."""
    extra = sorted(set(doc) - set(allowed))
    if extra:
        raise StandardError(f"{where}: {prefix}{extra[0]}: unknown field; allowed: "
                            f"{', '.join(sorted(allowed))}")


def table(doc: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    """The sub-table ``[key]`` of a test file (empty when absent)."""
    v = doc.get(key, {})
    if not isinstance(v, dict):
        raise StandardError(f"{where}: {key}: expected a table [{key}]")
    return v


DESCRIPTIVE = frozenset({"kind", "name", "description"})  # fields every test file may have


def number(doc: Mapping[str, Any], key: str, where: str, default: float | None = None, *,
           lo: float | None = None, hi: float | None = None, gt: float | None = None,
           positive: bool = False, prefix: str = "") -> float:
    """A finite number field (``default`` when absent; required when ``default`` is None)
    within ``[lo, hi]``, above ``gt`` (and > 0 with ``positive``, i.e. ``gt=0``)."""
    name = prefix + key
    if key not in doc:
        if default is None:
            raise StandardError(f"{where}: {name}: missing field")
        return float(default)
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise StandardError(f"{where}: {name}: expected a finite number, got {v!r}")
    x = float(v)
    gt = 0.0 if positive and gt is None else gt
    if gt is not None and not x > gt:
        raise StandardError(f"{where}: {name}: must be > {gt:g}, got {v!r}")
    if lo is not None and x < lo:
        raise StandardError(f"{where}: {name}: must be >= {lo:g}, got {v!r}")
    if hi is not None and x > hi:
        raise StandardError(f"{where}: {name}: must be <= {hi:g}, got {v!r}")
    return x


def increasing_numbers(doc: Mapping[str, Any], key: str, where: str,
                       default: list[float] | None = None, *, gt: float = 0.0) -> list[float]:
    """A non-empty list of numbers above ``gt``, strictly increasing."""
    v = doc.get(key, default)
    if v is None:
        raise StandardError(f"{where}: {key}: missing field")
    if (not isinstance(v, list) or not v
            or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in v)):
        raise StandardError(f"{where}: {key}: expected a non-empty list of numbers, got {v!r}")
    out = [float(a) for a in v]
    if not all(np.isfinite(out)) or min(out) <= gt or any(
            b <= a for a, b in zip(out, out[1:], strict=False)):
        raise StandardError(f"{where}: {key}: expected increasing numbers > {gt:g}, got {v!r}")
    return out


SURFACES = ("dry", "wet", "snow", "ice")  # the maneuver parser's named road surfaces


def surface(doc: Mapping[str, Any], where: str) -> str:
    """The ``surface`` field (``"dry"`` when absent), one of :data:`SURFACES`."""
    v = doc.get("surface", "dry")
    if v not in SURFACES:
        raise StandardError(f"{where}: surface must be dry, wet, snow or ice, got {v!r}")
    return v


#: steer directions and their signs (ISO 8855: left positive)
DIRECTIONS = {"left": 1.0, "right": -1.0}


def directions(doc: Mapping[str, Any], where: str, prefix: str = "") -> list[str]:
    """The ``directions`` field (``["left", "right"]`` when absent): a non-empty list of
    keys of :data:`DIRECTIONS`, repeats dropped, in order."""
    v = doc.get("directions", ["left", "right"])
    if not isinstance(v, list) or not v or any(d not in DIRECTIONS for d in v):
        raise StandardError(f"{where}: {prefix}directions: expected a list of left/right, got {v!r}")
    return list(dict.fromkeys(v))


def road(surface: str, mu: Any) -> dict[str, Any]:
    """The road fields of a maneuver document: the surface, and ``mu`` when the test file set one."""
    d: dict[str, Any] = {"surface": surface}
    if mu is not None:
        d["mu"] = mu
    return d


def choice(doc: Mapping[str, Any], key: str, where: str, options: Sequence[str],
           default: str | None = None, prefix: str = "") -> str:
    """A string field, one of ``options``."""
    name = prefix + key
    if key not in doc:
        if default is None:
            raise StandardError(f"{where}: {name}: missing field")
        return default
    v = doc[key]
    if not isinstance(v, str) or v not in options:
        raise StandardError(f"{where}: {name}: expected one of {', '.join(options)}, got {v!r}")
    return v


def probe_maneuvers(runs: Sequence[TestRun], where: str) -> None:
    """Parse the maneuver documents a test file's numbers make (StandardError on a bad one):
    what the maneuver parser refuses (a surface, a speed) is refused before any run."""
    from experiments.sim.maneuvers import ManeuverError, parse_maneuver

    for r in runs:
        try:
            parse_maneuver(r.maneuver, where=f"{where} (run {r.key})", default_name=r.key)
        except ManeuverError as exc:
            raise StandardError(str(exc)) from None
