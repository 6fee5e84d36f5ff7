"""The ATmega328P interrupt model: vector table, one ISR at a time, priority, latency, load.

What it models (WIRE_FORMATS §4 "Interrupt" [DS DS40001984A p.35]):
- Vector numbers as the datasheet's table lists them (RESET = 1 ... SPM_READY = 26); when
  several interrupts are pending, the lowest vector number is served first.
- One ISR at a time (the I flag is cleared on entry; the firmware never re-enables it inside an
  ISR). The response takes 4 cycles (PC pushed) plus the vector's JMP (3) before the ISR's first
  instruction; RETI takes 4; after RETI at least one main-program instruction runs before the
  next pending interrupt is taken (counted as 1 cycle, the shortest instruction).
- An ISR's occupancy is the cost-table figure of that ISR, which already includes response,
  JMP, prologue, body, epilogue and RETI (firmware_model/costs.toml `uart_rx_isr` etc.). The
  latency reported is the time from the request to the ISR's first instruction: waiting for the
  running ISR (and the one main instruction after its RETI) plus the 4 + 3 response.
- [Simplification] A multi-cycle main instruction in progress (up to 4 cycles extra latency) and
  interrupts disabled by the main program (short cli/sei sections) are not modelled.

An `InterruptSource` is one request line with its ISR: a peripheral (or the firmware, for an
ISR body of its own) says when it next requests and what running the ISR does; the chip
(firmware_model/atmega328p.py) holds its sources as data, sorted by vector, and asks the
controller to serialise them.

Times are CPU cycles (ints).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

__all__ = [
    "VECTORS",
    "VECTOR_NAMES",
    "RESPONSE_CYCLES",
    "JMP_CYCLES",
    "RETI_CYCLES",
    "MAIN_INSTRUCTIONS_BETWEEN",
    "InterruptController",
    "InterruptSource",
    "VectorStats",
    "NEVER",
    "ENTRY_CYCLES",
]

# ATmega328P interrupt vectors, datasheet numbering (1 = RESET). Data, not code.
VECTORS: Final[dict[str, int]] = {
    "RESET": 1, "INT0": 2, "INT1": 3, "PCINT0": 4, "PCINT1": 5, "PCINT2": 6, "WDT": 7,
    "TIMER2_COMPA": 8, "TIMER2_COMPB": 9, "TIMER2_OVF": 10, "TIMER1_CAPT": 11,
    "TIMER1_COMPA": 12, "TIMER1_COMPB": 13, "TIMER1_OVF": 14, "TIMER0_COMPA": 15,
    "TIMER0_COMPB": 16, "TIMER0_OVF": 17, "SPI_STC": 18, "USART_RX": 19, "USART_UDRE": 20,
    "USART_TX": 21, "ADC": 22, "EE_READY": 23, "ANALOG_COMP": 24, "TWI": 25, "SPM_READY": 26,
}
VECTOR_NAMES: Final[dict[int, str]] = {number: name for name, number in VECTORS.items()}

RESPONSE_CYCLES: Final = 4  # PC push; +4 when waking from sleep (the model never sleeps)
JMP_CYCLES: Final = 3  # the vector slot's JMP
RETI_CYCLES: Final = 4
MAIN_INSTRUCTIONS_BETWEEN: Final = 1  # cycles of main program guaranteed between two ISRs
ENTRY_CYCLES: Final = RESPONSE_CYCLES + JMP_CYCLES  # request to the ISR's first instruction
# "never": far beyond any flight (2**60 cycles is millennia) and still a short int under
# mypyc, whose tagged ints box anything from 2**62 up and compare it through the slow path.
NEVER: Final = 1 << 60


@dataclass(frozen=True)
class VectorStats:
    """What one vector did: runs, cycles spent, worst and total latency (cycles)."""

    name: str
    runs: int
    cycles: int
    max_latency: int
    total_latency: int


class _VectorTally:
    """One vector's running statistics (a native object's int fields: updating them allocates
    nothing, where an element of an int list is a boxed int replaced on every update)."""

    def __init__(self) -> None:
        self.runs = 0
        self.cycles = 0
        self.max_latency = 0
        self.total_latency = 0


class InterruptSource:
    """One interrupt request line and its ISR (module docstring)."""

    def __init__(self, vector: int) -> None:
        self.vector = vector

    def request(self) -> int:
        """The cycle of the next (or pending) request; NEVER when none is due."""
        return NEVER

    def run(self, start: int) -> int:
        """Take the request with the ISR starting at `start`: its effects, its statistics
        (`InterruptController.service`); returns the cycle its RETI completes."""
        raise NotImplementedError


class InterruptController:
    """Serialises ISRs on the one CPU and keeps per-vector statistics.

    The caller (the flight loop) knows the requests; it asks `choose` which pending request the
    CPU takes next and then `service`s it. `busy_until` is the first cycle at which another ISR
    may start.
    """

    def __init__(self) -> None:
        # Each ISR's (start, end, vector) while a trace asks for them (`record_spans`); None,
        # the usual case, costs the ISR paths one comparison.
        self.spans: list[int] | None = None
        self.spans_from = 0
        self.spans_until = 0
        self.reset()

    def record_spans(self, from_cycle: int, until_cycle: int) -> list[int]:
        """From now on keep every ISR that starts in [from_cycle, until_cycle) as three ints
        in the returned list: its start cycle, the cycle its RETI completes, its vector."""
        self.spans = []
        self.spans_from = from_cycle
        self.spans_until = until_cycle
        return self.spans

    def note_span(self, start: int, end: int, vector: int) -> None:
        """One ISR for `spans` (called only while it is a list)."""
        spans = self.spans
        if spans is not None and self.spans_from <= start < self.spans_until:
            spans.append(start)
            spans.append(end)
            spans.append(vector)

    def reset(self) -> None:
        """No ISR running; statistics cleared (a span recording goes on)."""
        self.busy_until = 0
        self.isr_cycles = 0
        size = max(VECTORS.values()) + 1
        self._tally = [_VectorTally() for _ in range(size)]

    def next_start(self, request_cycle: int) -> int:
        """The cycle an ISR requested at `request_cycle` could start, if chosen."""
        busy = self.busy_until
        return request_cycle if request_cycle > busy else busy

    @staticmethod
    def choose(requests: list[tuple[int, int]], busy_until: int) -> int:
        """Index of the request the CPU takes next among (request_cycle, vector) pairs.

        The CPU becomes free at max(busy_until, earliest request); of the requests pending then,
        the lowest vector number wins.
        """
        earliest = min(r for r, _ in requests)
        free = earliest if earliest > busy_until else busy_until
        best = -1
        best_vector = 1 << 30
        for i, (request, vector) in enumerate(requests):
            if request <= free and vector < best_vector:
                best, best_vector = i, vector
        return best

    def service(self, request_cycle: int, vector: int, cost_cycles: int) -> int:
        """Run one ISR (occupancy `cost_cycles`) requested at `request_cycle`; returns the cycle
        its RETI completes."""
        busy = self.busy_until
        start = request_cycle if request_cycle > busy else busy
        end = start + cost_cycles
        self.busy_until = end + MAIN_INSTRUCTIONS_BETWEEN
        self.isr_cycles += cost_cycles
        latency = start - request_cycle + RESPONSE_CYCLES + JMP_CYCLES
        if self.spans is not None:
            self.note_span(start, end, vector)
        t = self._tally[vector]
        t.runs += 1
        t.cycles += cost_cycles
        t.total_latency += latency
        if latency > t.max_latency:
            t.max_latency = latency
        return end

    def account(self, vector: int, runs: int, cycles: int, max_latency: int,
                total_latency: int) -> None:
        """Add the statistics of ISRs a caller serialised itself (a batched fast path that
        applied the same rule as `service`)."""
        t = self._tally[vector]
        t.runs += runs
        t.cycles += cycles
        self.isr_cycles += cycles
        t.total_latency += total_latency
        if max_latency > t.max_latency:
            t.max_latency = max_latency

    def stats(self) -> dict[str, VectorStats]:
        """Per-vector statistics of every vector that ran."""
        return {
            VECTOR_NAMES[v]: VectorStats(VECTOR_NAMES[v], t.runs, t.cycles, t.max_latency,
                                         t.total_latency)
            for v, t in enumerate(self._tally)
            if t.runs
        }

    def load_ppm(self, elapsed_cycles: int) -> int:
        """ISR load: ISR cycles per million elapsed cycles."""
        if elapsed_cycles <= 0:
            return 0
        return self.isr_cycles * 1_000_000 // elapsed_cycles
