"""The flight firmware's IMU task: receive VN-100 packets byte by byte from the RX ring.

What it models: task (1) of the chapter's list (SEED_FACTS "read IMU data from the serial port").
Two receive paths, both integer state machines charging the cost table:
- Binary (WIRE_FORMATS §1.1, receiver as §1.3 [APVN check_uart]): hunt for sync 0xFA; compare
  the header (groups byte, little-endian field masks) with the configured output; collect the
  configured packet length, running the CRC-16/XMODEM byte by byte over groups..CRC (charged
  `crc16_byte` per byte); a packet is good when the running CRC ends at 0. On a header mismatch
  or CRC failure the search resumes one byte after the failed sync byte (STYLE.md "Codecs"), so
  a corrupt byte never swallows the packet behind it. Counters: good packets, CRC failures,
  header failures, bytes skipped.
- ASCII `$VNYMR` (§1.2): hunt for '$', collect to '\\n' (at most 160 bytes), check the XOR
  checksum (or accept `*XX`), parse the 12 decimal fields with integer digit arithmetic. Each
  value is scaled by truncating decimal digits (e.g. "+100.949" deg -> 10094 cdeg): truncation
  toward zero, as the C cast does.

Float -> fixed rule (binary path), bit-exact with avr-gcc C `sat16((int32_t)(f * S))` where `f`
is the float32 field, `S` the float32 constant 100.0f (deg -> cdeg), 1000.0f (rad/s -> mrad/s)
or 100.0f (m/s^2 -> cm/s^2): the product is rounded to float32 (round to nearest, ties to even,
as IEEE-754 and avr-libc's __mulsf3 do), truncated toward zero (__fixsfsi), then saturated to
+-32767 / -32768 (`sat16`). NaN gives 0 and +-inf saturates [documented choice: C leaves the
out-of-range cast undefined]. Charged as float_mul + float_to_s32 + a 32-bit clamp per field.
The model does it with integers only (IEEE bit fields), never a Python float.

Firmware units of an `ImuSample`: yaw/pitch/roll cdeg (s16), p/q/r mrad/s (s16), ax/ay/az
cm/s^2 (s16).
"""

from __future__ import annotations

from binascii import crc_hqx
from dataclasses import dataclass

from firmware_model.cycles import CostTable
from firmware_model.errors import FirmwareConfigError

__all__ = [
    "ImuSample",
    "COMMON_FIELD_SIZES",
    "float32_bits_to_fixed",
    "Vn100BinaryReceiver",
    "Vn100AsciiReceiver",
    "binary_layout_for",
]

SYNC = 0xFA
# Common group field sizes by bit (WIRE_FORMATS §1.1 table [VNLIB BinaryGroupLengths]).
COMMON_FIELD_SIZES: tuple[int, ...] = (8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8)
_YPR_BIT, _RATE_BIT, _ACCEL_BIT = 3, 5, 8
SCALE_CDEG = 100  # deg -> cdeg
SCALE_MRAD = 1000  # rad/s -> mrad/s
SCALE_CM = 100  # m/s^2 -> cm/s^2
_S16_MIN, _S16_MAX = -32768, 32767
ASCII_MAX_LEN = 160


@dataclass(frozen=True, slots=True)
class ImuSample:
    """One received IMU packet in firmware units (see module docstring)."""

    yaw: int
    pitch: int
    roll: int
    p: int
    q: int
    r: int
    ax: int
    ay: int
    az: int


def float32_bits_to_fixed(bits: int, scale: int) -> int:
    """`sat16((int32_t)(f * (float)scale))` for the float32 with IEEE bits `bits`, in integers.

    `scale` is a positive integer exactly representable in float32 (< 2**24).
    """
    exp = (bits >> 23) & 0xFF
    neg = bits >> 31
    if exp == 0xFF:
        if bits & 0x7FFFFF:
            return 0  # NaN
        return _S16_MIN if neg else _S16_MAX
    if exp == 0:
        return 0  # subnormal (or zero): |f * scale| < 1
    prod = ((bits & 0x7FFFFF) | 0x800000) * scale  # exact, times 2**(exp - 150)
    e = exp - 150
    n = prod.bit_length()
    if n > 24:  # round the product to a 24-bit significand, ties to even
        shift = n - 24
        q = prod >> shift
        rem = prod & ((1 << shift) - 1)
        half = 1 << (shift - 1)
        if rem > half or (rem == half and q & 1):
            q += 1
        prod = q
        e += shift
    if e >= 0:
        value = prod << e if e < 40 else 1 << 40  # far out of range either way
    else:
        value = prod >> -e if -e < 64 else 0
    if neg:
        value = -value
    if value > _S16_MAX:
        return _S16_MAX
    if value < _S16_MIN:
        return _S16_MIN
    return value


