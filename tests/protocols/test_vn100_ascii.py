"""VN-100 ASCII sentences: the public samples of WIRE_FORMATS §1.2, CRC16 examples, round trips."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.errors import (
    BuildError,
    ChecksumError,
    FrameLengthError,
    ProtocolError,
    UnknownFieldError,
)
from protocols.vn100 import ASYNC_MESSAGES, build_ascii, open_sentence, parse_ascii
from tests.protocols.test_vn100_common import check_codec

YMR = (b"$VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,"
       b"-00.000018,+00.001122,-00.000551*69\r\n")
YMR_VALUES = [100.949, -7.33, 0.715, -0.0049, -0.2449, 0.5397, -1.258, -0.1, -9.701,
              -0.000018, 0.001122, -0.000551]
QMR = (b"$VNQMR,+0.021375,-0.049923,+0.797361,-0.601055,-0.2354,+0.8029,+1.8875,+00.795,-00.412,"
       b"-09.709,-00.0201,-00.0055,-00.0149*76\r\n")

TABLE = [
    b"$VNYMR,+100.949,-007.330,+000.715,-00.0049,-00.2449,+00.5397,-01.258,-00.100,-09.701,-00.000018,+00.001122,-00.000551*69",
    b"$VNRRG,01,VN-200T-CR*31",
    b"$VNWRG,07,2*6F",
    b"$VNRRG,35,1,1,1,1*75",
    b"$VNERR,12*72",
    b"$VNWRG,76,3,80,4E,0002,0010,20B8,0018*63",
    b"$VNQMR,+0.021375,-0.049923,+0.797361,-0.601055,-0.2354,+0.8029,+1.8875,+00.795,-00.412,-09.709,-00.0201,-00.0055,-00.0149*76",
]
CRC16_EXAMPLES = [
    (b"$VNRRG,01*E15F", b"$VNRRG,01*72"),
    (b"$VNRRG,07*8199", b"$VNRRG,07*74"),
    (b"$VNWRG,07,50*E641", b"$VNWRG,07,50*58"),
    (b"$VNWRG,06,14*1CB5", b"$VNWRG,06,14*59"),
    (b"$VNWRG,05,115200*A217", b"$VNWRG,05,115200*58"),
    (b"$VNASY,0*4158", b"$VNASY,0*4F"),
]


@pytest.mark.parametrize("line", TABLE)
def test_public_sentences_pass_their_checksum(line: bytes) -> None:
    assert open_sentence(line)[0] == line[1:6].decode()
    assert open_sentence(line + b"\r\n") == open_sentence(line)
    bad = line[:-1] + (b"0" if line[-1:] != b"0" else b"1")
    with pytest.raises(ChecksumError):
        open_sentence(bad)


@pytest.mark.parametrize("crc_line, xor_line", CRC16_EXAMPLES)
def test_computed_crc16_examples(crc_line: bytes, xor_line: bytes) -> None:
    assert open_sentence(crc_line) == open_sentence(xor_line)
    assert open_sentence(crc_line[:-4] + b"XX") == open_sentence(xor_line)


def test_vnymr_sample_byte_for_byte() -> None:
    kind, values = parse_ascii(YMR)
    assert kind == "VNYMR" and values == YMR_VALUES
    check_codec(lambda v: build_ascii("VNYMR", v[1]), parse_ascii, ("VNYMR", YMR_VALUES), YMR, 122)


def test_vnqmr_sample_byte_for_byte() -> None:
    kind, values = parse_ascii(QMR)
    assert kind == "VNQMR" and len(values) == 13
    assert abs(math.sqrt(sum(q * q for q in values[:4])) - 1.0) < 1e-5
    check_codec(lambda v: build_ascii("VNQMR", v[1]), parse_ascii, (kind, values), QMR, 126)


# A public $VNQMR sample from a newer sensor firmware: thirteen values, then a timestamp field.
QMR_T = (b"$VNQMR,+0.004183,+0.001149,+0.089285,+0.995997,+00.0113,-00.2384,+00.1800,+00.020,"
         b"-00.092,-09.683,-00.000272,+00.000824,+00.000073,T0000000543*3D")


def test_trailing_fields_are_ignored_as_vectornavs_parser_does() -> None:
    # VectorNav's `Packet::parseVNQMR` reads 13 fields with NEXT and never looks further
    # (vnproglib 1.2.0.0 cpp/src/packet.cpp lines 2524-2545, dawonn/vectornav 6824e8b): the
    # fourteenth field is ignored, and need not be a number.
    kind, values = parse_ascii(QMR_T)
    assert kind == "VNQMR" and len(values) == 13
    assert values[:4] == [0.004183, 0.001149, 0.089285, 0.995997] and values[12] == 0.000073
    assert open_sentence(QMR_T)[-1] == "T0000000543"  # still there for whoever wants it
    with pytest.raises(ChecksumError):  # the whole sentence is still checked
        parse_ascii(QMR_T.replace(b"T0000000543", b"T0000000544"))
    ypr = build_ascii("VNYPR", [1.0, 2.0, 3.0])
    body = ypr[1:ypr.index(b"*")] + b",+4.000,extra"
    assert parse_ascii(b"$" + body + b"*XX") == ("VNYPR", [1.0, 2.0, 3.0])


def test_checksum_forms_of_build() -> None:
    values = [1.5, -2.25, 3.0]
    xor_line = build_ascii("VNYPR", values)
    crc_line = build_ascii("VNYPR", values, checksum="crc16")
    none_line = build_ascii("VNYPR", values, checksum="none")
    assert xor_line.endswith(b"\r\n") and xor_line[-5:-4] == b"*"
    assert crc_line[-7:-6] == b"*" and none_line.endswith(b"*XX\r\n")
    assert len(xor_line) == 38
    for line in (xor_line, crc_line, none_line):
        assert parse_ascii(line) == ("VNYPR", values)


def test_parse_errors() -> None:
    with pytest.raises(UnknownFieldError):
        parse_ascii(b"$VNRRG,01,VN-200T-CR*31")
    with pytest.raises(FrameLengthError):
        parse_ascii(b"$VNYPR,+1.000,+2.000*XX")
    with pytest.raises(ChecksumError):
        parse_ascii(YMR.replace(b"+100.949", b"+100.948"))
    for bad in (b"VNYPR,1,2,3*XX", b"$VNYPR,1,2,3", b"$VNYPR,1,2,x*XX", b"$VNYPR,1,2,nan*XX",
                b"$VNYPR,1,2,3*G1", b"", b"$", b"$VN\xfaPR,1,2,3*XX", b"$" + b"1" * 300 + b"*XX"):
        with pytest.raises(ProtocolError):
            parse_ascii(bad)


@pytest.mark.parametrize(
    "kind, values, checksum",
    [
        ("VNXXX", [1.0, 2.0, 3.0], "xor8"),
        ("VNYPR", [1.0, 2.0], "xor8"),
        ("VNYPR", [1.0, 2.0, math.nan], "xor8"),
        ("VNYPR", [1.0, 2.0, math.inf], "xor8"),
        ("VNYPR", [1.0, 2.0, "3"], "xor8"),
        ("VNYPR", [1.0, 2.0, 3.0], "md5"),
        ("VNYPR", "123", "xor8"),
    ],
)
def test_invalid_build_raises_build_error(kind: str, values: list, checksum: str) -> None:
    with pytest.raises(BuildError):
        build_ascii(kind, values, checksum=checksum)


@settings(max_examples=100, deadline=None)
@given(
    st.sampled_from(sorted(ASYNC_MESSAGES)),
    st.data(),
    st.sampled_from(["xor8", "crc16", "none"]),
)
def test_round_trip_to_printed_precision(kind: str, data: st.DataObject, checksum: str) -> None:
    message = ASYNC_MESSAGES[kind]
    values = data.draw(st.lists(st.floats(-99.0, 99.0), min_size=message.count, max_size=message.count))
    line = build_ascii(kind, values, checksum=checksum)
    parsed_kind, parsed = parse_ascii(line)
    assert parsed_kind == kind
    for fmt, got, want in zip(message.formats, parsed, values, strict=True):
        decimals = int(fmt.rstrip("f").split(".")[1])
        assert abs(got - want) <= 0.5 * 10**-decimals + 1e-12
    assert build_ascii(kind, parsed, checksum=checksum) == line  # printing is idempotent
