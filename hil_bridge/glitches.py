"""Two more fault models for the vehicle's wires (as hil_bridge/faults.py's), for the hazards the
emulator looks for (README "Hazards on the wires"); each acts only inside its windows and
counts what it did.

- `SeparatorLoss` (on `rx31d.ppm->avr.icp1`): the receiver's output loses a separator, the
  short low pulse between two channels, with a chance per separator: its two edges vanish, so
  two channel periods merge into one and the frame is one channel short (a glitch, a
  receiver's brown-out blip, a bad connector). A separator is a low pulse of at most
  `max_separator_ns` (the Rx31d's are 300 us); one split across two steps is left alone.
- `SecondBinaryOutput` (on `vn100.tx->avr.rxd`): the VN-100 sends a binary output packet
  (the firmware's layout, yaw/pitch/roll, rates, accel, with values drawn at random as a
  moving vehicle's would be) after each ASCII sentence: a sensor whose binary output 1 was
  left on (saved to flash by an earlier `$VNWNV`) while the firmware reads $VNYMR. Its bytes
  follow the sentence's back to back at the line's byte time. About one packet in seven holds
  a 0x24 (`$`) byte: that is the hazard this models.
- `FaultChain`: two byte faults on one line, the first applied first.

Draws come from the generator given, only for separators and sentences inside a window.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hil_bridge.faults import FaultWindow
from protocols.vn100 import build_binary

__all__ = ["SeparatorLoss", "SecondBinaryOutput", "FaultChain"]


def _rate(windows: tuple[FaultWindow, ...], t_ns: int) -> float | None:
    t_s = t_ns * 1e-9
    for w in windows:
        if w.active(t_s):
            return w.rate
    return None


class SeparatorLoss:
    """Separators lost from a PPM edge train (module docstring)."""

    def __init__(self, rng: np.random.Generator, windows: tuple[FaultWindow, ...],
                 max_separator_ns: int = 500_000) -> None:
        self.rng = rng
        self.windows = windows
        self.max_separator_ns = max_separator_ns
        self.separators_lost = 0

    def apply(self, level0: int, times: list[int]) -> tuple[int, list[int]]:
        if not self.windows:
            return level0, times
        out: list[int] = []
        i = 0
        n = len(times)
        while i < n:
            # edge i takes the pin to level0 ^ (i & 1): a low pulse starts at a 0
            low = (level0 ^ (i & 1)) == 0
            if low and i + 1 < n and times[i + 1] - times[i] <= self.max_separator_ns:
                rate = _rate(self.windows, times[i])
                if rate is not None and self.rng.random() < rate:
                    self.separators_lost += 1
                    i += 2  # both edges gone: the levels after them are unchanged
                    continue
            out.append(times[i])
            i += 1
        # removing a pair from the front leaves the first edge's level as it was
        return level0, out


class SecondBinaryOutput:
    """A binary output packet after each ASCII sentence (module docstring)."""

    def __init__(self, rng: np.random.Generator, windows: tuple[FaultWindow, ...],
                 byte_ns: int) -> None:
        self.rng = rng
        self.windows = windows
        self.byte_ns = byte_ns
        self.packets_added = 0
        self.packets_with_dollar = 0

    def _packet(self) -> bytes:
        u = self.rng.uniform
        return build_binary({"yaw_pitch_roll": (u(-180, 180), u(-10, 10), u(-10, 10)),
                             "angular_rate": (u(-1, 1), u(-1, 1), u(-1, 1)),
                             "accel": (u(-1, 1), u(-1, 1), u(-10.5, -9.0))})

    def apply(self, times: list[int], data: bytes) -> tuple[list[int], bytes]:
        if not self.windows or 0x0A not in data:
            return times, data
        out_t: list[int] = []
        out_b = bytearray()
        start = 0
        while True:
            end = data.find(b"\n", start)
            if end < 0:
                break
            out_t += times[start:end + 1]
            out_b += data[start:end + 1]
            rate = _rate(self.windows, times[end])
            if rate is not None and self.rng.random() < rate:
                packet = self._packet()
                self.packets_added += 1
                self.packets_with_dollar += 0x24 in packet
                out_t += [times[end] + (k + 1) * self.byte_ns for k in range(len(packet))]
                out_b += packet
            start = end + 1
        out_t += times[start:]
        out_b += data[start:]
        return out_t, bytes(out_b)


class FaultChain:
    """Two byte faults on one line (module docstring)."""

    def __init__(self, first: Any, second: Any) -> None:
        self.first = first
        self.second = second
        self.windows = (*getattr(first, "windows", ()), *getattr(second, "windows", ()))

    def apply(self, times: list[int], data: bytes) -> tuple[list[int], bytes]:
        times, data = self.first.apply(times, data)
        return self.second.apply(times, data)
