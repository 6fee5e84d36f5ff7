"""Shared fixtures for the plant tests."""

import pytest

from plant import load_vehicle
from plant.params import VehicleParams


@pytest.fixture(scope="session")
def params() -> VehicleParams:
    return load_vehicle()
