"""VN-100 register commands, their replies and error replies.

Spec: WIRE_FORMATS §1.2 "Register commands" and §1.1 "Binary output register format".
`$VNRRG,<reg>` reads a register and the sensor answers `$VNRRG,<reg>,<values...>`;
`$VNWRG,<reg>,<values...>` writes one and the sensor echoes it [VNLIB packet.cpp gen*
functions; VNEX]. Registers given types here: 5 serial baud rate, 6 async ASCII output type, 7
async ASCII output rate (each with an optional serial port), 75-77 binary outputs 1-3
(AsyncMode, RateDivisor, groups hex, one hex field mask per set group bit) [VNLIB
`writeBinaryOutput`]. Other commands: `$VNWNV` (write settings to flash), `$VNASY,0|1`
(pause/resume async output) [APVN initialize()], `$VNRFS`, `$VNRST`, `$VNTAR`.

Register numbers are printed with two digits (`$VNRRG,07`). A binary output register's groups
byte and field masks are printed in hex without padding, as VectorNav's library writes them:
`writeBinaryOutput` formats `"$VNWRG,%u,%u,%u,%X"` and then `",%X"` per non-zero field mask
(vnproglib 1.2.0.0 cpp/src/packet.cpp lines 808 and 815-851, dawonn/vectornav 6824e8b), so
Common YawPitchRoll|TimeStartup at 4 Hz is `$VNWRG,75,1,200,1,9*7F`. The reader takes either
form (hex of 1-4 digits; ArduPilot's comment shows the padded `...,80,4E,0002,0010,...`). With
no field selected the library leaves the groups 0 and prints no mask: `$VNWRG,76,1,4,0*6E`
turns binary output 2 off, and both the builder and the reader accept it (groups 0, no masks).

`$VNERR,<code>`: the code is hex. VectorNav's library reads it with `toUint8FromHexStr`, two
characters as two hex digits (cpp/src/packet.cpp `parseError`, lines 3061-3068;
cpp/src/utilities.cpp lines 66-74), and its changelog names the VNERR message among the "hex
printed values in ASCII outputs" (vnproglib CHANGELOG.txt, v1.1.4.0). So the builder prints
two upper-case hex digits (`$VNERR,0C` is insufficient baud rate, 12) and the reader takes 1-2
hex digits: VectorNav's example `$VNERR,12*72` is error 0x12 (18), which is not one of the
codes of types.h `SensorError`; an unknown code is still an error reply, its `code` a plain int
(`ErrorReply.error` is None), never dropped.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

from protocols.errors import BuildError, FrameLengthError, UnknownFieldError
from protocols.vn100.ascii import open_sentence, sentence
from protocols.vn100.errors import FrameFormatError


class SensorError(IntEnum):
    """`$VNERR` codes [VNLIB types.h `SensorError`]."""

    HARD_FAULT = 1
    SERIAL_BUFFER_OVERFLOW = 2
    INVALID_CHECKSUM = 3
    INVALID_COMMAND = 4
    NOT_ENOUGH_PARAMETERS = 5
    TOO_MANY_PARAMETERS = 6
    INVALID_PARAMETER = 7
    INVALID_REGISTER = 8
    UNAUTHORIZED_ACCESS = 9
    WATCHDOG_RESET = 10
    OUTPUT_BUFFER_OVERFLOW = 11
    INSUFFICIENT_BAUD_RATE = 12
    ERROR_BUFFER_OVERFLOW = 255


class AsyncMode(IntEnum):
    """Where a binary output is sent [VNLIB types.h `AsyncMode`]."""

    NONE = 0
    PORT1 = 1
    PORT2 = 2
    BOTH = 3


class AsciiAsync(IntEnum):
    """Register 6 values: which ASCII message is sent asynchronously [VNLIB types.h `AsciiAsync`]."""

    OFF = 0
    VNYPR = 1
    VNQTN = 2
    VNQMR = 8
    VNMAG = 10
    VNACC = 11
    VNGYR = 12
    VNMAR = 13
    VNYMR = 14
    VNYBA = 16
    VNYIA = 17
    VNIMU = 19
    VNGPS = 20
    VNGPE = 21
    VNINS = 22
    VNINE = 23
    VNISL = 28
    VNISE = 29
    VNDTV = 30


class Register(IntEnum):
    """Register numbers used by the emulator [VNLIB gen* functions]."""

    USER_TAG = 0
    MODEL_NUMBER = 1
    SERIAL_BAUD_RATE = 5
    ASYNC_DATA_OUTPUT_TYPE = 6
    ASYNC_DATA_OUTPUT_FREQUENCY = 7
    VPE_BASIC_CONTROL = 35
    BINARY_OUTPUT_1 = 75
    BINARY_OUTPUT_2 = 76
    BINARY_OUTPUT_3 = 77


# Register 5 values; 128000 is listed but reported not to work on the VN-100 [dawonn main.cpp;
# VNLIB searcher.cpp].
BAUD_RATES: tuple[int, ...] = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 460800, 921600)
DEFAULT_BAUD = 115200
# Register 7 values, Hz [dawonn params/vn100.yaml].
ASYNC_RATES_HZ: tuple[int, ...] = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200)
SERIAL_PORTS: tuple[int, ...] = (1, 2)
BINARY_OUTPUT_REGISTER_BASE = 74  # register = 74 + output number [VNLIB writeBinaryOutput]
MAX_RATE_DIVISOR = 0xFFFF  # uint16 register field [UNCONFIRMED: width from VNLIB's uint16_t]

_DIGITS = re.compile(r"\d{1,3}")
_DECIMAL = re.compile(r"\d{1,10}")
_HEX = re.compile(r"[0-9A-Fa-f]{1,4}")
_HEX2 = re.compile(r"[0-9A-Fa-f]{1,2}")


@dataclass(frozen=True, slots=True)
class BaudRate:
    """Register 5: serial baud rate, bit/s; `port` None means the port the command came in on."""

    baud: int
    port: int | None = None


@dataclass(frozen=True, slots=True)
class AsyncOutputType:
    """Register 6: which ASCII message is sent asynchronously."""

    kind: AsciiAsync
    port: int | None = None


@dataclass(frozen=True, slots=True)
class AsyncOutputRate:
    """Register 7: async ASCII output rate, Hz."""

    rate_hz: int
    port: int | None = None


@dataclass(frozen=True, slots=True)
class BinaryOutput:
    """Registers 75-77: binary output `output` (1..3); output rate = 800 Hz / rate_divisor."""

    output: int
    async_mode: AsyncMode
    rate_divisor: int
    groups: int
    fields: tuple[int, ...]  # one mask per set group bit, ascending


@dataclass(frozen=True, slots=True)
class RawRegister:
    """A register this codec does not type: its fields as text."""

    values: tuple[str, ...]


RegisterValue = BaudRate | AsyncOutputType | AsyncOutputRate | BinaryOutput | RawRegister


@dataclass(frozen=True, slots=True)
class RegisterReply:
    """`$VNRRG` or `$VNWRG` with its register and typed value (None when no values follow)."""

    command: str  # "VNRRG" | "VNWRG"
    register: int
    value: RegisterValue | None


@dataclass(frozen=True, slots=True)
class ErrorReply:
    """`$VNERR,<code>`: `code` as sent (hex on the wire), a `SensorError` when it is one."""

    code: int

    @property
    def error(self) -> SensorError | None:
        """The known error, or None for a code types.h does not list."""
        return SensorError(self.code) if self.code in _KNOWN_ERRORS else None


@dataclass(frozen=True, slots=True)
class CommandReply:
    """Echo of a command without a register (`VNWNV`, `VNASY`, `VNRFS`, `VNRST`, `VNTAR`)."""

    command: str
    values: tuple[str, ...]


_KNOWN_ERRORS = frozenset(int(e) for e in SensorError)
Reply = RegisterReply | ErrorReply | CommandReply
COMMANDS = ("VNWNV", "VNASY", "VNRFS", "VNRST", "VNTAR")


def _int(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BuildError(f"{what} must be an int, got {value!r}")
    return value


def _port_text(port: object) -> list[str]:
    if port is None:
        return []
    if _int(port, "port") not in SERIAL_PORTS:
        raise BuildError(f"serial port must be one of {SERIAL_PORTS}, got {port}")
    return [str(port)]


def _register_number(register: object) -> int:
    if not 0 <= _int(register, "register") <= 255:
        raise BuildError(f"register number {register} outside 0..255")
    return int(register)


def _binary_output_texts(
    async_mode: object, rate_divisor: object, groups: object, fields: object
) -> list[str]:
    if _int(async_mode, "async_mode") not in tuple(AsyncMode):
        raise BuildError(f"async_mode must be 0..3, got {async_mode}")
    if not 1 <= _int(rate_divisor, "rate_divisor") <= MAX_RATE_DIVISOR:
        raise BuildError(f"rate_divisor must be 1..{MAX_RATE_DIVISOR}, got {rate_divisor}")
    if not 0 <= _int(groups, "groups") <= 0x7F:
        raise BuildError(f"groups must select bits 0-6 (0..0x7F), got {groups!r}")
    masks = [fields] if isinstance(fields, int) else list(fields)  # type: ignore[call-overload]
    if len(masks) != int(groups).bit_count():
        raise BuildError(
            f"groups 0x{groups:02X} needs {int(groups).bit_count()} field masks, got {len(masks)}"
        )
    for mask in masks:
        if not 1 <= _int(mask, "field mask") <= 0xFFFF:
            raise BuildError(f"field mask must be 0x0001..0xFFFF, got {mask!r}")
    return [str(async_mode), str(rate_divisor), f"{groups:X}", *(f"{m:X}" for m in masks)]


def _value_texts(register: int, values: Sequence[object]) -> list[str]:
    """Validated text of a register's values, for a write or a read reply."""
    if register == Register.SERIAL_BAUD_RATE:
        if not 1 <= len(values) <= 2:
            raise BuildError(f"register 5 takes baud[, port], got {len(values)} values")
        if _int(values[0], "baud") not in BAUD_RATES:
            raise BuildError(f"baud {values[0]} not one of {BAUD_RATES}")
        return [str(values[0]), *_port_text(values[1] if len(values) > 1 else None)]
    if register == Register.ASYNC_DATA_OUTPUT_TYPE:
        if not 1 <= len(values) <= 2:
            raise BuildError(f"register 6 takes type[, port], got {len(values)} values")
        if _int(values[0], "async output type") not in tuple(AsciiAsync):
            raise BuildError(f"async output type {values[0]} is not a known code")
        return [str(int(values[0])), *_port_text(values[1] if len(values) > 1 else None)]
    if register == Register.ASYNC_DATA_OUTPUT_FREQUENCY:
        if not 1 <= len(values) <= 2:
            raise BuildError(f"register 7 takes rate[, port], got {len(values)} values")
        if _int(values[0], "rate") not in ASYNC_RATES_HZ:
            raise BuildError(f"async rate {values[0]} Hz not one of {ASYNC_RATES_HZ}")
        return [str(values[0]), *_port_text(values[1] if len(values) > 1 else None)]
    if Register.BINARY_OUTPUT_1 <= register <= Register.BINARY_OUTPUT_3:
        if len(values) < 3:
            raise BuildError("binary output registers take async_mode, rate_divisor, groups, fields...")
        rest = values[3:]
        return _binary_output_texts(values[0], values[1], values[2], rest[0] if len(rest) == 1 else rest)
    texts = []
    for value in values:
        if isinstance(value, bool) or not isinstance(value, int | str):
            raise BuildError(f"register {register} value {value!r} must be an int or str")
        texts.append(str(value))
    return texts


