"""Flight-firmware settings: the compile-time configuration of the ATmega328P firmware model.

What it models: the `#define`s of the KayLion flight firmware (F_CPU, baud, loop rate, IMU
output layout, PPM decoding rules, arming and failsafe times, log format, Table 11.6 gains, the
nominal battery voltage of the duty map). Defaults live once, in the packaged
`kaylion_firmware.toml` (sources cited there: SEED_FACTS chapter 11.3 / Table 11.6,
WIRE_FORMATS §1, §3, §4), read with `tomllib`. A bad file or value raises FirmwareConfigError
naming the file, the key and the reason, before anything runs; for a bad value it is a
SettingError, which also carries the fields at fault and the reason apart, so a caller that set
fields by name (`with_overrides`) can name its own source and key.

Times are integers in the unit their name says (ms, us); gains are decimal strings (so no float
enters the model; `pid.gains_from_decimal` folds them into fixed point exactly).
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from fractions import Fraction
from importlib import resources
from pathlib import Path
from typing import Any

from firmware_model.errors import FirmwareConfigError

__all__ = ["FirmwareSettings", "SettingError", "load_settings", "SETTINGS_SCHEMA", "SETTING_FIELDS",
           "PACKAGED_SETTINGS"]

PACKAGED_SETTINGS = "kaylion_firmware.toml"

_DECIMAL = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)$")
# Timer0 and Timer2 share the PWM prescaler setting, so only the prescalers both have.
_PWM_PRESCALERS = (1, 8, 64, 256, 1024)
_TIMER1_PRESCALERS = (1, 8, 64, 256, 1024)
_AXES = ("roll", "pitch", "yaw")


class SettingError(FirmwareConfigError):
    """A setting's value cannot be used. The message names the settings file and its key, as
    before; `fields` names the FirmwareSettings fields at fault (the first is the one to blame
    when it alone was changed) and `reason` says why in the fields' own names, so a caller
    that changed fields by name (`with_overrides`) can name its own source and key."""

    def __init__(self, message: str, fields: tuple[str, ...], reason: str) -> None:
        super().__init__(message)
        self.fields = fields
        self.reason = reason

    def blame(self, changed: Iterable[str]) -> str:
        """The field to name: the first of `fields` in `changed`, else the first of `fields`."""
        changed = set(changed)
        return next((f for f in self.fields if f in changed), self.fields[0])


def _int_range(lo: int, hi: int):
    def check(value: Any) -> str | None:
        if isinstance(value, bool) or not isinstance(value, int):
            return f"must be an integer, got {value!r}"
        if not lo <= value <= hi:
            return f"must be in {lo}..{hi}, got {value}"
        return None

    return check


def _one_of(*choices: Any):
    def check(value: Any) -> str | None:
        if value not in choices or isinstance(value, bool):
            return f"must be one of {list(choices)}, got {value!r}"
        return None

    return check


def _power_of_two(lo: int, hi: int):
    base = _int_range(lo, hi)

    def check(value: Any) -> str | None:
        reason = base(value)
        if reason is None and value & (value - 1):
            return f"must be a power of two (the ring index is masked), got {value}"
        return reason

    return check


def _channel_map(value: Any) -> str | None:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        return f"must be a list of channel names, got {value!r}"
    if len(set(value)) != len(value):
        return f"channel names must be unique, got {list(value)}"
    missing = [name for name in ("thr", "ail", "ele", "rud") if name not in value]
    if missing:
        return f"must name the channels {missing}"
    return None


_RATIO = re.compile(r"^\d+(\.\d+)?(/[1-9]\d*)?$")


def _ratio(value: Any) -> str | None:
    if not isinstance(value, str) or not _RATIO.match(value) or Fraction(value) <= 0:
        return f"must be a positive decimal or ratio string such as \"1/16\", got {value!r}"
    return None


def _gains(value: Any) -> str | None:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        return f"must be three decimal strings (kp, ki, kd), got {value!r}"
    for v in value:
        if not isinstance(v, str) or not _DECIMAL.match(v):
            return f"gains must be decimal strings such as \"1.60\" (no floats), got {v!r}"
    return None


# (toml section, toml key, field name, check). One row per setting: the single source of the
# mapping between the file and the dataclass.
SETTINGS_SCHEMA: tuple[tuple[str, str, str, Any], ...] = (
    ("cpu", "f_cpu_hz", "f_cpu_hz", _int_range(100_000, 20_000_000)),
    ("uart", "baud", "baud", _int_range(300, 2_000_000)),
    ("uart", "rx_buffer_bytes", "rx_buffer_bytes", _power_of_two(2, 256)),
    ("uart", "tx_buffer_bytes", "tx_buffer_bytes", _power_of_two(2, 256)),
    ("loop", "loop_hz", "loop_hz", _int_range(1, 2000)),
    ("loop", "pacing", "pacing", _one_of("imu", "timer")),
    ("loop", "imu_watchdog_periods", "imu_watchdog_periods", _int_range(1, 100)),
    ("imu", "format", "imu_format", _one_of("binary", "ascii")),
    ("imu", "groups", "imu_groups", _int_range(0, 0x7F)),
    ("imu", "fields", "imu_fields", _int_range(0, 0xFFFF)),
    ("imu", "rate_hz", "imu_rate_hz", _int_range(1, 800)),
    ("imu", "timeout_ms", "imu_timeout_ms", _int_range(1, 60_000)),
    ("ppm", "channels", "ppm_channels", _int_range(4, 12)),
    ("ppm", "channel_map", "channel_map", _channel_map),
    ("ppm", "capture_edge", "ppm_capture_edge", _one_of("rising", "falling")),
    ("ppm", "timer1_prescaler", "timer1_prescaler", _one_of(*_TIMER1_PRESCALERS)),
    ("ppm", "sync_gap_us", "ppm_sync_gap_us", _int_range(1, 60_000)),
    ("ppm", "min_pulse_us", "ppm_min_pulse_us", _int_range(1, 60_000)),
    ("ppm", "max_pulse_us", "ppm_max_pulse_us", _int_range(1, 60_000)),
    ("ppm", "loss_timeout_ms", "ppm_loss_timeout_ms", _int_range(1, 60_000)),
    ("arming", "throttle_low_us", "arm_throttle_low_us", _int_range(500, 2500)),
    ("arming", "rudder_right_us", "arm_rudder_right_us", _int_range(500, 2500)),
    ("arming", "rudder_left_us", "arm_rudder_left_us", _int_range(500, 2500)),
    ("arming", "hold_ms", "arm_hold_ms", _int_range(0, 60_000)),
    ("failsafe", "throttle_us", "failsafe_throttle_us", _int_range(500, 2500)),
    ("failsafe", "disarm_ms", "failsafe_disarm_ms", _int_range(0, 600_000)),
    ("log", "form", "log_form", _one_of("bin", "text")),
    ("log", "decimation", "log_decimation", _int_range(1, 10_000)),
    ("log", "layout", "log_layout", _one_of("default")),
    ("log", "start_delay_ms", "log_start_delay_ms", _int_range(0, 60_000)),
    ("log", "when", "log_when", _one_of("always", "armed")),
    ("log", "tail_ms", "log_tail_ms", _int_range(0, 600_000)),
    ("control", "battery_nominal_mv", "battery_nominal_mv", _int_range(1000, 20_000)),
    ("control", "max_angle_cdeg", "max_angle_cdeg", _int_range(100, 9000)),
    ("control", "deadband_us", "deadband_us", _int_range(0, 400)),
    ("control", "max_yaw_rate_cdeg_s", "max_yaw_rate_cdeg_s", _int_range(0, 72000)),
    ("control", "pid_i_limit_mv", "pid_i_limit_mv", _int_range(1, 1023)),
    ("control", "pid_out_limit_mv", "pid_out_limit_mv", _int_range(1, 32767)),
    ("control", "roll_pitch_output_scale", "roll_pitch_output_scale", _ratio),
    ("control", "yaw_output_scale", "yaw_output_scale", _ratio),
    ("control", "roll_sign", "roll_sign", _one_of(1, -1)),
    ("control", "pitch_sign", "pitch_sign", _one_of(1, -1)),
    ("control", "yaw_sign", "yaw_sign", _one_of(1, -1)),
    ("pwm", "prescaler", "pwm_prescaler", _one_of(*_PWM_PRESCALERS)),
    ("gains", "roll", "gains_roll", _gains),
    ("gains", "pitch", "gains_pitch", _gains),
    ("gains", "yaw", "gains_yaw", _gains),
)
# The FirmwareSettings fields a caller may set (`with_overrides`), in schema order.
SETTING_FIELDS: tuple[str, ...] = tuple(row[2] for row in SETTINGS_SCHEMA)


@dataclass(frozen=True)
class FirmwareSettings:
    """The firmware's configuration; every field documented in kaylion_firmware.toml.

    Construct with `FirmwareSettings.load()` (packaged defaults) or `load_settings(path)`; derive
    scenario variants with `with_overrides(field=value, ...)`. Gains are (kp, ki, kd) decimal
    strings per axis.
    """

    f_cpu_hz: int
    baud: int
    rx_buffer_bytes: int
    tx_buffer_bytes: int
    loop_hz: int
    pacing: str
    imu_watchdog_periods: int
    imu_format: str
    imu_groups: int
    imu_fields: int
    imu_rate_hz: int
    imu_timeout_ms: int
    ppm_channels: int
    channel_map: tuple[str, ...]
    ppm_capture_edge: str
    timer1_prescaler: int
    ppm_sync_gap_us: int
    ppm_min_pulse_us: int
    ppm_max_pulse_us: int
    ppm_loss_timeout_ms: int
    arm_throttle_low_us: int
    arm_rudder_right_us: int
    arm_rudder_left_us: int
    arm_hold_ms: int
    failsafe_throttle_us: int
    failsafe_disarm_ms: int
    log_form: str
    log_decimation: int
    log_layout: str
    log_start_delay_ms: int
    log_when: str
    log_tail_ms: int
    battery_nominal_mv: int
    max_angle_cdeg: int
    deadband_us: int
    max_yaw_rate_cdeg_s: int
    pid_i_limit_mv: int
    pid_out_limit_mv: int
    roll_pitch_output_scale: str
    yaw_output_scale: str
    roll_sign: int
    pitch_sign: int
    yaw_sign: int
    pwm_prescaler: int
    gains_roll: tuple[str, str, str]
    gains_pitch: tuple[str, str, str]
    gains_yaw: tuple[str, str, str]
    origin: str = dataclasses.field(default="<settings>", compare=False)

    def __post_init__(self) -> None:
        for section, key, name, check in SETTINGS_SCHEMA:
            reason = check(getattr(self, name))
            if reason is not None:
                raise SettingError(f"{self.origin}: {section}.{key}: {reason}", (name,), reason)
        for name in ("channel_map", "gains_roll", "gains_pitch", "gains_yaw"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        self._check_consistency()

    def _check_consistency(self) -> None:
        where = self.origin

        def fail(file_reason: str, fields: tuple[str, ...], reason: str) -> SettingError:
            return SettingError(f"{where}: {file_reason}", fields, reason)

        if len(self.channel_map) != self.ppm_channels:
            raise fail(
                f"ppm.channel_map: names {len(self.channel_map)} channels but "
                f"ppm.channels is {self.ppm_channels}",
                ("channel_map", "ppm_channels"),
                f"channel_map names {len(self.channel_map)} channels but ppm_channels is "
                f"{self.ppm_channels}",
            )
        if not self.ppm_min_pulse_us < self.ppm_max_pulse_us < self.ppm_sync_gap_us:
            got = f"{self.ppm_min_pulse_us}, {self.ppm_max_pulse_us}, {self.ppm_sync_gap_us}"
            raise fail(
                f"ppm: need min_pulse_us < max_pulse_us < sync_gap_us, got {got}",
                ("ppm_min_pulse_us", "ppm_max_pulse_us", "ppm_sync_gap_us"),
                f"need ppm_min_pulse_us < ppm_max_pulse_us < ppm_sync_gap_us, got {got}",
            )
        if self.f_cpu_hz % self.timer1_prescaler:
            raise fail(
                f"ppm.timer1_prescaler: f_cpu_hz {self.f_cpu_hz} is not a multiple of "
                f"the prescaler {self.timer1_prescaler}",
                ("timer1_prescaler", "f_cpu_hz"),
                f"f_cpu_hz {self.f_cpu_hz} is not a multiple of timer1_prescaler "
                f"{self.timer1_prescaler}",
            )
        ticks = self.f_cpu_hz // self.timer1_prescaler // self.loop_hz
        if not 1 <= ticks <= 0xFFFF:
            why = f"a loop period of {ticks} Timer1 ticks does not fit the 16-bit OCR1A step"
            raise fail(f"loop.loop_hz: {why}", ("loop_hz", "f_cpu_hz", "timer1_prescaler"),
                       f"{why} (f_cpu_hz / timer1_prescaler / loop_hz)")
        if self.imu_format == "binary" and self.imu_groups != 0x01:
            why = (f"the firmware's receiver handles the Common group only (0x01), got "
                   f"0x{self.imu_groups:02X}")
            raise fail(f"imu.groups: {why}", ("imu_groups", "imu_format"),
                       f"{why}, as imu_format is \"binary\"")
        if not self.arm_rudder_left_us < self.arm_rudder_right_us:
            raise fail(
                "arming: rudder_left_us must be below rudder_right_us",
                ("arm_rudder_left_us", "arm_rudder_right_us"),
                "arm_rudder_left_us must be below arm_rudder_right_us",
            )

    @classmethod
    def load(cls, path: str | Path | None = None) -> FirmwareSettings:
        """Read settings from `path` (None: the packaged kaylion_firmware.toml)."""
        return load_settings(path)

    def with_overrides(self, **overrides: Any) -> FirmwareSettings:
        """A copy with some fields replaced (validated again); unknown names are an error.

        A bad value raises SettingError: `blame(overrides)` is the override at fault.
        """
        unknown = sorted(set(overrides) - set(SETTING_FIELDS))
        if unknown:
            raise SettingError(f"{self.origin}: unknown setting(s) {unknown}", tuple(unknown),
                               f"unknown setting (known: {', '.join(sorted(SETTING_FIELDS))})")
        return dataclasses.replace(self, **overrides)

    # Derived compile-time constants (integers, as the C preprocessor would fold them).

    @property
    def loop_period_cycles(self) -> int:
        """One loop period in CPU cycles (40,000 at 8 MHz and 200 Hz)."""
        return self.f_cpu_hz // self.loop_hz

    @property
    def timer1_ticks_per_loop(self) -> int:
        """OCR1A step of the timer pacing (5000 ticks of 1 us at 8 MHz, /8, 200 Hz)."""
        return self.f_cpu_hz // self.timer1_prescaler // self.loop_hz

    def ms_to_timer1_ticks(self, ms: int) -> int:
        """A time in ms as whole Timer1 ticks (the firmware's clock unit)."""
        return ms * self.f_cpu_hz // self.timer1_prescaler // 1000

    def us_to_timer1_ticks(self, us: int) -> int:
        """A time in us as whole Timer1 ticks."""
        return us * self.f_cpu_hz // self.timer1_prescaler // 1_000_000

    def output_scale(self, axis: str) -> Fraction:
        """The factor from the chapter's gain units to the firmware's (kaylion_firmware.toml)."""
        if axis not in _AXES:
            raise FirmwareConfigError(f"{self.origin}: unknown axis {axis!r}")
        return Fraction(self.yaw_output_scale if axis == "yaw" else self.roll_pitch_output_scale)

    def gains(self, axis: str) -> tuple[str, str, str]:
        """(kp, ki, kd) decimal strings of `axis` ("roll", "pitch" or "yaw")."""
        if axis not in _AXES:
            raise FirmwareConfigError(f"{self.origin}: unknown axis {axis!r}")
        return getattr(self, f"gains_{axis}")


def _read(path: str | Path | None) -> tuple[str, bytes]:
    if path is None:
        origin = f"firmware_model/{PACKAGED_SETTINGS}"
        try:
            return origin, resources.files("firmware_model").joinpath(PACKAGED_SETTINGS).read_bytes()
        except OSError as err:
            raise FirmwareConfigError(f"{origin}: cannot read packaged settings: {err}") from err
    origin = str(path)
    try:
        return origin, Path(path).read_bytes()
    except OSError as err:
        raise FirmwareConfigError(f"{origin}: cannot read settings: {err}") from err


def load_settings(path: str | Path | None = None) -> FirmwareSettings:
    """Parse a firmware settings TOML file into FirmwareSettings.

    Every key of SETTINGS_SCHEMA must be present exactly once; unknown sections or keys are an
    error (a typo must not silently fall back to a default).
    """
    origin, raw = _read(path)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise FirmwareConfigError(f"{origin}: not valid TOML: {err}") from err
    return settings_from_mapping(data, origin=origin)


def settings_from_mapping(data: Mapping[str, Any], *, origin: str = "<mapping>") -> FirmwareSettings:
    """FirmwareSettings from parsed TOML (`{section: {key: value}}`)."""
    values: dict[str, Any] = {}
    sections = {row[0] for row in SETTINGS_SCHEMA}
    unknown = sorted(set(data) - sections)
    if unknown:
        raise FirmwareConfigError(f"{origin}: unknown section(s) {unknown}")
    for section in sections:
        table = data.get(section)
        if not isinstance(table, Mapping):
            raise FirmwareConfigError(f"{origin}: [{section}]: missing table")
        keys = {row[1] for row in SETTINGS_SCHEMA if row[0] == section}
        extra = sorted(set(table) - keys)
        if extra:
            raise FirmwareConfigError(f"{origin}: [{section}]: unknown key(s) {extra}")
    for section, key, name, _check in SETTINGS_SCHEMA:
        table = data[section]
        if key not in table:
            raise FirmwareConfigError(f"{origin}: {section}.{key}: missing")
        value = table[key]
        if section == "gains":
            if not isinstance(value, Mapping) or set(value) != {"kp", "ki", "kd"}:
                raise FirmwareConfigError(
                    f"{origin}: gains.{key}: must be a table with exactly kp, ki, kd"
                )
            value = (value["kp"], value["ki"], value["kd"])
        values[name] = value
    return FirmwareSettings(**values, origin=origin)
