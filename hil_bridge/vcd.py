"""A wire trace's signals (hil_bridge/trace.py) as a VCD file: IEEE 1364's value change dump,
what GTKWave, PulseView (sigrok) and most logic-analyser viewers open.

Written with pyvcd: timescale 1 ns, times in ns since power-on (a window's file starts at the
window, with every signal's level there as its $dumpvars), one scope `kaylion` holding a
scope per component and its pins as 1-bit wires, and the window's end as the last
timestamp. The header names no date, so the same flight gives the same file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TextIO

import numpy as np
from vcd import VCDWriter

from hil_bridge.trace import Signal

__all__ = ["write_vcd", "VcdStats", "TOP_SCOPE"]

TOP_SCOPE = "kaylion"


@dataclass(frozen=True)
class VcdStats:
    signals: int
    changes: int


def write_vcd(out: TextIO, signals: list[Signal], start_ns: int, end_ns: int,
              comment: str = "") -> VcdStats:
    """Every change of `signals` in time order into `out`, from `start_ns` to `end_ns`."""
    writer = VCDWriter(out, timescale="1 ns", date="", comment=comment, version="kaylion",
                       init_timestamp=start_ns)
    variables = [writer.register_var(f"{TOP_SCOPE}.{s.scope}", s.name, "wire", size=1,
                                     init=s.initial) for s in signals]
    times = np.concatenate([s.times for s in signals] or [np.zeros(0, np.int64)])
    levels = np.concatenate([s.levels for s in signals] or [np.zeros(0, np.uint8)])
    which = np.concatenate([np.full(len(s.times), i, np.int32) for i, s in enumerate(signals)]
                           or [np.zeros(0, np.int32)])
    order = np.argsort(times, kind="stable")
    change = writer.change
    for t, i, level in zip(times[order].tolist(), which[order].tolist(),
                           levels[order].tolist(), strict=True):
        change(variables[i], t, level)
    writer.close(end_ns)
    return VcdStats(len(signals), len(times))
