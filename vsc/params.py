"""Parameters of the stability controller: frozen dataclasses loaded from ``vsc/data/vsc.toml``.

One dataclass per block (and :class:`NominalVehicle`, the controller's own vehicle model). Use
:func:`load` to read a section (``load(SpeedSMCParams)``) or :func:`load_all` for all of them.
The loader is the plant's (:func:`plant.params.from_table`), so errors name file and field.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from plant.constants import G
from plant.params import ParameterError, from_table, read_toml

T = TypeVar("T")

__all__ = [
    "DesiredSpeedParams",
    "DistributorParams",
    "FuzzyParams",
    "MuEstimatorParams",
    "NominalVehicle",
    "ObserverParams",
    "ParameterError",
    "ReferenceParams",
    "SlipSMCParams",
    "SpeedSMCParams",
    "StockParams",
    "YawSMCParams",
    "data_path",
    "load",
    "load_all",
]


def data_path(name: str = "vsc.toml") -> Path:
    """Path of a TOML file shipped in ``vsc/data``."""
    return Path(str(resources.files("vsc") / "data" / name))


@dataclass(frozen=True)
class NominalVehicle:
    """The controller's nominal vehicle (SI); the composer may copy the plant's values in."""

    m0: float
    izz0: float
    a: float
    b: float
    track: float
    r_w: float
    i_w: float
    h_cg: float
    g: float = G

    @property
    def wheelbase(self) -> float:
        return self.a + self.b


@dataclass(frozen=True)
class ReferenceParams:
    mode: str
    k_us: float
    c_f: float
    c_r: float
    tau: float
    ay_factor: float
    v_min: float
    k_us_rate: float
    k_us_max: float
    k_us_relax_rate: float
    k_us_source: str = "value"  # "value": k_us, c_f, c_r as given; "plant": derived (reference.py)


@dataclass(frozen=True)
class DesiredSpeedParams:
    f_trac_max: float
    p_trac_max: float
    v_eps: float
    f_brake_max: float
    brake_linear: float
    road_load: bool
    c_aero: float
    f_roll: float


@dataclass(frozen=True)
class SpeedSMCParams:
    c: float
    d: float
    k: float
    phi: float
    vy_max: float
    r_max: float
    vx_max: float
    w_max: float
    e_max: float
    rho_cd_af: float
    hs_ms_term: float
    i_max: float


@dataclass(frozen=True)
class YawSMCParams:
    c: float
    d: float
    k: float
    phi: float
    rdot_des_max: float
    w_max: float
    e_max: float
    i_max: float


@dataclass(frozen=True)
class SlipSMCParams:
    c: float
    d: float
    k: float
    phi: float
    r: float
    v_max: float
    gain_schedule: bool
    v_min: float
    i_max: float


@dataclass(frozen=True)
class ObserverParams:
    pole: float


@dataclass(frozen=True)
class MuEstimatorParams:
    mu_min: float
    mu_max: float
    n_grid: float
    s_min: float
    fz_min: float
    v_min: float
    force_tol_rel: float
    force_tol_abs: float
    width_tol: float
    tau_filter: float
    hold_s: float
    tau_decay: float
    mu_nominal: float


@dataclass(frozen=True)
class DistributorParams:
    i_f: float
    i_r: float
    eta_f: float
    eta_r: float
    eta_em: float
    p_dis_max: float
    p_chg_max: float
    t_ehb_max: float
    rate_em: float
    rate_ehb: float


@dataclass(frozen=True)
class FuzzyParams:
    e_r_max: float
    e_rdot_max: float
    beta_full: float
    m_max: float
    n_grid: float
    n_out: float
    # which input labels the rows of the printed Fig 11 table: "yaw_rate_error" (the yaw-rate
    # error where Fig 9 has it, sideslip in place of the yaw-acceleration error) or "sideslip"
    fig11_rows: str = "yaw_rate_error"


@dataclass(frozen=True)
class StockParams:
    cut_time: float
    recover_time: float
    # hybrid brake blending of the driver's pedal (vsc.stock.blend_kernel): "envelope" (motors
    # up to their regenerative limit, friction the rest), "eq60" (motors b T_EMmin by Eq 60,
    # friction the rest), "none" (Eq 60 regeneration on top of the full friction pedal)
    brake_blend: str = "envelope"


@dataclass(frozen=True)
class AbsTcsParams:
    abs_on: bool
    abs_slip_on: float
    abs_slip_off: float
    abs_rate_dec: float
    abs_rate_inc: float
    v_min: float
    tcs_on: bool
    tcs_slip_on: float
    tcs_slip_off: float
    tcs_rate_cut: float
    tcs_rate_rec: float
    tcs_brake_gain: float


# section name, positive fields, nonnegative fields
_SECTIONS: dict[type, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    NominalVehicle: ("nominal", ("m0", "izz0", "a", "b", "track", "r_w", "i_w", "g"), ("h_cg",)),
    ReferenceParams: (
        "reference",
        ("c_f", "c_r", "tau", "ay_factor", "v_min"),
        ("k_us", "k_us_rate", "k_us_max", "k_us_relax_rate"),
    ),
    DesiredSpeedParams: (
        "desired_speed",
        ("f_trac_max", "p_trac_max", "v_eps", "f_brake_max"),
        ("brake_linear", "c_aero", "f_roll"),
    ),
    SpeedSMCParams: (
        "speed_smc",
        ("c", "d", "k", "phi", "i_max"),
        ("vy_max", "r_max", "vx_max", "w_max", "e_max", "rho_cd_af", "hs_ms_term"),
    ),
    YawSMCParams: ("yaw_smc", ("c", "d", "k", "phi", "i_max"), ("rdot_des_max", "w_max", "e_max")),
    SlipSMCParams: ("slip_smc", ("c", "d", "k", "phi", "v_max", "v_min", "i_max"), ("r",)),
    ObserverParams: ("observer", ("pole",), ()),
    MuEstimatorParams: (
        "mu_estimator",
        ("mu_min", "mu_max", "n_grid", "fz_min", "v_min", "width_tol", "tau_filter", "tau_decay",
         "mu_nominal"),
        ("s_min", "force_tol_rel", "force_tol_abs", "hold_s"),
    ),
    DistributorParams: (
        "distributor",
        ("i_f", "i_r", "eta_f", "eta_r", "eta_em", "rate_em", "rate_ehb"),
        ("p_dis_max", "p_chg_max", "t_ehb_max"),
    ),
    FuzzyParams: ("fuzzy", ("e_r_max", "e_rdot_max", "beta_full", "m_max", "n_grid", "n_out"), ()),
    StockParams: ("stock", ("cut_time", "recover_time"), ()),
    AbsTcsParams: ("abs_tcs", ("abs_slip_on", "abs_slip_off", "abs_rate_dec", "abs_rate_inc",
                               "v_min", "tcs_slip_on", "tcs_slip_off", "tcs_rate_cut",
                               "tcs_rate_rec"), ("tcs_brake_gain",)),
}


def load(cls: type[T], path: str | Path | None = None, table: dict[str, Any] | None = None) -> T:
    """Load the dataclass ``cls`` from its section of ``vsc.toml`` (or of ``path``/``table``)."""
    if cls not in _SECTIONS:
        raise ParameterError(f"{cls.__name__}: not a vsc parameter class")
    section, pos, nonneg = _SECTIONS[cls]
    p = Path(path) if path is not None else data_path()
    doc = table if table is not None else read_toml(p)
    if section not in doc:
        raise ParameterError(f"{p} [{section}]: missing section")
    obj = from_table(cls, doc[section], f"{p} [{section}]", positive=pos, nonnegative=nonneg)
    _validate(obj, f"{p} [{section}]")
    return obj


def load_all(path: str | Path | None = None) -> dict[str, Any]:
    """Every section of ``vsc.toml`` as ``{section: dataclass}``."""
    p = Path(path) if path is not None else data_path()
    doc = read_toml(p)
    return {sec: load(cls, p, doc) for cls, (sec, _, _) in _SECTIONS.items()}


def _validate(obj: Any, where: str) -> None:
    if isinstance(obj, ReferenceParams) and obj.mode not in ("eq4", "first_order", "static"):
        raise ParameterError(f"{where}.mode: expected eq4, first_order or static, got {obj.mode!r}")
    if isinstance(obj, ReferenceParams) and obj.k_us_source not in ("value", "plant"):
        raise ParameterError(f"{where}.k_us_source: expected value or plant, "
                             f"got {obj.k_us_source!r}")
    if isinstance(obj, MuEstimatorParams) and not obj.mu_min < obj.mu_max:
        raise ParameterError(f"{where}: mu_min must be < mu_max")
    if isinstance(obj, DistributorParams) and max(obj.eta_f, obj.eta_r, obj.eta_em) > 1:
        raise ParameterError(f"{where}: efficiencies must be <= 1")
    if isinstance(obj, StockParams) and obj.brake_blend not in ("envelope", "eq60", "none"):
        raise ParameterError(f"{where}.brake_blend: expected envelope, eq60 or none, "
                             f"got {obj.brake_blend!r}")
    if isinstance(obj, AbsTcsParams) and not (obj.abs_slip_off < obj.abs_slip_on
                                              and obj.tcs_slip_off < obj.tcs_slip_on):
        raise ParameterError(f"{where}: slip_off must be < slip_on (hysteresis)")
    if isinstance(obj, FuzzyParams) and obj.fig11_rows not in ("yaw_rate_error", "sideslip"):
        raise ParameterError(f"{where}.fig11_rows: expected yaw_rate_error or sideslip, "
                             f"got {obj.fig11_rows!r}")
    if isinstance(obj, FuzzyParams) and (obj.n_grid < 3 or obj.n_out < 21):
        raise ParameterError(f"{where}: n_grid must be >= 3 and n_out >= 21")
