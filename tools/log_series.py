"""A flight's log records as time series in SI units: what `kaylion compare` and `kaylion fly
--replay-inputs` read from a card (an emulated flight's or a real OpenLog's).

The card is read and decoded by tools/card.py (`load_card`); each field becomes one numpy
array converted by its unit in the flight's header: ms -> s (`t`), cdeg -> deg, mrad/s ->
rad/s; stick widths stay in us and the PID outputs in mV (their unit "1" in the layout is the
firmware's mV). Records of a flight are in the order they were logged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tools.card import LoadedCard, LogToolError, load_card

__all__ = ["flight_series", "card_series"]

_SCALE = {"ms": 1e-3, "cdeg": 1e-2, "mrad/s": 1e-3}


def flight_series(card: LoadedCard, flight: int | None = None) -> dict[str, np.ndarray]:
    """Every field of one flight on the card (None: the last) in SI units; `t` in seconds."""
    flights = card.decode.flights
    if flight is None:
        flight = flights[-1].flight
    stats = next((f for f in flights if f.flight == flight), None)
    if stats is None:
        raise LogToolError(f"{card.card_dir}: no flight {flight} on the card "
                           f"({len(flights)} flight(s))")
    records = [r for r in card.decode.records if r.flight == flight]
    if len(records) < 2:
        raise LogToolError(f"{card.card_dir}: flight {flight} has {len(records)} record(s); "
                           "nothing to compare")
    values = np.array([r.values for r in records], dtype=float)
    out: dict[str, np.ndarray] = {}
    for i, field in enumerate(stats.layout):
        column = values[:, i] * _SCALE.get(field.unit, 1.0)
        out["t" if field.name == "t_ms" else field.name] = column
    if "t" not in out:
        raise LogToolError(f"{card.card_dir}: flight {flight}'s layout has no t_ms field")
    return out


def card_series(path: str | Path, flight: int | None = None) -> dict[str, np.ndarray]:
    """`flight_series` of the card at `path` (a flight folder or its sd/)."""
    return flight_series(load_card(path), flight)
