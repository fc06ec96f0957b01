"""alloc-bench experiments: maneuvers, the closed loop, KPIs, campaigns, reports, figures.

One folder per concern, the CLI on top::

    cli.py, harness.py   the command line (``alloc-bench``) and its run / figures commands
    api.py               the notebook API (below)
    errors.py            UsageError: what the CLI turns into exit 2
    launcher.py, __main__.py, numba_cache.py   entry points (numba's cache dir, then the CLI)
    sim/                 maneuvers, the one closed loop (Python and compiled drivers), KPIs
    campaign/            one engine for the default comparison and Monte Carlo campaigns
    reporting/           output files, report.md, figures, the seed's tables and claims
    mil/                 CAN (DBC, bus, link) and SIL vs MIL
    offline/             the allocators off the loop: static problems, C export, qpbenchmark

The notebook API (imported lazily, so ``import experiments`` stays cheap):

- :func:`simulate` runs one maneuver and returns a :class:`experiments.api.Result` whose
  ``.timeseries`` is a pandas DataFrame (units in ``.attrs["units"]``) and ``.kpis`` a dict;
- :func:`load_results` reads a campaign folder into one tidy DataFrame (a row per run);
- :mod:`experiments.reporting.figures` draws matplotlib ``Figure`` objects from results.
"""

from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

try:  # single source: the version in pyproject.toml, as installed
    __version__ = _metadata.version("alloc-bench")
except _metadata.PackageNotFoundError:  # pragma: no cover - a source tree never installed
    __version__ = "0+unknown"

__all__ = ["Result", "__version__", "load_results", "load_run", "simulate"]


def __getattr__(name: str) -> Any:
    if name in ("simulate", "load_results", "load_run", "Result"):
        from experiments import api

        return getattr(api, name)
    raise AttributeError(f"module 'experiments' has no attribute {name!r}")
