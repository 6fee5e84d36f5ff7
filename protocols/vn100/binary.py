"""VN-100 binary output packets (async binary outputs 1-3, registers 75-77).

Spec: WIRE_FORMATS §1.1. A packet is sync 0xFA, a groups byte, one little-endian uint16 field
mask per set group bit (ascending group order), the selected fields packed in ascending group
then field bit order (little-endian, IEEE-754 binary32/binary64), and a CRC-16/XMODEM over
everything after the sync, sent MSB first [VNLIB packet.cpp `computeBinaryPacketLength`,
error_detection.cpp; FDCL read-vn100.ino; golden packet VNEX `mockBinaryAsyncData`].

Known fields (sizes from VNLIB `BinaryGroupLengths`, as listed in §1.1): every Common group
field (bits 0-14), IMU group bits 0-11, Attitude group bits 0-8. Any other field bit, and any
field of the Time, GPS, INS and GPS2 groups, is an `UnknownFieldError`: without its size the
packet length is not computable.

Sample keys: Common fields are unprefixed (`time_startup`, `yaw_pitch_roll`, ...); IMU group
fields are prefixed `imu_`, Attitude group fields `attitude_`. An integer field is an `int`; a
one-value float field is a `float`; a multi-value field is a tuple in the wire order.

NaN and infinity: binary32 can carry them and `parse_binary` returns them as received, but
`build_binary` forbids them (`BuildError`): the emulated VN-100 never has a reason to send one,
so a non-finite value reaching the encoder is a bug upstream. Finite values that overflow
binary32 are a `BuildError` too; others are rounded to the nearest binary32 (so binary32 values
round-trip exactly).

The DCM (Attitude group bit 3) is nine binary32 values column by column: VectorNav's library
reads them into e00, e10, e20, e01, e11, e21, e02, e12, e22 (`Packet::extractMat3f`,
vnproglib 1.2.0.0 cpp/src/packet.cpp lines 703-722, dawonn/vectornav 6824e8b). The sample
keeps the wire order; `dcm_rows` gives the matrix row by row.

Speed: the encoder is one `construct` Struct per layout (groups byte plus field masks), built
the first time a packet of that layout is built and cached. It is not compiled
(`Struct.compile()`): compiling costs 1.6 ms per layout and runs no faster here. The decoder
checks the CRC and unpacks the payload with one `struct.Struct` per layout (`_payload_struct`),
10 us a packet against 95 us through construct; finding a packet's layout and length
(`layout_of`, the framer) builds neither. A hostile stream of ever-new layouts costs the
decoder a few microseconds a packet, not the 1.6 ms a compiled Struct did.
"""

from __future__ import annotations

import math
import numbers
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import construct as cs

from protocols.crc import crc16_xmodem
from protocols.errors import BuildError, ChecksumError, FrameLengthError, UnknownFieldError
from protocols.vn100.errors import FrameFormatError

SYNC = 0xFA

GROUP_COMMON = 0x01
GROUP_TIME = 0x02
GROUP_IMU = 0x04
GROUP_GPS = 0x08
GROUP_ATTITUDE = 0x10
GROUP_INS = 0x20
GROUP_GPS2 = 0x40

_FLOAT32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
INT_BITS = {"u16": 16, "u32": 32, "u64": 64}
_ELEMENT_SIZE = {"u16": 2, "u32": 4, "u64": 8, "f32": 4, "f64": 8}


@dataclass(frozen=True, slots=True)
class BinaryField:
    """One field of a binary output group: where its bit is, what it holds, in which units."""

    group: int  # group mask, e.g. GROUP_COMMON
    mask: int  # field mask within the group
    key: str  # sample key
    element: str  # "u16" | "u32" | "u64" | "f32" | "f64", little-endian
    count: int  # number of elements
    units: str

    @property
    def size(self) -> int:
        """Bytes on the wire."""
        return _ELEMENT_SIZE[self.element] * self.count


def _fields(group: int, prefix: str, rows: Sequence[tuple[str, str, int, str]]) -> tuple[BinaryField, ...]:
    return tuple(
        BinaryField(group, 1 << bit, prefix + key, element, count, units)
        for bit, (key, element, count, units) in enumerate(rows)
    )


