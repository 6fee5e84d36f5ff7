"""One flight flown, as `kaylion fly` flies it and `kaylion.fly` returns it: the flight of a
scenario (tools/flight.py), its budget report (tools/report.py), its files when given a folder
(tools/flight_files.py), its wire trace when asked (tools/traces.py), and its card, truth and
sticks as numpy structured arrays (tools/tables.py).

A flight into a folder that already holds a card continues it (the next LOG file), with the
OpenLog EEPROM image beside it, exactly as `kaylion fly` does; without a folder the card
starts blank and nothing is written but the trace.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from protocols.logrecord import decode_card
from tools.flight import DEFAULT_PLANT_RATE_HZ, Flight, FlightResult
from tools.flight_files import EEPROM_FILE, STICK_COLUMNS, read_card, read_eeprom, write_outputs
from tools.report import flight_report, summary_lines
from tools.scenario import Scenario, load_scenario
from tools.tables import card_records, to_frame
from tools.traces import TraceInfo, plan_trace

__all__ = ["Flown", "fly"]

NS_PER_S = 1_000_000_000


@dataclass
class Flown:
    """A flight flown: `records` (its records on the card), `truth` and `sticks` as
    structured arrays (tools/tables.py), `budget` (budget.json's dict), `card` (every file
    on the card, bytes), `result` (the flight with its vehicle and every component)."""

    result: FlightResult
    budget: dict[str, Any]
    truth: np.ndarray
    sticks: np.ndarray
    wall_s: float
    trace: TraceInfo | None
    out: Path | None

    @property
    def card(self) -> dict[str, bytes]:
        return self.result.card

    @functools.cached_property
    def records(self) -> np.ndarray:
        """This flight's records, decoded from the card on first use (`kaylion fly` has no
        need of them: decoding a long card takes a second or more)."""
        logs = sorted((n, d) for n, d in self.card.items() if n.startswith("LOG"))
        decode = decode_card(logs)
        mine = [fs.flight for fs in decode.flights if fs.file == self.result.log_name]
        return card_records(decode, mine[-1]) if mine else np.zeros(0, [("flight", "<u2")])

    def summary(self) -> list[str]:
        """The lines `kaylion fly` prints."""
        lines = summary_lines(self.result, self.budget, self.wall_s)
        return lines + ([self.trace.line()] if self.trace is not None else [])

    def frame(self, name: str = "records") -> Any:
        """`records`, `truth` or `sticks` as a pandas DataFrame (pandas must be installed)."""
        return to_frame(getattr(self, name))


def _table(rows: list[tuple[float, ...]], columns: tuple[str, ...], kind: str) -> np.ndarray:
    """Rows in memory as the structured array their CSV file reads as (tools/tables.py): `t`
    float64, the other columns `kind`, rounded to the nearest integer for an integer kind (as
    the receiver rounds the stick widths, and sticks.csv holds them); as many columns as a row
    has."""
    names = columns[:len(rows[0])] if rows else columns
    out = np.zeros(len(rows), dtype=[(c, "<f8" if c == "t" else kind) for c in names])
    if rows:
        table = np.array(rows, dtype=np.float64)
        rounds = np.dtype(kind).kind in "iu"
        for i, name in enumerate(names):
            out[name] = np.round(table[:, i]) if rounds and name != "t" else table[:, i]
    return out


def fly(scenario: str | Scenario | None = None, *, seed: int | None = None,
        duration_s: float | None = None, out: str | Path | None = None,
        trace: str | Path | None = None, trace_window: str | None = None,
        vehicle: str | None = None, ideal: bool = False,
        plant_rate_hz: int = DEFAULT_PLANT_RATE_HZ,
        progress: Callable[[float], None] | None = None, board: str = "model",
        firmware: str | Path | None = None,
        sticks: Callable[[int], list[float]] | None = None, escs: str = "model") -> Flown:
    """Fly `scenario` (a built-in name, a .toml path or a Scenario; default hover).

    seed, duration_s: the scenario's unless given. out: a folder to write as `kaylion fly`
    does (continuing a card already there). trace, trace_window: a VCD wire trace and its
    window, "START:END" in s (tools/traces.py). vehicle: a vehicle TOML. ideal: the chapter's
    symmetric vehicle, not the one built from the seed. plant_rate_hz: the
    plant's integration rate (it must divide 1e9). board: what runs the flight firmware,
    "model" or "simavr" (its avr-gcc binary on simavr; a trace then has the wires, not the
    model's task markers). firmware: a firmware settings file in place of the packaged one.
    sticks: a stick program in place of the scenario's (t_ns -> the widths in
    tools/scenario.py CHANNELS order; tools/replay_inputs.py).
    escs: what runs the ESCs, "model" or "simavr" (the ESC binary on simavr, one runner each)."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    folder = Path(out) if out is not None else None
    request = plan_trace(trace, trace_window, duration_s or sc.duration_s)
    card = read_card(folder / "sd") if folder is not None else None
    eeprom = read_eeprom(folder / EEPROM_FILE) if folder is not None else None
    if folder is not None and request is not None and \
            request.path.absolute().is_relative_to(folder.absolute()):
        folder.mkdir(parents=True, exist_ok=True)  # a trace into the flight's own folder
    tracer = request.open() if request is not None else None
    flight = Flight(sc, seed=seed, duration_s=duration_s, card=card, openlog_eeprom=eeprom,
                    plant_dt_ns=NS_PER_S // plant_rate_hz, vehicle_path=vehicle, ideal=ideal,
                    board=board, escs=escs,
                    firmware_path=None if firmware is None else str(firmware),
                    sticks=sticks)
    if tracer is not None:
        tracer.attach(flight.vehicle.wires, flight.firmware if board == "model" else None,
                      flight.vehicle.avr.name)
    started = time.perf_counter()
    result = flight.run(progress=progress)
    wall = time.perf_counter() - started
    budget = flight_report(result, flight.duration_ns / NS_PER_S)
    budget["wall_seconds"] = wall
    info = None
    if tracer is not None:
        info = tracer.finish(flight.duration_ns, f"kaylion fly {sc.name}, seed {flight.seed}")
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        write_outputs(folder, result, budget)
    return Flown(result, budget, _table(result.truth, result.truth_columns, "<f8"),
                 _table(result.sticks, STICK_COLUMNS, "<u2"), wall, info, folder)
