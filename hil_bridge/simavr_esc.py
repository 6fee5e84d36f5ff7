"""The ESC firmware's real binary as an ESC: an avr-gcc ELF run on simavr's attiny13, in lockstep.

`SimavrEsc` has the calls the loop makes of the ESC model (firmware_model/esc_attiny13a.py
`Attiny13aEsc`, as hil_bridge/boards.py `Esc` uses it: `feed_pin`, `advance`, `duty_events`,
`take_duty_events`, `ocr0a`), so `kaylion fly --escs simavr` flies four of them in the
models' place. Behind each is the runner tools/avr/simavr_esc.c (a child process linked with
libsimavr; its docstring has the protocol and why Timer0 and the pin change are its own).
Each window is one round trip: the command pin's level changes go in as cycles of this ESC's
own clock (its f_cpu, the built vehicle's RC oscillator; the model's clock rule,
firmware_model/clock.py: an edge is seen at the first cycle at or after it), and out come the
gate's duty changes (OCR0A in effect at a BOTTOM, 0 the moment OC0A is disconnected), as the
model's `duty_events`: (ns, value).

Times: the runner counts cycles from the TCCR0B write that starts Timer0, the model's time
zero (its first BOTTOM); crt0 and the setup before it run at boot.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Final

from firmware_model.clock import ChipClock, cycle_at, ns_at
from hil_bridge.errors import BridgeError
from hil_bridge.simavr_pipe import RunnerPipe

__all__ = ["SimavrEsc", "SimavrEscError"]

_U64: Final = struct.Struct("<Q")
_EDGE: Final = struct.Struct("<QB")


class SimavrEscError(BridgeError):
    """The ESC runner failed or was fed out of order."""


class SimavrEsc:
    """One ESC as the binary on simavr (module docstring). `runner` is the built
    tools/avr/simavr_esc.c; `f_cpu_hz` this ESC's clock."""

    def __init__(self, elf: Path, runner: Path, f_cpu_hz: int) -> None:
        if f_cpu_hz <= 0:
            raise SimavrEscError(f"f_cpu_hz must be > 0, got {f_cpu_hz}")
        self.elf = elf
        self.f_cpu_hz = f_cpu_hz
        self.clock = ChipClock(f_cpu_hz)
        self._num, self._den = self.clock.num, self.clock.den
        self._pipe = RunnerPipe(runner, [str(elf), str(f_cpu_hz)], SimavrEscError,
                                "simavr ESC runner")
        self.ocr0a = 0
        self.duty_events: list[tuple[int, int]] = []
        self.now = 0  # the chip's cycle, from its time zero
        self.isr_cycles = 0
        self.instructions = 0
        self.windows = 0
        self.wall_s = 0.0  # wall time in the runner's windows
        self._t_ns = 0
        self._posted = False  # a window sent whose reply is not read yet (`post`)
        self._pipe.send(b"B")
        self._pipe.expect(b"B")
        self.origin_cycle = _U64.unpack(self._pipe.read(8))[0]

    # ------------------------------------------------------------------------------ runner

    def close(self) -> None:
        """Stop the runner."""
        self._pipe.close()

    finish = close

    # ------------------------------------------------------------------------------ pins

    def feed_pin(self, level0: int, times: list[int], until_ns: int) -> None:
        """The command pin at `level0` from times[0], changing level at each later time (ns,
        in order), then the clock on to `until_ns` (the model's `feed_pin`)."""
        self.post(level0, times, until_ns)
        self.collect()

    def post(self, level0: int, times: list[int], until_ns: int) -> None:
        """`feed_pin`'s window sent, its reply left for `collect`: the runner runs the window
        while the caller goes on, the other ESCs' runners with it (hil_bridge/boards.py
        `Esc`). The duty changes and `ocr0a` are the window's after `collect`."""
        self.collect()
        self._edges(level0, times)
        self._start_window(until_ns)
        self._pipe.flush()

    def collect(self) -> None:
        """The reply of the window `post` sent, if one is out (Ctrl-C waits for it whole)."""
        if not self._posted:
            return
        started = time.perf_counter()
        try:
            with self._pipe.round_trip():
                self._read_window()
        finally:
            self.wall_s += time.perf_counter() - started

    def _edges(self, level0: int, times: list[int]) -> None:
        if level0 != 0 and level0 != 1:
            raise SimavrEscError(f"edge level must be 0 or 1, got {level0!r}")
        if times:
            if times[0] < self._t_ns or times != sorted(times):
                raise SimavrEscError(f"time went backwards in the edges from {times[0]} ns")
            num, den = self._num, self._den
            body = b"".join(_EDGE.pack(cycle_at(t, num, den), (level0 + i) & 1)
                            for i, t in enumerate(times))
            self._pipe.send(b"E" + struct.pack("<I", len(times)) + body)

    def advance(self, t_ns: int) -> None:
        """Run every cycle that starts before `t_ns`; the gate's duty changes into
        `duty_events`."""
        self.collect()
        self._start_window(t_ns)
        self.collect()  # Ctrl-C waits for the reply (RunnerPipe.round_trip)

    def _start_window(self, t_ns: int) -> None:
        if t_ns < self._t_ns:
            raise SimavrEscError(f"time went backwards: {t_ns} ns < {self._t_ns} ns")
        self._t_ns = t_ns
        self._pipe.send(b"U" + _U64.pack(cycle_at(t_ns, self._num, self._den)))
        self._posted = True

    def _read_window(self) -> None:
        """The reply to "U": the chip's cycle, the gate's duty changes, its counters."""
        self._posted = False
        num, den = self._num, self._den
        self._pipe.expect(b"U")
        self.now = _U64.unpack(self._pipe.read(8))[0]
        n, = struct.unpack("<I", self._pipe.read(4))
        for cycle, value in _EDGE.iter_unpack(self._pipe.read(n * _EDGE.size)):
            self.duty_events.append((ns_at(cycle, num, den), value))
            self.ocr0a = value
        self.isr_cycles, self.instructions = struct.unpack("<QQ", self._pipe.read(16))
        self.windows += 1

    def take_duty_events(self) -> list[tuple[int, int]]:
        """Drain the (t_ns, duty) changes recorded so far."""
        events, self.duty_events = self.duty_events, []
        return events
