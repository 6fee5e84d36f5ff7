"""Exceptions of the plant."""


class PlantError(Exception):
    """Root of every error raised by `plant`."""


class ParameterError(PlantError):
    """A vehicle parameter file is unreadable, or a key is missing, mistyped or out of range.

    The message names the file, the key and the reason.
    """


class StateError(PlantError):
    """A state, input or configuration value handed to the plant has the wrong shape or range."""


class ScheduleError(PlantError):
    """A duty-input schedule (INPUTS.csv) is malformed; the message names the source and row."""
