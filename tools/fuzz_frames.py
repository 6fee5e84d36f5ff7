"""Structure-aware inputs for the codec fuzzer (tools/fuzz_codecs.py): a valid frame of each
format, its fields mutated, its checksum then recomputed, so that the decoder's body behind the
checksum runs, not only its first comparison.

Each target has a `Shape`: `make(rng)` builds one input (for a framer, a stream of several
frames with garbage between); `checksum_ok(data, result)` says whether the input got past the
format's checksum (None for formats without one: PPM edge trains, the PCTx report itself,
CONFIG.TXT, the #KLOG1 header and text records); `decoded(result)` whether the target
returned anything decoded (a value, a frame, a record). `result` is what the target returned,
or None when it raised a ProtocolError.

What the fields are mutated to (the issue's list, WIRE_FORMATS for the layouts): field masks
and lengths at random and at their edges, every group byte, IEEE-754 NaNs (quiet, signalling,
negative), infinities, subnormals, the largest finite values and the float32 values around
+-2**31 and +-32768 where the firmware's conversion saturates; integers at 0, their maximum,
their sign boundaries and 0x1A runs; every register number 0..255 with typed and malformed
values; empty, overlong, signed, exponent and non-numeric ASCII fields; XOR and CRC-16
checksums in upper and lower case, `XX`, and a wrong one now and then. The definitions are in
this one file; nothing here is random except through the `random.Random` given.
"""

from __future__ import annotations

import random
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from protocols.crc import crc16_xmodem, xor8
from protocols.logrecord import CTYPES, DEFAULT_LAYOUT, LogRecord, format_header
from protocols.ppm import PpmFrame
from protocols.stream import BadData
from protocols.vn100 import ASYNC_MESSAGES, BAUD_RATES, BINARY_FIELDS, AsciiAsync
from protocols.vn100.framer import AsciiFrame, BinaryFrame

__all__ = ["Shape", "SHAPES", "F32_SPECIALS"]

# float32 bit patterns at the edges of what a decoder and the firmware's __fixsfsi meet
F32_SPECIALS = (
    0x7FC00000, 0xFFC00000, 0x7F800001, 0x7FBFFFFF,  # quiet and signalling NaNs
    0x7F800000, 0xFF800000,  # +-inf
    0x00000001, 0x807FFFFF, 0x00400000,  # subnormals
    0x00800000, 0x7F7FFFFF, 0xFF7FFFFF,  # smallest normal, largest finite
    0x00000000, 0x80000000,  # +-0
    0x4F000000, 0xCF000000, 0x4EFFFFFF,  # 2**31, -2**31, just under
    0x47000000, 0xC7000000, 0x46FFFE00,  # 32768, -32768, 32767
    0x3F800000, 0xBF800000, 0x3C23D70A,  # 1, -1, 0.01
)
F64_SPECIALS = (0x7FF8000000000000, 0x7FF0000000000000, 0xFFF0000000000000, 1, 0,
                0x8000000000000000, 0x7FEFFFFFFFFFFFFF, 0x3FF0000000000000)
_KNOWN_MASKS: dict[int, int] = {}
for _f in BINARY_FIELDS:
    _KNOWN_MASKS[_f.group] = _KNOWN_MASKS.get(_f.group, 0) | _f.mask
_FIELDS = {(f.group, f.mask): f for f in BINARY_FIELDS}
_FIRMWARE_LAYOUT = (0x01, (0x0128,))  # YawPitchRoll | AngularRate | Accel (the flight's)


@dataclass(frozen=True)
class Shape:
    """How to build a target's structured input and judge what it did (module docstring)."""

    make: Callable[[random.Random], bytes]
    checksum_ok: Callable[[bytes, Any], bool] | None
    decoded: Callable[[Any], bool]


# ---------------------------------------------------------------------------- field values

# Drawn with `rng.random()` indexing, not `choice`: input making is most of a VN-100 target's
# fuzzing time (the log values' note above).
_F32_SPECIAL_BYTES = tuple(bits.to_bytes(4, "little") for bits in F32_SPECIALS)
_PACK_F32 = struct.Struct("<f").pack


