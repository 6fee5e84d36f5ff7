"""A flight's wire trace, read by sigrok's own decoders (sigrok-cli's uart and pwm): they recover
exactly the bytes the VN-100 sent, the bytes the flight CPU received after the line's faults,
the bytes the OpenLog received, each at its time on the wire, and the PWM duty the firmware and
each ESC set, period by period; on a flight with IMU bit flips and byte loss and a PPM loss
long enough for failsafe. And a board capture's replay traced: its lines carry what the
capture holds."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil_bridge.capture import read_capture
from protocols.logrecord import DEFAULT_LAYOUT
from tests.tools.traces import Annotation, read_vcd, require_sigrok, sigrok
from tools.cli import main
from tools.flight import Flight
from tools.hil import log_records
from tools.scenario import parse_scenario
from tools.traces import open_trace

require_sigrok()

ROOT = Path(__file__).resolve().parents[2]
# Armed at about 2.3 s (the loop runs from 1 s), take-off throttle and the
# aileron swinging 3-6 Hz from 2.7 s; IMU bytes flipped and lost from 2 s, and the
# receiver silent 3.0-3.4 s (failsafe after its 100 ms timeout, back at 3.4 s).
FAULTY = """
name = "trace_faults"
duration_s = 4.0
seed = 11
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 1.2
end_s = 2.6
value_us = 2000
[[sticks]]
channel = "throttle"
kind = "step"
start_s = 2.7
end_s = 4.0
value_us = 1850
[[sticks]]
channel = "aileron"
kind = "chirp"
start_s = 2.7
end_s = 4.0
amplitude_us = 150
f0_hz = 3.0
f1_hz = 6.0
[[faults]]
kind = "imu_corruption"
start_s = 2.0
end_s = 4.0
rate = 0.01
[[faults]]
kind = "imu_byte_loss"
start_s = 2.0
end_s = 4.0
rate = 0.003
[[faults]]
kind = "ppm_loss"
start_s = 3.0
end_s = 3.4
"""
WINDOW = (2_950_000_000, 3_250_000_000)
VN100_BAUD = 115200
AVR_BAUD = 8_000_000 / 72  # UBRR 8 with U2X: 72 cycles a bit


class Sent:
    """In a fault model's place: keeps what the source sent, then lets the fault act."""

    def __init__(self, fault) -> None:
        self.fault, self.blocks = fault, []

    def apply(self, times, data):
        self.blocks.append((list(times), bytes(data)))
        return self.fault.apply(times, data)


class Received:
    """A tap: what the sink of a wire received (bytes, or an ESC's OCR0A changes)."""

    def __init__(self) -> None:
        self.blocks, self.values = [], []

    def on_bytes(self, wire, times, data) -> None:
        self.blocks.append((list(times), bytes(data)))

    def on_values(self, wire, events) -> None:
        self.values += events


MARGIN_NS = 5_000_000  # compared from 5 ms in: sigrok is in step again after a packet gap


def _in_window(blocks, baud: float, window=WINDOW) -> list[tuple[int, int]]:
    """(stop-bit end, byte) of every byte whose whole frame is well inside the window."""
    frame = 10e9 / baud
    return [(t, b) for times, data in blocks for t, b in zip(times, data, strict=True)
            if t - frame >= window[0] + MARGIN_NS and t < window[1] - MARGIN_NS]


