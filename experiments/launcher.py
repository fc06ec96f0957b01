"""The ``alloc-bench`` console script: point numba at this source tree's cache, then run the CLI.

Kept apart from :mod:`experiments.cli` so that the cache directory is chosen before anything
imports numba (:mod:`experiments.numba_cache`); importing this module sets nothing.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Configure numba's cache directory, then run :func:`experiments.cli.main`."""
    from experiments.numba_cache import configure

    configure()
    from experiments.cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
