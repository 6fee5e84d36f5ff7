"""Emulated-flight scenarios: what the pilot does, what goes wrong, and for how long.

A scenario is a TOML file (the built-in ones live in `tools/scenarios/`, chosen by name):

    name = "hover"                  # defaults to the file's stem
    description = "..."
    duration_s = 30.0
    seed = 1

    [[sticks]]                      # transmitter sticks, as PPM channel widths in us
    channel = "rudder"              # throttle, aileron, elevator, rudder, aux1, aux2, aux3
    kind = "step"                   # const | step | ramp | chirp | piecewise
    start_s = 0.5
    end_s = 2.0
    value_us = 2000

    [pilot]                         # ground-station altitude hold on the throttle channel,
    start_s = 2.5                   # as the chapter's VICON + PCTx autonomous mode flies,
    end_s = 27.0                    # and with position_hold = true (default false) over
    altitude_m = [[2.5, 0.0], [4.5, 1.0], [24.0, 1.0], [27.0, 0.0]]   # the pad as well, on
    position_hold = true            # aileron and elevator

    [[disturbances]]                # gust: a force in the NED frame; kick: a body moment
    kind = "kick"
    start_s = 10.0
    duration_s = 0.05
    moment_nm = [2e-4, 0.0, 0.0]

    [[faults]]                      # ppm_loss | imu_corruption | imu_byte_loss | motor_failure
    kind = "ppm_loss"               # | ppm_separator_loss (rate: per separator pulse)
    start_s = 12.0                  # | imu_binary_output (rate: per $VNYMR sentence, an
    end_s = 14.0                    #   ASCII firmware only: hil_bridge/glitches.py)

    [firmware]                      # overrides of firmware settings, by FirmwareSettings
    baud = 125000                   # field name (firmware_model/settings.py)
    [sensor]                        # overrides of the VN-100 model's settings, by Vn100Config
    gyro_noise_rad_s = 2e-3         # field name (plant/sensors.py; limits: SENSOR_KEYS)
    [battery]
    soc = 1.0
    [openlog]                       # the new card's CONFIG.TXT (tools/flight.card_config):
    escape_count = 3                # OpenLog's own default; kaylion's card has 0 (off)
    escape_char = 26
    [imperfections]                 # the vehicle's spreads (plant/imperfections.py), by the
    cg_offset = 0.001               # vehicle file's [imperfections] key, as plain numbers;
    ideal = false                   # ideal = true flies the chapter's symmetric vehicle

For each channel the stick value at time t comes from the last `[[sticks]]` entry (in file order)
whose window holds t, else the channel's rest position (throttle and aux low, the rest centred).
Every key is checked before anything runs; a bad file gets one `ScenarioError` naming the file,
the key and the reason. The `[firmware]` overrides are checked by applying them to the packaged
firmware settings and building the firmware with them, the `[sensor]` ones by building the
VN-100 model's `Vn100Config` (whose rate follows the firmware's `imu_rate_hz` unless `[sensor]`
gives `rate_hz`), as the flight will.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from firmware_model import FirmwareModelError
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.settings import SETTING_FIELDS, FirmwareSettings, SettingError
from plant import PlantError
from plant.imperfections import SPEC_SCHEMA, check_value
from plant.sensors import IMU_RATE_HZ, MAX_DIVISOR, MIN_DIVISOR, Vn100Config
from protocols import openlog

CHANNELS = ("throttle", "aileron", "elevator", "rudder", "aux1", "aux2", "aux3")
# The firmware's names of those channels (its channel_map), in the same order.
FIRMWARE_CHANNELS = ("thr", "ail", "ele", "rud", "aux1", "aux2", "aux3")
REST_US = {"throttle": 1000, "aileron": 1500, "elevator": 1500, "rudder": 1500,
           "aux1": 1000, "aux2": 1000, "aux3": 1000}
STICK_MIN_US, STICK_MAX_US = 800, 2200
FAULT_KINDS = ("ppm_loss", "imu_corruption", "imu_byte_loss", "motor_failure",
               "ppm_separator_loss", "imu_binary_output")
SEED_MAX = 2**63 - 1
_VECTOR = "vector"
# [sensor] keys (Vn100Config's fields): TOML type and limits. The limits are sanity bounds far
# beyond a real VN-100 (ESTIMATE, no datasheet at hand); they keep every value the model
# sends inside what the VN-100 wire formats carry.
SENSOR_KEYS: dict[str, tuple[Any, float | None, float | None]] = {
    "rate_hz": (float, None, None),  # and 800 Hz / an integer divisor (Vn100Config)
    "latency_ns": (int, 0, 1_000_000_000),
    "attitude_noise_deg": (float, 0.0, 90.0),
    "gyro_noise_rad_s": (float, 0.0, 10.0),
    "accel_noise_m_s2": (float, 0.0, 100.0),
    "mag_noise_gauss": (float, 0.0, 10.0),
    "temperature_noise_c": (float, 0.0, 100.0),
    "pressure_noise_kpa": (float, 0.0, 100.0),
    "gyro_bias_rad_s": (_VECTOR, -10.0, 10.0),
    "accel_bias_m_s2": (_VECTOR, -100.0, 100.0),
    "earth_field_ned_gauss": (_VECTOR, -10.0, 10.0),
    "temperature_c": (float, -100.0, 200.0),
    "ground_pressure_kpa": (float, 1.0, 200.0),
    "ground_altitude_m": (float, -1000.0, 20_000.0),
    "imu_filter_window": (int, 1, 64),
}


# [openlog] keys: CONFIG.TXT fields of a new card, with the ranges OpenLog takes them in
# (protocols/openlog.py `parse_config_report`: escape char 1..127, escape count 0..254).
OPENLOG_KEYS: dict[str, tuple[int, int]] = {"escape_char": (1, 127), "escape_count": (0, 254)}


class ScenarioError(Exception):
    """A scenario file cannot be used; the message names the file, the key and the reason."""


@dataclass(frozen=True, slots=True)
class StickSegment:
    channel: str
    kind: str
    start_s: float
    end_s: float
    params: dict[str, Any]

    def value_us(self, t_s: float) -> float:
        """Stick width at `t_s` (inside the window), in microseconds."""
        p = self.params
        if self.kind in ("const", "step"):
            return p["value_us"]
        if self.kind == "ramp":
            span = self.end_s - self.start_s
            frac = 1.0 if span <= 0 or math.isinf(span) else (t_s - self.start_s) / span
            return p["from_us"] + (p["to_us"] - p["from_us"]) * min(max(frac, 0.0), 1.0)
        if self.kind == "chirp":
            tau = t_s - self.start_s
            duration = self.end_s - self.start_s
            f0, f1 = p["f0_hz"], p["f1_hz"]
            phase = 2.0 * math.pi * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * duration))
            return p["centre_us"] + p["amplitude_us"] * math.sin(phase)
        return _interpolate(p["points"], t_s)


@dataclass(frozen=True, slots=True)
class Pilot:
    """Altitude hold on the throttle channel from VICON-style position truth, and (with
    `position_hold`) the vehicle held over the pad on aileron and elevator."""

    start_s: float
    end_s: float
    altitude_m: tuple[tuple[float, float], ...]
    rate_hz: float = 50.0
    kp_us_per_m: float = 150.0
    ki_us_per_m_s: float = 60.0
    kd_us_per_m_s: float = 120.0
    hover_us: float | None = None  # throttle feed-forward; None: from the vehicle's trim
    add_sticks: bool = False  # add the throttle stick's offset from rest (e.g. a chirp)
    position_hold: bool = False
    position_kp_us_per_m: float = 90.0
    position_ki_us_per_m_s: float = 10.0
    position_kd_us_per_m_s: float = 130.0
    position_limit_us: float = 100.0

    def target_m(self, t_s: float) -> float:
        return _interpolate(self.altitude_m, t_s)


@dataclass(frozen=True, slots=True)
class Disturbance:
    kind: str  # "gust" (force, NED frame, N) or "kick" (moment, body frame, N m)
    start_s: float
    duration_s: float
    vector: tuple[float, float, float]

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    start_s: float
    end_s: float
    rate: float = 0.0  # per-byte probability for the IMU faults
    motor: int = 0  # 1..4 for motor_failure
    health: float = 0.0  # remaining thrust fraction for motor_failure

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    seed: int
    sticks: tuple[StickSegment, ...]
    pilot: Pilot | None
    disturbances: tuple[Disturbance, ...]
    faults: tuple[Fault, ...]
    firmware: dict[str, Any] = field(default_factory=dict)
    sensor: dict[str, Any] = field(default_factory=dict)
    battery_soc: float = 1.0
    openlog: dict[str, int] = field(default_factory=dict)  # CONFIG.TXT fields of a new card
    source: str = "<built-in>"
    imperfections: dict[str, Any] = field(default_factory=dict)

    def stick_us(self, channel: str, t_s: float) -> float:
        """The transmitter's width for `channel` at `t_s`, before the pilot model."""
        value = REST_US[channel]
        for seg in self.sticks:
            if seg.channel == channel and seg.start_s <= t_s < seg.end_s:
                value = seg.value_us(t_s)
        return value

    def faults_of(self, kind: str) -> tuple[Fault, ...]:
        return tuple(f for f in self.faults if f.kind == kind)


