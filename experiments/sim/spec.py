"""What one closed-loop run is: :class:`RunSpec` (maneuver, controller, allocator, powertrain,
driver, parameter files...) and :class:`Variation` (what a robustness campaign changes in it).

Plain frozen dataclasses: :func:`experiments.sim.loop.simulate` runs a ``RunSpec``; the
campaign engine (experiments/campaign/) builds them from its cases. ``CONTROLLERS``,
``POWERTRAINS`` and ``DRIVERS`` are the values the loop accepts for those fields.
"""

from __future__ import annotations

from dataclasses import dataclass

from experiments.sim.alloc_guard import DEFAULT_DEADLINE_S
from vsc.inputs import INPUTS, IX

CONTROLLERS = ("proposed", "fuzzy1", "fuzzy2", "stock", "none")
POWERTRAINS = ("hybrid", "conventional", "hub")
DRIVERS = ("auto", "python", "compiled")


@dataclass(frozen=True)
class Variation:
    """What a robustness campaign changes in one run (defaults change nothing).

    The plant gets the varied vehicle; the controller keeps its nominal model (it does not know
    the true mass or friction). Noise is added to the controller's inputs (the measured
    signals named as in ``vsc.controllers.INPUTS``: ``r``, ``ax``, ``ay``, ``omega_fl``...,
    ``delta_sw``, ``beta``, ``vx``, ``vy``), white with ``std`` plus a constant ``bias``, in SI
    units, drawn from ``numpy.random.default_rng(seed)``.
    """

    mass_scale: float = 1.0
    cg_shift: float = 0.0  # [m], + moves the CG forward (a shrinks)
    izz_scale: float = 1.0  # on top of mass_scale: Izz = Izz0 * mass_scale * izz_scale
    tire_bx_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # App. B Bx scatter
    tire_by_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # App. B By scatter
    mu: tuple[float, float, float, float] | None = None  # per-wheel friction override
    mu_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    speed_kph: float | None = None  # initial speed override
    steer_scale: float = 1.0  # multiplies the handwheel profile
    noise: tuple[tuple[str, float, float], ...] = ()  # (signal, std, bias)
    seed: int = 0

    def check(self) -> None:
        if not self.mass_scale > 0 or not self.izz_scale > 0:
            raise ValueError("variation: mass_scale and izz_scale must be > 0")
        for name, std, _bias in self.noise:
            if name not in IX:
                raise ValueError(f"variation.noise: unknown signal {name!r}; known: "
                                 f"{', '.join(INPUTS[:30])}")
            if std < 0:
                raise ValueError(f"variation.noise: std of {name!r} must be >= 0")


@dataclass(frozen=True)
class RunSpec:
    maneuver: str  # built-in name or path to a .toml
    controller: str  # proposed | fuzzy1 | fuzzy2 | stock | none
    solver: str | None = None  # allocator for "proposed" (default active_set)
    powertrain: str = "hybrid"
    mu_source: str = "true"  # true | estimated (proposed VSC)
    exact_gap: bool = True  # log the gap to `exact` on every allocation call
    dt: float = 1e-3
    variation: Variation | None = None
    mil: bool = False  # model in the loop: every plant<->controller signal crosses the CAN bus
    realtime: bool = False  # pace each 1 ms step to the wall clock
    alloc_deadline_s: float = DEFAULT_DEADLINE_S  # per allocation call (experiments/sim/alloc_guard.py)
    record_problems: bool = False  # keep every call's packed problem (experiments/sim/problem_log.py)
    vehicle_file: str | None = None  # another car: a vehicle.toml (default plant/data/vehicle.toml)
    vsc_file: str | None = None  # other gains: a vsc.toml (default vsc/data/vsc.toml)
    # which driver runs the loop: "python" (any allocator, per-call timing of allocate),
    # "compiled" (in-house allocators, the whole run in one compiled call) or "auto"
    driver: str = "auto"

    @property
    def variant(self) -> str | None:
        """The label of its non-default parameter files (experiments/sim/variants.py), or None."""
        from experiments.sim.variants import label

        return label(self.vehicle_file, self.vsc_file)

    def label(self) -> str:
        s = f"{self.maneuver}/{self.controller}"
        if self.solver:
            s += f"-{self.solver}"
        s += f"@{self.powertrain}"
        return s + (f"+{self.variant}" if self.variant else "")
