"""Sans-IO framer for a VN-100 UART stream mixing binary packets and ASCII sentences.

Spec: WIRE_FORMATS §1.1-§1.3. A binary packet starts with 0xFA and its length follows from
the groups byte and field masks (`binary.layout_of`); an ASCII sentence starts with `$` and
ends with `\\r\\n` [VNLIB `isValid`; APVN `check_uart`]. Bytes are consumed as they arrive, in
chunks of any size; complete frames come out as `BinaryFrame` / `AsciiFrame`, everything else
as `BadData` (garbage is data, never an exception).

Resynchronisation (STYLE.md "Codecs"): whenever a candidate at a sync byte fails (bad CRC,
unknown layout, malformed or over-long sentence) the search resumes one byte after that sync
byte, never after the length the header claimed, so one corrupt length byte cannot swallow the
good frame behind it. A sentence may only hold printable ASCII, so a binary packet's 0xFA ends
a broken sentence at once. Good frames plus `BadData.raw` account for every byte fed, in order.

A candidate that is still incomplete waits for more bytes; `flush()` at the end of a stream
reports it as truncated (and still recovers any complete frame inside it).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from protocols.errors import ChecksumError, FrameLengthError, ProtocolError
from protocols.stream import BadData
from protocols.vn100.ascii import ASYNC_MESSAGES, MAX_SENTENCE_BYTES, open_sentence, parse_ascii
from protocols.vn100.binary import SYNC, layout_of, parse_binary
from protocols.vn100.registers import COMMANDS, Reply, parse_reply

_SYNCS = re.compile(rb"[\xfa$]")
_SENTENCE_BODY = re.compile(rb"[\x20-\x23\x25-\x7e]*")  # printable, no `$`
_DOLLAR = 0x24


@dataclass(frozen=True, slots=True)
class BinaryFrame:
    """A binary packet that passed its CRC: raw bytes (sync to CRC) and decoded values."""

    raw: bytes
    values: Mapping[str, Any]  # as `parse_binary` returns, read-only

    @property
    def groups(self) -> int:
        return self.values["groups"]

    @property
    def fields(self) -> tuple[int, ...]:
        return self.values["fields"]


@dataclass(frozen=True, slots=True)
class AsciiFrame:
    """A sentence that passed its checksum (`$` to `\\r\\n` in `raw`).

    `content` is the list of floats for an async message, a `Reply` for a register reply,
    error or command echo, and None for any other VN sentence type.
    """

    raw: bytes
    kind: str  # e.g. "VNYMR"
    fields: tuple[str, ...]  # text fields after the type
    content: tuple[float, ...] | Reply | None


@dataclass(frozen=True, slots=True)
class FramerCounters:
    """Snapshot of a framer's counters."""

    binary_frames: int
    ascii_frames: int
    bytes_skipped: int
    checksum_failures: int
    truncations: int

    @property
    def frames(self) -> int:
        return self.binary_frames + self.ascii_frames


Frame = BinaryFrame | AsciiFrame


