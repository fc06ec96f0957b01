"""The campaign file: its distributions and fields, parsed and checked (a bad file raises
:class:`CampaignError`, one line naming the field). See ``docs/campaigns.md``."""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

NOISE_STREAM = 0x6E6F6973  # "nois": the noise-seed stream of SeedSequence([seed, NOISE_STREAM, i])
# chosen: a million runs is days of machine time here; larger plans are a typo (1e12 grew the
# parent by 150 MB/s while planning)
MAX_RUNS = 1_000_000
# Sensor-noise sanity (TOML units, per signal prefix): a standard deviation or |bias| beyond
# these is larger than the signal itself in any maneuver of the seed (yaw rate within about
# 60 deg/s, accelerations within 1.5 g, speeds within 250 kph, handwheel within 720 deg),
# so the "sensor" would measure noise only. chosen, per signal:
NOISE_MAX = {"r": 50.0, "p": 50.0, "ax": 15.0, "ay": 15.0, "vx": 50.0, "vy": 50.0,
             "beta": 20.0, "delta_sw": 180.0, "omega": 500.0}


class CampaignError(ValueError):
    """A campaign file or option that cannot be used (one-line message naming the field)."""


# ---------------------------------------------------------------------------------------
# distributions


DIST_KINDS = ("normal", "uniform", "choice", "fixed")


@dataclass(frozen=True)
class Dist:
    """One sampled quantity: ``normal`` (mean, std, clip = [lo, hi] truncates it:
    ``scipy.stats.truncnorm``), ``uniform``
    (lo, hi), ``choice`` (values, optional weights), ``fixed`` (value)."""

    kind: str
    mean: float = 0.0
    std: float = 0.0
    lo: float = 0.0
    hi: float = 0.0
    clip: tuple[float, float] | None = None
    values: tuple[Any, ...] = ()
    weights: tuple[float, ...] | None = None
    value: Any = None

    @property
    def varies(self) -> bool:
        if self.kind == "fixed":
            return False
        if self.kind == "normal":
            return self.std > 0
        if self.kind == "uniform":
            return self.hi > self.lo
        return len(set(self.values)) > 1

    def ppf(self, q: np.ndarray) -> np.ndarray:
        """The values at the quantiles ``q`` in [0, 1) (inverse CDF): how Latin hypercube
        and Sobol points become samples. A normal with ``clip`` is the truncated normal
        (``scipy.stats.truncnorm``): no probability mass piled on the bounds."""
        q = np.asarray(q, dtype=float)
        if self.kind == "normal":
            from scipy.stats import norm, truncnorm

            if self.std == 0:
                return np.full(q.shape, self.mean)
            if self.clip is not None:
                a, b = ((self.clip[0] - self.mean) / self.std, (self.clip[1] - self.mean) / self.std)
                return truncnorm.ppf(q, a, b, loc=self.mean, scale=self.std)
            return norm.ppf(q, loc=self.mean, scale=self.std)
        if self.kind == "uniform":
            return self.lo + (self.hi - self.lo) * q
        if self.kind == "fixed":
            return np.full(q.shape, self.value, dtype=object if isinstance(self.value, str) else float)
        w = np.asarray(self.weights if self.weights else [1.0] * len(self.values), dtype=float)
        cdf = np.cumsum(w / w.sum())
        idx = np.minimum(np.searchsorted(cdf, q, side="right"), len(self.values) - 1)
        out = np.array(self.values, dtype=object)[idx]
        return out if any(isinstance(v, str) for v in self.values) else out.astype(float)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "fixed":
            return np.full(n, self.value, dtype=object if isinstance(self.value, str) else float)
        if self.kind == "normal":
            if self.clip is not None and self.std > 0:  # truncated, not clamped
                return self.ppf(rng.random(n))
            return self.mean + self.std * rng.standard_normal(n)
        if self.kind == "uniform":
            return self.lo + (self.hi - self.lo) * rng.random(n)
        # choice: one uniform per sample (prefix-stable), mapped through the cumulative weights
        w = np.asarray(self.weights if self.weights else [1.0] * len(self.values), dtype=float)
        cdf = np.cumsum(w / w.sum())
        idx = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(self.values) - 1)
        vals = np.array(self.values, dtype=object)
        out = vals[idx]
        return out if any(isinstance(v, str) for v in self.values) else out.astype(float)

    def describe(self) -> str:
        if self.kind == "fixed":
            return f"fixed {self.value}"
        if self.kind == "normal":
            c = f", truncated to [{self.clip[0]:g}, {self.clip[1]:g}]" if self.clip else ""
            return f"normal(mean {self.mean:g}, std {self.std:g}{c})"
        if self.kind == "uniform":
            return f"uniform({self.lo:g}, {self.hi:g})"
        w = f", weights {list(self.weights)}" if self.weights else ""
        return f"choice {list(self.values)}{w}"


