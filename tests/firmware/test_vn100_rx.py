"""The firmware's VN-100 receive path: binary state machine, $VNYMR, float -> fixed rule."""

import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.cycles import default_costs
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.vn100_rx import (
    FIELD_NORMAL,
    ImuSample,
    Vn100AsciiReceiver,
    Vn100BinaryReceiver,
    binary_layout_for,
    float32_bits_to_fixed,
    float32_convert,
)
from protocols.crc import xor8
from protocols.vn100 import build_ascii, build_binary
from tests.firmware.wires import rx_pairs

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-300, max_value=300)


def c_rule(value: float, scale: int) -> int:
    """Oracle: numpy float32 multiply, then avr-libc __fixsfsi (truncation toward zero;
    INT32_MIN for NaN, +-inf and |x| >= 2^31), then saturation to s16."""
    with np.errstate(over="ignore", invalid="ignore"):
        prod = np.float32(value) * np.float32(scale)
    if not np.isfinite(prod) or abs(float(prod)) >= 2.0**31:
        return -32768
    t = int(np.trunc(np.float64(prod)))
    return max(-32768, min(32767, t))


def _bits(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


@settings(max_examples=400, deadline=None)
@given(st.floats(width=32, allow_nan=True, allow_infinity=True), st.sampled_from([100, 1000]))
def test_float_to_fixed_matches_avr_libc(value, scale):
    assert float32_bits_to_fixed(_bits(value), scale) == c_rule(value, scale)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0xFFFF_FFFF), st.sampled_from([100, 1000]))
def test_float_to_fixed_any_bit_pattern(bits, scale):
    # every NaN payload, subnormal and sign: the same rule as the float oracle
    value = float(np.array(bits, dtype=np.uint32).view(np.float32))
    assert float32_bits_to_fixed(bits, scale) == c_rule(value, scale)


def test_float_to_fixed_edge_cases():
    # avr-libc __fixsfsi gives INT32_MIN, so sat16 gives -32768, for all of these
    for bits in (0x7FC0_0000, 0xFFC0_0001, 0x7F80_0000, 0xFF80_0000, _bits(1e30), _bits(-1e30),
                 _bits(2.0**31 / 100)):
        assert float32_bits_to_fixed(bits, 100) == -32768, hex(bits)
    # just below 2^31 after scaling: an in-range int32, saturated high
    assert float32_bits_to_fixed(_bits(2.0**31 / 100 * (1 - 2**-23)), 100) == 32767
    assert float32_bits_to_fixed(_bits(-327.68), 100) == -32768
    assert float32_bits_to_fixed(_bits(-0.0), 1000) == 0
    # float32(0.53) * 100.0f rounds to 52.999996..., the C cast truncates it to 52
    assert float32_bits_to_fixed(_bits(0.53), 100) == 52 == c_rule(0.53, 100)


def sample(ypr, rate, acc):
    return build_binary({"yaw_pitch_roll": ypr, "angular_rate": rate, "accel": acc})


vec = st.tuples(f32, f32, f32)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(vec, vec, vec, st.binary(max_size=60)), min_size=1, max_size=8),
       st.integers(1, 50))
def test_every_packet_recovered_from_garbage(items, chunk):
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    stream = b""
    for ypr, rate, acc, garbage in items:
        stream += garbage + sample(ypr, rate, acc)
    got = []
    for i in range(0, len(stream), chunk):
        _, samples, _ = rx.feed(stream[i:i + chunk])
        got += samples
    # garbage cannot form a valid packet with the right header and CRC by chance here... but if
    # it did, it would be an extra: every real packet must be among what was received, in order
    expected = [(tuple(c_rule(v, 100) for v in ypr), tuple(c_rule(v, 1000) for v in rate))
                for ypr, rate, _acc, _g in items]
    seen = [((s.yaw, s.pitch, s.roll), (s.p, s.q, s.r)) for s in got]
    it = iter(seen)
    assert all(any(x == e for x in it) for e in expected)


