"""Wire traces (hil_bridge/trace.py, hil_bridge/vcd.py): each kind of wire drawn as its pin, a
window's level at its start and its changes inside it, the names, and a traced flight that is
bit for bit the flight without the trace."""

from __future__ import annotations

import io

import numpy as np
import pytest

from firmware_model.uart_sampling import SenderBaud
from hil_bridge.trace import TraceError, TraceWindow, WireTrace, uart_waveform
from hil_bridge.vcd import write_vcd
from hil_bridge.wires import ByteLine, EdgeLine, ValueLine
from tests.golden import FAULTY_FLIGHT
from tools.flight import Flight
from tools.scenario import parse_scenario


def test_a_uart_byte_is_start_bit_data_lsb_first_stop_bit():
    # 0xA5 = 1010 0101: LSB first 1,0,1,0,0,1,0,1; at 111,111 baud (9 us a bit), ending 100 us
    times, levels = uart_waveform(np.array([100_000]), np.array([0xA5]), 8_000_000, 72)
    assert times.tolist() == [10_000, 19_000, 28_000, 37_000, 46_000, 64_000, 73_000, 82_000]
    assert levels.tolist() == [0, 1, 0, 1, 0, 1, 0, 1]


def test_back_to_back_bytes_and_an_exact_baud_that_is_not_whole_ns():
    # 115,200 baud: a frame is 86,805.6 ns; 0x00 then 0xFF back to back
    frame = 10 * 1_000_000_000 / 115200
    end = [round(frame), round(2 * frame)]
    times, levels = uart_waveform(np.array(end), np.array([0x00, 0xFF]), 115200, 1)
    assert levels.tolist() == [0, 1, 0, 1]
    assert times.tolist() == [end[0] - 86805, end[0] - 8680, end[1] - 86805, end[1] - 78125]


def _line_trace(window: TraceWindow, wire) -> WireTrace:
    trace = WireTrace(window)
    trace.attach([wire])
    return trace


def test_an_edge_line_in_a_window_starts_at_its_level_there():
    pin = EdgeLine("avr.oc0a->esc1")
    trace = _line_trace(TraceWindow(1000, 3000), pin)
    pin.send(0, [0, 500, 900])  # high from 500, low from 900
    pin.send(0, [1000, 1500, 2500, 3500])  # the block restates 0 at 1000
    pin.send(0, [4000, 4100])
    (signal,) = trace.signals(10_000)
    assert (signal.scope, signal.name, signal.initial) == ("avr", "avr_oc0a", 0)
    assert signal.times.tolist() == [1500, 2500] and signal.levels.tolist() == [1, 0]


