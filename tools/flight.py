"""One emulated flight of a scenario: the KayLion vehicle built from the scenario's parts and
flown on the co-simulation loop, from sticks and truth to the OpenLog card.

The scenario (tools/scenario.py) decides the parts: the vehicle's parameters, the firmware's
settings, the VN-100 model's, the stick program, the ground station's height hold, and the
fault models: IMU byte loss and corruption on `vn100.tx->avr.rxd`, PPM loss on the radio
link, motor failures and disturbances on the airframe; the ground station's position hold.
The vehicle is a build drawn from the vehicle file's `[imperfections]` spreads (with the
scenario's overrides; plant/imperfections.py) from the flight's seed: its motors, CG and ground
effect go to the plant, its VN-100's mounting, errors and vibration to the sensor model, each
ESC's clock to its ATtiny13A; `firmware_path` flies a firmware settings file in place of the
packaged one (`kaylion fly --firmware`, the files `kaylion tune` writes); `sticks` replaces the
scenario's stick program (`kaylion fly --replay-inputs`); `ideal=True` (or a scenario's `[imperfections] ideal = true`)
flies the chapter's symmetric vehicle. `esc_of_pin` wires the AVR's PWM pins to other ESCs (a
harness wired wrong). hil_bridge/kaylion.py wires them; hil_bridge/loop.py flies them in steps
of `plant_dt_ns` (5 ms by default). Everything random
draws from one numpy Generator seeded by the scenario (or `--seed`), and the build from a
stream of its own of the same seed (`plant.imperfections.build_rng`), so a scenario and seed give
the same card bytes and truth every time, and the ideal vehicle the flight it always gave.

The flight CPU is the firmware model (`board="model"`) or the flight firmware's binary built
with avr-gcc and run on simavr in its place (`board="simavr"`, tools/avr/board.py): the same
wires, the same calls; the four ESCs likewise (`escs="simavr"`: the ESC binary on simavr's
attiny13, each on its built clock).

`Flight(...).run()` returns a `FlightResult`: the card as a card reader sees it, the truth
rows, the stick frames that reached the receiver, and the vehicle with every component and
wire, for the reports. `clock=ComponentClock()` times each component for `kaylion bench`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

import plant as plant_pkg
from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.openlog_firmware import OpenLogDevice, SdCard, SdTiming
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import SenderBaud
from firmware_model.usart import usart_setting_for
from hil_bridge.airframe import Disturbance, MotorFailure
from hil_bridge.faults import FaultWindow, RadioLinkLoss, UartByteFaults
from hil_bridge.glitches import FaultChain, SecondBinaryOutput, SeparatorLoss
from hil_bridge.kaylion import VN100_BAUD, KayLion, wire_kaylion
from hil_bridge.loop import Component, ComponentClock, CoSimulation
from hil_bridge.radio import HeightHold, PositionHold
from hil_bridge.wires import ValueLine
from plant.calibration import hover_trim
from plant.imperfections import IDEAL, Imperfections, build_rng, draw, vn100_errors
from plant.sensors import Vn100Config, Vn100Model
from plant.simulator import TRUTH_COLUMNS, Plant
from protocols import openlog, ppm
from tools.hazards import EscapeRuns, card_config
from tools.scenario import CHANNELS, FIRMWARE_CHANNELS, REST_US, Scenario, ScenarioError

__all__ = ["Flight", "FlightResult", "ComponentClock", "DEFAULT_PLANT_RATE_HZ", "BOARDS",
           "card_config", "prepare_card", "vehicle_build"]

NS_PER_S: Final = 1_000_000_000
# The plant's step, matched to its dynamics: the fastest are the motors (t_m = 82 ms) and the
# attitude loop (about 1 Hz); RK4 at 5 ms with the step's mean duty is as close to a 5 kHz
# reference as 1 kHz is (python -m tools.plant_step_study), and the VN-100's 200 Hz samples
# fall on step boundaries, so each measures the truth at its own instant.
DEFAULT_PLANT_RATE_HZ: Final = 200
TRUTH_RATE_HZ: Final = 100
FIRMWARE_CHANNEL_NAMES: Final = dict(zip(FIRMWARE_CHANNELS, CHANNELS, strict=True))
BOARDS: Final = ("model", "simavr")  # what runs the flight firmware (module docstring)


@dataclass
class FlightResult:
    scenario: Scenario
    seed: int
    card: dict[str, bytes]
    log_name: str | None
    truth: list[tuple[float, ...]]
    truth_columns: tuple[str, ...]
    sticks: list[tuple[float, ...]]  # (t_s, widths...) per PPM frame the receiver got
    vehicle: KayLion
    firmware: Any  # FlightFirmware, or the binary (hil_bridge.simavr.SimavrFlightCpu)
    openlog: OpenLogDevice
    imu_faults: UartByteFaults
    radio_loss: RadioLinkLoss
    escape_runs: int = 0  # runs of the card's escape char on the log line (tools/hazards.py)
    separators_lost: int = 0  # PPM separator pulses the ppm_separator_loss fault removed
    binary_packets_added: int = 0  # by imu_binary_output, and how many held a `$`
    binary_packets_with_dollar: int = 0
    build: Imperfections = IDEAL
    summary: dict[str, Any] = field(default_factory=dict)


class StickRecorder:
    """A tap on the radio link: every frame that reached the receiver, (t_s, widths...)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def on_values(self, wire: ValueLine, events: list[tuple[int, Any]]) -> None:
        for t_ns, widths in events:
            self.rows.append((t_ns * 1e-9, *widths))


