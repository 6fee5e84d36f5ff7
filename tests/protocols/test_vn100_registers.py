"""VN-100 register commands and replies (WIRE_FORMATS §1.1 register format, §1.2)."""

import pytest

from protocols.crc import xor8
from protocols.errors import (
    BuildError,
    ChecksumError,
    FrameLengthError,
    ProtocolError,
    UnknownFieldError,
)
from protocols.vn100 import (
    AsciiAsync,
    AsyncMode,
    AsyncOutputRate,
    AsyncOutputType,
    BaudRate,
    BinaryOutput,
    CommandReply,
    ErrorReply,
    RawRegister,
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
from tests.protocols.test_vn100_common import check_codec


def test_builders_reproduce_public_and_computed_sentences() -> None:
    assert write_register(7, 2) == b"$VNWRG,07,2*6F\r\n"
    assert read_register(1, checksum="crc16") == b"$VNRRG,01*E15F\r\n"
    assert read_register(7, checksum="crc16") == b"$VNRRG,07*8199\r\n"
    assert write_register(7, 50, checksum="crc16") == b"$VNWRG,07,50*E641\r\n"
    assert write_register(6, 14, checksum="crc16") == b"$VNWRG,06,14*1CB5\r\n"
    assert write_register(5, 115200, checksum="crc16") == b"$VNWRG,05,115200*A217\r\n"
    assert async_pause(True, checksum="crc16") == b"$VNASY,0*4158\r\n"
    assert async_pause(True) == b"$VNASY,0*4F\r\n"
    assert write_binary_output(1, 2, 8, 0x01, 0x0128, checksum="none") == b"$VNWRG,75,2,8,1,128*XX\r\n"
    assert write_settings().startswith(b"$VNWNV*")


def test_binary_output_registers_are_built_as_vectornavs_library_builds_them() -> None:
    # `writeBinaryOutput` prints "$VNWRG,%u,%u,%u,%X" and ",%X" per non-zero field mask
    # (vnproglib 1.2.0.0 cpp/src/packet.cpp lines 808, 815-851, dawonn/vectornav 6824e8b):
    # hex without padding, and groups 0 with no mask when no field is selected.
    assert write_binary_output(1, 1, 200, 0x01, 0x0009) == b"$VNWRG,75,1,200,1,9*7F\r\n"
    assert write_binary_output(2, 1, 4, 0, ()) == b"$VNWRG,76,1,4,0*6E\r\n"
    assert write_register(76, 1, 4, 0) == b"$VNWRG,76,1,4,0*6E\r\n"
    assert write_binary_output(2, 3, 80, 0x4E, [0x0002, 0x0010, 0x20B8, 0x0018]) == \
        b"$VNWRG,76,3,80,4E,2,10,20B8,18*%02X\r\n" % xor8(b"VNWRG,76,3,80,4E,2,10,20B8,18")


def test_binary_output_registers_are_read_padded_or_not() -> None:
    off = RegisterReply("VNWRG", 76, BinaryOutput(2, AsyncMode.PORT1, 4, 0, ()))
    assert parse_reply(b"$VNWRG,76,1,4,0*6E") == off
    ypr = RegisterReply("VNWRG", 75, BinaryOutput(1, AsyncMode.PORT1, 200, 1, (9,)))
    assert parse_reply(b"$VNWRG,75,1,200,1,9*7F") == ypr
    assert parse_reply(b"$VNWRG,75,1,200,01,0009*XX") == ypr
    # ArduPilot's padded form (a comment in AP_ExternalAHRS_VectorNav.cpp), checksum computed
    four = RegisterReply("VNWRG", 76, BinaryOutput(2, AsyncMode.BOTH, 80, 0x4E, (2, 0x10, 0x20B8, 0x18)))
    assert parse_reply(b"$VNWRG,76,3,80,4E,0002,0010,20B8,0018*63") == four
    with pytest.raises(FrameLengthError):
        parse_reply(b"$VNWRG,76,1,4,0,0009*XX")  # groups 0 takes no mask


def test_binary_output_round_trip() -> None:
    value = RegisterReply("VNWRG", 76, BinaryOutput(2, AsyncMode.BOTH, 80, 0x4E, (2, 0x10, 0x20B8, 0x18)))
    body = b"VNWRG,76,3,80,4E,2,10,20B8,18"
    wire = b"$" + body + b"*%02X\r\n" % xor8(body)
    check_codec(lambda v: write_binary_output(v.value.output, v.value.async_mode, v.value.rate_divisor,
                                              v.value.groups, v.value.fields),
                parse_reply, value, wire, len(wire))


@pytest.mark.parametrize(
    "line, expected",
    [
        (b"$VNRRG,01,VN-200T-CR*31", RegisterReply("VNRRG", 1, RawRegister(("VN-200T-CR",)))),
        (b"$VNWRG,07,2*6F", RegisterReply("VNWRG", 7, AsyncOutputRate(2))),
        (b"$VNRRG,35,1,1,1,1*75", RegisterReply("VNRRG", 35, RawRegister(("1", "1", "1", "1")))),
        (b"$VNERR,0C*XX", ErrorReply(SensorError.INSUFFICIENT_BAUD_RATE)),
        (b"$VNRRG,07*8199", RegisterReply("VNRRG", 7, None)),
        (register_reply(5, 230400, 2), RegisterReply("VNRRG", 5, BaudRate(230400, 2))),
        (register_reply(6, 8), RegisterReply("VNRRG", 6, AsyncOutputType(AsciiAsync.VNQMR))),
        (write_settings(), CommandReply("VNWNV", ())),
        (async_pause(False), CommandReply("VNASY", ("1",))),
        (error_reply(255, checksum="crc16"), ErrorReply(SensorError.ERROR_BUFFER_OVERFLOW)),
    ],
)
def test_parse_reply(line: bytes, expected: object) -> None:
    assert parse_reply(line) == expected


def test_error_codes_are_hex_as_vectornavs_library_reads_them() -> None:
    # `Packet::parseError` returns `to_uint8_from_hexstr(result)`, two characters read as two
    # hex digits (vnproglib 1.2.0.0 cpp/src/packet.cpp lines 3061-3068, cpp/src/utilities.cpp
    # lines 66-74; CHANGELOG.txt v1.1.4.0 lists VNERR among the "hex printed values"):
    # VectorNav's own example `$VNERR,12*72` is error 0x12, not 12.
    example = parse_reply(b"$VNERR,12*72")
    assert example == ErrorReply(0x12) and example.error is None
    assert error_reply(12) == b"$VNERR,0C*%02X\r\n" % xor8(b"VNERR,0C")
    assert parse_reply(error_reply(12)).error is SensorError.INSUFFICIENT_BAUD_RATE
    assert parse_reply(b"$VNERR,0c*XX").error is SensorError.INSUFFICIENT_BAUD_RATE
    assert parse_reply(b"$VNERR,FF*XX").error is SensorError.ERROR_BUFFER_OVERFLOW
    assert parse_reply(b"$VNERR,3*XX") == ErrorReply(SensorError.INVALID_CHECKSUM)
    assert parse_reply(b"$VNERR,0A*XX").error is SensorError.WATCHDOG_RESET
    assert [int(c) for c in SensorError] == [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 255]
    for bad in (b"$VNERR,100*XX", b"$VNERR,G1*XX", b"$VNERR,*XX"):
        with pytest.raises(ProtocolError):
            parse_reply(bad)


@pytest.mark.parametrize(
    "call",
    [
        lambda: write_register(5, 12345),
        lambda: write_register(5, 115200, 3),
        lambda: write_register(7, 30),
        lambda: write_register(6, 99),
        lambda: write_register(75, 2, 0, 1, 0x0128),
        lambda: write_binary_output(0, 2, 8, 1, 0x0128),
        lambda: write_binary_output(4, 2, 8, 1, 0x0128),
        lambda: write_binary_output(1, 2, 0, 1, 0x0128),
        lambda: write_binary_output(1, 4, 8, 1, 0x0128),
        lambda: write_binary_output(1, 2, 8, 0x05, 0x0128),
        lambda: write_binary_output(1, 2, 8, 0x01, 0),
        lambda: write_binary_output(1, 2, 8, 0, 0x0128),
        lambda: write_binary_output(1, 2, 8, 0x80, 1),
        lambda: read_register(256),
        lambda: read_register(-1),
        lambda: write_register(0, "a,b"),
        lambda: async_pause(1),  # type: ignore[arg-type]
        lambda: error_reply(13),
    ],
)
def test_invalid_commands_raise_build_error(call) -> None:  # noqa: ANN001
    with pytest.raises(BuildError):
        call()


@pytest.mark.parametrize(
    "line, error",
    [
        (b"$VNWRG,07,30*XX", ProtocolError),
        (b"$VNWRG,05,1234*XX", ProtocolError),
        (b"$VNWRG,75,2,8,03,0128*XX", FrameLengthError),
        (b"$VNWRG,75,2,8*XX", FrameLengthError),
        (b"$VNWRG,75,9,8,01,0128*XX", ProtocolError),
        (b"$VNWRG,75,2,0,01,0128*XX", ProtocolError),
        (b"$VNYMR,1*XX", UnknownFieldError),
        (b"$VNWRG,07,2*6E", ChecksumError),
        (b"$VNWRG,x7,2*XX", ProtocolError),
        (b"$VNERR*XX", FrameLengthError),
    ],
)
def test_bad_replies(line: bytes, error: type) -> None:
    with pytest.raises(error):
        parse_reply(line)
