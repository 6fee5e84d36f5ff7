"""Hardware in the loop, the PC side: the emulated vehicle driving a flight board on a serial
port, in real time.

The arrangement (what a KayLion owner wires up): the VN-100 is unplugged and a 3.3 V USB-serial
adapter takes its place, its TX on the board's RXD (PD0) and its RX on the board's TXD (PD1,
the line the OpenLog would listen to). The PC runs the plant, the VN-100 model, the ESCs and
the motors; it sends the VN-100's packets on the adapter at their sample instants and reads the
board's log stream back, whose records' motor commands drive the emulated ESCs
(hil_bridge/boardlink.py). The sticks reach the board through its own receiver: from the
pilot's transmitter, or from the PC through a PCTx on the transmitter's trainer port, carrying
the scenario's sticks or the ground station's height hold.

Wires, PC side (hil_bridge/kaylion.py's, the flight CPU replaced by the board at the far end
of the adapter):

    airframe.body->vn100.mount       vn100.tx->adapter_out.in   (to the board's RXD)
    adapter_in.out->board.txd        (from the board's TXD)     board.log->openlog.rxi
    board.oc0a->esc1 ... board.oc2b->esc4     esc1.gate->airframe.motor1 ...
    airframe.body->groundstation.vicon   groundstation.pctx->transmitter.trainer
    transmitter.rf->pctx.in          (to the PCTx)

Real time: each 5 ms step, `adapter_out` sends the step's VN-100 packet when the wall clock
reaches it, and `adapter_in` reads what the board sent `lead_ns` before the step's end; the
rest of the step (the ESCs, the plant, the next sample) runs in that margin
(hil_bridge/realtime.py, hil_bridge/endpoints.py). `HilRun.report()` is the link report.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.openlog_firmware import OpenLogDevice
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import SenderBaud
from firmware_model.usart import usart_setting_for
from hil_bridge.airframe import Airframe, Disturbance, MotorFailure
from hil_bridge.boardlink import BoardLink
from hil_bridge.boards import Esc, OpenLog
from hil_bridge.capture import CaptureWriter
from hil_bridge.endpoints import PctxOut, UartIn, UartOut
from hil_bridge.loop import Component
from hil_bridge.radio import GroundStation, HeightHold, Transmitter
from hil_bridge.realtime import WallClock
from hil_bridge.vn100 import Vn100Sensor
from hil_bridge.wires import BodyLine, ByteLine, EdgeLine, ValueLine, Wire
from plant.sensors import Vn100Model
from plant.simulator import Plant
from protocols import ppm

__all__ = ["HilSide", "wire_pc_side", "VN100_BAUD", "NO_RECORDS_S"]

VN100_BAUD = 115200
OPENLOG_POWERED_BEFORE_NS = 5_000_000_000  # longer than any OpenLog boot
NO_RECORDS_S = 2.0  # "no log records from the board in 2 s" is said plainly


@dataclass
class HilSide:
    components: list[Component]
    vn100: Vn100Sensor
    adapter_out: UartOut
    adapter_in: UartIn
    board: BoardLink
    openlog: OpenLogDevice
    airframe: Airframe
    escs: list[Esc]
    pctx: PctxOut | None
    transmitter: Transmitter | None
    wires: dict[str, Wire]
    clock: WallClock
    imu_timeout_ms: int  # the firmware's: a longer wait between packets trips its failsafe

    def report(self) -> dict[str, Any]:
        """The link report: what went each way, lateness, latency, gaps."""
        out, inp, board = self.adapter_out, self.adapter_in, self.board
        port = out.port
        gaps = getattr(port, "gaps", [])
        first = inp.first_byte_ns
        return {
            "packets_sent": self.vn100.packets,
            "bursts_sent": out.bursts,
            "bytes_sent": out.bytes_sent,
            "bytes_unsent_port_down": out.bytes_unsent,
            "late_packets": out.late,
            "send_jitter_ms": out.jitter.report(),
            "longest_send_gap_ms": out.longest_gap_ns * 1e-6,
            "imu_timeout_ms": self.imu_timeout_ms,
            "bytes_received": inp.bytes_received,
            "first_byte_s": None if first is None else first * 1e-9,
            "longest_silence_ms": inp.longest_silence_ns * 1e-6,
            "records_received": len(board.records),
            "crc_failures": board.crc_failures,
            "bytes_skipped": board.bytes_skipped,
            "log_headers": board.headers,
            "latency_ms": board.latency.report(),
            "latency_ambiguous_records": board.latency_ambiguous,
            "port_gaps_s": [[a, b] for a, b in gaps],
            "pctx_reports": None if self.pctx is None else self.pctx.reports,
            "openlog": dataclasses.asdict(self.openlog.stats),
            "cpu_share": self.clock.cpu_share(),
        }


def wire_pc_side(*, plant: Plant, sensor: Vn100Model, settings: FirmwareSettings,
                 escs: list[Attiny13aEsc], openlog: OpenLogDevice, uart: Any, clock: WallClock,
                 step_ns: int, truth_every_ns: int,
                 sticks: Callable[[int], list[float]] | None = None,
                 channel_order: list[int] | None = None, pctx_port: Any = None,
                 pctx_hid: Any = None, height_hold: HeightHold | None = None,
                 trainer_adds_stick: bool = False, throttle_rest_us: float = 1000.0,
                 motor_failures: tuple[MotorFailure, ...] = (),
                 disturbances: tuple[Disturbance, ...] = (),
                 capture: CaptureWriter | None = None, lead_ns: int = 1_000_000) -> HilSide:
    """The PC side (module docstring). `uart` is the adapter's port; a PCTx on `pctx_port` (a
    serial stand-in) or `pctx_hid` (hidapi) carries the sticks, else the board has its own."""
    setting = usart_setting_for(settings.f_cpu_hz, settings.baud)
    board_baud = SenderBaud.of_avr(settings.f_cpu_hz, setting.ubrr, setting.u2x)
    board_byte_ns = setting.byte_ns()
    vn_byte_ns = 10 * 1_000_000_000 // VN100_BAUD
    mount = BodyLine("airframe.body->vn100.mount")
    to_board = ByteLine("vn100.tx->adapter_out.in", SenderBaud(VN100_BAUD))
    from_board = ByteLine("adapter_in.out->board.txd", board_baud)
    log = ByteLine("board.log->openlog.rxi", board_baud)
    pins = [EdgeLine(f"board.{p}->esc{i + 1}") for i, p in enumerate(("oc0a", "oc0b", "oc2a",
                                                                        "oc2b"))]
    gates = [ValueLine(f"esc{i + 1}.gate->airframe.motor{i + 1}") for i in range(4)]
    bodies = [mount]
    parts: list[Component] = []
    transmitter = pctx = None
    if pctx_port is not None or pctx_hid is not None:
        if sticks is None or channel_order is None:
            raise ValueError("wire_pc_side: a PCTx needs the stick program and channel order")
        trainer = None
        if height_hold is not None:
            vicon = BodyLine("airframe.body->groundstation.vicon")
            trainer = ValueLine("groundstation.pctx->transmitter.trainer")
            bodies.append(vicon)
            parts.append(GroundStation("groundstation", height_hold, vicon, trainer))
        rf = ValueLine("transmitter.rf->pctx.in")
        fmt = ppm.PpmFormat(channels=settings.ppm_channels)
        transmitter = Transmitter("transmitter", sticks, channel_order, fmt.frame_ns, rf,
                                  trainer, trainer_adds_stick, throttle_rest_us)
        # a report each PCTx frame, written in the step its frame starts in: the UART
        # endpoints pace the step; the PCTx's own timer makes the PPM
        pctx = PctxOut("pctx", rf, clock, port=pctx_port, hid=pctx_hid, realtime=False,
                       capture=capture)
        parts += [transmitter, pctx]
    vn100 = Vn100Sensor("vn100", sensor, settings.imu_format, VN100_BAUD, mount, to_board,
                        step_ns)
    adapter_out = UartOut("adapter_out", to_board, uart, clock, vn_byte_ns, capture=capture)
    adapter_out.keep_sent = True
    adapter_in = UartIn("adapter_in", from_board, uart, clock, board_byte_ns, lead_ns=lead_ns,
                        capture=capture)
    board = BoardLink("board", settings, from_board, pins, log, sent=adapter_out)
    esc_parts = [Esc(f"esc{i + 1}", esc, pins[i], gates[i]) for i, esc in enumerate(escs)]
    airframe = Airframe("airframe", plant, gates, bodies, truth_every_ns=truth_every_ns,
                        motor_failures=motor_failures, disturbances=disturbances)
    # The OpenLog would have been powered with the board, and the board waits 1 s before it
    # logs: it is ready when the first byte comes, however late the PC joins the stream.
    ol = OpenLog("openlog", openlog, log, powered_before_ns=OPENLOG_POWERED_BEFORE_NS)
    parts += [vn100, adapter_out, adapter_in, board, ol, *esc_parts, airframe]
    wires: dict[str, Wire] = {}
    for c in parts:
        for w in c.ports().values():
            wires[w.name] = w
    return HilSide(parts, vn100, adapter_out, adapter_in, board, openlog, airframe, esc_parts,
                   pctx, transmitter, wires, clock, settings.imu_timeout_ms)
