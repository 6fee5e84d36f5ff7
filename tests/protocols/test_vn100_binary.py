"""VN-100 binary packets: golden vectors (WIRE_FORMATS §1.1), round trips, bit flips, errors."""

import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.crc import crc16_xmodem
from protocols.errors import (
    BuildError,
    ChecksumError,
    FrameLengthError,
    ProtocolError,
    UnknownFieldError,
)
from protocols.vn100 import (
    FIELDS_BY_KEY,
    binary_packet_length,
    build_binary,
    dcm_rows,
    parse_binary,
)
from tests.protocols.test_vn100_common import GOLDEN_0009, check_codec

COMMON_KEYS = ("time_startup", "yaw_pitch_roll", "quaternion", "angular_rate", "accel", "imu", "mag_pres")
COUNTS = {"yaw_pitch_roll": 3, "quaternion": 4, "angular_rate": 3, "accel": 3, "imu": 6, "mag_pres": 5}
F32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_golden_vnex_packet() -> None:
    expected = {
        "time_startup": 43_000_006_000,
        "yaw_pitch_roll": (f32(43.0139465), f32(-11.4560623), f32(-69.6094971)),
        "groups": 0x01,
        "fields": (0x0009,),
    }
    check_codec(build_binary, parse_binary, expected, GOLDEN_0009, 26)
    assert crc16_xmodem(GOLDEN_0009[1:]) == 0
    assert GOLDEN_0009[-2:] == crc16_xmodem(GOLDEN_0009[1:-2]).to_bytes(2, "big")
    ypr = expected["yaw_pitch_roll"]
    assert abs(ypr[0] - 43.0139) < 1e-4 and abs(ypr[2] + 69.6095) < 1e-4


def test_fdcl_0128_layout_is_42_bytes() -> None:
    assert binary_packet_length(0x01, 0x0128) == 42
    assert binary_packet_length(0x01, [0x0130]) == 46  # §1.4 table
    assert binary_packet_length(0x01, 0x0009) == 26
    sample = {"yaw_pitch_roll": (1.0, 2.0, 3.0), "angular_rate": (0.5, -0.5, 0.25), "accel": (0.0, 0.0, -9.75)}
    frame = build_binary(sample)
    assert frame[:4] == bytes.fromhex("FA012801")
    check_codec(build_binary, parse_binary, {**sample, "groups": 1, "fields": (0x0128,)}, frame, 42)


def test_common_field_sizes_match_spec() -> None:
    sizes = [8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8]
    for bit, size in enumerate(sizes):
        assert binary_packet_length(0x01, 1 << bit) == 6 + size


def test_multi_group_header_apvn() -> None:
    # APVN header 14 3E 07 04 00: groups 0x14 (IMU, Attitude), IMU 0x073E, Attitude 0x0004
    length = binary_packet_length(0x14, (0x073E, 0x0004))
    assert length == 1 + 1 + 4 + (12 + 12 + 12 + 4 + 4 + 12 + 12 + 12) + 16 + 2


def test_unknown_fields_and_groups() -> None:
    with pytest.raises(UnknownFieldError):
        binary_packet_length(0x01, 0x8000)
    with pytest.raises(UnknownFieldError):
        binary_packet_length(0x02, 0x0001)  # Time group sizes not in §1.1
    with pytest.raises(UnknownFieldError):
        binary_packet_length(0x10, 0x0200)
    frame = bytearray(GOLDEN_0009)
    frame[3] = 0x80
    with pytest.raises(UnknownFieldError):
        parse_binary(bytes(frame))


def test_parse_errors() -> None:
    with pytest.raises(FrameLengthError):
        parse_binary(GOLDEN_0009[:-1])
    with pytest.raises(FrameLengthError):
        parse_binary(GOLDEN_0009 + b"\x00")
    bad = bytearray(GOLDEN_0009)
    bad[-1] ^= 1
    with pytest.raises(ChecksumError):
        parse_binary(bytes(bad))
    with pytest.raises(ProtocolError):
        parse_binary(b"\x00" + GOLDEN_0009[1:])
    with pytest.raises(ProtocolError):
        parse_binary("not bytes")  # type: ignore[arg-type]


@st.composite
def samples(draw: st.DrawFn) -> dict:
    keys = draw(st.lists(st.sampled_from(COMMON_KEYS), min_size=1, unique=True))
    sample: dict = {}
    for key in keys:
        if key == "time_startup":
            sample[key] = draw(st.integers(0, 2**64 - 1))
        else:
            sample[key] = tuple(draw(st.lists(F32, min_size=COUNTS[key], max_size=COUNTS[key])))
    return sample


