"""`kaylion fly [SCENARIO] --out DIR [--seed N] [--duration S] [--ideal]`: one emulated flight.

The vehicle is built from the vehicle file's [imperfections] spreads with the flight's seed
(plant/imperfections.py: each motor, the CG, the VN-100's mounting and errors, vibration, each
ESC's clock, ground effect); `--ideal` flies the chapter's symmetric vehicle instead.

Writes DIR/sd/ (the OpenLog card: CONFIG.TXT and LOG0000N.TXT, exactly the bytes OpenLog
recorded), DIR/truth.csv (plant truth at 100 Hz), DIR/sticks.csv (the PPM channel widths sent,
one row per frame), DIR/budget.json (the firmware's cycle, UART and SRAM budget for this flight,
plus what was dropped where) and DIR/openlog_eeprom.bin (the emulated OpenLog's EEPROM, so a
second flight onto the same card continues its file numbering and settings, as the real one
does). A short summary goes to stdout, a progress bar to stderr on a terminal. `--trace
FILE.vcd [--trace-window START:END]` also writes the wires as a VCD trace (tools/traces.py).
The flying is tools/flown.py's `fly`, which `kaylion.fly` is too.

`--firmware FILE` flies a firmware settings file (the format of the packaged
firmware_model/kaylion_firmware.toml; `kaylion tune zn` writes one) in place of the packaged
settings. `--replay-inputs REC` flies the stick inputs recorded in REC (a flight folder's
sticks.csv, or a card's logged sticks: tools/replay_inputs.py) in place of the scenario's
sticks and its ground station; the scenario still gives the duration, seed, disturbances and
faults. `kaylion compare` then compares the two flights.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from tools.errors import InputFileError, UsageError
from tools.flight import BOARDS, DEFAULT_PLANT_RATE_HZ
from tools.flown import fly
from tools.scenario import SEED_MAX, builtin_scenarios, load_scenario
from tools.traces import add_trace_arguments


class _Progress:
    def __init__(self, stream) -> None:
        self.stream, self.started = stream, time.monotonic()

    def __call__(self, frac: float) -> None:
        if time.monotonic() - self.started < 2.0 and frac < 1.0:
            return  # short runs stay quiet
        bar = "#" * int(30 * frac)
        self.stream.write(f"\rflying [{bar:<30}] {100 * frac:5.1f} %")
        self.stream.flush()
        if frac >= 1.0:
            self.stream.write("\n")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "fly", help="fly an emulated flight and write the OpenLog card, truth and budget",
        description=__doc__.split("\n\n")[0],
        epilog="built-in scenarios: " + ", ".join(builtin_scenarios()))
    p.add_argument("scenario", nargs="?", default=None,
                   help="a built-in scenario name or a path to a .toml file (default: hover)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: the scenario's)")
    p.add_argument("--vehicle", default=None, help="vehicle parameter TOML (default: KayLion)")
    p.add_argument("--ideal", action="store_true",
                   help="fly the chapter's ideal, symmetric vehicle (no imperfections)")
    p.add_argument("--plant-rate", type=int, default=DEFAULT_PLANT_RATE_HZ,
                   help=f"plant integration rate in Hz (default {DEFAULT_PLANT_RATE_HZ})")
    p.add_argument("--firmware", default=None, metavar="FILE",
                   help="firmware settings TOML (default: the packaged kaylion_firmware.toml)")
    p.add_argument("--replay-inputs", default=None, metavar="REC",
                   help="fly the sticks recorded in REC (a flight folder, its sticks.csv, or a "
                   "card) instead of the scenario's sticks and ground station")
    p.add_argument("--board", choices=BOARDS, default="model",
                   help="what runs the flight firmware: the model, or its C binary built with "
                        "avr-gcc on simavr (default: model)")
    p.add_argument("--escs", choices=BOARDS, default="model",
                   help="what runs the four ESCs: the model, or the ATtiny13A firmware's C "
                        "binary on simavr (default: model)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_trace_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None and not 0 <= args.seed <= SEED_MAX:
        raise UsageError(f"--seed: must be 0..{SEED_MAX}, got {args.seed}")
    if args.duration is not None and not 0.01 <= args.duration <= 24 * 3600:
        raise UsageError(f"--duration: must be 0.01..86400 s, got {args.duration}")
    if not 50 <= args.plant_rate <= 100_000 or 1_000_000_000 % args.plant_rate:
        raise UsageError(f"--plant-rate: must divide 1e9 ns evenly, 50..100000 Hz "
                         f"(got {args.plant_rate})")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if (out / "sd").exists() and not (out / "sd").is_dir():
        raise InputFileError(f"{out / 'sd'}: exists and is not a folder (the card goes there)")
    sticks = None
    if args.replay_inputs is not None:
        from tools.flight import firmware_settings
        from tools.replay_inputs import replay_program

        sticks = replay_program(args.replay_inputs, firmware_settings(scenario, args.firmware))
        scenario = dataclasses.replace(scenario, sticks=(), pilot=None)
    progress = None if args.no_progress or not sys.stderr.isatty() else _Progress(sys.stderr)
    flown = fly(scenario, seed=args.seed, duration_s=args.duration, out=out, trace=args.trace,
                trace_window=args.trace_window, vehicle=args.vehicle, ideal=args.ideal,
                plant_rate_hz=args.plant_rate, progress=progress, board=args.board,
                firmware=args.firmware, sticks=sticks, escs=args.escs)
    for line in flown.summary():
        print(line)
    print(f"wrote {out / 'sd'}, {out / 'truth.csv'}, {out / 'sticks.csv'}, {out / 'budget.json'}")
    return 0
