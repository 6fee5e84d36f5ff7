"""The firmware's VN-100 receive path: binary state machine, $VNYMR, float -> fixed rule."""

import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.cycles import default_costs
from firmware_model.flight import FlightFirmware
from firmware_model.vn100_rx import Vn100AsciiReceiver, Vn100BinaryReceiver, float32_bits_to_fixed
from protocols.vn100 import build_ascii, build_binary

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-300, max_value=300)


def c_rule(value: float, scale: int) -> int:
    """Oracle: numpy float32 multiply, then truncation toward zero, then saturation to s16."""
    with np.errstate(over="ignore"):
        prod = np.float32(value) * np.float32(scale)
    if np.isinf(prod):
        return 32767 if prod > 0 else -32768
    t = int(np.trunc(np.float64(prod)))
    return max(-32768, min(32767, t))


@settings(max_examples=400, deadline=None)
@given(st.floats(width=32, allow_nan=False, allow_infinity=True), st.sampled_from([100, 1000]))
def test_float_to_fixed_matches_c_cast(value, scale):
    bits = struct.unpack("<I", struct.pack("<f", value))[0]
    if np.isinf(value):
        expect = 32767 if value > 0 else -32768
    else:
        expect = c_rule(value, scale)
    assert float32_bits_to_fixed(bits, scale) == expect


def test_float_to_fixed_edge_cases():
    nan = struct.unpack("<I", struct.pack("<f", float("nan")))[0]
    assert float32_bits_to_fixed(nan, 100) == 0
    # 0.29 * 100 in float32 rounds to 28.999998..., the C cast gives 28
    bits = struct.unpack("<I", struct.pack("<f", 0.29))[0]
    assert float32_bits_to_fixed(bits, 100) == c_rule(0.29, 100)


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


def test_cycles_charge_crc_per_byte():
    costs = default_costs()
    rx = Vn100BinaryReceiver(0x01, 0x0128, costs)
    cycles, _, _ = rx.feed(sample((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    assert cycles >= 41 * costs.cycles("crc16_byte") + 9 * (costs.cycles("float_mul")
                                                           + costs.cycles("float_to_s32"))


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
    fw.uart_rx_bytes(events)
    fw.run_until(260_000_000)
    assert fw.usart.rx_ring_drops > 0
    assert fw.imu_rx.good < 40