def _interpolate(points: tuple[tuple[float, float], ...], t_s: float) -> float:
    if t_s <= points[0][0]:
        return points[0][1]
    for (t0, v0), (t1, v1) in zip(points, points[1:], strict=False):
        if t_s < t1:
            return v0 + (v1 - v0) * (t_s - t0) / (t1 - t0)
    return points[-1][1]


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names mapped to their one-line descriptions."""
    out = {}
    for entry in sorted(resources.files("tools.scenarios").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            name = entry.name[: -len(".toml")]
            try:
                out[name] = parse_scenario(entry.read_text(encoding="utf-8"), name).description
            except ScenarioError as err:
                out[name] = f"(broken: {err})"
    return out


def load_scenario(name_or_path: str | None = None) -> Scenario:
    """Load a built-in scenario by name (default "hover") or a scenario file by path.

    A name is looked up among the built-ins only; a path must end in `.toml` or contain a
    directory separator, so a file name is never guessed.
    """
    name_or_path = name_or_path or "hover"
    looks_like_path = name_or_path.endswith(".toml") or "/" in name_or_path
    if not looks_like_path:
        entry = resources.files("tools.scenarios").joinpath(f"{name_or_path}.toml")
        if not entry.is_file():
            known = ", ".join(builtin_scenarios())
            raise ScenarioError(f"no built-in scenario named {name_or_path!r} (known: {known})")
        return parse_scenario(entry.read_text(encoding="utf-8"), f"<built-in {name_or_path}>",
                              default_name=name_or_path)
    path = Path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read scenario: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ScenarioError(f"{path}: not UTF-8 text: {err.reason}") from err
    return parse_scenario(text, str(path), default_name=path.stem)


class _Reader:
    """Typed access to one TOML table, with errors naming file and key."""

    def __init__(self, source: str, table: dict[str, Any], prefix: str) -> None:
        self.source, self.table, self.prefix, self.used = source, table, prefix, set()

    def fail(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {self.prefix}{key}: {reason}")

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...,
            lo: float | None = None, hi: float | None = None) -> Any:
        self.used.add(key)
        if key not in self.table:
            if default is ...:
                raise self.fail(key, "missing")
            return default
        value = self.table[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise self.fail(key, f"expected {names}, got {type(value).__name__} {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value!r}")
        if lo is not None and value < lo or hi is not None and value > hi:
            raise self.fail(key, f"{value!r} is outside {lo}..{hi}")
        return value

    def vector3(self, key: str) -> tuple[float, float, float]:
        value = self.get(key, list)
        if len(value) != 3 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                      and math.isfinite(v) for v in value):
            raise self.fail(key, f"expected 3 finite numbers, got {value!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def points(self, key: str, lo: float, hi: float) -> tuple[tuple[float, float], ...]:
        value = self.get(key, list)
        pts = []
        for i, pt in enumerate(value):
            if (not isinstance(pt, list) or len(pt) != 2
                    or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pt)):
                raise self.fail(key, f"point {i} must be [t_s, value], got {pt!r}")
            if not lo <= pt[1] <= hi:
                raise self.fail(key, f"point {i} value {pt[1]!r} is outside {lo}..{hi}")
            if pts and pt[0] <= pts[-1][0]:
                raise self.fail(key, f"point {i}: times must increase ({pt[0]!r} after "
                                     f"{pts[-1][0]!r})")
            pts.append((float(pt[0]), float(pt[1])))
        if not pts:
            raise self.fail(key, "needs at least one point")
        return tuple(pts)

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.fail(unknown[0], f"unknown key (known: {', '.join(sorted(self.used))})")


def parse_scenario(text: str, source: str = "<string>", default_name: str = "scenario") -> Scenario:
    """Parse and check a scenario from TOML text; `source` names it in errors."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{source}: malformed TOML: {err}") from err
    top = _Reader(source, doc, "")
    name = top.get("name", str, default_name)
    description = top.get("description", str, "")
    duration = top.get("duration_s", float, lo=0.01, hi=24 * 3600.0)
    seed = top.get("seed", int, 1, lo=0, hi=SEED_MAX)
    sticks = tuple(_stick(source, i, t) for i, t in enumerate(_tables(top, "sticks")))
    pilot = _pilot(source, top.get("pilot", dict)) if "pilot" in doc else None
    disturbances = tuple(_disturbance(source, i, t)
                         for i, t in enumerate(_tables(top, "disturbances")))
    faults = tuple(_fault(source, i, t) for i, t in enumerate(_tables(top, "faults")))
    firmware = top.get("firmware", dict, {})
    sensor = top.get("sensor", dict, {})
    if firmware or sensor:
        _sensor(source, sensor, _firmware(source, firmware))
    _second_output(source, faults, firmware)
    battery = _Reader(source, top.get("battery", dict, {}), "battery.")
    soc = battery.get("soc", float, 1.0, lo=0.0, hi=1.0)
    battery.finish()
    card = _Reader(source, top.get("openlog", dict, {}), "openlog.")
    card_fields = {key: card.get(key, int, lo=lo, hi=hi)
                   for key, (lo, hi) in OPENLOG_KEYS.items() if key in card.table}
    card.used.update(OPENLOG_KEYS)
    card.finish()
    imperfections = _imperfections(source, top.get("imperfections", dict, {}))
    top.finish()
    return Scenario(name=name, description=description, duration_s=duration, seed=seed,
                    sticks=sticks, pilot=pilot, disturbances=disturbances, faults=faults,
                    firmware=dict(firmware), sensor=dict(sensor), battery_soc=soc,
                    openlog=card_fields, source=source, imperfections=imperfections)


