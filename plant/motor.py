"""Brushed coreless motor + rotor: chapter eq 11.17 dynamics and an electrical model for the battery.

Dynamics, eq 11.17 (chapter section 11.4.1.3, constants eqs 11.25 and 11.27):

    Omega_dot = (K_m (delta - delta*) - Omega) / T_m

Interpretation of delta (the chapter gives no unit; ESTIMATE, see plant/vehicles/kaylion.toml):
delta = health * duty * V_bat, the mean terminal voltage in volts that the ESC's MOSFET applies,
using the battery's loaded voltage; delta* is a voltage offset fitted so that full throttle on a
full battery reaches the bench's 16 g (plant/calibration.py). Below delta* the motor is not
driven (the linear law would ask for a negative speed); the rotor then coasts down with T_m.

Electrical model (ESTIMATE, WIRE_FORMATS s7 data points): the motor's current balances the shaft
torque, I_m = I0 + (k_Q Omega^2 + J_r Omega_dot) / K_t, with K_t = K_e from the 8,000 kV rating.
It never goes negative: one low-side MOSFET with a freewheel diode cannot return energy to the
cell. The battery sees duty * I_m (the MOSFET conducts for that fraction of the PWM period).
"""

from __future__ import annotations

import math


def torque_constant_nm_per_a(kv_rpm_per_v: float) -> float:
    """K_t = K_e in N m/A (= V s/rad) of a DC motor rated `kv_rpm_per_v` rpm per volt."""
    return 60.0 / (2.0 * math.pi * kv_rpm_per_v)


def steady_speed_rad_s(delta_v: float, k_m_rad_s_per_v: float, delta_offset_v: float) -> float:
    """Final rotor speed (rad/s) for a held input delta (V), eq 11.17 with Omega_dot = 0."""
    return k_m_rad_s_per_v * max(delta_v - delta_offset_v, 0.0)


def omega_dot_rad_s2(
    omega_rad_s: float,
    delta_v: float,
    k_m_rad_s_per_v: float,
    delta_offset_v: float,
    t_m_s: float,
) -> float:
    """Rotor acceleration (rad/s^2), eq 11.17, for input delta (V) at speed omega (rad/s)."""
    target = steady_speed_rad_s(delta_v, k_m_rad_s_per_v, delta_offset_v)
    return (target - omega_rad_s) / t_m_s


def motor_current_a(
    omega_rad_s: float,
    omega_dot_rad_s2_: float,
    k_q: float,
    j_r_kg_m2: float,
    k_t_nm_per_a: float,
    no_load_current_a: float,
) -> float:
    """Winding current (A) that holds speed omega against rotor drag and accelerates the rotor."""
    torque_nm = k_q * omega_rad_s * omega_rad_s + j_r_kg_m2 * omega_dot_rad_s2_
    return max(no_load_current_a + torque_nm / k_t_nm_per_a, 0.0)