def test_crc_failures_counted_and_the_next_packet_kept():
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    good = sample((1.0, 2.0, 3.0), (0.1, 0.2, 0.3), (0.0, 0.0, -9.8))
    bad = bytearray(good)
    bad[10] ^= 0x40
    _, samples, _ = rx.feed(bytes(bad) + good)
    assert rx.crc_failures == 1
    assert len(samples) == 1 and (samples[0].yaw, samples[0].pitch, samples[0].roll) == (100, 200, 300)
    assert rx.bytes_skipped == len(bad)


def test_truncated_packet_followed_by_good_one():
    # a packet cut short: its claimed length swallows the start of the next packet; the resync
    # one byte after the failed sync must still find the next one
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    good = sample((5.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    _, samples, _ = rx.feed(good[:20] + good + good)
    assert len(samples) == 2 and rx.crc_failures == 1


def test_cycles_of_a_clean_packet_follow_the_c_path():
    c = default_costs().cycles
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    cycles, samples, _ = rx.feed(b"\x00\x01" + sample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                       (0.0, 0.0, 0.0)))
    assert len(samples) == 1
    held = c("vn_held_byte")
    assert cycles == (c("vn_task") + 2 * c("vn_hunt_byte") + held + c("vn_exam_sync")
                      + 3 * (held + c("vn_exam_header")) + 38 * (held + c("vn_exam_crc"))
                      + 9 * c("vn_field_zero"))


def test_resync_charges_the_held_backlog():
    # a header mismatch on the third byte: the C drops the sync byte, memmoves the held bytes
    # and re-examines them (the mismatching 0x00 is dropped as a non-sync byte)
    c = default_costs().cycles
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    cycles, _, _ = rx.feed(b"\xfa\x01\x00")
    held = c("vn_held_byte")
    assert rx.header_failures == 1 and rx.bytes_skipped == 3 and not rx.in_packet
    assert cycles == (c("vn_task") + held + c("vn_exam_sync") + held + c("vn_exam_header")
                      + held + c("vn_drop_header") + 2 * c("vn_move_byte")
                      + c("vn_drop") + c("vn_move_byte") + c("vn_drop"))


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(vec, vec, vec, st.binary(max_size=50), st.integers(0, 60)),
                min_size=1, max_size=5),
       st.lists(st.integers(1, 45), min_size=1, max_size=40))
