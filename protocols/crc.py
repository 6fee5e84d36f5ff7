"""Checksums used on KayLion's wires.

CRC-16/XMODEM (poly 0x1021, init 0x0000, no reflection, no final XOR) is VectorNav's binary
and ASCII CRC (WIRE_FORMATS §1.1, VNLIB `Crc16::compute`); check value for b"123456789" is
0x31C3. The 8-bit XOR is VectorNav's ASCII checksum (§1.2).
"""


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC16_TABLE = _make_table()


def crc16_xmodem(data: bytes, crc: int = 0) -> int:
    """CRC-16/XMODEM of `data`, continuing from `crc` (0 to start)."""
    table = _CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


def xor8(data: bytes) -> int:
    """XOR of every byte of `data` (VectorNav's 8-bit ASCII checksum)."""
    acc = 0
    for byte in data:
        acc ^= byte
    return acc