def _uart(vcd: Path, pin: str, baud: float, expected: list[tuple[int, int]],
          window=WINDOW) -> list[Annotation]:
    """sigrok's bytes on `pin` over the span of `expected` (a byte's stop bit ends one bit
    after its data bits: matched to 1 us, far under a frame)."""
    rows = sigrok(vcd, f"uart:rx={pin}:baudrate={round(baud)}", "rx-data", window[0])
    first, last = expected[0][0], expected[-1][0]
    return [a for a in rows if first - 1000 <= a.end_ns + 1e9 / baud <= last + 1000]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trace")
    flight = Flight(parse_scenario(FAULTY, "<trace test>"))
    wires = flight.vehicle.wires
    imu = wires["vn100.tx->avr.rxd"]
    sent = Sent(imu.fault)
    imu.fault = sent
    got, logged, gate = Received(), Received(), Received()
    imu.taps.append(got)
    wires["avr.txd->openlog.rxi"].taps.append(logged)
    wires["esc1.gate->airframe.motor1"].taps.append(gate)
    trace = open_trace(tmp / "flight.vcd", f"{WINDOW[0] / 1e9}:{WINDOW[1] / 1e9}")
    trace.attach(wires, flight.firmware)
    result = flight.run()
    info = trace.finish(flight.duration_ns, "kaylion fly trace_faults, seed 11")  # as `fly`
    return {"vcd": info.path, "info": info, "sent": sent, "got": got, "logged": logged,
            "gate": gate, "result": result, "tmp": tmp}


def _bytes(rows: list[Annotation]) -> list[int]:
    return [int(a.text, 16) for a in rows]


def _check_times(rows: list[Annotation], expected: list[tuple[int, int]], baud: float) -> None:
    """Each decoded byte's data bits span where the wire put them, to two samples (200 ns)."""
    bit = 1e9 / baud
    for a, (t_end, _b) in zip(rows, expected, strict=True):
        assert abs(a.start_ns - (t_end - 9 * bit)) <= 200, (a, t_end)
        assert abs(a.end_ns - (t_end - bit)) <= 200, (a, t_end)


LINES = [("sent", "vn100_tx", VN100_BAUD, 2000), ("got", "avr_rxd", VN100_BAUD, 2000),
         ("logged", "avr_txd", AVR_BAUD, 1500)]


@pytest.mark.parametrize("source,pin,baud,least", LINES, ids=[line[1] for line in LINES])
def test_sigrok_reads_the_bytes_on_each_line(flown, source, pin, baud, least):
    """vn100_tx: the bytes the VN-100 sent; avr_rxd: those the flight CPU received, after the
    line's faults; avr_txd: those the OpenLog received; each where the wire put it."""
    expected = _in_window(flown[source].blocks, baud)
    rows = _uart(flown["vcd"], pin, baud, expected)
    assert len(expected) > least
    assert _bytes(rows) == [b for _t, b in expected]
    _check_times(rows, expected, baud)


def test_the_window_holds_lost_and_flipped_bytes(flown):
    sent = _in_window(flown["sent"].blocks, VN100_BAUD)
    got = dict(_in_window(flown["got"].blocks, VN100_BAUD))
    flipped = sum(1 for t, b in sent if t in got and got[t] != b)
    assert len(got) < len(sent) and flipped > 10


def _duties(flown, pin: str) -> list[tuple[int, int]]:
    """(start ns, compare value) of every whole PWM period sigrok measured on `pin`."""
    rows = sigrok(flown["vcd"], f"pwm:data={pin}", "duty-cycle", WINDOW[0])[1:-1]
    return [(a.start_ns, round(float(a.text.rstrip("%")) * 256 / 100) - 1) for a in rows]


@pytest.mark.parametrize("motor,pin", [(1, "avr_oc0a"), (2, "avr_oc0b"), (3, "avr_oc2a"),
                                       (4, "avr_oc2b")])
def test_sigrok_measures_the_pwm_the_firmware_set(flown, motor, pin):
    """Each period from a BOTTOM has the compare value the firmware's OCR held there, and
    the values the firmware logged (m1..m4 of its records) are the ones measured."""
    fw = flown["result"].firmware
    measured = _duties(flown, pin)
    assert len(measured) > 100
    period_ns = 2_048_000  # 256 ticks of 64 cycles at 8 MHz
    for t, ocr in measured:
        k = round(t / period_ns)
        assert abs(t - k * period_ns) <= 100, f"the period at {t} ns starts off a BOTTOM"
        assert ocr == fw.pwm.ocr_at(motor - 1, k * 16_384), f"period at {t} ns"
    stream = b"".join(data for _t, data in flown["logged"].blocks)
    names = [f.name for f in DEFAULT_LAYOUT]
    t_ms, m = names.index("t_ms"), names.index(f"m{motor}")
    logged = {r[m] for r in log_records(stream)
              if WINDOW[0] + 10e6 <= r[t_ms] * 1e6 < WINDOW[1] - 10e6}
    assert len(logged) >= 3 and logged <= {ocr for _t, ocr in measured}


