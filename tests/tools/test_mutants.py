"""The flight tests catch a broken controller: each mutant of the attitude controller, flown on
the flight tests' own scenarios, fails at least one of their checks (tests/tools/controller_checks.py),
and the shipped controller passes them all.

How each mutant is injected, without a shipped code path changed and nothing monkeypatched (the
firmware model runs compiled, and compiled classes cannot be patched):
- a loop's sign inverted: the firmware settings `roll_sign`, `pitch_sign`, `yaw_sign` = -1
  (kaylion_firmware.toml [control]: the sign of each axis's PID output into the mixer), as a
  scenario's [firmware] override;
- the integral term zeroed: the Table 11.6 gains with ki = "0" on every axis (settings
  `gains_roll`, `gains_pitch`, `gains_yaw`);
- the mixer's motor order permuted: the wiring, not the firmware: the AVR's first two PWM wires
  swapped (`Flight(esc_of_pin=(2, 1, 3, 4))`: avr.oc0a->esc2, avr.oc0b->esc1,
  hil_bridge/kaylion.py), so motor 1 gets motor 2's command and back;
- the gains scaled by 4: the output scales (settings `roll_pitch_output_scale` 1/16 -> 1/4,
  `yaw_output_scale` 1 -> 4). The firmware refuses yaw x 4 when it is built (its Kp x error
  product would overflow int32: tested below), so the mutant flies yaw at x 2, the largest power
  of two it accepts, with roll and pitch at x 4.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import pytest

from firmware_model.errors import FirmwareConfigError
from tests.tools import controller_checks as cc
from tools.flight import Flight
from tools.report import flight_report
from tools.scenario import load_scenario

NO_INTEGRAL = {"gains_roll": ("1.60", "0", "0.51"), "gains_pitch": ("1.60", "0", "0.51"),
               "gains_yaw": ("4.00", "0", "0.10")}
# name -> (firmware settings overrides, Flight keyword arguments)
MUTANTS: dict[str, tuple[dict[str, object], dict[str, object]]] = {
    "roll loop sign inverted": ({"roll_sign": -1}, {}),
    "pitch loop sign inverted": ({"pitch_sign": -1}, {}),
    "yaw loop sign inverted": ({"yaw_sign": -1}, {}),
    "integral term zeroed": (NO_INTEGRAL, {}),
    "mixer's motor order permuted": ({}, {"esc_of_pin": (2, 1, 3, 4)}),
    "gains scaled by 4": ({"roll_pitch_output_scale": "1/4", "yaw_output_scale": "2"}, {}),
}
# the flight tests' scenarios and the checks they make (tests/tools/test_fly.py)
FLIGHT_TESTS = (
    ("hover", cc.check_hover),
    ("attitude_steps", cc.check_attitude_steps),
    ("disturbance", cc.check_disturbance),
)


@cache
def _flown(scenario: str, mutant: str | None):
    base = load_scenario(scenario)
    firmware, kwargs = MUTANTS[mutant] if mutant is not None else ({}, {})
    flight = Flight(dataclasses.replace(base, firmware={**base.firmware, **firmware}),
                    **kwargs)
    result = flight.run()
    return result, flight_report(result, flight.duration_ns / 1e9)


def _failures(mutant: str | None) -> dict[str, str]:
    """scenario -> the first failing check's message, over FLIGHT_TESTS."""
    out = {}
    for scenario, check in FLIGHT_TESTS:
        result, _ = _flown(scenario, mutant)
        try:
            check(result)
        except AssertionError as err:
            out[scenario] = str(err)
    return out


def test_the_shipped_controller_passes_every_flight_check():
    assert _failures(None) == {}


@pytest.mark.parametrize("mutant", sorted(MUTANTS))
def test_a_broken_controller_fails_a_flight_test(mutant):
    failures = _failures(mutant)
    assert failures, f"{mutant}: every flight check passed"


@pytest.mark.parametrize(("mutant", "caught_by"), [
    ("roll loop sign inverted", "hover"),
    ("pitch loop sign inverted", "hover"),
    ("yaw loop sign inverted", "hover"),
    ("integral term zeroed", "hover"),  # the built vehicle's imbalance needs the integral
    ("mixer's motor order permuted", "hover"),
    ("gains scaled by 4", "disturbance"),  # 7 deg of phase margin: the kick's response rings
])
def test_each_mutant_is_caught_where_its_fault_shows(mutant, caught_by):
    assert caught_by in _failures(mutant)


def test_yaw_gains_scaled_by_4_are_refused_when_the_firmware_is_built():
    base = load_scenario("hover")
    scenario = dataclasses.replace(base, firmware={"roll_pitch_output_scale": "1/4",
                                                   "yaw_output_scale": "4"})
    with pytest.raises(FirmwareConfigError, match="overflows int32"):
        Flight(scenario)


def test_a_short_fault_flight_with_a_broken_controller_fails_the_failsafe_check():
    # ppm_loss with the roll loop inverted never reaches a level failsafe
    base = load_scenario("ppm_loss")
    result_ok, budget_ok = _flown("ppm_loss", None)
    cc.check_failsafe(result_ok, budget_ok)
    flight = Flight(dataclasses.replace(base, firmware={"roll_sign": -1}))
    result = flight.run()
    with pytest.raises(AssertionError):
        cc.check_failsafe(result, flight_report(result, flight.duration_ns / 1e9))