def _imperfections(source: str, table: dict[str, Any]) -> dict[str, Any]:
    """The [imperfections] overrides: `ideal` (bool) and any vehicle-file [imperfections] key
    as a number, each checked against its range (plant.imperfections.SPEC_SCHEMA)."""
    r = _Reader(source, table, "imperfections.")
    out: dict[str, Any] = {}
    if "ideal" in table:
        out["ideal"] = r.get("ideal", bool)
    for key, value in table.items():
        if key == "ideal":
            continue
        if key not in SPEC_SCHEMA:
            raise r.fail(key, f"unknown key (known: ideal, {', '.join(SPEC_SCHEMA)})")
        try:
            out[key] = check_value(source, f"imperfections.{key}", key, value)
        except PlantError as err:
            raise ScenarioError(str(err)) from None
    return out


def _tables(top: _Reader, key: str) -> list[dict[str, Any]]:
    items = top.get(key, list, [])
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise top.fail(f"{key}[{i}]", "must be a table ([[" + key + "]])")
    return items


def _window(r: _Reader) -> tuple[float, float]:
    start = r.get("start_s", float, 0.0, lo=0.0)
    if "duration_s" in r.table:
        end = start + r.get("duration_s", float, lo=0.0)
    else:
        end = r.get("end_s", float, math.inf, lo=0.0)
    if end < start:
        raise r.fail("end_s", f"ends ({end}) before it starts ({start})")
    return start, end


