"""One campaign engine for the default comparison and Monte Carlo robustness campaigns
(the seed's Section 6.2), on this machine (process pool) or a Dask cluster.

Modules, in the order a run goes through them:

- :mod:`~experiments.campaign.spec`: the campaign file (``docs/campaigns.md``), its
  distributions and checks (:class:`CampaignError`, one line naming the field);
- :mod:`~experiments.campaign.sampling`: random, Latin hypercube and Sobol samples, explicit
  seeds, paired design (sample ``i`` is one "world" shared by every maneuver and config);
- :mod:`~experiments.campaign.plan`: cells x samples -> run cases with ids (the default
  comparison: one case per cell, no variation);
- :mod:`~experiments.campaign.worker`: one case -> RunSpec -> ``experiments.sim.loop.simulate``
  -> KPI row (the one place that calls the simulation; :func:`choose_driver`);
- :mod:`~experiments.campaign.store`: one storage interface, two layouts: the SPEC's per-run
  folders (default comparison) and streaming Parquet (Monte Carlo); resume, run hash,
  unreadable parts;
- :mod:`~experiments.campaign.executors`: inline, local process pool, Dask; the progress display;
- :mod:`~experiments.campaign.engine`: plan -> resume -> execute -> store;
- :mod:`~experiments.campaign.stats`: distributions, rates, paired differences, never pooling
  timing from two loop drivers;
- :mod:`~experiments.campaign.report`: ``report.md``, ``stats.csv``, ``paired.csv``, figures;
  ``summary.csv`` and the seed-style report of the default comparison;
- :mod:`~experiments.campaign.command`: the one ``cmd_campaign`` of the CLI.
"""

from __future__ import annotations

from experiments.campaign.command import cmd_campaign
from experiments.campaign.engine import ComparisonOutcome, RunOutcome, run_campaign, run_comparison
from experiments.campaign.executors import (
    MAX_JOBS_PER_CORE,
    Progress,
    _worker_init,
    check_jobs,
    check_scheduler,
    execute,
    max_jobs,
)
from experiments.campaign.plan import (
    RUNS_DIR,
    all_ids,
    comparison_plan,
    longest_first,
    plan,
    run_id,
)
from experiments.campaign.report import write_comparison_report, write_report
from experiments.campaign.sampling import NOISE_STREAM, noise_seed, sample_parameters
from experiments.campaign.spec import (
    _CRITERIA,
    DIST_KINDS,
    MAX_RUNS,
    NOISE_MAX,
    NOISE_UNITS,
    PARAMS,
    SAMPLING,
    Campaign,
    CampaignError,
    Dist,
    load_campaign,
    parse_campaign,
    parse_dist,
)
from experiments.campaign.stats import (
    MAIN_KPIS,
    bootstrap_median_ci,
    compute_stats,
    is_timing,
    loss_of_control,
    paired_comparisons,
    spearman,
)
from experiments.campaign.store import (
    KPI_DIR,
    KpiStore,
    ParquetStore,
    RunDirStore,
    Store,
    check_out,
    done_run_ids,
    read_results,
    run_hash,
    run_inputs,
    write_meta,
)
from experiments.campaign.worker import choose_driver, run_case

_all_ids = all_ids  # the names of campaign.py
_check_out = check_out
_write_meta = write_meta

__all__ = [
    "CampaignError",
    "Campaign",
    "ComparisonOutcome",
    "Dist",
    "RunOutcome",
    "NOISE_UNITS",
    "PARAMS",
    "KpiStore",
    "ParquetStore",
    "RunDirStore",
    "Store",
    "load_campaign",
    "parse_campaign",
    "plan",
    "comparison_plan",
    "run_case",
    "choose_driver",
    "run_campaign",
    "run_comparison",
    "read_results",
    "done_run_ids",
    "compute_stats",
    "paired_comparisons",
    "write_report",
    "write_comparison_report",
    "cmd_campaign",
    "DIST_KINDS", "MAX_RUNS", "NOISE_MAX", "SAMPLING", "_CRITERIA", "MAIN_KPIS", "NOISE_STREAM",
    "KPI_DIR", "RUNS_DIR", "MAX_JOBS_PER_CORE", "Progress", "_worker_init", "check_jobs",
    "check_scheduler", "execute", "max_jobs", "all_ids", "longest_first", "run_id",
    "noise_seed", "sample_parameters", "parse_dist", "bootstrap_median_ci", "is_timing",
    "loss_of_control", "spearman", "run_hash", "run_inputs", "check_out", "write_meta",
    "_all_ids", "_check_out", "_write_meta",
]
