"""``python -m experiments ...`` is ``alloc-bench ...``."""

import sys

from experiments.launcher import main

sys.exit(main())
