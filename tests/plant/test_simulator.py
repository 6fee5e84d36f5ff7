"""The stepping plant: trim hold, motor step, torque-free spin, RK4 against solve_ivp, ground."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant import StateError
from plant.battery import open_circuit_voltage_v, soc_rate_per_s
from plant.dynamics import derivatives, rotation_from_quaternion
from plant.motor import motor_current_a, omega_dot_rad_s2, steady_speed_rad_s
from plant.power import make_supply_solver
from plant.simulator import TRUTH_COLUMNS, Plant

V_SUPPLY = 4.0


def _trim_duty(params, v):
    mo = params.motor
    return (params.hover_omega_rad_s / mo.k_m_rad_s_per_v + mo.delta_offset_v) / v


def test_trim_hold_free_flight_10s(params):
    w = params.hover_omega_rad_s
    x0 = [1.0, -2.0, -3.0, 0, 0, 0, 0, 0, 0.7, 0, 0, 0]
    sim = Plant(params, ground=False, x0=x0, omega0=[w] * 4, fixed_supply_v=V_SUPPLY)
    d = _trim_duty(params, V_SUPPLY)
    for _ in range(10_000):
        sim.step((d, d, d, d))
    st = sim.state
    assert st.t_s == pytest.approx(10.0)
    assert st.position_m == pytest.approx((1.0, -2.0, -3.0), abs=1e-6)
    assert st.euler_rad == pytest.approx((0.0, 0.0, 0.7), abs=1e-6)
    assert st.omega_rad_s == pytest.approx([w] * 4, abs=1e-6)


def test_motor_step_time_constant_and_final_speed(params):
    mo = params.motor
    d = 0.8
    # 0.1 ms steps so that T_m = 0.0821 s is a whole number of steps
    sim = Plant(params, 1e-4, ground=False, x0=[0, 0, -100] + [0] * 9, fixed_supply_v=V_SUPPLY)
    final = steady_speed_rad_s(d * V_SUPPLY, mo.k_m_rad_s_per_v, mo.delta_offset_v)  # eq 11.17
    steps_tm = round(mo.t_m_s / sim.dt_s)
    assert steps_tm * sim.dt_s == pytest.approx(mo.t_m_s)
    for _ in range(steps_tm):
        sim.step((d,) * 4)
    assert sim.state.omega_rad_s[0] / final == pytest.approx(1 - math.exp(-1), abs=1e-6)
    for _ in range(20000 - steps_tm):
        sim.step((d,) * 4)
    assert sim.state.omega_rad_s == pytest.approx([final] * 4, rel=1e-9)


def test_full_throttle_on_full_battery_gives_16g(params):
    sim = Plant(params, ground=False, x0=[0, 0, -10] + [0] * 9)  # rotor speed ignores flight
    for _ in range(1500):
        sim.step((1.0,) * 4)
    w = sim.state.omega_rad_s[0]
    thrust_g = params.rotor.k_t * w**2 / params.environment.gravity_m_s2 * 1e3
    assert thrust_g == pytest.approx(16.0, rel=0.01)
    assert w == pytest.approx(2167, rel=0.005)


def test_hover_duty_well_inside_range(params):
    from plant.calibration import hover_trim

    full = hover_trim(params, 1.0)
    low = hover_trim(params, 0.1)
    assert 0.5 < full.duty < low.duty < 0.95


def test_failed_motor_spins_down(params):
    w = params.hover_omega_rad_s
    sim = Plant(params, ground=False, x0=[0, 0, -10] + [0] * 9, omega0=[w] * 4)
    sim.set_motor_health(2, 0.0)
    for _ in range(1000):
        sim.step((0.8,) * 4)
    om = sim.state.omega_rad_s
    assert om[2] == pytest.approx(w * math.exp(-1.0 / params.motor.t_m_s), rel=1e-3)
    assert min(om[0], om[1], om[3]) > 1000
    with pytest.raises(StateError):
        sim.set_motor_health(4, 1.0)
    with pytest.raises(StateError):
        sim.set_motor_health(0, 1.5)


def test_torque_free_spin_conserves_momentum_and_energy(params):
    rb = params.rigid_body
    jmat = np.diag([rb.jxx_kg_m2, rb.jyy_kg_m2, rb.jzz_kg_m2])
    x0 = [0, 0, -5, 0, 0, 0, 0.1, 0.2, 0.3, 3.0, -2.0, 5.0]
    sim = Plant(params, ground=False, x0=x0)

    def momentum_energy():
        st = sim.state
        rates = np.array(st.rates_rad_s)
        rot = rotation_from_quaternion(*st.quaternion_wxyz)
        return rot @ (jmat @ rates), 0.5 * rates @ jmat @ rates

    l0, e0 = momentum_energy()
    for _ in range(3000):
        sim.step((0.0,) * 4)
    l1, e1 = momentum_energy()
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-9 * np.linalg.norm(l0))
    assert e1 == pytest.approx(e0, rel=1e-9)
    assert sim.state.rates_rad_s != pytest.approx((3.0, -2.0, 5.0), abs=1e-3)  # it did tumble


def _segments(params):
    d = _trim_duty(params, 4.0)
    return [
        (0.0, (d, d, d, d)),
        (0.3, (d - 0.002, d + 0.002, d + 0.002, d - 0.002)),  # roll right
        (0.45, (d + 0.002, d - 0.002, d - 0.002, d + 0.002)),  # and back
        (0.6, (d, d, d, d)),
        (0.8, (d + 0.002, d + 0.002, d - 0.002, d - 0.002)),  # pitch up
        (0.95, (d - 0.002, d - 0.002, d + 0.002, d + 0.002)),  # and back
        (1.2, (d + 0.03, d - 0.03, d + 0.03, d - 0.03)),  # yaw
        (1.6, (0.9, 0.9005, 0.9, 0.9)),  # climb
        (2.0, None),
    ]


def _reference_ode(params, spin):
    supply = make_supply_solver(params)
    ba = params.battery

    def rhs(_t, y, duties):
        omega = y[12:16]
        ocv = open_circuit_voltage_v(y[16], ba.ocv_soc, ba.ocv_v)
        v, i, *wd = supply(ocv, ba.internal_resistance_ohm, list(omega), duties, duties)
        dx = derivatives(y[:12], omega, wd, params, spin)
        return np.concatenate([dx, wd, [soc_rate_per_s(i, ba.capacity_mah, ba.usable_capacity_fraction)]])

    return rhs


@pytest.mark.parametrize("spin", ["as_printed", "eq_11_13"])
@pytest.mark.parametrize("dt_s", [1e-3])
def test_rk4_matches_solve_ivp_and_euler_form(params, dt_s, spin):
    w = params.hover_omega_rad_s
    x0 = [0, 0, -2, 0.5, -0.2, 0.1, 0.05, -0.03, 0.2, 0.1, -0.1, 0.05]
    sim = Plant(params, dt_s, ground=False, x0=x0, omega0=[w] * 4, soc0=0.9, spin=spin)
    rhs = _reference_ode(params, spin)
    y = np.array([*x0, w, w, w, w, 0.9])
    segs = _segments(params)
    max_att = 0.0
    for (t0, duties), (t1, _) in zip(segs, segs[1:], strict=False):
        n = round((t1 - t0) / dt_s)
        sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-12, atol=1e-12, args=(duties,),
                        dense_output=True)
        y = sol.y[:, -1]
        for k in range(n):
            sim.step(duties)
            if k % 50 == 49:  # the quaternion form agrees with the Euler form along the way
                yk = sol.sol(t0 + (k + 1) * dt_s)
                row = np.array(sim.truth_row())
                wrapped = (row[7:10] - yk[6:9] + np.pi) % (2 * np.pi) - np.pi
                np.testing.assert_allclose(wrapped, 0.0, atol=1e-8)
                max_att = max(max_att, float(np.max(np.abs(yk[6:8]))))
    assert max_att < 1.0  # well away from the Euler singularity
    row = np.array(sim.truth_row())
    assert row[0] == pytest.approx(2.0)
    got = np.concatenate([row[1:17], [row[19]]])
    got[6:9] = y[6:9] + (got[6:9] - y[6:9] + np.pi) % (2 * np.pi) - np.pi
    scale = np.maximum(np.abs(y), 1.0)
    assert np.max(np.abs(got - y) / scale) < 1e-9
    assert max_att > 0.1  # the manoeuvre did move the attitude
    assert np.max(np.abs(got - y) / scale) > 0.0  # two integrators, not one computation twice


def test_ground_rest_and_takeoff(params):
    sim = Plant(params)
    assert sim.landed
    for _ in range(500):
        sim.step((0.7,) * 4)  # thrust below weight
    st = sim.state
    assert st.position_m == (0.0, 0.0, 0.0) and st.landed
    assert st.specific_force_m_s2 == pytest.approx((0.0, 0.0, -params.environment.gravity_m_s2))
    for _ in range(1000):
        sim.step((0.95,) * 4)
    st = sim.state
    assert not st.landed and st.position_m[2] < -0.05


def test_touchdown_does_not_sink_or_bounce(params):
    sim = Plant(params, x0=[0, 0, -0.5] + [0] * 9)
    assert not sim.landed
    zs = []
    for _ in range(2000):
        sim.step((0.0,) * 4)
        zs.append(sim.state.position_m[2])
    assert max(zs) <= 0.0
    assert sim.landed and zs[-1] == 0.0
    assert sim.state.velocity_body_m_s == (0.0, 0.0, 0.0)
    first_contact = zs.index(0.0)
    assert all(z == 0.0 for z in zs[first_contact:])


def test_wind_pushes_north(params):
    w = params.hover_omega_rad_s
    sim = Plant(params, ground=False, x0=[0, 0, -5] + [0] * 9, omega0=[w] * 4, fixed_supply_v=4.0)
    d = _trim_duty(params, 4.0)
    for _ in range(1000):
        sim.step((d,) * 4, wind_force_n=(0.01, 0.0, 0.0))
    x = sim.state.position_m[0]
    assert x == pytest.approx(0.5 * 0.01 / params.rigid_body.mass_kg * 1.0, rel=1e-6)


def test_bad_inputs(params):
    sim = Plant(params)
    with pytest.raises(StateError):
        sim.step((0.5, 0.5, 0.5))
    with pytest.raises(StateError):
        sim.step((0.5, 0.5, 0.5, 1.5))
    with pytest.raises(StateError):
        sim.step((0.5, 0.5, 0.5, float("nan")))
    with pytest.raises(StateError):
        Plant(params, x0=[0, 0, 1.0] + [0] * 9)
    with pytest.raises(StateError):
        Plant(params, dt_s=0.0)


def test_truth_row_matches_columns(params):
    sim = Plant(params)
    sim.step((0.5,) * 4)
    row = sim.truth_row()
    assert len(row) == len(TRUTH_COLUMNS)
    st = sim.state
    assert dict(zip(TRUTH_COLUMNS, row, strict=True))["vbat"] == st.vbat_v
    assert dict(zip(TRUTH_COLUMNS, row, strict=True))["omega3"] == st.omega_rad_s[2]


def test_deterministic(params):
    def run():
        sim = Plant(params)
        for k in range(300):
            sim.step((0.9, 0.92, 0.91, 0.93 - 1e-4 * k))
        return sim.truth_row()

    assert run() == run()


def test_supply_matches_motor_laws(params):
    mo, ro, ba = params.motor, params.rotor, params.battery
    omegas = [1400.0, 1500.0, 300.0, 2000.0]
    duties = [0.8, 0.9, 0.1, 0.6]
    drives = [0.8, 0.45, 0.1, 0.6]  # motor 2 at half health, motor 3 below delta*
    v, i, *wd = make_supply_solver(params)(3.9, ba.internal_resistance_ohm, omegas, duties, drives)
    expect_wd = [omega_dot_rad_s2(w, a * v, mo.k_m_rad_s_per_v, mo.delta_offset_v, mo.t_m_s)
                 for w, a in zip(omegas, drives, strict=True)]
    assert wd == pytest.approx(expect_wd, rel=1e-12)
    currents = [motor_current_a(w, a, ro.k_q, ro.j_r_kg_m2, mo.k_t_nm_per_a, mo.no_load_current_a)
                for w, a in zip(omegas, wd, strict=True)]
    assert i == pytest.approx(ba.avionics_current_a + sum(d * c for d, c in zip(duties, currents, strict=True)))
    assert v == pytest.approx(3.9 - ba.internal_resistance_ohm * i, rel=1e-12)
