"""KPIs on synthetic time series with closed-form answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.sim.kpis import KPI_KEYS, KpiError, compute_kpis, rollover_threshold

WHEELS = ("fl", "fr", "rl", "rr")
N = 1001
DT = 1e-3


def base_ts(n: int = N) -> dict[str, np.ndarray]:
    t = np.arange(n) * DT
    z = np.zeros(n)
    ts: dict[str, np.ndarray] = {
        "t": t, "x": 25.0 * t, "y": z.copy(), "psi": z.copy(),
        "vx": np.full(n, 24.0), "vx_des": np.full(n, 25.0), "vy": z.copy(),
        "r": z.copy(), "r_des": np.radians(2.0) * np.sin(2 * np.pi * t),
        "beta": z.copy(), "beta_max": np.full(n, np.radians(5.0)),
        "ax": z.copy(), "ay": z.copy(), "phi": z.copy(), "delta_sw": z.copy(),
        "delta": z.copy(), "vsc_active": np.ones(n, dtype=bool),
        "T_em_f": z.copy(), "T_em_r": z.copy(), "I_batt": z.copy(), "soc": np.full(n, 0.9),
        "twist_f": z.copy(), "twist_r": z.copy(),
        "e_brake": 1000.0 * t, "e_batt": 2000.0 * t, "e_fuel": 5000.0 * t,
        "kpi_window": np.arange(n) < 1000,  # rows 0..999: one whole period of r_des
    }
    for w in WHEELS:
        for c in ("s", "s_des", "Fx", "Fy", "Fz", "omega", "T_ehb", "p", "twist", "T_hs"):
            ts[f"{c}_{w}"] = z.copy()
        ts[f"slip_bound_{w}"] = np.full(n, np.nan)
    for c in ("alloc_call_ns", "alloc_iter", "alloc_flops", "alloc_gap", "alloc_viol", "alloc_err"):
        ts[c] = np.full(n, np.nan)
    ts["alloc_status"] = np.array([""] * n, dtype=object)
    ts["alloc_fallback"] = np.zeros(n, dtype=bool)
    return ts


META = {"maneuver": "m", "controller": "proposed", "powertrain": "hybrid", "solver": "x",
        "mass": 2200.0, "track": 1.57, "h_cg": 0.58, "shaft_radius": 0.015,
        "yield_mpa": 144.8, "flops_exact": True}


def test_keys_and_tracking_errors_closed_form():
    k = compute_kpis(base_ts(), META)
    assert set(KPI_KEYS) <= set(k)
    assert k["vx_err_max_kph"] == pytest.approx(3.6)
    assert k["vx_err_rms_kph"] == pytest.approx(3.6)
    assert k["r_err_max_degs"] == pytest.approx(2.0)
    assert k["r_err_rms_degs"] == pytest.approx(2.0 / math.sqrt(2.0))  # whole period
    assert k["beta_max_deg"] == 0.0
    assert k["beta_dev_max_deg"] is None
    assert k["window_s"] == pytest.approx(1.0)


def test_beta_deviation_over_eq7():
    ts = base_ts()
    ts["beta"] = -np.radians(7.0) * np.sin(np.pi * ts["t"])  # peak 7 deg at t = 0.5
    k = compute_kpis(ts, META)
    assert k["beta_max_deg"] == pytest.approx(7.0)
    assert k["beta_dev_max_deg"] == pytest.approx(2.0)


def test_energy_over_window_hybrid_and_conventional():
    ts = base_ts()
    win = np.zeros(N, dtype=bool)
    win[100:600] = True  # 500 steps of 1 ms
    ts["kpi_window"] = win
    k = compute_kpis(ts, META)
    assert k["e_brake_kj"] == pytest.approx(0.5)
    assert k["e_traction_kj"] == pytest.approx(1.0)  # battery, 2 kW x 0.5 s
    assert k["e_total_kj"] == pytest.approx(1.5)
    kc = compute_kpis(ts, {**META, "powertrain": "conventional"})
    assert kc["e_traction_kj"] == pytest.approx(2.5)  # fuel, 5 kW x 0.5 s
    assert kc["e_total_kj"] == pytest.approx(3.0)


def test_brake_energy_eq9_without_cumulative_column():
    ts = base_ts()
    del ts["e_brake"]
    for w in WHEELS:
        ts[f"omega_{w}"] = np.full(N, 70.0)
        ts[f"T_ehb_{w}"] = np.full(N, 100.0)
    ts["kpi_window"] = np.ones(N, dtype=bool)
    k = compute_kpis(ts, META)
    # 4 wheels x 7 kW x 1.0 s (1000 steps, the last row has no successor)
    assert k["e_brake_kj"] == pytest.approx(28.0)


def test_slip_twist_stress_battery_roll_path():
    ts = base_ts()
    ts["s_fl"] = 0.05 * np.sin(2 * np.pi * ts["t"])
    ts["s_rr"] = np.full(N, -0.12)
    ts["slip_bound_fl"] = np.full(N, 0.04)
    ts["slip_bound_rr"] = np.full(N, 0.15)
    ts["twist_rl"] = np.radians(0.3) * np.sin(2 * np.pi * ts["t"])
    ts["I_batt"] = 500.0 * np.sin(2 * np.pi * ts["t"]) - 100.0
    ts["soc"] = 0.9 - 0.01 * ts["t"]
    ts["phi"] = np.radians(4.0) * np.sin(2 * np.pi * ts["t"])
    ts["ay"] = 6.0 * np.sin(2 * np.pi * ts["t"])
    ts["y_des"] = np.full(N, 0.2)
    k = compute_kpis(ts, {**META, "shaft_k": 1.0e5})
    assert k["slip_max_fl"] == pytest.approx(0.05)
    assert k["slip_max_rr"] == pytest.approx(0.12)
    assert k["slip_max_fr"] == 0.0
    assert k["slip_max"] == pytest.approx(0.12)
    assert k["slip_bound_viol_max"] == pytest.approx(0.01)
    assert k["twist_max_deg"] == pytest.approx(0.3)
    r = 0.015
    J = math.pi * r**4 / 2
    tau = 1.0e5 * math.radians(0.3) * r / J
    assert k["shaft_stress_max_mpa"] == pytest.approx(tau / 1e6)
    assert k["shaft_stress_margin"] == pytest.approx(1 - tau / 1e6 / 144.8)
    assert k["i_batt_max_a"] == pytest.approx(400.0)
    assert k["i_batt_min_a"] == pytest.approx(-600.0)
    assert k["soc_swing"] == pytest.approx(0.01 * 0.999)
    assert k["phi_max_deg"] == pytest.approx(4.0)
    assert k["ay_max"] == pytest.approx(6.0)
    thr = 9.81 * (0.785 - 0.58 * math.sin(math.radians(4))) / (0.58 * math.cos(math.radians(4)))
    assert k["rollover_ay"] == pytest.approx(thr)
    assert k["rollover_margin"] == pytest.approx(1 - 6.0 / thr)
    assert k["path_dev_max_m"] == pytest.approx(0.2)


def test_stress_printed_form_and_from_torque():
    ts = base_ts()
    ts["twist_fl"] = np.full(N, 0.01)
    k = compute_kpis(ts, {**META, "shaft_G": 79.3e9, "shaft_length": 0.6})
    assert k["shaft_stress_max_mpa"] == pytest.approx(0.015 * 0.01 * 79.3e9 / 0.6 / 1e6)
    ts["T_hs_fr"] = np.full(N, -700.0)
    J = 1.0e-7
    k2 = compute_kpis(ts, {**META, "shaft_J": J})  # no k, no G/l: from the torque
    assert k2["shaft_stress_max_mpa"] == pytest.approx(700.0 * 0.015 / J / 1e6)
    ts["tau_f"] = np.full(N, 50e6)
    assert compute_kpis(ts, META)["shaft_stress_max_mpa"] == pytest.approx(50.0)


def test_stress_with_driveline_param_names():
    ts = base_ts()
    ts["twist_fl"] = np.full(N, math.radians(0.41))
    meta = {k: v for k, v in META.items() if k != "shaft_radius"}
    k = compute_kpis(ts, {**meta, "d_hs": 0.030, "k_hs": 1.0e5})
    J = math.pi * 0.015**4 / 2
    assert k["shaft_stress_max_mpa"] == pytest.approx(1e5 * math.radians(0.41) * 0.015 / J / 1e6)
    assert 120 < k["shaft_stress_max_mpa"] < 144.8  # powertrain.toml: 720 Nm -> ~136 MPa


def test_seed_rollover_number():
    # Section 5.6: t ~ 1.57 m, h = 0.58 m, phi = 6 deg -> "12.2 m/s^2"
    assert rollover_threshold(1.57, 0.58, math.radians(6.0)) == pytest.approx(12.2, abs=0.2)


def test_run_without_allocation():
    k = compute_kpis(base_ts(), META)
    assert k["alloc_calls"] == 0
    assert k["alloc_fallbacks"] == 0
    assert k["alloc_status_counts"] == {}
    for key in ("alloc_call_ns_median", "alloc_call_ns_p99", "alloc_iter_max", "alloc_gap_max",
                "alloc_viol_max", "slip_bound_viol_max"):
        assert k[key] is None
    ts = base_ts()
    for c in list(ts):
        if c.startswith("alloc_") or c.startswith("slip_bound"):
            del ts[c]
    k = compute_kpis(ts, META)
    assert k["alloc_calls"] == 0 and k["alloc_call_ns_median"] is None


def test_allocation_statistics():
    ts = base_ts()
    calls = np.arange(N) % 10 == 0  # 101 calls
    idx = np.flatnonzero(calls)
    ts["alloc_call_ns"][idx] = np.arange(1, idx.size + 1) * 1000.0  # 1..101 us
    ts["alloc_iter"][idx] = np.arange(idx.size) % 7
    ts["alloc_flops"][idx] = 500.0
    ts["alloc_gap"][idx] = 1e-9
    ts["alloc_gap"][idx[5]] = np.nan  # no reference on that call
    ts["alloc_gap"][idx[7]] = 1e-3
    ts["alloc_viol"][idx] = 0.0
    ts["alloc_err"][idx] = 2.0
    st = ts["alloc_status"]
    for j, i in enumerate(idx):
        st[i] = "max_iter" if j < 3 else "optimal"
    ts["alloc_fallback"][idx[:2]] = True
    ts["slip_bound_fl"][idx] = 0.1
    k = compute_kpis(ts, {**META, "flops_exact": False})
    assert k["alloc_calls"] == 101
    assert k["alloc_call_ns_median"] == pytest.approx(51_000.0)
    assert k["alloc_call_ns_p99"] == pytest.approx(np.percentile(np.arange(1, 102) * 1e3, 99))
    assert k["alloc_call_ns_max"] == 101_000.0
    assert k["alloc_iter_max"] == 6 and k["alloc_iter_median"] == 3
    assert k["alloc_flops_median"] == 500.0 and k["alloc_flops_exact"] is False
    assert k["alloc_gap_median"] == pytest.approx(1e-9)
    assert k["alloc_gap_max"] == pytest.approx(1e-3)
    assert k["alloc_err_max"] == 2.0 and k["alloc_viol_max"] == 0.0
    assert k["alloc_fallbacks"] == 2
    assert k["alloc_status_counts"] == {"max_iter": 3, "optimal": 98}
    assert k["slip_bound_viol_max"] == 0.0  # slips are zero: inside the bound


def test_empty_window():
    ts = base_ts()
    ts["kpi_window"] = np.zeros(N, dtype=bool)
    k = compute_kpis(ts, META)
    for key in ("vx_err_max_kph", "vx_err_rms_kph", "r_err_max_degs", "beta_max_deg",
                "beta_dev_max_deg", "slip_max", "twist_max_deg", "i_batt_max_a", "phi_max_deg",
                "rollover_ay", "rollover_margin", "path_dev_max_m"):
        assert k[key] is None, key
    assert k["e_brake_kj"] == 0.0 and k["e_traction_kj"] == 0.0 and k["e_total_kj"] == 0.0
    assert k["window_s"] == 0.0


def test_no_window_column_means_whole_run_and_json_safe():
    import json

    ts = base_ts()
    del ts["kpi_window"]
    k = compute_kpis(ts, META)
    assert k["e_brake_kj"] == pytest.approx(1.0)  # 1 kW over the whole 1.0 s
    json.dumps(k, allow_nan=False)


def test_bad_input_one_line_error():
    ts = base_ts()
    del ts["vx_des"]
    with pytest.raises(KpiError, match="vx_des"):
        compute_kpis(ts, META)
    ts = base_ts()
    ts["r"] = np.zeros(5)
    with pytest.raises(KpiError, match="'r'"):
        compute_kpis(ts, META)
    with pytest.raises(KpiError, match="track"):
        compute_kpis(base_ts(), {**META, "track": "wide"})
