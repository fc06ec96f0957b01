"""The stability controller: reference, high-level SMC, allocation step, slip control,
observer, torque distributor, the stock fuzzy VSC, and their composition (controllers.py)."""