def sensor_config(scenario: Scenario, settings: FirmwareSettings) -> Vn100Config:
    """The VN-100 model's settings: the scenario's overrides, at the firmware's IMU rate."""
    overrides = dict(scenario.sensor)
    overrides.setdefault("rate_hz", float(settings.imu_rate_hz))
    try:
        return Vn100Config(**overrides)
    except TypeError as err:
        raise ScenarioError(f"{scenario.source}: sensor: {err}") from err
    except plant_pkg.PlantError as err:
        raise ScenarioError(f"{scenario.source}: sensor: {err}") from err


def firmware_settings(scenario: Scenario, path: str | None = None) -> FirmwareSettings:
    """The firmware settings (`path`, None: the packaged ones) with the scenario's overrides."""
    base = FirmwareSettings.load(path)
    if not scenario.firmware:
        return base
    try:
        return base.with_overrides(**scenario.firmware)
    except TypeError as err:
        raise ScenarioError(f"{scenario.source}: firmware: {err}") from err


def vehicle_build(scenario: Scenario, params: Any, seed: int, ideal: bool = False) -> Imperfections:
    """The vehicle a flight of `scenario` with `seed` flies: drawn from the vehicle's
    [imperfections] spreads with the scenario's overrides (plant/imperfections.py), or the
    ideal one (`ideal`, the scenario's `ideal = true`, or spreads that are all 0)."""
    overrides = dict(scenario.imperfections)
    if ideal or overrides.pop("ideal", False):
        return IDEAL
    spec = params.imperfections
    if overrides:
        try:
            spec = spec.with_overrides(scenario.source, overrides)
        except plant_pkg.PlantError as err:
            raise ScenarioError(str(err)) from err
    return IDEAL if spec.is_ideal else draw(spec, build_rng(seed))


def _hover_stick_us(params: Any) -> float:
    """The throttle width a ground station would start from: trim duty at full charge."""
    trim = hover_trim(params, 1.0)
    duty = trim.duty if trim is not None else 0.8
    # The firmware maps 1000..2000 us onto 0..battery_nominal_mv, then mV -> duty.
    return 1000.0 + 1000.0 * duty


def stick_program(scenario: Scenario) -> Callable[[int], list[float]]:
    """The pilot's hands: every channel's stick width (us) at t_ns, in CHANNELS order."""
    def sticks(t_ns: int) -> list[float]:
        t_s = t_ns * 1e-9
        return [scenario.stick_us(ch, t_s) for ch in CHANNELS]

    return sticks


def _windows(scenario: Scenario, kind: str) -> tuple[FaultWindow, ...]:
    return tuple(FaultWindow(f.start_s, f.end_s, f.rate) for f in scenario.faults_of(kind))


def channel_order(settings: FirmwareSettings) -> list[int]:
    """The receiver's channels (the firmware's channel map) as indices into CHANNELS."""
    return [CHANNELS.index(FIRMWARE_CHANNEL_NAMES[name]) for name in settings.channel_map]


