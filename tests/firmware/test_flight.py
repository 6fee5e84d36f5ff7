"""The flight loop end to end: arming, failsafe, IMU loss, overruns, log bytes, PWM."""

import pytest

from firmware_model.checks import ARMED, DISARMED, FAILSAFE
from firmware_model.flight_firmware import FirmwareInputError, FlightFirmware
from firmware_model.settings import FirmwareSettings
from protocols.logrecord import DEFAULT_LAYOUT, LogRecordFramer, parse_header
from protocols.ppm import RX31D_FORMAT, encode_stream
from protocols.vn100 import build_binary
from tests.firmware.wires import icp1_edges, rx_pairs

PKT = build_binary({"yaw_pitch_roll": (10.0, 1.0, -2.0), "angular_rate": (0.01, 0.0, 0.0),
                    "accel": (0.0, 0.0, -9.8)})
FRAME_NS = RX31D_FORMAT.frame_ns


def settings(**overrides):
    """Defaults, but logging from reset and always, so loop behaviour is seen from t = 0
    (the delayed, armed-only logging of the defaults has its own tests below)."""
    return FirmwareSettings.load().with_overrides(log_start_delay_ms=0, log_when="always",
                                                  **overrides)


def imu(fw, t0_ns, t1_ns, period_ns=5_000_000):
    byte_ns = fw.usart.setting.byte_ns()
    events = []
    t = t0_ns
    while t < t1_ns:
        events += [(t + (i + 1) * byte_ns, b) for i, b in enumerate(PKT)]
        t += period_ns
    rx_pairs(fw, events)


def ppm(fw, t0_ns, t1_ns, sticks):
    """sticks(t_ns) -> dict of channel values for the frame starting at t_ns."""
    frames = []
    n = (t1_ns - t0_ns) // FRAME_NS
    for k in range(n):
        v = {name: 1500 for name in fw.settings.channel_map}
        v.update(sticks(t0_ns + k * FRAME_NS))
        frames.append([v[name] for name in fw.settings.channel_map])
    icp1_edges(fw, encode_stream(frames, RX31D_FORMAT, t0_ns))


def arm_then_hover(t):
    return {"thr": 1000, "rud": 2000} if t < 1_500_000_000 else {"thr": 1500}


def test_arming_sequence_arms_and_motors_run():
    fw = FlightFirmware(settings())
    imu(fw, 0, 3_000_000_000)
    ppm(fw, 0, 3_000_000_000, arm_then_hover)
    fw.run_until(1_000_000_000)
    assert fw.checks.state == DISARMED and fw.compare == (0, 0, 0, 0)
    ticks_before = len(fw.ticks)
    out = fw.run_until(3_000_000_000)
    assert fw.checks.state == ARMED
    assert all(c > 0 for c in fw.compare)
    # each motor's pin pulses: it went high and low many times in the window
    assert all(len(times) > 100 for times in out.pin_times)
    # about 200 ticks per second, each with a new packet
    assert 390 <= len(fw.ticks) - ticks_before <= 402


def test_ppm_loss_failsafe_then_disarm():
    s = settings(failsafe_disarm_ms=500)
    fw = FlightFirmware(s)
    imu(fw, 0, 3_500_000_000)
    ppm(fw, 0, 2_000_000_000, arm_then_hover)
    fw.run_until(2_000_000_000)
    assert fw.checks.state == ARMED
    fw.run_until(2_150_000_000)  # loss declared after 100 ms without a frame
    assert fw.checks.state == FAILSAFE and fw.ppm.lost
    assert fw.checks.motors_enabled and max(fw.compare) > 0  # still flying: fixed throttle
    fw.run_until(2_700_000_000)
    assert fw.checks.state == DISARMED and fw.checks.failsafe_disarms == 1
    assert fw.compare == (0, 0, 0, 0)


def test_imu_loss_cuts_the_motors():
    fw = FlightFirmware(settings())
    imu(fw, 0, 2_000_000_000)
    ppm(fw, 0, 3_000_000_000, arm_then_hover)
    fw.run_until(2_000_000_000)
    assert fw.checks.state == ARMED
    fw.run_until(2_100_000_000)  # watchdog ticks keep the loop alive; 50 ms timeout
    assert fw.checks.state == DISARMED and fw.checks.imu_cutoffs == 1
    assert fw.compare == (0, 0, 0, 0)
    assert any(not t.new_imu for t in fw.ticks[-5:])