def _register_sentence(command: str, register: object, values: Sequence[object], checksum: str) -> bytes:
    number = _register_number(register)
    return sentence([command, f"{number:02d}", *_value_texts(number, values)], checksum)


def read_register(register: int, checksum: str = "xor8") -> bytes:
    """`$VNRRG,<reg>*CS\\r\\n`: ask the sensor for a register's value."""
    return sentence(["VNRRG", f"{_register_number(register):02d}"], checksum)


def write_register(register: int, *values: int | str, checksum: str = "xor8") -> bytes:
    """`$VNWRG,<reg>,<values>*CS\\r\\n`; also what the sensor echoes after a write.

    Registers 5, 6, 7 (value[, port]) and 75-77 (as `write_binary_output`) are validated:
    BuildError for a baud or rate not in the allowed list, a divisor < 1, ...
    """
    return _register_sentence("VNWRG", register, values, checksum)


def register_reply(register: int, *values: int | str, checksum: str = "xor8") -> bytes:
    """`$VNRRG,<reg>,<values>*CS\\r\\n`: the sensor's answer to a read (emulated sensor side)."""
    return _register_sentence("VNRRG", register, values, checksum)


def write_binary_output(
    output: int,
    async_mode: int,
    rate_divisor: int,
    groups: int,
    fields: int | Sequence[int],
    checksum: str = "xor8",
) -> bytes:
    """`$VNWRG,<74+output>,<mode>,<divisor>,<G>,<F>...`: configure binary output 1..3.

    Output rate is 800 Hz / rate_divisor [§1.1]; `fields` is one mask (an int when one group is
    set) per set group bit, ascending; groups 0 with no masks (`()`) selects nothing, which is
    how VectorNav's library turns an output off. Hex without padding (module docstring).
    """
    if _int(output, "output") not in (1, 2, 3):
        raise BuildError(f"binary output number must be 1..3, got {output}")
    texts = _binary_output_texts(async_mode, rate_divisor, groups, fields)
    return sentence(["VNWRG", f"{BINARY_OUTPUT_REGISTER_BASE + output:02d}", *texts], checksum)


