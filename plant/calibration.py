"""Steady hover trim and the two fitted parameters of the default vehicle.

- delta* (motor offset of eq 11.17, volts under the interpretation in plant/motor.py): chosen so
  that all four motors at full duty on a full battery (SoC 1, terminal voltage sagged by the
  current they draw) settle at the speed that gives the bench's full-throttle thrust (16 g,
  chapter 11.3): delta* = V_full - Omega_full / K_m, closed form.
- usable capacity fraction (plant/battery.py): the hover battery current is a function of SoC
  only, so the time to reach the cutoff is C_eff * integral(dSoC / I(SoC)) from the cutoff SoC to
  1, linear in the fraction; it is fitted so the hover time equals the chapter's 8 minutes.

`hover_trim` is the steady hover (Omega_dot = 0, four equal rotors) at a given SoC;
`hover_endurance_s` integrates the battery at hover current in time, a separate path from the
SoC-domain fit, so the two check each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.battery import COULOMBS_PER_MAH, open_circuit_voltage_v, soc_rate_per_s
from plant.errors import ParameterError
from plant.params import VehicleParams

# SoC grid of the endurance integral; the OCV table is piecewise linear, so this is fine enough
# that the fit's own discretisation error is far below the 10 % tolerance.
_SOC_STEP = 1e-4


@dataclass(frozen=True)
class HoverTrim:
    """Steady hover at one SoC: per-motor duty and current, battery voltage (V) and current (A)."""

    soc: float
    omega_rad_s: float
    duty: float
    delta_v: float
    motor_current_a: float
    v_bat: float
    i_bat: float

    @property
    def rpm(self) -> float:
        """Hover rotor speed in revolutions per minute."""
        return self.omega_rad_s * 60.0 / (2.0 * math.pi)


def full_throttle_current_a(params: VehicleParams) -> float:
    """Current (A) one motor draws at the full-throttle speed (steady state)."""
    w = params.full_throttle_omega_rad_s
    mo = params.motor
    return mo.no_load_current_a + params.rotor.k_q * w * w / mo.k_t_nm_per_a


def fit_delta_offset_v(params: VehicleParams) -> float:
    """delta* (V) that puts full duty on a full battery at the full-throttle speed."""
    mo, ba = params.motor, params.battery
    w_full = params.full_throttle_omega_rad_s
    i_motor = full_throttle_current_a(params)
    i_bat = ba.avionics_current_a + 4.0 * i_motor
    v_full = open_circuit_voltage_v(1.0, ba.ocv_soc, ba.ocv_v) - ba.internal_resistance_ohm * i_bat
    offset = v_full - w_full / mo.k_m_rad_s_per_v
    if offset < 0.0:
        raise ParameterError(
            f"[motor] k_m: a full battery ({v_full:.3f} V loaded) cannot reach "
            f"{w_full:.0f} rad/s even with delta* = 0"
        )
    # The lumped offset stands for the winding's IR drop (and more); less than that drop would
    # make the motor deliver more shaft power than its terminals take in.
    ke = mo.k_t_nm_per_a
    needed = mo.winding_resistance_ohm * i_motor + (ke - 1.0 / mo.k_m_rad_s_per_v) * w_full
    if offset < needed:
        raise ParameterError(
            f"[motor] winding_resistance: fitted delta* = {offset:.3f} V is below the winding's "
            f"IR drop at full throttle ({needed:.3f} V); the parameters are inconsistent"
        )
    return offset


def hover_trim(params: VehicleParams, soc: float = 1.0) -> HoverTrim | None:
    """Steady hover at state of charge `soc`; None when the cell cannot hold it (duty > 1)."""
    mo, ba = params.motor, params.battery
    w = params.hover_omega_rad_s
    delta = w / mo.k_m_rad_s_per_v + mo.delta_offset_v
    i_motor = mo.no_load_current_a + params.rotor.k_q * w * w / mo.k_t_nm_per_a
    power_w = 4.0 * delta * i_motor  # duty * V * I_m per motor, duty * V = delta
    r = ba.internal_resistance_ohm
    a = open_circuit_voltage_v(soc, ba.ocv_soc, ba.ocv_v) - r * ba.avionics_current_a
    # V = OCV - R (I_av + P / V)  <=>  V^2 - a V + R P = 0; the upper root is the stable one.
    disc = a * a - 4.0 * r * power_w
    if disc < 0.0:
        return None
    v = (a + math.sqrt(disc)) / 2.0
    duty = delta / v
    if duty > 1.0:
        return None
    return HoverTrim(soc, w, duty, delta, i_motor, v, ba.avionics_current_a + power_w / v)


def _hover_ok(params: VehicleParams, soc: float) -> HoverTrim | None:
    trim = hover_trim(params, soc)
    if trim is None or trim.v_bat < params.battery.cutoff_v:
        return None
    return trim


def fit_usable_capacity_fraction(params: VehicleParams) -> float:
    """Effective-capacity fraction that makes hover reach cutoff at the target endurance."""
    ba = params.battery
    first = _hover_ok(params, 1.0)
    if first is None:
        raise ParameterError("[battery] cutoff_voltage: a full battery cannot hold hover")
    # integral of dSoC / I over the SoC range that holds hover, trapezoid on a fine grid
    integral = 0.0
    soc = 1.0
    i_prev = first.i_bat
    while True:
        nxt = soc - _SOC_STEP
        trim = _hover_ok(params, nxt) if nxt > 0.0 else None
        if trim is None:
            break
        integral += _SOC_STEP * 0.5 * (1.0 / i_prev + 1.0 / trim.i_bat)
        soc, i_prev = nxt, trim.i_bat
    full_capacity_hover_s = ba.capacity_mah * COULOMBS_PER_MAH * integral
    fraction = ba.hover_endurance_target_s / full_capacity_hover_s
    if fraction > 1.0:
        raise ParameterError(
            f"[battery] hover_endurance: {ba.hover_endurance_target_s:g} s needs more than the "
            f"nameplate capacity (full capacity hovers {full_capacity_hover_s:.0f} s)"
        )
    return fraction


def hover_endurance_s(params: VehicleParams, dt_s: float = 0.25) -> float:
    """Hover time (s) from a full battery until the loaded voltage reaches cutoff.

    Integrates SoC in time (midpoint rule) at the hover current; the last step is interpolated
    on the voltage margin, so the result does not jump with dt.
    """
    ba = params.battery
    trim = _hover_ok(params, 1.0)
    if trim is None:
        return 0.0
    t = 0.0
    soc = 1.0
    margin = trim.v_bat - ba.cutoff_v
    while True:
        rate = soc_rate_per_s(trim.i_bat, ba.capacity_mah, ba.usable_capacity_fraction)
        mid = _hover_ok(params, soc + 0.5 * dt_s * rate)
        if mid is not None:
            rate = soc_rate_per_s(mid.i_bat, ba.capacity_mah, ba.usable_capacity_fraction)
        nxt_soc = soc + dt_s * rate
        nxt = _hover_ok(params, nxt_soc) if nxt_soc > 0.0 else None
        if nxt is None:
            low = hover_trim(params, max(nxt_soc, 0.0))
            nxt_margin = (low.v_bat - ba.cutoff_v) if low is not None else -margin
            frac = margin / (margin - nxt_margin) if margin - nxt_margin > 0.0 else 0.0
            return t + dt_s * min(max(frac, 0.0), 1.0)
        t += dt_s
        soc, trim = nxt_soc, nxt
        margin = trim.v_bat - ba.cutoff_v