def _stick(source: str, i: int, table: dict[str, Any]) -> StickSegment:
    r = _Reader(source, table, f"sticks[{i}].")
    channel = r.get("channel", str)
    if channel not in CHANNELS:
        raise r.fail("channel", f"{channel!r} is not one of {', '.join(CHANNELS)}")
    kind = r.get("kind", str)
    start, end = _window(r)
    us = {"lo": STICK_MIN_US, "hi": STICK_MAX_US}
    if kind in ("const", "step"):
        params = {"value_us": r.get("value_us", float, **us)}
    elif kind == "ramp":
        params = {"from_us": r.get("from_us", float, **us), "to_us": r.get("to_us", float, **us)}
        if math.isinf(end):
            raise r.fail("end_s", "a ramp needs end_s or duration_s")
    elif kind == "chirp":
        if math.isinf(end):
            raise r.fail("duration_s", "a chirp needs duration_s or end_s")
        params = {"centre_us": r.get("centre_us", float, 1500.0, **us),
                  "amplitude_us": r.get("amplitude_us", float, lo=0.0, hi=500.0),
                  "f0_hz": r.get("f0_hz", float, lo=0.0, hi=100.0),
                  "f1_hz": r.get("f1_hz", float, lo=0.0, hi=100.0)}
        peak = (params["centre_us"] - params["amplitude_us"],
                params["centre_us"] + params["amplitude_us"])
        if peak[0] < STICK_MIN_US or peak[1] > STICK_MAX_US:
            raise r.fail("amplitude_us", f"chirp swings {peak[0]}..{peak[1]} us, outside "
                                         f"{STICK_MIN_US}..{STICK_MAX_US}")
    elif kind == "piecewise":
        params = {"points": r.points("points", STICK_MIN_US, STICK_MAX_US)}
    else:
        raise r.fail("kind", f"{kind!r} is not one of const, step, ramp, chirp, piecewise")
    r.finish()
    return StickSegment(channel, kind, start, end, params)