def write_settings(checksum: str = "xor8") -> bytes:
    """`$VNWNV*57\\r\\n`: save the current registers to flash."""
    return sentence(["VNWNV"], checksum)


def async_pause(on: bool, checksum: str = "xor8") -> bytes:
    """`$VNASY,0` pauses async output (on=True), `$VNASY,1` resumes it (on=False)."""
    if not isinstance(on, bool):
        raise BuildError(f"async_pause takes a bool, got {on!r}")
    return sentence(["VNASY", "0" if on else "1"], checksum)


def error_reply(code: int, checksum: str = "xor8") -> bytes:
    """`$VNERR,<code>` as the emulated sensor sends it (two hex digits; module docstring)."""
    if _int(code, "error code") not in _KNOWN_ERRORS:
        raise BuildError(f"{code} is not a VN-100 error code")
    return sentence(["VNERR", f"{code:02X}"], checksum)


def _decimal(text: str, what: str) -> int:
    if not _DECIMAL.fullmatch(text):
        raise FrameFormatError(f"{what} {text!r} is not a decimal integer")
    return int(text)


def _hex(text: str, what: str) -> int:
    if not _HEX.fullmatch(text):
        raise FrameFormatError(f"{what} {text!r} is not 1-4 hex digits")
    return int(text, 16)