class Vn100Framer:
    """Stream framer: `feed(data)` yields frames and bad data; `flush()` ends the stream.

    `layouts`, if given, is the set of (groups, fields) headers the sensor is configured to
    send; a binary candidate with any other header is rejected at once instead of waiting for
    the length its (possibly corrupt) header claims.
    """

    def __init__(self, layouts: Iterable[tuple[int, tuple[int, ...]]] | None = None) -> None:
        self._layouts = None if layouts is None else {(g, tuple(f)) for g, f in layouts}
        self._buf = bytearray()
        self._bad = bytearray()
        self._bad_reason = ""
        self.binary_frames = 0
        self.ascii_frames = 0
        self.bytes_skipped = 0
        self.checksum_failures = 0
        self.truncations = 0

    def reset(self) -> None:
        """Drop buffered bytes and zero the counters."""
        self.__init__(self._layouts)  # type: ignore[misc]

    @property
    def counters(self) -> FramerCounters:
        return FramerCounters(
            self.binary_frames, self.ascii_frames, self.bytes_skipped,
            self.checksum_failures, self.truncations,
        )

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buf)

    def feed(self, data: bytes) -> Iterator[Frame | BadData]:
        """Add bytes from the wire; returns what they complete (consumed at once, not lazily)."""
        self._buf += bytes(data)
        return iter(self._drain(final=False))

    def flush(self) -> Iterator[BadData | Frame]:
        """End of stream: report the incomplete frame left (truncated) as BadData."""
        return iter(self._drain(final=True))

    # -- internals ---------------------------------------------------------------------------

    def _reject(self, out: list[Frame | BadData], raw: bytes | bytearray, reason: str) -> None:
        if not self._bad:
            self._bad_reason = reason
        self._bad += raw
        self.bytes_skipped += len(raw)

    def _emit_bad(self, out: list[Frame | BadData]) -> None:
        if self._bad:
            out.append(BadData(bytes(self._bad), self._bad_reason))
            self._bad = bytearray()

    def _drain(self, final: bool) -> list[Frame | BadData]:
        out: list[Frame | BadData] = []
        buf = self._buf
        pos = 0
        truncated_from = -1  # in final mode: start of the first incomplete candidate
        while pos < len(buf):
            match = _SYNCS.search(buf, pos)
            start = match.start() if match else len(buf)
            if start > pos:
                self._reject(out, buf[pos:start], "no sync byte")
                pos = start
                continue
            if buf[pos] == SYNC:
                result = self._try_binary(buf, pos)
            else:
                result = self._try_ascii(buf, pos)
            if result is None:  # incomplete
                if not final:
                    break
                if truncated_from < 0:
                    truncated_from = pos
                    self.truncations += 1
                self._reject(out, buf[pos : pos + 1], "truncated frame at end of stream")
                pos += 1
                continue
            if isinstance(result, str):
                self._reject(out, buf[pos : pos + 1], result)
                pos += 1
                continue
            self._emit_bad(out)
            out.append(result)
            pos += len(result.raw)
        del buf[:pos]
        self._emit_bad(out)
        return out

    def _try_binary(self, buf: bytearray, pos: int) -> BinaryFrame | str | None:
        try:
            layout = layout_of(bytes(buf[pos : pos + 16]))
        except FrameLengthError:
            return None  # header not complete yet (16 bytes hold any header)
        except ProtocolError as err:
            return f"binary header rejected: {err}"
        if self._layouts is not None and (layout.groups, layout.fields) not in self._layouts:
            return "binary header not in the configured layouts"
        end = pos + layout.length
        if end > len(buf):
            return None
        raw = bytes(buf[pos:end])
        try:
            values = parse_binary(raw)
        except ChecksumError:
            self.checksum_failures += 1
            return "binary CRC mismatch"
        except ProtocolError as err:
            return f"binary packet rejected: {err}"
        self.binary_frames += 1
        return BinaryFrame(raw, MappingProxyType(values))

    def _try_ascii(self, buf: bytearray, pos: int) -> AsciiFrame | str | None:
        limit = min(len(buf), pos + MAX_SENTENCE_BYTES)
        body = _SENTENCE_BODY.match(buf, pos + 1, limit)
        end = body.end() if body else pos + 1
        if end - pos > MAX_SENTENCE_BYTES - 2:  # no room left for `\r\n`
            return f"sentence longer than {MAX_SENTENCE_BYTES} bytes"
        if end >= len(buf) or (buf[end] == 0x0D and end + 1 >= len(buf)):
            return None
        if buf[end : end + 2] != b"\r\n":
            return "sentence broken by a byte that is not printable ASCII"
        raw = bytes(buf[pos : end + 2])
        try:
            fields = open_sentence(raw)
            kind = fields[0]
            content: tuple[float, ...] | Reply | None
            if kind in ASYNC_MESSAGES:
                content = tuple(parse_ascii(raw)[1])
            elif kind in ("VNRRG", "VNWRG", "VNERR", *COMMANDS):
                content = parse_reply(raw)
            else:
                content = None
        except ChecksumError:
            self.checksum_failures += 1
            return "ASCII checksum mismatch"
        except ProtocolError as err:
            return f"sentence rejected: {err}"
        self.ascii_frames += 1
        return AsciiFrame(raw, kind, tuple(fields[1:]), content)
