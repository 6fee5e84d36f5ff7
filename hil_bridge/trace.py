"""Wire traces: a tap on named wires keeping every level change of their pins in a window of
time, at ns resolution, and the flight CPU's own markers; written as VCD by hil_bridge/vcd.py.

A trace observes and never changes what a flight computes: it is a tap on each wire
(hil_bridge/wires.py), and where a fault model sits on a wire, a wrapper that hands the fault
what it would have had and keeps a copy. The firmware markers are read after the run from
what the model records anyway (its ticks, its arming-state changes), plus the ISR spans the
interrupt controller keeps only while a trace asks (`InterruptController.record_spans`).

Every signal is one bit, a pin, so that sigrok 0.5 (PulseView) imports the file as GTKWave does
(sigrok 0.5's VCD input stops at the first multi-bit value):
- a `ByteLine`: its UART waveform at the driving chip's exact baud: idle high, the start bit,
  eight data bits LSB first, the stop bit, which ends at the byte's time on the wire;
- an `EdgeLine`: the pin's level;
- an ESC's gate (the `ValueLine` of its OCR0A): the ATtiny13A's OC0A fast PWM, high from each
  Timer0 overflow for OCR0A + 1 ticks of 8 cycles (firmware_model/esc_attiny13a.py; OCR0A 0
  disconnects the pin: low; 255: high); other value lines are not pins and are not traced;
- the flight CPU's markers (`watch_firmware`): `tick` (a loop tick, start to end), `isr` (any
  ISR running), one `isr_<vector>` per vector that ran, `armed` (motors enabled) and `failsafe`.

A signal is named for the pin that drives it, `<component>_<port>` (`vn100_tx`, `avr_txd`,
`rx31d_ppm`, `avr_oc0a`, `esc1_gate`), in a scope of its component; a wire from a port
endpoint (`adapter_in.out`, `uart_in.out`) for the pin it drives (`board_txd`, `avr_rxd`); a
wire with a fault on it twice, as sent (its source) and as received (its sink: `avr_rxd`).
Copies of a line to a second listener (`also`, `log` ports: the OpenLog's tap off the board's
TXD) are left out. Names are unique without their scope: sigrok keeps only the name.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.checks import DISARMED, FAILSAFE
from firmware_model.clock import ChipClock
from firmware_model.esc_attiny13a import CYCLES_PER_OVF, F_CPU_HZ, TIMER0_PRESCALER
from firmware_model.interrupts import VECTOR_NAMES
from hil_bridge.errors import BridgeError
from hil_bridge.wires import ByteLine, EdgeLine, ValueLine, Wire

__all__ = ["Signal", "TraceWindow", "WireTrace", "probe_name", "uart_waveform", "TraceError"]

NS_PER_S = 1_000_000_000
THROUGH_PORTS = ("out",)  # a port endpoint's output: the pin it drives names the signal
COPY_PORTS = ("also", "log")  # a line copied to a second listener: already traced
_ESC_CLOCK = ChipClock(F_CPU_HZ)
ISR_MARGIN_CYCLES = 4096  # longer than any ISR (the longest, TIMER1_CAPT, is under 300)


class TraceError(BridgeError):
    """A trace asked for what cannot be traced (an empty window)."""


@dataclass(frozen=True)
class TraceWindow:
    """The changes kept: start_ns <= t < end_ns (end None: until the run ends)."""

    start_ns: int = 0
    end_ns: int | None = None

    def __post_init__(self) -> None:
        if self.start_ns < 0 or (self.end_ns is not None and self.end_ns <= self.start_ns):
            raise TraceError(f"trace window {self.start_ns}..{self.end_ns} ns is empty")

    def overlaps(self, first_ns: int, last_ns: int) -> bool:
        end = self.end_ns
        return last_ns >= self.start_ns and (end is None or first_ns < end)


@dataclass
class Signal:
    """One pin over the window: its level at the start, then (times, levels) of each change."""

    scope: str
    name: str
    initial: int
    times: np.ndarray  # int64 ns, increasing
    levels: np.ndarray  # uint8, each differs from the one before


def probe_name(end: str) -> tuple[str, str]:
    """(scope, signal name) of a wire's end "component.port"."""
    component, _, port = end.partition(".")
    return component, f"{component}_{port}" if port else component