def _pilot(source: str, table: dict[str, Any]) -> Pilot:
    r = _Reader(source, table, "pilot.")
    start, end = _window(r)
    pilot = Pilot(
        start_s=start, end_s=end,
        altitude_m=r.points("altitude_m", -1.0, 100.0),
        rate_hz=r.get("rate_hz", float, 50.0, lo=1.0, hi=1000.0),
        kp_us_per_m=r.get("kp_us_per_m", float, 150.0, lo=0.0, hi=1e4),
        ki_us_per_m_s=r.get("ki_us_per_m_s", float, 60.0, lo=0.0, hi=1e4),
        kd_us_per_m_s=r.get("kd_us_per_m_s", float, 120.0, lo=0.0, hi=1e4),
        hover_us=r.get("hover_us", float, None, lo=STICK_MIN_US, hi=STICK_MAX_US),
        add_sticks=r.get("add_sticks", bool, False),
        position_hold=r.get("position_hold", bool, False),
        position_kp_us_per_m=r.get("position_kp_us_per_m", float, 90.0, lo=0.0, hi=1e4),
        position_ki_us_per_m_s=r.get("position_ki_us_per_m_s", float, 10.0, lo=0.0, hi=1e4),
        position_kd_us_per_m_s=r.get("position_kd_us_per_m_s", float, 130.0, lo=0.0, hi=1e4),
        position_limit_us=r.get("position_limit_us", float, 100.0, lo=0.0, hi=500.0),
    )
    r.finish()
    return pilot


def _disturbance(source: str, i: int, table: dict[str, Any]) -> Disturbance:
    r = _Reader(source, table, f"disturbances[{i}].")
    kind = r.get("kind", str)
    start = r.get("start_s", float, lo=0.0)
    duration = r.get("duration_s", float, lo=0.0)
    if kind == "gust":
        vector = r.vector3("force_n")
    elif kind == "kick":
        vector = r.vector3("moment_nm")
    else:
        raise r.fail("kind", f"{kind!r} is not one of gust, kick")
    r.finish()
    return Disturbance(kind, start, duration, vector)


def _fault(source: str, i: int, table: dict[str, Any]) -> Fault:
    r = _Reader(source, table, f"faults[{i}].")
    kind = r.get("kind", str)
    if kind not in FAULT_KINDS:
        raise r.fail("kind", f"{kind!r} is not one of {', '.join(FAULT_KINDS)}")
    start, end = _window(r)
    rate, motor, health = 0.0, 0, 0.0
    if kind in ("imu_corruption", "imu_byte_loss", "ppm_separator_loss", "imu_binary_output"):
        rate = r.get("rate", float, lo=0.0, hi=1.0)
    if kind == "motor_failure":
        motor = r.get("motor", int, lo=1, hi=4)
        health = r.get("health", float, 0.0, lo=0.0, hi=1.0)
    r.finish()
    return Fault(kind, start, end, rate, motor, health)


