"""Byte-exact codecs for every wire of the KayLion loop: bytes and edges to values and back, no I/O."""

from protocols.errors import (
    BuildError,
    ChecksumError,
    FrameLengthError,
    ProtocolError,
    UnknownFieldError,
)

__all__ = [
    "BuildError",
    "ChecksumError",
    "FrameLengthError",
    "ProtocolError",
    "UnknownFieldError",
]
