"""`kaylion budget`: the flight firmware's cycle, bandwidth and SRAM budget on a synthetic flight
(tools/budget.py: the synthetic inputs and the report)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from firmware_model.errors import FirmwareConfigError
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.settings import FirmwareSettings, SettingError
from protocols import openlog
from tools.budget import budget_report, feed_synthetic_flight, format_report
from tools.errors import UsageError


def _int_arg(value: str, flag: str) -> int:
    try:
        return int(value.replace("_", ""))
    except ValueError:
        raise FirmwareConfigError(f"{flag}: not an integer: {value!r}") from None


def _run(args: argparse.Namespace) -> int:
    overrides: dict[str, Any] = {}
    options: dict[str, str] = {}  # setting -> the option that set it
    for option, name, value in (("--fcpu", "f_cpu_hz", args.fcpu), ("--baud", "baud", args.baud),
                                ("--imu-rate", "imu_rate_hz", args.imu_rate)):
        if value is not None:
            overrides[name], options[name] = _int_arg(value, option), option
    for option, name, value in (("--imu-format", "imu_format", args.imu_format),
                                ("--log-form", "log_form", args.log_form)):
        if value is not None:
            overrides[name], options[name] = value, option
    try:
        seconds = float(args.seconds)
    except ValueError:
        raise UsageError(f"--seconds: not a number: {args.seconds!r}") from None
    if not 0.1 <= seconds <= 600:
        raise UsageError(f"--seconds: must be in 0.1..600, got {args.seconds}")
    settings = FirmwareSettings.load(args.settings)
    try:
        settings = settings.with_overrides(**overrides)
        firmware = FlightFirmware(settings)
    except SettingError as err:
        name = err.blame(overrides)
        if name not in options:
            raise
        raise UsageError(f"{options[name]}: {err.reason}") from err
    except FirmwareConfigError as err:
        if not options:
            raise
        given = ", ".join(f"{options[n]} {overrides[n]}" for n in options)
        raise UsageError(f"{given}: the firmware cannot run with it: {err}") from err
    card = _card(args.card) if args.card else None
    feed_synthetic_flight(firmware, seconds)
    report = budget_report(firmware, seconds, card)
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=True))
    else:
        print(format_report(report))
    return 0


def _card(path: str) -> openlog.OpenLogConfig:
    """The settings OpenLog takes from a card's CONFIG.TXT (as it parses it)."""
    try:
        text = Path(path).read_bytes().decode("latin-1")
    except OSError as err:
        raise UsageError(f"--card {path}: cannot read: {err.strerror or err}") from err
    return openlog.parse_config(text)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `budget` subcommand."""
    p = subparsers.add_parser("budget", help="cycle, UART and SRAM budget of the flight firmware",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--fcpu", metavar="HZ", help="CPU clock (default 8000000)")
    p.add_argument("--baud", metavar="B", help="USART0 baud (default 115200)")
    p.add_argument("--imu-rate", metavar="HZ", help="VN-100 output rate (default 200)")
    p.add_argument("--imu-format", choices=("binary", "ascii"), help="IMU output format")
    p.add_argument("--log-form", choices=("bin", "text"), help="log record form")
    p.add_argument("--seconds", metavar="S", default="4",
                   help="simulated seconds, the first one the firmware's log start delay (default 4)")
    p.add_argument("--settings", metavar="TOML", help="firmware settings file (default packaged)")
    p.add_argument("--card", metavar="CONFIG.TXT",
                   help="the OpenLog card's CONFIG.TXT the log goes to, for its hazards "
                        "(default: the card kaylion prepares, escape detection off)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run)