def _second_output(source: str, faults: tuple[Fault, ...], firmware: dict[str, Any]) -> None:
    """imu_binary_output adds a 41-byte packet after each $VNYMR sentence: it needs the ASCII
    firmware, and room on the line between sentences (at most 50 per second)."""
    for i, f in enumerate(faults):
        if f.kind != "imu_binary_output":
            continue
        settings = FirmwareSettings.load().with_overrides(**firmware)
        if settings.imu_format != "ascii" or settings.imu_rate_hz > 50:
            raise ScenarioError(f"{source}: faults[{i}].kind: imu_binary_output needs "
                                f"firmware.imu_format = \"ascii\" at imu_rate_hz <= 50 (got "
                                f"{settings.imu_format} at {settings.imu_rate_hz} Hz)")


def _firmware(source: str, table: dict[str, Any]) -> FirmwareSettings:
    """The packaged firmware settings with the [firmware] overrides, checked as the flight will
    use them (FirmwareSettings.with_overrides, then the firmware built with them)."""
    r = _Reader(source, table, "firmware.")
    r.used.update(SETTING_FIELDS)
    r.finish()
    try:
        settings = FirmwareSettings.load().with_overrides(**table)
    except SettingError as err:
        raise r.fail(err.blame(table), err.reason) from err
    if not table:
        return settings
    unknown = [name for name in settings.channel_map if name not in FIRMWARE_CHANNELS]
    if unknown:
        raise r.fail("channel_map", f"{unknown[0]!r} is not a channel the emulated transmitter "
                                    f"sends ({', '.join(FIRMWARE_CHANNELS)})")
    if not openlog.BAUD_MIN <= settings.baud <= openlog.BAUD_MAX:
        raise r.fail("baud", f"the OpenLog takes {openlog.BAUD_MIN}..{openlog.BAUD_MAX} baud, "
                             f"got {settings.baud}")
    try:
        FlightFirmware(settings)
    except FirmwareModelError as err:
        keys = sorted(table)
        where = f"firmware.{keys[0]}" if len(keys) == 1 else f"firmware ({', '.join(keys)})"
        raise ScenarioError(f"{source}: {where}: the firmware cannot run with it: {err}") from err
    return settings


def _sensor(source: str, table: dict[str, Any], settings: FirmwareSettings) -> None:
    """Check the [sensor] overrides: each key's type and limits, then Vn100Config."""
    r = _Reader(source, table, "sensor.")
    for key, (kind, lo, hi) in SENSOR_KEYS.items():
        if key not in table:
            r.used.add(key)
        elif kind is _VECTOR:
            vector = r.vector3(key)
            if not all(lo <= v <= hi for v in vector):
                raise r.fail(key, f"each component must be in {lo}..{hi}, got {table[key]!r}")
        else:
            r.get(key, kind, lo=lo, hi=hi)
    r.finish()
    rate = float(table.get("rate_hz", settings.imu_rate_hz))
    try:
        Vn100Config(rate_hz=rate)
    except PlantError:
        reason = (f"the VN-100 outputs {IMU_RATE_HZ} Hz / an integer divisor in "
                  f"{MIN_DIVISOR}..{MAX_DIVISOR} ({IMU_RATE_HZ // MAX_DIVISOR}-"
                  f"{IMU_RATE_HZ // MIN_DIVISOR} Hz), got {rate:g}")
        if "rate_hz" in table:
            raise r.fail("rate_hz", reason) from None
        raise ScenarioError(f"{source}: firmware.imu_rate_hz: {reason} (the VN-100 model runs "
                            "at the firmware's rate when [sensor] gives no rate_hz)") from None
    try:
        Vn100Config(**{"rate_hz": rate, **table})
    except PlantError as err:
        raise ScenarioError(f"{source}: sensor: {err}") from err
