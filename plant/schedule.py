"""Per-motor duty inputs over time (the `kaylion plant run` INPUTS.csv), parsed from text.

Format: a header row `t_s,duty1,duty2,duty3,duty4`, then one row per change: time in seconds
(strictly increasing, first >= 0) and four MOSFET duties in 0..1. A row's duties hold from its
time until the next row's (zero-order hold); before the first row the duties are 0. Blank lines
are ignored. The caller reads the file; this module only parses its text, so errors name the
source and the 1-based line number.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass

from plant.errors import ScheduleError

SCHEDULE_COLUMNS = ("t_s", "duty1", "duty2", "duty3", "duty4")


@dataclass(frozen=True)
class DutySchedule:
    """Rows of (t_s, (duty1..duty4)), time strictly increasing."""

    times_s: tuple[float, ...]
    duties: tuple[tuple[float, float, float, float], ...]

    def at(self, t_s: float) -> tuple[float, float, float, float]:
        """Duties held at time t_s (s): the last row at or before it, zeros before the first."""
        k = bisect.bisect_right(self.times_s, t_s)
        return self.duties[k - 1] if k > 0 else (0.0, 0.0, 0.0, 0.0)

    @property
    def end_s(self) -> float:
        """Time (s) of the last row."""
        return self.times_s[-1]


def parse_duty_schedule(lines: Iterable[str], source: str = "<inputs>") -> DutySchedule:
    """Parse INPUTS.csv text lines; raise ScheduleError naming `source` and the row on bad input."""
    return _parse(list(lines), source)


def _parse(lines: list[str], source: str) -> DutySchedule:
    times: list[float] = []
    rows: list[tuple[float, float, float, float]] = []
    header_seen = False
    for lineno, raw in enumerate(lines, start=1):
        text = raw.strip()
        if not text:
            continue
        try:
            cells = [c.strip() for c in next(csv.reader([text]))]
        except (csv.Error, StopIteration) as err:
            raise ScheduleError(f"{source}: row {lineno}: malformed CSV: {err}") from err
        if not header_seen:
            if tuple(cells) != SCHEDULE_COLUMNS:
                raise ScheduleError(
                    f"{source}: row {lineno}: header must be {','.join(SCHEDULE_COLUMNS)}, "
                    f"got {','.join(cells)}"
                )
            header_seen = True
            continue
        if len(cells) != len(SCHEDULE_COLUMNS):
            raise ScheduleError(
                f"{source}: row {lineno}: expected {len(SCHEDULE_COLUMNS)} values, got {len(cells)}"
            )
        values = []
        for name, cell in zip(SCHEDULE_COLUMNS, cells, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise ScheduleError(
                    f"{source}: row {lineno}: {name} is not a number: {cell!r}"
                ) from None
            if not math.isfinite(value):
                raise ScheduleError(f"{source}: row {lineno}: {name} is not finite: {cell!r}")
            values.append(value)
        t = values[0]
        if t < 0.0:
            raise ScheduleError(f"{source}: row {lineno}: t_s must be >= 0, got {t!r}")
        if times and t <= times[-1]:
            raise ScheduleError(
                f"{source}: row {lineno}: t_s {t!r} does not increase (previous {times[-1]!r})"
            )
        for name, d in zip(SCHEDULE_COLUMNS[1:], values[1:], strict=True):
            if not 0.0 <= d <= 1.0:
                raise ScheduleError(f"{source}: row {lineno}: {name} {d!r} is outside 0..1")
        times.append(t)
        rows.append((values[1], values[2], values[3], values[4]))
    if not header_seen:
        raise ScheduleError(f"{source}: row 1: empty file, expected header {','.join(SCHEDULE_COLUMNS)}")
    if not times:
        raise ScheduleError(f"{source}: no data rows after the header")
    return DutySchedule(tuple(times), tuple(rows))
