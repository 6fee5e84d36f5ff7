"""Bounded fuzz: decoders raise only ProtocolError subclasses; the framer never raises."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.errors import ProtocolError
from protocols.vn100 import build_ascii, build_binary, fuzz_targets
from protocols.vn100.registers import write_binary_output
from tests.protocols.test_vn100_common import GOLDEN_0009

SEEDS = [
    GOLDEN_0009,
    build_binary({"yaw_pitch_roll": (1.0, 2.0, 3.0), "angular_rate": (0, 0, 0), "accel": (0, 0, 0)}),
    build_ascii("VNYMR", [0.5] * 12),
    build_ascii("VNQMR", [0.5] * 13, checksum="crc16"),
    write_binary_output(2, 3, 80, 0x4E, [2, 0x10, 0x20B8, 0x18]),
    b"$VNERR,12*72\r\n",
]


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from(SEEDS)))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "dup"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[i] = draw(st.sampled_from([0x00, 0xFA, 0x24, 0x2A, 0x2C, 0x0D, 0x0A, 0xFF, 0x2E]))
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(max_size=8))
        else:
            data += data[i:]
    return bytes(data)


def test_fuzz_targets_named() -> None:
    assert set(fuzz_targets()) >= {"parse_binary", "parse_ascii", "parse_reply", "framer"}


@pytest.mark.parametrize("name", sorted(fuzz_targets()))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=300), mutated()))
def test_decoders_raise_only_protocol_errors(name: str, data: bytes) -> None:
    target = fuzz_targets()[name]
    if name == "framer":
        out = target(data)
        assert b"".join(item.raw for item in out) == data
        return
    try:
        target(data)
    except ProtocolError:
        pass