def _f32(rng: random.Random) -> bytes:
    r = rng.random()
    if r < 0.35:
        return _F32_SPECIAL_BYTES[int(r / 0.35 * len(_F32_SPECIAL_BYTES))]
    if r < 0.5:
        return rng.getrandbits(32).to_bytes(4, "little")
    # a plausible measurement, or a large one
    return _PACK_F32((rng.random() * 800.0 - 400.0) * (1e6 if r > 0.95 else 1.0))


def _uint(rng: random.Random, bits: int) -> int:
    top = (1 << bits) - 1
    pick = int(rng.random() * 8)
    if pick >= 6:
        return rng.getrandbits(bits)
    return (0, 1, top, top >> 1, (top >> 1) + 1, 0x1A1A1A1A1A1A1A1A & top)[pick]


def _element(rng: random.Random, element: str) -> bytes:
    if element == "f32":
        return _f32(rng)
    if element == "f64":
        if rng.random() < 0.5:
            return rng.choice(F64_SPECIALS).to_bytes(8, "little")
        return struct.pack("<d", rng.uniform(-1e3, 1e3))
    size = {"u16": 2, "u32": 4, "u64": 8}[element]
    return _uint(rng, 8 * size).to_bytes(size, "little")


def _subset(rng: random.Random, mask: int) -> int:
    """A non-empty random subset of the bits of `mask`, usually small."""
    bits = [1 << b for b in range(16) if mask >> b & 1]
    chosen = rng.sample(bits, min(len(bits), rng.choice((1, 1, 2, 3, 4, len(bits)))))
    return sum(chosen)


# ---------------------------------------------------------------------------- VN-100 binary

def vn100_binary(rng: random.Random) -> bytes:
    """One binary packet: a header (known, the flight's, or any groups and masks), its fields
    filled from `_element`, sometimes the payload cut or padded, then the CRC recomputed."""
    r = rng.random()
    if r < 0.25:
        groups, masks = _FIRMWARE_LAYOUT
    elif r < 0.85:
        chosen = [g for g in sorted(_KNOWN_MASKS) if rng.random() < 0.5] or [0x01]
        groups, masks = sum(chosen), tuple(_subset(rng, _KNOWN_MASKS[g]) for g in chosen)
    else:  # any groups byte, any masks: unknown groups and field bits, empty masks
        groups = rng.randrange(256)
        masks = tuple(rng.choice((0, 0xFFFF, rng.getrandbits(16), 1 << rng.randrange(16)))
                      for _ in range(groups.bit_count()))
    payload = bytearray()
    for group, mask in zip([1 << b for b in range(8) if groups >> b & 1], masks, strict=False):
        for bit in range(16):
            field = _FIELDS.get((group, 1 << bit)) if mask >> bit & 1 else None
            if field is not None:
                for _ in range(field.count):
                    payload += _element(rng, field.element)
    if rng.random() < 0.1:  # a length the header does not announce
        if payload and rng.random() < 0.5:
            del payload[rng.randrange(len(payload)):]
        else:
            payload += rng.randbytes(rng.randint(1, 8))
    body = bytes([groups]) + b"".join(m.to_bytes(2, "little") for m in masks) + payload
    return b"\xfa" + body + crc16_xmodem(body).to_bytes(2, "big")


def _binary_crc_ok(data: bytes, result: Any) -> bool:
    return len(data) >= 4 and data[0] == 0xFA and crc16_xmodem(data[1:]) == 0


# ---------------------------------------------------------------------------- VN-100 ASCII

_NUMBER_TEXTS = ("", "+", "-", ".", "+.", "1.", ".5", "-0", "+000.000", "1e5", "-1E-7",
                 "1e400", "nan", "inf", "-inf", "0x1F", "1.2.3", "12a", " 1", "9" * 40,
                 "1" + "0" * 300, "+100.949", "-00.000551")


def _number(rng: random.Random, clean: bool = False) -> str:
    if clean or rng.random() < 0.7:
        return rng.choice(("%+08.3f", "%+010.6f", "%g", "%.0f", "%d")) % (
            rng.uniform(-999.0, 999.0) if rng.random() < 0.9 else rng.uniform(-1e9, 1e9))
    return rng.choice(_NUMBER_TEXTS)


