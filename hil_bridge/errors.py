"""Exceptions of the hardware bridge."""


class BridgeError(Exception):
    """Root of every error raised by `hil_bridge`."""
