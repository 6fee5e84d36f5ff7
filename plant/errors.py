"""Exceptions of the plant."""


class PlantError(Exception):
    """Root of every error raised by `plant`."""


class ParameterError(PlantError):
    """A vehicle parameter file is unreadable, or a key is missing, mistyped or out of range.

    The message names the file, the key and the reason.
    """
