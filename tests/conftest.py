"""The test suite's entry point: numba's cache goes to this source tree's key directory
(``experiments/numba_cache.py``) before any test module imports numba; subprocesses the
tests start inherit it. A ``NUMBA_CACHE_DIR`` set by the caller wins."""

from experiments.numba_cache import configure

configure()
