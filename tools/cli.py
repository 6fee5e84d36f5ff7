"""The `kaylion` command: one entry point, one subcommand per module.

Each subcommand module exposes `register(subparsers)` which adds its parser and sets
`func(args) -> int` on it. Errors from the libraries are caught here and printed as one line.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import sys

# The subcommand modules, in the order `kaylion --help` lists them.
SUBCOMMAND_MODULES = (
    "tools.fly_cmd",
    "tools.plant_cmd",
    "tools.budget_cmd",
    "tools.bench_cmd",
    "tools.results_cmd",
    "tools.log_cmd",
    "tools.hil_cmd",
    "tools.tune_cmd",
    "tools.identify_cmd",
    "tools.compare_cmd",
    "tools.sweep_cmd",
    "tools.firmware_cmd",
)

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130  # as a shell reports a process ended by SIGINT


def user_errors() -> tuple[type[BaseException], ...]:
    """What a user may fix by editing an input: one clear line and EXIT_USER_ERROR."""
    from firmware_model import FirmwareModelError
    from hil_bridge import BridgeError
    from plant import PlantError
    from protocols import ProtocolError
    from tools.avr.firmware import FirmwareBuildError
    from tools.card import LogToolError
    from tools.errors import InputFileError, UsageError
    from tools.identify import IdentifyError
    from tools.scenario import ScenarioError
    from tools.sweep_spec import SweepError

    return (PlantError, ProtocolError, FirmwareModelError, BridgeError, ScenarioError,
            LogToolError, UsageError, InputFileError, FirmwareBuildError, IdentifyError,
            SweepError, OSError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kaylion",
        description="Firmware-in-the-loop emulator for the KayLion micro quadrotor.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def stdout_reader_left() -> bool:
    """Whether stdout is a pipe whose reader has gone (`kaylion ... | head`): then the
    command's output was cut short on purpose, not by an error of ours, and a broken pipe on a
    serial port or socket still is one. stdout is pointed at /dev/null, so that Python's
    final flush does not fail again."""
    try:
        fd = sys.stdout.fileno()
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        gone = any(ev & select.POLLERR for _fd, ev in poll.poll(0))
    except (OSError, ValueError, AttributeError):  # no real stdout (a test's capture)
        return False
    if gone:
        os.dup2(os.open(os.devnull, os.O_WRONLY), fd)
    return gone


def error_line(err: BaseException) -> str:
    """The message of a user error, on one line; an OSError as "FILE: reason"."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        names = str(err.filename) if err.filename2 is None else f"{err.filename} -> {err.filename2}"
        text = f"{names}: {err.strerror}"
    else:
        text = str(err)
    return " ".join(text.splitlines())


def main(argv: list[str] | None = None) -> int:
    # The libraries load inside the try: a Ctrl-C while they load is a clean stop too.
    try:
        errors = user_errors()
        args = build_parser().parse_args(argv)
        try:
            code = int(args.func(args) or 0)
            sys.stdout.flush()  # a reader that left shows here, not in Python's exit
            return code
        except BrokenPipeError as err:
            if not stdout_reader_left():
                print(f"kaylion: error: {error_line(err)}", file=sys.stderr)
                return EXIT_USER_ERROR
            return 0
        except errors as err:
            print(f"kaylion: error: {error_line(err)}", file=sys.stderr)
            return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("kaylion: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
