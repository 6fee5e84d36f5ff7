"""VN-100 ASCII sentences: framing, checksums and the async output messages.

Spec: WIRE_FORMATS §1.2. A sentence is `$VN` + 3-letter type + `,`-separated fields + `*` +
checksum + `\\r\\n` [VNLIB `finalizeCommand`]. The checksum is the XOR of the bytes strictly
between `$` and `*` as 2 upper-case hex digits, or CRC-16/XMODEM over the same bytes as 4 hex
digits, told apart by the position of `*`; a literal `*XX` means "no checksum" and is accepted
[VNLIB `isValid()`; FDCL README].

Async messages and their value order [VNLIB packet.cpp `parseVNYPR/VNQTN/VNQMR/VNYMR`]:
VNYPR yaw, pitch, roll (deg); VNQTN qx, qy, qz, qw; VNQMR qx, qy, qz, qw (scalar last), mag x3
(Gauss), accel x3 (m/s^2), gyro x3 (rad/s); VNYMR yaw, pitch, roll (deg), mag x3, accel x3,
gyro x3.

Trailing fields. A sensor firmware newer than the message table appends fields after the
known ones (a public VNQMR sample ends `...,+00.000073,T0000000543*3D`, a timestamp). A
receiver takes the values it knows and ignores what follows, as VectorNav's library does: its
`parseVNQMR` reads thirteen fields with `NEXT` and stops, never looking at the fourteenth
(vnproglib 1.2.0.0 cpp/src/packet.cpp lines 2524-2545, at dawonn/vectornav 6824e8b). So
`parse_ascii` returns the message's own values and does not check the rest (they need not be
numbers; the whole sentence's framing and checksum are still checked); the extra fields are in
`open_sentence`'s list (and the framer's `AsciiFrame.fields`). Fewer values than the message
has is a `FrameLengthError` (VNLIB would leave the missing ones unset, which no caller can tell
from a value). The emulated sensor sends the known fields only.

Number formats on output, printf-style, widths are minimums (a value too large widens the
field, as printf does; parsers read generic decimals):
- VNYMR (and VNYPR): angles `%+08.3f` (`+100.949`), mag `%+08.4f` (`-00.2449`), accel `%+07.3f`
  (`-09.701`), gyro `%+010.6f` (`-00.000551`): VectorNav's own sample [VNEX], reproduced byte
  for byte.
- VNQMR (and VNQTN): quaternion `%+09.6f` (`+0.021375`), mag `%+07.4f` (`-0.2354`), accel
  `%+07.3f` (`+00.795`), gyro `%+08.4f` (`-00.0201`): the public VNQMR sample of §1.2, which
  this reproduces byte for byte. [UNCONFIRMED] that this is the VN-100's own VNQMR format: that
  sample is from a third-party parser's test data.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Sequence
from dataclasses import dataclass

from protocols.crc import crc16_xmodem, xor8
from protocols.errors import BuildError, ChecksumError, FrameLengthError, UnknownFieldError
from protocols.vn100.errors import FrameFormatError

MAX_SENTENCE_BYTES = 256  # longest sentence a framer waits for, `$` to `\n` [design bound]
CHECKSUMS = ("xor8", "crc16", "none")

_BODY_BYTES = re.compile(rb"[\x20-\x23\x25-\x29\x2b-\x7e]*")  # printable, no `$` or `*`
_HEX2 = re.compile(rb"[0-9A-Fa-f]{2}")
_HEX4 = re.compile(rb"[0-9A-Fa-f]{4}")
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_TYPE = re.compile(r"VN[A-Z0-9]{3}")


@dataclass(frozen=True, slots=True)
class AsyncMessage:
    """One async ASCII output message type: its value names and output formats."""

    kind: str  # e.g. "VNYMR"
    code: int  # register 6 value that selects it [VNLIB types.h AsciiAsync]
    names: tuple[str, ...]
    formats: tuple[str, ...]  # printf format of each value

    @property
    def count(self) -> int:
        return len(self.names)


_YPR = ("yaw_deg", "pitch_deg", "roll_deg")
_QUAT = ("qx", "qy", "qz", "qw")
_MAG = ("mag_x_gauss", "mag_y_gauss", "mag_z_gauss")
_ACC = ("accel_x_mps2", "accel_y_mps2", "accel_z_mps2")
_GYR = ("gyro_x_radps", "gyro_y_radps", "gyro_z_radps")

ASYNC_MESSAGES: dict[str, AsyncMessage] = {
    m.kind: m
    for m in (
        AsyncMessage("VNYPR", 1, _YPR, ("%+08.3f",) * 3),
        AsyncMessage("VNQTN", 2, _QUAT, ("%+09.6f",) * 4),
        AsyncMessage(
            "VNQMR", 8, _QUAT + _MAG + _ACC + _GYR,
            ("%+09.6f",) * 4 + ("%+07.4f",) * 3 + ("%+07.3f",) * 3 + ("%+08.4f",) * 3,
        ),
        AsyncMessage(
            "VNYMR", 14, _YPR + _MAG + _ACC + _GYR,
            ("%+08.3f",) * 3 + ("%+08.4f",) * 3 + ("%+07.3f",) * 3 + ("%+010.6f",) * 3,
        ),
    )
}


def checksum_text(body: bytes, checksum: str) -> bytes:
    """The text after `*` for a sentence body (the bytes between `$` and `*`)."""
    if checksum == "xor8":
        return b"%02X" % xor8(body)
    if checksum == "crc16":
        return b"%04X" % crc16_xmodem(body)
    if checksum == "none":
        return b"XX"
    raise BuildError(f"checksum must be one of {', '.join(CHECKSUMS)}, got {checksum!r}")


def sentence(fields: Sequence[str], checksum: str = "xor8") -> bytes:
    """A complete sentence `$f0,f1,...*CS\\r\\n` from its fields (fields[0] is the type)."""
    if not fields or not _TYPE.fullmatch(fields[0]):
        raise BuildError(f"sentence type must be VN + 3 letters, got {fields[:1]!r}")
    for field in fields:
        if not isinstance(field, str) or not field.isascii() \
                or not _BODY_BYTES.fullmatch(field.encode("ascii")):
            raise BuildError(f"field {field!r} is not printable ASCII without $ and *")
        if "," in field:
            raise BuildError(f"field {field!r} contains a comma")
    body = ",".join(fields).encode("ascii")
    return b"$" + body + b"*" + checksum_text(body, checksum) + b"\r\n"


def open_sentence(line: bytes) -> list[str]:
    """Verify a sentence's framing and checksum and split it into fields (fields[0] = type).

    `line` runs from `$` to the checksum, with or without the trailing `\\r\\n`. Raises
    ChecksumError for a wrong checksum, FrameFormatError for a malformed sentence.
    """
    if isinstance(line, bytearray | memoryview):
        line = bytes(line)
    if not isinstance(line, bytes):
        raise FrameFormatError(f"expected bytes, got {type(line).__name__}")
    if line.endswith(b"\r\n"):
        line = line[:-2]
    if len(line) > MAX_SENTENCE_BYTES - 2:
        raise FrameLengthError(f"sentence of {len(line) + 2} bytes exceeds {MAX_SENTENCE_BYTES}")
    if not line.startswith(b"$"):
        raise FrameFormatError("ASCII sentence does not start with $")
    if len(line) >= 4 and line[-3] == 0x2A:  # `*HH`
        star, text = len(line) - 3, line[-2:]
    elif len(line) >= 6 and line[-5] == 0x2A:  # `*HHHH`
        star, text = len(line) - 5, line[-4:]
    else:
        raise FrameFormatError("ASCII sentence has no *HH or *HHHH checksum")
    body = line[1:star]
    if not _BODY_BYTES.fullmatch(body):
        raise FrameFormatError("ASCII sentence body holds a byte that is not printable ASCII")
    if text != b"XX":
        if len(text) == 2:
            if not _HEX2.fullmatch(text):
                raise FrameFormatError(f"checksum {text!r} is not 2 hex digits")
            expected = xor8(body)
        else:
            if not _HEX4.fullmatch(text):
                raise FrameFormatError(f"checksum {text!r} is not 4 hex digits")
            expected = crc16_xmodem(body)
        if int(text, 16) != expected:
            raise ChecksumError(
                f"ASCII checksum {text.decode()} but body gives {expected:0{len(text)}X}"
            )
    fields = body.decode("ascii").split(",")
    if not _TYPE.fullmatch(fields[0]):
        raise FrameFormatError(f"sentence type {fields[0]!r} is not VN + 3 letters")
    return fields


def parse_number(text: str) -> float:
    """A decimal field as printed by the VN-100 (sign, digits, point, optional exponent)."""
    if not _NUMBER.fullmatch(text):
        raise FrameFormatError(f"field {text!r} is not a decimal number")
    return float(text)


def _format(fmt: str, value: object, name: str) -> str:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise BuildError(f"{name}: expected a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise BuildError(f"{name}: non-finite value {number!r} has no ASCII form")
    return fmt % number


def build_ascii(kind: str, values: Sequence[float], checksum: str = "xor8") -> bytes:
    """Encode an async ASCII message (`VNYMR`, `VNQMR`, `VNYPR` or `VNQTN`).

    `values` in the order of the module docstring, units deg, Gauss, m/s^2, rad/s. `checksum`
    is "xor8" (`*HH`), "crc16" (`*HHHH`) or "none" (`*XX`). Raises BuildError for an unknown
    kind, a wrong number of values or a non-finite value.
    """
    message = ASYNC_MESSAGES.get(kind.removeprefix("$") if isinstance(kind, str) else kind)
    if message is None:
        raise BuildError(f"unknown ASCII message {kind!r}; known: {', '.join(ASYNC_MESSAGES)}")
    if isinstance(values, str | bytes) or not hasattr(values, "__len__"):
        raise BuildError(f"{message.kind}: values must be a sequence, got {values!r}")
    if len(values) != message.count:
        raise BuildError(f"{message.kind} takes {message.count} values, got {len(values)}")
    texts = [
        _format(fmt, value, name)
        for fmt, value, name in zip(message.formats, values, message.names, strict=True)
    ]
    return sentence([message.kind, *texts], checksum)


def parse_ascii(line: bytes) -> tuple[str, list[float]]:
    """Decode an async ASCII message into (type, values), e.g. ("VNYMR", [12 floats]).

    Accepts an XOR, CRC16 or `XX` checksum, with or without `\\r\\n`. Fields after the
    message's own values are ignored (module docstring, "Trailing fields"). Raises
    ChecksumError, UnknownFieldError (a type that is not an async output message),
    FrameLengthError (fewer values than the message has) or FrameFormatError (malformed).
    """
    fields = open_sentence(line)
    message = ASYNC_MESSAGES.get(fields[0])
    if message is None:
        raise UnknownFieldError(
            f"{fields[0]} is not an async output message ({', '.join(ASYNC_MESSAGES)})"
        )
    count = message.count
    if len(fields) - 1 < count:
        raise FrameLengthError(f"{message.kind} has {count} values, got {len(fields) - 1}")
    return message.kind, [parse_number(text) for text in fields[1:count + 1]]
