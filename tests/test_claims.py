"""The seed's claims (SPEC "What the seed's tables claim"), one test per claim, on the
built-in maneuvers. Where our model does not reproduce a part of a claim, that part is a
strict xfail whose reason gives the numbers (docs/reproduction.md explains why): if it starts
holding, the xfail fails and the test must be promoted."""

import math

import numpy as np
import pytest

from experiments.harness import run_campaign
from experiments.sim.spec import RunSpec

ASPHALT = ["lane_change_dry", "lane_change_wet", "j_turn_dry", "j_turn_wet"]
SNOW = ["lane_change_snow", "j_turn_snow"]


@pytest.fixture(scope="session")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    specs = []
    for m in ASPHALT:
        specs += [RunSpec(m, "none", None, "hybrid"), RunSpec(m, "fuzzy1", None, "conventional"),
                  RunSpec(m, "fuzzy2", None, "conventional"),
                  RunSpec(m, "stock", None, "conventional"), RunSpec(m, "stock", None, "hybrid"),
                  RunSpec(m, "proposed", "active_set", "hybrid")]
    specs += [RunSpec(m, "proposed", "active_set", "hybrid") for m in SNOW]
    rows, failures, _ = run_campaign(specs, out, jobs=2, quiet=True)
    assert not failures, failures
    return {(r["maneuver"], r["controller"], r["powertrain"]): r for r in rows}


def k(runs, m, c, pt, key):
    v = runs[(m, c, pt)][key]
    return 0.0 if v is None else v


def test_claim1_no_vsc_loses_control_on_asphalt(runs):
    for m in ("lane_change_wet", "j_turn_dry", "j_turn_wet"):
        assert k(runs, m, "none", "hybrid", "beta_dev_max_deg") > 0, m


@pytest.mark.xfail(strict=True, reason="on the dry lane change (one lane, 3.5 m, in 1.0 s of "
                   "steering at 90 deg) the car without VSC peaks at beta 5.3 deg, under Eq 7's "
                   "7.3 deg; the former 16 m lane change (3 s of steering) exceeded it by 2.3 deg; "
                   "see reproduction.md")
def test_claim1_no_vsc_loses_control_on_the_dry_lane_change(runs):
    assert k(runs, "lane_change_dry", "none", "hybrid", "beta_dev_max_deg") > 0


def test_claim2_fuzzy1_tracks_yaw_better_than_fuzzy2(runs):
    for m in ("lane_change_dry", "j_turn_dry", "j_turn_wet"):
        assert (k(runs, m, "fuzzy1", "conventional", "r_err_rms_degs")
                < k(runs, m, "fuzzy2", "conventional", "r_err_rms_degs")), m


def test_claim2_fuzzy1_tracks_yaw_better_on_the_wet_lane_change(runs):
    # holds since Fig 11's orientation fix and the gear-aware TCS, by a thin margin (r rms
    # 0.79 vs 0.81 deg/s with the default k_us_source = "value"; 0.65 vs 0.94 with "plant")
    assert (k(runs, "lane_change_wet", "fuzzy1", "conventional", "r_err_rms_degs")
            < k(runs, "lane_change_wet", "fuzzy2", "conventional", "r_err_rms_degs"))


def test_claim2_fuzzy1_has_higher_beta_than_fuzzy2(runs):
    # Fig 11's rows read as the yaw-rate error, relative to the turn (vsc/fuzzy.py)
    for m in ASPHALT:
        assert (k(runs, m, "fuzzy1", "conventional", "beta_max_deg")
                > k(runs, m, "fuzzy2", "conventional", "beta_max_deg")), m


def test_claim3_hybrid_stock_beats_conventional_stock(runs):
    for m in ("lane_change_dry", "lane_change_wet"):
        con, hyb = (runs[(m, "stock", pt)] for pt in ("conventional", "hybrid"))
        assert hyb["vx_err_max_kph"] < con["vx_err_max_kph"], m
        assert hyb["e_total_kj"] < con["e_total_kj"], m
        # "the same yaw tracking": within 1 deg/s rms of each other
        assert abs(hyb["r_err_rms_degs"] - con["r_err_rms_degs"]) < 1.0, m


@pytest.mark.xfail(strict=True, reason="our hybrid stock cuts the lane-change speed error "
                   "about 2.4x on asphalt (5.32 vs 2.22, 3.18 vs 1.32 kph), not several-fold (seed "
                   "13x on dry, 6x on wet): the same PID driver floors both cars; see "
                   "reproduction.md")