# One row per field bit, in bit order [VNLIB types.h CommonGroup/ImuGroup/AttitudeGroup,
# BinaryGroupLengths rows "Group 1", "Group 3", "Group 5"; sub-field order compositedata.cpp].
BINARY_FIELDS: tuple[BinaryField, ...] = (
    _fields(GROUP_COMMON, "", (
        ("time_startup", "u64", 1, "ns since startup"),
        ("time_gps", "u64", 1, "ns (GPS models)"),
        ("time_sync_in", "u64", 1, "ns since last SyncIn"),
        ("yaw_pitch_roll", "f32", 3, "deg: yaw, pitch, roll"),
        ("quaternion", "f32", 4, "x, y, z, w (scalar last)"),
        ("angular_rate", "f32", 3, "rad/s, compensated"),
        ("position", "f64", 3, "LLA (INS/GPS models)"),
        ("velocity", "f32", 3, "m/s (INS models)"),
        ("accel", "f32", 3, "m/s^2, compensated"),
        ("imu", "f32", 6, "uncompensated accel m/s^2 x3, then gyro rad/s x3"),
        ("mag_pres", "f32", 5, "mag Gauss x3, temperature degC, pressure kPa"),
        # [UNCONFIRMED] dTime in s, dTheta in deg (§1.1); dVel m/s.
        ("delta_theta", "f32", 7, "dTime s, dTheta deg x3, dVel m/s x3 [UNCONFIRMED units]"),
        ("ins_status", "u16", 1, "bit flags"),
        ("sync_in_cnt", "u32", 1, "count"),
        ("time_gps_pps", "u64", 1, "ns"),
    ))
    + _fields(GROUP_IMU, "imu_", (
        ("status", "u16", 1, "bit flags"),
        ("uncomp_mag", "f32", 3, "Gauss"),
        ("uncomp_accel", "f32", 3, "m/s^2"),
        ("uncomp_gyro", "f32", 3, "rad/s"),
        ("temp", "f32", 1, "degC"),
        ("pres", "f32", 1, "kPa"),
        ("delta_theta", "f32", 4, "dTime s, dTheta deg x3 [UNCONFIRMED units]"),
        ("delta_vel", "f32", 3, "m/s"),
        ("mag", "f32", 3, "Gauss"),
        ("accel", "f32", 3, "m/s^2"),
        ("angular_rate", "f32", 3, "rad/s"),
        ("sens_sat", "u16", 1, "bit flags"),
    ))
    + _fields(GROUP_ATTITUDE, "attitude_", (
        ("vpe_status", "u16", 1, "bit flags"),
        ("yaw_pitch_roll", "f32", 3, "deg"),
        ("quaternion", "f32", 4, "x, y, z, w"),
        # column by column: C00, C10, C20, C01, ... (VNLIB extractMat3f; `dcm_rows`)
        ("dcm", "f32", 9, "column-major: C00, C10, C20, C01, C11, C21, C02, C12, C22"),
        ("mag_ned", "f32", 3, "Gauss"),
        ("accel_ned", "f32", 3, "m/s^2"),
        ("linear_accel_body", "f32", 3, "m/s^2"),
        ("linear_accel_ned", "f32", 3, "m/s^2"),
        ("ypr_u", "f32", 3, "deg, 1-sigma"),
    ))
)

FIELDS_BY_KEY: Mapping[str, BinaryField] = {f.key: f for f in BINARY_FIELDS}
_FIELDS_BY_BITS: Mapping[tuple[int, int], BinaryField] = {(f.group, f.mask): f for f in BINARY_FIELDS}
_KNOWN_GROUPS = GROUP_COMMON | GROUP_IMU | GROUP_ATTITUDE
_ALL_GROUPS = 0x7F  # bit 7 is not a group [VNLIB types.h BinaryGroup]


class _Float32(cs.Adapter):
    """binary32 on the wire; the encoder refuses values it cannot represent (module docstring)."""

    def _decode(self, obj: float, context: Any, path: str) -> float:
        return obj

    def _encode(self, obj: Any, context: Any, path: str) -> float:
        return _check_float(obj, _FLOAT32_MAX, path)


