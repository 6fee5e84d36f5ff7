"""The files of an emulated flight: the card folder and the OpenLog's EEPROM image it flies with,
and what it writes: the card, truth.csv (the plant's truth at 100 Hz), sticks.csv (the channel
widths of each PPM frame the receiver sent), budget.json and the EEPROM image."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from firmware_model.openlog_firmware import EEPROM_BYTES, SdCard
from tools.errors import InputFileError
from tools.flight import FlightResult

__all__ = ["read_card", "read_eeprom", "write_outputs", "EEPROM_FILE", "STICK_COLUMNS"]

EEPROM_FILE = "openlog_eeprom.bin"
STICK_COLUMNS = ("t", "thr", "ail", "ele", "rud", "aux1", "aux2", "aux3")


def read_card(sd_dir: Path) -> SdCard:
    """The card folder as OpenLog would find it (upper-case 8.3 names)."""
    files = {}
    if sd_dir.is_dir():
        for path in sorted(sd_dir.iterdir()):
            if path.is_file():
                files[path.name.upper()] = path.read_bytes()
    return SdCard.from_files(files)


def read_eeprom(path: Path) -> bytearray | None:
    """The EEPROM image beside a card, or None when there is none (an erased OpenLog)."""
    if not path.exists():
        return None
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputFileError(f"{path}: cannot read the OpenLog EEPROM image: "
                             f"{err.strerror or err}") from err
    if len(data) != EEPROM_BYTES:
        raise InputFileError(f"{path}: an OpenLog EEPROM image is {EEPROM_BYTES} bytes, this is "
                             f"{len(data)}; delete it to start from an erased OpenLog")
    return bytearray(data)


def write_outputs(out: Path, result: FlightResult, budget: dict[str, Any]) -> None:
    """The card, the EEPROM image, truth.csv, sticks.csv and budget.json into `out`."""
    sd = out / "sd"
    sd.mkdir(parents=True, exist_ok=True)
    for name, data in result.card.items():
        (sd / name).write_bytes(data)
    (out / EEPROM_FILE).write_bytes(bytes(result.openlog.eeprom))
    with (out / "truth.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(result.truth_columns)
        w.writerows([f"{v:.9g}" for v in row] for row in result.truth)
    with (out / "sticks.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        n = len(result.sticks[0]) if result.sticks else len(STICK_COLUMNS)
        w.writerow(STICK_COLUMNS[:n])
        # as the receiver turns them into PPM: to the nearest microsecond (hil_bridge/radio.py)
        w.writerows([f"{row[0]:.6f}", *(int(round(v)) for v in row[1:])]
                    for row in result.sticks)
    (out / "budget.json").write_text(json.dumps(budget, indent=2, sort_keys=True) + "\n")