def test_cycles_do_not_depend_on_how_the_stream_is_cut(items, cuts):
    # the C holds its state between task runs: only the per-run overhead depends on the cuts
    stream = b""
    for ypr, rate, acc, garbage, corrupt in items:
        pkt = bytearray(sample(ypr, rate, acc))
        if corrupt < len(pkt):
            pkt[corrupt] ^= 0x5A
        stream += garbage + bytes(pkt)
    whole = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    c_whole, s_whole, _ = whole.feed(stream)
    parts = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    c_parts, s_parts, pos, runs = 0, [], 0, 0
    for k in cuts * (len(stream) // sum(cuts) + 1):
        if pos >= len(stream):
            break
        cyc, got, _ = parts.feed(stream[pos:pos + k])
        c_parts += cyc
        s_parts += got
        pos += k
        runs += 1
    assert s_parts == s_whole
    assert c_parts - c_whole == (runs - 1) * default_costs().cycles("vn_task")
    assert (parts.good, parts.crc_failures, parts.header_failures, parts.bytes_skipped) == (
        whole.good, whole.crc_failures, whole.header_failures, whole.bytes_skipped)


def test_vnymr_ascii_parsed_in_integers():
    rx = Vn100AsciiReceiver(default_costs())
    line = build_ascii("VNYMR", [100.949, -7.33, 0.715, -0.0049, -0.2449, 0.5397, -1.258, -0.1,
                                 -9.701, -0.000018, 0.001122, -0.000551])
    bad = bytearray(line)
    bad[10] = ord("7")
    _, samples, _ = rx.feed(b"xx" + bytes(bad) + line)
    assert rx.crc_failures == 1 and len(samples) == 1
    s = samples[0]
    assert (s.yaw, s.pitch, s.roll) == (10094, -733, 71)
    assert (s.ax, s.ay, s.az) == (-125, -10, -970)
    assert (s.p, s.q, s.r) == (0, 1, 0)


def test_vnymr_with_a_trailing_field_is_read_from_its_first_twelve():
    # A newer sensor firmware appends fields (a public $VNQMR sample ends `,T0000000543`);
    # VectorNav's own parser reads the fields it knows and stops (vnproglib 1.2.0.0
    # cpp/src/packet.cpp lines 2524-2545, `parseVNYMR` likewise): the firmware's receiver too.
    rx = Vn100AsciiReceiver(default_costs())
    values = [100.949, -7.33, 0.715, -0.0049, -0.2449, 0.5397, -1.258, -0.1,
              -9.701, -0.000018, 0.001122, -0.000551]
    plain = build_ascii("VNYMR", values)
    body = plain[1:plain.index(b"*")] + b",T0000000543"
    longer = b"$" + body + b"*%02X\r\n" % xor8(body)
    cycles_plain, plain_samples, _ = Vn100AsciiReceiver(default_costs()).feed(plain)
    cycles, samples, _ = rx.feed(longer)
    assert samples == plain_samples and rx.good == 1 and rx.header_failures == 0
    # the trailing field's digits are skipped, not converted: only its 12 bytes' reads cost
    assert cycles == cycles_plain + (len(longer) - len(plain)) * rx.char_cycles
    short = b"$" + plain[1:plain.rindex(b",")] + b"*XX\r\n"  # 11 fields
    _, none, _ = rx.feed(short)
    assert none == [] and rx.header_failures == 1


def test_rx_overrun_in_the_firmware_loses_packets_counted():
    # Timer pacing with a tiny RX ring: 42-byte packets cannot fit a 16-byte ring between ticks
    from firmware_model.settings import FirmwareSettings

    s = FirmwareSettings.load().with_overrides(rx_buffer_bytes=16, pacing="timer")
    fw = FlightFirmware(s)
    pkt = sample((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    events = []
    for k in range(40):
        t = 40_000_000 + k * 5_000_000
        events += [(t + (i + 1) * 90_000, b) for i, b in enumerate(pkt)]
    rx_pairs(fw, events)
    fw.run_until(260_000_000)
    assert fw.usart.rx_ring_drops > 0
    assert fw.imu_rx.good < 40


def _field_cycles(bits: int, scale: int) -> tuple[int, int]:
    """(value, cycles) of one field by the module docstring's rule, from the cost table."""
    c = default_costs().cycles
    v, cls, pexp = float32_convert(bits, scale)
    if cls == FIELD_NORMAL:
        shift = 150 - pexp
        cycles = c("vn_field_normal") + (
            (shift >> 3) * c("vn_field_rshift_byte") + (shift & 7) * c("vn_field_rshift_bit")
            if shift > 0 else -shift * c("vn_field_lshift_bit"))
    else:
        cycles = c(("vn_field_zero", "vn_field_subnormal", "vn_field_tiny", "", "vn_field_big",
                    "vn_field_mul_ovf", "vn_field_nan_inf")[cls])
    return v, cycles


special_bits = st.one_of(st.integers(0, 0xFFFF_FFFF),
                         st.sampled_from([0, 0x8000_0000, 1, 0x7F80_0000, 0xFF80_0000,
                                          0x7FC0_0000, 0x4F00_0000, 0x3F80_0000]),
                         st.floats(width=32).map(_bits))


@settings(max_examples=80, deadline=None)
@given(st.lists(special_bits, min_size=9, max_size=9), st.sampled_from([0x0128, 0x0028, 0x0168]))
def test_decode_of_each_field_by_the_rule(words, fields):
    # the unrolled decode: every field converted and charged on its own, accel 0 when absent
    rx = Vn100BinaryReceiver(0x01, fields, default_costs())
    header, plen, offsets = binary_layout_for(0x01, fields)
    buf = bytearray(plen)
    buf[0] = 0xFA
    buf[1:4] = header
    spans = [(3, 100), (5, 1000)] + ([(8, 100)] if 8 in offsets else [])
    want_v, want_c = [], 0
    for n, (bit, scale) in enumerate(spans):
        struct.pack_into("<3I", buf, offsets[bit], *words[3 * n:3 * n + 3])
        for w in words[3 * n:3 * n + 3]:
            v, cyc = _field_cycles(w, scale)
            want_v.append(v)
            want_c += cyc
    want_v += [0] * (9 - len(want_v))
    sample, cycles = rx._decode(buf)
    assert sample == ImuSample(*want_v) and cycles == want_c
