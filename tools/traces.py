"""`--trace FILE.vcd [--trace-window START:END]`, shared by `kaylion fly`, `hil`, `board` and
`replay`: a wire trace of the run (hil_bridge/trace.py) written as VCD (hil_bridge/vcd.py).

The window is in seconds since power-on, either end optional (`10:12`, `10:`, `:2`); the file
is opened before the run, so an unwritable path is said before anything flies, and written
when the run ends. `TraceFile.finish` returns the line the command prints: the signals, the
changes, the file's size and the window.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from hil_bridge.trace import TraceWindow, WireTrace
from hil_bridge.vcd import write_vcd
from hil_bridge.wires import Wire
from tools.errors import UsageError

__all__ = ["add_trace_arguments", "parse_window", "TraceFile", "TraceInfo", "TraceRequest",
           "plan_trace", "open_trace"]

NS_PER_S = 1_000_000_000


def add_trace_arguments(parser: argparse.ArgumentParser) -> None:
    """The two options, as every command that runs the wires takes them."""
    parser.add_argument("--trace", type=Path, default=None, metavar="FILE.vcd",
                        help="write the wires (UART, PPM, PWM, ESC gates) and the flight CPU's "
                             "markers as a VCD trace at ns resolution (GTKWave, PulseView)")
    parser.add_argument("--trace-window", default=None, metavar="START:END",
                        help="trace only from START to END s since power-on (either may be "
                             "left out); keeps a long run's trace small")


def parse_window(text: str | None) -> TraceWindow:
    """`START:END` in seconds since power-on, either end optional; UsageError otherwise."""
    if text is None:
        return TraceWindow()
    start_text, sep, end_text = text.partition(":")
    if not sep:
        raise UsageError(f"--trace-window {text}: expected START:END in seconds since "
                         "power-on (e.g. 10:12, 10: or :2)")
    try:
        start = float(start_text) if start_text.strip() else 0.0
        end = float(end_text) if end_text.strip() else None
    except ValueError:
        raise UsageError(f"--trace-window {text}: START and END are seconds, as numbers "
                         "(e.g. 10:12)") from None
    if not math.isfinite(start) or start < 0 or (end is not None and not math.isfinite(end)):
        raise UsageError(f"--trace-window {text}: START must be >= 0 s and both finite")
    if end is not None and end <= start:
        raise UsageError(f"--trace-window {text}: END must be after START")
    return TraceWindow(round(start * NS_PER_S), None if end is None else round(end * NS_PER_S))


@dataclass(frozen=True)
class TraceInfo:
    """What a trace file holds: its path, size and window (ns), signals and changes."""

    path: Path
    bytes: int
    start_ns: int
    end_ns: int
    signals: int
    changes: int

    def line(self) -> str:
        if self.end_ns <= self.start_ns:
            return (f"trace: the run ended at {self.end_ns / 1e9:.3f} s, before the window's "
                    f"start ({self.start_ns / 1e9:.3f} s): nothing traced, {self.path} removed")
        return (f"trace: {self.signals} signals, {self.changes:,} changes, "
                f"{self.bytes / 1e6:.2f} MB, {self.start_ns / 1e9:.3f}..{self.end_ns / 1e9:.3f} s"
                f" -> {self.path}")


class TraceFile:
    """A trace being taken into an open file (`open_trace`)."""

    def __init__(self, path: Path, handle: IO[str], window: TraceWindow) -> None:
        self.path = path
        self.handle = handle
        self.trace = WireTrace(window)

    def attach(self, wires: Any, firmware: Any = None, cpu: str = "avr") -> None:
        """Tap `wires` (a dict of them, or any iterable) and a flight CPU model's markers."""
        values: list[Wire] = list(wires.values() if isinstance(wires, dict) else wires)
        self.trace.attach(values)
        if firmware is not None:
            self.trace.watch_firmware(firmware, cpu)

    def finish(self, end_ns: int, comment: str = "") -> TraceInfo:
        """Write the trace of the run that ended at `end_ns` and close the file. A run cut
        short (Ctrl-C on `hil` or `board`) before the window began leaves no file."""
        window = self.trace.window
        if end_ns <= window.start_ns:
            self.handle.close()
            self.path.unlink(missing_ok=True)
            return TraceInfo(self.path, 0, window.start_ns, end_ns, 0, 0)
        try:
            signals = self.trace.signals(end_ns)
            end = min(end_ns, window.end_ns) if window.end_ns is not None else end_ns
            stats = write_vcd(self.handle, signals, window.start_ns, end, comment)
        finally:
            self.handle.close()
        return TraceInfo(self.path, self.path.stat().st_size, window.start_ns, end,
                         stats.signals, stats.changes)


@dataclass(frozen=True)
class TraceRequest:
    """A trace asked for and checked, its file not yet opened (`plan_trace`)."""

    path: Path
    window: TraceWindow

    def open(self) -> TraceFile:
        """The file opened for writing; UsageError when it cannot be."""
        try:
            handle = self.path.open("w", encoding="ascii", newline="\n", buffering=1 << 20)
        except OSError as err:
            raise UsageError(f"--trace {self.path}: cannot write: {err.strerror or err}") \
                from err
        return TraceFile(self.path, handle, self.window)


def plan_trace(path: Path | str | None, window_text: str | None,
               duration_s: float | None = None) -> TraceRequest | None:
    """The trace a command was asked for (None without --trace); UsageError for a bad window
    or one that starts after the run's `duration_s`."""
    if path is None:
        if window_text is not None:
            raise UsageError("--trace-window: give --trace FILE.vcd too")
        return None
    window = parse_window(window_text)
    if duration_s is not None and window.start_ns >= round(duration_s * NS_PER_S):
        raise UsageError(f"--trace-window {window_text}: starts at or after the run's end "
                         f"({duration_s:g} s)")
    return TraceRequest(Path(path), window)


def open_trace(path: Path | str | None, window_text: str | None,
               duration_s: float | None = None) -> TraceFile | None:
    """`plan_trace`, and its file opened (UsageError for an unwritable path)."""
    request = plan_trace(path, window_text, duration_s)
    return None if request is None else request.open()
