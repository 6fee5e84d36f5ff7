"""The firmware model as a flight board behind a serial port, in real time; and its replay.

`kaylion board` (tools/hil_cmd.py): the ATmega328P model with the flight firmware
(`firmware_model.flight_firmware.FlightFirmware`), or with `--simavr` the flight binary on
simavr (`hil_bridge.simavr.SimavrFlightCpu`, the same pins), its one USART on a port: what arrives on the
port is its RXD (the VN-100's bytes, from `kaylion hil` or a real sensor), its TXD (the log
stream) goes out on the port at the firmware's baud, and on to an OpenLog model writing the
board's own card, as the real logger on that line would. Its sticks come from a PCTx stand-in
on a second port (`radio`: PCTx reports framed as `protocols.pctx.stream_frame`; each report's
channels go through a transmitter in trainer mode, the radio link and the Rx31d's SumPPM to
ICP1), or, without a radio, from the scenario's stick program through the same transmitter
and receiver. The four PWM pins end at `MotorPins`, which keeps the last compare each carries.

Wires, board side:

    uart_in.out->avr.rxd      avr.txd->uart_out.in      uart_out.also->openlog.rxi
    radio.out->transmitter.trainer (or the scenario's sticks)   transmitter.rf->rx31d.rf
    rx31d.ppm->avr.icp1       avr.oc0a->pins.oc0a ... avr.oc2b->pins.oc2b

`replay_board(capture)` flies the same wiring in emulated time from a capture's recorded RX
bytes and radio reports (at the times the firmware was given them), and returns what its TX
line carried: for a capture of this board, byte for byte what it sent.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from firmware_model.openlog_firmware import OpenLogDevice
from firmware_model.uart_sampling import SenderBaud
from firmware_model.usart import usart_setting_for
from hil_bridge.boards import PWM_PINS, FlightCpu, OpenLog
from hil_bridge.capture import Capture, CaptureWriter
from hil_bridge.endpoints import PctxIn, UartIn, UartOut
from hil_bridge.loop import Component, CoSimulation
from hil_bridge.radio import Rx31dReceiver, TrainerTransmitter, Transmitter
from hil_bridge.realtime import WallClock
from hil_bridge.wires import ByteLine, EdgeLine, ValueLine, Wire
from protocols import ppm

__all__ = ["MotorPins", "BoardSide", "wire_board", "replay_board", "CaptureFeed"]

VN100_BAUD = 115200


class MotorPins:
    """Where the board's PWM pins end: the number of edges each carried and its last level."""

    def __init__(self, name: str, pins: list[EdgeLine]) -> None:
        self.name = name
        self.pins = pins
        self.edges = [0, 0, 0, 0]

    def ports(self) -> dict[str, Wire]:
        return dict(zip(PWM_PINS, self.pins, strict=True))

    def start(self, t_ns: int) -> None:
        pass

    def finish(self, t_ns: int) -> None:
        pass

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        for ch, wire in enumerate(self.pins):
            _level, times = wire.take()
            self.edges[ch] += max(0, len(times) - 1)


class CaptureFeed:
    """Replays a capture's recorded chunks of one direction onto a wire, each in the step it
    was handed on in (its `at`; else the step its last byte falls in) and at its times, with
    no wall clock: the RX bytes onto a ByteLine, or the radio's PCTx bytes through `PctxIn`."""

    def __init__(self, name: str, chunks: list[Any], sink: Callable[[list[int], bytes], None],
                 wire: Wire) -> None:
        self.name = name
        self.chunks = chunks
        self.sink = sink
        self.wire = wire
        self._i = 0

    def ports(self) -> dict[str, Wire]:
        return {"out": self.wire}

    def start(self, t_ns: int) -> None:
        pass

    def finish(self, t_ns: int) -> None:
        pass

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        times: list[int] = []
        data = bytearray()
        chunks = self.chunks
        while self._i < len(chunks) and (chunks[self._i].at or chunks[self._i].times[-1] + 1) \
                <= t_end_ns:
            c = chunks[self._i]
            times.extend(c.times)
            data += c.data
            self._i += 1
        if times:
            self.sink(times, bytes(data))


@dataclass
class BoardSide:
    components: list[Component]
    firmware: Any  # FlightFirmware, or the binary on simavr (hil_bridge/simavr.py)
    openlog: OpenLogDevice
    uart_out: UartOut | None
    uart_in: UartIn | None
    radio: PctxIn | None
    pins: MotorPins
    tx_bytes: list[tuple[list[int], bytes]]  # what its TX line carried, block by block
    wires: dict[str, Wire]


class _TxRecorder:
    """A tap on the TX line keeping every block it carried."""

    def __init__(self, into: list[tuple[list[int], bytes]]) -> None:
        self.into = into

    def on_bytes(self, wire: Any, times: list[int], data: bytes) -> None:
        self.into.append((list(times), bytes(data)))


