"""The KayLion vehicle wired from its parts: which component sits on which wire, by name.

    airframe.body->vn100.mount        vn100.tx->avr.rxd (115,200 baud, exact)
    groundstation.pctx->transmitter.trainer     airframe.body->groundstation.vicon
    transmitter.rf->rx31d.rf          rx31d.ppm->avr.icp1 (SumPPM, 22.5 ms, 7 channels)
    avr.txd->openlog.rxi (the AVR's 111,111 baud)
    avr.oc0a->esc1  avr.oc0b->esc2  avr.oc2a->esc3  avr.oc2b->esc4 (488 Hz PWM)
    esc1.gate->airframe.motor1 ... esc4.gate->airframe.motor4 (each ESC's OCR0A)

The parts come made (device models, the stick program, the fault models): whoever builds the
vehicle (a scenario, tools/flight.py; a test) decides what they are; this module only names
the wires and puts each component on its ports. The ground station and its two wires are
there only with a height hold.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_model.openlog_firmware import OpenLogDevice
from firmware_model.uart_sampling import SenderBaud
from hil_bridge.airframe import Airframe, Disturbance, MotorFailure
from hil_bridge.boards import PWM_PINS, Esc, EscPins, FlightCpu, FlightCpuPins, OpenLog
from hil_bridge.loop import Component
from hil_bridge.radio import GroundStation, HeightHold, Rx31dReceiver, Transmitter
from hil_bridge.vn100 import Vn100Sensor
from hil_bridge.wires import BodyLine, ByteLine, EdgeLine, ValueLine, Wire
from plant.sensors import Vn100Model
from plant.simulator import Plant
from protocols import ppm

__all__ = ["KayLion", "wire_kaylion", "VN100_BAUD"]

VN100_BAUD = 115200  # the VN-100's own UART is crystal-exact


@dataclass
class KayLion:
    """The wired vehicle: its components in the order given to the loop, and every wire."""

    vn100: Vn100Sensor
    transmitter: Transmitter
    rx31d: Rx31dReceiver
    avr: FlightCpu
    escs: list[Esc]
    openlog: OpenLog
    airframe: Airframe
    ground_station: GroundStation | None
    wires: dict[str, Wire] = field(default_factory=dict)

    @property
    def components(self) -> list[Component]:
        parts: list[Component] = []
        if self.ground_station is not None:
            parts.append(self.ground_station)
        parts += [self.transmitter, self.rx31d, self.vn100, self.avr, self.openlog, *self.escs,
                  self.airframe]
        return parts


def wire_kaylion(*, plant: Plant, sensor: Vn100Model, imu_format: str, cpu: FlightCpuPins,
                 cpu_tx_baud: SenderBaud, escs: Sequence[EscPins], openlog: OpenLogDevice,
                 sticks: Callable[[int], list[float]], channel_order: list[int],
                 ppm_format: ppm.PpmFormat, step_ns: int, truth_every_ns: int,
                 height_hold: HeightHold | None = None, trainer_adds_stick: bool = False,
                 throttle_rest_us: float = 1000.0,
                 imu_fault: Any = None, radio_fault: Any = None,
                 motor_failures: tuple[MotorFailure, ...] = (),
                 disturbances: tuple[Disturbance, ...] = (),
                 esc_of_pin: tuple[int, ...] = (1, 2, 3, 4)) -> KayLion:
    """The KayLion vehicle from its parts (module docstring). `imu_fault` and `radio_fault`
    attach to `vn100.tx->avr.rxd` and `transmitter.rf->rx31d.rf`. `esc_of_pin` is the ESC
    (1..4) each of the AVR's PWM pins (oc0a, oc0b, oc2a, oc2b) is wired to: (1, 2, 3, 4) as
    built; another order is a harness wired wrong, the mixer's motor order permuted. `escs`
    are the ESC models, or anything with their pins (hil_bridge/boards.py `EscPins`: the
    binary on simavr, hil_bridge/simavr_esc.py)."""
    if sorted(esc_of_pin) != [1, 2, 3, 4]:
        raise ValueError(f"esc_of_pin: must order the ESCs 1..4, got {esc_of_pin!r}")
    mount = BodyLine("airframe.body->vn100.mount")
    imu_line = ByteLine("vn100.tx->avr.rxd", SenderBaud(VN100_BAUD))
    imu_line.fault = imu_fault
    rf = ValueLine("transmitter.rf->rx31d.rf")
    rf.fault = radio_fault
    ppm_line = EdgeLine("rx31d.ppm->avr.icp1")
    log_line = ByteLine("avr.txd->openlog.rxi", cpu_tx_baud)
    pins = [EdgeLine(f"avr.{pin}->esc{esc_of_pin[i]}") for i, pin in enumerate(PWM_PINS)]
    pin_of_esc = {esc: pins[i] for i, esc in enumerate(esc_of_pin)}
    gates = [ValueLine(f"esc{i + 1}.gate->airframe.motor{i + 1}") for i in range(4)]
    bodies = [mount]
    ground_station = None
    trainer = None
    if height_hold is not None:
        vicon = BodyLine("airframe.body->groundstation.vicon")
        trainer = ValueLine("groundstation.pctx->transmitter.trainer")
        bodies.append(vicon)
        ground_station = GroundStation("groundstation", height_hold, vicon, trainer)
    vehicle = KayLion(
        vn100=Vn100Sensor("vn100", sensor, imu_format, VN100_BAUD, mount, imu_line, step_ns),
        transmitter=Transmitter("transmitter", sticks, channel_order, ppm_format.frame_ns, rf,
                                trainer, trainer_adds_stick, throttle_rest_us),
        rx31d=Rx31dReceiver("rx31d", ppm_format, rf, ppm_line),
        avr=FlightCpu("avr", cpu, imu_line, ppm_line, log_line, pins),
        escs=[Esc(f"esc{i + 1}", esc, pin_of_esc[i + 1], gates[i]) for i, esc in enumerate(escs)],
        openlog=OpenLog("openlog", openlog, log_line),
        airframe=Airframe("airframe", plant, gates, bodies, truth_every_ns=truth_every_ns,
                          motor_failures=motor_failures, disturbances=disturbances),
        ground_station=ground_station,
    )
    for c in vehicle.components:
        for wire in c.ports().values():
            vehicle.wires[wire.name] = wire
    return vehicle
