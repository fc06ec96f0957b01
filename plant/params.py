"""Parameters: frozen dataclasses loaded from TOML files shipped in ``plant/data``.

Every component module defines its own frozen dataclass of floats (and small tuples of
floats); this module holds the one loader that turns a TOML table into such a dataclass,
with validation that names the file and the field on any problem.

Convention for the numba hot path: a component dataclass is packed into a flat float64
array with :func:`pack` (fields in declaration order, tuples flattened) so njit code can take it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

import numpy as np

T = TypeVar("T")


class ParameterError(ValueError):
    """A parameter file is missing, malformed, or holds an impossible value."""


def data_path(name: str) -> Path:
    """Path of a TOML file shipped in ``plant/data``."""
    return Path(str(resources.files("plant") / "data" / name))


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning parse errors into one-line ParameterError messages.

    A file may start from another: a top-level ``base = "FILE.toml"`` (relative to the file's
    folder) or ``base = "<package>:<name>.toml"`` (a file shipped in ``<package>/data``, e.g.
    ``"vsc:vsc.toml"`` or ``"vsc:variants/roll_row.toml"``) is read first and this file's
    tables are merged over it, key by key (tables recursively; numbers, strings and arrays
    replace). A variant is then the few lines
    that differ, not a copy of the whole file.

    The file is read every time; its parse is memoised on the bytes read (a run reads a
    dozen files, and parsing them was a third of its set-up), and the caller gets a copy."""
    return _read_toml(Path(path), ())


