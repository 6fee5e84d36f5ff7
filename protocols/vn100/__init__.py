"""VectorNav VN-100 UART codecs: binary output packets, ASCII sentences, register commands and
a sans-IO stream framer (WIRE_FORMATS §1; sources VNLIB, VNEX, FDCL, APVN).

Everything here is pure: bytes in, values out, and back. Decoders raise only
`protocols.errors.ProtocolError` subclasses; the framer never raises on stream data.
"""

from collections.abc import Callable

from protocols.vn100.ascii import (
    ASYNC_MESSAGES,
    MAX_SENTENCE_BYTES,
    AsyncMessage,
    build_ascii,
    open_sentence,
    parse_ascii,
)
from protocols.vn100.binary import (
    BINARY_FIELDS,
    FIELDS_BY_KEY,
    BinaryField,
    BinaryLayout,
    binary_layout,
    binary_packet_length,
    build_binary,
    dcm_rows,
    layout_of,
    parse_binary,
)
from protocols.vn100.errors import FrameFormatError
from protocols.vn100.framer import AsciiFrame, BinaryFrame, FramerCounters, Vn100Framer
from protocols.vn100.registers import (
    ASYNC_RATES_HZ,
    BAUD_RATES,
    AsciiAsync,
    AsyncMode,
    AsyncOutputRate,
    AsyncOutputType,
    BaudRate,
    BinaryOutput,
    CommandReply,
    ErrorReply,
    RawRegister,
    Register,
    RegisterReply,
    SensorError,
    async_pause,
    error_reply,
    parse_reply,
    read_register,
    register_reply,
    write_binary_output,
    write_register,
    write_settings,
)


def _frame_stream(data: bytes) -> list[object]:
    framer = Vn100Framer()
    return [*framer.feed(data), *framer.flush()]


def fuzz_targets() -> dict[str, Callable[[bytes], object]]:
    """Every decoder entry point, by name, each taking one bytes argument.

    A fuzz runner feeds them arbitrary bytes: anything but a `ProtocolError` is a bug (the
    framer target must not raise at all).
    """
    return {
        "parse_binary": parse_binary,
        "layout_of": layout_of,
        "parse_ascii": parse_ascii,
        "open_sentence": open_sentence,
        "parse_reply": parse_reply,
        "framer": _frame_stream,
    }


__all__ = [
    "ASYNC_MESSAGES", "ASYNC_RATES_HZ", "AsciiAsync", "AsciiFrame", "AsyncMessage", "AsyncMode",
    "AsyncOutputRate", "AsyncOutputType", "BAUD_RATES", "BINARY_FIELDS", "BaudRate",
    "BinaryField", "BinaryFrame", "BinaryLayout", "BinaryOutput", "CommandReply", "ErrorReply",
    "FIELDS_BY_KEY", "FrameFormatError", "FramerCounters", "MAX_SENTENCE_BYTES", "RawRegister",
    "Register", "RegisterReply", "SensorError", "Vn100Framer", "async_pause", "binary_layout",
    "binary_packet_length", "build_ascii", "build_binary", "dcm_rows", "error_reply", "fuzz_targets",
    "layout_of", "open_sentence", "parse_ascii", "parse_binary", "parse_reply", "read_register",
    "register_reply", "write_binary_output", "write_register", "write_settings",
]