class _Float64(cs.Adapter):
    def _decode(self, obj: float, context: Any, path: str) -> float:
        return obj

    def _encode(self, obj: Any, context: Any, path: str) -> float:
        return _check_float(obj, math.inf, path)


class _Unsigned(cs.Adapter):
    """Unsigned little-endian integer; out-of-range or non-integer values are a `BuildError`."""

    def __init__(self, subcon: cs.Construct, bits: int) -> None:
        super().__init__(subcon)
        self._limit = 1 << bits

    def _decode(self, obj: int, context: Any, path: str) -> int:
        return obj

    def _encode(self, obj: Any, context: Any, path: str) -> int:
        if isinstance(obj, bool) or not isinstance(obj, numbers.Integral):
            raise BuildError(f"{path}: expected an integer, got {obj!r}")
        if not 0 <= int(obj) < self._limit:
            raise BuildError(f"{path}: {obj} outside 0..{self._limit - 1}")
        return int(obj)


class _Vector(cs.Adapter):
    """A fixed-count array seen as a tuple; the encoder checks the count."""

    def __init__(self, subcon: cs.Construct, count: int) -> None:
        super().__init__(subcon)
        self._count = count

    def _decode(self, obj: Sequence[Any], context: Any, path: str) -> tuple[Any, ...]:
        return tuple(obj)

    def _encode(self, obj: Any, context: Any, path: str) -> list[Any]:
        if isinstance(obj, str | bytes) or not isinstance(obj, Sequence | _ArrayLike):
            raise BuildError(f"{path}: expected a sequence of {self._count} values, got {obj!r}")
        values = list(obj)
        if len(values) != self._count:
            raise BuildError(f"{path}: expected {self._count} values, got {len(values)}")
        return values


class _ArrayLike:
    """Marker so that numpy arrays (which are not `Sequence`) are accepted as vectors."""

    @classmethod
    def __subclasshook__(cls, other: type) -> bool:
        return hasattr(other, "__len__") and hasattr(other, "__iter__") and hasattr(other, "shape")


def _check_float(obj: Any, limit: float, path: str) -> float:
    if isinstance(obj, bool) or not isinstance(obj, numbers.Real):
        raise BuildError(f"{path}: expected a real number, got {obj!r}")
    value = float(obj)
    if not math.isfinite(value):
        raise BuildError(f"{path}: non-finite value {value!r} is not sent by the VN-100")
    if limit != math.inf:
        try:
            struct.pack("<f", value)
        except OverflowError as err:
            raise BuildError(f"{path}: {value!r} overflows binary32") from err
    return value


