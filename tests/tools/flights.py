"""Emulated flights shared by the fly tests: each scenario flown once per test session."""

from functools import cache

from tools.flight import Flight, FlightResult
from tools.report import flight_report
from tools.scenario import load_scenario


@cache
def flown(name: str, seed: int | None = None, duration_s: float | None = None):
    """(result, budget) of a built-in scenario (the built vehicle of its seed)."""
    flight = Flight(load_scenario(name), seed=seed, duration_s=duration_s)
    result: FlightResult = flight.run()
    return result, flight_report(result, flight.duration_ns / 1e9)


@cache
def flown_ideal(name: str):
    """(result, budget) of a built-in scenario on the chapter's ideal vehicle."""
    flight = Flight(load_scenario(name), ideal=True)
    result: FlightResult = flight.run()
    return result, flight_report(result, flight.duration_ns / 1e9)
