"""The plant's handling option (issue 11 item 9): MF load sensitivity on the App. B tire, the
lumped front steer compliance, and the reference's k_us derived from the plant it controls."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant import tire
from plant.params import HandlingParams, ParameterError, data_path, load_vehicle
from plant.state import MI
from plant.validation import with_handling
from plant.vehicle import Vehicle, command_array
from vsc import params as vp
from vsc.reference import ReferenceGenerator, plant_handling_terms

SUV = dataclasses.replace(load_vehicle().handling, model="suv")


def _rows(handling: HandlingParams, mu: float = 1.0) -> np.ndarray:
    return tire.coefficients(mu, tire.surface_table(load_vehicle().tires, handling))


def test_default_plant_is_app_b_and_bit_identical() -> None:
    """The default stays the seed's App. B tire: forces proportional to Fz."""
    p = load_vehicle()
    assert p.handling.model == "app_b" and p.chassis.steer_compliance == 0.0
    c = _rows(p.handling)[0]
    for fz in (2000.0, 5400.0, 8000.0):
        fx, fy = tire.fx_fy(0.05, 0.03, fz, c)
        fx1, fy1 = tire.fx_fy(0.05, 0.03, 1.0, c)
        assert fx == pytest.approx(fx1 * fz, rel=1e-14)
        assert fy == pytest.approx(fy1 * fz, rel=1e-14)
    assert c[tire.C_FZ0] == 0.0  # the load terms are skipped


def test_mf_degressive_cornering_stiffness() -> None:
    """With the "suv" option: C_alpha = App. B's at fz0 and of the MF shape
    sin(2 atan(Fz/(pKy2 Fz0))) elsewhere (Pacejka 2012, App. 3 set: PKY2 = 1.715); peak mu
    falls by PDY2/PDY1 per unit dfz."""
    c_ab = _rows(HandlingParams())[0]
    c = _rows(SUV)[0]
    fz0 = SUV.fz0
    assert tire.cornering_stiffness(fz0, c) == pytest.approx(tire.cornering_stiffness(fz0, c_ab))
    for fz in (2500.0, 4000.0, 7000.0, 9000.0):
        shape = math.sin(2 * math.atan(fz / (1.715 * fz0))) / math.sin(2 * math.atan(1 / 1.715))
        assert tire.cornering_stiffness(fz, c) == pytest.approx(
            tire.cornering_stiffness(fz0, c_ab) * shape, rel=1e-12)
    # degressive: C_alpha/Fz falls with load (App. B: constant)
    assert tire.cornering_stiffness(7000.0, c) / 7000 < tire.cornering_stiffness(4000.0, c) / 4000
    # peak lateral force at 1.5 fz0: mu (1 + pdy2 * 0.5)
    fy_peak = max(tire.fx_fy(0.0, a, 1.5 * fz0, c)[1] for a in np.linspace(0.0, 0.4, 801))
    assert fy_peak / (1.5 * fz0) == pytest.approx(1.0 + SUV.pdy2 * 0.5, rel=1e-3)


def test_partials_with_load_sensitivity_match_finite_differences() -> None:
    """App. C (errata fixed) still gives dF/ds with the load terms on (they are constant in s)."""
    s = np.linspace(-0.6, 0.6, 25)
    al = np.linspace(-0.2, 0.2, 9)
    S, A = (g.ravel() for g in np.meshgrid(s, al))
    h = 1e-6
    for mu in (1.0, 0.5, 0.2):
        for fzv in (2500.0, 5400.0, 8500.0):
            coef = np.repeat(_rows(SUV, mu), S.size, axis=0)
            fz = np.full(S.size, fzv)
            fx, fy, dfx, dfy = tire.forces_and_partials(S, A, fz, coef)
            fx2, fy2 = tire.forces(S, A, fz, coef)
            np.testing.assert_allclose(fx, fx2, rtol=1e-13)
            np.testing.assert_allclose(fy, fy2, rtol=1e-13)
            fxp, fyp = tire.forces(S + h, A, fz, coef)
            fxm, fym = tire.forces(S - h, A, fz, coef)
            for an, fd in ((dfx, (fxp - fxm) / (2 * h)), (dfy, (fyp - fym) / (2 * h))):
                floor = 1e-3 * np.max(np.abs(fd))
                assert np.max(np.abs(an - fd) / np.maximum(np.abs(fd), floor)) < 1e-5


def test_steer_compliance_turns_the_front_wheels_out_of_the_turn() -> None:
    """Same handwheel, same speed: the SUV option's compliance and load sensitivity lower the
    steady yaw rate (understeer); the commanded road-wheel angle is reported unchanged."""
    p = load_vehicle()
    out = {}
    for model in ("app_b", "suv"):
        v = Vehicle(with_handling(p, model), powertrain="ideal")
        v.reset(speed=22.0)
        o = v.run(np.tile(command_array(delta_sw=math.radians(30.0)), (3000, 1)))[-1]
        out[model] = o
    assert out["suv"][MI["delta"]] == out["app_b"][MI["delta"]]
    assert out["suv"][MI["r"]] < 0.85 * out["app_b"][MI["r"]]


def test_reference_k_us_follows_the_plant() -> None:
    """k_us_source = "plant": Eq 4's k_us, c_f, c_r come from the plant's tire and compliance
    (neutral App. B plant: k_us ~ 0, not the first session's fixed 0.0025 s^2/m)."""
    blocks = vp.load_all()
    assert blocks["reference"].k_us_source in ("value", "plant")
    nom = dataclasses.replace(blocks["nominal"], a=1.25, b=1.458)
    plant = dataclasses.replace(blocks["reference"], k_us_source="plant")
    ref = ReferenceGenerator(plant, blocks["desired_speed"], nom)
    assert abs(ref.params.k_us) < 1e-6
    assert ref.params.c_f == pytest.approx(
        tire.cornering_stiffness(2200 * 9.81 * 1.458 / (2 * 2.708), tire.coefficients(1.0)[0]))
    k, cf, cr = plant_handling_terms(nom, handling=SUV)
    assert math.degrees(k * 9.81) == pytest.approx(2.7, abs=0.2)
    assert cf < cr  # the compliant front axle
    value = dataclasses.replace(blocks["reference"], k_us_source="value", k_us=0.0025)
    ref_v = ReferenceGenerator(value, blocks["desired_speed"], nom)
    assert ref_v.params.k_us == 0.0025


def test_bad_handling_model_is_one_clear_error(tmp_path) -> None:
    src = data_path("vehicle.toml").read_text()
    bad = tmp_path / "vehicle.toml"
    bad.write_text(src.replace('model = "app_b"', 'model = "sporty"'))
    with pytest.raises(ParameterError, match=r"\[handling\]\.model: unknown 'sporty'"):
        load_vehicle(bad)


def test_bad_k_us_source_is_one_clear_error(tmp_path) -> None:
    src = (vp.data_path()).read_text()
    bad = tmp_path / "vsc.toml"
    bad.write_text(src.replace('k_us_source = "value"', 'k_us_source = "guess"'))
    with pytest.raises(ParameterError, match=r"k_us_source: expected value or plant"):
        vp.load(vp.ReferenceParams, bad)
