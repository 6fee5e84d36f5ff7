"""Serial link budget: bytes per frame times frame rate against a UART's capacity.

Spec: WIRE_FORMATS §1.4 [COMPUTED] (10 bits per byte for 8N1: start + 8 data + stop) and
SEED_FACTS (115200 baud 8N1 = 11,520 bytes/s, 57.6 bytes per 5 ms tick). Plain arithmetic on
floats; no baud-rate error (the USART model applies UBRR rounding, §4).
"""

from dataclasses import dataclass
from math import isfinite

from protocols.errors import BuildError


def bits_per_byte(data_bits: int = 8, parity: bool = False, stop_bits: int = 1) -> int:
    """UART frame bits per byte: 1 start + data + parity + stop (8N1 -> 10, 8N2 -> 11)."""
    if data_bits not in (5, 6, 7, 8, 9):
        raise BuildError(f"data bits must be 5..9, got {data_bits!r}")
    if stop_bits not in (1, 2):
        raise BuildError(f"stop bits must be 1 or 2, got {stop_bits!r}")
    return 1 + data_bits + (1 if parity else 0) + stop_bits


@dataclass(frozen=True, slots=True)
class LinkLoad:
    bytes_per_s: float  # offered load
    capacity_bytes_per_s: float  # baud / bits per byte
    utilisation: float  # load / capacity
    fits: bool  # utilisation <= 1
    frame_time_s: float  # wire time of one frame


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not isfinite(value):
        raise BuildError(f"{name} must be a finite number, got {value!r}")
    if value <= 0:
        raise BuildError(f"{name} must be positive, got {value!r}")
    return float(value)


def link_load(
    bytes_per_frame: int, rate_hz: float, baud: float, bits_per_byte: int = 10
) -> LinkLoad:
    """Load of `bytes_per_frame` sent `rate_hz` times a second on a `baud` UART."""
    size = _positive("bytes_per_frame", bytes_per_frame)
    rate = _positive("rate_hz", rate_hz)
    capacity = _positive("baud", baud) / _positive("bits_per_byte", bits_per_byte)
    load = size * rate
    return LinkLoad(load, capacity, load / capacity, load <= capacity, size / capacity)


def max_rate_hz(bytes_per_frame: int, baud: float, bits_per_byte: int = 10) -> float:
    """Highest frame rate the link carries (back-to-back frames)."""
    size = _positive("bytes_per_frame", bytes_per_frame)
    return _positive("baud", baud) / _positive("bits_per_byte", bits_per_byte) / size


def bytes_per_tick(baud: float, tick_s: float, bits_per_byte: int = 10) -> float:
    """Bytes the link carries in one control tick (115200 8N1, 5 ms -> 57.6)."""
    return (
        _positive("baud", baud)
        / _positive("bits_per_byte", bits_per_byte)
        * _positive("tick_s", tick_s)
    )
