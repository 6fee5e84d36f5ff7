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
  checksum (or accept `*XX`), parse the 12 decimal fields with integer digit arithmetic (fields
  a newer sensor firmware appends after the twelfth are skipped unread, as protocols/vn100's
  `parse_ascii` and VectorNav's own library do; fewer than 12 is a bad sentence). Each
  value is scaled by truncating decimal digits (e.g. "+100.949" deg -> 10094 cdeg): truncation
  toward zero, as the C cast does.

Float -> fixed rule (binary path), bit-exact with avr-gcc C `sat16((int32_t)(f * S))` where `f`
is the float32 field, `S` the float32 constant 100.0f (deg -> cdeg), 1000.0f (rad/s -> mrad/s)
or 100.0f (m/s^2 -> cm/s^2), as avr-libc does it (tools/avr_firmware/kl_vn100.c, checked on simavr):
the product is rounded to float32 (round to nearest, ties to even, as IEEE-754 and avr-libc's
__mulsf3 do), converted by avr-libc's __fixsfsi, then saturated to +32767 / -32768 (`sat16`).
__fixsfsi truncates toward zero, and returns INT32_MIN (0x80000000) for NaN, +-inf and every
|f * S| >= 2^31 (C leaves that cast undefined; this is what the avr-libc build does), so all of
those become -32768 after sat16, even +inf and large positive values. The model does it with
integers only (IEEE bit fields), never a Python float.

Cycles (binary path): kernel-level ops of costs.toml fitted by least squares on avr-gcc + simavr
(tools/avr/bench_vn100.c, `python3 -m tools.avr.calibrate --kernels`), charged on the path the
C twin takes: per task run (`vn_task`), per byte read while hunting (`vn_hunt_byte`) or held
(`vn_held_byte`), per examination of a held byte (`vn_exam_sync`, `vn_exam_header`,
`vn_exam_crc`), per drop of the first held byte after a failure (`vn_drop`, `vn_drop_header`,
`vn_drop_crc`) and per byte its memmove shifts (`vn_move_byte`): after a failure the C
re-examines every held byte, so a resync costs what the held backlog makes it cost. A good
packet adds one op per float field by how __mulsf3/__fixsfsi run on it (`vn_field_*`: zero,
subnormal, |f*S| < 1, normal with its shift distance, |f*S| >= 2^31, product overflow, NaN/inf
input); the fields' ops include the decode call's share.

Firmware units of an `ImuSample`: yaw/pitch/roll cdeg (s16), p/q/r mrad/s (s16), ax/ay/az
cm/s^2 (s16).
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from typing import Final

from firmware_model.cycles import CostTable
from firmware_model.errors import FirmwareConfigError
from firmware_model.records import Record

__all__ = [
    "ImuSample",
    "COMMON_FIELD_SIZES",
    "float32_bits_to_fixed",
    "Vn100BinaryReceiver",
    "Vn100AsciiReceiver",
    "binary_layout_for",
]

SYNC: Final = 0xFA
# Common group field sizes by bit (WIRE_FORMATS §1.1 table [VNLIB BinaryGroupLengths]).
COMMON_FIELD_SIZES: Final[tuple[int, ...]] = (8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8)
# Module constants are Final so that mypyc compiles them to C constants: a plain module global
# is a dict lookup on every use (float32_convert runs nine times per packet).
_YPR_BIT: Final = 3
_RATE_BIT: Final = 5
_ACCEL_BIT: Final = 8
SCALE_CDEG: Final = 100  # deg -> cdeg
SCALE_MRAD: Final = 1000  # rad/s -> mrad/s
SCALE_CM: Final = 100  # m/s^2 -> cm/s^2
_S16_MIN: Final = -32768
_S16_MAX: Final = 32767
ASCII_MAX_LEN: Final = 160


class ImuSample(Record):
    """One received IMU packet in firmware units (see module docstring)."""

    _fields = ("yaw", "pitch", "roll", "p", "q", "r", "ax", "ay", "az")

    def __init__(self, yaw: int, pitch: int, roll: int, p: int, q: int, r: int, ax: int, ay: int,
                 az: int) -> None:
        self.yaw = yaw
        self.pitch = pitch
        self.roll = roll
        self.p = p
        self.q = q
        self.r = r
        self.ax = ax
        self.ay = ay
        self.az = az


# How __mulsf3 + __fixsfsi run on a field (the cost classes of `float32_convert`).
FIELD_ZERO: Final = 0
FIELD_SUBNORMAL: Final = 1
FIELD_TINY: Final = 2
FIELD_NORMAL: Final = 3
FIELD_BIG: Final = 4
FIELD_MUL_OVF: Final = 5
FIELD_NAN_INF: Final = 6
_INT32_MIN_SAT16: Final = -32768  # sat16(INT32_MIN): __fixsfsi's answer for NaN, inf, |x| >= 2^31


def float32_convert(bits: int, scale: int) -> tuple[int, int, int]:
    """(`sat16((int32_t)(f * (float)scale))`, cost class, float32 exponent of the product) for
    the float32 with IEEE bits `bits`, in integers, as avr-libc computes it (module docstring).

    `scale` is a positive integer exactly representable in float32 (< 2**24). The exponent
    (biased, 0..255) is that of the rounded product; it sets __fixsfsi's shift distance.
    """
    exp = (bits >> 23) & 0xFF
    neg = bits >> 31
    mant = bits & 0x7FFFFF
    if exp == 0xFF:
        return _INT32_MIN_SAT16, FIELD_NAN_INF, 0xFF
    if exp == 0:
        if not mant:
            return 0, FIELD_ZERO, 0
        prod = mant * scale  # subnormal: no implicit bit, times 2**-149
        e = -149
        cls = FIELD_SUBNORMAL
    else:
        prod = (mant | 0x800000) * scale  # exact, times 2**(exp - 150)
        e = exp - 150
        cls = FIELD_NORMAL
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
    pexp = e + prod.bit_length() - 1 + 127  # biased exponent of the product
    if pexp >= 0xFF:
        return _INT32_MIN_SAT16, FIELD_MUL_OVF, 0xFF  # the product rounds to +-inf
    if pexp >= 127 + 31:
        return _INT32_MIN_SAT16, FIELD_BIG, pexp  # |f * S| >= 2^31
    if pexp < 127:
        return 0, (FIELD_TINY if cls == FIELD_NORMAL else cls), pexp  # |f * S| < 1
    value = prod << e if e >= 0 else prod >> -e
    if neg:
        value = -value
    value = _S16_MAX if value > _S16_MAX else _S16_MIN if value < _S16_MIN else value
    return value, cls, pexp


def float32_bits_to_fixed(bits: int, scale: int) -> int:
    """`sat16((int32_t)(f * (float)scale))` for the float32 with IEEE bits `bits`, in integers,
    with avr-libc's __fixsfsi (INT32_MIN, so -32768, for NaN, +-inf and |f * S| >= 2^31)."""
    return float32_convert(bits, scale)[0]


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


# Product exponents (biased) of a normal field that __fixsfsi converts by shifting: 1 <= |x| < 2^31.
_NORMAL_EXPS: Final = range(127, 127 + 31)


class Vn100BinaryReceiver:
    """Byte-by-byte binary packet receiver (sans I/O; `feed` returns its cycles).

    The state is the C twin's: `buf` holds the bytes the firmware holds (empty while hunting,
    buf[0] the sync byte otherwise), always examined up to its end between calls.
    """

    def __init__(self, groups: int, fields: int, costs: CostTable) -> None:
        self.header, self.packet_len, offsets = binary_layout_for(groups, fields)
        self._ypr = offsets[_YPR_BIT]
        self._rate = offsets[_RATE_BIT]
        self._accel = offsets.get(_ACCEL_BIT)
        c = costs.cycles
        self.task_cycles = c("vn_task")
        self.hunt_cycles = c("vn_hunt_byte")
        held = c("vn_held_byte")
        self.sync_cycles = c("vn_exam_sync")
        self.header_cycles = c("vn_exam_header")
        self.crc_cycles = c("vn_exam_crc")
        self.drop_cycles = c("vn_drop")
        self.drop_header_cycles = c("vn_drop_header")
        self.drop_crc_cycles = c("vn_drop_crc")
        self.move_cycles = c("vn_move_byte")
        # a byte read into the held buffer and examined at once (the steady state)
        self.held_sync_cycles = held + self.sync_cycles
        self.held_header_cycles = held + self.header_cycles
        self.held_header_fail_cycles = held + self.drop_header_cycles
        self.held_crc_cycles = held + self.crc_cycles
        normal, rbit, rbyte, lbit = (c("vn_field_normal"), c("vn_field_rshift_bit"),
                                     c("vn_field_rshift_byte"), c("vn_field_lshift_bit"))
        # __fixsfsi shifts the 24-bit significand by 150 - exponent: bytes, then bits
        by_exp = {x: normal + ((150 - x) >> 3) * rbyte + ((150 - x) & 7) * rbit if x < 150
                  else normal + (x - 150) * lbit for x in _NORMAL_EXPS}
        # indexed by cost class, and by product exponent for FIELD_NORMAL (0 where unused):
        # lists, so that the per-field lookup is a native index, not a dict or tuple probe
        self._field_cycles = [c("vn_field_zero"), c("vn_field_subnormal"), c("vn_field_tiny"),
                              0, c("vn_field_big"), c("vn_field_mul_ovf"), c("vn_field_nan_inf")]
        self._normal_cycles = [by_exp.get(x, 0) for x in range(256)]
        # one unpack of all the float fields' IEEE bits (3 x u32 each, in payload order:
        # the offsets grow with the field bit), pad bytes skipping what lies between them
        spans = [self._ypr, self._rate] + ([] if self._accel is None else [self._accel])
        fmt = "<"
        at = 0
        for o in spans:
            fmt += f"{o - at}x3I"
            at = o + 12
        self._unpack_fields = struct.Struct(fmt).unpack_from
        # what a feed costs beyond its bytes: the kl_vn_task call and its last, empty read
        self.feed_overhead = self.task_cycles
        self.reset()

    def reset(self) -> None:
        """Empty parser buffer, hunting for sync, counters zero."""
        self.buf = bytearray()
        self.good = 0
        self.crc_failures = 0
        self.header_failures = 0
        self.bytes_skipped = 0
        self.bytes_fed = 0
        self.tail_cycles = 0


    @property
    def in_packet(self) -> bool:
        """True once a sync byte is held (collecting a packet)."""
        return bool(self.buf)

    def needed(self) -> int:
        """Bytes still needed before the next packet could complete (>= 1)."""
        return self.packet_len - len(self.buf)

    def feed(self, data: bytes, stop_after_packet: bool = False) -> tuple[int, list[ImuSample], int]:
        """Process `data` (one run of the IMU task); returns (cycles, good samples, bytes
        consumed).

        With `stop_after_packet` the receiver stops right after the first good packet and
        reports how many bytes of `data` it consumed (the rest stay in the caller's ring).
        """
        if type(data) is not bytes:
            data = bytes(data)
        buf = self.buf
        cycles = self.task_cycles
        samples: list[ImuSample] = []
        plen = self.packet_len
        header = self.header
        hend = 1 + len(header)
        pos = 0
        end = len(data)
        # `tail_cycles`: from the last consumed byte's own charge to the end, what that byte
        # set off (its examination, and a decode or a resync): work that cannot have hidden in
        # the gaps before it arrived (flight_firmware.py's idle loop)
        mark = cycles
        while pos < end:
            held = len(buf)
            if not held:  # hunting: the common case between packets
                i = data.find(SYNC, pos)
                if i < 0:
                    self.bytes_skipped += end - pos
                    cycles += (end - pos) * self.hunt_cycles
                    mark = cycles - self.hunt_cycles
                    pos = end
                    break
                if i > pos:
                    self.bytes_skipped += i - pos
                    cycles += (i - pos) * self.hunt_cycles
                mark = cycles
                buf.append(SYNC)
                cycles += self.held_sync_cycles
                pos = i + 1
                continue
            if held < hend:  # a header byte, compared as it arrives
                b = data[pos]
                pos += 1
                mark = cycles
                buf.append(b)
                if b == header[held - 1]:
                    cycles += self.held_header_cycles
                else:
                    self.header_failures += 1
                    cycles += self.held_header_fail_cycles + self._resync()
                continue
            take = plen - held if plen - held < end - pos else end - pos
            buf += data[pos:pos + take]
            pos += take
            cycles += take * self.held_crc_cycles
            mark = cycles - self.held_crc_cycles
            if held + take < plen:
                break
            if crc_hqx(buf[1:], 0):  # the running CRC over groups..CRC ends at 0
                self.crc_failures += 1
                cycles += self.drop_crc_cycles + self._resync()
                continue
            sample, decode_cycles = self._decode(buf)
            samples.append(sample)
            cycles += decode_cycles
            self.good += 1
            buf.clear()
            if stop_after_packet and pos < end:
                break  # the bytes after the good packet go back to the caller's ring
        self.bytes_fed += pos
        self.tail_cycles = cycles - mark
        return cycles, samples, pos

    def _resync(self) -> int:
        """Drop the failed sync byte and re-examine the held bytes as the C does (its
        drop_first + examine loop); returns the cycles of the memmoves and examinations."""
        buf = self.buf
        header = self.header
        hend = 1 + len(header)
        cycles = 0
        while True:
            del buf[:1]
            self.bytes_skipped += 1
            n = len(buf)
            cycles += n * self.move_cycles
            i = buf.find(SYNC)
            if i < 0:
                i = n
            if i:  # non-sync bytes at the front: each its own drop and memmove of the rest
                self.bytes_skipped += i
                cycles += i * self.drop_cycles + (i * n - i * (i + 1) // 2) * self.move_cycles
                del buf[:i]
                n -= i
            if not n:
                return cycles
            cycles += self.sync_cycles
            for k in range(1, hend if n > hend else n):
                if buf[k] != header[k - 1]:
                    self.header_failures += 1
                    cycles += self.drop_header_cycles
                    break
                cycles += self.header_cycles
            else:
                if n > hend:
                    cycles += (n - hend) * self.crc_cycles
                return cycles

    def _field(self, bits: int, scale: int) -> tuple[int, int]:
        """One float field: (fixed-point value, cycles of its conversion)."""
        v, cls, pexp = float32_convert(bits, scale)
        return v, (self._normal_cycles[pexp] if cls == FIELD_NORMAL else self._field_cycles[cls])

    def _decode(self, buf: bytearray) -> tuple[ImuSample, int]:
        # unrolled over the nine fields (one packet per tick: loops over tuples and a star
        # call cost more than the conversions themselves when compiled)
        w = self._unpack_fields(buf)
        yaw, c0 = self._field(w[0], SCALE_CDEG)
        pitch, c1 = self._field(w[1], SCALE_CDEG)
        roll, c2 = self._field(w[2], SCALE_CDEG)
        p, c3 = self._field(w[3], SCALE_MRAD)
        q, c4 = self._field(w[4], SCALE_MRAD)
        r, c5 = self._field(w[5], SCALE_MRAD)
        cycles = c0 + c1 + c2 + c3 + c4 + c5
        if self._accel is None:
            return ImuSample(yaw, pitch, roll, p, q, r, 0, 0, 0), cycles
        ax, c6 = self._field(w[6], SCALE_CM)
        ay, c7 = self._field(w[7], SCALE_CM)
        az, c8 = self._field(w[8], SCALE_CM)
        return ImuSample(yaw, pitch, roll, p, q, r, ax, ay, az), cycles + c6 + c7 + c8


_HEX: Final = {c: i for i, c in enumerate(b"0123456789ABCDEF")}
_HEX.update({c: i + 10 for i, c in enumerate(b"abcdef")})
# $VNYMR field scales (yaw, pitch, roll deg; mag Gauss (kept in mGauss, unused); accel m/s^2;
# gyro rad/s), as decimal digits kept after the point: 10**k = scale.
_YMR_DIGITS: Final = (2, 2, 2, 3, 3, 3, 2, 2, 2, 3, 3, 3)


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
        self.feed_overhead = 0  # charged per character, nothing per feed
        # after a sentence's last byte: its fields' conversion (the binary receiver tracks it
        # per feed; here the typical figure)
        self.tail_cycles = self.finalize_cycles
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
            cycles += self.finalize_cycles + self.digit_cycles * _count_digits(_known_fields(line))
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
        if len(fields) < 12:
            self.header_failures += 1
            return None
        values = []
        for text, digits in zip(fields[:12], _YMR_DIGITS, strict=True):
            v = _parse_decimal(text, digits)
            if v is None:
                self.header_failures += 1
                return None
            values.append(v)
        yaw, pitch, roll, _mx, _my, _mz, ax, ay, az, p, q, r = values
        return ImuSample(yaw, pitch, roll, p, q, r, ax, ay, az)


def _known_fields(line: bytes) -> bytes:
    """The sentence without what follows its twelfth field up to the `*`: the text whose
    digits the parser converts (a trailing field is skipped unread)."""
    cut = -1
    for _ in range(13):  # the comma after the type, then one after each of the 12 fields
        cut = line.find(b",", cut + 1)
        if cut < 0:
            return line
    return line[:cut] + line[line.rfind(b"*"):]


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
