"""Exceptions of the firmware model."""


class FirmwareModelError(Exception):
    """Root of every error raised by `firmware_model`."""


class FirmwareConfigError(FirmwareModelError):
    """A firmware setting (F_CPU, baud, loop rate, buffer size, gain, ...) cannot be used."""


class CostTableError(FirmwareModelError):
    """The cycle-cost table is malformed or lacks an operation the model charges."""
