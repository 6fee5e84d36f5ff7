"""The firmware models fuzzed through their pins (tools/fuzz_pins.py), bounded for CI: hostile
VN-100 streams, ICP1 trains, PWM windows and OpenLog byte streams, and the invariants each
model keeps (every byte and tick accounted for, the documented state on garbage)."""

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from firmware_model.checks import ARMED, DISARMED, FAILSAFE
from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.settings import FirmwareSettings
from protocols.ppm import RX31D_FORMAT, encode_stream
from tests.oracles.esc import ReferenceEsc
from tests.oracles.openlog import receive_bytes
from tools import fuzz_pins

BYTE_NS = fuzz_pins.VN100_BYTE_NS
HOVER = [1500, 1500, 1500, 1500, 1000, 1000, 1000]
ARM = [1000, 1500, 1500, 2000, 1000, 1000, 1000]


class FlightCpuPins(RuleBasedStateMachine):
    """The flight CPU driven through RXD and ICP1 by rules in any order, the chip run after
    each; `check_flight`'s invariants hold after every step."""

    def __init__(self) -> None:
        super().__init__()
        self.fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
        self.t = 0  # the time inputs have been given up to (ns)
        self.given = 0
        self.taken = 0
        self.icp1_level = 1  # the receiver's line idles high
        self.good_packets = 0

    def _rx(self, data: bytes, spacing: int) -> None:
        times = [self.t + (i + 1) * spacing for i in range(len(data))]
        if times:
            self.fw.uart_rx_block(times, data)
            self.t = times[-1]
            self.given += len(data)

    def _run(self) -> None:
        self.taken += len(self.fw.run_until(self.t).tx_data)

    @rule(n=st.integers(1, 40), paced=st.booleans())
    def packets(self, n: int, paced: bool) -> None:
        rng = random.Random(n)
        for _ in range(n):
            self._rx(fuzz_pins._packet(rng), BYTE_NS)
            if paced:
                self.t += 5_000_000 - 41 * BYTE_NS
        self.good_packets += n
        self._run()

    @rule(data=st.binary(min_size=1, max_size=300), fast=st.booleans())
    def garbage(self, data: bytes, fast: bool) -> None:
        # fast: bytes closer than one frame, so the USART's 2-byte FIFO overruns (DOR)
        self._rx(data, 1 if fast else BYTE_NS)
        self._run()

    @rule(ms=st.integers(1, 300))
    def gap(self, ms: int) -> None:
        self.t += ms * 1_000_000
        self._run()

    @rule(frames=st.integers(1, 60), arm=st.booleans())
    def ppm_frames(self, frames: int, arm: bool) -> None:
        edges = encode_stream([ARM if arm else HOVER] * frames, RX31D_FORMAT, self.t + 1000)
        self.fw.icp1_edges(edges[0].level, [e.t_ns for e in edges])
        self.t = edges[-1].t_ns
        self._run()

    @rule(seed=st.integers(0, 2**32 - 1))
    def ppm_garbage(self, seed: int) -> None:
        times = fuzz_pins.ppm_garbage(random.Random(seed), self.t + 1000, self.t + 200_000_000)
        if times:
            self.fw.icp1_edges(0, times)  # ICP1 goes low and toggles
            self.t = times[-1]
        self._run()

    @invariant()
    def counters_consistent(self) -> None:
        assert fuzz_pins.check_flight(self.fw, self.given, self.taken) == []

    @precondition(lambda self: self.good_packets == 0)
    @invariant()
    def never_armed_on_garbage_alone(self) -> None:
        assert self.fw.checks.arms == 0 and self.fw.compare == (0, 0, 0, 0)


FlightCpuPins.TestCase.settings = settings(max_examples=12, stateful_step_count=12,
                                           deadline=None,
                                           suppress_health_check=[HealthCheck.too_slow])
test_flight_cpu_through_its_pins = FlightCpuPins.TestCase


@pytest.mark.parametrize("seed", range(6))
def test_hostile_vn100_streams_keep_the_flight_cpu_consistent(seed):
    run = fuzz_pins.flight_run(random.Random(seed), seconds=1.5)
    assert run.violations == [], run.note
    assert run.given > 0


def test_imu_garbage_keeps_the_motors_off_while_ppm_would_arm():
    rng = random.Random(11)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
    rx = fuzz_pins.vn100_stream(rng, 0, 3_000_000_000, garbage_only=True)
    icp1 = fuzz_pins.ppm_edges(rng, 0, 3_000_000_000, arm=True)
    assert fuzz_pins._fly(fw, 3_000_000_000, 10_000_000, rx, icp1, 0) == []
    assert fw.imu_rx.good == 0 and fw.ppm.frames_ok > 100
    assert fw.checks.state == DISARMED and fw.checks.arms == 0 and fw.compare == (0, 0, 0, 0)


def test_imu_garbage_after_arming_cuts_the_motors():
    rng = random.Random(7)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
    good_t, good_d = fuzz_pins.vn100_stream(rng, 0, 2_000_000_000, good_only=True)
    junk_t, junk_d = fuzz_pins.vn100_stream(rng, good_t[-1] + BYTE_NS, 3_000_000_000,
                                            garbage_only=True)
    icp1 = fuzz_pins.ppm_edges(rng, 0, 3_000_000_000, arm=True)
    rx = (good_t + junk_t, good_d + junk_d)
    assert fuzz_pins._fly(fw, 2_000_000_000, 5_000_000, rx, icp1, 0) == []
    assert fw.checks.state == ARMED and any(fw.compare)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
    assert fuzz_pins._fly(fw, 3_000_000_000, 5_000_000, rx, icp1, 0) == []
    assert fw.checks.imu_cutoffs == 1 and fw.checks.state == DISARMED
    assert fw.compare == (0, 0, 0, 0)


