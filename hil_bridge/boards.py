"""The vehicle's microcontrollers as components: the flight CPU, the four ESCs, the OpenLog.

Each wraps a chip that takes its inputs as timestamped wire events and is run to a time
(firmware_model/): these adapters only move the wires' bulk forms in and out.

- `FlightCpu`: anything with the flight CPU's pins (`FlightCpuPins`): the ATmega328P model
  (`firmware_model.flight_firmware.FlightFirmware`), or a simavr-run binary or a real board
  that offers the same calls. Ports `rxd` (ByteLine in), `icp1` (EdgeLine in), `txd` (ByteLine
  out) and `oc0a`, `oc0b`, `oc2a`, `oc2b` (EdgeLines out, motors 1..4).
- `Esc`: anything with an ESC's pins (`EscPins`): the ATtiny13A ESC model
  (`firmware_model.esc_attiny13a`), or its binary on simavr (hil_bridge/simavr_esc.py): its
  PWM command pin in (`pwm`), the OCR0A changes that drive its MOSFET's gate out (`gate`, a
  ValueLine).
- `OpenLog`: the OpenLog model (`firmware_model.openlog_firmware`) on the flight CPU's TX line
  (`rxi`), writing its SD card; powered on at start, off at finish.
"""

from __future__ import annotations

from typing import Any, Protocol

from firmware_model.openlog_firmware import OpenLogDevice
from hil_bridge.loop import Part
from hil_bridge.wires import ByteLine, EdgeLine, ValueLine, Wire

__all__ = ["FlightCpuPins", "EscPins", "FlightCpu", "Esc", "OpenLog", "PWM_PINS"]

PWM_PINS = ("oc0a", "oc0b", "oc2a", "oc2b")  # motors 1..4 (firmware_model/timers.py)


class FlightCpuPins(Protocol):
    """The flight CPU's interface, as the ATmega328P model offers it (firmware_model/
    atmega328p.py): inputs first, then `run_until`, which returns what left the chip."""

    def listen_to(self, sender: Any) -> Any: ...

    def uart_rx_block(self, times_ns: list[int], data: bytes) -> None: ...

    def icp1_edges(self, level0: int, times_ns: list[int]) -> None: ...

    def run_until(self, t_ns: int) -> Any: ...


class EscPins(Protocol):
    """An ESC's interface, as the ATtiny13A model offers it (firmware_model/esc_attiny13a.py):
    the command pin's waveform in, the gate's duty changes out."""

    duty_events: list[tuple[int, int]]

    def feed_pin(self, level0: int, times: list[int], until_ns: int) -> None: ...

    def advance(self, t_ns: int) -> None: ...

    def take_duty_events(self) -> list[tuple[int, int]]: ...


class FlightCpu(Part):
    """The flight CPU component (module docstring)."""

    def __init__(self, name: str, cpu: FlightCpuPins, rxd: ByteLine, icp1: EdgeLine,
                 txd: ByteLine, pwm: list[EdgeLine]) -> None:
        if len(pwm) != len(PWM_PINS):
            raise ValueError(f"FlightCpu: {len(PWM_PINS)} PWM pins, got {len(pwm)} wires")
        super().__init__(name)
        self.cpu = cpu
        self.rxd = rxd
        self.icp1 = icp1
        self.txd = txd
        self.pwm = pwm
        cpu.listen_to(rxd.baud)  # how its receiver reads the sender's baud

    def ports(self) -> dict[str, Wire]:
        ports: dict[str, Wire] = {"rxd": self.rxd, "icp1": self.icp1, "txd": self.txd}
        for pin, wire in zip(PWM_PINS, self.pwm, strict=True):
            ports[pin] = wire
        return ports

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        cpu = self.cpu
        rx_times, rx_data = self.rxd.take()
        if rx_times:
            cpu.uart_rx_block(rx_times, rx_data)
        level, edge_times = self.icp1.take()
        if edge_times:
            cpu.icp1_edges(level, edge_times)
        out = cpu.run_until(t_end_ns)
        if out.tx_times:
            self.txd.send(out.tx_times, out.tx_data)
        pin_levels, pin_times = out.pin_levels, out.pin_times
        pwm = self.pwm
        pwm[0].send(pin_levels[0], pin_times[0])
        pwm[1].send(pin_levels[1], pin_times[1])
        pwm[2].send(pin_levels[2], pin_times[2])
        pwm[3].send(pin_levels[3], pin_times[3])


class Esc(Part):
    """One ESC component (module docstring)."""

    def __init__(self, name: str, esc: EscPins, pwm: EdgeLine, gate: ValueLine) -> None:
        super().__init__(name)
        self.esc = esc
        self.pwm = pwm
        self.gate = gate
        self.duty_events = 0
        # An ESC that runs elsewhere (the binary on simavr, hil_bridge/simavr_esc.py) has its
        # window posted here and its reply collected when the gate is read, so the four ESCs'
        # runners run at once rather than in turn.
        self._posting: Any = esc if hasattr(esc, "post") else None

    def ports(self) -> dict[str, Wire]:
        return {"pwm": self.pwm, "gate": self.gate}

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        esc = self.esc
        level, times = self.pwm.take()
        posting = self._posting
        if posting is not None:
            posting.post(level, times, t_end_ns)
            self.gate.pending = self._collect
            return
        if times:
            esc.feed_pin(level, times, t_end_ns)
        else:
            esc.advance(t_end_ns)
        if esc.duty_events:
            events = esc.take_duty_events()
            self.duty_events += len(events)
            self.gate.send_many(events)

    def _collect(self) -> None:
        esc = self.esc
        self._posting.collect()
        if esc.duty_events:
            events = esc.take_duty_events()
            self.duty_events += len(events)
            self.gate.send_many(events)

    def finish(self, t_ns: int) -> None:
        gate = self.gate
        if gate.pending is not None:  # a run stopped between an ESC's post and its read
            gate.pending = None
            self._collect()


class OpenLog(Part):
    """The OpenLog component (module docstring)."""

    def __init__(self, name: str, device: OpenLogDevice, rxi: ByteLine,
                 powered_before_ns: int = 0) -> None:
        super().__init__(name)
        self.device = device
        self.rxi = rxi
        # An OpenLog powered up this long before the run starts (hardware in the loop: it came
        # up with the board, the PC joins later). Its clock runs that much ahead of the run's,
        # so that it boots in its own time before the first byte, all its times non-negative.
        self.powered_before_ns = powered_before_ns

    def ports(self) -> dict[str, Wire]:
        return {"rxi": self.rxi}

    def start(self, t_ns: int) -> None:
        self.device.power_on(t_ns)

    def finish(self, t_ns: int) -> None:
        self.device.power_off(t_ns + self.powered_before_ns)

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        dev = self.device
        ahead = self.powered_before_ns
        times, data = self.rxi.take()
        if times:
            if ahead:
                times = [t + ahead for t in times]
            dev.receive_block(times, data)
        dev.advance(t_end_ns + ahead)