def uart_waveform(times: np.ndarray, data: np.ndarray, num: int, den: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The level changes of 8N1 bytes at num/den baud, each byte's stop bit ending at its
    time (ns); the line idles high before each start bit."""
    if not len(times):
        return np.zeros(0, np.int64), np.zeros(0, np.uint8)
    # bit k (0 start, 1..8 data LSB first, 9 stop) starts (10 - k) bit times before the end
    starts = np.array([((10 - k) * NS_PER_S * den) // num for k in range(10)], np.int64)
    bit_t = times.astype(np.int64)[:, None] - starts[None, :]
    bits = np.ones((len(times), 10), np.uint8)
    bits[:, 0] = 0
    bits[:, 1:9] = (data.astype(np.uint8)[:, None] >> np.arange(8, dtype=np.uint8)) & 1
    flat_t = bit_t.ravel()
    flat_b = bits.ravel()
    before = np.concatenate(([1], flat_b[:-1]))  # each frame ends high: its stop bit
    change = flat_b != before
    return flat_t[change], flat_b[change]


def _dedupe(initial: int, times: np.ndarray, levels: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Only the real changes (a level equal to the one before is dropped); at equal times
    the last level holds."""
    if not len(times):
        return times, levels
    last = np.ones(len(times), bool)
    last[:-1] = times[1:] != times[:-1]
    times, levels = times[last], levels[last]
    before = np.concatenate(([initial], levels[:-1]))
    keep = levels != before
    return times[keep], levels[keep]


def _spans_waveform(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """High during each [start, end) span (sorted by start, not overlapping), low between."""
    times = np.empty(2 * len(starts), np.int64)
    times[0::2] = starts
    times[1::2] = ends
    levels = np.tile(np.array([1, 0], np.uint8), len(starts))
    return _dedupe(0, times, levels)


class _Probe:
    """One pin: what its wire carried in the window, and how to draw it."""

    def __init__(self, scope: str, name: str, window: TraceWindow) -> None:
        self.scope = scope
        self.name = name
        self.window = window

    def signal(self, end_ns: int) -> Signal:
        initial, times, levels = self.waveform()
        return _clip(self.scope, self.name, initial, times, levels, self.window.start_ns, end_ns)

    def waveform(self) -> tuple[int, np.ndarray, np.ndarray]:
        raise NotImplementedError


def _clip(scope: str, name: str, initial: int, times: np.ndarray, levels: np.ndarray,
          start_ns: int, end_ns: int) -> Signal:
    times, levels = _dedupe(initial, times, levels)
    i = int(np.searchsorted(times, start_ns, side="right"))
    if i:
        initial = int(levels[i - 1])
    j = int(np.searchsorted(times, end_ns, side="left"))
    return Signal(scope, name, initial, times[i:j], levels[i:j])


class _ByteProbe(_Probe):
    """A UART line: its blocks of bytes in (or straddling) the window."""

    def __init__(self, scope: str, name: str, window: TraceWindow, baud: Any) -> None:
        super().__init__(scope, name, window)
        self.num, self.den = int(baud.num), int(baud.den)
        self.frame_ns = 10 * NS_PER_S * self.den // self.num
        self.blocks: list[tuple[np.ndarray, np.ndarray]] = []

    def on_bytes(self, wire: Any, times: list[int], data: bytes) -> None:
        if times and self.window.overlaps(times[0] - self.frame_ns, times[-1]):
            self.blocks.append((np.array(times, np.int64), np.frombuffer(data, np.uint8)))

    def waveform(self) -> tuple[int, np.ndarray, np.ndarray]:
        if not self.blocks:
            return 1, np.zeros(0, np.int64), np.zeros(0, np.uint8)
        times = np.concatenate([b[0] for b in self.blocks])
        data = np.concatenate([b[1] for b in self.blocks])
        t, levels = uart_waveform(times, data, self.num, self.den)
        return 1, t, levels


class _FaultCopy:
    """In a fault model's place: what the source sent goes to `probe`, then to the fault."""

    def __init__(self, fault: Any, probe: _ByteProbe) -> None:
        self.fault = fault
        self.probe = probe

    def apply(self, times: list[int], data: bytes) -> tuple[list[int], bytes]:
        self.probe.on_bytes(None, times, data)
        return self.fault.apply(times, data)


class _EdgeProbe(_Probe):
    """A digital pin: its level before the window, and its blocks in it."""

    def __init__(self, scope: str, name: str, window: TraceWindow) -> None:
        super().__init__(scope, name, window)
        self.level = 0
        self.before = 0  # the level when the first kept block began
        self.blocks: list[tuple[int, np.ndarray]] = []

    def on_edges(self, wire: Any, level0: int, times: list[int]) -> None:
        if self.window.overlaps(times[0], times[-1]):
            if not self.blocks:
                self.before = self.level
            self.blocks.append((level0, np.array(times, np.int64)))
        self.level = level0 ^ ((len(times) - 1) & 1)

    def waveform(self) -> tuple[int, np.ndarray, np.ndarray]:
        if not self.blocks:
            return self.level, np.zeros(0, np.int64), np.zeros(0, np.uint8)
        times = np.concatenate([b[1] for b in self.blocks])
        # the pin is at level0 from a block's first time and toggles at each later one
        levels = np.concatenate([(level0 ^ (np.arange(len(t)) & 1)).astype(np.uint8)
                                 for level0, t in self.blocks])
        return self.before, times, levels


class _GateProbe(_Probe):
    """An ESC's MOSFET gate from its OCR0A changes (module docstring)."""

    def __init__(self, scope: str, name: str, window: TraceWindow) -> None:
        super().__init__(scope, name, window)
        self.ocr = 0  # power-on OCR0A: off
        self.events: list[tuple[int, int]] = []

    def on_values(self, wire: Any, events: list[tuple[int, Any]]) -> None:
        # a change is stamped at an overflow, so one before the window's start holds from the
        # last overflow at or before it: only the latest of those is kept
        start, end = self.window.start_ns, self.window.end_ns
        for t, value in events:
            if t < start:
                self.ocr = int(value)
            elif end is None or t < end:
                self.events.append((t, int(value)))

    def signal(self, end_ns: int) -> Signal:
        start = self.window.start_ns
        first = _ESC_CLOCK.cycle_at(start) // CYCLES_PER_OVF
        last = _ESC_CLOCK.cycle_at(end_ns) // CYCLES_PER_OVF + 1
        cycles = np.arange(first, last, dtype=np.int64) * CYCLES_PER_OVF
        num, den = _ESC_CLOCK.num, _ESC_CLOCK.den
        ovf_ns = -(-cycles * den // num)  # clock.ns_at, the rule the ESC model stamps with
        # the OCR0A of each period: the last change at or before its overflow (or the one
        # held from before the window, as a change at -1 ns)
        ev_t = np.array([-1] + [t for t, _ in self.events], np.int64)
        ev_v = np.array([self.ocr] + [v for _, v in self.events], np.int64)
        ocr = ev_v[np.searchsorted(ev_t, ovf_ns, side="right") - 1]
        fall_cycles = cycles + (ocr + 1) * TIMER0_PRESCALER
        fall_ns = -(-fall_cycles * den // num)
        high = (ocr > 0).astype(np.uint8)
        times = np.empty(2 * len(cycles), np.int64)
        levels = np.empty(2 * len(cycles), np.uint8)
        times[0::2] = ovf_ns
        levels[0::2] = high
        times[1::2] = fall_ns
        levels[1::2] = np.where(ocr >= 255, 1, 0) & high  # 255: high the whole period
        return _clip(self.scope, self.name, 0, times, levels, start, end_ns)


class _Markers:
    """The flight CPU's markers (module docstring), read from the model after the run."""

    def __init__(self, firmware: Any, component: str, window: TraceWindow) -> None:
        self.fw = firmware
        self.component = component
        self.window = window
        clock = firmware.clock
        until = window.end_ns
        # from a little before the window: an ISR running at its start is drawn from there
        first = max(0, clock.cycle_at(window.start_ns) - ISR_MARGIN_CYCLES)
        self.spans = firmware.interrupts.record_spans(
            first, 1 << 60 if until is None else clock.cycle_at(until))

    def signals(self, end_ns: int) -> list[Signal]:
        fw, c = self.fw, self.component
        num, den = fw.clock.num, fw.clock.den

        def ns(cycles: Any) -> np.ndarray:  # clock.ns_at: the first ns at or after a cycle
            return -(-np.asarray(cycles, np.int64) * den // num)

        start = self.window.start_ns
        out = []

        def add(name: str, times: np.ndarray, levels: np.ndarray) -> None:
            out.append(_clip(c, f"{c}_{name}", 0, times, levels, start, end_ns))

        ticks = np.array([(t.start_cycle, t.end_cycle) for t in fw.ticks], np.int64)
        ticks = ticks.reshape(-1, 2)
        add("tick", *_spans_waveform(ns(ticks[:, 0]), ns(ticks[:, 1])))
        spans = np.array(self.spans, np.int64).reshape(-1, 3)
        order = np.argsort(spans[:, 0], kind="stable")  # the two ISR paths append in turn
        spans = spans[order]
        starts, ends = ns(spans[:, 0]), ns(spans[:, 1])
        add("isr", *_spans_waveform(starts, ends))
        for vector in sorted(set(spans[:, 2].tolist())):
            mine = spans[:, 2] == vector
            add(f"isr_{VECTOR_NAMES[vector].lower()}", *_spans_waveform(starts[mine],
                                                                         ends[mine]))
        changes = np.array(fw.state_changes, np.int64).reshape(-1, 2)
        times, states = ns(changes[:, 0]), changes[:, 1]
        add("armed", times, (states != DISARMED).astype(np.uint8))
        add("failsafe", times, (states == FAILSAFE).astype(np.uint8))
        return out


class WireTrace:
    """Taps on wires and the flight CPU's markers for one run (module docstring): `attach`
    and `watch_firmware` before the run, `signals(end_ns)` after it."""

    def __init__(self, window: TraceWindow | None = None) -> None:
        self.window = window or TraceWindow()
        self._probes: list[_Probe] = []
        self._markers: list[_Markers] = []

    def attach(self, wires: Iterable[Wire]) -> None:
        """Tap every wire that carries a pin (module docstring)."""
        for wire in wires:
            port = wire.source.partition(".")[2]
            if port in COPY_PORTS:
                continue
            end = wire.sink if port in THROUGH_PORTS else wire.source
            if isinstance(wire, ByteLine):
                probe = _ByteProbe(*probe_name(end), self.window, wire.baud)
                if wire.fault is not None:  # as sent, then as received after the fault
                    wire.fault = _FaultCopy(wire.fault, probe)
                    self._probes.append(probe)
                    probe = _ByteProbe(*probe_name(wire.sink), self.window, wire.baud)
                wire.taps.append(probe)
            elif isinstance(wire, EdgeLine):
                probe = _EdgeProbe(*probe_name(end), self.window)
                wire.taps.append(probe)
            elif isinstance(wire, ValueLine) and port == "gate":
                probe = _GateProbe(*probe_name(end), self.window)
                wire.taps.append(probe)
            else:
                continue
            self._probes.append(probe)

    def watch_firmware(self, firmware: Any, component: str = "avr") -> None:
        """The markers of a flight CPU model (`FlightFirmware`) named `component`."""
        self._markers.append(_Markers(firmware, component, self.window))

    def signals(self, end_ns: int) -> list[Signal]:
        """Every signal from the window's start to `end_ns` (the window's end, or the run's
        when the window has none or goes past it)."""
        if self.window.end_ns is not None:
            end_ns = min(end_ns, self.window.end_ns)
        if end_ns <= self.window.start_ns:
            raise TraceError(f"the trace window starts at {self.window.start_ns / 1e9:g} s, "
                             f"at or after the run's end ({end_ns / 1e9:g} s)")
        out = [p.signal(end_ns) for p in self._probes]
        for m in self._markers:
            out += m.signals(end_ns)
        return out