def prepare_card(card: SdCard, baud: int, overrides: dict[str, int] | None = None) -> SdCard:
    """A new card is prepared as a user would: a CONFIG.TXT at the firmware's baud (OpenLog
    at its factory 9600 would read nothing), escape detection off (`card_config`). OpenLog
    rewrites it at boot in its own format, with the other fields from its EEPROM."""
    if openlog.CONFIG_FILE_NAME not in card.files:
        card.write_file(openlog.CONFIG_FILE_NAME,
                        openlog.config_file_bytes(card_config(baud, overrides)))
    return card


def height_hold(scenario: Scenario, params: Any) -> HeightHold | None:
    """The scenario's ground-station height hold, its feed-forward from the vehicle's trim
    when the scenario gives none."""
    pilot = scenario.pilot
    if pilot is None:
        return None
    position = PositionHold(pilot.position_kp_us_per_m, pilot.position_ki_us_per_m_s,
                            pilot.position_kd_us_per_m_s, pilot.position_limit_us
                            ) if pilot.position_hold else None
    return HeightHold(pilot.start_s, pilot.end_s, pilot.target_m, pilot.rate_hz,
                      pilot.kp_us_per_m, pilot.ki_us_per_m_s, pilot.kd_us_per_m_s,
                      pilot.hover_us if pilot.hover_us is not None else _hover_stick_us(params),
                      position)


def airframe_faults(scenario: Scenario) -> tuple[tuple[MotorFailure, ...],
                                                 tuple[Disturbance, ...]]:
    """The scenario's motor failures and disturbances, as the airframe takes them."""
    return (tuple(MotorFailure(f.motor, f.start_s, f.end_s, f.health)
                  for f in scenario.faults_of("motor_failure")),
            tuple(Disturbance(d.kind, d.start_s, d.duration_s, d.vector)
                  for d in scenario.disturbances))