def binary_layout_for(groups: int, fields: int) -> tuple[bytes, int, dict[int, int]]:
    """(expected header after the sync, packet length, {field bit: payload offset}) for a
    Common-group output. The firmware needs YawPitchRoll and AngularRate."""
    if groups != 0x01:
        raise FirmwareConfigError(f"vn100_rx: only the Common group (0x01) is handled, got {groups:#x}")
    if fields & ~((1 << len(COMMON_FIELD_SIZES)) - 1) or not fields:
        raise FirmwareConfigError(f"vn100_rx: unknown Common field bits in {fields:#06x}")
    for bit, name in ((_YPR_BIT, "YawPitchRoll"), (_RATE_BIT, "AngularRate")):
        if not fields >> bit & 1:
            raise FirmwareConfigError(f"vn100_rx: the control law needs {name} (fields {fields:#06x})")
    header = bytes((groups, fields & 0xFF, fields >> 8))
    offsets: dict[int, int] = {}
    offset = 1 + len(header)
    for bit, size in enumerate(COMMON_FIELD_SIZES):
        if fields >> bit & 1:
            offsets[bit] = offset
            offset += size
    return header, offset + 2, offsets


class Vn100BinaryReceiver:
    """Byte-by-byte binary packet receiver (sans I/O; `feed` returns its cycles)."""

    def __init__(self, groups: int, fields: int, costs: CostTable) -> None:
        self.header, self.packet_len, offsets = binary_layout_for(groups, fields)
        self._ypr = offsets[_YPR_BIT]
        self._rate = offsets[_RATE_BIT]
        self._accel = offsets.get(_ACCEL_BIT)
        c = costs.cycles
        get = c("ring_get") + c("call_ret")  # Serial.read()
        self.scan_cycles = get + c("alu8") + c("branch")  # CPI 0xFA, BRNE
        self.store_cycles = get + c("ld_st_byte") + c("crc16_byte") + c("cmp16") + c("branch")
        self.header_cycles = self.store_cycles + c("alu8") + c("branch")
        per_field = c("float_mul") + c("float_to_s32") + 2 * c("cmp32") + 2 * c("branch") + 4 * c(
            "ld_st_byte"
        )
        n_fields = 6 + (3 if self._accel is not None else 0)
        self.finalize_cycles = n_fields * per_field + c("call_ret") + 2 * c("ld_st_byte")
        self.resync_cycles = c("call_ret") + 2 * c("ld_st_byte") + c("alu8")
        self.reset()

    def reset(self) -> None:
        """Empty parser buffer, hunting for sync, counters zero."""
        self.buf = bytearray()
        self.in_packet = False
        self.charged = 0  # bytes of buf already processed (charged)
        self.good = 0
        self.crc_failures = 0
        self.header_failures = 0
        self.bytes_skipped = 0
        self.bytes_fed = 0

    def needed(self) -> int:
        """Bytes still needed before the next packet could complete (>= 1)."""
        if self.in_packet:
            return self.packet_len - len(self.buf)
        return self.packet_len

    def feed(self, data: bytes, stop_after_packet: bool = False) -> tuple[int, list[ImuSample], int]:
        """Process `data`; returns (cycles, good samples, bytes consumed).

        With `stop_after_packet` the receiver stops right after the first good packet and
        reports how many bytes of `data` it consumed (the rest stay in the caller's ring).
        """
        buf = self.buf
        buf += data
        cycles = 0
        samples: list[ImuSample] = []
        plen = self.packet_len
        header = self.header
        hend = 1 + len(header)
        consumed_total = len(data)
        while True:
            if not self.in_packet:
                i = buf.find(SYNC)
                if i < 0:
                    n = len(buf)
                    self.bytes_skipped += n
                    cycles += n * self.scan_cycles
                    buf.clear()
                    break
                if i:
                    self.bytes_skipped += i
                    del buf[:i]
                cycles += (i + 1) * self.scan_cycles
                self.in_packet = True
                self.charged = 1
            n = len(buf)
            if self.charged < hend:
                avail = n if n < hend else hend
                bad = -1
                for k in range(self.charged, avail):
                    if buf[k] != header[k - 1]:
                        bad = k
                        break
                if bad >= 0:
                    cycles += (bad - self.charged + 1) * self.header_cycles + self.resync_cycles
                    self.header_failures += 1
                    self.bytes_skipped += 1
                    del buf[:1]
                    self.in_packet = False
                    continue
                cycles += (avail - self.charged) * self.header_cycles
                self.charged = avail
                if avail < hend:
                    break
            if n < plen:
                cycles += (n - self.charged) * self.store_cycles
                self.charged = n
                break
            cycles += (plen - self.charged) * self.store_cycles
            self.charged = plen
            self.in_packet = False
            if crc_hqx(bytes(buf[1:plen]), 0):
                self.crc_failures += 1
                self.bytes_skipped += 1
                cycles += self.resync_cycles
                del buf[:1]
                continue
            samples.append(self._decode(buf))
            cycles += self.finalize_cycles
            self.good += 1
            del buf[:plen]
            if stop_after_packet and buf:
                # the bytes after the good packet go back to the caller's ring unprocessed
                consumed_total = len(data) - len(buf)
                buf.clear()
                break
        self.bytes_fed += consumed_total
        return cycles, samples, consumed_total

    def _decode(self, buf: bytearray) -> ImuSample:
        conv = float32_bits_to_fixed
        fb = int.from_bytes
        o = self._ypr
        yaw = conv(fb(buf[o:o + 4], "little"), SCALE_CDEG)
        pitch = conv(fb(buf[o + 4:o + 8], "little"), SCALE_CDEG)
        roll = conv(fb(buf[o + 8:o + 12], "little"), SCALE_CDEG)
        o = self._rate
        p = conv(fb(buf[o:o + 4], "little"), SCALE_MRAD)
        q = conv(fb(buf[o + 4:o + 8], "little"), SCALE_MRAD)
        r = conv(fb(buf[o + 8:o + 12], "little"), SCALE_MRAD)
        o = self._accel
        if o is None:
            ax = ay = az = 0
        else:
            ax = conv(fb(buf[o:o + 4], "little"), SCALE_CM)
            ay = conv(fb(buf[o + 4:o + 8], "little"), SCALE_CM)
            az = conv(fb(buf[o + 8:o + 12], "little"), SCALE_CM)
        return ImuSample(yaw, pitch, roll, p, q, r, ax, ay, az)