@settings(max_examples=150, deadline=None)
@given(samples())
def test_round_trip_every_common_combination(sample: dict) -> None:
    frame = build_binary(sample)
    masks = sum(FIELDS_BY_KEY[k].mask for k in sample)
    assert len(frame) == binary_packet_length(0x01, masks)
    parsed = parse_binary(frame)
    assert parsed.pop("groups") == 0x01
    assert parsed.pop("fields") == (masks,)
    assert parsed == sample  # float32 values come back exactly


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples(), st.data())
def test_every_single_bit_flip_is_detected(sample: dict, data: st.DataObject) -> None:
    frame = build_binary(sample)
    bits = range(8, len(frame) * 8)  # the sync byte is checked separately below
    for bit in data.draw(st.lists(st.sampled_from(bits), min_size=1, max_size=40, unique=True)):
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(ProtocolError):
            parse_binary(bytes(bad))
    for bit in range(8):
        bad = bytearray(frame)
        bad[0] ^= 1 << bit
        with pytest.raises(ProtocolError):
            parse_binary(bytes(bad))


def test_all_bit_flips_of_golden_packet() -> None:
    for bit in range(len(GOLDEN_0009) * 8):
        bad = bytearray(GOLDEN_0009)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(ProtocolError):
            parse_binary(bytes(bad))


@pytest.mark.parametrize(
    "sample",
    [
        {"nonsense": 1.0},
        {},
        {"accel": (1.0, 2.0)},
        {"accel": (1.0, 2.0, 3.0, 4.0)},
        {"accel": (math.nan, 0.0, 0.0)},
        {"accel": (math.inf, 0.0, 0.0)},
        {"accel": (1e39, 0.0, 0.0)},
        {"accel": ("1", 0.0, 0.0)},
        {"accel": 1.0},
        {"time_startup": -1},
        {"time_startup": 2**64},
        {"time_startup": 1.5},
        {"time_startup": True},
        {"accel": (0.0, 0.0, 0.0), "groups": 0x02},
        {"accel": (0.0, 0.0, 0.0), "fields": (0x0001,)},
    ],
)
def test_invalid_build_values_raise_build_error(sample: dict) -> None:
    with pytest.raises(BuildError):
        build_binary(sample)


@settings(max_examples=50, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False).filter(lambda x: abs(x) > 3.4028236e38))
def test_out_of_range_float_raises(x: float) -> None:
    with pytest.raises(BuildError):
        build_binary({"yaw_pitch_roll": (x, 0.0, 0.0)})


def test_other_group_fields_round_trip() -> None:
    sample = {"imu_temp": 25.5, "imu_status": 7, "attitude_dcm": tuple(float(i) for i in range(9))}
    frame = build_binary(sample)
    assert len(frame) == binary_packet_length(0x14, (0x0011, 0x0008))
    parsed = parse_binary(frame)
    assert parsed["fields"] == (0x0011, 0x0008)
    assert {k: parsed[k] for k in sample} == sample


def test_dcm_is_column_major_as_vectornavs_library_reads_it() -> None:
    # `Packet::extractMat3f` copies the nine floats into e00, e10, e20, e01, e11, e21, e02, e12,
    # e22: column by column (vnproglib 1.2.0.0 cpp/src/packet.cpp lines 703-722, dawonn/vectornav
    # 6824e8b). A body-to-NED matrix with distinct entries, sent as the sensor sends it:
    rows = ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0))
    wire_order = tuple(rows[r][c] for c in range(3) for r in range(3))  # C00, C10, C20, C01, ...
    frame = build_binary({"attitude_dcm": wire_order})
    payload = frame[4:-2]
    assert struct.unpack("<9f", payload)[:3] == (1.0, 4.0, 7.0)  # the first column first
    dcm = parse_binary(frame)["attitude_dcm"]
    assert dcm_rows(dcm) == rows
    assert FIELDS_BY_KEY["attitude_dcm"].units.startswith("column-major")
    with pytest.raises(BuildError):
        dcm_rows(dcm[:8])


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_decoder_equals_the_construct_struct(data: st.DataObject) -> None:
    """parse_binary unpacks with struct (protocols/vn100/binary.py `_payload_struct`); the
    construct Struct the encoder uses must read every packet, NaNs and all, to the same values."""
    from protocols.vn100.binary import BINARY_FIELDS, binary_layout

    chosen = data.draw(st.lists(st.sampled_from(BINARY_FIELDS), min_size=1, unique=True))
    masks: dict[int, int] = {}
    for f in chosen:
        masks[f.group] = masks.get(f.group, 0) | f.mask
    layout = binary_layout(sum(masks), [masks[g] for g in sorted(masks)])
    payload = data.draw(st.binary(min_size=layout.length - 2 - len(layout.header),
                                  max_size=layout.length - 2 - len(layout.header)))
    body = layout.header[1:] + payload
    packet = layout.header[:1] + body + crc16_xmodem(body).to_bytes(2, "big")
    mine = parse_binary(packet)
    theirs = layout.frame.parse(packet).body.value.payload

    def bits(value: object) -> bytes:  # NaN != NaN; compare what was on the wire
        values = value if isinstance(value, tuple) else (value,)
        return b"".join(struct.pack("<d", v) if isinstance(v, float) else v.to_bytes(8, "little")
                        for v in values)

    assert set(mine) == {m.key for m in layout.members} | {"groups", "fields"}
    for m in layout.members:
        assert type(mine[m.key]) is type(theirs[m.key]) or m.count > 1
        assert bits(mine[m.key]) == bits(tuple(theirs[m.key]) if m.count > 1 else theirs[m.key])