def _subcon(field: BinaryField) -> cs.Construct:
    if field.element == "f32":
        element: cs.Construct = _Float32(cs.Float32l)
    elif field.element == "f64":
        element = _Float64(cs.Float64l)
    else:
        bits = INT_BITS[field.element]
        element = _Unsigned(cs.BytesInteger(bits // 8, swapped=True), bits)
    if field.count == 1:
        return element
    return _Vector(cs.Array(field.count, element), field.count)


def _crc(data: bytes) -> int:
    return crc16_xmodem(data)


@dataclass(frozen=True, slots=True)
class BinaryLayout:
    """The shape of every packet with one groups byte and one set of field masks."""

    groups: int
    fields: tuple[int, ...]  # one mask per set group bit, ascending group order
    members: tuple[BinaryField, ...]  # payload order
    length: int  # whole packet, sync and CRC included, bytes

    @property
    def frame(self) -> cs.Construct:
        """The Struct of the whole packet, built on first use (module docstring)."""
        return _frame_struct(self.groups, self.fields, self.members)

    @property
    def header(self) -> bytes:
        """Sync, groups byte and field masks: the first bytes of every packet of this layout."""
        return bytes((SYNC, self.groups)) + b"".join(m.to_bytes(2, "little") for m in self.fields)


def _group_bits(groups: int) -> list[int]:
    return [1 << b for b in range(8) if groups >> b & 1]


@lru_cache(maxsize=512)
def _layout(groups: int, fields: tuple[int, ...]) -> BinaryLayout:
    if not 0 < groups <= _ALL_GROUPS:
        raise UnknownFieldError(f"groups byte 0x{groups:02X}: must select 1..7 of bits 0-6")
    group_bits = _group_bits(groups)
    if len(fields) != len(group_bits):
        raise FrameLengthError(
            f"groups 0x{groups:02X} needs {len(group_bits)} field masks, got {len(fields)}"
        )
    members: list[BinaryField] = []
    for group, mask in zip(group_bits, fields, strict=True):
        if not 0 <= mask <= 0xFFFF:
            raise UnknownFieldError(f"field mask {mask!r} of group 0x{group:02X} is not a uint16")
        if mask == 0:
            raise UnknownFieldError(f"group 0x{group:02X} is selected with an empty field mask")
        for bit in range(16):
            if mask >> bit & 1:
                field = _FIELDS_BY_BITS.get((group, 1 << bit))
                if field is None:
                    raise UnknownFieldError(
                        f"group 0x{group:02X} field bit {bit} (0x{1 << bit:04X}) is not known"
                    )
                members.append(field)
    length = 2 + 2 * len(fields) + sum(m.size for m in members) + 2
    return BinaryLayout(groups, tuple(fields), tuple(members), length)


@lru_cache(maxsize=512)
def _frame_struct(groups: int, fields: tuple[int, ...],
                  members: tuple[BinaryField, ...]) -> cs.Construct:
    body = cs.Struct(
        "groups" / cs.Const(groups, cs.Int8ul),
        "fields" / cs.Const(list(fields), cs.Array(len(fields), cs.Int16ul)),
        "payload" / cs.Struct(*(m.key / _subcon(m) for m in members)),
    )
    frame = cs.Struct(
        "sync" / cs.Const(bytes((SYNC,))),
        "body" / cs.RawCopy(body),
        "crc" / cs.Checksum(cs.Int16ub, _crc, cs.this.body.data),  # MSB first [FDCL]
    )
    return frame


def binary_layout(groups: int, fields: int | Sequence[int]) -> BinaryLayout:
    """The layout for a groups byte and its field masks (an int when one group is set).

    Raises UnknownFieldError for an unknown group or field bit, FrameLengthError when the
    number of masks does not match the set group bits.
    """
    if isinstance(groups, bool) or not isinstance(groups, int):
        raise UnknownFieldError(f"groups must be an int, got {groups!r}")
    masks = (fields,) if isinstance(fields, int) else tuple(fields)
    if not all(isinstance(m, int) and not isinstance(m, bool) for m in masks):
        raise UnknownFieldError(f"field masks must be ints, got {masks!r}")
    return _layout(groups, masks)


def binary_packet_length(groups: int, fields: int | Sequence[int]) -> int:
    """Length in bytes of a packet with these masks, sync and CRC included."""
    return binary_layout(groups, fields).length


def layout_for_keys(keys: Sequence[str]) -> BinaryLayout:
    """The layout selected by a set of sample keys (order does not matter)."""
    masks: dict[int, int] = {}
    for key in keys:
        field = FIELDS_BY_KEY.get(key)
        if field is None:
            raise BuildError(f"unknown binary field key {key!r}")
        masks[field.group] = masks.get(field.group, 0) | field.mask
    if not masks:
        raise BuildError("a binary packet needs at least one field")
    groups = sum(masks)
    return _layout(groups, tuple(masks[g] for g in sorted(masks)))


def build_binary(sample: Mapping[str, Any]) -> bytes:
    """Encode one binary output packet; the keys present select the fields.

    `groups` and `fields` keys (as returned by `parse_binary`) are allowed and must then match
    the layout the other keys select. Raises BuildError for an unknown key, a wrong value count,
    a non-finite or unrepresentable float, or an integer out of range.
    """
    if not isinstance(sample, Mapping):
        raise BuildError(f"expected a mapping of field values, got {type(sample).__name__}")
    values = {k: v for k, v in sample.items() if k not in ("groups", "fields")}
    layout = layout_for_keys(list(values))
    if "groups" in sample and sample["groups"] != layout.groups:
        raise BuildError(f"groups {sample['groups']!r} does not match the keys (0x{layout.groups:02X})")
    if "fields" in sample:
        given = sample["fields"]
        given = (given,) if isinstance(given, int) else tuple(given)
        if given != layout.fields:
            raise BuildError(f"fields {sample['fields']!r} do not match the keys {layout.fields!r}")
    try:
        return layout.frame.build({"body": {"value": {"payload": values}}})
    except BuildError:
        raise
    except (cs.ConstructError, struct.error, OverflowError, TypeError, ValueError) as err:
        raise BuildError(f"cannot build binary packet: {err}") from err


def _as_bytes(frame: Any) -> bytes:
    if isinstance(frame, bytes):
        return frame
    if isinstance(frame, bytearray | memoryview):
        return bytes(frame)
    raise FrameFormatError(f"expected bytes, got {type(frame).__name__}")


def layout_of(frame: bytes) -> BinaryLayout:
    """The layout a packet's header announces (the packet may be longer than its header)."""
    frame = _as_bytes(frame)
    if len(frame) < 2:
        raise FrameLengthError(f"binary packet of {len(frame)} bytes has no groups byte")
    if frame[0] != SYNC:
        raise FrameFormatError(f"binary packet starts with 0x{frame[0]:02X}, not sync 0xFA")
    groups = frame[1]
    if not 0 < groups <= _ALL_GROUPS:
        raise UnknownFieldError(f"groups byte 0x{groups:02X}: must select 1..7 of bits 0-6")
    if groups & ~_KNOWN_GROUPS:
        raise UnknownFieldError(
            f"groups byte 0x{groups:02X} selects a group whose field sizes are not known"
        )
    count = groups.bit_count()
    if len(frame) < 2 + 2 * count:
        raise FrameLengthError(f"binary header needs {2 + 2 * count} bytes, got {len(frame)}")
    masks = tuple(int.from_bytes(frame[2 + 2 * i : 4 + 2 * i], "little") for i in range(count))
    return _layout(groups, masks)


def parse_binary(frame: bytes) -> dict[str, Any]:
    """Decode one complete binary packet (sync to CRC) into its field values.

    The result holds one key per field present plus `groups` (int) and `fields` (tuple of
    masks, one per set group bit). Raises ChecksumError, FrameLengthError, UnknownFieldError
    or FrameFormatError (no sync); never anything outside `ProtocolError`.
    """
    frame = _as_bytes(frame)
    layout = layout_of(frame)
    if len(frame) != layout.length:
        raise FrameLengthError(
            f"binary packet groups 0x{layout.groups:02X} fields "
            f"{', '.join(f'0x{m:04X}' for m in layout.fields)} is {layout.length} bytes, "
            f"got {len(frame)}"
        )
    crc = crc16_xmodem(frame[1:-2])
    if crc != int.from_bytes(frame[-2:], "big"):  # MSB first [FDCL]
        raise ChecksumError(
            f"binary packet CRC mismatch: computed 0x{crc:04X}, packet says 0x{frame[-2:].hex()}"
        )
    payload, counts = _payload_struct(layout.members)
    values = payload.unpack_from(frame, 2 + 2 * len(layout.fields))
    result: dict[str, Any] = {}
    at = 0
    for member, count in zip(layout.members, counts, strict=True):
        result[member.key] = values[at] if count == 1 else values[at:at + count]
        at += count
    result["groups"] = layout.groups
    result["fields"] = layout.fields
    return result


@lru_cache(maxsize=512)
def _payload_struct(members: tuple[BinaryField, ...]) -> tuple[struct.Struct, tuple[int, ...]]:
    """The payload of a layout as one `struct.Struct`, and each member's value count: the
    decoder's path. A packet is decoded some 30 times faster than through the construct Struct,
    which stays the encoder (its adapters refuse what the VN-100 never sends); the tests hold
    the two to each other (tests/protocols/test_vn100_binary.py)."""
    codes = {"f32": "f", "f64": "d", "u16": "H", "u32": "I", "u64": "Q"}
    fmt = "<" + "".join(codes[m.element] * m.count for m in members)
    return struct.Struct(fmt), tuple(m.count for m in members)


def dcm_rows(values: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """The `attitude_dcm` field's nine values (wire order, column-major) as the matrix's three
    rows: ((C00, C01, C02), (C10, C11, C12), (C20, C21, C22)) (module docstring)."""
    if isinstance(values, str | bytes) or len(values) != 9:
        raise BuildError(f"a DCM has 9 values, got {values!r}")
    return tuple((values[r], values[r + 3], values[r + 6]) for r in range(3))
