"""Exceptions of the protocol codecs.

An exception here means misuse (building a frame from invalid values) or a decode call on
a single frame that is not valid. Garbage on a stream is never an exception: stream framers
yield `protocols.stream.BadData` instead.
"""


class ProtocolError(Exception):
    """Root of every error raised by `protocols`."""


class ChecksumError(ProtocolError):
    """A frame's checksum or CRC does not match its contents."""


class FrameLengthError(ProtocolError):
    """A frame is shorter or longer than its header says it must be."""


class UnknownFieldError(ProtocolError):
    """A frame names a field, group or message type this codec does not know."""


class BuildError(ProtocolError):
    """Values given to an encoder cannot be represented on the wire (NaN, out of range, ...)."""