def test_a_gate_is_the_escs_fast_pwm():
    def ns(cycles: int) -> int:  # the ATtiny13A's 9.6 MHz: ceil(cycles * 625 / 6)
        return -(-cycles * 625 // 6)

    def overflow(k: int) -> int:  # Timer0 overflows every 2,048 cycles (213.3 us)
        return ns(k * 2048)

    gate = ValueLine("esc1.gate->airframe.motor1")
    trace = _line_trace(TraceWindow(), gate)
    gate.send_many([(overflow(2), 127), (overflow(4), 255), (overflow(6), 0)])
    (signal,) = trace.signals(overflow(8))
    assert signal.initial == 0, "OCR0A 0 at power-on: the pin is off"
    high = 128 * 8  # (OCR0A + 1) ticks of 8 cycles
    assert signal.times.tolist() == [overflow(2), ns(2 * 2048 + high), overflow(3),
                                     ns(3 * 2048 + high), overflow(4), overflow(6)]
    assert signal.levels.tolist() == [1, 0, 1, 0, 1, 0], "255 holds high, 0 is off"


def test_a_faulty_wire_is_traced_as_sent_and_as_received():
    class DropAll:
        def apply(self, times, data):
            return [], b""

    line = ByteLine("vn100.tx->avr.rxd", SenderBaud(115200))
    line.fault = DropAll()
    trace = _line_trace(TraceWindow(), line)
    line.send([100_000, 190_000], b"\x00\x01")
    sent, got = trace.signals(1_000_000)
    assert (sent.name, got.name) == ("vn100_tx", "avr_rxd")
    assert len(sent.times) == 2 + 4 and len(got.times) == 0 and line.take() == ([], b"")


def test_names_follow_the_pin_that_drives_the_line():
    wires = [ByteLine("uart_in.out->avr.rxd", SenderBaud(115200)),
             ByteLine("avr.txd->uart_out.in", SenderBaud(111111)),
             ByteLine("uart_out.also->openlog.rxi", SenderBaud(111111)),
             ValueLine("transmitter.rf->rx31d.rf")]
    trace = WireTrace()
    trace.attach(wires)
    assert [s.name for s in trace.signals(1)] == ["avr_rxd", "avr_txd"]


def test_windows_that_hold_nothing_are_refused():
    with pytest.raises(TraceError):
        TraceWindow(5, 5)
    trace = WireTrace(TraceWindow(2_000_000_000, None))
    with pytest.raises(TraceError, match="at or after the run's end"):
        trace.signals(1_000_000_000)


def test_a_traced_flight_is_the_flight_without_the_trace():
    """Taps and the fault wrapper observe; the markers' recording changes nothing either."""
    def fly(traced: bool):
        flight = Flight(parse_scenario(FAULTY_FLIGHT, "<faulty>"), duration_s=6.0)
        trace = WireTrace(TraceWindow(4_000_000_000, 5_000_000_000))
        if traced:
            trace.attach(flight.vehicle.wires.values())
            trace.watch_firmware(flight.firmware)
        result = flight.run()
        fw = result.firmware
        return (result.card, result.truth, [t.values() for t in fw.ticks],
                sorted(fw.meter.by_task.items()), fw.interrupts.isr_cycles), trace

    plain, _ = fly(False)
    traced, trace = fly(True)
    assert traced == plain
    signals = trace.signals(6_000_000_000)
    names = {s.name for s in signals}
    assert {"vn100_tx", "avr_rxd", "avr_txd", "rx31d_ppm", "avr_oc2b", "esc4_gate", "avr_tick",
            "avr_isr", "avr_isr_usart_rx", "avr_armed", "avr_failsafe"} <= names
    out = io.StringIO()
    stats = write_vcd(out, signals, 4_000_000_000, 5_000_000_000)
    text = out.getvalue()
    assert stats.changes == sum(len(s.times) for s in signals) > 100_000
    assert text.count("$var wire 1 ") == len(signals) and "$date" not in text
    assert "\n#4000000000\n$dumpvars\n" in text and text.endswith("#5000000000\n")


def test_a_run_cut_short_before_the_window_leaves_no_trace(tmp_path):
    from tools.traces import open_trace

    trace = open_trace(tmp_path / "t.vcd", "5:6")
    trace.attach([EdgeLine("avr.oc0a->esc1")])
    info = trace.finish(2_000_000_000)
    assert not (tmp_path / "t.vcd").exists()
    assert "ended at 2.000 s, before the window's start (5.000 s): nothing traced" in info.line()


def test_the_vcd_keeps_time_order_across_its_merge_slices():
    """write_vcd merges 100 ms at a time (hil_bridge/vcd.py): changes on a slice's edge, at one
    instant on two signals, and in slices with nothing, come out in time order, the signals'
    order at one instant, each once."""
    from vcd.reader import TokenKind, tokenize

    from hil_bridge.trace import Signal

    edge = 100_000_000
    a_t = np.array([5, edge - 1, edge, 3 * edge + 7, 5 * edge], np.int64)
    b_t = np.array([edge, 2 * edge - 1, 5 * edge], np.int64)
    sigs = [Signal("x", "a", 0, a_t, np.array([1, 0, 1, 0, 1], np.uint8)),
            Signal("x", "b", 1, b_t, np.array([0, 1, 0], np.uint8))]
    out = io.StringIO()
    stats = write_vcd(out, sigs, 0, 6 * edge)
    assert stats.changes == 8
    ids, seen, now = {}, [], None
    for tok in tokenize(io.BytesIO(out.getvalue().encode())):
        if tok.kind is TokenKind.VAR:
            ids[tok.data.id_code] = tok.data.reference
        elif tok.kind is TokenKind.CHANGE_TIME:
            now = tok.data
        elif tok.kind is TokenKind.CHANGE_SCALAR and now is not None and now > 0:
            seen.append((now, ids[tok.data.id_code], int(tok.data.value)))
    assert seen == [(5, "a", 1), (edge - 1, "a", 0), (edge, "a", 1), (edge, "b", 0),
                    (2 * edge - 1, "b", 1), (3 * edge + 7, "a", 0), (5 * edge, "a", 1),
                    (5 * edge, "b", 0)]


def test_a_signal_out_of_time_order_is_written_in_order():
    """A board behind a pty can stamp a byte before the last one's stop bit, so a UART
    signal's changes may come out of order: write_vcd puts them in order (as a merge of the
    whole flight did), across its merge slices."""
    from vcd.reader import TokenKind, tokenize

    from hil_bridge.trace import Signal

    edge = 100_000_000
    sig = Signal("x", "c", 1, np.array([2 * edge + 3, 10, edge + 5, 11], np.int64),
                 np.array([1, 0, 0, 1], np.uint8))  # in time order: 0, 1, 0, 1
    out = io.StringIO()
    write_vcd(out, [sig], 0, 3 * edge)
    times = [tok.data for tok in tokenize(io.BytesIO(out.getvalue().encode()))
             if tok.kind is TokenKind.CHANGE_TIME]
    assert [t for t in times if 0 < t < 3 * edge] == [10, 11, edge + 5, 2 * edge + 3]
