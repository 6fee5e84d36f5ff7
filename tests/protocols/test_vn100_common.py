"""Shared helper for the VN-100 codec tests: parse, build and size checked together."""

from collections.abc import Callable
from typing import Any

from protocols.vn100 import binary_packet_length, build_binary, parse_binary

GOLDEN_0009 = bytes.fromhex("FA010900700500030A000000480E2C42084C37C110388BC2D4CB")


def check_codec(
    build: Callable[[Any], bytes],
    parse: Callable[[bytes], Any],
    value: Any,
    wire: bytes,
    size: int,
) -> None:
    """`wire` parses to `value`, `value` builds to `wire`, and both are `size` bytes."""
    assert len(wire) == size
    assert parse(wire) == value
    built = build(value)
    assert built == wire
    assert len(built) == size


def test_helper_on_golden_binary_packet() -> None:
    value = parse_binary(GOLDEN_0009)
    check_codec(build_binary, parse_binary, value, GOLDEN_0009,
                binary_packet_length(value["groups"], value["fields"]))
