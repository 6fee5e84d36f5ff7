"""A flight of a scenario, straightforwardly: every device called every plant step through its
plainest path, with no wires, components or loop machinery. The emulator's one loop
(hil_bridge/loop.py over the wiring of hil_bridge/kaylion.py, built by tools/flight.py) must
give the same card bytes, truth and counters.

The vehicle is the scenario's build (`tools.flight.vehicle_build`: the same draw from the
seed), given to the plant, the VN-100 model and each ESC's clock as the library's builder does.

What each step does, in order (the library's loop must do the same, in its own way):
truth row when due, the ground station's throttle (and its position hold's aileron and
elevator offsets) from the truth, the motors' health; the
VN-100's samples (`Vn100Model.update` on the truth), each a packet from protocols.vn100's
builders, sent byte by byte: lost or corrupted by the scenario's faults, read as the AVR's
receiver reads the VN-100's baud, held back to the firmware's clock when it has passed them;
the PPM frames starting in the step (none during a PPM-loss fault), with protocols.ppm's
encoder; the firmware run to the step's end; its TX bytes to the OpenLog a byte at a time
(tests/oracles/openlog.py); each PWM pin's changes to a reference ESC an edge at a time
(tests/oracles/esc.py); the MOSFET duties' time-weighted means to the plant.

The VN-100 link's misreading and late-byte clamping are done here, so the firmware it feeds
is not told the line's baud (its own misread counter stays 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import plant as plant_pkg
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.openlog_firmware import OpenLogDevice, SdCard
from firmware_model.uart_sampling import (
    ReceiverTiming,
    SenderBaud,
    analyse_link,
    received_byte,
)
from plant.calibration import hover_trim
from plant.imperfections import vn100_errors
from plant.sensors import Vn100Config, Vn100Model
from plant.simulator import Plant
from protocols import openlog, ppm, vn100
from tests.oracles.esc import ReferenceEsc
from tests.oracles.openlog import receive_byte
from tools.flight import vehicle_build
from tools.scenario import CHANNELS, FIRMWARE_CHANNELS, REST_US, Scenario

NS_PER_S = 1_000_000_000
VN100_BAUD = 115200
BINARY_KEYS = ("yaw_pitch_roll", "angular_rate", "accel")


@dataclass
class ReferenceFlight:
    card: dict[str, bytes]
    log_name: str | None
    truth: list[tuple[float, ...]]
    sticks: list[tuple[float, ...]]
    firmware: FlightFirmware
    openlog: OpenLogDevice
    escs: list[ReferenceEsc]
    counters: dict[str, int] = field(default_factory=dict)


def _settings(scenario: Scenario):
    from firmware_model.settings import FirmwareSettings

    base = FirmwareSettings.load()
    return base.with_overrides(**scenario.firmware) if scenario.firmware else base


def fly_reference(scenario: Scenario, plant_dt_ns: int = 5_000_000,
                  duration_s: float | None = None, ideal: bool = False) -> ReferenceFlight:
    """Fly `scenario` the plain way (module docstring); `ideal` as `tools.flight.Flight`'s."""
    s = _settings(scenario)
    rng = np.random.default_rng(scenario.seed)
    params = plant_pkg.load_vehicle(None)
    build = vehicle_build(scenario, params, scenario.seed, ideal)
    plant = Plant(params, dt_s=plant_dt_ns * 1e-9, soc0=scenario.battery_soc, build=build)
    sensor_cfg = dict(scenario.sensor)
    sensor_cfg.setdefault("rate_hz", float(s.imu_rate_hz))
    sensor = Vn100Model(Vn100Config(**sensor_cfg), rng, vn100_errors(build, params))
    fw = FlightFirmware(s)
    setting = fw.usart.setting
    card = SdCard()
    # the card as kaylion prepares it: the firmware's baud, escape detection off
    card.write_file(openlog.CONFIG_FILE_NAME, openlog.config_file_bytes(openlog.OpenLogConfig(
        **{"baud": s.baud, "escape_count": 0, **scenario.openlog})))
    ol = OpenLogDevice(card, SenderBaud.of_avr(s.f_cpu_hz, setting.ubrr, setting.u2x),
                       seed=int(rng.integers(2**31)))
    escs = [ReferenceEsc(f_cpu_hz=build.esc_f_cpu_hz(i)) for i in range(4)]
    rx = ReceiverTiming(s.f_cpu_hz, setting.ubrr, setting.u2x)
    verdict = analyse_link(SenderBaud(VN100_BAUD), rx)
    misread = None if verdict.data_ok and verdict.stop_ok else [
        received_byte(SenderBaud(VN100_BAUD), rx, b, next_start=True)[0] for b in range(256)]
    byte_ns = [((i + 1) * 10 * NS_PER_S) // VN100_BAUD for i in range(1024)]
    fmt = ppm.PpmFormat(channels=s.ppm_channels)
    names = dict(zip(FIRMWARE_CHANNELS, CHANNELS, strict=True))
    order = [CHANNELS.index(names[name]) for name in s.channel_map]
    pilot = scenario.pilot
    hover_us = None
    if pilot is not None:
        trim = hover_trim(params, 1.0)
        hover_us = pilot.hover_us if pilot.hover_us is not None else \
            1000.0 + 1000.0 * (trim.duty if trim is not None else 0.8)
    held = {"value": 1000.0, "integral": 0.0, "next": 0, "last": None,
            "i_fwd": 0.0, "i_right": 0.0, "ail": 0.0, "ele": 0.0}
    c = {"packets": 0, "bytes_sent": 0, "bytes_dropped": 0, "bytes_corrupted": 0,
         "bytes_misread": 0, "late_bytes": 0, "ppm_frames": 0, "ppm_frames_suppressed": 0,
         "esc_duty_events": 0}
    truth: list[tuple[float, ...]] = []
    sticks: list[tuple[float, ...]] = []
    duty = [0.0, 0.0, 0.0, 0.0]
    pin_level = [0, 0, 0, 0]
    busy_until = 0
    next_frame = fmt.frame_ns
    next_truth = 0
    ol.power_on(0)
    duration_ns = int(round((duration_s or scenario.duration_s) * NS_PER_S))
    t = 0
    for _ in range(duration_ns // plant_dt_ns):
        t_end = t + plant_dt_ns
        t_s = t * 1e-9
        if t >= next_truth:
            truth.append(plant.truth_row())
            next_truth += NS_PER_S // 100
        state = plant.state
        throttle = None
        if pilot is not None and pilot.start_s <= t_s < pilot.end_s:
            if t >= held["next"]:
                dt = 0.0 if held["last"] is None else t_s - held["last"]
                held["last"] = t_s
                held["next"] = t + int(NS_PER_S / pilot.rate_hz)
                u, v, w = state.velocity_body_m_s
                phi, theta, _ = state.euler_rad
                climb = -(-math.sin(theta) * u + math.cos(theta) * math.sin(phi) * v
                          + math.cos(theta) * math.cos(phi) * w)
                error = pilot.target_m(t_s) - (-state.position_m[2])
                held["integral"] = min(max(held["integral"] + error * dt, -5.0), 5.0)
                out = (hover_us + pilot.kp_us_per_m * error
                       + pilot.ki_us_per_m_s * held["integral"] - pilot.kd_us_per_m_s * climb)
                held["value"] = min(max(out, 1000.0), 2000.0)
                if pilot.position_hold:
                    x, y, _ = state.position_m
                    cs, sn = math.cos(state.euler_rad[2]), math.sin(state.euler_rad[2])
                    e_fwd, e_right = -(cs * x + sn * y), -(-sn * x + cs * y)
                    lim = pilot.position_limit_us
                    ki = pilot.position_ki_us_per_m_s
                    pd_f = pilot.position_kp_us_per_m * e_fwd - pilot.position_kd_us_per_m_s * u
                    pd_r = pilot.position_kp_us_per_m * e_right - pilot.position_kd_us_per_m_s * v
                    if abs(pd_f + ki * held["i_fwd"]) < lim:  # no wind-up at the limit
                        held["i_fwd"] = min(max(held["i_fwd"] + e_fwd * dt, -2.0), 2.0)
                    if abs(pd_r + ki * held["i_right"]) < lim:
                        held["i_right"] = min(max(held["i_right"] + e_right * dt, -2.0), 2.0)
                    fwd = pd_f + ki * held["i_fwd"]
                    right = pd_r + ki * held["i_right"]
                    held["ele"] = float(round(min(max(-fwd, -lim), lim)))
                    held["ail"] = float(round(min(max(right, -lim), lim)))
            throttle = held["value"]
        elif pilot is not None:
            held["last"] = None
            held["i_fwd"] = held["i_right"] = held["ail"] = held["ele"] = 0.0
        for f in scenario.faults_of("motor_failure"):
            health = f.health if f.active(t_s) else 1.0
            if plant.motor_health[f.motor - 1] != health:
                plant.set_motor_health(f.motor - 1, health)
        for sample in sensor.update(plant.state):
            values = sample.as_vn100_sample()
            if s.imu_format == "ascii":
                packet = vn100.build_ascii("VNYMR", [*values["yaw_pitch_roll"],
                                                     *values["mag_pres"][:3], *values["accel"],
                                                     *values["angular_rate"]])
            else:
                packet = vn100.build_binary({k: values[k] for k in BINARY_KEYS})
            c["packets"] += 1
            start = max(sample.time_ns, busy_until)
            busy_until = start + byte_ns[len(packet) - 1]
            floor_ns = fw.time_ns
            times, data = [], []
            for i, byte in enumerate(packet):
                t_byte = start + byte_ns[i]
                c["bytes_sent"] += 1
                at = t_byte * 1e-9
                lose = [f.rate for f in scenario.faults_of("imu_byte_loss") if f.active(at)]
                corrupt = [f.rate for f in scenario.faults_of("imu_corruption") if f.active(at)]
                if lose and rng.random() < lose[0]:
                    c["bytes_dropped"] += 1
                    continue
                if corrupt and rng.random() < corrupt[0]:
                    byte ^= 1 << int(rng.integers(8))
                    c["bytes_corrupted"] += 1
                if misread is not None:
                    c["bytes_misread"] += misread[byte] != byte
                    byte = misread[byte]
                if t_byte < floor_ns:
                    c["late_bytes"] += 1
                    t_byte = floor_ns
                times.append(t_byte)
                data.append(byte)
            fw.uart_rx_block(times, bytes(data))
        edges = []
        while next_frame < t_end:
            t0 = next_frame
            next_frame += fmt.frame_ns
            if any(f.active(t0 * 1e-9) for f in scenario.faults_of("ppm_loss")):
                c["ppm_frames_suppressed"] += 1
                continue
            widths = [scenario.stick_us(ch, t0 * 1e-9) for ch in CHANNELS]
            if throttle is not None:
                thr = throttle
                if pilot.add_sticks:
                    thr += widths[0] - REST_US["throttle"]
                widths[0] = min(max(thr, 1000.0), 2000.0)
                if held["ail"] != 0.0:
                    widths[1] = min(max(widths[1] + held["ail"], 1000.0), 2000.0)
                if held["ele"] != 0.0:
                    widths[2] = min(max(widths[2] + held["ele"], 1000.0), 2000.0)
            ordered = [float(widths[i]) for i in order]
            sticks.append((t0 * 1e-9, *ordered))
            c["ppm_frames"] += 1
            edges += ppm.encode_frame([int(round(w)) for w in ordered][: fmt.channels], fmt, t0)
        if edges:
            now_ns = fw.time_ns
            fw.icp1_edges(edges[0].level, [max(e.t_ns, now_ns) for e in edges])
        out = fw.run_until(t_end)
        for t_tx, byte in out.tx:
            receive_byte(ol, t_tx, byte)
        ol.advance(t_end)
        mean = []
        for ch, esc in enumerate(escs):
            for j, t_e in enumerate(out.pin_times[ch]):
                level = out.pin_levels[ch] ^ (j & 1)
                if level != pin_level[ch]:
                    pin_level[ch] = level
                    esc.feed_edge(t_e, level)
            esc.advance(t_end)
            events = esc.take_duty_events()
            c["esc_duty_events"] += len(events)
            # the duty held piece by piece through the step, weighted by its time
            acc, prev = 0.0, t
            for t_e, ocr in events:
                te = min(max(t_e, prev), t_end)
                acc += duty[ch] * (te - prev)
                prev = te
                duty[ch] = 0.0 if ocr == 0 else (ocr + 1) / 256.0
            acc += duty[ch] * (t_end - prev)
            mean.append(acc / plant_dt_ns if events else duty[ch])
        force, moment = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for d in scenario.disturbances:
            if d.active(t_s):
                target = force if d.kind == "gust" else moment
                for k in range(3):
                    target[k] += d.vector[k]
        plant.step(tuple(mean), tuple(force), tuple(moment))
        t = t_end
    truth.append(plant.truth_row())
    ol.power_off(t)
    return ReferenceFlight(card.snapshot(), ol.log_name, truth, sticks, fw, ol, escs, c)
