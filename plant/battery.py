"""1-cell LiPo: open-circuit voltage vs state of charge, internal resistance, sag under load.

Model (ESTIMATE, WIRE_FORMATS s7): terminal voltage V = OCV(SoC) - R_int * I, with OCV the
rested-cell table of WIRE_FORMATS s7 ([LIPO], ampow chart) interpolated linearly in SoC, and
R_int a constant 0.1 ohm. Charge is counted against an effective capacity,
usable_capacity_fraction * nameplate (360 mAh, chapter 11.3), so d(SoC)/dt = -I / C_eff. The
fraction stands for what a small pouch cell really delivers at about 5 C; plant/calibration.py
fits it so the default vehicle's hover reaches the cutoff voltage after the chapter's 8 minutes.

"Empty" is the loaded terminal voltage below the cutoff (3.4 V, chapter 11.3). At SoC = 0 the
cell's protection circuit is taken to open: no voltage, no current.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import Final

COULOMBS_PER_MAH: Final = 3.6


def open_circuit_voltage_v(soc: float, table_soc: Sequence[float], table_v: Sequence[float]) -> float:
    """Rested-cell voltage (V) at state of charge `soc` (0..1, clamped), linear between table rows."""
    if soc <= table_soc[0]:
        return table_v[0]
    if soc >= table_soc[-1]:
        return table_v[-1]
    k = bisect.bisect_right(table_soc, soc)
    s0 = table_soc[k - 1]
    v0 = table_v[k - 1]
    return v0 + (table_v[k] - v0) * (soc - s0) / (table_soc[k] - s0)


def terminal_voltage_v(ocv_v: float, current_a: float, internal_resistance_ohm: float) -> float:
    """Loaded terminal voltage (V) drawing `current_a` (A, positive = discharge)."""
    return ocv_v - internal_resistance_ohm * current_a


def soc_rate_per_s(current_a: float, capacity_mah: float, usable_fraction: float) -> float:
    """d(SoC)/dt (1/s) while drawing `current_a` from a cell of effective capacity fraction * mAh."""
    return -current_a / (usable_fraction * capacity_mah * COULOMBS_PER_MAH)
