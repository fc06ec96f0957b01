"""The embedded C allocators (``ab_active_set.c``/``.h``): built on first use (``build``),
exported for an ECU project (``export``)."""