def test_claim3_several_fold(runs):
    for m in ("lane_change_dry", "lane_change_wet"):
        con, hyb = (runs[(m, "stock", pt)] for pt in ("conventional", "hybrid"))
        assert con["vx_err_max_kph"] >= 3 * hyb["vx_err_max_kph"], m


def test_claim4_proposed_speed_error_far_below_stock(runs):
    # the claim's speed part is the lane changes' (SPEC: "keeps the lane-change speed error far
    # below stock"); on the J-turns the seed's own proposed VSC is not below stock either
    for m in ("lane_change_dry", "lane_change_wet"):
        p, s = runs[(m, "proposed", "hybrid")], runs[(m, "stock", "conventional")]
        assert p["vx_err_max_kph"] < 0.5 * s["vx_err_max_kph"] or p["vx_err_max_kph"] < 1.5, m


def test_claim4_proposed_yaw_tracking_comparable(runs):
    for m in ("lane_change_dry", "lane_change_wet", "j_turn_dry"):
        p, s = runs[(m, "proposed", "hybrid")], runs[(m, "stock", "conventional")]
        assert p["r_err_rms_degs"] < s["r_err_rms_degs"] + 1.0, m


@pytest.mark.xfail(strict=True, reason="on the wet J-turn, measured against the nominal Eq 4/5 "
                   "target every controller's KPIs use, the proposed VSC's r rms is 5.6 vs 3.1 "
                   "deg/s (stock Fuzzy2): while beta > Eq 7 it lowers its own target (Section "
                   "5.3.2); against that adapted target it is 0.4; see reproduction.md")
def test_claim4_proposed_yaw_tracking_comparable_on_the_wet_j_turn(runs):
    p, s = runs[("j_turn_wet", "proposed", "hybrid")], runs[("j_turn_wet", "stock", "conventional")]
    assert p["r_err_rms_degs"] < s["r_err_rms_degs"] + 1.0


def test_claim4_proposed_beta_comparable(runs):
    for m in ASPHALT:
        p, s = runs[(m, "proposed", "hybrid")], runs[(m, "stock", "conventional")]
        assert p["beta_max_deg"] < s["beta_max_deg"] + 1.0, m


def test_claim4_proposed_uses_less_energy_on_all_asphalt(runs):
    for m in ASPHALT:
        assert (runs[(m, "proposed", "hybrid")]["e_total_kj"]
                < runs[(m, "stock", "conventional")]["e_total_kj"]), m


def test_claim5_slips_inside_the_bound(runs):
    for m in ASPHALT + SNOW:
        r = runs[(m, "proposed", "hybrid")]
        # the allocator's slips hold the bound exactly; the tracked slips overshoot it by at
        # most a few hundredths (slip controller transient)
        assert r["alloc_viol_max"] <= 1e-9, m
        assert r["slip_bound_viol_max"] < 0.05, m


@pytest.mark.xfail(strict=True, reason="on snow our proposed VSC's peak slip is 2.9% / 2.7% "
                   "(lane change / J-turn), not below 1% (seed Fig 67-68): no slip-bound rule "
                   "gives both Eq 92's dry peak and 1% on App. B's snow curve; see reproduction.md")
def test_claim5_snow_slip_below_one_percent(runs):
    for m in SNOW:
        assert runs[(m, "proposed", "hybrid")]["slip_max"] < 0.01, m


def test_claim6_driveline_and_battery_within_limits(runs):
    for m in ASPHALT:
        r = runs[(m, "proposed", "hybrid")]
        assert r["twist_max_deg"] < 0.5, m
        assert r["i_batt_max_a"] <= 600 * 1.05 and r["i_batt_min_a"] >= -300 * 1.05, m


def test_claim6_stress_below_yield(runs):
    for m in ASPHALT:
        assert runs[(m, "proposed", "hybrid")]["shaft_stress_max_mpa"] < 144.8, m


def test_claim7_roll_few_degrees_below_rollover(runs):
    for m in ASPHALT:
        r = runs[(m, "proposed", "hybrid")]
        assert r["phi_max_deg"] < 8.0, m
        assert r["ay_max"] < r["rollover_ay"] and r["rollover_margin"] > 0, m
        assert math.isfinite(r["rollover_ay"])
        assert np.isfinite(r["phi_max_deg"])
