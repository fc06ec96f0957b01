"""The simulated vehicle (the seed's EcoDYN): tire, wheel, chassis, powertrain, brakes, driver.

Public names::

    from plant import Vehicle, Commands, Measurements, load_vehicle
    v = Vehicle(powertrain="hybrid")          # or "conventional", "ideal"
    m = v.reset(speed=25.0, mu=1.0)
    m = v.step(Commands(delta_sw=0.1, T_em_r=100.0))   # one 1 ms control step
    m["r"], m.wheel("Fz")

Tire model for the controller: ``plant.tire`` (``coefficients``, ``forces``,
``forces_and_partials``, ``fx_fy``, ``fx_fy_dslip``, ``fx_curve``).
"""

from __future__ import annotations

import importlib
from typing import Any

# lazy: ``import plant.tire`` (all the controller needs) does not load the vehicle
_WHERE = {
    "PathDriver": "plant.driver", "SpeedDriver": "plant.driver", "load_driver": "plant.driver",
    "ParameterError": "plant.params", "VehicleParams": "plant.params",
    "load_tires": "plant.params", "load_vehicle": "plant.params",
    "CheckRow": "plant.validation", "run_checks": "plant.validation",
    "COMMAND_NAMES": "plant.state", "MEASUREMENT_NAMES": "plant.state",
    "POWERTRAINS": "plant.state", "STATE_NAMES": "plant.state", "Commands": "plant.vehicle",
    "Measurements": "plant.vehicle", "PlantError": "plant.vehicle", "Vehicle": "plant.vehicle",
    "command_array": "plant.vehicle",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'plant' has no attribute {name!r}")


__all__ = [
    "COMMAND_NAMES",
    "MEASUREMENT_NAMES",
    "POWERTRAINS",
    "STATE_NAMES",
    "CheckRow",
    "Commands",
    "Measurements",
    "ParameterError",
    "PathDriver",
    "PlantError",
    "SpeedDriver",
    "Vehicle",
    "VehicleParams",
    "command_array",
    "load_driver",
    "load_tires",
    "load_vehicle",
    "run_checks",
]
