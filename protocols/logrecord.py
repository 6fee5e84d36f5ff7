"""The KayLion flight firmware's log record format (what it sends to the OpenLog, byte-exact).

This module is the spec; the firmware model emits exactly these bytes.

Layout: a tuple of `LogField(name, ctype, unit)`, ctype one of u8 s8 u16 s16 u32 s32. The
first field is always `seq` (u16, unit "1"), a record counter that wraps at 65536.
`DEFAULT_LAYOUT` is seq:u16:1, t_ms:u32:ms, roll:s16:cdeg, pitch:s16:cdeg, yaw:s16:cdeg,
p:s16:mrad/s, q:s16:mrad/s, r:s16:mrad/s, thr:u16:us, ail:u16:us, ele:u16:us, rud:u16:us,
u_roll:s16:1, u_pitch:s16:1, u_yaw:s16:1, m1:u8:1, m2:u8:1, m3:u8:1, m4:u8:1, flags:u8:1.

Header line (both forms), ASCII, once at the start of each flight's log:
    #KLOG1,<form>,<name>:<ctype>:<unit>,<name>:<ctype>:<unit>,...\\r\\n     form: text | bin
Text record: the values in decimal (no leading zeros, '-' for negatives, no '+'),
comma-separated in layout order, then \\r\\n.
Binary record: 0xA5 0x5A, LEN (u8, number of payload bytes), payload = every field in layout
order little-endian (seq first), then CRC-16/XMODEM (`protocols.crc`) over LEN and the
payload, sent MSB first.

Names and units may not contain ',', ':' or whitespace (they would break the header); a
binary payload is at most 255 bytes.

Card decoding (`decode_card`): files in name order; a file containing a header line (at its
start or at a line start, after text the firmware printed first) begins a new flight, and the
bytes before that header are skipped and reported; a file without a header continues the
previous file's stream (OpenLog ROTATE splits a stream mid-record). A header in the middle of a
stream (CPU reset without an OpenLog reset) is not recognised: its bytes are reported skipped.
"""

import functools
import struct
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import construct as cs

from protocols.crc import crc16_xmodem
from protocols.errors import BuildError, ChecksumError, FrameLengthError, ProtocolError
from protocols.stream import BadData

MAGIC = b"#KLOG1"
SYNC = b"\xa5\x5a"
EOL = b"\r\n"
FORMS = ("text", "bin")
MAX_HEADER_BYTES = 4096

# ctype -> (construct little-endian type, min, max)
CTYPES: dict[str, tuple[cs.Construct, int, int]] = {
    "u8": (cs.Int8ul, 0, 0xFF),
    "s8": (cs.Int8sl, -0x80, 0x7F),
    "u16": (cs.Int16ul, 0, 0xFFFF),
    "s16": (cs.Int16sl, -0x8000, 0x7FFF),
    "u32": (cs.Int32ul, 0, 0xFFFF_FFFF),
    "s32": (cs.Int32sl, -0x8000_0000, 0x7FFF_FFFF),
}
_SIZES = {"u8": 1, "s8": 1, "u16": 2, "s16": 2, "u32": 4, "s32": 4}
_FORBIDDEN = set(",: \t\r\n")


class LogHeaderError(ProtocolError):
    """A #KLOG1 header line is malformed."""


@dataclass(frozen=True, slots=True)
class LogField:
    name: str
    ctype: str  # u8 s8 u16 s16 u32 s32
    unit: str


Layout = tuple[LogField, ...]

DEFAULT_LAYOUT: Layout = tuple(
    LogField(*spec.split(":"))
    for spec in (
        "seq:u16:1 t_ms:u32:ms roll:s16:cdeg pitch:s16:cdeg yaw:s16:cdeg p:s16:mrad/s "
        "q:s16:mrad/s r:s16:mrad/s thr:u16:us ail:u16:us ele:u16:us rud:u16:us u_roll:s16:1 "
        "u_pitch:s16:1 u_yaw:s16:1 m1:u8:1 m2:u8:1 m3:u8:1 m4:u8:1 flags:u8:1"
    ).split()
)


