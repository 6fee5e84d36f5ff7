"""Binds any wire of the emulated loop to a real or virtual serial port opened by URL, with pacing, record/replay and reconnection."""

from hil_bridge.errors import BridgeError

__all__ = ["BridgeError"]
