"""Physical constants shared across the packages, each stated once here.

The parameter files keep their own copies where a kernel reads the value from a packed array
(``plant/data/vehicle.toml [chassis].g``, ``vsc/data/vsc.toml [vehicle].g``);
``tests/test_constants.py`` checks that those equal the constants below. Vehicle properties
(the half-shaft yield, the air density, ...) are no constants: their one home is the parameter
file (the yield: ``plant/data/powertrain.toml``, read by :func:`experiments.sim.kpis.shaft_yield_mpa`).
"""

G = 9.81  # m/s^2; standard gravity to three digits, as the seed uses it (Eq 7, 75, 106, 110, 116)
