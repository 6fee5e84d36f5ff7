"""A ULog writer: PX4's flight-log format, which pyulog and PlotJuggler read (PX4's Flight
Review reads the format too, but plots PX4's own topics, which a KayLion log has none of).

The format (PX4 docs, "ULog File Format", version 1): a 16-byte header (the magic `ULog`,
0x01 0x12 0x35, the version byte 1, the start time in us as u64), then messages, each a u16
payload size, a one-byte type and the payload, little-endian throughout:
- 'B' flag bits, first: eight compat and eight incompat flag bytes (all 0: no appended data),
  three u64 appended offsets (0);
- 'I' info: a key "type name" (its length a u8 first) and the value in that type; strings are
  `char[n]`;
- 'F' format: "name:type field;type field;..." with `uint64_t timestamp` (us) first;
- 'A' add logged message: multi_id u8, msg_id u16, the format's name (the data section
  starts here);
- 'D' data: msg_id u16 and one row in its format's field order, packed with no padding.
Rows of every topic go out in time order (ties: in the order the topics are given).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from tools.tables import time_order

__all__ = ["UlogTopic", "write_ulog", "ULOG_TYPES"]

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
ULOG_TYPES = {"u1": "uint8_t", "i1": "int8_t", "u2": "uint16_t", "i2": "int16_t",
              "u4": "uint32_t", "i4": "int32_t", "u8": "uint64_t", "i8": "int64_t",
              "f4": "float", "f8": "double", "b1": "bool"}


@dataclass(frozen=True)
class UlogTopic:
    """One message format and its rows: `data` a structured array of numeric fields,
    `timestamps_us` each row's time (us)."""

    name: str
    timestamps_us: np.ndarray
    data: np.ndarray


def _message(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _info(key: str, value: str | int | float | bool) -> bytes:
    if isinstance(value, bool):
        kind, raw = "bool", struct.pack("<?", value)
    elif isinstance(value, int):
        kind, raw = "int64_t", struct.pack("<q", value)
    elif isinstance(value, float):
        kind, raw = "double", struct.pack("<d", value)
    else:
        raw = str(value).encode("utf-8")
        kind = f"char[{len(raw)}]"
    name = f"{kind} {key}".encode("ascii")
    return _message(b"I", bytes([len(name)]) + name + raw)


def _packed(topic: UlogTopic, msg_id: int) -> tuple[int, memoryview]:
    """Every 'D' message of the topic, back to back: (row size, all rows)."""
    fields = topic.data.dtype.names or ()
    dtype = np.dtype([("size", "<u2"), ("type", "u1"), ("msg_id", "<u2"),
                      ("timestamp", "<u8")]
                     + [(f, topic.data.dtype[f].newbyteorder("<")) for f in fields])
    rows = np.zeros(len(topic.data), dtype=dtype)
    rows["size"] = dtype.itemsize - 3
    rows["type"] = ord("D")
    rows["msg_id"] = msg_id
    rows["timestamp"] = topic.timestamps_us
    for f in fields:
        rows[f] = topic.data[f]
    return dtype.itemsize, memoryview(rows.tobytes())


def _format(topic: UlogTopic) -> bytes:
    dt = topic.data.dtype
    parts = ["uint64_t timestamp"]
    for f in dt.names or ():
        code = f"{dt[f].kind}{dt[f].itemsize}"
        if code not in ULOG_TYPES:
            raise ValueError(f"ULog topic {topic.name}: field {f} is {dt[f]}, not a number")
        parts.append(f"{ULOG_TYPES[code]} {f}")
    return _message(b"F", f"{topic.name}:{';'.join(parts)};".encode("ascii"))


def write_ulog(out: BinaryIO, topics: list[UlogTopic],
               info: Mapping[str, str | int | float | bool], start_us: int = 0) -> None:
    """The file (module docstring): `info` as info messages, each topic a format with its
    rows as data messages, in time order."""
    out.write(MAGIC + bytes([VERSION]) + struct.pack("<Q", start_us))
    out.write(_message(b"B", bytes(16) + bytes(24)))
    for key, value in info.items():
        out.write(_info(key, value))
    for topic in topics:
        out.write(_format(topic))
    for msg_id, topic in enumerate(topics):
        out.write(_message(b"A", struct.pack("<BH", 0, msg_id) + topic.name.encode("ascii")))
    packed = [_packed(t, i) for i, t in enumerate(topics)]
    for which, row in time_order([t.timestamps_us for t in topics]):
        size, blob = packed[which]
        out.write(blob[row * size:(row + 1) * size])
