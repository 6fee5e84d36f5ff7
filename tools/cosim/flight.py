"""One emulated flight: the KayLion loop from sticks and truth to the OpenLog card.

    plant --truth--> VN-100 model --packets--> ImuLink --RX bytes--> FlightFirmware
    sticks/pilot --> PpmTransmitter --PPM edges (ICP1)-------------> FlightFirmware
    FlightFirmware --PWM pin edges (OC0A/OC0B/OC2A/OC2B)--> 4 x Attiny13aEsc --OCR0A--> duty
    duty x battery --> motors --> plant                 FlightFirmware --TX bytes--> OpenLog

Components meet only at these wires, each event stamped with its integer-ns time; none reads
another's state. The plant advances in fixed steps (`plant_dt_ns`); in each step every wire
delivers the events due inside it, the firmware and the ESCs run to the step's end, and the
plant integrates with the MOSFET duties held over the step. Everything random draws from one
numpy Generator seeded by the scenario (or `--seed`), so a scenario and seed give the same
card bytes and truth every time.

The ESC's MOSFET duty is its OCR0A in fast PWM (`protocols.pwm.ESC_TIMER0`): high for OCR+1
of 256 ticks, and OCR0A = 0 disconnects the pin (the ESC model's convention for "off").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import plant as plant_pkg
from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.flight import FlightFirmware
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import ReceiverTiming, SenderBaud
from firmware_model.usart import usart_setting_for
from plant.calibration import hover_trim
from plant.sensors import Vn100Config, Vn100Model
from plant.simulator import TRUTH_COLUMNS, Plant
from protocols import openlog, ppm
from tools.cosim.links import AltitudePilot, ImuLink, PpmTransmitter, stick_widths
from tools.cosim.openlog_device import OpenLogDevice, SdCard, SdTiming
from tools.scenario import CHANNELS, Scenario, ScenarioError

NS_PER_S = 1_000_000_000
VN100_BAUD = 115200  # the VN-100's own UART is crystal-exact
FIRMWARE_CHANNEL_NAMES = dict(zip(("thr", "ail", "ele", "rud", "aux1", "aux2", "aux3"),
                                  CHANNELS, strict=True))


@dataclass
class FlightResult:
    scenario: Scenario
    seed: int
    card: dict[str, bytes]
    log_name: str | None
    truth: list[tuple[float, ...]]
    truth_columns: tuple[str, ...]
    firmware: FlightFirmware
    openlog: OpenLogDevice
    imu_link: ImuLink
    ppm_tx: PpmTransmitter
    esc_events: int
    sticks: list[tuple[float, ...]]  # (t_s, widths...) per PPM frame sent
    summary: dict[str, Any] = field(default_factory=dict)


def _sensor_config(scenario: Scenario, settings: FirmwareSettings) -> Vn100Config:
    overrides = dict(scenario.sensor)
    overrides.setdefault("rate_hz", float(settings.imu_rate_hz))
    try:
        return Vn100Config(**overrides)
    except TypeError as err:
        raise ScenarioError(f"{scenario.source}: sensor: {err}") from err
    except plant_pkg.PlantError as err:
        raise ScenarioError(f"{scenario.source}: sensor: {err}") from err


def _firmware_settings(scenario: Scenario) -> FirmwareSettings:
    base = FirmwareSettings.load()
    if not scenario.firmware:
        return base
    try:
        return base.with_overrides(**scenario.firmware)
    except TypeError as err:
        raise ScenarioError(f"{scenario.source}: firmware: {err}") from err


def _hover_stick_us(params, settings: FirmwareSettings) -> float:
    """The throttle width a ground station would start from: trim duty at full charge."""
    trim = hover_trim(params, 1.0)
    duty = trim.duty if trim is not None else 0.8
    # The firmware maps 1000..2000 us onto 0..battery_nominal_mv, then mV -> duty.
    return 1000.0 + 1000.0 * duty


class Flight:
    """Build and run one flight of `scenario`."""

    def __init__(self, scenario: Scenario, *, seed: int | None = None,
                 duration_s: float | None = None, card: SdCard | None = None,
                 openlog_eeprom: bytearray | None = None, plant_dt_ns: int = 1_000_000,
                 vehicle_path: str | None = None, sd_timing: SdTiming | None = None) -> None:
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else seed
        self.duration_ns = int(round((duration_s or scenario.duration_s) * NS_PER_S))
        self.dt_ns = plant_dt_ns
        self.params = plant_pkg.load_vehicle(vehicle_path)
        self.settings = _firmware_settings(scenario)
        s = self.settings
        self.rng = np.random.default_rng(self.seed)
        self.plant = Plant(self.params, dt_s=plant_dt_ns * 1e-9, soc0=scenario.battery_soc)
        self.sensor = Vn100Model(_sensor_config(scenario, s), self.rng)
        self.firmware = FlightFirmware(s)
        rx = usart_setting_for(s.f_cpu_hz, s.baud)
        self.imu_link = ImuLink(scenario, s.imu_format, VN100_BAUD,
                                ReceiverTiming(s.f_cpu_hz, rx.ubrr, rx.u2x), self.rng)
        fmt = ppm.PpmFormat(channels=s.ppm_channels)
        self.ppm_tx = PpmTransmitter(scenario, fmt, first_frame_ns=fmt.frame_ns)
        self._channel_order = [CHANNELS.index(FIRMWARE_CHANNEL_NAMES[name])
                               for name in s.channel_map]
        self.escs = [Attiny13aEsc() for _ in range(4)]
        self.card = card if card is not None else SdCard()
        if openlog.CONFIG_FILE_NAME not in self.card.files:
            # A new card is prepared as a user would: a CONFIG.TXT at the firmware's baud
            # (OpenLog at its factory 9600 would read nothing). OpenLog rewrites it at boot
            # in its own format, with the other fields from its EEPROM.
            self.card.write_file(openlog.CONFIG_FILE_NAME, openlog.config_file_bytes(
                openlog.OpenLogConfig(baud=s.baud)))
        self.openlog = OpenLogDevice(self.card, SenderBaud.of_avr(s.f_cpu_hz, rx.ubrr, rx.u2x),
                                     eeprom=openlog_eeprom, timing=sd_timing,
                                     seed=int(self.rng.integers(2**31)))
        self.pilot = None
        if scenario.pilot is not None:
            hover = scenario.pilot.hover_us
            self.pilot = AltitudePilot(scenario.pilot, hover if hover is not None
                                       else _hover_stick_us(self.params, s))
        self._pilot_throttle: float | None = None
        self._esc_duty = [0.0, 0.0, 0.0, 0.0]
        self._esc_events = 0
        self._pwm_level = [0, 0, 0, 0]
        self._sticks: list[tuple[float, ...]] = []
        self._truth: list[tuple[float, ...]] = []

    def _widths(self, t_ns: int) -> list[float]:
        widths = stick_widths(self.scenario, self.pilot, self._pilot_throttle, t_ns)
        ordered = [widths[i] for i in self._channel_order]
        self._sticks.append((t_ns * 1e-9, *ordered))
        return ordered

    def run(self, progress: Callable[[float], None] | None = None,
            truth_rate_hz: int = 100) -> FlightResult:
        plant, fw, sc = self.plant, self.firmware, self.scenario
        dt = self.dt_ns
        truth_every = NS_PER_S // truth_rate_hz
        next_truth = 0
        self.openlog.power_on(0)
        motor_faults = sc.faults_of("motor_failure")
        t = 0
        steps = self.duration_ns // dt
        report_every = max(1, steps // 200)
        for step in range(steps):
            t_end = t + dt
            state = plant.state
            if t >= next_truth:
                self._truth.append(plant.truth_row())
                next_truth += truth_every
            # Pilot (ground station) and faults act on what they see at the step's start.
            if self.pilot is not None:
                self._pilot_throttle = self.pilot.throttle_us(
                    t, -state.position_m[2], -_vertical_speed_ned(state))
            t_s = t * 1e-9
            for f in motor_faults:
                health = f.health if f.active(t_s) else 1.0
                if plant.motor_health[f.motor - 1] != health:
                    plant.set_motor_health(f.motor - 1, health)
            # Wires into the flight CPU.
            for sample in self.sensor.update(state):
                fw.uart_rx_bytes(self.imu_link.bytes_for(sample, fw.time_ns))
            for t_edge, level in self.ppm_tx.edges_until(t_end, self._widths):
                fw.ppm_edge(max(t_edge, fw.time_ns), level)
            out = fw.run_until(t_end)
            for t_tx, byte in out.tx:
                self.openlog.receive(t_tx, byte)
            self.openlog.advance(t_end)
            # PWM pins into the ESCs, the ESCs' OCR0A into the MOSFET duty.
            for ch, esc in enumerate(self.escs):
                for t_e, level in fw.pin_edges(ch, t, t_end):
                    if level != self._pwm_level[ch]:
                        self._pwm_level[ch] = level
                        esc.feed_edge(t_e, level)
                esc.advance(t_end)
                events = esc.take_duty_events()
                if events:
                    self._esc_events += len(events)
                    ocr = events[-1][1]
                    self._esc_duty[ch] = 0.0 if ocr == 0 else (ocr + 1) / 256.0
            force, moment = _disturbance(sc, t_s)
            plant.step(tuple(self._esc_duty), wind_force_n=force, wind_moment_nm=moment)
            t = t_end
            if progress is not None and step % report_every == 0:
                progress(step / steps)
        self._truth.append(plant.truth_row())
        self.openlog.power_off(t)
        if progress is not None:
            progress(1.0)
        return FlightResult(
            scenario=sc, seed=self.seed, card=self.card.snapshot(),
            log_name=self.openlog.log_name, truth=self._truth, truth_columns=TRUTH_COLUMNS,
            firmware=fw, openlog=self.openlog, imu_link=self.imu_link, ppm_tx=self.ppm_tx,
            esc_events=self._esc_events, sticks=self._sticks)


def _vertical_speed_ned(state) -> float:
    """d(z)/dt in NED from body velocity and attitude (positive down)."""
    import math

    u, v, w = state.velocity_body_m_s
    phi, theta, _ = state.euler_rad
    return (-math.sin(theta) * u + math.cos(theta) * math.sin(phi) * v
            + math.cos(theta) * math.cos(phi) * w)


def _disturbance(sc: Scenario, t_s: float) -> tuple[tuple[float, float, float],
                                                    tuple[float, float, float]]:
    fx = fy = fz = mx = my = mz = 0.0
    for d in sc.disturbances:
        if d.active(t_s):
            if d.kind == "gust":
                fx, fy, fz = fx + d.vector[0], fy + d.vector[1], fz + d.vector[2]
            else:
                mx, my, mz = mx + d.vector[0], my + d.vector[1], mz + d.vector[2]
    return (fx, fy, fz), (mx, my, mz)