_ASYNC_KINDS = tuple(sorted(ASYNC_MESSAGES))


def _hex(rng: random.Random, value: int) -> str:
    text = rng.choice(("%X", "%04X", "%x", "%02X")) % value
    return text if rng.random() < 0.95 else text + "G"


def _register_values(rng: random.Random, register: int) -> list[str]:
    if register == 5:
        values = [str(rng.choice(BAUD_RATES + (0, 115201, 10**12)))]
    elif register == 6:
        values = [str(rng.choice([int(a) for a in AsciiAsync] + [3, 99, 256]))]
    elif register == 7:
        values = [str(rng.choice((1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200, 0, 3, 800)))]
    elif 75 <= register <= 77:
        groups = rng.choice((0, 1, 0x14, 0x7F, 0x80, rng.randrange(256)))
        count = groups.bit_count() + rng.choice((0, 0, 0, -1, 1))
        values = [str(rng.randint(0, 4)), str(rng.choice((1, 4, 800, 0, 65535, 65536))),
                  _hex(rng, groups)] + [_hex(rng, rng.choice((1, 0x28, 0xFFFF, 0, 0x10000)))
                                        for _ in range(max(count, 0))]
        return values
    else:
        return [_number(rng) for _ in range(rng.randint(0, 4))]
    if rng.random() < 0.3:
        values.append(str(rng.choice((1, 2, 3, 0))))  # the optional serial port
    return values


def _fields(rng: random.Random) -> list[str]:
    r = rng.random()
    if r < 0.45:
        kind = rng.choice(_ASYNC_KINDS)
        clean = rng.random() < 0.5  # every value a number the sensor could print
        count = ASYNC_MESSAGES[kind].count + (0 if clean else rng.choice((0, 0, -1, 1, 2, -12)))
        fields = [kind] + [_number(rng, clean) for _ in range(max(count, 0))]
        if rng.random() < 0.1:
            fields.append("T0000000543")  # a newer firmware's trailing field
        return fields
    if r < 0.85:
        kind = rng.choice(("VNRRG", "VNWRG", "VNWRG", "VNRRG"))
        register = rng.choice((rng.randrange(256), 5, 6, 7, 75, 76, 77, 0, 1, 35))
        text = rng.choice(("%02d", "%d", "%03d")) % register if rng.random() < 0.95 else "A1"
        return [kind, text] + _register_values(rng, register)
    if r < 0.93:
        return ["VNERR"] + [_hex(rng, rng.choice((1, 2, 12, 0x12, 255, 0, 256)))
                            for _ in range(rng.choice((1, 1, 1, 0, 2)))]
    kind = rng.choice(("VNWNV", "VNASY", "VNRFS", "VNRST", "VNTAR", "VNXYZ", "GPGGA", "vnymr", "VN"))
    return [kind] + [_number(rng) for _ in range(rng.randint(0, 2))]


def vn100_ascii(rng: random.Random) -> bytes:
    """One sentence: typed fields (module docstring) and a checksum computed over them."""
    body = ",".join(_fields(rng)).encode("latin-1")
    if rng.random() < 0.03:
        body = bytearray(body)
        body[rng.randrange(len(body))] = rng.choice((0x00, 0x24, 0x2A, 0x7F, 0xFA))
        body = bytes(body)
    r = rng.random()
    if r < 0.6:
        check = b"%02X" % xor8(body)
    elif r < 0.7:
        check = b"%02x" % xor8(body)
    elif r < 0.85:
        check = (b"%04X" if r < 0.8 else b"%04x") % crc16_xmodem(body)
    elif r < 0.95:
        check = b"XX"
    else:
        check = b"%02X" % (xor8(body) ^ 0x01)
    end = rng.choice((b"\r\n",) * 8 + (b"", b"\n"))
    return b"$" + body + b"*" + check + end