def _num(x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
        raise CampaignError(f"{where}: must be a finite number, got {x!r}")
    return float(x)


def parse_dist(raw: Any, where: str, *, strings: Sequence[str] | None = None,
               lo: float | None = None, hi: float | None = None) -> Dist:
    """A number (fixed), a string (fixed, when ``strings`` allows it) or an inline table with
    ``dist``. ``lo``/``hi`` bound every value the distribution can produce (checked here)."""
    def check_range(a: float, b: float, what: str) -> None:
        if lo is not None and a < lo:
            raise CampaignError(f"{where}: {what} {a:g} is below the smallest allowed {lo:g}")
        if hi is not None and b > hi:
            raise CampaignError(f"{where}: {what} {b:g} is above the largest allowed {hi:g}")

    if isinstance(raw, str):
        if strings is None or raw not in strings:
            raise CampaignError(f"{where}: expected a number or a {{dist = ...}} table, "
                                f"got {raw!r}" + (f" (known: {', '.join(strings)})"
                                                  if strings else ""))
        return Dist("fixed", value=raw)
    if not isinstance(raw, Mapping):
        v = _num(raw, where)
        check_range(v, v, "value")
        return Dist("fixed", value=v)
    kind = raw.get("dist")
    if kind not in DIST_KINDS:
        raise CampaignError(f"{where}.dist: must be one of {', '.join(DIST_KINDS)}, got {kind!r}")
    allowed = {"normal": {"mean", "std", "clip"}, "uniform": {"lo", "hi"},
               "choice": {"values", "weights"}, "fixed": {"value"}}[kind] | {"dist"}
    extra = sorted(set(raw) - allowed)
    if extra:
        raise CampaignError(f"{where}.{extra[0]}: not a field of a {kind} distribution "
                            f"(fields: {', '.join(sorted(allowed - {'dist'}))})")
    need = {"normal": ("mean", "std"), "uniform": ("lo", "hi"), "choice": ("values",),
            "fixed": ("value",)}[kind]
    for k in need:
        if k not in raw:
            raise CampaignError(f"{where}.{k}: missing (a {kind} distribution needs "
                                f"{', '.join(need)})")
    if kind == "normal":
        mean, std = _num(raw["mean"], f"{where}.mean"), _num(raw["std"], f"{where}.std")
        if std < 0:
            raise CampaignError(f"{where}.std: must be >= 0, got {std:g}")
        clip = None
        if "clip" in raw:
            c = raw["clip"]
            if not isinstance(c, list) or len(c) != 2:
                raise CampaignError(f"{where}.clip: must be [lo, hi]")
            a, b = _num(c[0], f"{where}.clip"), _num(c[1], f"{where}.clip")
            if not a <= b:
                raise CampaignError(f"{where}.clip: lo must be <= hi, got [{a:g}, {b:g}]")
            clip = (a, b)
            check_range(a, b, "clip")
        elif (lo is not None or hi is not None) and std > 0:
            raise CampaignError(f"{where}.clip: required (a normal distribution is unbounded; "
                                f"the allowed range is [{lo if lo is not None else '-inf'}, "
                                f"{hi if hi is not None else 'inf'}])")
        else:
            check_range(mean, mean, "mean")
        return Dist("normal", mean=mean, std=std, clip=clip)
    if kind == "uniform":
        a, b = _num(raw["lo"], f"{where}.lo"), _num(raw["hi"], f"{where}.hi")
        if not a <= b:
            raise CampaignError(f"{where}: uniform needs lo <= hi, got lo {a:g}, hi {b:g}")
        check_range(a, b, "range")
        return Dist("uniform", lo=a, hi=b)
    if kind == "fixed":
        return parse_dist(raw["value"], f"{where}.value", strings=strings, lo=lo, hi=hi)
    vals = raw["values"]
    if not isinstance(vals, list) or not vals:
        raise CampaignError(f"{where}.values: must be a non-empty list")
    if strings is not None and all(isinstance(v, str) for v in vals):
        bad = [v for v in vals if v not in strings]
        if bad:
            raise CampaignError(f"{where}.values: unknown {bad[0]!r} (known: {', '.join(strings)})")
        out_vals: tuple[Any, ...] = tuple(vals)
    else:
        out_vals = tuple(_num(v, f"{where}.values") for v in vals)
        check_range(min(out_vals), max(out_vals), "value")
    weights = None
    if "weights" in raw:
        w = raw["weights"]
        if not isinstance(w, list) or len(w) != len(vals):
            raise CampaignError(f"{where}.weights: must be a list as long as values")
        weights = tuple(_num(x, f"{where}.weights") for x in w)
        if min(weights) < 0 or sum(weights) <= 0:
            raise CampaignError(f"{where}.weights: must be >= 0 with a positive sum")
    return Dist("choice", values=out_vals, weights=weights)


# ---------------------------------------------------------------------------------------
# the campaign file

# Sensor noise: TOML key prefix -> (the controller input signals it applies to, unit suffix,
# factor to SI). Units are those of production sensors (yaw-rate gyro in deg/s, accelerometer in
# m/s^2, wheel-speed sensor in rpm, steering-angle sensor in handwheel degrees).
NOISE_UNITS: dict[str, tuple[tuple[str, ...], str, float]] = {
    "r": (("r",), "degs", math.pi / 180.0),
    "p": (("p",), "degs", math.pi / 180.0),
    "ax": (("ax",), "ms2", 1.0),
    "ay": (("ay",), "ms2", 1.0),
    "vx": (("vx",), "kph", 1.0 / 3.6),
    "vy": (("vy",), "kph", 1.0 / 3.6),
    "beta": (("beta",), "deg", math.pi / 180.0),
    "delta_sw": (("delta_sw",), "deg", math.pi / 180.0),
    "omega": (("omega_fl", "omega_fr", "omega_rl", "omega_rr"), "rpm", 2.0 * math.pi / 60.0),
    **{f"omega_{w}": ((f"omega_{w}",), "rpm", 2.0 * math.pi / 60.0)
       for w in ("fl", "fr", "rl", "rr")},
}

# Every sampled parameter, in the fixed sampling order: (section, key, bounds).
PARAMS: tuple[tuple[str, str, float | None, float | None], ...] = (
    ("vehicle", "mass_scale", 0.5, 2.0),
    ("vehicle", "cg_shift_m", -0.5, 0.5),
    ("vehicle", "izz_scale", 0.5, 2.0),
    ("friction", "mu", 0.05, 1.5),
    ("friction", "mu_scale", 0.1, 3.0),  # drawn once per wheel: mu_scale_fl .. mu_scale_rr
    ("friction", "tire_bx_scale", 0.2, 5.0),  # App. B Bx (slip stiffness shape), per wheel
    ("friction", "tire_by_scale", 0.2, 5.0),  # App. B By (cornering stiffness shape), per wheel
    ("friction", "split_mu_low", 0.05, 1.5),
    ("friction", "split_side", None, None),
    ("driver", "speed_kph", 1.0, 250.0),
    ("driver", "speed_offset_kph", -150.0, 150.0),
    ("driver", "steer_scale", 0.0, 3.0),
)
SPLIT_SIDES = ("left", "right", "none")
PER_WHEEL = ("mu_scale", "tire_bx_scale", "tire_by_scale")  # drawn once per wheel
WHEELS = ("fl", "fr", "rl", "rr")

_TOP = {"name", "description", "seed", "runs", "total_runs", "maneuvers", "controllers",
        "solvers", "powertrain", "mu_source", "exact_gap", "timeseries", "batch", "fast",
        "vehicle", "friction", "driver", "noise", "criteria", "sampling"}
SAMPLING = ("random", "latin", "sobol")  # plain random, Latin hypercube, scrambled Sobol
_CRITERIA = {"beta_dev_margin_deg": 0.5, "spin_beta_deg": 20.0}


@dataclass(frozen=True)
class Campaign:
    name: str
    seed: int
    samples: int  # parameter samples; each runs on every maneuver x config
    maneuvers: tuple[str, ...]  # built-in names or absolute paths
    maneuver_names: tuple[str, ...]
    configs: tuple[tuple[str, str], ...]  # (controller, solver or "")
    dists: dict[str, Dist]  # "section.key" -> distribution (absent: nominal)
    noise: tuple[tuple[str, str, Dist], ...]  # (prefix, "std"|"bias", dist in TOML units)
    powertrain: str = "hybrid"
    mu_source: str = "true"
    exact_gap: bool = False
    timeseries: bool = False
    fast: bool = True  # the compiled driver where it runs the case (experiments/sim/compiled_loop.py)
    batch: int = 0  # rows per KPI part (0: every batch of finished runs, see run_campaign)
    criteria: dict[str, float] = field(default_factory=lambda: dict(_CRITERIA))
    description: str = ""
    source: str = ""
    sampling: str = "random"  # random | latin | sobol (scipy.stats.qmc)

    @property
    def n_runs(self) -> int:
        return self.samples * len(self.maneuvers) * len(self.configs)

    def fingerprint(self) -> str:
        """Hash of everything that decides a run's samples and result, except the run count."""
        d = {"seed": self.seed, "maneuvers": list(self.maneuver_names),
             "configs": [list(c) for c in self.configs],
             "dists": {k: repr(v) for k, v in sorted(self.dists.items())},
             "noise": [[p, w, repr(d)] for p, w, d in self.noise],
             "powertrain": self.powertrain, "mu_source": self.mu_source,
             "exact_gap": self.exact_gap}
        if self.sampling != "random":  # random keeps the fingerprints of existing campaigns
            d["sampling"] = self.sampling
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def with_runs(self, runs: int) -> Campaign:
        import dataclasses

        if runs < 1:
            raise CampaignError(f"--runs: must be >= 1, got {runs}")
        per = len(self.maneuvers) * len(self.configs)
        if runs * per > MAX_RUNS:
            raise CampaignError(f"--runs: {runs} samples x {per} maneuver-configs is more than "
                                f"{MAX_RUNS} runs")
        return dataclasses.replace(self, samples=runs)


def _int(x: Any, where: str, lo: int = 0) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise CampaignError(f"{where}: must be an integer, got {x!r}")
    if x < lo:
        raise CampaignError(f"{where}: must be >= {lo}, got {x}")
    return x


def _str_list(raw: Any, where: str) -> list[str]:
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not raw or not all(isinstance(s, str) and s for s in raw):
        raise CampaignError(f"{where}: must be a non-empty list of names")
    if len(set(raw)) != len(raw):
        raise CampaignError(f"{where}: repeated name")
    return list(raw)


def parse_campaign(data: Mapping[str, Any], base_dir: str | Path = ".",
                   source: str = "<campaign>") -> Campaign:
    """A :class:`Campaign` from a parsed TOML table (maneuver files relative to ``base_dir``)."""
    from allocators import available
    from experiments.sim.maneuvers import ManeuverError, load_maneuver
    from experiments.sim.spec import CONTROLLERS, POWERTRAINS

    extra = sorted(set(data) - _TOP)
    if extra:
        raise CampaignError(f"{extra[0]}: unknown field (fields: {', '.join(sorted(_TOP))})")
    name = data.get("name", Path(source).stem)
    if (not isinstance(name, str) or not name or any(c in name for c in "/\\\0")
            or set(name) == {"."} or name != name.strip() or not name.isprintable()):
        raise CampaignError(f"name: must be a plain directory name (no /, no leading or "
                            f"trailing space, not . or ..), got {name!r}")
    if "seed" not in data:
        raise CampaignError("seed: missing (campaigns need an explicit seed)")
    seed = _int(data["seed"], "seed")
    if ("runs" in data) == ("total_runs" in data):
        raise CampaignError("runs: give exactly one of runs (samples per maneuver and config) "
                            "or total_runs")
    if "maneuvers" not in data:
        raise CampaignError("maneuvers: missing")
    mans = _str_list(data["maneuvers"], "maneuvers")
    resolved, names = [], []
    for i, m in enumerate(mans):
        target = m
        if m.endswith(".toml") or "/" in m:
            p = Path(m)
            target = str((Path(base_dir) / p).resolve() if not p.is_absolute() else p)
        try:
            mm = load_maneuver(target)
        except ManeuverError as exc:
            raise CampaignError(f"maneuvers[{i}]: {exc}") from None
        if mm.name in names:
            raise CampaignError(f"maneuvers[{i}]: maneuver name {mm.name!r} appears twice")
        resolved.append(target)
        names.append(mm.name)
    ctrls = _str_list(data.get("controllers", ["proposed"]), "controllers")
    for c in ctrls:
        if c not in CONTROLLERS:
            raise CampaignError(f"controllers: unknown {c!r} (known: {', '.join(CONTROLLERS)})")
    solvers = _str_list(data.get("solvers", ["active_set"]), "solvers")
    known = available()
    for s in solvers:
        if any(ch in s for ch in "/\\\0") or set(s) == {"."}:  # run ids become file paths
            raise CampaignError(f"solvers: {s!r} cannot name a results file (no / or \\, "
                                "not . or ..)")
        if s not in known:
            raise CampaignError(f"solvers: unknown allocator {s!r} (known: {', '.join(known)})")
    configs = tuple((c, s) for c in ctrls for s in (solvers if c == "proposed" else [""]))
    pt = data.get("powertrain", "hybrid")
    if pt not in POWERTRAINS:
        raise CampaignError(f"powertrain: unknown {pt!r} (known: {', '.join(POWERTRAINS)})")
    mu_source = data.get("mu_source", "true")
    if mu_source not in ("true", "estimated"):
        raise CampaignError(f"mu_source: must be 'true' or 'estimated', got {mu_source!r}")
    flags = {}
    for k in ("exact_gap", "timeseries", "fast"):
        v = data.get(k, k == "fast")
        if not isinstance(v, bool):
            raise CampaignError(f"{k}: must be true or false, got {v!r}")
        flags[k] = v
    batch = _int(data.get("batch", 0), "batch")
    per_run = len(resolved) * len(configs)
    if "runs" in data:
        samples = _int(data["runs"], "runs", 1)
    else:
        total = _int(data["total_runs"], "total_runs", 1)
        if total < per_run:
            raise CampaignError(f"total_runs: {total} is fewer than one sample of every maneuver "
                                f"and config ({per_run})")
        samples = total // per_run
    if samples * per_run > MAX_RUNS:
        raise CampaignError(f"runs: {samples} samples x {per_run} maneuver-configs = "
                            f"{samples * per_run} runs, more than the maximum {MAX_RUNS}")

    dists: dict[str, Dist] = {}
    sections = {sec for sec, _, _, _ in PARAMS}
    for sec in sections:
        tab = data.get(sec, {})
        if not isinstance(tab, Mapping):
            raise CampaignError(f"{sec}: must be a table [{sec}]")
        keys = {k: (lo, hi) for s, k, lo, hi in PARAMS if s == sec}
        for k in tab:
            if k not in keys:
                raise CampaignError(f"{sec}.{k}: unknown field (fields: {', '.join(keys)})")
        for k, (lo, hi) in keys.items():
            if k in tab:
                strings = SPLIT_SIDES if k == "split_side" else None
                dists[f"{sec}.{k}"] = parse_dist(tab[k], f"{sec}.{k}", strings=strings,
                                                 lo=lo, hi=hi)
    if "driver.speed_kph" in dists and "driver.speed_offset_kph" in dists:
        raise CampaignError("driver.speed_kph: give speed_kph or speed_offset_kph, not both")
    if "friction.split_side" in dists and "friction.split_mu_low" not in dists:
        raise CampaignError("friction.split_mu_low: required when split_side is given")
    if "friction.split_side" in dists:
        sd = dists["friction.split_side"]
        vals = sd.values if sd.kind == "choice" else (sd.value,)
        if not all(isinstance(v, str) for v in vals):
            raise CampaignError(f"friction.split_side: must be one of {', '.join(SPLIT_SIDES)}")

    noise: list[tuple[str, str, Dist]] = []
    ntab = data.get("noise", {})
    if not isinstance(ntab, Mapping):
        raise CampaignError("noise: must be a table [noise]")
    for key, raw in ntab.items():
        prefix, what, unit = _split_noise_key(key)
        _sig, want, _f = NOISE_UNITS[prefix]
        if unit != want:
            raise CampaignError(f"noise.{key}: {prefix} noise is given in {want} "
                                f"(write {prefix}_{what}_{want})")
        mx = NOISE_MAX["omega" if prefix.startswith("omega") else prefix]
        if what == "std":
            d = parse_dist(raw, f"noise.{key}", lo=0.0, hi=mx)
        else:
            d = parse_dist(raw, f"noise.{key}")
            _check_bias(d, mx, f"noise.{key}")
        noise.append((prefix, what, d))
    noise.sort(key=lambda t: (t[0], t[1]))

    crit = dict(_CRITERIA)
    ctab = data.get("criteria", {})
    if not isinstance(ctab, Mapping):
        raise CampaignError("criteria: must be a table [criteria]")
    for k, v in ctab.items():
        if k not in _CRITERIA:
            raise CampaignError(f"criteria.{k}: unknown field (fields: {', '.join(_CRITERIA)})")
        crit[k] = _num(v, f"criteria.{k}")
        if crit[k] < 0:
            raise CampaignError(f"criteria.{k}: must be >= 0")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise CampaignError("description: must be a string")
    sampling = data.get("sampling", "random")
    if sampling not in SAMPLING:
        raise CampaignError(f"sampling: must be one of {', '.join(SAMPLING)}, got {sampling!r}")
    return Campaign(sampling=sampling, name=name, seed=seed, samples=samples, maneuvers=tuple(resolved),
                    maneuver_names=tuple(names), configs=configs, dists=dists,
                    noise=tuple(noise), powertrain=pt, mu_source=mu_source,
                    exact_gap=flags["exact_gap"], timeseries=flags["timeseries"],
                    fast=flags["fast"], batch=batch,
                    criteria=crit, description=desc, source=source)


def _check_bias(d: Dist, mx: float, where: str) -> None:
    """A bias distribution whose typical values exceed the signal's sane range is refused."""
    vals = [d.value] if d.kind == "fixed" else list(d.values or ()) if d.kind == "choice" else []
    vals += [d.lo, d.hi] if d.kind == "uniform" else []
    vals += [abs(d.mean) + d.std] if d.kind == "normal" else []
    for v in vals:
        if isinstance(v, float) and abs(v) > mx:
            raise CampaignError(f"{where}: {v:g} is beyond the sane range +-{mx:g} of this "
                                "signal (the sensor would measure noise only)")


def _split_noise_key(key: str) -> tuple[str, str, str]:
    for what in ("std", "bias"):
        tag = f"_{what}_"
        if tag in key:
            prefix, unit = key.split(tag, 1)
            if prefix in NOISE_UNITS:
                return prefix, what, unit
            raise CampaignError(f"noise.{key}: unknown signal {prefix!r} "
                                f"(known: {', '.join(NOISE_UNITS)})")
    raise CampaignError(f"noise.{key}: expected <signal>_std_<unit> or <signal>_bias_<unit>, "
                        f"e.g. r_std_degs, ay_bias_ms2")


def load_campaign(path: str | Path, runs: int | None = None) -> Campaign:
    """Read and check a campaign file; ``runs`` overrides the file's sample count."""
    p = Path(path)
    if not p.is_file():
        raise CampaignError(f"{p}: campaign file not found")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: not valid TOML: {str(exc).splitlines()[0]}") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{p}: not a UTF-8 text file") from None
    try:
        c = parse_campaign(data, p.parent, str(p))
    except CampaignError as exc:
        raise CampaignError(f"{p.name}: {exc}") from None
    return c.with_runs(runs) if runs is not None else c

