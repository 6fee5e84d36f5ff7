"""Checksums used on KayLion's wires.

CRC-16/XMODEM (poly 0x1021, init 0x0000, no reflection, no final XOR) is VectorNav's binary
and ASCII CRC (WIRE_FORMATS §1.1, VNLIB `Crc16::compute`); check value for b"123456789" is
0x31C3. The 8-bit XOR is VectorNav's ASCII checksum (§1.2).
"""

import binascii


def crc16_xmodem(data: bytes, crc: int = 0) -> int:
    """CRC-16/XMODEM of `data`, continuing from `crc` (0 to start).

    binascii's CRC-CCITT is this CRC (poly 0x1021, not reflected, no final XOR) with the
    initial value given; it runs in C, some 30 times faster than a table loop in Python
    (tests/protocols/test_crc.py holds it to the bitwise definition)."""
    return binascii.crc_hqx(data, crc)


def xor8(data: bytes) -> int:
    """XOR of every byte of `data` (VectorNav's 8-bit ASCII checksum)."""
    acc = 0
    for byte in data:
        acc ^= byte
    return acc