def wire_board(*, firmware: Any, openlog: OpenLogDevice, clock: WallClock,
               uart: Any = None, radio: Any = None,
               sticks: Callable[[int], list[float]] | None = None,
               channel_order: list[int] | None = None, rest_us: list[float] | None = None,
               capture: CaptureWriter | None = None, replay: Capture | None = None,
               lead_ns: int = 200_000) -> BoardSide:
    """The board side (module docstring). Real time on `uart` (and `radio`) ports, or, with
    `replay`, the capture's RX (and radio) chunks in emulated time. Sticks: the radio when
    there is one (or the capture has radio chunks), else `sticks` through `channel_order`."""
    s = firmware.settings
    setting = usart_setting_for(s.f_cpu_hz, s.baud)
    tx_baud = SenderBaud.of_avr(s.f_cpu_hz, setting.ubrr, setting.u2x)
    byte_ns = setting.byte_ns()
    vn_byte_ns = 10 * 1_000_000_000 // VN100_BAUD
    rxd = ByteLine("uart_in.out->avr.rxd", SenderBaud(VN100_BAUD))
    txd = ByteLine("avr.txd->uart_out.in", tx_baud)
    log = ByteLine("uart_out.also->openlog.rxi", tx_baud)
    icp1 = EdgeLine("rx31d.ppm->avr.icp1")
    rf = ValueLine("transmitter.rf->rx31d.rf")
    pins = [EdgeLine(f"avr.{p}->pins.{p}") for p in PWM_PINS]
    fmt = ppm.PpmFormat(channels=s.ppm_channels)
    tx_blocks: list[tuple[list[int], bytes]] = []
    txd.taps.append(_TxRecorder(tx_blocks))
    realtime = replay is None
    uart_in = uart_out = None
    radio_in = None
    parts: list[Component] = []
    if replay is None:
        uart_in = UartIn("uart_in", rxd, uart, clock, vn_byte_ns, lead_ns=lead_ns,
                         capture=capture)
        parts.append(uart_in)
    else:
        parts.append(CaptureFeed("uart_in", replay.chunks_of("rx"), rxd.send, rxd))
    has_radio = radio is not None or (replay is not None and bool(replay.chunks_of("radio")))
    if has_radio:
        trainer = ValueLine("radio.out->transmitter.trainer")
        radio_in = PctxIn("radio", trainer, radio, clock, lead_ns=lead_ns, capture=capture,
                          realtime=realtime)
        if replay is None:
            parts.append(radio_in)
        else:
            feed_in = radio_in
            parts.append(CaptureFeed("radio", replay.chunks_of("radio"),
                                     lambda t, d: feed_in.feed(t[-1], d), trainer))
        parts.append(TrainerTransmitter("transmitter", rest_us or [1500.0] * fmt.channels,
                                        fmt.frame_ns, trainer, rf))
    else:
        if sticks is None or channel_order is None:
            raise ValueError("wire_board: sticks and channel_order, or a radio")
        parts.append(Transmitter("transmitter", sticks, channel_order, fmt.frame_ns, rf))
    parts.append(Rx31dReceiver("rx31d", fmt, rf, icp1))
    parts.append(FlightCpu("avr", firmware, rxd, icp1, txd, pins))
    if replay is None:
        uart_out = UartOut("uart_out", txd, uart, clock, byte_ns, also=log, capture=capture)
        uart_out.realtime = False  # the bytes are due when the step ends: written at once
        parts.append(uart_out)
    else:
        parts.append(_Pass("uart_out", txd, log))
    parts.append(OpenLog("openlog", openlog, log))
    motor_pins = MotorPins("pins", pins)
    parts.append(motor_pins)
    wires: dict[str, Wire] = {}
    for c in parts:
        for w in c.ports().values():
            wires[w.name] = w
    return BoardSide(parts, firmware, openlog, uart_out, uart_in, radio_in, motor_pins,
                     tx_blocks, wires)


class _Pass:
    """The TX line's far end in a replay: the bytes go on to the OpenLog."""

    def __init__(self, name: str, wire: ByteLine, also: ByteLine) -> None:
        self.name = name
        self.wire = wire
        self.also = also

    def ports(self) -> dict[str, Wire]:
        return {"in": self.wire, "also": self.also}

    def start(self, t_ns: int) -> None:
        pass

    def finish(self, t_ns: int) -> None:
        pass

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        times, data = self.wire.take()
        if times:
            self.also.send(times, data)


def replay_board(board: BoardSide, duration_ns: int, step_ns: int) -> tuple[list[int], bytes]:
    """Fly `board` (wired with `replay=`) for `duration_ns`; its TX line's (times, bytes)."""
    CoSimulation(board.components, step_ns).run(duration_ns)
    times: list[int] = []
    data = bytearray()
    for t, d in board.tx_bytes:
        times.extend(t)
        data += d
    return times, bytes(data)
