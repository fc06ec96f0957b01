"""The plan: cells x samples -> run cases, each with its run id.

A case is a small picklable dict (what a worker needs, nothing more): ``run_id``,
``maneuver`` (name or path), ``maneuver_name``, ``controller``, ``solver``, ``powertrain``,
``mu_source``, ``exact_gap``, ``fast`` (ask for the compiled driver where it supports the run),
``plugins``, ``fault`` (test hook, normally None), and either

- Monte Carlo (:func:`plan`): ``sample``, ``variation`` (keyword arguments of
  :class:`experiments.sim.spec.Variation`, SI), ``params`` (the sampled values as report
  columns), ``timeseries_path`` (or None); or
- the default comparison (:func:`comparison_plan`): one case per cell, no variation:
  ``spec`` (the :class:`~experiments.sim.spec.RunSpec` itself), ``run_dir``, ``run_inputs`` and
  ``run_hash`` (what the per-run folder store resumes by).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.campaign.sampling import noise_seed, sample_parameters
from experiments.campaign.spec import NOISE_UNITS, WHEELS, Campaign, CampaignError

RUNS_DIR = "runs"  # Monte Carlo time series (with ``timeseries = true``)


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
    for key in ("tire_bx_scale", "tire_by_scale"):  # the plant's tires only (spec.Variation)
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
    arguments of :class:`experiments.sim.spec.Variation`, SI), ``params`` (the sampled values as
    report columns), ``exact_gap``, ``mu_source``, ``timeseries_path`` (or None), ``plugins``,
    ``fault`` (test hook, normally None)."""
    from experiments.sim.maneuvers import load_maneuver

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


def all_ids(c: Campaign) -> set[str]:
    """Every run id of a Monte Carlo campaign."""
    return {run_id(m, ctrl, s, i) for i in range(c.samples) for m in c.maneuver_names
            for ctrl, s in c.configs}


# ---------------------------------------------------------------------------------------
# the default comparison: one case per cell, no variation


def maneuver_info(maneuver: str) -> tuple[str, str]:
    """(name, resolved source file) of a maneuver."""
    from experiments.sim.maneuvers import load_maneuver

    m = load_maneuver(maneuver)
    return m.name, str(Path(m.source).resolve())


# the default comparison runs the in-house allocators on the compiled driver and the others
# (external solvers, plugins) on the Python one (worker.choose_driver): the report compares
# allocators on their own compute time (alloc_compute_ns), which both drivers log alike; the
# Python call time (alloc_call_ns) exists only for Python-driver runs and is never pooled
COMPARISON_FAST = True


def comparison_plan(specs: Sequence[Any], out: Path, plugins: tuple[str, ...] = (),
                    fast: bool | None = None) -> list[dict[str, Any]]:
    """One case per distinct :class:`~experiments.sim.spec.RunSpec`, in the order given, with its
    run directory (the SPEC's ``<maneuver>/<controller>[-<solver>][@<powertrain>]/``), inputs
    and run hash. Refuses (CampaignError) two maneuver files with the same name and any
    directory that would leave ``out``: before anything runs. ``fast``: ask for the compiled
    driver where it runs the spec (default :data:`COMPARISON_FAST`)."""
    fast = COMPARISON_FAST if fast is None else fast
    from experiments.campaign.store import run_dir_of, run_hash, run_inputs
    from experiments.campaign.worker import choose_driver
    from experiments.reporting import outputs

    by_name: dict[str, str] = {}
    by_label: dict[str, tuple[str | None, str | None]] = {}
    cases: list[dict[str, Any]] = []
    info: dict[str, tuple[str, str]] = {}
    for sp in dict.fromkeys(specs):
        if sp.maneuver not in info:
            info[sp.maneuver] = maneuver_info(sp.maneuver)
        name, src = info[sp.maneuver]
        if by_name.setdefault(name, src) != src:
            raise CampaignError(f"--maneuver: {by_name[name]} and {src} both have name {name!r} "
                                "(their results would overwrite each other); rename one")
        files = (sp.vehicle_file, sp.vsc_file)
        if sp.variant and by_label.setdefault(sp.variant, files) != files:
            other = " and ".join(f for f in by_label[sp.variant] + files if f)
            raise CampaignError(f"--vehicle/--vsc: {other} give the same variant label "
                                f"{sp.variant!r} (their results would overwrite each other); "
                                "rename one")
        try:
            d = run_dir_of(out, sp, name)
        except outputs.OutputError as exc:
            raise CampaignError(str(exc)) from None
        inputs = run_inputs(sp, plugins)
        driver = choose_driver(sp, fast)
        if driver != "python":  # the timing columns differ by driver: so does the run hash
            inputs["driver"] = driver
        cases.append({"run_id": str(d.relative_to(out)), "maneuver": sp.maneuver,
                      "maneuver_name": name, "controller": sp.controller,
                      "solver": sp.solver or "", "powertrain": sp.powertrain,
                      "variant": sp.variant or "",
                      "mu_source": sp.mu_source, "exact_gap": sp.exact_gap, "fast": fast,
                      "spec": sp, "run_dir": str(d), "run_inputs": inputs,
                      "run_hash": run_hash(inputs), "plugins": plugins, "fault": None,
                      "label": sp.label()})
    return cases


# chosen: relative CPU cost of one simulated second on the Python driver, measured on the
# 8 s lane change (2026-12-21, this machine): none 0.5 s, fuzzy1 0.9 s, proposed with
# fixed_point 1.4 s, with osqp 11 s; rounded down for osqp (the lead's faster driver shrinks it)
_COST = {"proposed_external": 4.0, "proposed": 1.5, "other": 1.0}
_IN_HOUSE = ("active_set", "fixed_point", "pinv", "cgi", "exact", "wheel_select")


def expected_cost(case: Mapping[str, Any]) -> float:
    """A guess of a case's run time (simulated duration x a cost per controller and
    allocator): the executors start the longest first, so that the last run to finish is a
    short one (2 workers, 63 runs of 2-10 s simulated: the tail is most of the imbalance)."""
    from experiments.sim.maneuvers import load_maneuver

    try:
        dur = float(load_maneuver(case["maneuver"]).duration_s)
    except Exception:  # noqa: BLE001 - a guess only; the run reports its own error
        dur = 1.0
    if case["controller"] != "proposed":
        k = _COST["other"]
    elif str(case.get("solver", "")).startswith(_IN_HOUSE):
        k = _COST["proposed"]
    else:
        k = _COST["proposed_external"]
    return dur * k


def longest_first(cases: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The cases by :func:`expected_cost`, largest first (stable: ties keep the plan order)."""
    costs = [expected_cost(c) for c in cases]
    order = sorted(range(len(cases)), key=lambda i: -costs[i])
    return [cases[i] for i in order]
