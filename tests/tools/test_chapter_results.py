"""The chapter's results (SEED_FACTS "Results") reproduced on emulated flights."""

import pytest

from tools import results


def test_a_disturbance_settles_within_5_s():
    r = results.result_a()
    assert not r["crash"]
    assert r["peak_tilt_deg"] > 0.5  # the kick did move it
    assert r["settling_time_s"] is not None and r["settling_time_s"] <= 5.0


def test_b_elevator_chirp_pitch_follows_the_setpoint_at_low_frequency():
    r = results.result_b()
    assert not r["crash"]
    low = r["pitch_per_setpoint"][0]  # 0.4 Hz
    assert low["coherence"] > 0.9
    assert 0.7 < low["gain"] < 1.3
    assert r["pitch_per_setpoint"][-1]["gain"] < 0.3  # 3 Hz: far above the bandwidth
    assert r["pitch_bandwidth_hz"] is not None and r["pitch_bandwidth_hz"] > 0.5
    # pitch rate is the derivative of pitch: about 2 pi f times the pitch gain
    rate = r["rate_per_setpoint_rad_s_per_rad"][0]
    assert rate["gain"] == pytest.approx(2 * 3.14159 * rate["f_hz"] * low["gain"], rel=0.3)


def test_c_throttle_chirp_heave_follows_to_about_1_hz_and_falls_off_above():
    r = results.result_c()
    assert not r["crash"]
    bw = r["heave_bandwidth_hz"]
    assert bw is not None and 0.7 <= bw <= 2.5  # the chapter: "about 1 Hz"
    assert bw <= r["motor_bandwidth_hz"] * 1.05  # the motor lag (eq 11.27) bounds it
    gains = {round(g["f_hz"], 1): g["gain"] for g in r["heave_accel_gain_m_s2_per_us"]}
    f_low, f_high = min(gains), max(gains)
    # falls off above the bandwidth at least as the motor's own first-order lag does (at 3 Hz
    # 1 / sqrt(1 + (3 / 1.94)^2) = 0.54; the ideal vehicle 0.48, the built one 0.50)
    motor_lag = 1 / (1 + (f_high / r["motor_bandwidth_hz"]) ** 2) ** 0.5
    assert gains[f_high] < gains[f_low] * motor_lag


def test_d_hover_endurance_is_about_8_minutes_and_a_built_motor_gives_about_16_g():
    r = results.result_d()
    # fitted: the nominal vehicle's figures are the fit's targets, recomputed by other paths
    assert r["model_hover_endurance_s"] == pytest.approx(480.0, rel=0.10)
    # (the plant's cell discharges 0.35 % in the second its motors take to settle: 0.2 % less)
    assert r["nominal_full_throttle_g"] == pytest.approx(r["fitted_to_full_throttle_g"], rel=5e-3)
    # predicted: a built vehicle's motors spread about the 16 g (k_T, K_m a few percent each)
    built = r["built_full_throttle_g"]
    assert len(set(built)) == 4 and all(14.0 < g < 18.0 for g in built)
    assert r["built_thrust_to_weight"] > 1.5  # the chapter: 4 x 16 g against 40 g, about 1.5x


def test_e_loop_fits_5_ms_at_8_mhz_with_binary_imu_at_115200():
    r = results.result_e()
    assert r["fits"] and r["overruns"] == 0
    assert r["cycles_budget"] == 40_000
    assert 0 < r["cycles_max"] < r["cycles_budget"] and r["margin_pct"] > 0
    assert r["rx_load_pct"] < 100 and r["tx_load_pct"] < 100