# Layouts check_layout has passed, by value and by identity: a record decode checks its layout
# every call, and the checks cost 100 us against a few for the decode itself. Hashing a layout
# costs 15 us, so check_layout returns the one tuple it keeps for each layout, and the layout a
# caller (a framer) passes again is known by its id.
_VALID_LAYOUTS: dict[Layout, Layout] = {}
_VALID_BY_ID: dict[int, Layout] = {}


def check_layout(layout: Sequence[LogField], error: type[ProtocolError] = BuildError) -> Layout:
    """Validate a layout (raising `error`) and return it as a tuple."""
    layout = tuple(layout)
    if _VALID_BY_ID.get(id(layout)) is layout:
        return layout
    try:
        known = _VALID_LAYOUTS.get(layout)
        if known is not None:
            return known
    except TypeError:  # an unhashable entry: not a LogField, the checks below say so
        pass
    if not layout or layout[0] != LogField("seq", "u16", "1"):
        raise error("a layout starts with seq:u16:1")
    names: set[str] = set()
    for f in layout:
        if not isinstance(f, LogField):
            raise error(f"layout entries must be LogField, got {f!r}")
        if f.ctype not in CTYPES:
            raise error(f"field {f.name!r}: unknown ctype {f.ctype!r}")
        for what, text in (("name", f.name), ("unit", f.unit)):
            if (
                not isinstance(text, str)
                or not text
                or _FORBIDDEN & set(text)
                or not text.isascii()
            ):
                raise error(f"field {f.name!r}: bad {what} {text!r}")
        if f.name in names:
            raise error(f"duplicate field name {f.name!r}")
        names.add(f.name)
    if payload_size(layout) > 0xFF:
        raise error(f"payload of {payload_size(layout)} bytes does not fit the u8 LEN")
    if len(_VALID_LAYOUTS) < 256:
        _VALID_LAYOUTS[layout] = layout
        _VALID_BY_ID[id(layout)] = layout  # held here, so its id is not reused
    return layout


def payload_size(layout: Sequence[LogField]) -> int:
    """Binary payload bytes (the LEN value) for a layout."""
    return sum(_SIZES[f.ctype] for f in layout)


def binary_record_size(layout: Sequence[LogField]) -> int:
    """Whole binary record: sync 2 + LEN 1 + payload + CRC 2."""
    return 5 + payload_size(layout)


def format_header(layout: Sequence[LogField], form: str) -> bytes:
    """The #KLOG1 header line, \\r\\n included."""
    layout = check_layout(layout)
    if form not in FORMS:
        raise BuildError(f"form must be 'text' or 'bin', got {form!r}")
    specs = ",".join(f"{f.name}:{f.ctype}:{f.unit}" for f in layout)
    return f"{MAGIC.decode()},{form},{specs}".encode("ascii") + EOL


def parse_header(line: bytes) -> tuple[str, Layout]:
    """(form, layout) from a header line, with or without its \\r\\n. LogHeaderError if bad."""
    if not isinstance(line, bytes | bytearray):
        raise LogHeaderError("header must be bytes")
    line = bytes(line)
    if line.endswith(EOL):
        line = line[:-2]
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError as err:
        raise LogHeaderError("header is not ASCII") from err
    parts = text.split(",")
    if len(parts) < 3 or parts[0] != MAGIC.decode():
        raise LogHeaderError(f"not a {MAGIC.decode()} header: {text[:40]!r}")
    form = parts[1]
    if form not in FORMS:
        raise LogHeaderError(f"unknown form {form!r}")
    fields = []
    for spec in parts[2:]:
        pieces = spec.split(":")
        if len(pieces) != 3:
            raise LogHeaderError(f"field spec {spec!r} is not name:ctype:unit")
        fields.append(LogField(*pieces))
    return form, check_layout(fields, LogHeaderError)