def _ascii_checksum_ok(data: bytes, result: Any) -> bool:
    line = data[:-2] if data.endswith(b"\r\n") else data
    if not line.startswith(b"$"):
        return False
    for width, compute in ((2, xor8), (4, crc16_xmodem)):
        if len(line) > width + 1 and line[-width - 1] == 0x2A:
            text, body = line[-width:], line[1:-width - 1]
            if text == b"XX":
                return True
            try:
                return int(text, 16) == compute(body)
            except ValueError:
                return False
    return False


def vn100_stream(rng: random.Random) -> bytes:
    """A byte stream as a VN-100 line carries it: packets and sentences, garbage between."""
    out = bytearray()
    for _ in range(rng.randint(1, 5)):
        if rng.random() < 0.3:
            out += rng.randbytes(rng.randint(0, 12))
        out += vn100_binary(rng) if rng.random() < 0.5 else vn100_ascii(rng)
    return bytes(out)


def _frames(result: Any) -> int:
    if not isinstance(result, list):
        return 0
    return sum(1 for item in result if not isinstance(item, BadData))


def _vn100_framed(data: bytes, result: Any) -> bool:
    return any(isinstance(item, BinaryFrame | AsciiFrame) for item in result or ())


# ---------------------------------------------------------------------------- the log

_LOG_STRUCT = struct.Struct("<" + "".join(
    {"u8": "B", "s8": "b", "u16": "H", "s16": "h", "u32": "I", "s32": "i"}[f.ctype]
    for f in DEFAULT_LAYOUT))


# Input making is most of a log target's fuzzing time, so the value draws index with
# `rng.random()` (one C call) rather than `choice` and `randint` (several Python frames each).
_LOG_EDGES = {ctype: (lo, hi, 0, -1 if lo else 1, 0x1A, 0x1A1A & hi)
              for ctype, (_, lo, hi) in CTYPES.items()}
_LOG_CTYPES = tuple(f.ctype for f in DEFAULT_LAYOUT)


def _log_value(rng: random.Random, ctype: str) -> int:
    """An edge of the ctype's range (six in seven), or any value in it."""
    edges = _LOG_EDGES[ctype]
    pick = int(rng.random() * 7)
    if pick < 6:
        return edges[pick]
    return edges[0] + int(rng.random() * (edges[1] - edges[0] + 1))


def log_binary_record(rng: random.Random) -> bytes:
    """One binary record of the default layout: values at their ctype's edges, LEN as the
    layout says (or not), the CRC recomputed."""
    payload = bytearray(_LOG_STRUCT.pack(*(_log_value(rng, c) for c in _LOG_CTYPES)))
    if rng.random() < 0.05:
        payload = payload[:rng.randrange(len(payload))] if rng.random() < 0.5 \
            else payload + rng.randbytes(2)
    size = len(payload) if rng.random() < 0.95 else rng.randrange(256)
    body = bytes([size & 0xFF]) + payload
    return b"\xa5\x5a" + body + crc16_xmodem(body).to_bytes(2, "big")


def _log_crc_ok(data: bytes, result: Any) -> bool:
    return len(data) >= 5 and data[:2] == b"\xa5\x5a" and \
        crc16_xmodem(data[2:-2]) == int.from_bytes(data[-2:], "big")


def log_text_record(rng: random.Random) -> bytes:
    parts = []
    for ctype in _LOG_CTYPES:
        text = str(_log_value(rng, ctype))
        r = rng.random()
        if r < 0.03:
            text = "0" + text
        elif r < 0.05:
            text = rng.choice(("", "-0", "+1", "1 ", "x", "99999999999", "-"))
        parts.append(text)
    if rng.random() < 0.05:
        parts = parts[:-1] if rng.random() < 0.5 else parts + ["0"]
    return ",".join(parts).encode("ascii") + rng.choice((b"\r\n",) * 9 + (b"",))


def _records(rng: random.Random, one: Callable[[random.Random], bytes]) -> bytes:
    out = bytearray()
    for _ in range(rng.randint(1, 6)):
        if rng.random() < 0.2:
            out += rng.randbytes(rng.randint(1, 6))
        out += one(rng)
    return bytes(out)


def log_card(rng: random.Random) -> bytes:
    if rng.random() < 0.5:  # the card target reads 0x01 first as "binary form"
        return b"\x01" + _records(rng, log_binary_record)
    return b"\x02" + _records(rng, log_text_record)


