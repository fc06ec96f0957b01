"""The simulation: maneuvers (``maneuvers.py`` and the built-in ``maneuvers/*.toml``), the one
closed loop with its two drivers (``loop.py``: the step kernels and the Python driver;
``compiled_loop.py``: the same calls in one compiled loop), the allocator guard
(``alloc_guard.py``), the KPIs (``kpis.py``, ``gaps.py``), the time-series columns
(``columns.py``) and the recorded problems (``problem_log.py``). It imports neither the CLI
nor CAN: a MIL run hands the loop its bus (``experiments.mil``)."""
