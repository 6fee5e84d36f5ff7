"""The recorded stick inputs of a flight as a stick program, for `kaylion fly --replay-inputs`:
the chapter validated its model by feeding a flight's recorded inputs to the simulator
(Figs. 11.10, 11.11).

Two records hold a flight's inputs:

- an emulated flight's `sticks.csv` (tools/flight_files.py): every frame the transmitter sent,
  at its start time, in the receiver's channel order. Replayed, the transmitter sends the same
  widths at the same instants (a frame starts every 22.5 ms from t = 0 in both flights), so
  with the same vehicle, firmware and seed the replay flies the recorded flight byte for byte.
- a card (a real OpenLog's, or an emulated flight's sd/): the throttle, aileron, elevator and
  rudder widths the firmware decoded, logged with each record; each is held from its record
  to the next (zero-order hold), the aux channels at rest.

Before the first recorded frame every channel is at rest (tools/scenario.py REST_US).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_model.settings import FirmwareSettings
from tools.card import LogToolError, read_numeric_csv
from tools.log_series import card_series
from tools.scenario import CHANNELS, FIRMWARE_CHANNELS, REST_US

__all__ = ["replay_program", "RecordedInputs"]

STICKS_FILE = "sticks.csv"
_CARD_CHANNELS = ("thr", "ail", "ele", "rud")


class RecordedInputs:
    """Stick widths recorded at instants: `widths[k]` (CHANNELS order) from `t_ns[k]` on."""

    def __init__(self, t_ns: np.ndarray, widths: np.ndarray, source: str) -> None:
        self.t_ns = t_ns
        self.widths = widths
        self.source = source
        self._rest = [float(REST_US[ch]) for ch in CHANNELS]

    def __call__(self, t_ns: int) -> list[float]:
        k = int(np.searchsorted(self.t_ns, t_ns, side="right")) - 1
        if k < 0:
            return list(self._rest)
        return [float(v) for v in self.widths[k]]

    @property
    def end_s(self) -> float:
        return float(self.t_ns[-1]) * 1e-9


def _from_sticks_csv(path: Path, settings: FirmwareSettings) -> RecordedInputs:
    table = read_numeric_csv(path, ["t"])
    names = [n for n in table if n != "t"]
    # the receiver's channel j is the firmware's channel_map[j]; CHANNELS order for the program
    firmware_names = list(settings.channel_map)
    rows = len(table["t"])
    widths = np.array([[float(REST_US[ch]) for ch in CHANNELS]] * rows)
    for name in names:
        if name not in firmware_names:
            raise LogToolError(f"{path}: column {name!r} is not a channel of the firmware's "
                               f"channel_map ({', '.join(firmware_names)})")
        widths[:, FIRMWARE_CHANNELS.index(name)] = table[name]
    t_ns = np.round(table["t"] * 1e9).astype(np.int64)
    return RecordedInputs(t_ns, widths, str(path))


def _from_card(path: Path) -> RecordedInputs:
    series = card_series(path)
    missing = [c for c in _CARD_CHANNELS if c not in series]
    if missing:
        raise LogToolError(f"{path}: the log has no {', '.join(missing)} field(s) to replay")
    rows = len(series["t"])
    widths = np.array([[float(REST_US[ch]) for ch in CHANNELS]] * rows)
    for name, channel in zip(_CARD_CHANNELS, CHANNELS[:4], strict=True):
        widths[:, CHANNELS.index(channel)] = series[name]
    t_ns = np.round(series["t"] * 1e9).astype(np.int64)
    return RecordedInputs(t_ns, widths, str(path))


def replay_program(path: str | Path, settings: FirmwareSettings) -> RecordedInputs:
    """The stick program of a recorded flight: `path` is a flight folder (its sticks.csv, else
    its card), a sticks.csv, or a card folder (module docstring)."""
    p = Path(path)
    if not p.exists():
        raise LogToolError(f"{p}: no such file or folder")
    if p.is_file():
        return _from_sticks_csv(p, settings)
    if (p / STICKS_FILE).is_file():
        return _from_sticks_csv(p / STICKS_FILE, settings)
    return _from_card(p)
