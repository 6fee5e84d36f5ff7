"""One codec fuzz target's run so far, and the state file a long run resumes from.

A target's inputs depend only on the seed, the mode and the target's name: each target has its
own random stream (seeded with "SEED:NAME") and its own corpus, so how a run is cut into
slices, how many processes share it, and where it was stopped and resumed do not change which
inputs a target gets (tests/tools/test_fuzz_codecs.py). The state file holds every target's
statistics, random state and corpus as JSON, written whole to a temporary file and renamed, so
a run killed while saving keeps the state before.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["TargetStats", "TargetRun", "StateFileError", "save_runs", "load_runs", "hold_state"]

STATE_VERSION = 1


@dataclass
class TargetStats:
    tried: int = 0
    declared_errors: int = 0
    failures: list[tuple[bytes, str]] = field(default_factory=list)
    structured: int = 0  # inputs made structure-aware
    checked: int = 0  # inputs of a format with a checksum (all of them, or none)
    past_checksum: int = 0  # inputs that got past it (tools/fuzz_frames.py `Shape`)
    decoded: int = 0  # inputs the target decoded to something
    first_failure: int | None = None  # the number of the input (1-based) that failed first

    @property
    def past_share(self) -> float | None:
        """Share of inputs past the checksum; None for a format without one."""
        return self.past_checksum / self.checked if self.checked else None


@dataclass
class TargetRun:
    """Where one target's fuzzing has got to: what it found, its random state, its corpus."""

    name: str
    stats: TargetStats
    rng: random.Random
    corpus: list[bytes]

    @classmethod
    def start(cls, name: str, seed: int, corpus: list[bytes]) -> TargetRun:
        return cls(name, TargetStats(), random.Random(f"{seed}:{name}"), list(corpus))

    def to_json(self) -> dict[str, Any]:
        stats = asdict(self.stats)
        stats["failures"] = [[data.hex(), what] for data, what in self.stats.failures]
        version, internal, gauss = self.rng.getstate()
        return {"stats": stats, "rng": [version, list(internal), gauss],
                "corpus": [base64.b64encode(c).decode("ascii") for c in self.corpus]}

    @classmethod
    def from_json(cls, name: str, data: dict[str, Any]) -> TargetRun:
        stats = dict(data["stats"])
        stats["failures"] = [(bytes.fromhex(h), str(w)) for h, w in stats["failures"]]
        rng = random.Random()
        version, internal, gauss = data["rng"]
        rng.setstate((version, tuple(internal), gauss))
        corpus = [base64.b64decode(c, validate=True) for c in data["corpus"]]
        return cls(name, TargetStats(**stats), rng, corpus)


class StateFileError(Exception):
    """A fuzz state file cannot be resumed from; the message names the file and the reason."""


_HELD: list[Any] = []  # the lock files this process holds, open until it exits


def hold_state(path: Path) -> None:
    """Lock `path` for this process (an flock on PATH.lock, released when it exits), so that
    two runs on one state file cannot overwrite each other's progress; StateFileError if
    another process holds it or the lock cannot be made."""
    lock = path.with_name(path.name + ".lock")
    try:
        handle = open(lock, "a")  # noqa: SIM115 - held open for the process's life
    except OSError as err:
        raise StateFileError(f"cannot write --state {path}: {err}") from err
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        handle.close()
        raise StateFileError(f"fuzz state {path} is in use by another run ({lock} is "
                             "locked): wait for it, or give another --state") from err
    _HELD.append(handle)


def save_runs(path: Path, seed: int, mode: str, runs: dict[str, TargetRun]) -> None:
    """Write every target's run to `path`, atomically (module docstring)."""
    data = {"kaylion_fuzz_state": STATE_VERSION, "seed": seed, "mode": mode,
            "targets": {name: run.to_json() for name, run in sorted(runs.items())}}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, separators=(",", ":")) + "\n")
    os.replace(tmp, path)


def load_runs(path: Path, seed: int, mode: str) -> dict[str, TargetRun]:
    """The runs saved in `path` by a run with this seed and mode; StateFileError if it is not a
    fuzz state file, is damaged, or belongs to another seed or mode."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise StateFileError(f"cannot read fuzz state {path}: {err}") from err
    except json.JSONDecodeError as err:
        raise StateFileError(f"fuzz state {path} is not JSON (line {err.lineno}): "
                             "damaged, or not a state file") from err
    if not isinstance(data, dict) or data.get("kaylion_fuzz_state") != STATE_VERSION:
        raise StateFileError(f"{path} is not a kaylion fuzz state (version {STATE_VERSION})")
    if data.get("seed") != seed or data.get("mode") != mode:
        raise StateFileError(f"fuzz state {path} is of seed {data.get('seed')} mode "
                             f"{data.get('mode')}, not seed {seed} mode {mode}: resume it with "
                             "those, or give another --state")
    try:
        return {name: TargetRun.from_json(name, entry)
                for name, entry in data["targets"].items()}
    except (KeyError, TypeError, ValueError) as err:
        raise StateFileError(f"fuzz state {path} is damaged: {type(err).__name__}: {err}") \
            from err
