"""The allocators off the loop: ``static.py`` (recorded or random problems), ``export_c.py``
(the embedded C for an ECU project), ``qpbenchmark_export.py`` (recorded problems as a
qpbenchmark test set)."""