def _read_toml(p: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ParameterError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise ParameterError(f"{p}: is a folder, not a file") from None
    doc = _PARSED.get(raw)
    if doc is None:
        try:
            doc = tomllib.loads(raw.decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise ParameterError(f"{p}: not valid TOML: not UTF-8 ({exc.reason})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{p}: not valid TOML: {exc}") from None
        if len(_PARSED) >= 256:  # a bound for processes that read many generated files
            _PARSED.clear()
        _PARSED[raw] = doc
    doc = _copy_doc(doc)
    if "base" not in doc:
        return doc
    base = doc.pop("base")
    if not isinstance(base, str) or not base:
        raise ParameterError(f"{p} base: expected a file name (\"FILE.toml\" or "
                             f"\"<package>:<name>.toml\"), got {base!r}")
    bp = _base_path(base, p)
    here = p.resolve()
    if bp.resolve() in chain + (here,):
        raise ParameterError(f"{p} base: {base!r} leads back to {p.name} (a cycle)")
    return _merge(_read_toml(bp, chain + (here,)), doc)


def _copy_doc(x: Any) -> Any:
    """A copy of a parsed TOML document: its tables and arrays are new, its values (str, int,
    float, bool, dates: immutable) shared. Five times cheaper than ``copy.deepcopy``, which
    was half of a run's set-up."""
    if isinstance(x, dict):
        return {k: _copy_doc(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy_doc(v) for v in x]
    return x


def _base_path(base: str, p: Path) -> Path:
    pkg, sep, name = base.partition(":")
    if sep and pkg.isidentifier() and name and ".." not in Path(name).parts \
            and not Path(name).is_absolute():
        try:
            return Path(str(resources.files(pkg) / "data" / name))
        except (ModuleNotFoundError, TypeError):
            raise ParameterError(f"{p} base: {base!r}: no package {pkg!r}") from None
    b = Path(base)
    return b if b.is_absolute() else p.parent / b


def _merge(under: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over``'s keys on ``under``'s: tables merged recursively, anything else replaced."""
    out = dict(under)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def toml_digest(path: str | Path) -> str:
    """sha256 (hex) of a parameter file's content as read (its ``base`` chain merged in), so
    that a run's inputs change when a file it starts from changes."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(read_toml(path), sort_keys=True,
                                     default=str).encode()).hexdigest()


_PARSED: dict[bytes, dict[str, Any]] = {}  # read_toml's memo: file bytes -> parsed document


def _check_number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{where}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ParameterError(f"{where}: must be finite, got {value!r}")
    return x


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def from_table(
    cls: type[T],
    table: dict[str, Any],
    where: str,
    positive: tuple[str, ...] = (),
    nonnegative: tuple[str, ...] = (),
) -> T:
    """Build the frozen dataclass ``cls`` from a TOML table.

    ``where`` names the source (``"plant/data/vehicle.toml [chassis]"``) for error messages.
    Fields named in ``positive``/``nonnegative`` are range-checked (every element for tuples).
    Missing fields without a default and unknown keys are errors.
    """
    if not isinstance(table, dict):
        raise ParameterError(f"{where}: expected a table")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ParameterError(f"{where}: unknown field(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        fw = f"{where}.{name}"
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ParameterError(f"{fw}: missing field")
            continue
        raw = table[name]
        hint = hints[name]
        origin = get_origin(hint)
        if origin is tuple:
            if not isinstance(raw, list):
                raise ParameterError(f"{fw}: expected a list of numbers")
            args = get_args(hint)
            if len(args) == 2 and args[1] is Ellipsis:
                pass
            elif len(args) != len(raw):
                raise ParameterError(f"{fw}: expected {len(args)} values, got {len(raw)}")
            val: Any = tuple(_check_number(x, f"{fw}[{i}]") for i, x in enumerate(raw))
            items = val
        elif hint is str:
            if not isinstance(raw, str):
                raise ParameterError(f"{fw}: expected a string")
            val = raw
            items = ()
        elif hint is bool:
            if not isinstance(raw, bool):
                raise ParameterError(f"{fw}: expected true or false")
            val = raw
            items = ()
        else:
            val = _check_number(raw, fw)
            items = (val,)
        if name in positive and any(x <= 0 for x in items):
            raise ParameterError(f"{fw}: must be > 0, got {raw!r}")
        if name in nonnegative and any(x < 0 for x in items):
            raise ParameterError(f"{fw}: must be >= 0, got {raw!r}")
        kwargs[name] = val
    return cls(**kwargs)


def pack(obj: Any) -> np.ndarray:
    """Flatten a dataclass of floats/tuples of floats into a float64 array (declaration order)."""
    out: list[float] = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, tuple):
            out.extend(float(x) for x in v)
        elif isinstance(v, bool | int | float):
            out.append(float(v))
        # strings are metadata, not packed
    return np.asarray(out, dtype=np.float64)


# --------------------------------------------------------------------------- vehicle body side
# (tire, wheel, chassis, steering). The powertrain and brake modules define their own
# dataclasses next to their code; these are the ones the vehicle-body modules share.


def field_index(cls: type, name: str) -> int:
    """Position of scalar field ``name`` in ``pack(cls(...))`` (all fields before it scalar)."""
    for i, f in enumerate(dataclasses.fields(cls)):  # type: ignore[arg-type]
        if f.name == name:
            return i
    raise KeyError(name)


@dataclasses.dataclass(frozen=True)
class TireSurface:
    """One row of seed App. B (``Bx = pKx/(mu*Cx)`` is derived, not stored)."""

    mu: float
    pKx: float
    By: float
    Cx: float
    Cy: float
    Ex: float
    Ey: float


@dataclasses.dataclass(frozen=True)
class TireCombined:
    """Combined-slip weights of Eq 30-31 (App. B, the same on every surface)."""

    rBx1: float
    rBy1: float
    rBx2: float
    rBy2: float


@dataclasses.dataclass(frozen=True)
class TireParams:
    dry: TireSurface
    wet: TireSurface
    snow: TireSurface
    ice: TireSurface
    combined: TireCombined


_SURFACE_POSITIVE = ("mu", "pKx", "By", "Cx", "Cy")


def load_tires(path: str | Path | None = None) -> TireParams:
    """Tire coefficients (seed App. B) from ``plant/data/tires.toml`` or ``path``."""
    p = data_path("tires.toml") if path is None else Path(path)
    doc = read_toml(p)
    where = str(p)
    kw: dict[str, Any] = {}
    for name in ("dry", "wet", "snow", "ice"):
        if name not in doc:
            raise ParameterError(f"{where} [{name}]: missing table")
        kw[name] = from_table(TireSurface, doc[name], f"{where} [{name}]",
                              positive=_SURFACE_POSITIVE)
    if "combined" not in doc:
        raise ParameterError(f"{where} [combined]: missing table")
    kw["combined"] = from_table(TireCombined, doc["combined"], f"{where} [combined]",
                                positive=("rBx1", "rBy1", "rBx2", "rBy2"))
    extra = sorted(set(doc) - set(kw))
    if extra:
        raise ParameterError(f"{where}: unknown table(s) {', '.join(extra)}")
    mus = [kw[n].mu for n in ("ice", "snow", "wet", "dry")]
    if sorted(set(mus)) != mus:
        raise ParameterError(f"{where}: surface mu must increase strictly ice < snow < wet < dry")
    return TireParams(**kw)


@dataclasses.dataclass(frozen=True)
class ChassisParams:
    """4-DOF body (seed Eq 41-56). Packed order = declaration order (see plant.chassis)."""

    mass: float            # M, total
    unsprung_mass: float   # Mu, all four corners
    h_cg: float            # h, total CG height
    h_s: float             # hs, sprung CG above the roll axis
    a: float               # CG to front axle
    wheelbase: float       # l
    track: float           # t
    Izz: float
    Ixx: float             # sprung mass roll inertia about the roll axis
    K_phi_f: float
    K_phi_r: float
    C_phi_f: float
    C_phi_r: float
    Cd: float
    Af: float
    rho_air: float
    f_rr: float            # rolling-resistance coefficient
    g: float
    tau_load: float        # lag of the accelerations used in the load transfer
    drag_on: float = 1.0   # 1 = aero drag on, 0 = off (validation)
    rr_on: float = 1.0     # 1 = rolling resistance on, 0 = off (validation)
    steer_compliance: float = 0.0  # front road-wheel steer lost per N of front tire lateral
    #                               force [rad/N] (HandlingParams.compliance_f when model = "suv")

    @property
    def b(self) -> float:
        return self.wheelbase - self.a

    @property
    def sprung_mass(self) -> float:
        return self.mass - self.unsprung_mass


@dataclasses.dataclass(frozen=True)
class WheelParams:
    """Wheel spin (Eq 29) and transient slip (Eq 36)."""

    r_w: float             # rolling radius
    I_w: float             # wheel + tire + disc inertia about the spin axis
    sigma_x: float         # longitudinal relaxation length (Eq 36's sigma)
    sigma_y: float         # lateral relaxation length (same form, for the slip angle)
    v_low: float           # speed floor of the kinematic slip (r_w omega - V)/V near standstill
    v_relax: float         # speed floor of the relaxation rate V/sigma near standstill
    c_low: float           # contact damping at standstill, faded out linearly by v_low [N s/m]
    omega_brake: float     # spin speed over which brake friction reaches full torque


@dataclasses.dataclass(frozen=True)
class SteeringParams:
    ratio: float           # handwheel to road-wheel angle
    delta_max: float       # road-wheel angle limit [rad]


HANDLING_MODELS = ("app_b", "suv")


@dataclasses.dataclass(frozen=True)
class HandlingParams:
    """The plant's handling option (``[handling]`` of ``plant/data/vehicle.toml``).

    ``model = "app_b"``: the seed's App. B tire as printed (forces exactly proportional to Fz)
    and a rigid steering: neutral steer (reproduction default). ``model = "suv"``: Magic
    Formula load sensitivity on the App. B tire (``dfz = (Fz - fz0)/fz0``; peak friction
    ``mu (1 + pdx2 dfz)``, ``mu (1 + pdy2 dfz)``; cornering stiffness of MF's degressive form
    ``~ sin(2 atan(Fz / (pky2 fz0)))``, equal to App. B's at ``fz0``) and a lumped front
    steer compliance ``compliance_f`` [rad per N of front tire lateral force]."""

    model: str = "app_b"
    fz0: float = 5400.0
    pdx2: float = 0.0
    pdy2: float = 0.0
    pky2: float = 1.715
    compliance_f: float = 0.0

    @property
    def load_sensitive(self) -> bool:
        return self.model == "suv"


INTEGRATION_SCHEMES = ("etd", "etd3", "rk4")


@dataclasses.dataclass(frozen=True)
class IntegrationParams:
    """How the plant integrates its 1 ms control step (``[integration]`` of vehicle.toml;
    ``plant.vehicle`` docstring): ``scheme = "etd3"`` or ``"etd"`` (exponential RK of
    three or four stages: the half-shaft spring-damper integrated exactly, the rest by Kutta's
    RK3 or classical RK4; RK4 at 0.5 ms near wheel lock) or ``"rk4"`` (classical RK4 on everything, the scheme before
    issue 14, which needs ``substeps = 2``); ``substeps`` mechanical steps and
    ``ehb_substeps`` EHB steps per control step."""

    scheme: str = "etd3"
    substeps: float = 1.0
    ehb_substeps: float = 1.0


@dataclasses.dataclass(frozen=True)
class VehicleParams:
    chassis: ChassisParams
    wheel: WheelParams
    steering: SteeringParams
    tires: TireParams
    source: str = ""
    handling: HandlingParams = HandlingParams()
    integration: IntegrationParams = IntegrationParams()

    def replace(self, **changes: Any) -> VehicleParams:
        """A copy with sub-fields changed: ``replace(chassis={"drag_on": 0.0})``."""
        kw: dict[str, Any] = {}
        for name, val in changes.items():
            cur = getattr(self, name)
            kw[name] = dataclasses.replace(cur, **val) if isinstance(val, dict) else val
        return dataclasses.replace(self, **kw)


_CHASSIS_POSITIVE = ("mass", "unsprung_mass", "h_cg", "h_s", "a", "wheelbase", "track", "Izz",
                     "Ixx", "Cd", "Af", "rho_air", "g", "tau_load")
_CHASSIS_NONNEG = ("K_phi_f", "K_phi_r", "C_phi_f", "C_phi_r", "f_rr", "drag_on", "rr_on")


def load_vehicle(path: str | Path | None = None,
                 tires_path: str | Path | None = None) -> VehicleParams:
    """Vehicle-body parameters from ``plant/data/vehicle.toml`` (or ``path``) plus the tires."""
    p = data_path("vehicle.toml") if path is None else Path(path)
    doc = read_toml(p)
    where = str(p)
    for name in ("chassis", "wheel", "steering"):
        if name not in doc:
            raise ParameterError(f"{where} [{name}]: missing table")
    extra = sorted(set(doc) - {"chassis", "wheel", "steering", "speed_driver", "path_driver",
                               "handling", "integration"})
    if extra:
        raise ParameterError(f"{where}: unknown table(s) {', '.join(extra)}")
    ch = from_table(ChassisParams, doc["chassis"], f"{where} [chassis]",
                    positive=_CHASSIS_POSITIVE, nonnegative=_CHASSIS_NONNEG)
    if ch.unsprung_mass >= ch.mass:
        raise ParameterError(f"{where} [chassis].unsprung_mass: must be < mass")
    if not 0.0 < ch.a < ch.wheelbase:
        raise ParameterError(f"{where} [chassis].a: must lie between the axles (0 < a < wheelbase)")
    wh = from_table(WheelParams, doc["wheel"], f"{where} [wheel]",
                    positive=("r_w", "I_w", "sigma_x", "sigma_y", "v_low", "v_relax",
                              "omega_brake"),
                    nonnegative=("c_low",))
    st = from_table(SteeringParams, doc["steering"], f"{where} [steering]",
                    positive=("ratio", "delta_max"))
    hd = load_handling(doc.get("handling", {}), f"{where} [handling]")
    if hd.model == "suv":
        ch = dataclasses.replace(ch, steer_compliance=hd.compliance_f)
    it = load_integration(doc.get("integration", {}), f"{where} [integration]")
    return VehicleParams(chassis=ch, wheel=wh, steering=st, tires=load_tires(tires_path),
                         source=where, handling=hd, integration=it)


def load_integration(table: dict[str, Any], where: str) -> IntegrationParams:
    """The ``[integration]`` table (missing: the default, ``etd3`` with one step)."""
    it = from_table(IntegrationParams, table, where, positive=("substeps", "ehb_substeps"))
    if it.scheme not in INTEGRATION_SCHEMES:
        raise ParameterError(f"{where}.scheme: unknown {it.scheme!r}; known: "
                             f"{', '.join(INTEGRATION_SCHEMES)}")
    for name in ("substeps", "ehb_substeps"):
        v = getattr(it, name)
        if v != int(v):
            raise ParameterError(f"{where}.{name}: must be a whole number, got {v!r}")
    return it


def load_handling(table: dict[str, Any], where: str) -> HandlingParams:
    """The ``[handling]`` table (missing: the App. B default)."""
    hd = from_table(HandlingParams, table, where, positive=("fz0", "pky2"),
                    nonnegative=("compliance_f",))
    if hd.model not in HANDLING_MODELS:
        raise ParameterError(f"{where}.model: unknown {hd.model!r}; known: "
                             f"{', '.join(HANDLING_MODELS)}")
    if not (-0.5 < hd.pdx2 <= 0.0 and -0.5 < hd.pdy2 <= 0.0):
        raise ParameterError(f"{where}.pdy2: load sensitivity of mu must lie in (-0.5, 0]")
    return hd
