"""The ground station's position hold over the pad (hil_bridge/radio.py `PositionHold`) and the
wiring of the AVR's PWM pins to the ESCs (hil_bridge/kaylion.py `esc_of_pin`)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from hil_bridge.radio import GroundStation, HeightHold, PositionHold, Transmitter
from hil_bridge.wires import BodyLine, ValueLine
from tools.flight import Flight
from tools.scenario import load_scenario

HOLD = PositionHold(kp_us_per_m=90.0, ki_us_per_m_s=10.0, kd_us_per_m_s=130.0, limit_us=100.0)


def _offsets(x: float, y: float, yaw_deg: float, u: float = 0.0, v: float = 0.0):
    """(aileron, elevator) offsets (us) the station sends for a vehicle there."""
    state = SimpleNamespace(position_m=(x, y, -1.0), euler_rad=(0.0, 0.0, math.radians(yaw_deg)),
                            velocity_body_m_s=(u, v, 0.0))
    vicon = BodyLine("airframe.body->groundstation.vicon")
    pctx = ValueLine("groundstation.pctx->transmitter.trainer")
    vicon.provider = lambda: state
    hold = HeightHold(0.0, 10.0, lambda t: 1.0, 50.0, 150.0, 60.0, 120.0, 1772.0, HOLD)
    station = GroundStation("gs", hold, vicon, pctx)
    station.advance(0, 5_000_000)
    (_t, (throttle, aileron, elevator)), = pctx.take()
    assert throttle == pytest.approx(1772.0)
    return aileron, elevator


@pytest.mark.parametrize(("x", "y", "yaw", "expect"), [
    (0.0, 0.5, 0.0, (-45.0, 0.0)),  # east of the pad, nose north: roll left
    (0.0, -0.5, 0.0, (45.0, 0.0)),  # west: roll right
    (0.5, 0.0, 0.0, (0.0, 45.0)),  # north, ahead of the pad: nose up to go back
    (-0.5, 0.0, 0.0, (0.0, -45.0)),  # south: nose down to go forward
    (0.5, 0.0, 90.0, (45.0, 0.0)),  # north with the nose east: the pad is on its right
    (0.0, 5.0, 0.0, (-100.0, 0.0)),  # far off: at the limit
])
def test_the_position_hold_steers_back_over_the_pad(x, y, yaw, expect):
    assert _offsets(x, y, yaw) == pytest.approx(expect)


def test_the_position_hold_brakes_on_its_speed():
    # over the pad, moving forward at 0.5 m/s: nose up (elevator above centre) to brake
    aileron, elevator = _offsets(0.0, 0.0, 0.0, u=0.5)
    assert aileron == 0.0 and elevator == pytest.approx(65.0)


def test_the_transmitter_adds_the_stations_offsets_to_the_sticks():
    rf = ValueLine("transmitter.rf->rx31d.rf")
    trainer = ValueLine("groundstation.pctx->transmitter.trainer")
    tx = Transmitter("tx", lambda t: [1000.0, 1600.0, 1500.0, 1500.0, 1000.0, 1000.0, 1000.0],
                     list(range(7)), 22_500_000, rf, trainer)
    trainer.send(0, (1772.0, -30.0, 12.0))
    tx.advance(0, 25_000_000)
    (_t, widths), = rf.take()
    assert widths[:3] == [1772.0, 1570.0, 1512.0]
    trainer.send(25_000_000, None)  # outside the station's window: the sticks alone
    tx.advance(25_000_000, 50_000_000)
    (_t, widths), = rf.take()
    assert widths[:3] == [1000.0, 1600.0, 1500.0]


def test_the_pwm_pins_are_wired_to_the_escs_named():
    flight = Flight(load_scenario("hover"), duration_s=0.1, esc_of_pin=(2, 1, 3, 4))
    names = set(flight.vehicle.wires)
    assert {"avr.oc0a->esc2", "avr.oc0b->esc1", "avr.oc2a->esc3", "avr.oc2b->esc4"} <= names
    esc1 = flight.vehicle.escs[0]
    assert esc1.pwm.name == "avr.oc0b->esc1" and esc1.gate.name == "esc1.gate->airframe.motor1"
    with pytest.raises(ValueError, match="esc_of_pin"):
        Flight(load_scenario("hover"), duration_s=0.1, esc_of_pin=(1, 1, 3, 4))
