"""VN-100 specific refinements of `protocols.errors` (WIRE_FORMATS §1).

The shared hierarchy has no class for a frame whose structure is wrong in a way that is not a
checksum, a length or an unknown field: a missing sync byte or delimiter, a number that does not
parse, a register value outside the sensor's allowed set. That is `FrameFormatError`.
"""

from protocols.errors import ProtocolError


class FrameFormatError(ProtocolError):
    """A frame is malformed: no sync, a missing delimiter, or a field that is not a valid value."""