def _values(layout: Layout, values: Sequence[int] | Mapping[str, int]) -> tuple[int, ...]:
    if isinstance(values, Mapping):
        missing = [f.name for f in layout if f.name not in values]
        extra = set(values) - {f.name for f in layout}
        if missing or extra:
            raise BuildError(f"values missing {missing} / unknown {sorted(extra)}")
        values = [values[f.name] for f in layout]
    if len(values) != len(layout):
        raise BuildError(f"layout has {len(layout)} fields, got {len(values)} values")
    out = []
    for f, v in zip(layout, values, strict=True):
        if isinstance(v, bool) or not isinstance(v, int):
            raise BuildError(f"{f.name} must be an int, got {v!r}")
        _, lo, hi = CTYPES[f.ctype]
        if not lo <= v <= hi:
            raise BuildError(f"{f.name}={v} outside {f.ctype} range {lo}..{hi}")
        out.append(v)
    return tuple(out)


def encode_text(layout: Sequence[LogField], values: Sequence[int] | Mapping[str, int]) -> bytes:
    """One text record: decimal values, comma-separated, \\r\\n."""
    layout = check_layout(layout)
    return ",".join(str(v) for v in _values(layout, values)).encode("ascii") + EOL


@functools.lru_cache(maxsize=64)
def record_struct(layout: Layout) -> cs.Construct:
    """The construct Struct of one binary record for `layout` (cached per layout)."""
    payload = cs.Struct(*(f.name / CTYPES[f.ctype][0] for f in layout))
    return cs.Struct(
        "sync" / cs.Const(SYNC),
        "body"
        / cs.RawCopy(
            cs.Struct(
                "len" / cs.Const(payload_size(layout), cs.Int8ub),  # payload bytes
                "payload" / payload,
            )
        ),
        "crc"
        / cs.Checksum(cs.Int16ub, crc16_xmodem, cs.this.body.data),  # CRC-16/XMODEM, MSB first
    )


def encode_binary(layout: Sequence[LogField], values: Sequence[int] | Mapping[str, int]) -> bytes:
    """One binary record (sync, LEN, little-endian payload, CRC MSB first)."""
    layout = check_layout(layout)
    vals = _values(layout, values)
    payload = {f.name: v for f, v in zip(layout, vals, strict=True)}
    return record_struct(layout).build({"body": {"value": {"payload": payload}}})


def decode_binary(layout: Sequence[LogField], record: bytes) -> tuple[int, ...]:
    """Values of one complete binary record; FrameLengthError / ChecksumError / ProtocolError."""
    layout = check_layout(layout, ProtocolError)
    payload = _payload_struct(layout)
    size = 5 + payload.size
    if len(record) != size:
        raise FrameLengthError(f"binary record is {size} bytes, got {len(record)}")
    if record[:2] != SYNC:
        raise ProtocolError("binary record does not start with A5 5A")
    if record[2] != payload.size:
        raise FrameLengthError(f"LEN {record[2]} != layout payload {payload.size}")
    if crc16_xmodem(record[2:-2]) != int.from_bytes(record[-2:], "big"):  # CRC MSB first
        raise ChecksumError("log record CRC mismatch")
    return payload.unpack_from(record, 3)


_STRUCT_BY_ID: dict[int, struct.Struct] = {}  # of the layouts _VALID_BY_ID holds


def _payload_struct(layout: Layout) -> struct.Struct:
    """The payload as one `struct.Struct`: the decoder's path, some 20 times faster than
    `record_struct`, which stays the encoder; tests/protocols/test_logrecord.py holds the two
    to each other. Found by the layout's id when check_layout holds it (hashing it would cost
    more than the decode)."""
    known = _STRUCT_BY_ID.get(id(layout))
    if known is not None and _VALID_BY_ID.get(id(layout)) is layout:
        return known
    codes = {"u8": "B", "s8": "b", "u16": "H", "s16": "h", "u32": "I", "s32": "i"}
    made = struct.Struct("<" + "".join(codes[f.ctype] for f in layout))
    if _VALID_BY_ID.get(id(layout)) is layout:
        _STRUCT_BY_ID[id(layout)] = made
    return made


