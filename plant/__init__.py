"""KayLion's physics in SI floats: rigid body, rotors, motors, battery, environment and the VN-100 sensor model."""

from plant.errors import ParameterError, PlantError, ScheduleError, StateError

__all__ = ["ParameterError", "PlantError", "ScheduleError", "StateError", "load_vehicle"]


def load_vehicle(path=None):
    """Load vehicle parameters from `path`, or the built-in KayLion vehicle when None."""
    from plant.params import load_vehicle as _load

    return _load(path)
