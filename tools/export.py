"""`kaylion log export DIR --format ulog|mcap|csv --out FILE`: a flight's log, truth, sticks and
budget in the formats flight-log tools open (PlotJuggler, Foxglove, pyulog).

What goes out, from the flight folder (tools/tables.py reads it):
- `log`: the flight's card records, every layout field as logged (seq, t_ms, roll in cdeg,
  ...; their C types) and the SI columns derived by unit (t_s, roll_deg, p_rad_s, ...), plus
  `flight` and `offset` (the record's byte offset in its LOG file); time: t_ms, the flight
  CPU's clock since reset;
- `truth`: truth.csv, the plant's state at 100 Hz (plant/simulator.py TRUTH_COLUMNS, SI);
- `sticks`: sticks.csv, each PPM frame's channel widths (us);
- `budget`: budget.json, the cycle, UART and SRAM figures and what was dropped where.
truth.csv, sticks.csv and budget.json are the folder's last flight's: they go out with that
flight only (the default), and a note says so when another flight is exported.

All times are ns since power-on (the truth's and sticks' `t`, the records' t_ms), one clock.
The formats:
- ulog: topics `kaylion_log`, `kaylion_truth`, `kaylion_sticks` (timestamp in us, then the
  fields above), the budget as info messages `budget.<path>` (e.g. budget.loop.cycles_max),
  and `sys_name`, `kaylion.flight`, `kaylion.log_layout` (tools/ulog.py);
- mcap: channels `/kaylion/log`, `/kaylion/truth`, `/kaylion/sticks` and `/kaylion/budget`
  (one message), JSON messages with a JSON schema each giving every field's unit
  (tools/mcap_export.py);
- csv: one table in time order, `t_s` then `log/<field>`, `truth/<column>`,
  `sticks/<channel>`, a row per message with the other topics' cells empty (the budget is
  not a time series: it stays in budget.json).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from tools.card import LogToolError, load_card
from tools.tables import card_records, read_sticks, read_truth, time_order
from tools.ulog import UlogTopic, write_ulog

__all__ = ["Topic", "FlightLog", "flight_log", "export_flight", "FORMATS", "TRUTH_UNITS"]

FORMATS = ("ulog", "mcap", "csv")
NS_PER_S = 1_000_000_000
TRUTH_UNITS = {"t": "s", "x": "m", "y": "m", "z": "m", "u": "m/s", "v": "m/s", "w": "m/s",
               "phi": "rad", "theta": "rad", "psi": "rad", "p": "rad/s", "q": "rad/s",
               "r": "rad/s", "omega1": "rad/s", "omega2": "rad/s", "omega3": "rad/s",
               "omega4": "rad/s", "vbat": "V", "ibat": "A", "soc": "1"}
SI_UNITS = {"_s": "s", "_deg": "deg", "_rad_s": "rad/s"}


@dataclass(frozen=True)
class Topic:
    """One time series: `data` a structured array, `time_ns` each row's time since power-on,
    `units` each field's unit."""

    name: str
    time_ns: np.ndarray
    data: np.ndarray
    units: dict[str, str]


@dataclass(frozen=True)
class FlightLog:
    flight: int
    flights: int
    layout: str  # the flight's fields as name:ctype:unit, comma-separated
    topics: list[Topic]
    budget: dict[str, Any] | None
    notes: list[str]


def _record_units(layout: Any, names: tuple[str, ...]) -> dict[str, str]:
    units = {"flight": "1", "offset": "B"}
    units.update({f.name: f.unit for f in layout})
    for name in names:
        for suffix, unit in SI_UNITS.items():
            if name not in units and name.endswith(suffix):
                units[name] = unit
    return units