def decode_text(layout: Sequence[LogField], line: bytes) -> tuple[int, ...]:
    """Values of one text record (with or without \\r\\n); ProtocolError if malformed."""
    layout = check_layout(layout, ProtocolError)
    if line.endswith(EOL):
        line = line[:-2]
    parts = line.split(b",")
    if len(parts) != len(layout):
        raise FrameLengthError(f"{len(parts)} values for a {len(layout)}-field layout")
    out = []
    for f, part in zip(layout, parts, strict=True):
        digits = part[1:] if part.startswith(b"-") else part
        if not digits or not digits.isdigit() or not digits.isascii():
            raise ProtocolError(f"{f.name}: {part[:12]!r} is not a decimal integer")
        if len(digits) > 1 and digits.startswith(b"0") or part == b"-0":
            raise ProtocolError(f"{f.name}: {part!r} has a leading zero")
        value = int(part)
        _, lo, hi = CTYPES[f.ctype]
        if not lo <= value <= hi:
            raise ProtocolError(f"{f.name}={value} outside {f.ctype}")
        out.append(value)
    return tuple(out)


@dataclass(frozen=True, slots=True)
class LogRecord:
    """A decoded record; `offset` is the stream offset of its first byte."""

    values: tuple[int, ...]
    offset: int
    raw: bytes

    @property
    def seq(self) -> int:
        return self.values[0]


class LogRecordFramer:
    """Sans-IO framer for one flight's stream of records (after its header).

    `feed(data)` yields LogRecord or BadData; every byte fed ends up in exactly one of them (or
    stays buffered until `flush()`). Counters: records, crc_failures, bytes_skipped, truncated.
    Binary: after a bad LEN or CRC the search resumes one byte after the failed sync (STYLE.md).
    Text: a line that does not parse is one BadData (line and its \\r\\n); a line longer than
    any valid record is dropped as soon as it is too long.
    """

    def __init__(self, layout: Sequence[LogField], form: str) -> None:
        if form not in FORMS:
            raise BuildError(f"form must be 'text' or 'bin', got {form!r}")
        self.layout = check_layout(layout)
        self.form = form
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._size = binary_record_size(self.layout)
        self._max_line = 2 + sum(
            max(len(str(CTYPES[f.ctype][1])), len(str(CTYPES[f.ctype][2]))) + 1 for f in self.layout
        )
        self.records = 0
        self.crc_failures = 0
        self.bytes_skipped = 0
        self.truncated = 0

    @property
    def offset(self) -> int:
        """Stream offset of the next byte to be fed."""
        return self._offset + len(self._buf)

    @property
    def consumed(self) -> int:
        """Stream offset of the first byte still buffered (all before it were yielded)."""
        return self._offset

    def _take(self, n: int) -> tuple[bytes, int]:
        raw = bytes(self._buf[:n])
        offset = self._offset
        del self._buf[:n]
        self._offset += n
        return raw, offset

    def _skip(self, n: int, reason: str) -> BadData:
        raw, _ = self._take(n)
        self.bytes_skipped += n
        return BadData(raw, reason)

    def feed(self, data: bytes) -> Iterator[LogRecord | BadData]:
        self._buf += data
        yield from (self._feed_bin() if self.form == "bin" else self._feed_text())

    def _feed_bin(self) -> Iterator[LogRecord | BadData]:
        buf = self._buf
        while buf:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1] == SYNC[0] else 0
                if len(buf) > keep:
                    yield self._skip(len(buf) - keep, "no sync")
                return
            if i > 0:
                yield self._skip(i, "no sync")
                continue
            if len(buf) < 3:
                return
            if buf[2] != self._size - 5:
                yield self._skip(1, "LEN does not match the layout")
                continue
            if len(buf) < self._size:
                return
            candidate = bytes(buf[: self._size])
            if crc16_xmodem(candidate[2:-2]) != int.from_bytes(candidate[-2:], "big"):
                self.crc_failures += 1
                yield self._skip(1, "CRC mismatch")
                continue
            raw, offset = self._take(self._size)
            self.records += 1
            yield LogRecord(decode_binary(self.layout, raw), offset, raw)

    def _feed_text(self) -> Iterator[LogRecord | BadData]:
        buf = self._buf
        while buf:
            i = buf.find(EOL)
            if i < 0:
                if len(buf) > self._max_line:
                    cut = len(buf) - 1 if buf[-1] == EOL[0] else len(buf)
                    yield self._skip(cut, "line too long")
                return
            raw, offset = self._take(i + 2)
            try:
                values = decode_text(self.layout, raw)
            except ProtocolError as err:
                self.bytes_skipped += len(raw)
                yield BadData(raw, f"bad text record: {err}")
                continue
            self.records += 1
            yield LogRecord(values, offset, raw)

    def flush(self) -> Iterator[BadData]:
        """End of stream: whatever is buffered is a truncated record (or garbage)."""
        if self._buf:
            starts_like_record = (
                self._buf[:2] == SYNC[: len(self._buf[:2])] if self.form == "bin" else True
            )
            if starts_like_record:
                self.truncated += 1
            reason = "truncated record" if starts_like_record else "no sync"
            yield self._skip(len(self._buf), reason)