@pytest.mark.parametrize("seed", range(4))
def test_ppm_garbage_after_arming_is_failsafe_not_armed(seed):
    run = fuzz_pins.ppm_run(random.Random(seed), seconds=3.0)
    assert run.violations == [], run.note


def test_ppm_garbage_puts_an_armed_vehicle_in_failsafe():
    rng = random.Random(5)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
    rx = fuzz_pins.vn100_stream(rng, 0, 3_000_000_000, good_only=True)
    level, good = fuzz_pins.ppm_edges(rng, 0, 2_000_000_000, arm=True)
    assert fuzz_pins._fly(fw, 2_000_000_000, 5_000_000, rx, (level, good), 0) == []
    assert fw.checks.state == ARMED
    frames = fw.ppm.frames_ok
    junk = [2_000_000_000 + 300_000 * k for k in range(1, 3000)]  # 300 us pulses, no sync
    fw.icp1_edges(level ^ (len(good) & 1), junk)
    times, data = rx
    rest = next(i for i, t in enumerate(times) if t >= 2_000_000_000)
    fw.uart_rx_block(times[rest:], data[rest:])  # the IMU goes on
    fw.run_until(2_900_000_000)
    # the last good frame is delivered at the first junk edge (its gap ends there), no more
    assert fw.ppm.lost and fw.checks.state == FAILSAFE and fw.ppm.frames_ok == frames + 1


@st.composite
def pin_windows(draw: st.DrawFn) -> list[tuple[int, list[int], int]]:
    """Command-pin windows (level at the start, change times, run-to time), in time order."""
    t = draw(st.integers(0, 1000))
    out = []
    for _ in range(draw(st.integers(1, 30))):
        level = draw(st.integers(0, 1))
        times = [t]
        for gap in draw(st.lists(st.sampled_from((0, 1, 100, 8_000, 16_000, 2_048_000,
                                                  3_000_000, 7_000_000)), max_size=10)):
            t += gap
            times.append(t)
        t += draw(st.sampled_from((0, 1000, 2_048_000, 7_000_000)))
        out.append((level, times, t))
    return out


@settings(max_examples=40, deadline=None)
@given(pin_windows())
def test_random_pwm_windows_keep_the_esc_consistent_and_equal_to_its_reference(windows):
    esc, ref = Attiny13aEsc(), ReferenceEsc()
    changes, pin = 0, 0
    for level0, times, until in windows:
        esc.feed_pin(level0, list(times), until)
        ref.feed_pin(level0, list(times), until)
        for j in range(len(times)):
            if level0 ^ (j & 1) != pin:
                changes += 1
                pin ^= 1
    hold = 8_000_000
    end = windows[-1][2] + hold
    esc.advance(end)
    ref.advance(end)
    assert fuzz_pins.check_esc(esc, changes, hold, pin) == []
    assert esc.duty_events == ref.duty_events and esc.ocr0a == ref.ocr0a


@pytest.mark.parametrize("seed", range(8))
def test_hostile_openlog_streams_are_accounted_and_equal_byte_at_a_time(seed):
    run = fuzz_pins.openlog_run(random.Random(seed))
    assert run.violations == [], run.note
    # the same stream a byte at a time (tests/oracles/openlog.py) leaves the same card
    a = _openlog_twice(seed, block=True)
    b = _openlog_twice(seed, block=False)
    assert a == b


def _openlog_twice(seed: int, block: bool):
    from firmware_model.openlog_firmware import OpenLogDevice, SdCard, SdTiming
    from protocols import openlog

    rng = random.Random(seed)
    cfg = openlog.OpenLogConfig(baud=115200, escape_count=rng.choice((0, 1, 3)))
    card = SdCard.from_files({openlog.CONFIG_FILE_NAME: openlog.config_file_bytes(cfg)})
    dev = OpenLogDevice(card, fuzz_pins.AVR_TX, timing=SdTiming(stall_ppm=20_000), seed=seed)
    dev.power_on(0)
    t, times, data = dev.ready_ns, [], bytearray()
    for _ in range(30):
        chunk = b"\x1a" * rng.randint(1, 4) if rng.random() < 0.4 else rng.randbytes(
            rng.randint(1, 400))
        t += rng.choice((0, 600_000_000))
        for byte in chunk:
            t += rng.choice((90_000, 20_000))
            times.append(t)
            data.append(byte)
    if block:
        dev.receive_block(times, bytes(data))
    else:
        receive_bytes(dev, list(zip(times, data, strict=True)))
    dev.power_off(t + 1_000_000_000)
    return card.snapshot(), dev.stats, bytes(dev.tx)


def test_a_broken_counter_is_reported():
    fw = FlightFirmware(FirmwareSettings.load())
    rx = fuzz_pins.vn100_stream(random.Random(1), 0, 500_000_000, garbage_only=True)
    assert fuzz_pins._fly(fw, 500_000_000, 100_000_000, rx, (0, []), 0) == []
    fw.usart.rx_dor += 1  # one byte counted twice
    assert fuzz_pins.check_flight(fw, len(rx[1]), 0)[0].startswith("rx:")


def test_the_command_reports_each_model_and_no_failure(capsys):
    assert fuzz_pins.main(["--seconds", "0.5", "--model", "esc", "--model", "openlog"]) == 0
    out = capsys.readouterr().out
    assert "esc " in out and "openlog " in out and "invariants held in every run" in out