def test_tiny_f_cpu_overruns_and_makes_ticks_late():
    s = settings(f_cpu_hz=3_000_000, pacing="timer")
    fw = FlightFirmware(s)
    imu(fw, 0, 1_000_000_000)
    ppm(fw, 0, 1_000_000_000, arm_then_hover)
    fw.run_until(1_000_000_000)
    assert fw.overruns > 0 and fw.ticks_late > 0
    assert max(t.end_cycle - t.start_cycle for t in fw.ticks) > fw.period_cycles
    assert len(fw.ticks) < 200 and fw.missed_ticks > 0


def test_a_timer_paced_imu_task_slower_than_its_bytes_never_ends():
    """At 1 MHz a byte comes every 87 cycles and parsing one costs more: kl_vn_task never finds
    the ring empty, so the first tick never leaves its IMU task, every compare after it is
    missed, and the ring overflows (what the C does on such a chip)."""
    fw = FlightFirmware(settings(f_cpu_hz=1_000_000, pacing="timer"))
    imu(fw, 0, 1_000_000_000)
    fw.run_until(1_000_000_000)
    assert fw.ticks == [] and fw.overruns == 0
    start, in_imu_task = fw.unfinished_tick
    assert in_imu_task and fw.now - start > 100 * fw.period_cycles
    assert fw.missed_ticks > 150 and fw.usart.rx_ring_drops > 1000


def test_default_loop_has_no_overruns_in_timer_pacing():
    fw = FlightFirmware(settings(pacing="timer"))
    imu(fw, 0, 1_000_000_000)
    ppm(fw, 0, 1_000_000_000, arm_then_hover)
    fw.run_until(100_000_000)
    missed_at_boot = fw.missed_ticks  # the blocking header write at boot spans a few compares
    ticks_before = len(fw.ticks)
    fw.run_until(1_000_000_000)
    assert fw.overruns == 0 and fw.missed_ticks == missed_at_boot
    assert len(fw.ticks) - ticks_before == 180  # one per 5 ms compare
    starts = [t.start_cycle for t in fw.ticks[5:]]
    assert all(b - a == 40_000 for a, b in zip(starts, starts[1:], strict=False))


def test_the_timer_paced_imu_task_reads_on_while_bytes_come():
    """kl_vn_task reads the RX ring until it finds it empty, and the VN-100's bytes keep
    coming while it parses: a tick parses bytes whose stop bits end after it began, and none
    that had not come by its end (tools/avr/flight_conformance.py found the binary doing so)."""
    fw = FlightFirmware(settings(pacing="timer"))
    byte_ns = fw.usart.setting.byte_ns()
    t0 = 100_000_000  # after the boot
    stream = PKT * 200  # back to back: a byte every frame time, 0.9 s of them
    arrivals = [t0 + (i + 1) * byte_ns for i in range(len(stream))]
    rx_pairs(fw, zip(arrivals, stream, strict=True))
    fw.run_until(1_000_000_000)
    assert fw.usart.rx_ring_drops == 0 and fw.usart.rx_dor == 0
    parsed = 0
    read_on = 0
    ticks = [t for t in fw.ticks if fw.cycles_to_ns(t.start_cycle) > t0]
    for t in ticks:
        parsed += t.imu_bytes
        came_by_start = sum(1 for a in arrivals if a <= fw.cycles_to_ns(t.start_cycle))
        came_by_end = sum(1 for a in arrivals if a <= fw.cycles_to_ns(t.end_cycle))
        assert parsed <= came_by_end
        read_on += parsed > came_by_start
    assert parsed == len(stream) and len(ticks) >= 170
    assert read_on > len(ticks) // 2  # each parse takes a byte time or more at 115,200


