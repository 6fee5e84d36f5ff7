"""The wire checksums against their definitions, bit by bit."""

from hypothesis import given
from hypothesis import strategies as st

from protocols.crc import crc16_xmodem, xor8


def _crc16_bitwise(data: bytes, crc: int = 0) -> int:
    """CRC-16/XMODEM from its definition: poly 0x1021, MSB first, no reflection or final XOR."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = (crc << 1 ^ 0x1021 if crc & 0x8000 else crc << 1) & 0xFFFF
    return crc


def test_crc16_check_value() -> None:
    assert crc16_xmodem(b"123456789") == 0x31C3  # the catalogue's check value
    assert crc16_xmodem(b"") == 0


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc16_is_the_definition(data: bytes, start: int) -> None:
    assert crc16_xmodem(data, start) == _crc16_bitwise(data, start)


@given(st.binary(max_size=100), st.binary(max_size=100))
def test_crc16_continues_and_checks_to_zero(head: bytes, tail: bytes) -> None:
    assert crc16_xmodem(tail, crc16_xmodem(head)) == crc16_xmodem(head + tail)
    whole = head + crc16_xmodem(head).to_bytes(2, "big")
    assert crc16_xmodem(whole) == 0  # how a receiver checks a packet, CRC MSB first


@given(st.binary(max_size=100))
def test_xor8_is_the_fold(data: bytes) -> None:
    acc = 0
    for byte in data:
        acc ^= byte
    assert xor8(data) == acc
