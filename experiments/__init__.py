"""alloc-bench experiments: maneuvers, the closed loop, KPIs, campaigns, reports, figures.

The notebook API (imported lazily, so ``import experiments`` stays cheap):

- :func:`simulate` runs one maneuver and returns a :class:`experiments.api.Result` whose
  ``.timeseries`` is a pandas DataFrame (units in ``.attrs["units"]``) and ``.kpis`` a dict;
- :func:`load_results` reads a campaign folder into one tidy DataFrame (a row per run);
- :mod:`experiments.figures` draws matplotlib ``Figure`` objects from results.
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
