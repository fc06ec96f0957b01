"""Model in the loop (seed Section 5.5, Appendix E Table 3): the CAN interface and SIL vs MIL.

``CanCodec`` / ``through_bus`` (bus.py) pack and unpack the MIL signals with cantools (the
DBC ``alloc_bench.dbc``); ``VirtualBusLink`` (link.py) carries the frames over a python-can
bus; ``sil_vs_mil.py`` runs a maneuver both ways (``alloc-bench mil``, ``simulate_mil``).
"""

from experiments.mil.bus import (
    COMMAND_SIGNALS,
    DBC_PATH,
    DIRECTIONS,
    SENSOR_SIGNALS,
    CanCodec,
    CanError,
    default_codec,
    through_bus,
)
from experiments.mil.link import CanTimeout, VirtualBusLink

__all__ = ["COMMAND_SIGNALS", "DBC_PATH", "DIRECTIONS", "SENSOR_SIGNALS", "CanCodec", "CanError",
           "CanTimeout", "VirtualBusLink", "default_codec", "through_bus"]