def test_sigrok_measures_each_escs_gate_duty(flown):
    """Each period of the ESC's OC0A (4.69 kHz) has the duty of the OCR0A the ESC set last."""
    events = sorted(flown["gate"].values)
    measured = _duties(flown, "esc1_gate")
    assert len(measured) > 1000
    for t, ocr in measured:
        current = [v for when, v in events if when <= t + 200]
        assert current and ocr == current[-1], (t, ocr)
    assert len({ocr for _t, ocr in measured}) >= 3


def test_the_markers_follow_the_firmware(flown):
    """tick: high from each tick's start to its end; armed and failsafe where the checks
    changed state; the file's window and signals as the summary says."""
    vcd = read_vcd(flown["vcd"])
    fw = flown["result"].firmware
    ns = fw.cycles_to_ns
    ticks = [(ns(t.start_cycle), ns(t.end_cycle)) for t in fw.ticks
             if WINDOW[0] < ns(t.start_cycle) and ns(t.end_cycle) < WINDOW[1]]
    tick = vcd.pins["avr_tick"]
    rises = [t for t, v in zip(tick.times, tick.levels, strict=True) if v == 1]
    falls = [t for t, v in zip(tick.times, tick.levels, strict=True) if v == 0]
    assert rises == [a for a, _ in ticks] and falls == [b for _, b in ticks]
    failsafe = vcd.pins["avr_failsafe"]
    assert failsafe.initial == 0 and failsafe.levels == [1]
    assert 3.05e9 < failsafe.times[0] < 3.15e9, "PPM lost at 3.0 s, failsafe 100 ms on"
    assert vcd.pins["avr_armed"].initial == 1 and vcd.pins["avr_armed"].times == []
    isr = vcd.pins["avr_isr"]
    assert len(isr.times) > 1000 and isr.levels[:2] in ([0, 1], [1, 0])
    info = flown["info"]
    assert (vcd.start_ns, vcd.end_ns) == WINDOW == (info.start_ns, info.end_ns)
    assert len(vcd.pins) == info.signals and info.bytes == flown["vcd"].stat().st_size
    assert vcd.scopes["vn100_tx"] == "kaylion.vn100" and vcd.scopes["esc4_gate"] == \
        "kaylion.esc4"


def test_the_command_writes_the_same_trace(flown, capsys):
    """`kaylion fly --trace` is the same flight and the same file as the library's."""
    tmp = flown["tmp"]
    scenario = tmp / "trace_faults.toml"
    scenario.write_text(FAULTY)
    assert main(["fly", str(scenario), "--out", str(tmp / "cli"), "--no-progress", "--trace",
                 str(tmp / "cli.vcd"), "--trace-window", "2.95:3.25"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("trace: "))
    assert "MB, 2.950..3.250 s" in line and str(tmp / "cli.vcd") in line
    assert (tmp / "cli.vcd").read_bytes() == flown["vcd"].read_bytes()


def test_a_replayed_board_capture_carries_the_capture_on_its_lines(tmp_path, capsys):
    capture = ROOT / "tests" / "data" / "board_hover.capture.gz"
    vcd = tmp_path / "replay.vcd"
    assert main(["replay", str(capture), "--out", str(tmp_path / "r"), "--trace", str(vcd),
                 "--trace-window", "5:5.3"]) == 0
    window = (5_000_000_000, 5_300_000_000)
    recorded = read_capture(capture)
    for pin, direction, baud in (("avr_txd", "tx", AVR_BAUD), ("avr_rxd", "rx", VN100_BAUD)):
        expected = _in_window([recorded.stream(direction)], baud, window)
        rows = _uart(vcd, pin, baud, expected, window)
        assert len(expected) > 1000 and _bytes(rows) == [b for _t, b in expected], pin
        _check_times(rows, expected, baud)
    assert "avr_tick" in read_vcd(vcd).pins
