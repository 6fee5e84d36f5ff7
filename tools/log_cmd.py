"""`kaylion log`: decode, summarise and plot an OpenLog card written by the KayLion firmware
(tools/card.py: what a card holds and how it is read).

    kaylion log decode DIR [--csv OUT]
    kaylion log stats DIR [--json]
    kaylion log plot DIR --out FILE.png [--flight N]
    kaylion log export DIR --format ulog|mcap|csv --out FILE [--flight N]
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tools import plots
from tools.card import (
    STICKS_FILE,
    TRUTH_FILE,
    TRUTH_REQUIRED,
    LogToolError,
    build_flight_plot,
    card_summary,
    decode_note,
    format_summary,
    load_card,
    read_numeric_csv,
    write_decoded_csv,
)

__all__ = ["register", "LogToolError"]


# ---------------------------------------------------------------------------------- commands


def cmd_decode(args: argparse.Namespace) -> int:
    card = load_card(args.dir)
    if args.csv is None:
        buffer = io.StringIO()
        rows = write_decoded_csv(card, buffer)
        sys.stdout.write(buffer.getvalue())  # a reader that leaves: tools/cli.py
        sys.stdout.flush()
    else:
        try:
            with open(args.csv, "w", encoding="utf-8", newline="") as fh:
                rows = write_decoded_csv(card, fh)
        except OSError as err:
            raise LogToolError(f"{args.csv}: cannot write: {err.strerror or err}") from err
    print(decode_note(card, rows) + ("" if args.csv is None else f" -> {args.csv}"),
          file=sys.stderr)
    return 0


def cmd_stats(args: argparse.Namespace) -> int:
    summary = card_summary(load_card(args.dir))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_summary(summary))
    return 0


def _optional_csv(root: Path, name: str, required: Sequence[str]) -> dict[str, np.ndarray] | None:
    path = root / name
    if not path.exists():
        print(f"kaylion: note: {path} not found, plotting without it", file=sys.stderr)
        return None
    return read_numeric_csv(path, required)


def cmd_plot(args: argparse.Namespace) -> int:
    try:
        plots.require_matplotlib()
    except plots.PlotUnavailable as err:
        raise LogToolError(str(err)) from err
    _check_image_name(args.out)
    card = load_card(args.dir)
    n = len(card.decode.flights)
    flight = n if args.flight is None else args.flight
    if not 1 <= flight <= n:
        raise LogToolError(f"--flight {flight}: the card has flight(s) 1..{n}")
    truth = _optional_csv(card.root, TRUTH_FILE, TRUTH_REQUIRED)
    sticks = _optional_csv(card.root, STICKS_FILE, ("t",))
    try:
        path = build_flight_plot(card, flight, args.out, truth, sticks)
    except OSError as err:
        raise LogToolError(f"{args.out}: cannot write: {err.strerror or err}") from err
    print(f"flight {flight} of {n}: {card.decode.flights[flight - 1].records} records -> {path}",
          file=sys.stderr)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from tools.export import export_flight

    log = export_flight(args.dir, args.format, args.out, args.flight)
    for note in log.notes:
        print(f"kaylion: note: {note}", file=sys.stderr)
    rows = ", ".join(f"{len(t.data)} {t.name} rows" for t in log.topics)
    budget = "" if log.budget is None else ", the budget"
    print(f"flight {log.flight} of {log.flights}: {rows}{budget} as {args.format} -> {args.out} "
          f"({args.out.stat().st_size:,} bytes)", file=sys.stderr)
    return 0


def _check_image_name(out: Path) -> None:
    """--out must end in an image format matplotlib writes (none: PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    suffix = out.suffix.lower().removeprefix(".")
    formats = FigureCanvasAgg.get_supported_filetypes()
    if suffix and suffix not in formats:
        raise LogToolError(f"--out {out}: .{suffix} is not an image format matplotlib writes "
                           f"({', '.join(sorted(formats))})")


def _flight_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a flight number: {text!r}") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `log` and its sub-subcommands (decode, stats, plot, export) to the `kaylion`
    parser."""
    parser = subparsers.add_parser("log", help="decode, summarise and plot an OpenLog card",
                                   description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="log_command", metavar="LOG_COMMAND")
    sub.required = True
    dir_help = "flight output folder (holding sd/) or the card folder itself"

    decode = sub.add_parser(
        "decode", help="all records of all flights as one CSV",
        description="Decode every LOG file of the card (text and binary records, across "
        "files) into one CSV. Columns: flight (1-based), file, offset (byte offset of the "
        "record in that file), the layout's raw integer fields (as logged), then SI columns "
        "derived by unit: t_s (s, from t_ms), <angle>_deg (deg, from cdeg), <rate>_rad_s "
        "(rad/s, from mrad/s). Other fields (sticks in us, u_* and m1..m4, flags) stay raw. "
        "A summary (records, flights, bytes skipped) goes to stderr.")
    decode.add_argument("dir", type=Path, metavar="DIR", help=dir_help)
    decode.add_argument("--csv", type=Path, metavar="OUT", help="write here (default stdout)")
    decode.set_defaults(func=cmd_decode)

    stats = sub.add_parser(
        "stats", help="per-flight records, rate, seq gaps, CRC failures, skips, flags",
        description="Per flight: files, records, first/last t_ms and duration, record rate, "
        "seq gaps and missing records, CRC failures, bytes skipped by reason, truncated tail, "
        "records flagged log_dropped/late/failsafe/imu_lost/ppm_lost, and time armed (each "
        "armed record counted until the next record).")
    stats.add_argument("dir", type=Path, metavar="DIR", help=dir_help)
    stats.add_argument("--json", action="store_true", help="print one JSON object")
    stats.set_defaults(func=cmd_stats)

    plot = sub.add_parser(
        "plot", help="log against truth.csv and sticks.csv, stacked subplots (PNG)",
        description="Logged attitude and rates against the plant truth (DIR/truth.csv), "
        "stick widths sent (DIR/sticks.csv) and logged, motor commands and rotor speeds, as "
        "stacked subplots on one time axis (s since the flight CPU's reset). Needs "
        f"matplotlib: {plots.INSTALL_HINT}.")
    plot.add_argument("dir", type=Path, metavar="DIR", help=dir_help)
    plot.add_argument("--out", type=Path, required=True, metavar="FILE.png", help="image file")
    plot.add_argument("--flight", type=_flight_number, metavar="N",
                      help="flight to plot (default: the last on the card)")
    plot.set_defaults(func=cmd_plot)

    export = sub.add_parser(
        "export", help="the flight's log, truth, sticks and budget as ULog, MCAP or CSV",
        description="One flight (default: the last) as ULog (PX4's format: pyulog, "
        "PlotJuggler), MCAP with JSON schemas (Foxglove, PlotJuggler) or one "
        "CSV in time order: its card records (fields as logged and in SI), truth.csv, "
        "sticks.csv and budget.json. Topics and fields: tools/export.py.")
    export.add_argument("dir", type=Path, metavar="DIR", help=dir_help)
    export.add_argument("--format", required=True, choices=("ulog", "mcap", "csv"))
    export.add_argument("--out", type=Path, required=True, metavar="FILE")
    export.add_argument("--flight", type=_flight_number, metavar="N",
                        help="flight to export (default: the last on the card)")
    export.set_defaults(func=cmd_export)
