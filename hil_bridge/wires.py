"""The wires between the vehicle's components: what each kind carries, in one bulk form, and
what can be attached to a wire.

A wire joins one component's output port to another's input port and is named for them, the
pin or signal a user knows: `vn100.tx->avr.rxd`, `rx31d.ppm->avr.icp1`, `avr.oc0a->esc1`,
`avr.txd->openlog.rxi`. Within a step of the co-simulation (hil_bridge/loop.py) the source
`send`s what it made up to the step's end and the sink `take`s it, once, when it is advanced
(the loop advances sources before their sinks), as one block: what was sent in several is
joined. Times are integer ns since power-on.

The kinds:
- `ByteLine`: a UART line (8N1). Bulk form: (times, data), each byte of `data` with the ns its
  stop bit ends, in order; `baud` is the exact rate of the chip driving it (a receiver reads
  it at its own: firmware_model/uart_sampling.py).
- `EdgeLine`: a digital pin. Bulk form: (level0, times): the pin is at `level0` from times[0]
  and changes level at each later time, so no tuple per edge. A window's block may restate the
  level at its start (times[0]); a receiver ignores a non-change, as a pin-change input does.
- `ValueLine`: a quantity that changes at instants, as (t_ns, value) events: a radio link's
  stick frames, an ESC's OCR0A (the MOSFET gate's duty), a ground station's trainer channel.
- `BodyLine`: the rigid body's state, read where and when it is measured (the VN-100 on its
  mount, the ground station's cameras); it is what the airframe settled at the end of the
  previous step, so it is the one wire that does not order the loop.

Attached to a wire:
- a fault model (`fault`): it transforms what the source sends before anyone sees it (bytes
  corrupted or lost, stick frames lost over the radio); it keeps its own counters;
- taps (`taps`): observers of what the sink receives, for traces, captures and recordings;
- binding: either end of a wire may be a component that stands for something outside the
  process (a serial port, a real board); to the wire it is one more component.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from hil_bridge.errors import WireError

__all__ = ["ByteLine", "EdgeLine", "ValueLine", "BodyLine", "Wire", "ByteFault", "EdgeFault",
           "ValueFault", "ByteTap", "EdgeTap", "ValueTap"]


class ByteFault(Protocol):
    def apply(self, times: list[int], data: bytes) -> tuple[list[int], bytes]:
        """What reaches the far end of the line of what was sent."""
        ...


class EdgeFault(Protocol):
    def apply(self, level0: int, times: list[int]) -> tuple[int, list[int]]:
        """The pin's waveform at the far end, in the same bulk form."""
        ...


class ValueFault(Protocol):
    def apply(self, events: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
        """The events that arrive, of those sent."""
        ...


class ByteTap(Protocol):
    def on_bytes(self, wire: ByteLine, times: list[int], data: bytes) -> None:
        ...


class EdgeTap(Protocol):
    def on_edges(self, wire: EdgeLine, level0: int, times: list[int]) -> None:
        ...


class ValueTap(Protocol):
    def on_values(self, wire: ValueLine, events: list[tuple[int, Any]]) -> None:
        ...


class Wire:
    """What every wire has: its name, its kind and the names of its two ends."""

    kind = "wire"

    def __init__(self, name: str) -> None:
        if "->" not in name:
            raise WireError(f"wire {name!r}: a name says its ends, as 'source.port->sink.port'")
        self.name = name
        self.source, self.sink = name.split("->", 1)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


class ByteLine(Wire):
    """A UART line (module docstring). `baud`: the driving chip's exact rate, as an object
    with `num` and `den` (firmware_model.uart_sampling.SenderBaud)."""

    kind = "bytes"

    def __init__(self, name: str, baud: Any) -> None:
        super().__init__(name)
        self.baud = baud
        self.fault: ByteFault | None = None
        self.taps: list[ByteTap] = []
        self._times: list[int] = []
        self._data = b""
        self.bytes_sent = 0

    def send(self, times: list[int], data: bytes) -> None:
        """The source puts `data` on the line, each byte's stop bit ending at its time."""
        if len(times) != len(data):
            raise WireError(f"{self.name}: {len(times)} times for {len(data)} bytes")
        self.bytes_sent += len(data)
        fault = self.fault
        if fault is not None:
            times, data = fault.apply(times, data)
        for tap in self.taps:
            tap.on_bytes(self, times, data)
        if not self._times:
            self._times = times
            self._data = data
        elif times:
            if times[0] < self._times[-1]:
                raise WireError(f"{self.name}: bytes sent out of time order")
            self._times = self._times + times
            self._data = self._data + data

    def take(self) -> tuple[list[int], bytes]:
        """Everything sent since the last take: (times, data)."""
        times, data = self._times, self._data
        if times:
            self._times = []
            self._data = b""
        return times, data


class EdgeLine(Wire):
    """A digital pin (module docstring)."""

    kind = "edges"

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.fault: EdgeFault | None = None
        self.taps: list[EdgeTap] = []
        self._level = 0
        self._times: list[int] = []

    def send(self, level0: int, times: list[int]) -> None:
        """The pin is at `level0` from times[0], changing level at each later time."""
        if level0 != 0 and level0 != 1:
            raise WireError(f"{self.name}: a pin's level is 0 or 1, got {level0!r}")
        if not times:
            return
        fault = self.fault
        if fault is not None:
            level0, times = fault.apply(level0, times)
        for tap in self.taps:
            tap.on_edges(self, level0, times)
        held = self._times
        if not held:
            self._level = level0
            self._times = times
            return
        if times[0] < held[-1]:
            raise WireError(f"{self.name}: edges sent out of time order")
        # one block: the next starts at the level the last one ended at, or changes it there
        end_level = self._level ^ ((len(held) - 1) & 1)
        self._times = held + (times[1:] if level0 == end_level else times)

    def take(self) -> tuple[int, list[int]]:
        """Everything sent since the last take, as one block: (level0, times); no times when
        nothing was sent."""
        level, times = self._level, self._times
        if times:
            self._times = []
        return level, times


class ValueLine(Wire):
    """Values at instants (module docstring)."""

    kind = "values"

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.fault: ValueFault | None = None
        self.taps: list[ValueTap] = []
        self._events: list[tuple[int, Any]] = []
        # set by a source whose values for the step are still being made elsewhere (an ESC
        # binary's runner, hil_bridge/boards.py `Esc`): called once, by the next `take`
        self.pending: Callable[[], None] | None = None

    def send(self, t_ns: int, value: Any) -> None:
        """One value, taking effect at `t_ns`."""
        self.send_many([(t_ns, value)])

    def send_many(self, events: list[Any]) -> None:
        """Values in time order, each a (t_ns, value) pair."""
        fault = self.fault
        if fault is not None:
            events = fault.apply(events)
        if not events:
            return
        for tap in self.taps:
            tap.on_values(self, events)
        if self._events:
            self._events.extend(events)
        else:
            self._events = events

    def take(self) -> list[tuple[int, Any]]:
        """Every event sent since the last take, in order."""
        pending = self.pending
        if pending is not None:
            self.pending = None
            pending()
        events = self._events
        if events:
            self._events = []
        return events


class BodyLine(Wire):
    """The rigid body's state where it is measured (module docstring). The source sets
    `provider`, a function returning the state it has settled."""

    kind = "body"

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.provider: Callable[[], Any] | None = None

    def sample(self) -> Any:
        """The body's state now (what the airframe settled at the end of the last step)."""
        provider = self.provider
        if provider is None:
            raise WireError(f"{self.name}: nothing drives this line")
        return provider()