def flight_log(path: str | Path, flight: int | None = None) -> FlightLog:
    """The topics of flight `flight` (default: the last) of the flight folder or card at
    `path` (module docstring); LogToolError for a card or file that cannot be read."""
    card = load_card(path)
    flights = card.decode.flights
    n = len(flights)
    number = n if flight is None else flight
    records = card_records(card.decode, number)
    layout = flights[number - 1].layout
    data = records[[f for f in records.dtype.names or () if f != "file"]]
    topics = [Topic("log", records["t_ms"].astype(np.int64) * 1_000_000, data,
                    _record_units(layout, data.dtype.names or ()))]
    notes: list[str] = []
    budget = None
    root = card.root
    if number != n:
        notes.append(f"flight {number} of {n}: truth, sticks and budget are the folder's last "
                     "flight's, and left out")
    else:
        for name, read, units in (("truth", read_truth, TRUTH_UNITS), ("sticks", read_sticks,
                                                                      None)):
            if (root / f"{name}.csv").is_file():
                table = read(root)
                topics.append(Topic(name, np.round(table["t"] * NS_PER_S).astype(np.int64),
                                    table, units or {c: "s" if c == "t" else "us"
                                                     for c in table.dtype.names or ()}))
            else:
                notes.append(f"{root / (name + '.csv')} not found: no {name} topic")
        budget = _read_budget(root / "budget.json", notes)
    fields = ",".join(f"{f.name}:{f.ctype}:{f.unit}" for f in layout)
    return FlightLog(number, n, fields, topics, budget, notes)


def _read_budget(path: Path, notes: list[str]) -> dict[str, Any] | None:
    if not path.is_file():
        notes.append(f"{path} not found: no budget")
        return None
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise LogToolError(f"{path}: not a budget.json kaylion wrote: {err}") from err
    if not isinstance(value, dict):
        raise LogToolError(f"{path}: not a budget.json kaylion wrote: not a JSON object")
    return value


def flat_figures(value: Any, prefix: str = "budget") -> dict[str, str | int | float | bool]:
    """Every number, flag and string of a JSON value under its dotted path (lists by index;
    nulls left out)."""
    out: dict[str, str | int | float | bool] = {}
    if isinstance(value, dict):
        for key, v in value.items():
            out.update(flat_figures(v, f"{prefix}.{key}"))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.update(flat_figures(v, f"{prefix}.{i}"))
    elif value is not None:
        out[prefix] = value
    return out


def write_csv(log: FlightLog, out: Any) -> None:
    """The csv form (module docstring)."""
    columns: list[tuple[int, str]] = [(i, f) for i, t in enumerate(log.topics)
                                      for f in t.data.dtype.names or ()]
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["t_s", *(f"{log.topics[i].name}/{f}" for i, f in columns)])
    cells = [t.data.tolist() for t in log.topics]
    position = {(i, f): k for i, t in enumerate(log.topics)
                for k, f in enumerate(t.data.dtype.names or ())}
    for i, r in time_order([t.time_ns for t in log.topics]):
        values = cells[i][r]
        line = [repr(int(log.topics[i].time_ns[r]) / NS_PER_S)]
        line += [_cell(values[position[(i, f)]]) if j == i else "" for j, f in columns]
        writer.writerow(line)


def _cell(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def export_flight(path: str | Path, fmt: str, out: str | Path,
                  flight: int | None = None) -> FlightLog:
    """Write flight `flight` of `path` as `fmt` (one of FORMATS) to `out`."""
    if fmt not in FORMATS:
        raise LogToolError(f"--format {fmt}: one of {', '.join(FORMATS)}")
    log = flight_log(path, flight)
    target = Path(out)
    try:
        if fmt == "csv":
            with target.open("w", encoding="utf-8", newline="") as fh:
                write_csv(log, fh)
        else:
            with target.open("wb") as fh:
                _binary_writer(fmt)(log, fh)
    except OSError as err:
        raise LogToolError(f"{target}: cannot write: {err.strerror or err}") from err
    return log


def write_flight_ulog(log: FlightLog, out: BinaryIO) -> None:
    """The ulog form (module docstring)."""
    topics = [UlogTopic(f"kaylion_{t.name}", t.time_ns // 1000, t.data) for t in log.topics]
    info: dict[str, str | int | float | bool] = {
        "sys_name": "KayLion", "kaylion.flight": log.flight, "kaylion.log_layout": log.layout}
    if log.budget is not None:
        info.update(flat_figures(log.budget))
    write_ulog(out, topics, info)


def _binary_writer(fmt: str) -> Any:
    if fmt == "ulog":
        return write_flight_ulog
    from tools.mcap_export import write_flight_mcap  # the mcap package, only when asked

    return write_flight_mcap
