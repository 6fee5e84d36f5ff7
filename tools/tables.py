"""A flight's files as numpy structured arrays: the card's records, truth.csv and sticks.csv
(what `kaylion.read_card`, `kaylion.read_truth` and `kaylion.read_sticks` return, and what
`kaylion log export` writes out).

The card's array has a row per record, as the card decoder reads it (tools/card.py,
protocols.logrecord): `flight` (1-based), `file`, `offset` (of the record in that file), every
field of the layout in its own C type (seq u16, t_ms u32, roll s16 in cdeg, ...; the values as
logged), then the SI columns derived by unit as `kaylion log decode` derives them (t_s,
roll_deg, p_rad_s, ...; float64). truth.csv's array has its columns as float64 (SI units,
plant/simulator.py TRUTH_COLUMNS); sticks.csv's has t (s, float64) and each channel's width
(us, uint16). `as_frame=True` gives a pandas DataFrame instead, when pandas is installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from protocols.logrecord import CardDecode
from tools.card import (
    STICKS_FILE,
    TRUTH_FILE,
    TRUTH_REQUIRED,
    LogToolError,
    decoded_columns,
    load_card,
    read_numeric_csv,
)

__all__ = ["read_card", "read_truth", "read_sticks", "card_records", "to_frame", "time_order",
           "CTYPE_DTYPES"]

CTYPE_DTYPES = {"u8": "<u1", "s8": "<i1", "u16": "<u2", "s16": "<i2", "u32": "<u4",
                "s32": "<i4"}
FILE_NAME_CHARS = 12  # LOG#####.TXT


def to_frame(array: np.ndarray) -> Any:
    """The array as a pandas DataFrame (ImportError with the install line without pandas)."""
    try:
        import pandas
    except ImportError:
        raise ImportError("as_frame=True needs pandas, which kaylion does not install: "
                          "pip install pandas") from None
    return pandas.DataFrame(array)


def card_records(decode: CardDecode, flight: int | None = None) -> np.ndarray:
    """The records of one flight (1-based) or of every flight, as a structured array (module
    docstring); LogToolError for a flight the card does not have, or flights of different
    layouts asked for together."""
    flights = decode.flights
    if flight is not None and not 1 <= flight <= len(flights):
        raise LogToolError(f"flight {flight}: the card has flight(s) 1..{len(flights)}")
    chosen = flights if flight is None else [flights[flight - 1]]
    layouts = {fs.layout for fs in chosen}
    if len(layouts) > 1:
        raise LogToolError(f"the card's {len(chosen)} flights have different log layouts: "
                           "read one at a time (flight=N)")
    layout = chosen[0].layout if chosen else ()
    _raw, derived = decoded_columns(chosen)
    index = {f.name: i for i, f in enumerate(layout)}
    dtype = ([("flight", "<u2"), ("file", f"<U{FILE_NAME_CHARS}"), ("offset", "<i8")]
             + [(f.name, CTYPE_DTYPES[f.ctype]) for f in layout]
             + [(d.column, "<f8") for d in derived])
    numbers = {fs.flight for fs in chosen}
    records = [r for r in decode.records if r.flight in numbers]
    out = np.zeros(len(records), dtype=dtype)
    if not records:
        return out
    out["flight"] = [r.flight for r in records]
    out["file"] = [r.file for r in records]
    out["offset"] = [r.offset for r in records]
    values = np.array([r.values for r in records], dtype=np.int64)
    for f in layout:
        out[f.name] = values[:, index[f.name]]
    for d in derived:
        out[d.column] = values[:, index[d.field]] / d.divisor
    return out


def read_card(path: str | Path, flight: int | None = None, *, as_frame: bool = False) -> Any:
    """The records of the card at `path` (a flight folder holding sd/, or the card folder),
    of one flight or all (module docstring)."""
    records = card_records(load_card(path).decode, flight)
    return to_frame(records) if as_frame else records


def _flight_file(path: str | Path, name: str) -> Path:
    p = Path(path)
    return p / name if p.is_dir() else p


def read_truth(path: str | Path, *, as_frame: bool = False) -> Any:
    """truth.csv (of the flight folder `path`, or the file itself): the plant's state at
    100 Hz, each column float64 in SI units."""
    table = read_numeric_csv(_flight_file(path, TRUTH_FILE), TRUTH_REQUIRED)
    out = np.zeros(len(table["t"]), dtype=[(name, "<f8") for name in table])
    for name, column in table.items():
        out[name] = column
    return to_frame(out) if as_frame else out


def read_sticks(path: str | Path, *, as_frame: bool = False) -> Any:
    """sticks.csv (of the flight folder `path`, or the file itself): each PPM frame the
    receiver sent: t (s) and each channel's width (us)."""
    table = read_numeric_csv(_flight_file(path, STICKS_FILE), ("t",))
    names = list(table)
    out = np.zeros(len(table["t"]), dtype=[(n, "<f8" if n == "t" else "<u2") for n in names])
    for name, column in table.items():
        out[name] = column
    return to_frame(out) if as_frame else out


def time_order(stamps: list[np.ndarray]) -> list[tuple[int, int]]:
    """(series, row) of every row of several time series, in time order (at equal times, in
    the order the series are given, each in its own order)."""
    times = np.concatenate([np.asarray(t, np.int64) for t in stamps] or [np.zeros(0, np.int64)])
    which = np.concatenate([np.full(len(t), i, np.int64) for i, t in enumerate(stamps)]
                           or [np.zeros(0, np.int64)])
    row = np.concatenate([np.arange(len(t)) for t in stamps] or [np.zeros(0, np.int64)])
    order = np.lexsort((row, which, times))
    return list(zip(which[order].tolist(), row[order].tolist(), strict=True))