@dataclass(frozen=True, slots=True)
class CardRecord:
    """A record on the card: its flight (1-based), the file and byte offset where it starts."""

    flight: int
    file: str
    offset: int
    values: tuple[int, ...]

    @property
    def seq(self) -> int:
        return self.values[0]


@dataclass(frozen=True, slots=True)
class CardSkip:
    """Bytes that are not records: flight 0 means before any header on the card."""

    flight: int
    file: str
    offset: int
    raw: bytes
    reason: str


@dataclass(frozen=True, slots=True)
class FlightStats:
    flight: int
    file: str  # the file holding the header
    form: str
    layout: Layout
    records: int
    seq_gaps: int  # places where seq did not advance by exactly 1 (mod 65536)
    missing_records: int  # records those gaps imply were lost (repeats count 0)
    seq_repeats: int  # records with the same seq as the one before
    crc_failures: int
    bytes_skipped: int  # including bytes before the header
    truncated_tail: bool  # the flight's stream ended inside a record


@dataclass(frozen=True, slots=True)
class CardDecode:
    records: tuple[CardRecord, ...]
    flights: tuple[FlightStats, ...]
    skipped: tuple[CardSkip, ...]


def _find_header(data: bytes) -> tuple[int, int, str, Layout] | None:
    """First parseable header at a line start: (start, end, form, layout)."""
    start = 0
    while True:
        h = data.find(MAGIC + b",", start)
        if h < 0:
            return None
        if h == 0 or data[h - 1 : h] == b"\n":
            end = data.find(EOL, h, h + MAX_HEADER_BYTES)
            if end >= 0:
                try:
                    form, layout = parse_header(data[h:end])
                except LogHeaderError:
                    pass
                else:
                    return h, end + 2, form, layout
        start = h + 1


