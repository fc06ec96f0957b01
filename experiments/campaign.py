"""Robustness campaigns: Monte Carlo over sensor noise, vehicle parameters, friction and the
driver's inputs, on this machine (process pool) or a Dask cluster (the seed's Section 6.2).

A campaign file (TOML, see ``docs/campaigns.md``) names maneuvers, controllers, solvers and the
distributions of the per-run variations. :func:`load_campaign` parses and checks it (a bad file
raises :class:`CampaignError`, one line naming the field); :func:`plan` samples every parameter up
front (explicit seeds, paired design); :func:`run_campaign` runs what is not on disk yet and
streams the KPI rows to a Parquet dataset; :func:`write_report` computes the statistics and
writes ``report.md`` and the figures.

Sampling. Every sampled parameter has its own stream ``default_rng([seed, crc32(name)])`` and
draws one vector of ``n_samples`` values, in the fixed order of :data:`PARAMS`. The first ``k``
samples of a campaign are the samples of the same campaign run with ``runs = k``, so raising
``--runs`` on a resumed campaign extends it without changing the runs already done. Sample
``i`` is one "world" (mass, CG, friction, speed, noise seed, ...) shared by every maneuver,
controller and solver: comparisons are paired. The noise seed of sample ``i`` is
``SeedSequence([seed, NOISE_STREAM, i])``.

Storage (``out/``): ``campaign.json`` (the resolved campaign and its fingerprint),
``kpis/part-<seq>.parquet`` (one file per batch of finished runs, each written atomically),
``kpis/_index.json`` (parts and row counts, informative), ``runs/...parquet`` (time series, only
with ``timeseries = true``), ``report.md``, ``stats.csv``, ``paired.csv``, ``figs/*.png``. The
parts are the truth: on start the run ids found in them are skipped, the latest row of a run id
wins, and the parts are compacted into one at the end.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import sys
import time
import tomllib
import traceback
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments import outputs

log = logging.getLogger(__name__)

__all__ = [
    "CampaignError",
    "Campaign",
    "Dist",
    "RunOutcome",
    "NOISE_UNITS",
    "PARAMS",
    "load_campaign",
    "parse_campaign",
    "plan",
    "run_case",
    "run_campaign",
    "read_results",
    "done_run_ids",
    "compute_stats",
    "paired_comparisons",
    "write_report",
    "cmd_campaign",
]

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
KPI_DIR = "kpis"
RUNS_DIR = "runs"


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
    fast: bool = True  # the compiled loop where it supports the run (experiments/fastloop.py)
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
    from experiments.loop import CONTROLLERS, POWERTRAINS
    from experiments.maneuvers import ManeuverError, load_maneuver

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


# ---------------------------------------------------------------------------------------
# the plan: samples and run cases


def _stream(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def noise_seed(seed: int, sample: int) -> int:
    """The noise seed of sample ``sample`` (the same for every maneuver, controller, solver)."""
    return int(np.random.SeedSequence([seed, NOISE_STREAM, sample]).generate_state(1)[0])


def sample_parameters(c: Campaign) -> dict[str, np.ndarray]:
    """Every sampled quantity, ``n_samples`` values each, in the fixed order of :data:`PARAMS`
    then the noise keys. Keys: ``section.key`` (``friction.mu_scale_<w>``,
    ``friction.tire_bx_scale_<w>``, ``friction.tire_by_scale_<w>`` per wheel) and
    ``noise.<prefix>_<std|bias>_<unit>`` (TOML units)."""
    n = c.samples
    if c.sampling != "random":
        return _sample_qmc(c)
    out: dict[str, np.ndarray] = {}
    for sec, key, _lo, _hi in PARAMS:
        name = f"{sec}.{key}"
        d = c.dists.get(name)
        if d is None:
            continue
        if key in PER_WHEEL:
            for w in WHEELS:
                out[f"{name}_{w}"] = d.sample(_stream(c.seed, f"{name}_{w}"), n)
        else:
            out[name] = d.sample(_stream(c.seed, name), n)
    for prefix, what, d in c.noise:
        name = f"noise.{prefix}_{what}_{NOISE_UNITS[prefix][1]}"
        out[name] = d.sample(_stream(c.seed, name), n)
    return out


def _quantities(c: Campaign) -> list[tuple[str, Dist]]:
    """Every sampled quantity in the fixed order of :func:`sample_parameters`."""
    out: list[tuple[str, Dist]] = []
    for sec, key, _lo, _hi in PARAMS:
        name = f"{sec}.{key}"
        d = c.dists.get(name)
        if d is None:
            continue
        out += [(f"{name}_{w}", d) for w in WHEELS] if key in PER_WHEEL else [(name, d)]
    out += [(f"noise.{p}_{w}_{NOISE_UNITS[p][1]}", d) for p, w, d in c.noise]
    return out


def _sample_qmc(c: Campaign) -> dict[str, np.ndarray]:
    """Latin hypercube or scrambled Sobol points (``scipy.stats.qmc``, seeded by the
    campaign seed) over the quantities that vary, each mapped through its inverse CDF. Unlike
    plain random sampling, the points depend on the run count (a larger campaign is not a
    prefix-extension of a smaller one); Sobol balances best at a power of two."""
    import warnings

    from scipy.stats import qmc

    qs = _quantities(c)
    vary = [(k, d) for k, d in qs if d.varies]
    rng = np.random.default_rng([c.seed, zlib.crc32(b"qmc")])
    out: dict[str, np.ndarray] = {k: d.ppf(np.full(c.samples, 0.5)) for k, d in qs if not d.varies}
    if vary:
        eng = (qmc.LatinHypercube(d=len(vary), seed=rng) if c.sampling == "latin"
               else qmc.Sobol(d=len(vary), scramble=True, seed=rng))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Sobol's balance warning off powers of two
            pts = eng.random(c.samples)
        pts = np.clip(pts, 0.0, np.nextafter(1.0, 0.0))
        for j, (k, d) in enumerate(vary):
            out[k] = d.ppf(pts[:, j])
    return {k: out[k] for k, _ in qs}


def _param_column(name: str) -> str:
    """``friction.mu_scale_fl`` -> ``p_mu_scale_fl``; ``noise.r_std_degs`` -> ``p_r_std_degs``."""
    return "p_" + name.split(".", 1)[1]


def run_id(maneuver: str, controller: str, solver: str, sample: int) -> str:
    cfg = controller + (f"-{solver}" if solver else "")
    return f"{maneuver}/{cfg}/{sample:06d}"


def _case_for(c: Campaign, samples: Mapping[str, np.ndarray], i: int, mi: int,
              nominal: Mapping[str, tuple[tuple[float, ...], float]]) -> dict[str, Any]:
    """The variation of sample ``i`` on maneuver ``mi`` (without the config)."""
    mname = c.maneuver_names[mi]
    mu0, v0_kph = nominal[mname]

    def g(name: str, default: Any) -> Any:
        a = samples.get(name)
        if a is None:
            return default
        v = a[i]
        return v if isinstance(v, str) else float(v)

    mu = np.array(mu0, dtype=float)
    if "friction.mu" in samples:
        mu[:] = g("friction.mu", 1.0)
    side = g("friction.split_side", "left") if "friction.split_mu_low" in samples else "none"
    if side != "none":
        low = g("friction.split_mu_low", mu[0])
        mu[[0, 2] if side == "left" else [1, 3]] = low
    for k, w in enumerate(WHEELS):
        mu[k] *= g(f"friction.mu_scale_{w}", 1.0)
    mu = np.clip(mu, 0.05, 1.5)  # the maneuver files' range (plant tire sets)
    if "driver.speed_kph" in samples:
        speed = g("driver.speed_kph", v0_kph)
    else:
        speed = v0_kph + g("driver.speed_offset_kph", 0.0)
    speed = max(speed, 1.0)
    noise = []
    std_bias: dict[str, list[float]] = {}
    for prefix, what, _d in c.noise:
        unit = NOISE_UNITS[prefix][1]
        val = g(f"noise.{prefix}_{what}_{unit}", 0.0)
        std_bias.setdefault(prefix, [0.0, 0.0])[0 if what == "std" else 1] = val
    for prefix, (std, bias) in sorted(std_bias.items()):
        signals, _unit, f = NOISE_UNITS[prefix]
        for s in signals:
            noise.append((s, max(std, 0.0) * f, bias * f))
    tire = {}
    for key in ("tire_bx_scale", "tire_by_scale"):  # the plant's tires only (loop.Variation)
        if f"friction.{key}_fl" in samples:
            tire[key] = tuple(g(f"friction.{key}_{w}", 1.0) for w in WHEELS)
    params = {_param_column(k): (v[i] if isinstance(v[i], str) else float(v[i]))
              for k, v in samples.items()}
    params.update({f"p_mu_{w}": float(mu[k]) for k, w in enumerate(WHEELS)})
    params["p_mu_min"] = float(mu.min())
    params["p_speed0_kph"] = float(speed)
    return {
        "variation": {"mass_scale": g("vehicle.mass_scale", 1.0),
                      "cg_shift": g("vehicle.cg_shift_m", 0.0),
                      "izz_scale": g("vehicle.izz_scale", 1.0),
                      "mu": tuple(float(x) for x in mu), "speed_kph": float(speed),
                      "steer_scale": g("driver.steer_scale", 1.0), "noise": tuple(noise),
                      "seed": noise_seed(c.seed, i), **tire},
        "params": params,
    }


def plan(c: Campaign, out: str | Path | None = None,
         faults: Mapping[str, Any] | None = None) -> Iterator[dict[str, Any]]:
    """Every run case of the campaign, lazily, in a fixed order (sample, maneuver, config).

    A case is a small picklable dict: ``run_id``, ``sample``, ``maneuver`` (name or path),
    ``maneuver_name``, ``controller``, ``solver``, ``powertrain``, ``variation`` (keyword
    arguments of :class:`experiments.loop.Variation`, SI), ``params`` (the sampled values as
    report columns), ``exact_gap``, ``mu_source``, ``timeseries_path`` (or None), ``plugins``,
    ``fault`` (test hook, normally None)."""
    from experiments.maneuvers import load_maneuver

    samples = sample_parameters(c)
    nominal = {}
    for m, name in zip(c.maneuvers, c.maneuver_names, strict=True):
        mm = load_maneuver(m)
        nominal[name] = (tuple(mm.mu_per_wheel()), mm.speed * 3.6)
    faults = dict(faults or {})
    for i in range(c.samples):
        for mi, mname in enumerate(c.maneuver_names):
            base = _case_for(c, samples, i, mi, nominal)
            for ctrl, solver in c.configs:
                rid = run_id(mname, ctrl, solver, i)
                ts_path = None
                if c.timeseries and out is not None:
                    runs_dir = (Path(out) / RUNS_DIR).resolve()
                    ts = (runs_dir / f"{rid}.parquet").resolve()
                    if not ts.is_relative_to(runs_dir):  # never write outside --out
                        raise CampaignError(f"run {rid!r}: its time series would be written "
                                            f"outside {runs_dir}")
                    ts_path = str(Path(out) / RUNS_DIR / f"{rid}.parquet")
                yield {"run_id": rid, "sample": i, "maneuver": c.maneuvers[mi],
                       "maneuver_name": mname, "controller": ctrl, "solver": solver,
                       "powertrain": c.powertrain, "mu_source": c.mu_source,
                       "exact_gap": c.exact_gap, "fast": c.fast, "variation": base["variation"],
                       "params": base["params"], "timeseries_path": ts_path,
                       "plugins": (), "fault": faults.get(rid)}


# ---------------------------------------------------------------------------------------
# the run function (executes in a worker)


def _inject_fault(fault: Any) -> None:
    """Test hook: ``{"kind": "exit" | "exit_once" | "raise", "marker": path}``."""
    if not fault:
        return
    kind = fault.get("kind")
    if kind == "raise":
        raise RuntimeError("injected fault")
    if kind == "exit_once":
        marker = Path(fault["marker"])
        if marker.exists():
            return
        marker.write_text("killed once\n")
        os._exit(17)
    if kind == "exit":
        os._exit(17)


def run_case(case: Mapping[str, Any]) -> dict[str, Any]:
    """Simulate one case and return its flat row: ids, sampled parameters, ``status``
    (``ok``/``failed``), ``error`` (one line), ``wall_s``, ``worker_pid`` and every KPI
    (``alloc_status_counts`` as a JSON string). Never raises for a failed run."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "run_id": case["run_id"], "sample": int(case["sample"]),
        "maneuver": case["maneuver_name"], "controller": case["controller"],
        "solver": case["solver"], "powertrain": case["powertrain"],
        **case["params"], "status": "failed", "error": "", "wall_s": math.nan,
        "worker_pid": os.getpid(), "controller_used": "",
    }
    try:
        _inject_fault(case.get("fault"))
        from allocators import load_plugin
        from experiments.kpis import compute_kpis
        from experiments.loop import RunSpec, Variation, simulate

        for pl in case.get("plugins", ()):
            load_plugin(pl)
        v = dict(case["variation"])
        v["noise"] = tuple(tuple(x) for x in v["noise"])
        spec = RunSpec(case["maneuver"], case["controller"], case["solver"] or None,
                       case["powertrain"], mu_source=case["mu_source"],
                       exact_gap=bool(case["exact_gap"]), variation=Variation(**v))
        from experiments.fastloop import fast_path_supported, simulate_fast

        fast = bool(case.get("fast", True)) and fast_path_supported(spec)
        res = simulate_fast(spec) if fast else simulate(spec)
        row["fast_path"] = fast
        kpis = compute_kpis(res.timeseries, res.meta)
        g = res.meta.get("alloc_guard") or {}
        if g:  # the loop's checks of every allocator call (experiments/alloc_guard.py)
            from experiments.alloc_guard import FAILED_SHARE_FLAG

            kpis["alloc_failed"] = float(g["failed"])
            kpis["alloc_clipped"] = float(g["clipped"])
            kpis["alloc_deadline_misses"] = float(g["deadline_misses"])
            kpis["alloc_suspect"] = bool(g["calls"] and g["failed"] > FAILED_SHARE_FLAG * g["calls"])
            kpis["alloc_first_failure"] = g["reasons"][0]["reason"] if g["reasons"] else ""
        if case.get("timeseries_path"):
            from experiments.columns import field_metadata

            outputs.write_parquet(case["timeseries_path"], res.timeseries,
                                  {"run_id": case["run_id"], "provenance": json.dumps(
                                      outputs.provenance(case["run_id"]), sort_keys=True)},
                                  field_meta=field_metadata)
        del res
        kpis["alloc_status_counts"] = json.dumps(kpis.get("alloc_status_counts") or {},
                                                 sort_keys=True)
        row.update(kpis)
        row["status"] = "ok"
    except (Exception, SystemExit) as exc:  # a failed run is recorded; the campaign goes on
        row["error"] = _one_line(exc)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _one_line(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    msg = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {msg}{where}"[:500]


# ---------------------------------------------------------------------------------------
# the KPI dataset on disk


def _kpi_schema_types() -> dict[str, Any]:
    import pyarrow as pa

    from experiments.kpis import KPI_KEYS

    types: dict[str, Any] = {k: pa.float64() for k in KPI_KEYS}
    types["alloc_flops_exact"] = pa.bool_()
    types["alloc_status_counts"] = pa.string()
    for k in ("run_id", "maneuver", "controller", "solver", "powertrain", "status", "error",
              "controller_used", "p_split_side", "alloc_first_failure"):
        types[k] = pa.string()
    types["alloc_suspect"] = pa.bool_()
    types["sample"] = pa.int64()
    types["worker_pid"] = pa.int64()
    types["wall_s"] = pa.float64()
    return types


def _rows_table(rows: Sequence[Mapping[str, Any]]):
    import pyarrow as pa

    types = _kpi_schema_types()
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    arrays = {}
    for k in cols:
        vals = [r.get(k) for r in rows]
        vals = [None if isinstance(v, float) and not math.isfinite(v) else v for v in vals]
        t = types.get(k)
        if t is None:
            if all(v is None or isinstance(v, str) for v in vals):
                t = pa.string()
            elif all(v is None or isinstance(v, bool) for v in vals):
                t = pa.bool_()
            else:
                t = pa.float64()
                vals = [None if v is None or isinstance(v, str) else float(v) for v in vals]
        if t == pa.float64():
            vals = [None if v is None else float(v) for v in vals]
        arrays[k] = pa.array(vals, type=t)
    return pa.table(arrays)


class KpiStore:
    """Append-only Parquet dataset of KPI rows under ``out/kpis/`` (see the module docstring).

    Every part carries ``alloc_bench_kpis = "1"`` (and the campaign fingerprint) in its
    schema metadata. A file named like a part that is not one of ours (no ``run_id`` string
    column, or another campaign's fingerprint) is refused with :class:`CampaignError`; a part
    that cannot be read is reported by name in :attr:`damaged`, kept on disk untouched, and
    its runs count as not done (they are re-run). Compaction removes only the parts it read.
    """

    def __init__(self, out: str | Path, fingerprint: str | None = None,
                 create: bool = True) -> None:
        self.dir = Path(out) / KPI_DIR
        self.fingerprint = fingerprint
        if create:
            self.dir.mkdir(parents=True, exist_ok=True)
        self._seq = max((self._seq_of(p) for p in self.parts()), default=-1) + 1
        self.damaged: dict[str, str] = {}

    @staticmethod
    def _seq_of(p: Path) -> int:
        try:
            return int(p.stem.split("-")[1])
        except (IndexError, ValueError):
            return -1

    def parts(self) -> list[Path]:
        if not self.dir.is_dir():
            return []
        return sorted((p for p in self.dir.glob("part-*.parquet")), key=self._seq_of)

    def _metadata(self) -> dict[bytes, bytes]:
        md = {b"alloc_bench_kpis": b"1",
              b"provenance": json.dumps(outputs.provenance(self.fingerprint),
                                        sort_keys=True).encode()}
        if self.fingerprint:
            md[b"fingerprint"] = self.fingerprint.encode()
        return md

    def append(self, rows: Sequence[Mapping[str, Any]]) -> Path | None:
        if not rows:
            return None
        import pyarrow.parquet as pq

        path = self.dir / f"part-{self._seq:08d}.parquet"
        self._seq += 1
        t = _rows_table(rows)
        t = t.replace_schema_metadata(self._metadata())
        with outputs.atomic_path(path) as tmp:
            pq.write_table(t, tmp, compression="zstd")
        return path

    def write_index(self) -> None:
        import pyarrow.parquet as pq

        parts = {}
        for p in self.parts():
            with contextlib.suppress(Exception):
                parts[p.name] = pq.read_metadata(p).num_rows
        outputs.write_json(self.dir / "_index.json",
                           {"parts": parts, "rows": sum(parts.values()),
                            "damaged": dict(self.damaged)})

    def _read_part(self, p: Path):
        """The part's table, or None when it is damaged (recorded); foreign: CampaignError."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            t = pq.read_table(p)
        except Exception as exc:  # torn, truncated, not Parquet at all
            msg = str(exc).splitlines()[0] if str(exc) else ""
            self.damaged[p.name] = f"{type(exc).__name__}: {msg}"[:200]
            return None
        md = t.schema.metadata or {}
        rel = f"{KPI_DIR}/{p.name}"
        if "run_id" not in t.column_names or not pa.types.is_string(t.schema.field("run_id").type):
            raise CampaignError(f"{rel}: not a KPI part of alloc-bench (no run_id text column); "
                                "move it out of the results directory")
        fp = md.get(b"fingerprint")
        if self.fingerprint and fp is not None and fp.decode() != self.fingerprint:
            raise CampaignError(f"{rel}: belongs to another campaign (fingerprint "
                                f"{fp.decode()}); move it out of the results directory")
        if t.column("run_id").null_count:
            raise CampaignError(f"{rel}: has rows without a run_id; not written by alloc-bench")
        return t

    def read(self, columns: Sequence[str] | None = None, with_parts: bool = False):
        """All rows as one pyarrow Table, the latest row per run id (None when empty)."""
        import pyarrow as pa

        tables, read_parts = [], []
        for p in self.parts():
            t = self._read_part(p)
            if t is None:
                continue
            read_parts.append(p)
            if columns is not None:
                t = t.select([c for c in columns if c in t.column_names])
            tables.append(t.replace_schema_metadata(None))
        if not tables:
            return (None, read_parts) if with_parts else None
        t = pa.concat_tables(tables, promote_options="permissive")
        ids = t.column("run_id").to_pylist()
        last: dict[str, int] = {}
        for k, rid in enumerate(ids):
            last[rid] = k
        if len(last) != len(ids):
            t = t.take(pa.array(sorted(last.values())))
        return (t, read_parts) if with_parts else t

    def compact(self) -> None:
        """Merge every readable part into one (written before those parts are removed: a
        kill in between leaves duplicates, which :meth:`read` resolves). Damaged parts are
        left where they are."""
        import pyarrow.parquet as pq

        if len(self.parts()) <= 1:
            return
        t, read_parts = self.read(with_parts=True)
        if t is None or len(read_parts) <= 1:
            return
        path = self.dir / f"part-{self._seq:08d}.parquet"
        self._seq += 1
        t = t.replace_schema_metadata(self._metadata())
        with outputs.atomic_path(path) as tmp:
            pq.write_table(t, tmp, compression="zstd")
        for p in read_parts:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()

    def damage_note(self) -> str:
        if not self.damaged:
            return ""
        names = ", ".join(f"{KPI_DIR}/{k} ({v})" for k, v in sorted(self.damaged.items()))
        return (f"damaged KPI part(s) kept untouched and not read: {names}; the runs they held "
                "are not counted as done and are re-run")


def done_run_ids(out: str | Path, retry_failed: bool = False,
                 store: KpiStore | None = None) -> set[str]:
    """Run ids recorded under ``out`` (ok and failed; only ok ones with ``retry_failed``)."""
    store = store or KpiStore(out, create=False)
    t = store.read(["run_id", "status"])
    if t is None:
        return set()
    ids, st = t.column("run_id").to_pylist(), t.column("status").to_pylist()
    return {i for i, s in zip(ids, st, strict=True) if s == "ok" or not retry_failed}


def read_results(out: str | Path) -> dict[str, np.ndarray]:
    """The KPI rows under ``out`` as ``{column: numpy array}`` (latest row per run id)."""
    t = KpiStore(out, create=False).read()
    if t is None:
        return {}
    return {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}


# ---------------------------------------------------------------------------------------
# executors


@dataclass
class RunOutcome:
    """What :func:`run_campaign` did: counts, and whether every run of the plan is on disk."""

    total: int
    skipped: int
    ok: int = 0
    failed: int = 0
    lost: int = 0  # in flight when a worker or the pool died (re-run to resume)
    wall_s: float = 0.0
    complete: bool = False
    message: str = ""
    failures: list[tuple[str, str]] = field(default_factory=list)
    damaged: dict[str, str] = field(default_factory=dict)  # KPI part name -> why unreadable


class _Progress:
    """The default comparison's rich progress bar on a terminal (runs done, failed, rate,
    time left); a plain line every 10 s otherwise (logs, CI)."""

    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.quiet = total, quiet
        self.done = self.failed = 0
        self.t0 = self.last = time.perf_counter()
        self._bar = None
        if not quiet and total and sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("[bold]alloc-bench campaign"), BarColumn(),
                                 MofNCompleteColumn(), TextColumn("{task.fields[failed]} failed"),
                                 TimeRemainingColumn(), transient=True)
            self._bar.start()
            self._task = self._bar.add_task("runs", total=total, failed=0)

    def update(self, ok: bool) -> None:
        self.done += 1
        self.failed += 0 if ok else 1
        if self._bar is not None:
            self._bar.update(self._task, advance=1, failed=self.failed)
            return
        now = time.perf_counter()
        if self.quiet or (now - self.last < 10.0 and self.done != self.total):
            return
        self.last = now
        rate = self.done / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        print(f"[campaign] {self.done}/{self.total} runs ({self.failed} failed), "
              f"{rate:.2f} runs/s, ETA {eta:.0f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def _check_out(c: Campaign, out: Path) -> None:
    """Refuse an ``out`` that holds a different campaign or an unreadable ``campaign.json``
    (nothing is written here)."""
    meta = out / "campaign.json"
    fp = c.fingerprint()
    if meta.exists() or meta.is_symlink():
        try:
            old = outputs.read_json(meta)
        except (OSError, ValueError) as exc:
            raise CampaignError(f"--out {out}: campaign.json is unreadable ({type(exc).__name__}"
                                "); it records which campaign the results belong to: restore "
                                "it or use another --out") from None
        if not isinstance(old, dict) or not isinstance(old.get("fingerprint"), str):
            raise CampaignError(f"--out {out}: campaign.json has no fingerprint; restore it or "
                                "use another --out")
        if old["fingerprint"] != fp:
            raise CampaignError(f"--out {out}: holds results of a different campaign (seed, "
                                f"maneuvers, configs or distributions changed); use another --out")

def _write_meta(c: Campaign, out: Path) -> None:
    """Write ``campaign.json`` (the resolved campaign and its fingerprint)."""
    meta = out / "campaign.json"
    fp = c.fingerprint()
    outputs.write_json(meta, {
        "name": c.name, "source": c.source, "seed": c.seed, "samples": c.samples,
        "fingerprint": fp, "maneuvers": list(c.maneuver_names),
        "configs": [list(x) for x in c.configs], "powertrain": c.powertrain,
        "dists": {k: d.describe() for k, d in c.dists.items()},
        "noise": [[p, w, d.describe()] for p, w, d in c.noise], "criteria": c.criteria,
        "exact_gap": c.exact_gap, "timeseries": c.timeseries,
    })


def run_campaign(c: Campaign, out: str | Path, *, executor: str = "local", jobs: int | None = None,
                 scheduler: str | None = None, client: Any = None, plugins: Sequence[str] = (),
                 retry_failed: bool = False, quiet: bool = False,
                 faults: Mapping[str, Any] | None = None) -> RunOutcome:
    """Run every case of ``c`` not yet recorded under ``out``; rows stream to ``out/kpis/``.

    ``executor``: ``local`` (process pool of ``jobs`` workers, default the core count) or
    ``dask`` (``client`` if given, else ``Client(scheduler)``, else a LocalCluster of ``jobs``
    single-threaded worker processes). At most ``2 * workers`` runs are in flight, so memory
    stays flat. A run that raises is recorded as failed; a worker process that dies takes the
    runs in flight with it (local: the campaign stops, ``complete`` is False, and a re-run
    resumes; dask: the scheduler reschedules them on the other workers).
    """
    if executor not in ("local", "dask"):
        raise CampaignError(f"--executor: must be local or dask, got {executor!r}")
    out = Path(out)
    _check_out(c, out)
    probe = KpiStore(out, c.fingerprint(), create=False)
    done = done_run_ids(out, retry_failed, store=probe)  # foreign parts: CampaignError here
    out.mkdir(parents=True, exist_ok=True)
    _write_meta(c, out)
    store = KpiStore(out, c.fingerprint())
    faults = dict(faults or {})
    plugins = tuple(plugins)

    def todo() -> Iterator[dict[str, Any]]:
        for case in plan(c, out, faults):
            if case["run_id"] not in done:
                case["plugins"] = plugins
                yield case

    n_todo = c.n_runs - len(done & _all_ids(c))
    res = RunOutcome(total=c.n_runs, skipped=c.n_runs - n_todo, damaged=dict(probe.damaged))
    if probe.damaged:
        log.warning("campaign: %s (%d runs to do)", probe.damage_note(), n_todo)
    prog = _Progress(n_todo, quiet)
    t0 = time.perf_counter()
    buf: list[dict[str, Any]] = []
    last_flush = time.perf_counter()
    batch = c.batch

    def on_row(row: dict[str, Any]) -> None:
        nonlocal last_flush
        buf.append(row)
        if row["status"] == "ok":
            res.ok += 1
        else:
            res.failed += 1
            res.failures.append((row["run_id"], row["error"]))
        prog.update(row["status"] == "ok")

    def flush(force: bool = False) -> None:
        nonlocal last_flush
        if buf and (force or not batch or len(buf) >= batch
                    or time.perf_counter() - last_flush > 5.0):
            store.append(buf)
            buf.clear()
            last_flush = time.perf_counter()
            if len(store.parts()) > 256:
                store.compact()

    try:
        n_jobs = (os.cpu_count() or 1) if jobs is None else check_jobs(jobs)
        n_jobs = max(1, min(n_jobs, n_todo))  # never more workers than runs to do
        if executor == "local":
            _run_local(todo(), n_jobs, on_row, flush, res)
        else:
            _run_dask(todo(), n_jobs, scheduler, client, on_row, flush, res)
    finally:
        prog.close()
        flush(force=True)
        store.compact()
        store.write_index()
        res.wall_s = time.perf_counter() - t0
    res.complete = len(done_run_ids(out, store=store) & _all_ids(c)) == c.n_runs
    if not res.complete and not res.message:
        res.message = "campaign incomplete; re-run the same command to resume"
    if store.damaged:
        res.damaged.update(store.damaged)
        res.message = (res.message + "; " if res.message else "") + store.damage_note()
    return res


def _all_ids(c: Campaign) -> set[str]:
    return {run_id(m, ctrl, s, i) for i in range(c.samples) for m in c.maneuver_names
            for ctrl, s in c.configs}


def _worker_init(parent: int) -> None:
    """Local pool worker: die with the parent (Linux PR_SET_PDEATHSIG), so a parent killed
    with SIGKILL leaves no orphaned workers; elsewhere a best effort."""
    import signal

    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def _run_local(cases: Iterator[dict[str, Any]], jobs: int, on_row: Callable, flush: Callable,
               res: RunOutcome) -> None:
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    if jobs < 1:
        raise CampaignError(f"--jobs: must be >= 1, got {jobs}")
    window = 2 * jobs
    pending: dict[Any, str] = {}

    def collect(futures: Iterable[Any]) -> bool:
        """Record the finished futures; True when the pool broke."""
        broken = False
        for f in list(futures):
            pending.pop(f, None)
            try:
                on_row(f.result())
            except BrokenProcessPool:
                broken = True
                res.lost += 1
        return broken

    with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init,
                             initargs=(os.getpid(),)) as pool:
        it = iter(cases)
        exhausted = False
        try:
            while True:
                broken = False
                while not exhausted and len(pending) < window:
                    case = next(it, None)
                    if case is None:
                        exhausted = True
                        break
                    try:
                        pending[pool.submit(run_case, case)] = case["run_id"]
                    except BrokenProcessPool:
                        broken = True
                        break
                if not pending and not broken:
                    break
                if not broken:
                    finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                    broken = collect(finished)
                if broken:  # keep what finished, count the rest as lost
                    wait(pending, timeout=5.0)
                    collect([f for f in pending if f.done()])
                    res.lost += len(pending)
                    flush(force=True)
                    res.message = (f"a worker process died; {res.lost} runs in flight were not "
                                   f"recorded; re-run the same command to resume")
                    pool.shutdown(wait=False, cancel_futures=True)
                    return
                flush()
        except KeyboardInterrupt:
            for f in pending:
                f.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            res.lost += len(pending)
            raise


def _run_dask(cases: Iterator[dict[str, Any]], jobs: int, scheduler: str | None, client: Any,
              on_row: Callable, flush: Callable, res: RunOutcome) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover
        raise CampaignError("--executor dask: needs dask.distributed "
                            "(pip install 'dask[distributed]')") from None
    with contextlib.ExitStack() as stack:
        if client is None:
            if scheduler:
                try:
                    client = stack.enter_context(Client(scheduler, timeout="20s"))
                except (OSError, TimeoutError, ValueError, TypeError) as exc:
                    raise CampaignError(f"--scheduler {scheduler}: cannot connect "
                                        f"({type(exc).__name__})") from None
            else:
                cluster = stack.enter_context(LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True,
                    dashboard_address=None, silence_logs=40))
                client = stack.enter_context(Client(cluster))
        nthreads = sum(client.nthreads().values()) or jobs
        window = 2 * nthreads
        it = iter(cases)
        ac = as_completed()
        rids: dict[str, str] = {}  # future key -> run id

        def submit(case: dict[str, Any]) -> None:
            fut = client.submit(run_case, case, pure=False,
                                key=f"campaign-run-{case['run_id']}-{os.urandom(4).hex()}")
            rids[fut.key] = case["run_id"]
            ac.add(fut)

        for _ in range(window):
            case = next(it, None)
            if case is None:
                break
            submit(case)
        try:
            for fut in ac:
                rid = rids.pop(fut.key)
                try:
                    row = fut.result()
                except Exception as exc:  # KilledWorker: the run killed every worker it met
                    row = _failed_row(rid, exc)
                on_row(row)
                fut.release()
                flush()
                case = next(it, None)
                if case is not None:
                    submit(case)
        except KeyboardInterrupt:
            res.lost += ac.count()
            raise


def _failed_row(rid: str, exc: BaseException) -> dict[str, Any]:
    parts = rid.split("/")
    ctrl, _, solver = parts[1].partition("-")
    return {"run_id": rid, "sample": int(parts[2]), "maneuver": parts[0], "controller": ctrl,
            "solver": solver, "status": "failed", "error": _one_line(exc), "wall_s": math.nan}


# ---------------------------------------------------------------------------------------
# statistics


# KPIs where a smaller value is worse (the worst case is the minimum)
_LOWER_IS_WORSE = ("rollover_margin", "shaft_stress_margin", "i_batt_min_a", "rollover_ay")
_NOT_KPIS = {"sample", "worker_pid", "wall_s", "alloc_flops_exact", "duration_s", "n_steps",
             "alloc_suspect"}
_ID_COLS = ("run_id", "maneuver", "controller", "solver", "powertrain", "status", "error",
            "controller_used", "alloc_status_counts", "alloc_first_failure")
MAIN_KPIS = ("beta_max_deg", "beta_dev_max_deg", "r_err_rms_degs", "r_err_max_degs",
             "vx_err_max_kph", "e_total_kj", "slip_max", "path_dev_max_m", "alloc_ns_p99")


def _cfg_label(ctrl: str, solver: str) -> str:
    return ctrl + (f"-{solver}" if solver else "")


def _kpi_columns(cols: Mapping[str, np.ndarray]) -> list[str]:
    out = []
    for k, v in cols.items():
        if k in _ID_COLS or k in _NOT_KPIS or k.startswith("p_"):
            continue
        if np.asarray(v).dtype.kind in "fiu":
            out.append(k)
    return out


def _param_columns(cols: Mapping[str, np.ndarray]) -> list[str]:
    return [k for k, v in cols.items() if k.startswith("p_") and np.asarray(v).dtype.kind in "fiu"]


def loss_of_control(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float]) -> np.ndarray:
    """Per row: sideslip over Eq 7 by more than ``beta_dev_margin_deg`` (beta_dev_max_deg is
    None/NaN when never over: not a loss), or |beta| over ``spin_beta_deg`` (a spin)."""
    dev = np.nan_to_num(np.asarray(cols["beta_dev_max_deg"], dtype=float), nan=0.0)
    beta = np.nan_to_num(np.asarray(cols["beta_max_deg"], dtype=float), nan=0.0)
    return (dev > criteria["beta_dev_margin_deg"]) | (beta > criteria["spin_beta_deg"])


def compute_stats(cols: Mapping[str, np.ndarray],
                  criteria: Mapping[str, float]) -> list[dict[str, Any]]:
    """One row per (maneuver, config, KPI) and one summary row per (maneuver, config).

    KPI rows: ``n`` (ok runs with a finite value), ``median``, ``p5``, ``p95``, ``worst``
    (max; min for margins and charge current). Summary rows (``kpi = "_summary"``): runs, ok,
    failed, loss-of-control rate over ok runs, fallback rate (share of ok runs with at least one
    allocator fallback) and fallback share of all allocation calls, allocation time
    percentiles over every run (median of the per-run medians, p95 and max of the per-run p99).
    """
    if not cols:
        return []
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    kpis = _kpi_columns(cols)
    loc = loss_of_control(cols, criteria) if "beta_dev_max_deg" in cols else np.zeros(len(ok), bool)
    rows: list[dict[str, Any]] = []
    for m in sorted(set(man)):
        for c, s in sorted({(a, b) for a, b, mm in zip(ctrl, sol, man, strict=True) if mm == m}):
            sel = (man == m) & (ctrl == c) & (sol == s)
            sok = sel & ok
            nok = int(sok.sum())
            base = {"maneuver": m, "config": _cfg_label(c, s), "controller": c, "solver": s}
            fb = np.nan_to_num(np.asarray(cols.get("alloc_fallbacks", np.zeros(len(ok))),
                                          dtype=float)[sok])
            calls = np.nan_to_num(np.asarray(cols.get("alloc_calls", np.zeros(len(ok))),
                                             dtype=float)[sok])
            summ = {**base, "kpi": "_summary", "runs": int(sel.sum()), "ok": nok,
                    "failed": int((sel & ~ok).sum()),
                    "loc_rate": float(loc[sok].mean()) if nok else math.nan,
                    "fallback_run_rate": float((fb > 0).mean()) if nok else math.nan,
                    "fallback_call_share": float(fb.sum() / calls.sum()) if calls.sum() else
                    math.nan}
            for key, src, q in (("alloc_ns_p50", "alloc_ns_median", 50),
                                ("alloc_ns_p95_of_p99", "alloc_ns_p99", 95),
                                ("alloc_ns_max", "alloc_ns_max", 100)):
                v = np.asarray(cols.get(src, np.full(len(ok), np.nan)), dtype=float)[sok]
                v = v[np.isfinite(v)]
                summ[key] = float(np.percentile(v, q)) if v.size else math.nan
            rows.append(summ)
            for k in kpis:
                v = np.asarray(cols[k], dtype=float)[sok]
                v = v[np.isfinite(v)]
                r = {**base, "kpi": k, "n": int(v.size)}
                if v.size:
                    p5, med, p95 = np.percentile(v, [5, 50, 95])
                    worst = v.min() if k in _LOWER_IS_WORSE else v.max()
                    r.update(median=float(med), p5=float(p5), p95=float(p95), worst=float(worst))
                rows.append(r)
    return rows


def bootstrap_median_ci(d: np.ndarray, rng: np.random.Generator, n_boot: int = 1000,
                        level: float = 0.95) -> tuple[float, float]:
    """BCa bootstrap CI of the median of ``d`` (the paired differences), by
    ``scipy.stats.bootstrap`` (bias-corrected and accelerated: better coverage than the
    percentile interval for the skewed KPI differences). Constant data: the point itself."""
    import warnings

    from scipy.stats import bootstrap

    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return math.nan, math.nan
    if d.size == 1 or np.all(d == d[0]):
        return float(d[0]), float(d[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BCa's degenerate-jackknife warning: handled below
        res = bootstrap((d,), np.median, n_resamples=n_boot, confidence_level=level,
                        method="BCa", random_state=rng, vectorized=True)
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa undefined (ties): percentile
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = bootstrap((d,), np.median, n_resamples=n_boot, confidence_level=level,
                            method="percentile", random_state=rng, vectorized=True)
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return lo, hi


def paired_comparisons(cols: Mapping[str, np.ndarray], seed: int,
                       kpis: Sequence[str] | None = None, n_boot: int = 1000,
                       order: Sequence[tuple[str, str]] | None = None) -> list[dict[str, Any]]:
    """Paired differences between configs on the same samples, per maneuver.

    For every pair (A, B) of configs with A before B in ``order`` (the campaign's configs:
    controllers then solvers, file order; without it alphabetical) and every KPI: the samples
    where both runs are ok and both values finite; ``d = B - A`` per sample; ``n``, ``median``
    of d, its 95% BCa bootstrap CI (scipy.stats.bootstrap) (``n_boot`` resamples,
    ``default_rng([seed, 1])``), and ``b_worse`` = share of samples with d > 0 (for margins,
    d < 0). A KPI None on one side (e.g. beta_dev_max_deg when never over Eq 7) counts as 0 for
    ``beta_dev_max_deg`` and is skipped otherwise."""
    if not cols:
        return []
    rng = np.random.default_rng([seed, 1])
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    sample = np.asarray(cols["sample"]).astype(int)
    kp = list(kpis) if kpis is not None else _kpi_columns(cols)
    out: list[dict[str, Any]] = []
    for m in sorted(set(man)):
        cfgs = sorted(set(zip(ctrl, sol, strict=True)))
        if order:  # the campaign's order: controllers, then solvers, as in the file
            rank = {tuple(cf): k for k, cf in enumerate(order)}
            cfgs.sort(key=lambda cf: (rank.get(cf, len(rank)), cf))
        cfgs = [cf for cf in cfgs if np.any((man == m) & (ctrl == cf[0]) & (sol == cf[1]))]
        for i in range(len(cfgs)):
            for j in range(i + 1, len(cfgs)):
                (ca, sa), (cb, sb) = cfgs[i], cfgs[j]
                ia = np.flatnonzero((man == m) & (ctrl == ca) & (sol == sa) & ok)
                ib = np.flatnonzero((man == m) & (ctrl == cb) & (sol == sb) & ok)
                common, pa_, pb_ = np.intersect1d(sample[ia], sample[ib], return_indices=True)
                ra, rb = ia[pa_], ib[pb_]
                for k in kp:
                    va = np.asarray(cols[k], dtype=float)[ra]
                    vb = np.asarray(cols[k], dtype=float)[rb]
                    if k == "beta_dev_max_deg":
                        va, vb = np.nan_to_num(va), np.nan_to_num(vb)
                    fin = np.isfinite(va) & np.isfinite(vb)
                    d = vb[fin] - va[fin]
                    lo, hi = bootstrap_median_ci(d, rng, n_boot)
                    worse = (d < 0) if k in _LOWER_IS_WORSE else (d > 0)
                    out.append({"maneuver": m, "a": _cfg_label(ca, sa), "b": _cfg_label(cb, sb),
                                "kpi": k, "n": int(d.size),
                                "median": float(np.median(d)) if d.size else math.nan,
                                "ci_lo": lo, "ci_hi": hi,
                                "b_worse": float(worse.mean()) if d.size else math.nan})
    return out


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (``scipy.stats.spearmanr``) over the finite pairs; NaN when
    either side is constant or fewer than 3 pairs."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    f = np.isfinite(x) & np.isfinite(y)
    if f.sum() < 3 or np.ptp(x[f]) == 0 or np.ptp(y[f]) == 0:
        return math.nan
    return float(spearmanr(x[f], y[f]).statistic)


# ---------------------------------------------------------------------------------------
# report and figures


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _styled_figures(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float], figs: Path,
                    c: Campaign | None) -> list[Path]:
    """:func:`_figures` in the paper style of ``experiments.figures`` (fonts >= 7 pt, two
    columns wide, one colour per allocator, readable names)."""
    from matplotlib import rc_context

    from experiments.figure_style import STYLE

    with rc_context(STYLE):
        return _figures(cols, criteria, figs, c)


def _cfg_name(controller: str, solver: str) -> str:
    from experiments.figures import Run, display_name

    return display_name(Run("", controller, solver or None, None, Path(".")))


def _cfg_color(controller: str, solver: str):
    from experiments.figures import Run

    return Run("", controller, solver or None, None, Path(".")).color()


def _figures(cols: Mapping[str, np.ndarray], criteria: Mapping[str, float], figs: Path,
             c: Campaign | None) -> list[Path]:
    from experiments.figure_style import COL2_IN, subplots  # a bare Figure: no pyplot

    files: list[Path] = []
    man, ctrl, sol = (np.asarray(cols[k]).astype(str) for k in ("maneuver", "controller", "solver"))
    ok = np.asarray(cols["status"]).astype(str) == "ok"
    loc = loss_of_control(cols, criteria) if "beta_dev_max_deg" in cols else np.zeros(len(ok), bool)
    params: list[str] = []  # parameters that vary, without exact duplicates (mu vs mu_fl)
    for p in _param_columns(cols):
        x = np.asarray(cols[p], dtype=float)
        if np.nanstd(x) > 0 and not any(np.array_equal(x, np.asarray(cols[q], dtype=float),
                                                       equal_nan=True) for q in params):
            params.append(p)
    kpis = [k for k in _kpi_columns(cols) if k not in ("alloc_calls",)]

    def save(fig, name: str) -> None:
        path = figs / name
        with outputs.atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=150)
        files.append(path)

    for m in sorted(set(man)):
        cfgs = sorted({(a, b) for a, b, mm in zip(ctrl, sol, man, strict=True) if mm == m})
        labels = [_cfg_name(*cf) for cf in cfgs]
        colors = [_cfg_color(*cf) for cf in cfgs]
        sels = [(man == m) & (ctrl == a) & (sol == b) for a, b in cfgs]
        # 1. KPI distributions per config
        shown = [k for k in MAIN_KPIS if k in cols]
        if shown:
            nc = 3
            nr = math.ceil(len(shown) / nc)
            fig, axes = subplots(nr, nc, figsize=(COL2_IN, 2.1 * nr + 0.4), squeeze=False)
            for ax, k in zip(axes.flat, shown, strict=False):
                data = []
                for s in sels:
                    v = np.asarray(cols[k], dtype=float)[s & ok]
                    if k == "beta_dev_max_deg":
                        v = np.nan_to_num(v)
                    data.append(v[np.isfinite(v)])
                if any(d.size for d in data):
                    bp = ax.boxplot([d if d.size else [np.nan] for d in data], whis=(5, 95),
                                    patch_artist=True, medianprops={"color": "k"},
                                    flierprops={"markersize": 2})
                    for patch, col in zip(bp["boxes"], colors, strict=True):
                        patch.set_facecolor(col)
                    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=25, ha="right")
                ax.set_title(k)
            for ax in list(axes.flat)[len(shown):]:
                ax.axis("off")
            fig.suptitle(f"{m}: KPI distributions (box p25-p75, whiskers p5-p95)")
            save(fig, f"{m}_kpi_distributions.png")
        # 2. loss-of-control / failure rate against friction and speed
        fig, axes = subplots(1, 2, figsize=(COL2_IN, 2.9))
        for ax, pc, xl in ((axes[0], "p_mu_min", "lowest wheel mu"),
                           (axes[1], "p_speed0_kph", "initial speed [kph]")):
            if pc not in cols:
                ax.axis("off")
                continue
            x = np.asarray(cols[pc], dtype=float)
            xs = x[man == m]
            edges = np.unique(np.quantile(xs, np.linspace(0, 1, 7))) if xs.size else []
            if len(edges) < 2:
                edges = np.array([xs.min() - 1e-9, xs.max() + 1e-9]) if xs.size else []
            for lab, s, col in zip(labels, sels, colors, strict=True):
                centers, rate = [], []
                for e, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
                    last = e == len(edges) - 2  # half-open bins, the last one closed
                    b = s & (x >= lo) & ((x <= hi) if last else (x < hi))
                    if b.sum():
                        bad = (~ok[b]) | loc[b]
                        centers.append(0.5 * (lo + hi))
                        rate.append(float(bad.mean()))
                ax.plot(centers, rate, "o-", label=lab, color=col, markersize=3)
            ax.set_xlabel(xl)
            ax.set_ylabel("loss of control or failed run")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
        h, lab_ = axes[0].get_legend_handles_labels()
        if h:
            fig.legend(h, lab_, loc="outside lower center", ncol=min(len(h), 4), frameon=False)
        fig.suptitle(f"{m}: failure rate (|beta| over Eq 7 by > "
                     f"{criteria['beta_dev_margin_deg']:g} deg, spin > "
                     f"{criteria['spin_beta_deg']:g} deg, or run failed)")
        save(fig, f"{m}_failure_vs_friction_speed.png")
        # 3. sensitivity: Spearman rank correlation of each KPI with each sampled parameter
        # (the main KPIs, one panel per config stacked: readable at two columns)
        skp = [k for k in MAIN_KPIS if k in kpis] or kpis
        if params and skp:
            mats: list[np.ndarray] = []
            for s in sels:
                mat = np.full((len(skp), len(params)), np.nan)
                for a, k in enumerate(skp):
                    y = np.asarray(cols[k], dtype=float)[s & ok]
                    for b, p in enumerate(params):
                        mat[a, b] = spearman(np.asarray(cols[p], dtype=float)[s & ok], y)
                mats.append(mat)
            keep = np.flatnonzero(np.any(np.isfinite(np.array(mats)), axis=(0, 2)))
            rows_k = [skp[a] for a in keep]
            if not rows_k:
                continue
            fig, axes = subplots(len(sels), 1, figsize=(COL2_IN, (0.14 * len(rows_k) + 0.45)
                                                        * len(sels) + 1.4), squeeze=False,
                                 sharex=True)
            for i, (ax, lab, mat) in enumerate(zip(axes[:, 0], labels, mats, strict=True)):
                im = ax.imshow(mat[keep], vmin=-1, vmax=1, cmap="RdBu_r", aspect="auto")
                ax.set_yticks(range(len(rows_k)), rows_k)
                ax.set_title(lab)
                ax.grid(False)
                if i == len(sels) - 1:
                    ax.set_xticks(range(len(params)), [p[2:] for p in params], rotation=60,
                                  ha="right")
            fig.colorbar(im, ax=list(axes[:, 0]), shrink=0.6, label="Spearman rho")
            fig.suptitle(f"{m}: sensitivity of the main KPIs to each sampled parameter")
            save(fig, f"{m}_sensitivity.png")
    return files


def write_report(out: str | Path, c: Campaign | None = None, n_boot: int = 1000,
                 figures: bool = True) -> Path:
    """Statistics of the KPI rows under ``out``: ``report.md``, ``stats.csv``, ``paired.csv``
    and ``figs/*.png``. Returns the report path."""
    out = Path(out)
    cols = read_results(out)
    meta = {}
    with contextlib.suppress(OSError, ValueError):
        meta = outputs.read_json(out / "campaign.json")
    criteria = dict(c.criteria if c is not None else meta.get("criteria", _CRITERIA))
    seed = c.seed if c is not None else int(meta.get("seed", 0))
    stats = compute_stats(cols, criteria)
    order = [tuple(x) for x in (c.configs if c is not None else meta.get("configs", []))]
    paired = paired_comparisons(cols, seed, n_boot=n_boot, order=order) if cols else []
    if stats:
        outputs.write_csv(out / "stats.csv", stats,
                          ["maneuver", "config", "controller", "solver", "kpi", "n", "median",
                           "p5", "p95", "worst", "runs", "ok", "failed", "loc_rate",
                           "fallback_run_rate", "fallback_call_share", "alloc_ns_p50",
                           "alloc_ns_p95_of_p99", "alloc_ns_max"])
    if paired:
        outputs.write_csv(out / "paired.csv", paired)
    figs = _styled_figures(cols, criteria, out / "figs", c) if (figures and cols) else []
    L: list[str] = [f"# Campaign {meta.get('name', out.name)}", "",
                    outputs.provenance_line(outputs.provenance(meta.get("fingerprint"))), ""]
    probe = KpiStore(out, create=False)
    probe.read(["run_id"])
    if probe.damaged:
        L += [f"**Warning**: {probe.damage_note()}.", ""]
    if not cols:
        L += ["**No readable KPI rows** under `kpis/`: nothing to report.", ""]
    if cols and "alloc_suspect" in cols:
        sus = np.asarray(cols["alloc_suspect"], dtype=object)
        n_sus = int(sum(1 for v in sus if v is True))
        if n_sus:
            L += [f"**Warning**: {n_sus} run(s) whose allocator failed on more than 1% of its "
                  "calls (`alloc_suspect`; first reason in `alloc_first_failure`).", ""]
    if meta:
        L += [f"Source `{meta.get('source', '')}`, seed {meta.get('seed')}, "
              f"{meta.get('samples')} samples per maneuver and config, powertrain "
              f"{meta.get('powertrain')}, fingerprint `{meta.get('fingerprint')}`.", ""]
        if meta.get("dists") or meta.get("noise"):
            L += ["Sampled per run:", ""]
            L += [f"- `{k}`: {v}" for k, v in meta.get("dists", {}).items()]
            L += [f"- noise `{p}` {w}: {d}" for p, w, d in meta.get("noise", [])]
            L.append("")
    L += ["Definitions: **loss of control** = |beta| over the Eq 7 limit by more than "
          f"{criteria['beta_dev_margin_deg']:g} deg (`beta_dev_max_deg`) or |beta| over "
          f"{criteria['spin_beta_deg']:g} deg (spin), over ok runs. **fallback rate** = share of "
          "ok runs with at least one allocator fallback; fallback share = fallbacks / allocation "
          "calls. Allocation time: median of the per-run median solve times, p95 over runs of "
          "the per-run p99, and the largest solve. KPI tables: over ok runs with a finite value; "
          "p5/p95 are percentiles over runs; worst = max (min for margins and charge current).",
          ""]
    summ = [r for r in stats if r["kpi"] == "_summary"]
    if summ:
        L += ["## Summary per maneuver and config", "",
              "| maneuver | config | runs | ok | failed | loss of control | fallback runs | "
              "fallback calls | alloc p50 [us] | alloc p95(p99) [us] | alloc max [us] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in summ:
            L.append(f"| {r['maneuver']} | {r['config']} | {r['runs']} | {r['ok']} | "
                     f"{r['failed']} | {_fmt(r['loc_rate'])} | {_fmt(r['fallback_run_rate'])} | "
                     f"{_fmt(r['fallback_call_share'])} | {_fmt(r['alloc_ns_p50'] / 1e3)} | "
                     f"{_fmt(r['alloc_ns_p95_of_p99'] / 1e3)} | {_fmt(r['alloc_ns_max'] / 1e3)} |")
        L.append("")
    for m in sorted({r["maneuver"] for r in stats}):
        L += [f"## {m}: KPI distributions", "", "| KPI | config | n | median | p5 | p95 | worst |",
              "|---|---|---|---|---|---|---|"]
        for r in stats:
            if r["maneuver"] == m and r["kpi"] != "_summary" and r.get("n"):
                L.append(f"| {r['kpi']} | {r['config']} | {r['n']} | {_fmt(r.get('median'))} | "
                         f"{_fmt(r.get('p5'))} | {_fmt(r.get('p95'))} | {_fmt(r.get('worst'))} |")
        L.append("")
        pr = [r for r in paired if r["maneuver"] == m and r["n"] and r["kpi"] in MAIN_KPIS]
        if pr:
            L += [f"### {m}: paired differences (B - A on the same samples; median and 95% "
                  "bootstrap CI; all KPIs in paired.csv)", "",
                  "| A | B | KPI | n | median | 95% CI | share B worse |",
                  "|---|---|---|---|---|---|---|"]
            for r in pr:
                L.append(f"| {r['a']} | {r['b']} | {r['kpi']} | {r['n']} | {_fmt(r['median'])} | "
                         f"[{_fmt(r['ci_lo'])}, {_fmt(r['ci_hi'])}] | {_fmt(r['b_worse'])} |")
            L.append("")
    if cols:
        st = np.asarray(cols["status"]).astype(str)
        err = np.asarray(cols["error"]).astype(str)
        rid = np.asarray(cols["run_id"]).astype(str)
        bad = np.flatnonzero(st != "ok")
        if bad.size:
            L += ["## Failed runs", ""]
            L += [f"- `{rid[k]}`: {err[k]}" for k in bad[:50]]
            if bad.size > 50:
                L.append(f"- ... and {bad.size - 50} more (see kpis/)")
            L.append("")
    if figs:
        L += ["## Figures", ""] + [f"![{p.stem}](figs/{p.name})" for p in figs] + [""]
    path = out / "report.md"
    outputs.atomic_write_text(path, "\n".join(L))
    return path


# ---------------------------------------------------------------------------------------
# CLI


_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address: ``[tcp|tls|ws|wss|inproc|ucx]://host:port`` or
    ``host:port`` (one-line CampaignError otherwise)."""
    import re

    m = re.fullmatch(r"(?:([a-z]+)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})", address)
    if m is None or (m.group(1) and m.group(1) not in _SCHEMES) or int(m.group(3)) > 65535:
        raise CampaignError(f"--scheduler {address!r}: not a scheduler address (expected "
                            f"tcp://host:port or host:port; schemes: {', '.join(_SCHEMES)})")
    return address


def check_jobs(jobs: int | None) -> int | None:
    """``--jobs``: refused below 1 and above 4 workers per core (at least 8)."""
    if jobs is None:
        return None
    top = max(8, 4 * (os.cpu_count() or 1))
    if jobs < 1:
        raise CampaignError(f"--jobs: must be >= 1, got {jobs}")
    if jobs > top:
        raise CampaignError(f"--jobs: {jobs} workers is more than {top} (4 per core here)")
    return jobs


def cmd_campaign(args: Any) -> int:
    """``alloc-bench campaign FILE.toml [--executor local|dask] [--scheduler ADDRESS]
    [--out DIR] [--jobs N] [--runs N] [--retry-failed] [--no-report]``.

    Exit codes: 0 every run ok; 1 some runs failed or the campaign is incomplete (re-run to
    resume); 2 bad usage (a bad file: one line naming the field); 130 interrupted."""
    from experiments.errors import UsageError

    try:
        c = load_campaign(args.file, runs=args.runs)
        if args.scheduler is not None and args.executor != "dask":
            raise CampaignError("--scheduler: only with --executor dask")
        if args.scheduler is not None:
            check_scheduler(args.scheduler)
        check_jobs(args.jobs)
        out = args.out if args.out is not None else Path("results") / "campaigns" / c.name
        try:
            out = outputs.check_out_dir(out)
        except outputs.OutputError as exc:
            raise CampaignError(str(exc)) from None
        _check_out(c, out)  # campaign.json and the KPI parts, before a word is printed
        done_run_ids(out, store=KpiStore(out, c.fingerprint(), create=False))
        if not args.json:
            print(f"campaign {c.name}: {c.n_runs} runs ({c.samples} samples x "
                  f"{len(c.maneuvers)} maneuvers x {len(c.configs)} configs) -> {out}",
                  file=sys.stderr)
        res = run_campaign(c, out, executor=args.executor, jobs=args.jobs,
                           scheduler=args.scheduler, plugins=tuple(args.plugin or ()),
                           retry_failed=args.retry_failed, quiet=args.json or bool(getattr(args, "quiet", None)))
    except CampaignError as exc:
        raise UsageError(f"alloc-bench campaign: {exc}") from None
    except KeyboardInterrupt:
        print("alloc-bench campaign: interrupted; completed runs are on disk; re-run to resume",
              file=sys.stderr)
        return 130
    report = write_report(out, c, figures=not args.no_report) if not args.no_report else None
    summary = {"out": str(out), "total": res.total, "skipped": res.skipped, "ok": res.ok,
               "failed": res.failed, "lost": res.lost, "complete": res.complete,
               "wall_s": round(res.wall_s, 3), "report": str(report) if report else None,
               "message": res.message}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        rate = (res.ok + res.failed) / res.wall_s if res.wall_s > 0 else 0.0
        print(f"{res.ok + res.failed} runs in {res.wall_s:.1f} s ({rate:.2f} runs/s): {res.ok} ok, "
              f"{res.failed} failed, {res.skipped} already on disk; results: {out}"
              + (f", report: {report}" if report else ""))
        for rid, err in res.failures[:20]:
            print(f"alloc-bench campaign: run failed: {rid}: {err}", file=sys.stderr)
        if res.message:
            print(f"alloc-bench campaign: {res.message}", file=sys.stderr)
    return 0 if (res.complete and res.failed == 0 and _no_failed_on_disk(out)) else 1


def _no_failed_on_disk(out: Path) -> bool:
    return done_run_ids(out, retry_failed=True) == done_run_ids(out)