def test_an_isr_before_the_ticks_clock_read_delays_its_stamp():
    """A tick reads the firmware clock a few cycles in (fw_clock_read); an ISR that comes
    first delays the read, as on the chip (the binary's stamp came 7 Timer1 ticks late where
    an ISR ran there), and the PPM loss the tick judges carries that later stamp."""
    def flight(rx_cycle: int | None):
        fw = FlightFirmware(settings(pacing="timer"))
        ppm(fw, 0, 300_000_000, lambda t: {})  # frames, then the receiver silent
        if rx_cycle is not None:  # one stray byte, its stop bit at rx_cycle
            fw.uart_rx_block([fw.cycles_to_ns(rx_cycle)], b"\x00")
        fw.run_until(600_000_000)
        return fw

    plain = flight(None)
    (now, _), = plain.ppm.loss_log
    read = plain.costs.cycles("fw_clock_read")
    tick = next(t for t in plain.ticks if (t.start_cycle + read) // 8 == now)
    delayed = flight(tick.start_cycle + 2)
    (now_delayed, _), = delayed.ppm.loss_log
    rx_isr = delayed.costs.cycles("uart_rx_isr")
    assert now_delayed == (tick.start_cycle + read + rx_isr) // 8 > now


def test_log_bytes_decode_and_windows_are_consistent():
    fw = FlightFirmware(settings())
    imu(fw, 0, 2_000_000_000)
    ppm(fw, 0, 2_000_000_000, arm_then_hover)
    tx = []
    for k in range(1, 2001):  # 1 ms co-simulation steps
        out = fw.run_until(k * 1_000_000)
        assert all((k - 1) * 1_000_000 < t <= k * 1_000_000 for t, _ in out.tx)
        tx += out.tx
    data = bytes(b for _, b in tx)
    header_end = data.index(b"\r\n") + 2
    assert parse_header(data[:header_end]) == ("bin", tuple(DEFAULT_LAYOUT))
    framer = LogRecordFramer(DEFAULT_LAYOUT, "bin")
    records = list(framer.feed(data[header_end:]))
    good = [r for r in records if hasattr(r, "values")]
    # the last record may still be on the wire at the window's end
    assert fw.logger.records - 1 <= len(good) <= fw.logger.records
    assert len(good) >= 380
    seqs = [r.values[0] for r in good]
    # seq counts every record formatted; the only missing ones are the counted drops (the
    # first record can find the TX ring still full of the boot header)
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert seqs[0] == fw.logger.dropped
    assert good[-1].values[-1] & 1  # armed flag


def test_same_inputs_same_bytes():
    outs = []
    for _ in range(2):
        fw = FlightFirmware(settings())
        imu(fw, 0, 500_000_000)
        ppm(fw, 0, 500_000_000, arm_then_hover)
        o = fw.run_until(500_000_000)
        outs.append((o.tx, o.pin_levels, o.pin_times, [t.start_cycle for t in fw.ticks]))
    assert outs[0] == outs[1]


def test_rx_blocks_per_packet_equal_one_block_and_tx_comes_in_both_forms():
    def run(per_packet):
        fw = FlightFirmware(settings())
        byte_ns = fw.usart.setting.byte_ns()
        packets = [[k * 5_000_000 + (i + 1) * byte_ns for i in range(len(PKT))]
                   for k in range(100)]
        if not per_packet:  # everything up front, in one block
            fw.uart_rx_block([t for p in packets for t in p], PKT * len(packets))
        for k, times in enumerate(packets):  # one packet per 5 ms, as the wire delivers it
            if per_packet:
                fw.uart_rx_block(times, PKT)
            o = fw.run_until(k * 5_000_000 + 5_000_000)
            assert o.tx == list(zip(o.tx_times, o.tx_data, strict=True))
            assert list(o.tx_times) == sorted(o.tx_times)
        return o, fw.ticks, fw.interrupts.stats(), fw.usart.rx_bytes, fw.imu_rx.good

    assert run(per_packet=True) == run(per_packet=False)
    assert run(per_packet=True)[4] >= 95  # of 100 packets: a few wait out the boot header


def test_rx_block_refuses_mismatched_or_backward_times_and_counts_late_ones():
    fw = FlightFirmware(settings())
    with pytest.raises(FirmwareInputError, match="2 times for 1 bytes"):
        fw.uart_rx_block([1000, 2000], b"\x00")
    fw.uart_rx_block([5000, 6000], b"ab")
    with pytest.raises(FirmwareInputError, match="must not decrease"):
        fw.uart_rx_block([7000, 6500], b"cd")
    with pytest.raises(FirmwareInputError, match="must not decrease"):
        fw.uart_rx_block([5500], b"c")  # before a byte already on the line
    fw.run_until(1_000_000)
    # the chip has passed these times: seen at its current cycle, and counted
    received = fw.usart.rx_bytes
    fw.uart_rx_block([500_000, 999_000, 1_500_000], b"efg")
    assert fw.late_rx_bytes == 2
    fw.run_until(2_000_000)
    assert fw.usart.rx_bytes == received + 3
    with pytest.raises(FirmwareInputError, match="level must be 0 or 1"):
        fw.icp1_edges(2, [3_000_000])
    fw.icp1_edges(1, [2_500_000, 1_000_000_000])
    with pytest.raises(FirmwareInputError, match="before an earlier edge"):
        fw.icp1_edges(0, [1_500_000_000, 1_200_000_000])


def test_pwm_pins_follow_the_compare_values():
    fw = FlightFirmware(settings())
    imu(fw, 0, 2_500_000_000)
    ppm(fw, 0, 2_500_000_000, arm_then_hover)
    fw.run_until(2_496_000_000)
    # one 2.048 ms PWM period, from a BOTTOM (every 16,384 cycles = 2,048,000 ns)
    bottom = 1219 * 2_048_000
    fw.run_until(bottom)
    out = fw.run_until(bottom + 2_048_000)
    for ch in range(4):
        ocr = fw.pwm.ocr_at(ch, bottom // 125)
        times = out.pin_times[ch]
        assert out.pin_levels[ch] == 1 and times[0] == bottom  # set at BOTTOM
        assert 0 < ocr < 255  # armed and hovering: a live command on every motor
        assert times[1:] == [bottom + (ocr + 1) * 8000]  # cleared on the compare match


@pytest.mark.parametrize("pacing", ["imu", "timer"])
def test_batched_usart_isrs_equal_the_one_at_a_time_scheduler(pacing):
    # the chip's batch path for USART_RX/UDRE (Usart0.run_isrs) against every ISR through
    # the chip's arbitration one at a time: a switch of the chip, so this runs compiled too
    def run(batch):
        fw = FlightFirmware(settings(pacing=pacing), batch_isrs=batch)
        imu(fw, 0, 600_000_000)
        ppm(fw, 0, 600_000_000, arm_then_hover)
        o = fw.run_until(600_000_000)
        return o.tx, o.pin_times, fw.ticks, fw.interrupts.stats(), fw.usart.rx_bytes

    assert run(batch=True) == run(batch=False)


def test_settings_errors_name_file_key_and_reason(tmp_path):
    import pytest

    from firmware_model.errors import FirmwareConfigError
    from firmware_model.settings import PACKAGED_SETTINGS, load_settings

    text = (FirmwareSettings.load().origin and
            __import__("importlib.resources").resources.files("firmware_model")
            .joinpath(PACKAGED_SETTINGS).read_text())
    bad = tmp_path / "fw.toml"
    bad.write_text(text.replace('kp = "1.60"', "kp = 1.60", 1))
    with pytest.raises(FirmwareConfigError, match=r"fw.toml: gains.roll: .*decimal strings"):
        load_settings(bad)
    bad.write_text(text.replace("loop_hz = 200", "loop_hz = 0"))
    with pytest.raises(FirmwareConfigError, match=r"fw.toml: loop.loop_hz: must be in"):
        load_settings(bad)
    bad.write_text(text.replace("baud = 115200", "baud = 115200\nbuad = 1"))
    with pytest.raises(FirmwareConfigError, match=r"\[uart\]: unknown key"):
        load_settings(bad)
    with pytest.raises(FirmwareConfigError, match="unknown setting"):
        settings(no_such=1)


def test_sram_fits_and_grows_with_the_rings():
    from firmware_model.sram import sram_usage

    s = FirmwareSettings.load()
    small = sram_usage(s, 42)
    big = sram_usage(s.with_overrides(rx_buffer_bytes=256, tx_buffer_bytes=256), 42)
    assert small.fits and big.total - small.total == 2 * (256 - 64)
    assert not sram_usage(s, 1900).fits


def _logging_flight(fw: FlightFirmware) -> tuple[list[int], list]:
    """Arm at 1.2-2.7 s, disarm at 3.0-4.5 s, 7 s in all: the TX times and the log records."""
    def sticks(t):
        if 1_200_000_000 <= t < 2_700_000_000:
            return {"thr": 1000, "rud": 2000}  # arm
        if 3_000_000_000 <= t < 4_500_000_000:
            return {"thr": 1000, "rud": 1000}  # disarm
        return {"thr": 1000}

    imu(fw, 0, 7_000_000_000)
    ppm(fw, 0, 7_000_000_000, sticks)
    early = fw.run_until(990_000_000)
    assert early.tx == []  # nothing before the start delay
    out = fw.run_until(7_000_000_000)
    times = [t for t, _ in out.tx]
    assert times[0] >= 1_000_000_000
    data = bytes(b for _, b in out.tx)
    header = data[: data.index(b"\r\n") + 2]
    form, layout = parse_header(header)
    records = [r for r in LogRecordFramer(layout, form).feed(data[len(header):])
               if hasattr(r, "values")]
    assert fw.checks.state == DISARMED
    return times, records


def test_default_logging_waits_for_openlog_then_records_every_tick():
    # OpenLog syncs at the first empty read 500 ms after its last sync, so the firmware need
    # not go quiet for it: a record every tick, armed or not, from the start delay on
    fw = FlightFirmware()
    s = fw.settings
    assert s.log_start_delay_ms == 1000 and s.log_when == "always"
    times, records = _logging_flight(fw)
    assert not records[0].values[-1] & 1  # flags: not yet armed
    assert any(r.values[-1] & 1 for r in records)
    assert 1190 <= len(records) <= 1200  # 6 s at 200 Hz
    assert times[-1] > 6_990_000_000  # still logging at the end


def test_logging_while_armed_stops_a_tail_after_disarm():
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_when="armed", log_tail_ms=1000))
    times, records = _logging_flight(fw)
    assert records and records[0].values[-1] & 1  # flags: armed
    # after the disarm (held 1 s from 3.0 s) and the 1 s tail, the line is quiet
    assert times[-1] < 5_700_000_000