class _Flight:
    def __init__(self, number: int, file: str, form: str, layout: Layout) -> None:
        self.number, self.file, self.form, self.layout = number, file, form, layout
        self.framer = LogRecordFramer(layout, form)
        self.spans: list[tuple[int, str, int]] = []  # (stream offset, file, file offset)
        self.pre_skipped = 0
        self.last_seq: int | None = None
        self.gaps = self.missing = self.repeats = 0

    def locate(self, stream_offset: int) -> tuple[str, int]:
        for start, name, file_offset in reversed(self.spans):
            if stream_offset >= start:
                return name, file_offset + stream_offset - start
        raise AssertionError("offset before the flight's first span")

    def absorb(self, items: Iterator[LogRecord | BadData], records: list, skipped: list) -> None:
        for item in items:
            if isinstance(item, LogRecord):
                name, offset = self.locate(item.offset)
                records.append(CardRecord(self.number, name, offset, item.values))
                if self.last_seq is not None:
                    step = (item.seq - self.last_seq - 1) & 0xFFFF
                    if step == 0xFFFF:
                        self.repeats += 1
                        self.gaps += 1
                    elif step:
                        self.gaps += 1
                        self.missing += step
                self.last_seq = item.seq
            else:
                # The framer has just consumed item.raw, so it ends at the framer's read offset.
                name, offset = self.locate(self.framer.consumed - len(item.raw))
                skipped.append(CardSkip(self.number, name, offset, item.raw, item.reason))

    def stats(self) -> FlightStats:
        f = self.framer
        return FlightStats(
            self.number,
            self.file,
            self.form,
            self.layout,
            f.records,
            self.gaps,
            self.missing,
            self.repeats,
            f.crc_failures,
            f.bytes_skipped + self.pre_skipped,
            f.truncated > 0,
        )


def decode_card(files: Sequence[tuple[str, bytes]]) -> CardDecode:
    """Decode every flight on a card from (file name, file bytes) pairs (see module docstring)."""
    records: list[CardRecord] = []
    skipped: list[CardSkip] = []
    flights: list[_Flight] = []
    for name, data in sorted(files, key=lambda item: item[0]):
        data = bytes(data)
        header = _find_header(data)
        if header is not None:
            if flights:
                flights[-1].absorb(flights[-1].framer.flush(), records, skipped)
            h, body, form, layout = header
            flight = _Flight(len(flights) + 1, name, form, layout)
            flights.append(flight)
            if h:
                skipped.append(CardSkip(flight.number, name, 0, data[:h], "before header"))
                flight.pre_skipped += h
            flight.spans.append((0, name, body))
            flight.absorb(flight.framer.feed(data[body:]), records, skipped)
        elif flights:
            flight = flights[-1]
            flight.spans.append((flight.framer.offset, name, 0))
            flight.absorb(flight.framer.feed(data), records, skipped)
        elif data:
            skipped.append(CardSkip(0, name, 0, data, "no header before this file"))
    if flights:
        flights[-1].absorb(flights[-1].framer.flush(), records, skipped)
    return CardDecode(tuple(records), tuple(f.stats() for f in flights), tuple(skipped))


def _fuzz_framer(form: str) -> Callable[[bytes], object]:
    def run(data: bytes) -> object:
        framer = LogRecordFramer(DEFAULT_LAYOUT, form)
        out = list(framer.feed(data))
        out.extend(framer.flush())
        fed = sum(len(item.raw) for item in out)
        if fed != len(data):
            raise AssertionError(f"framer accounted for {fed} of {len(data)} bytes")
        return out

    return run


def _fuzz_card(data: bytes) -> object:
    header = format_header(DEFAULT_LAYOUT, "bin" if data[:1] == b"\x01" else "text")
    third = len(data) // 3
    return decode_card(
        [
            ("LOG00001.TXT", header + data[:third]),
            ("LOG00002.TXT", data[third:]),
            ("LOG00003.TXT", data),
        ]
    )


def fuzz_targets() -> dict[str, Callable[[bytes], object]]:
    """Decoders that must only raise ProtocolError subclasses on any input bytes."""
    return {
        "logrecord.header": parse_header,
        "logrecord.framer_bin": _fuzz_framer("bin"),
        "logrecord.framer_text": _fuzz_framer("text"),
        "logrecord.card": _fuzz_card,
        "logrecord.decode_binary": lambda data: decode_binary(DEFAULT_LAYOUT, data),
        "logrecord.decode_text": lambda data: decode_text(DEFAULT_LAYOUT, data),
    }
