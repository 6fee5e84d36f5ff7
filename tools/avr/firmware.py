"""Build the KayLion firmware in C (tools/avr_firmware/) with avr-gcc: ELF, Intel HEX, sizes.

The flight firmware's compile-time settings are generated, never copied: `settings_header`
writes `kl_settings.h` from a `FirmwareSettings` (firmware_model/kaylion_firmware.toml and a
scenario's overrides), with every constant folded by the same Python the model folds it with
(`gains_from_decimal`, `StickMapper`, `MixerConfig`, `PpmDecoder`, `FlightChecks`,
`usart_setting_for`, the logger's header line), so the binary and the model cannot drift
apart. Every key of the settings schema is also emitted as it stands, `KL_CFG_<SECTION>_<KEY>`
(a string value as `KL_CFG_<SECTION>_<KEY>_<VALUE> 1`), so a key added to the TOML reaches the
C without an edit here (control.roll_sign etc.: the C defaults each sign to +1 when absent).

`build_flight` compiles with `-Os -mmcu=atmega328p` (each source its own translation unit, as
the conformance benches build the kernels, so their code is the code that was measured) and
`build_esc` the ESC with `-mmcu=attiny13a`; both report flash and static SRAM (avr-size)
against the chip's 32 KiB / 2 KiB and 1 KiB / 64 B. A build is cached in its folder by a
digest of the command line, the sources and the generated header.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from firmware_model.checks import FlightChecks
from firmware_model.cycles import default_costs
from firmware_model.logger import FlightLogger
from firmware_model.mixer import MixerConfig
from firmware_model.pid import I_FRAC_BITS, gains_from_decimal
from firmware_model.ppm_decoder import PpmDecoder
from firmware_model.setpoints import YAW_Q, SetpointConfig, StickMapper
from firmware_model.settings import SETTINGS_SCHEMA, FirmwareSettings
from firmware_model.usart import usart_setting_for
from firmware_model.vn100_rx import binary_layout_for
from tools.avr.bench import FIRMWARE_DIR

__all__ = ["FirmwareBuildError", "FirmwareImage", "settings_header", "build_flight", "build_esc",
           "default_build_dir", "FLIGHT_SOURCES", "ESC_SOURCES", "missing_compiler"]

FLIGHT_SOURCES = ("kl_pid.c", "kl_mixer.c", "kl_ppm.c", "kl_vn100.c", "kl_logger.c",
                  "flight_usart.c", "flight_checks.c", "flight_setpoints.c", "flight_main.c")
ESC_SOURCES = ("esc_attiny13a.c",)
# the benches' flags (tools/avr/bench.py build_kernel), so the kernels compile to the code measured
CFLAGS = ("-Os", "-std=gnu99", "-Wall", "-Werror")
INSTALL_HINT = "apt-get install -y gcc-avr avr-libc binutils-avr"
# avr-libc's clock-select values (CSn2:0) per prescaler: Timer0/Timer1, and Timer2's own.
_CS_T01 = {1: 1, 8: 2, 64: 3, 256: 4, 1024: 5}
_CS_T2 = {1: 1, 8: 2, 32: 3, 64: 4, 128: 5, 256: 6, 1024: 7}


class FirmwareBuildError(Exception):
    """The firmware cannot be built: no avr-gcc, a compile error, settings the C cannot take."""


@dataclass(frozen=True)
class FirmwareImage:
    """A built firmware: its ELF and Intel HEX, and what it takes of the chip (bytes)."""

    mcu: str
    elf: Path
    hex: Path
    flash_bytes: int  # .text + .data (the initial values live in flash too)
    sram_static_bytes: int  # .data + .bss
    flash_capacity: int
    sram_capacity: int

    def summary(self) -> str:
        """One line: flash and static SRAM against the chip."""
        return (f"{self.mcu}: flash {self.flash_bytes} of {self.flash_capacity} B "
                f"({100 * self.flash_bytes / self.flash_capacity:.1f} %), SRAM {self.sram_static_bytes} "
                f"of {self.sram_capacity} B static ({100 * self.sram_static_bytes / self.sram_capacity:.1f} %)")


def missing_compiler() -> str | None:
    """Why the firmware cannot be built here (None when avr-gcc, avr-libc and binutils are)."""
    for tool in ("avr-gcc", "avr-objcopy", "avr-size"):
        if shutil.which(tool) is None:
            return f"{tool} not found: install the AVR toolchain ({INSTALL_HINT})"
    return None


def default_build_dir() -> Path:
    """Where builds are cached: $KAYLION_AVR_BUILD, else ~/.cache/kaylion/avr (never the
    installed package, which may be read-only)."""
    env = os.environ.get("KAYLION_AVR_BUILD")
    if env:
        return Path(env)
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "kaylion" / "avr"


# ------------------------------------------------------------------------------------------
# The settings header


def _c_ident(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]", "_", text).upper()


def _int(value: int) -> str:
    """An integer literal of the right C width on a 16-bit-int target."""
    if -32768 <= value <= 32767:
        return str(value)
    return f"{value}L" if value < 0x8000_0000 else f"{value}UL"


def _exact(what: str, num: int, den: int) -> int:
    if num % den:
        raise FirmwareBuildError(f"settings: {what} is not a whole number ({num}/{den}); the C "
                                 "counts it in Timer1 ticks, the model in cycles")
    return num // den


def settings_header(s: FirmwareSettings) -> str:
    """`kl_settings.h` for `s` (module docstring)."""
    lines = ["/* Generated by tools/avr/firmware.py from " + s.origin + ": do not edit. */",
             "#ifndef KL_SETTINGS_H", "#define KL_SETTINGS_H", ""]

    def define(name: str, value: int | str, why: str = "") -> None:
        text = _int(value) if isinstance(value, int) else value
        lines.append(f"#define {name} {text}" + (f"  /* {why} */" if why else ""))

    lines.append("/* every settings key as it stands */")
    for section, key, name, _check in SETTINGS_SCHEMA:
        value = getattr(s, name)
        macro = f"KL_CFG_{_c_ident(section)}_{_c_ident(key)}"
        if isinstance(value, bool):
            define(macro, int(value))
        elif isinstance(value, int):
            define(macro, value)
        elif isinstance(value, str):
            define(f"{macro}_{_c_ident(value)}", 1)
    lines.append("")
    if s.imu_format != "binary":
        raise FirmwareBuildError("settings: imu.format \"ascii\": the C firmware has the binary "
                                 "VN-100 receiver only (kl_vn100.c)")
    p = s.timer1_prescaler
    usart = usart_setting_for(s.f_cpu_hz, s.baud)
    lines.append("/* USART0: Arduino's HardwareSerial::begin choice (firmware_model/usart.py) */")
    define("KL_UBRR", usart.ubrr)
    define("KL_U2X", int(usart.u2x))
    define("KL_RX_BUFFER", s.rx_buffer_bytes)
    define("KL_TX_BUFFER", s.tx_buffer_bytes)
    lines.append("/* timers: clock selects, capture edge */")
    define("KL_T1_CS", _CS_T01[p], f"Timer1 /{p}")
    define("KL_T1_ICES", int(s.ppm_capture_edge == "rising"))
    define("KL_T0_CS", _CS_T01[s.pwm_prescaler], f"Timer0 /{s.pwm_prescaler}")
    define("KL_T2_CS", _CS_T2[s.pwm_prescaler], f"Timer2 /{s.pwm_prescaler}")
    lines.append("/* the loop, in Timer1 ticks */")
    define("KL_PACING_TIMER", int(s.pacing == "timer"))
    define("KL_LOOP_TICKS", s.timer1_ticks_per_loop)
    define("KL_WATCHDOG_TICKS", _exact("imu_watchdog_periods x loop period",
                                       s.imu_watchdog_periods * s.loop_period_cycles, p))
    define("KL_LOG_START_TICKS", _exact("log.start_delay_ms", s.log_start_delay_ms
                                        * (s.f_cpu_hz // 1000), p))
    tms = Fraction(p, s.f_cpu_hz // 1000)
    if tms.numerator != 1:
        raise FirmwareBuildError(f"settings: a Timer1 tick is {tms} ms; the C log time divides "
                                 "the tick count by a whole number of ticks per ms")
    define("KL_TICKS_PER_MS", tms.denominator, "t_ms = ticks / this")
    lines.append("/* VN-100 binary output (firmware_model/vn100_rx.py binary_layout_for) */")
    header, packet_len, offsets = binary_layout_for(s.imu_groups, s.imu_fields)
    define("KL_VN_HEADER", "{" + ", ".join(f"0x{b:02X}" for b in header) + "}")
    define("KL_VN_PACKET_LEN", packet_len)
    define("KL_VN_YPR_OFFSET", offsets[3])
    define("KL_VN_RATE_OFFSET", offsets[5])
    define("KL_VN_ACCEL_OFFSET", offsets.get(8, -1), "-1: not in the output")
    costs = default_costs()
    ppm = PpmDecoder(f_cpu_hz=s.f_cpu_hz, timer1_prescaler=p, channels=s.ppm_channels,
                     sync_gap_us=s.ppm_sync_gap_us, min_pulse_us=s.ppm_min_pulse_us,
                     max_pulse_us=s.ppm_max_pulse_us, loss_timeout_ms=s.ppm_loss_timeout_ms,
                     costs=costs)
    lines.append("/* PPM decoder (firmware_model/ppm_decoder.py) */")
    define("KL_PPM_CHANNELS", s.ppm_channels)
    define("SYNC_TICKS", f"{ppm.sync_ticks}u")
    define("MIN_TICKS", f"{ppm.min_ticks}u")
    define("MAX_TICKS", f"{ppm.max_ticks}u")
    define("LOSS_TICKS", f"{ppm.loss_ticks}UL")
    if ppm.ticks_to_us(1_000_000) != 1_000_000:
        define("TICKS_TO_US(t)", f"((uint16_t)((uint32_t)(t) * {p * 1_000_000}UL / "
                                 f"{s.f_cpu_hz}UL))")
    for name in ("thr", "ail", "ele", "rud"):
        define(f"KL_CH_{name.upper()}", s.channel_map.index(name))
    checks = FlightChecks(s, costs)
    lines.append("/* arming and failsafe (firmware_model/checks.py) */")
    define("KL_ARM_HOLD_TICKS", checks.hold_ticks)
    define("KL_FAILSAFE_DISARM_TICKS", checks.failsafe_disarm_ticks)
    define("KL_IMU_TIMEOUT_TICKS", checks.imu_timeout_ticks)
    define("KL_THR_LOW_US", s.arm_throttle_low_us)
    define("KL_RUD_RIGHT_US", s.arm_rudder_right_us)
    define("KL_RUD_LEFT_US", s.arm_rudder_left_us)
    define("KL_FAILSAFE_THROTTLE_US", s.failsafe_throttle_us)
    cfg = SetpointConfig(max_angle_cdeg=s.max_angle_cdeg, deadband_us=s.deadband_us,
                         max_yaw_rate_cdeg_s=s.max_yaw_rate_cdeg_s, loop_hz=s.loop_hz,
                         throttle_max_mv=s.battery_nominal_mv)
    mapper = StickMapper(cfg)
    lines.append("/* stick mapping (firmware_model/setpoints.py, folded as StickMapper folds) */")
    define("KL_SP_MIN_US", cfg.min_us)
    define("KL_SP_CENTRE_US", cfg.centre_us)
    define("KL_SP_MAX_US", cfg.max_us)
    define("KL_SP_DEADBAND_US", cfg.deadband_us)
    define("KL_SP_SPAN_US", mapper._span_us)
    define("KL_SP_ANGLE_K_Q16", mapper._angle_k_q16)
    define("KL_SP_YAW_K", mapper._yaw_k, f"Q{YAW_Q} cdeg per us of rudder per loop")
    define("KL_SP_THR_K_Q16", mapper._thr_k_q16)
    define("KL_SP_MAX_ANGLE_CDEG", cfg.max_angle_cdeg)
    define("KL_SP_THROTTLE_MAX_MV", cfg.throttle_max_mv)
    define("KL_SP_YAW_Q", YAW_Q)
    lines.append("/* PID (firmware_model/pid.py gains_from_decimal) */")
    for axis in ("roll", "pitch", "yaw"):
        g = gains_from_decimal(*s.gains(axis), loop_hz=s.loop_hz, scale=s.output_scale(axis))
        a = axis.upper()
        define(f"KL_PID_{a}_KP_Q16", g.kp_q16)
        define(f"KL_PID_{a}_KI_Q20", g.ki_q20)
        define(f"KL_PID_{a}_KD_Q16", g.kd_q16)
    define("KL_PID_I_LIM_Q20", s.pid_i_limit_mv << I_FRAC_BITS)
    define("KL_PID_OUT_LIM_MV", s.pid_out_limit_mv)
    lines.append("/* mixer (firmware_model/mixer.py) */")
    mix = MixerConfig(s.battery_nominal_mv)
    define("KL_MIX_VBAT_MV", mix.vbat_nominal_mv)
    define("KL_MIX_K_Q16", mix.compare_k_q16)
    logger = FlightLogger(s.log_layout, s.log_form, s.log_decimation, costs)
    lines.append("/* logger (firmware_model/logger.py) */")
    define("KL_LOG_BIN", int(s.log_form == "bin"))
    define("KL_LOG_DECIMATION", s.log_decimation)
    define("KL_LOG_ALWAYS", int(s.log_when == "always"))
    define("KL_LOG_TAIL_TICKS", s.ms_to_timer1_ticks(s.log_tail_ms))
    define("KL_LOG_HEADER", '"' + logger.header.decode("ascii").replace("\r", "\\r")
           .replace("\n", "\\n") + '"')
    lines += ["", "#endif", ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# Building


def _run(cmd: list[str], what: str) -> subprocess.CompletedProcess[bytes]:
    try:
        proc = subprocess.run(cmd, capture_output=True, check=False)
    except OSError as err:
        raise FirmwareBuildError(f"{what}: cannot run {cmd[0]}: {err}") from err
    if proc.returncode != 0:
        err = proc.stderr.decode(errors="replace").strip().splitlines()
        first = next((ln for ln in err if "error" in ln), err[0] if err else "")
        raise FirmwareBuildError(f"{what} failed (exit {proc.returncode}): {first}")
    return proc


def _sizes(elf: Path) -> tuple[int, int]:
    """(flash, static SRAM) bytes from `avr-size -A`: .text + .data, .data + .bss."""
    out = _run(["avr-size", "-A", str(elf)], "avr-size").stdout.decode()
    size = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            size[parts[0]] = int(parts[1])
    return (size.get(".text", 0) + size.get(".data", 0),
            size.get(".data", 0) + size.get(".bss", 0))


def _build(name: str, mcu: str, f_cpu_hz: int, sources: tuple[str, ...], out_dir: Path,
           header: str | None, flash_capacity: int, sram_capacity: int) -> FirmwareImage:
    why = missing_compiler()
    if why is not None:
        raise FirmwareBuildError(why)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [FIRMWARE_DIR / src for src in sources]
    cmd = ["avr-gcc", *CFLAGS, f"-mmcu={mcu}", f"-DF_CPU={f_cpu_hz}UL", f"-I{FIRMWARE_DIR}"]
    h = hashlib.sha256("\0".join(cmd + list(sources)).encode())
    h.update((header or "").encode())
    for dep in [*paths, *sorted(FIRMWARE_DIR.glob("*.h"))]:
        h.update(dep.read_bytes())
    stem = out_dir / f"{name}-{h.hexdigest()[:12]}"
    elf, hexfile = stem.with_suffix(".elf"), stem.with_suffix(".hex")
    if not (elf.exists() and hexfile.exists()):
        gen = stem.with_suffix(".gen")
        gen.mkdir(exist_ok=True)
        if header is not None:
            (gen / "kl_settings.h").write_text(header)
        tmp = stem.with_suffix(".tmp.elf")
        _run([*cmd, "-DKL_FIRMWARE", f"-I{gen}", "-o", str(tmp), *map(str, paths)],
             f"avr-gcc for {name}")
        _run(["avr-objcopy", "-O", "ihex", "-R", ".eeprom", str(tmp), str(hexfile)],
             "avr-objcopy")
        tmp.replace(elf)
    flash, sram = _sizes(elf)
    image = FirmwareImage(mcu, elf, hexfile, flash, sram, flash_capacity, sram_capacity)
    if flash > flash_capacity or sram > sram_capacity:
        raise FirmwareBuildError(f"{name} does not fit: {image.summary()}")
    return image


def build_flight(settings: FirmwareSettings, out_dir: Path) -> FirmwareImage:
    """The flight firmware for `settings`, built into `out_dir` (or found there)."""
    return _build("kaylion_flight", "atmega328p", settings.f_cpu_hz, FLIGHT_SOURCES, out_dir,
                  settings_header(settings), 32 * 1024, 2048)


def build_esc(out_dir: Path, f_cpu_hz: int = 9_600_000) -> FirmwareImage:
    """The ATtiny13A ESC firmware (its constants are the ESC model's, in its source)."""
    return _build("kaylion_esc", "attiny13a", f_cpu_hz, ESC_SOURCES, out_dir, None, 1024, 64)
