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
_SLICE_NS = 100_000_000  # the span of changes write_vcd merges at once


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
    # A slice of time at a time, each signal's changes in it merged by a stable sort (so
    # changes at one instant keep the signals' order): the whole flight merged at once, its
    # changes then as Python ints, took 550 MB for a 30 s hover against 20 bytes a change.
    change = writer.change
    # A signal whose changes are out of time order (a board behind a pty stamps bytes as they
    # come, and one can be stamped before the last one's stop bit) is put in order first, as
    # the merge of the whole flight at once did.
    signals = [s if _in_order(s.times) else _sorted(s) for s in signals]
    total = sum(len(s.times) for s in signals)
    last = max((int(s.times[-1]) for s in signals if len(s.times)), default=start_ns)
    lo = [0] * len(signals)
    t0 = start_ns
    while t0 <= last:
        t1 = t0 + _SLICE_NS
        times, levels, which = [], [], []
        for i, s in enumerate(signals):
            hi = int(np.searchsorted(s.times, t1, side="left"))
            if hi > lo[i]:
                times.append(s.times[lo[i]:hi])
                levels.append(s.levels[lo[i]:hi])
                which.append(np.full(hi - lo[i], i, np.int32))
                lo[i] = hi
        if times:
            t, lv, w = np.concatenate(times), np.concatenate(levels), np.concatenate(which)
            order = np.argsort(t, kind="stable")
            for when, i, level in zip(t[order].tolist(), w[order].tolist(),
                                      lv[order].tolist(), strict=True):
                change(variables[i], when, level)
        t0 = t1
    writer.close(end_ns)
    return VcdStats(len(signals), total)


def _in_order(times: np.ndarray) -> bool:
    return len(times) < 2 or bool(np.all(times[1:] >= times[:-1]))


def _sorted(s: Signal) -> Signal:
    order = np.argsort(s.times, kind="stable")
    return Signal(s.scope, s.name, s.initial, s.times[order], s.levels[order])