def log_header(rng: random.Random) -> bytes:
    """A #KLOG1 header: the default layout, or fields drawn with bad ctypes, names, units."""
    if rng.random() < 0.4:
        return format_header(DEFAULT_LAYOUT, rng.choice(("bin", "text")))
    specs = ["seq:u16:1"] if rng.random() < 0.9 else []
    for i in range(rng.choice((1, 3, 10, 60, 130))):
        name = rng.choice((f"f{i}", "seq", "", "a b", "x,y", "é"))
        ctype = rng.choice(tuple(CTYPES) + ("u64", "f32", ""))
        unit = rng.choice(("1", "ms", "", "m:s"))
        specs.append(f"{name}:{ctype}:{unit}" if rng.random() < 0.97 else f"{name}:{ctype}")
    form = rng.choice(("bin", "text", "csv", ""))
    return ("#KLOG1," + form + "," + ",".join(specs)).encode("utf-8") + b"\r\n"


def _is_records(result: Any) -> bool:
    return any(isinstance(item, LogRecord) for item in result or ())


# ---------------------------------------------------------------------------- the others

def openlog_config(rng: random.Random) -> bytes:
    """CONFIG.TXT: nine fields at and past every validation edge, then the name line."""
    edges = ("", "0", "1", "2", "3", "4", "26", "127", "128", "254", "255", "256", "300",
             "9600", "115200", "1000000", "1000001", "99999999", "0000000001")
    fields = [rng.choice(edges) for _ in range(rng.choice((9, 9, 9, 4, 1, 12)))]
    line = ",".join(fields)
    if rng.random() < 0.1:
        line += rng.choice(("x", " ", "\x00", "\r"))
    return (line + "\r\nbaud,escape,esc#,mode,verb,echo,ignoreRX,maxFilesize,maxFilenum").encode()


def openlog_escape(rng: random.Random) -> bytes:
    """The escape target's input: the count first, then a stream with runs of 0x1A."""
    out = bytearray([rng.choice((0, 1, 2, 3, 3, 3, 5, 254, 255))])
    for _ in range(rng.randint(1, 10)):
        out += b"\x1a" * rng.randint(0, 6) if rng.random() < 0.6 else rng.randbytes(rng.randint(1, 7))
    return bytes(out)


def pctx_report(rng: random.Random) -> bytes:
    counts = bytes(rng.choice((0, 1, 36, 84, 120, 144, 204, 240, 255, rng.randrange(256)))
                   for _ in range(9))
    report = counts + bytes(rng.choice((0, 0, 0, 255)) for _ in range(7))
    return report if rng.random() < 0.9 else report[:rng.randrange(20)] + rng.randbytes(2)


def pctx_stream(rng: random.Random) -> bytes:
    out = bytearray()
    for _ in range(rng.randint(1, 5)):
        if rng.random() < 0.2:
            out += rng.randbytes(rng.randint(1, 5))
        report = pctx_report(rng)[:16].ljust(16, b"\x00")
        check = xor8(report) if rng.random() < 0.9 else rng.randrange(256)
        out += b"\xa5\x5a" + report + bytes([check])
    return bytes(out)


def _pctx_reports(data: bytes, result: Any) -> bool:
    return any(isinstance(item, bytes) for item in result or ())


_US = 10  # protocols.ppm.edges_from_bytes counts intervals in 100 ns


def _interval(units: int) -> bytes:
    return min(max(units, 0), 0x7FFF).to_bytes(2, "big")


# A train is a few hundred intervals; building each from its width with `_interval` and
# `randint` was four fifths of a PPM target's fuzzing time, so the common ones are looked up.
_SEPARATOR = _interval(300 * _US)
_PULSE = tuple(_SEPARATOR + _interval((width - 300) * _US) for width in range(3001))
_PPM_WIDTHS = (700, 701, 750, 751, 900, 901, 1000, 1500, 2000, 2199, 2200, 2249, 2250, 2299, 2300)
_PPM_COUNTS = (7, 7, 7, 4, 5, 6, 8, 12, 13, 18, 19, 1, 0)


