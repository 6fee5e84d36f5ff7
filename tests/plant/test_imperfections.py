"""A built vehicle (plant/imperfections.py): the draws, and what each imperfection does to the
plant's derivative and to what the VN-100 reports."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant import load_vehicle
from plant.derivative import PlantDerivative
from plant.imperfections import (
    IDEAL,
    IDEAL_SPEC,
    Imperfections,
    build_rng,
    draw,
    ground_effect_factor,
    vibration_report,
    vn100_errors,
    window_gain,
)
from plant.sensors import Vn100Config, Vn100Model
from plant.simulator import Plant, PlantState


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


def test_the_packaged_vehicle_is_imperfect_and_its_draws_are_reproducible(vehicle):
    spec = vehicle.imperfections
    assert not spec.is_ideal
    a, b = draw(spec, build_rng(1)), draw(spec, build_rng(1))
    assert a == b and a != draw(spec, build_rng(2))
    assert len(set(a.k_t)) == 4 and not a.motors_uniform and not a.imu_ideal


def test_spreads_of_zero_draw_the_ideal_vehicle_and_one_spread_moves_no_other_draw(vehicle):
    rng = build_rng(3)
    ideal = draw(IDEAL_SPEC, rng)
    assert ideal.motors_uniform and ideal.imu_ideal and ideal.cg_offset_m == (0.0, 0.0)
    assert ideal.esc_clock == (1.0, 1.0, 1.0, 1.0)
    spec = vehicle.imperfections
    full = draw(spec, build_rng(4))
    no_cg = draw(dataclasses.replace(spec, cg_offset=0.0), build_rng(4))
    assert no_cg.cg_offset_m == (0.0, 0.0)
    assert dataclasses.replace(no_cg, cg_offset_m=full.cg_offset_m) == full


def test_normal_draws_are_clipped_at_3_sigma_and_the_esc_clocks_stay_in_tolerance(vehicle):
    spec = vehicle.imperfections
    for seed in range(200):
        b = draw(spec, build_rng(seed))
        for f in (*b.k_t, *b.k_q, *b.k_m):
            assert abs(f - 1.0) <= 3 * 0.02 + 1e-12
        for i in range(4):
            assert abs(b.esc_f_cpu_hz(i) - 9_600_000) <= 0.10 * 9_600_000 + 1
        assert max(abs(v) for v in b.imu_mount_rad) <= math.radians(3 * 0.5) + 1e-12


# rates()'s state after the height: u v w, qw qx qy qz, p q r, rotor speeds, SoC
STATE = (0.1, -0.2, 0.05, 0.999, 0.02, -0.03, 0.01, 0.2, -0.1, 0.05,
         1500.0, 1530.0, 1510.0, 1490.0, 0.8)
W = STATE[10:14]
INPUTS = (0.74, 0.75, 0.76, 0.77, 0.74, 0.75, 0.76, 0.77, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)


def _rates(model, z=-0.6):
    return model.rates(z, *STATE, INPUTS)


def test_the_ideal_build_gives_the_chapters_derivative_bit_for_bit(vehicle):
    assert _rates(PlantDerivative(vehicle, spin="eq_11_13", build=IDEAL)) == \
        _rates(PlantDerivative(vehicle, spin="eq_11_13"))


def test_a_motors_thrust_factor_moves_the_moments_and_the_heave(vehicle):
    base = PlantDerivative(vehicle, spin="eq_11_13")
    up = PlantDerivative(vehicle, spin="eq_11_13", build=dataclasses.replace(
        IDEAL, k_t=(1.05, 1.0, 1.0, 1.0)))
    d0, d1 = _rates(base), _rates(up)
    t1 = vehicle.rotor.k_t * W[0] ** 2 * 0.05  # motor 1's extra thrust
    lever = math.sqrt(2) / 2 * vehicle.rigid_body.arm_length_m
    # motor 1 is front-right: more thrust rolls left (-) and pitches up (+), eq 11.13
    assert d1[10] - d0[10] == pytest.approx(-lever * t1 / vehicle.rigid_body.jxx_kg_m2, rel=1e-9)
    assert d1[11] - d0[11] == pytest.approx(lever * t1 / vehicle.rigid_body.jyy_kg_m2, rel=1e-9)
    assert d1[5] - d0[5] == pytest.approx(-t1 / vehicle.rigid_body.mass_kg, rel=1e-9)


def test_a_motors_speed_constant_and_time_constant_set_its_own_eq_11_17(vehicle):
    build = dataclasses.replace(IDEAL, k_m=(1.0, 1.1, 1.0, 1.0), t_m=(1.0, 1.0, 0.5, 1.0))
    model = PlantDerivative(vehicle, fixed_supply_v=3.7, build=build)
    mo = vehicle.motor
    w, d = 1500.0, 0.8
    out = model.supply(1.0, w, w, w, w, d, d, d, d, d, d, d, d)
    target = mo.k_m_rad_s_per_v * (d * 3.7 - mo.delta_offset_v)
    assert out[2] == pytest.approx((target - w) / mo.t_m_s, rel=1e-12)
    assert out[3] == pytest.approx((1.1 * target - w) / mo.t_m_s, rel=1e-12)
    assert out[4] == pytest.approx((target - w) / (0.5 * mo.t_m_s), rel=1e-12)


def test_a_cg_offset_gives_the_thrust_a_moment(vehicle):
    build = dataclasses.replace(IDEAL, cg_offset_m=(0.001, -0.002))
    d0 = _rates(PlantDerivative(vehicle, spin="eq_11_13"))
    d1 = _rates(PlantDerivative(vehicle, spin="eq_11_13", build=build))
    thrust = vehicle.rotor.k_t * sum(w * w for w in W)
    rb = vehicle.rigid_body
    # CG right of the rotor centre (y < 0 here: left): the thrust rolls it towards the CG
    assert d1[10] - d0[10] == pytest.approx(-0.002 * thrust / rb.jxx_kg_m2, rel=1e-9)
    assert d1[11] - d0[11] == pytest.approx(-0.001 * thrust / rb.jyy_kg_m2, rel=1e-9)


def test_ground_effect_lifts_near_the_floor_and_vanishes_above(vehicle):
    r, h0 = 0.0275, 0.020
    assert ground_effect_factor(r, h0) == pytest.approx(1 / (1 - (r / (4 * h0)) ** 2))
    assert ground_effect_factor(r, 0.001) == pytest.approx(4 / 3)  # held at R / 2
    assert ground_effect_factor(0.0, 0.001) == 1.0
    build = dataclasses.replace(IDEAL, rotor_radius_m=r, rotor_height_m=h0)
    model = PlantDerivative(vehicle, spin="eq_11_13", build=build)
    plain = PlantDerivative(vehicle, spin="eq_11_13")
    w = vehicle.hover_omega_rad_s
    thrust = 4 * vehicle.rotor.k_t * w * w
    assert model.thrust(0.0, w, w, w, w) == pytest.approx(thrust * ground_effect_factor(r, h0))
    assert model.thrust(-2.0, w, w, w, w) == pytest.approx(thrust, rel=2e-4)
    # the heave: on the floor it climbs at the hover speeds, far above it does not
    s = [0.0] * 13 + [w] * 4 + [1.0]
    inputs = (0.77,) * 8 + (0.0,) * 6 + (False,)
    assert model.rates(0.0, *s[3:], inputs)[5] < -1.0
    assert model.rates(-2.0, *s[3:], inputs)[5] == pytest.approx(
        plain.rates(-2.0, *s[3:], inputs)[5], abs=0.01)


def test_the_rotors_angles_integrate_their_speeds(vehicle):
    plant = Plant(vehicle, dt_s=5e-3, fixed_supply_v=4.0, omega0=(1000.0,) * 4, ground=False,
                  x0=(0.0, 0.0, -5.0) + (0.0,) * 9)
    duty = (vehicle.motor.delta_offset_v + 1000.0 / vehicle.motor.k_m_rad_s_per_v) / 4.0
    for _ in range(100):
        plant.step((duty,) * 4)
    assert plant.state.omega_rad_s[0] == pytest.approx(1000.0, rel=1e-9)
    # 0.5 s at 1000 rad/s: 500 rad, in [0, 2 pi)
    assert plant.rotor_phase_rad[0] == pytest.approx(math.fmod(500.0, 2 * math.pi), abs=1e-6)
    assert all(0.0 <= a < 2 * math.pi for a in plant.state.rotor_phase_rad)


def _state(euler=(0.0, 0.0, 0.0), omega=(0.0,) * 4, phase=(0.0,) * 4, t_ns=0):
    from plant.dynamics import quaternion_from_euler

    return PlantState(t_ns, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), euler,
                      quaternion_from_euler(*euler), (0.0, 0.0, 0.0), omega, 4.0, 2.0, 0.9,
                      (0.0, 0.0, -9.781), False, False, phase)


QUIET = {"attitude_noise_deg": 0.0, "gyro_noise_rad_s": 0.0, "accel_noise_m_s2": 0.0}


def test_the_vn100_reports_its_own_axes_turned_by_its_mounting(vehicle):
    build = dataclasses.replace(IDEAL, imu_mount_rad=(math.radians(1.0), math.radians(-0.5),
                                                      math.radians(2.0)))
    model = Vn100Model(Vn100Config(**QUIET), np.random.default_rng(0),
                       vn100_errors(build, vehicle))
    sample = model.measure(_state(), 0, 0)
    yaw, pitch, roll = sample.yaw_pitch_roll_deg
    assert (roll, pitch, yaw) == pytest.approx((1.0, -0.5, 2.0), abs=1e-9)
    # gravity seen in the sensor's axes: a level body reads it tilted by the mounting
    ax, ay, az = sample.accel_m_s2
    assert ay == pytest.approx(-9.781 * math.sin(math.radians(1.0)), rel=1e-2)
    assert ax == pytest.approx(9.781 * math.sin(math.radians(-0.5)), rel=1e-2)


def test_accel_bias_tilts_the_attitude_and_gyro_errors_reach_the_rates(vehicle):
    build = dataclasses.replace(IDEAL, accel_bias_m_s2=(0.05, -0.1, 0.0),
                                gyro_bias_rad_s=(0.01, 0.0, 0.0), gyro_scale=(1.0, 1.1, 1.0))
    model = Vn100Model(Vn100Config(**QUIET), np.random.default_rng(0),
                       vn100_errors(build, vehicle))
    st = _state()
    st.rates_rad_s = (0.0, 0.2, 0.0)
    sample = model.measure(st, 0, 0)
    _, pitch, roll = sample.yaw_pitch_roll_deg
    assert roll == pytest.approx(math.degrees(0.1 / 9.781), rel=1e-9)
    assert pitch == pytest.approx(math.degrees(0.05 / 9.781), rel=1e-9)
    assert sample.angular_rate_rad_s == pytest.approx((0.01, 0.22, 0.0), abs=1e-12)


def test_the_vn100_passes_the_vibration_its_filter_window_lets_through(vehicle):
    build = dataclasses.replace(IDEAL, imbalance_kg_m=(1.5e-8, 0.0, 0.0, 0.0))
    errors = vn100_errors(build, vehicle)
    w = 1532.0
    raw = 1.5e-8 * w * w / vehicle.rigid_body.mass_kg  # m/s^2, before the frame's mode
    for window in (1, 4, 7):
        cfg = Vn100Config(imu_filter_window=window, **QUIET)
        model = Vn100Model(cfg, np.random.default_rng(0), errors)
        xs = [model.measure(_state(omega=(w, 0.0, 0.0, 0.0), phase=(a, 0.0, 0.0, 0.0)), 0, 0)
              .accel_m_s2[0] for a in np.linspace(0.0, 2 * math.pi, 64, endpoint=False)]
        amplitude = (max(xs) - min(xs)) / 2
        gain = window_gain(w / (2 * math.pi), window / 800.0)
        report = vibration_report(errors, w, window / 800.0, 200.0)
        assert report["pass_1rev"] == pytest.approx(gain)
        assert amplitude == pytest.approx(raw * gain * report["accel_1rev_m_s2"] / raw, rel=1e-3)
    assert vibration_report(errors, w, 4 / 800.0, 200.0)["alias_1rev_hz"] == pytest.approx(
        w / (2 * math.pi) - 200.0)


def test_the_ideal_sensor_is_the_chapters(vehicle):
    st = _state(euler=(0.01, -0.02, 0.3), omega=(1500.0,) * 4)
    a = Vn100Model(Vn100Config(), np.random.default_rng(5)).measure(st, 0, 0)
    b = Vn100Model(Vn100Config(), np.random.default_rng(5), vn100_errors(IDEAL, vehicle))
    assert vn100_errors(IDEAL, vehicle) is None
    assert b.measure(st, 0, 0) == a


def test_a_built_vehicle_summary_names_each_draw():
    b = Imperfections(esc_clock=(1.01, 0.99, 1.0, 1.02))
    s = b.summary()
    assert s["esc_f_cpu_hz"] == [9_696_000, 9_504_000, 9_600_000, 9_792_000]
    assert not s["ground_effect"]