class Flight:
    """Build and run one flight of `scenario` (module docstring)."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None,
                 duration_s: float | None = None, card: SdCard | None = None,
                 openlog_eeprom: bytearray | None = None,
                 plant_dt_ns: int = NS_PER_S // DEFAULT_PLANT_RATE_HZ,
                 vehicle_path: str | None = None, sd_timing: SdTiming | None = None,
                 clock: ComponentClock | None = None, batch_isrs: bool = True,
                 ideal: bool = False, esc_of_pin: tuple[int, ...] = (1, 2, 3, 4),
                 board: str = "model", escs: str = "model",
                 firmware_path: str | None = None,
                 sticks: Callable[[int], list[float]] | None = None) -> None:
        if board not in BOARDS:
            raise ValueError(f"board must be one of {BOARDS}, got {board!r}")
        if escs not in BOARDS:
            raise ValueError(f"escs must be one of {BOARDS}, got {escs!r}")
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else seed
        self.duration_ns = int(round((duration_s or scenario.duration_s) * NS_PER_S))
        self.dt_ns = plant_dt_ns
        self.clock = clock
        self.params = plant_pkg.load_vehicle(vehicle_path)
        self.settings = s = firmware_settings(scenario, firmware_path)
        self.build = b = vehicle_build(scenario, self.params, self.seed, ideal)
        self.rng = np.random.default_rng(self.seed)
        self.plant = Plant(self.params, dt_s=plant_dt_ns * 1e-9, soc0=scenario.battery_soc,
                           build=b)
        self.sensor = Vn100Model(sensor_config(scenario, s), self.rng,
                                 vn100_errors(b, self.params))
        self.board = board
        self.esc_kind = escs
        if escs == "simavr":
            from tools.avr.board import simavr_escs

            esc_parts: list[Any] = simavr_escs([b.esc_f_cpu_hz(i) for i in range(4)])
        else:
            esc_parts = [Attiny13aEsc(f_cpu_hz=b.esc_f_cpu_hz(i)) for i in range(4)]
        if board == "simavr":
            from tools.avr.board import simavr_flight_cpu

            self.firmware: Any = simavr_flight_cpu(s)
        else:
            # batch_isrs=False: every ISR through the chip's arbitration one at a time, for checks
            self.firmware = FlightFirmware(s, batch_isrs=batch_isrs)
        self.card = prepare_card(card if card is not None else SdCard(), s.baud,
                                 scenario.openlog)
        setting = usart_setting_for(s.f_cpu_hz, s.baud)
        tx_baud = SenderBaud.of_avr(s.f_cpu_hz, setting.ubrr, setting.u2x)
        # the only draw before the flight: OpenLog's card-stall generator's seed
        self.openlog = OpenLogDevice(self.card, tx_baud, eeprom=openlog_eeprom,
                                     timing=sd_timing, seed=int(self.rng.integers(2**31)))
        pilot = scenario.pilot
        failures, disturbances = airframe_faults(scenario)
        self.imu_faults = UartByteFaults(self.rng, loss=_windows(scenario, "imu_byte_loss"),
                                         corruption=_windows(scenario, "imu_corruption"))
        self.radio_loss = RadioLinkLoss(_windows(scenario, "ppm_loss"))
        # the hazards' fault models (hil_bridge/glitches.py), only where the scenario has them
        self.separator_loss = SeparatorLoss(self.rng, _windows(scenario, "ppm_separator_loss"))
        self.second_output = SecondBinaryOutput(
            self.rng, _windows(scenario, "imu_binary_output"), 10 * NS_PER_S // VN100_BAUD)
        imu_fault: Any = self.imu_faults if self.imu_faults.windows else None
        if self.second_output.windows:
            imu_fault = (self.second_output if imu_fault is None
                         else FaultChain(self.second_output, imu_fault))
        self.vehicle = wire_kaylion(
            plant=self.plant, sensor=self.sensor, imu_format=s.imu_format, cpu=self.firmware,
            cpu_tx_baud=tx_baud,
            escs=esc_parts,
            openlog=self.openlog,
            sticks=sticks if sticks is not None else stick_program(scenario),
            channel_order=channel_order(s),
            ppm_format=ppm.PpmFormat(channels=s.ppm_channels), step_ns=plant_dt_ns,
            truth_every_ns=NS_PER_S // TRUTH_RATE_HZ,
            height_hold=height_hold(scenario, self.params),
            trainer_adds_stick=pilot is not None and pilot.add_sticks,
            throttle_rest_us=float(REST_US["throttle"]),
            # attached only where the scenario has windows: a clean wire pays nothing
            imu_fault=imu_fault,
            radio_fault=self.radio_loss if self.radio_loss.windows else None,
            motor_failures=failures, disturbances=disturbances, esc_of_pin=esc_of_pin)
        if self.separator_loss.windows:
            self.vehicle.wires["rx31d.ppm->avr.icp1"].fault = self.separator_loss
        self.sticks = StickRecorder()
        self.vehicle.transmitter.rf.taps.append(self.sticks)
        # the log line's escape-char runs (OpenLog's default three when the card has none)
        on_card = card_config(s.baud, scenario.openlog)
        self.escape_runs = EscapeRuns(on_card.escape_char, on_card.escape_count or 3)
        self.vehicle.openlog.rxi.taps.append(self.escape_runs)
        self.extra: list[Component] = []
        self.simulation = CoSimulation(self.vehicle.components, plant_dt_ns)

    def add(self, *components: Component) -> None:
        """More components for the flight (a sensor, a radio on a wire of their own), before
        `run`: the loop finds their place from their wires."""
        self.extra.extend(components)
        self.simulation = CoSimulation([*self.vehicle.components, *self.extra], self.dt_ns)

    @property
    def escs(self) -> list[Any]:
        """The ESCs: the models (Attiny13aEsc) or, `escs="simavr"`, the binaries (SimavrEsc)."""
        return [esc.esc for esc in self.vehicle.escs]

    def run(self, progress: Callable[[float], None] | None = None) -> FlightResult:
        """Fly the whole duration; the card, truth and every component."""
        try:
            self.simulation.run(self.duration_ns, progress, self.clock)
        finally:
            if self.board == "simavr":
                self.firmware.finish()
            if self.esc_kind == "simavr":
                for esc in self.escs:
                    esc.finish()
        v = self.vehicle
        return FlightResult(
            scenario=self.scenario, seed=self.seed, card=self.card.snapshot(),
            log_name=self.openlog.log_name, truth=v.airframe.truth,
            truth_columns=TRUTH_COLUMNS, sticks=self.sticks.rows, vehicle=v,
            firmware=self.firmware, openlog=self.openlog, imu_faults=self.imu_faults,
            radio_loss=self.radio_loss, escape_runs=self.escape_runs.runs,
            separators_lost=self.separator_loss.separators_lost,
            binary_packets_added=self.second_output.packets_added,
            binary_packets_with_dollar=self.second_output.packets_with_dollar,
            build=self.build)