def test_a_capture_waiting_behind_a_usart_isr_goes_before_the_next_usart_isr():
    # While the RX ISR runs, UDRE (vector 20) and then TIMER1_CAPT (vector 11) request: when
    # the CPU is free the lower vector goes first, batched USART ISRs or not
    # (datasheet "Reset and Interrupt Handling"; firmware_model/interrupts.py).
    for batch in (True, False):
        fw = FlightFirmware(settings(), batch_isrs=batch)  # logging from reset
        fw.run_until(1_000_000)  # the boot's header line is on the TX line, UDRE after UDRE
        r_ud = fw.usart.udre_request()
        assert fw.now < r_ud - 10
        fw.uart_rx_block([(r_ud - 10) * 125], b"\x55")  # RX ISR: r_ud - 10 .. r_ud + 55
        fw.icp1_edges(1, [(r_ud + 20) * 125])  # a rising ICP1 edge while it runs
        fw.run_until(2_000_000)
        rx_cost = fw.costs.cycles("uart_rx_isr")
        capt = fw.interrupts.stats()["TIMER1_CAPT"]
        # it starts one main instruction after the RX ISR's RETI: request to first instruction
        assert capt.runs == 1
        assert capt.max_latency == (r_ud - 10 + rx_cost + 1) - (r_ud + 20) + 7, batch


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_an_axis_sign_setting_reverses_that_axis_command_alone(axis):
    name = ("roll_sign", "pitch_sign", "yaw_sign")[axis]
    runs = []
    for sign in (1, -1):
        fw = FlightFirmware(settings(**{name: sign}))
        imu(fw, 0, 3_000_000_000)
        ppm(fw, 0, 3_000_000_000, arm_then_hover)
        fw.run_until(3_000_000_000)
        assert fw.checks.state == ARMED
        runs.append(fw.u)
    plain, reversed_ = runs
    assert plain[axis] != 0  # the packet's attitude is off the setpoint on every axis
    assert reversed_[axis] == -plain[axis]
    assert [u for i, u in enumerate(reversed_) if i != axis] == \
        [u for i, u in enumerate(plain) if i != axis]