_HEX = {c: i for i, c in enumerate(b"0123456789ABCDEF")}
_HEX.update({c: i + 10 for i, c in enumerate(b"abcdef")})
# $VNYMR field scales (yaw, pitch, roll deg; mag Gauss (kept in mGauss, unused); accel m/s^2;
# gyro rad/s), as decimal digits kept after the point: 10**k = scale.
_YMR_DIGITS = (2, 2, 2, 3, 3, 3, 2, 2, 2, 3, 3, 3)


class Vn100AsciiReceiver:
    """`$VNYMR` receiver: XOR checksum (or `*XX`), integer decimal parsing (see module doc)."""

    def __init__(self, costs: CostTable) -> None:
        c = costs.cycles
        get = c("ring_get") + c("call_ret")
        self.scan_cycles = get + c("alu8") + c("branch")
        # per character in a sentence: read, XOR into the checksum, classify, branch
        self.char_cycles = get + 2 * c("alu8") + 2 * c("branch") + c("ld_st_byte")
        # per digit: acc = acc * 10 + d on an s32 ((acc << 3) + (acc << 1) + d)
        self.digit_cycles = 4 * c("shift32_bit") + 2 * c("add32") + c("alu8")
        # per field: scale the missing fraction digits (x10 each, ~1 on average), sign, clamp
        self.field_cycles = 4 * c("shift32_bit") + 2 * c("add32") + 2 * c("cmp32") + 2 * c("branch") + 4 * c(
            "ld_st_byte"
        )
        self.finalize_cycles = 12 * self.field_cycles + c("call_ret")
        self.reset()

    def reset(self) -> None:
        """Hunting for '$', counters zero."""
        self.buf = bytearray()
        self.in_sentence = False
        self.good = 0
        self.crc_failures = 0
        self.header_failures = 0
        self.bytes_skipped = 0
        self.bytes_fed = 0

    def needed(self) -> int:
        """At least this many more bytes before a sentence could end (>= 1): each missing
        field needs a digit and a comma, then `*HH\\r\\n`."""
        if not self.in_sentence:
            return 35
        buf = self.buf
        star = buf.find(b"*")
        if star >= 0:
            return max(1, 5 - (len(buf) - star))
        return max(1, (12 - buf.count(b",")) * 2 + 5)

    def feed(self, data: bytes, stop_after_packet: bool = False) -> tuple[int, list[ImuSample], int]:
        """Process `data`; returns (cycles, good samples, bytes consumed), as the binary path."""
        cycles = 0
        samples: list[ImuSample] = []
        pos = 0
        end = len(data)
        total = len(data)
        while pos < end:
            if not self.in_sentence:
                i = data.find(b"$", pos)
                if i < 0:
                    self.bytes_skipped += end - pos
                    cycles += (end - pos) * self.scan_cycles
                    pos = end
                    break
                self.bytes_skipped += i - pos
                cycles += (i - pos + 1) * self.scan_cycles
                self.in_sentence = True
                self.buf = bytearray(b"$")
                pos = i + 1
                continue
            j = data.find(b"\n", pos)
            stop = end if j < 0 else j + 1
            room = ASCII_MAX_LEN - len(self.buf)
            if stop - pos > room:
                # too long: drop the '$' and rescan what we collected (resync one byte on)
                chunk = bytes(self.buf[1:]) + data[pos:pos + room]
                self.bytes_skipped += 1
                self.header_failures += 1
                self.in_sentence = False
                self.buf = bytearray()
                data = chunk + data[pos + room:]
                end = len(data)
                pos = 0
                continue
            self.buf += data[pos:stop]
            cycles += (stop - pos) * self.char_cycles
            pos = stop
            if j < 0:
                break
            line = bytes(self.buf)
            self.in_sentence = False
            self.buf = bytearray()
            sample = self._parse(line)
            if sample is None:
                self.bytes_skipped += len(line)
                continue
            cycles += self.finalize_cycles + self.digit_cycles * _count_digits(line)
            self.good += 1
            samples.append(sample)
            if stop_after_packet:
                consumed = total - (end - pos)  # the unprocessed rest is a suffix of `data`
                self.bytes_fed += consumed
                return cycles, samples, consumed
        self.bytes_fed += total
        return cycles, samples, total

    def _parse(self, line: bytes) -> ImuSample | None:
        star = line.rfind(b"*")
        if not line.startswith(b"$VNYMR,") or star < 0 or not line.endswith(b"\r\n"):
            self.header_failures += 1
            return None
        cs = line[star + 1:-2]
        if cs != b"XX":
            if len(cs) != 2 or cs[0] not in _HEX or cs[1] not in _HEX:
                self.crc_failures += 1
                return None
            acc = 0
            for ch in line[1:star]:
                acc ^= ch
            if acc != _HEX[cs[0]] * 16 + _HEX[cs[1]]:
                self.crc_failures += 1
                return None
        fields = line[7:star].split(b",")
        if len(fields) != 12:
            self.header_failures += 1
            return None
        values = []
        for text, digits in zip(fields, _YMR_DIGITS, strict=True):
            v = _parse_decimal(text, digits)
            if v is None:
                self.header_failures += 1
                return None
            values.append(v)
        yaw, pitch, roll, _mx, _my, _mz, ax, ay, az, p, q, r = values
        return ImuSample(yaw, pitch, roll, p, q, r, ax, ay, az)


def _count_digits(line: bytes) -> int:
    return len(line) - len(line.translate(None, b"0123456789"))


def _parse_decimal(text: bytes, frac_digits: int) -> int | None:
    """Signed decimal text -> value * 10**frac_digits, truncated toward zero, saturated to s16."""
    if not text:
        return None
    neg = text[0] == 0x2D
    if text[0] in (0x2B, 0x2D):
        text = text[1:]
    whole, _, frac = text.partition(b".")
    if not whole and not frac:
        return None
    if (whole and not whole.isdigit()) or (frac and not frac.isdigit()):
        return None
    frac = (frac + b"0" * frac_digits)[:frac_digits]
    value = int(whole or b"0") * 10**frac_digits + int(frac or b"0")
    if neg:
        value = -value
    return max(_S16_MIN, min(_S16_MAX, value))
