"""Battery: OCV table, sag under load, and the 8-minute hover endurance."""

import pytest

from plant.battery import open_circuit_voltage_v
from plant.calibration import hover_endurance_s, hover_trim
from plant.simulator import Plant

TARGET_S = 480.0
TOLERANCE = 0.10  # the chapter says "about 8 minutes"


def test_ocv_falls_with_soc(params):
    ba = params.battery
    socs = [k / 100 for k in range(101)]
    volts = [open_circuit_voltage_v(s, ba.ocv_soc, ba.ocv_v) for s in socs]
    assert all(b >= a for a, b in zip(volts, volts[1:], strict=False))
    assert volts[0] == 3.27 and volts[-1] == 4.20
    assert open_circuit_voltage_v(0.55, ba.ocv_soc, ba.ocv_v) == pytest.approx(3.855)


def test_voltage_sags_with_load(params):
    idle = Plant(params)
    idle.step((0.0,) * 4)
    loaded = Plant(params)
    for _ in range(200):
        loaded.step((0.9,) * 4)
    assert loaded.state.ibat_a > 1.0
    sag = idle.battery_voltage - loaded.battery_voltage
    assert sag == pytest.approx(
        params.battery.internal_resistance_ohm * (loaded.state.ibat_a - idle.state.ibat_a), rel=0.02
    )


def test_hover_endurance_time_domain(params):
    assert hover_endurance_s(params) == pytest.approx(TARGET_S, rel=TOLERANCE)
    # and the fit is not a fraction that trivially hides the battery: it lies in a sane range
    assert 0.5 < params.battery.usable_capacity_fraction <= 1.0


def test_hover_endurance_full_simulation(params):
    # the stepping plant at hover (duty re-trimmed to the sagging voltage), free flight, 10 ms steps
    w = params.hover_omega_rad_s
    mo = params.motor
    sim = Plant(params, 0.01, ground=False, x0=[0, 0, -100] + [0] * 9, omega0=[w] * 4)
    delta = w / mo.k_m_rad_s_per_v + mo.delta_offset_v
    v = hover_trim(params, 1.0).v_bat
    while v >= params.battery.cutoff_v and sim.t_s < 2 * TARGET_S:
        d = min(delta / v, 1.0)
        sim.step((d, d, d, d))
        v = sim.battery_voltage
    assert sim.t_s == pytest.approx(TARGET_S, rel=TOLERANCE)
