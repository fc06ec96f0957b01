"""Constants stated once (issue 14): the parameter files agree with plant.constants, and the
shaft yield the experiments use is the powertrain file's."""

import tomllib

import pytest

from experiments.sim import kpis
from plant import constants
from plant.driveline import load_driveline
from plant.params import load_vehicle
from vsc import params as vp


def test_gravity_is_one_value():
    assert load_vehicle().chassis.g == constants.G
    assert vp.load(vp.NominalVehicle).g == constants.G
    assert kpis.G is constants.G


def test_vsc_toml_leaves_g_to_the_constant():
    doc = tomllib.loads(vp.data_path().read_text())
    assert "g" not in doc["nominal"]


def test_shaft_yield_comes_from_the_powertrain_file():
    want = min(load_driveline(a).tau_yield for a in ("front", "rear")) / 1e6
    assert kpis.shaft_yield_mpa() == pytest.approx(want)
    from experiments.reporting.report import SEED_SCALARS

    assert SEED_SCALARS["yield_mpa"][0] == kpis.shaft_yield_mpa()