def _port(values: list[str]) -> int | None:
    if len(values) == 1:
        return None
    if len(values) != 2:
        raise FrameLengthError(f"expected value[, port], got {len(values)} values")
    port = _decimal(values[1], "port")
    if port not in SERIAL_PORTS:
        raise FrameFormatError(f"serial port {port} is not 1 or 2")
    return port


def _parse_value(register: int, values: list[str]) -> RegisterValue:
    if register == Register.SERIAL_BAUD_RATE:
        baud = _decimal(values[0], "baud")
        if baud not in BAUD_RATES:
            raise FrameFormatError(f"baud {baud} is not an allowed rate")
        return BaudRate(baud, _port(values))
    if register == Register.ASYNC_DATA_OUTPUT_TYPE:
        code = _decimal(values[0], "async output type")
        if code not in tuple(AsciiAsync):
            raise UnknownFieldError(f"async output type {code} is not known")
        return AsyncOutputType(AsciiAsync(code), _port(values))
    if register == Register.ASYNC_DATA_OUTPUT_FREQUENCY:
        rate = _decimal(values[0], "async rate")
        if rate not in ASYNC_RATES_HZ:
            raise FrameFormatError(f"async rate {rate} Hz is not an allowed rate")
        return AsyncOutputRate(rate, _port(values))
    if Register.BINARY_OUTPUT_1 <= register <= Register.BINARY_OUTPUT_3:
        if len(values) < 3:
            raise FrameLengthError(f"binary output register has {len(values)} values, needs >= 3")
        mode = _decimal(values[0], "async mode")
        if mode not in tuple(AsyncMode):
            raise FrameFormatError(f"async mode {mode} is not 0..3")
        divisor = _decimal(values[1], "rate divisor")
        if not 1 <= divisor <= MAX_RATE_DIVISOR:
            raise FrameFormatError(f"rate divisor {divisor} outside 1..{MAX_RATE_DIVISOR}")
        groups = _hex(values[2], "groups")
        if not 0 <= groups <= 0x7F:
            raise UnknownFieldError(f"groups 0x{groups:X} must select bits 0-6")
        masks = tuple(_hex(v, "field mask") for v in values[3:])
        if len(masks) != groups.bit_count():
            raise FrameLengthError(
                f"groups 0x{groups:02X} needs {groups.bit_count()} field masks, got {len(masks)}"
            )
        return BinaryOutput(
            register - BINARY_OUTPUT_REGISTER_BASE, AsyncMode(mode), divisor, groups, masks
        )
    return RawRegister(tuple(values))


def _error_code(text: str) -> int:
    """The code of `$VNERR,<code>`: 1-2 hex digits (module docstring)."""
    if not _HEX2.fullmatch(text):
        raise FrameFormatError(f"$VNERR code {text!r} is not 1-2 hex digits")
    code = int(text, 16)
    return SensorError(code) if code in _KNOWN_ERRORS else code


def parse_reply(line: bytes) -> Reply:
    """Decode a register reply, an error reply or a command echo into typed values.

    Raises ChecksumError, UnknownFieldError (an unknown type, async output type or group),
    FrameLengthError (wrong number of values) or FrameFormatError (malformed or disallowed
    value). An unknown `$VNERR` code is an ErrorReply (module docstring).
    """
    fields = open_sentence(line)
    kind, values = fields[0], fields[1:]
    if kind in ("VNRRG", "VNWRG"):
        if not values:
            raise FrameLengthError(f"{kind} without a register number")
        if not _DIGITS.fullmatch(values[0]):
            raise FrameFormatError(f"register number {values[0]!r} is not decimal")
        register = int(values[0])
        rest = values[1:]
        return RegisterReply(kind, register, _parse_value(register, rest) if rest else None)
    if kind == "VNERR":
        if len(values) != 1:
            raise FrameLengthError(f"VNERR has one value, got {len(values)}")
        return ErrorReply(_error_code(values[0]))
    if kind in COMMANDS:
        return CommandReply(kind, tuple(values))
    raise UnknownFieldError(f"{kind} is not a register reply, error or command echo")