def ppm_train(rng: random.Random) -> bytes:
    """PPM frames as `protocols.ppm.edges_from_bytes` reads them: a separator and a channel's
    high time per channel, a sync gap; channel counts, widths and gaps at the three decoders'
    edges (700/750/900 us, 2200/2250/2300 us, 2700/3000 us sync), and glitches (a lost edge,
    time stepping back, a zero-width pulse, a runt)."""
    out = bytearray()
    random_ = rng.random
    pulse = _PULSE
    steady = rng.choice(_PPM_COUNTS) if random_() < 0.7 else -1  # one count throughout
    # enough frames now and then for Betaflight's count lock (27 frames of one count)
    long_train = steady >= 0 and random_() < 0.4
    edge_share = 0.03 if steady >= 0 else 0.5
    for _ in range(30 if long_train else rng.choice((2, 3, 5, 8))):
        channels = steady if steady >= 0 else rng.choice(_PPM_COUNTS)
        for _c in range(channels):
            if random_() < edge_share:
                out += pulse[_PPM_WIDTHS[int(random_() * len(_PPM_WIDTHS))]]
            else:
                out += pulse[800 + int(random_() * 1301)]  # 800..2100 us
        clean_gap = steady >= 0 and random_() < 0.95
        gap = rng.choice((3001, 5000, 6000) if clean_gap else (2700, 2701, 3000, 2699, 5000))
        out += pulse[gap] if gap < len(pulse) else _SEPARATOR + _interval((gap - 300) * _US)
        r = random_() * (8 if steady >= 0 else 1)  # a steady train is mostly clean
        if r < 0.08:
            out += (0x8000 | rng.randrange(0x7FFF)).to_bytes(2, "big")  # a lost edge
        elif r < 0.12:
            out += b"\xff\xff"  # time steps back
        elif r < 0.16:
            out += _interval(0) + _interval(0)  # a zero-width pulse
        elif r < 0.2:
            out += _interval(rng.randint(1, 50)) + _interval(rng.randint(1, 50))  # a runt
    return bytes(out)


def _ppm_frames(result: Any) -> bool:
    return any(isinstance(item, PpmFrame) for item in result or ())


def _card_records(result: Any) -> bool:
    return result is not None and len(result.records) > 0


def _returned(result: Any) -> bool:
    return result is not None


SHAPES: dict[str, Shape] = {
    "vn100.parse_binary": Shape(vn100_binary, _binary_crc_ok, _returned),
    "vn100.layout_of": Shape(vn100_binary, None, _returned),
    "vn100.parse_ascii": Shape(vn100_ascii, _ascii_checksum_ok, _returned),
    "vn100.open_sentence": Shape(vn100_ascii, _ascii_checksum_ok, _returned),
    "vn100.parse_reply": Shape(vn100_ascii, _ascii_checksum_ok, _returned),
    "vn100.framer": Shape(vn100_stream, _vn100_framed, lambda result: _frames(result) > 0),
    "logrecord.decode_binary": Shape(log_binary_record, _log_crc_ok, _returned),
    "logrecord.framer_bin": Shape(lambda rng: _records(rng, log_binary_record),
                                  lambda data, result: _is_records(result), _is_records),
    "logrecord.decode_text": Shape(log_text_record, None, _returned),
    "logrecord.framer_text": Shape(lambda rng: _records(rng, log_text_record), None,
                                   _is_records),
    "logrecord.card": Shape(log_card, lambda data, result: _card_records(result),
                            _card_records),
    "logrecord.header": Shape(log_header, None, _returned),
    "openlog.config": Shape(openlog_config, None, _returned),
    "openlog.escape": Shape(openlog_escape, None, lambda result: any(result or ())),
    "pctx.decode_report": Shape(pctx_report, None, _returned),
    "pctx.report_waveform": Shape(pctx_report, None, _returned),
    "pctx.stream": Shape(pctx_stream, _pctx_reports, lambda result: _frames(result) > 0),
    "ppm.ardupilot": Shape(ppm_train, None, _ppm_frames),
    "ppm.betaflight": Shape(ppm_train, None, _ppm_frames),
    "ppm.multiwii": Shape(ppm_train, None, _ppm_frames),
}
