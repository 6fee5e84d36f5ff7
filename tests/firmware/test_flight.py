"""The flight loop end to end: arming, failsafe, IMU loss, overruns, log bytes, PWM."""

import pytest

from firmware_model.checks import ARMED, DISARMED, FAILSAFE
from firmware_model.flight import FirmwareInputError, FlightFirmware
from firmware_model.settings import FirmwareSettings
from protocols.logrecord import DEFAULT_LAYOUT, LogRecordFramer, parse_header
from protocols.ppm import RX31D_FORMAT, encode_stream
from protocols.vn100 import build_binary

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
    fw.uart_rx_bytes(events)


def ppm(fw, t0_ns, t1_ns, sticks):
    """sticks(t_ns) -> dict of channel values for the frame starting at t_ns."""
    frames = []
    n = (t1_ns - t0_ns) // FRAME_NS
    for k in range(n):
        v = {name: 1500 for name in fw.settings.channel_map}
        v.update(sticks(t0_ns + k * FRAME_NS))
        frames.append([v[name] for name in fw.settings.channel_map])
    for e in encode_stream(frames, RX31D_FORMAT, t0_ns):
        fw.ppm_edge(e.t_ns, e.level)


def arm_then_hover(t):
    return {"thr": 1000, "rud": 2000} if t < 1_500_000_000 else {"thr": 1500}


def test_arming_sequence_arms_and_motors_run():
    fw = FlightFirmware(settings())
    imu(fw, 0, 3_000_000_000)
    ppm(fw, 0, 3_000_000_000, arm_then_hover)
    fw.run_until(1_000_000_000)
    assert fw.checks.state == DISARMED and fw.compare == (0, 0, 0, 0)
    out = fw.run_until(3_000_000_000)
    assert fw.checks.state == ARMED
    assert all(c > 0 for c in fw.compare)
    assert out.pwm and all(0 <= ocr <= 255 for _t, _ch, ocr in out.pwm)
    # about 200 ticks per second, each with a new packet
    assert 390 <= out.ticks <= 402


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
    s = settings(f_cpu_hz=1_000_000, pacing="timer")
    fw = FlightFirmware(s)
    imu(fw, 0, 1_000_000_000)
    ppm(fw, 0, 1_000_000_000, arm_then_hover)
    fw.run_until(1_000_000_000)
    assert fw.overruns > 0 and fw.ticks_late > 0
    assert max(t.end_cycle - t.start_cycle for t in fw.ticks) > fw.period_cycles
    assert len(fw.ticks) < 200 and fw.missed_ticks > 0


def test_default_loop_has_no_overruns_in_timer_pacing():
    fw = FlightFirmware(settings(pacing="timer"))
    imu(fw, 0, 1_000_000_000)
    ppm(fw, 0, 1_000_000_000, arm_then_hover)
    fw.run_until(100_000_000)
    missed_at_boot = fw.missed_ticks  # the blocking header write at boot spans a few compares
    out = fw.run_until(1_000_000_000)
    assert fw.overruns == 0 and fw.missed_ticks == missed_at_boot
    assert out.ticks == 180  # one per 5 ms compare
    starts = [t.start_cycle for t in fw.ticks[5:]]
    assert all(b - a == 40_000 for a, b in zip(starts, starts[1:], strict=False))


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
        outs.append((o.tx, o.pwm, [t.start_cycle for t in fw.ticks]))
    assert outs[0] == outs[1]


def test_rx_block_equals_rx_events_and_tx_comes_in_both_forms():
    def run(block):
        fw = FlightFirmware(settings())
        byte_ns = fw.usart.setting.byte_ns()
        for k in range(100):  # one packet per 5 ms, each handed over as the wire delivers it
            t0 = k * 5_000_000
            times = [t0 + (i + 1) * byte_ns for i in range(len(PKT))]
            if block:
                fw.uart_rx_block(times, PKT)
            else:
                fw.uart_rx_bytes(list(zip(times, PKT, strict=True)))
            o = fw.run_until(t0 + 5_000_000)
            assert o.tx == list(zip(o.tx_times, o.tx_data, strict=True))
            assert list(o.tx_times) == sorted(o.tx_times)
        return o, fw.ticks, fw.interrupts.stats(), fw.usart.rx_bytes, fw.imu_rx.good

    assert run(block=True) == run(block=False)
    assert run(block=True)[4] >= 95  # of 100 packets: a few wait out the boot header


def test_rx_block_refuses_mismatched_or_backward_times():
    fw = FlightFirmware(settings())
    with pytest.raises(FirmwareInputError, match="2 times for 1 bytes"):
        fw.uart_rx_block([1000, 2000], b"\x00")
    fw.uart_rx_block([5000, 6000], b"ab")
    with pytest.raises(FirmwareInputError, match="must not decrease"):
        fw.uart_rx_block([7000, 6500], b"cd")
    fw.run_until(1_000_000)
    with pytest.raises(FirmwareInputError, match="in the past"):
        fw.uart_rx_block([500_000], b"e")


def test_pin_edges_follow_the_compare_values():
    fw = FlightFirmware(settings())
    imu(fw, 0, 2_500_000_000)
    ppm(fw, 0, 2_500_000_000, arm_then_hover)
    out = fw.run_until(2_500_000_000)
    t_eff, ch, ocr = out.pwm[-1]
    edges = fw.pin_edges(ch, t_eff, t_eff + 2_048_000)
    assert edges[0] == (t_eff, 1)
    if ocr < 255:
        assert edges[1] == (t_eff + (ocr + 1) * 8000, 0)


def test_fast_isr_path_equals_the_generic_scheduler(monkeypatch):
    import firmware_model.flight as module

    if not module.__file__.endswith(".py"):
        pytest.skip("compiled: a native class's methods cannot be patched; .ci/run runs this "
                    "suite again with KAYLION_NATIVE=0")

    def run():
        fw = FlightFirmware(settings())
        imu(fw, 0, 600_000_000)
        ppm(fw, 0, 600_000_000, arm_then_hover)
        o = fw.run_until(600_000_000)
        return o.tx, o.pwm, fw.ticks, fw.interrupts.stats(), fw.usart.rx_bytes

    fast = run()
    monkeypatch.setattr(FlightFirmware, "_fast_rx_tx", lambda self, *a: False)
    assert run() == fast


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


def test_default_logging_waits_for_openlog_and_stops_after_disarm():
    fw = FlightFirmware()  # defaults: header after 1 s, records while armed + 1 s tail
    s = fw.settings
    assert s.log_start_delay_ms == 1000 and s.log_when == "armed" and s.log_tail_ms == 1000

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
    assert records
    assert records[0].values[-1] & 1  # flags: armed
    # after the disarm (held 1 s from 3.0 s) and the 1 s tail, the line is quiet
    assert times[-1] < 5_700_000_000
    assert fw.checks.state == DISARMED
