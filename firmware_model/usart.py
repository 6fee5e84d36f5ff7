"""USART0 of the ATmega328P: baud generator, receive FIFO, RX/TX ring buffers, TX line timing.

What it models (WIRE_FORMATS §4 "USART0 baud" [DS formula, SIMAVR avr_uart.c, ARD
HardwareSerial.cpp]):
- Baud: normal mode baud = f/(16 (UBRR+1)), U2X mode f/(8 (UBRR+1)); one bit lasts exactly
  (UBRR+1)*16 (or *8) CPU clocks, as simavr's `avr_uart_baud_write` derives it, so a byte (8N1,
  10 bits) lasts 10 * that many cycles. `usart_setting_for` picks U2X/UBRR as the Arduino core's
  `HardwareSerial::begin()` does: U2X first with UBRR = (f/4/baud - 1)/2, normal mode with
  (f/8/baud - 1)/2 when that exceeds 4095 (or for 57600 at 16 MHz). At 8 MHz, 115200 gives U2X,
  UBRR 8, 8e6/72 = 111,111.1 baud, -3.549 % (-35,494 ppm).
- Receive: a byte is complete when its stop bit ends; it enters the 2-byte receive FIFO (UDR0).
  If the FIFO already holds 2 unread bytes, the new byte is lost and DOR0 is set (counted as a
  hardware overrun). The USART_RX ISR reads one byte per run into the RX ring (Arduino
  `_rx_complete_irq`); a full ring drops the byte (counted). The ring holds size - 1 bytes, as
  Arduino's head/tail ring does.
- Transmit: the USART_UDRE ISR moves one byte from the TX ring into UDR0; the byte starts on the
  wire when the shift register is free and its stop bit ends one byte time later; UDR0 is empty
  again (next UDRE request) when the byte moves into the shift register. [Simplification: every
  byte goes through the ring; Arduino's direct-write shortcut when both are empty saves one ISR.]

The line into RXD carries what a sender put on it at the sender's own baud (`listen_to`):
where this receiver does not read that baud cleanly (`firmware_model.uart_sampling`), each byte
becomes what the receiver reads of an isolated frame, counted in `rx_misread`.

The peripheral owns its two interrupt sources (USART_RX, USART_UDRE: `rx_source`,
`udre_source`) and their ISR bodies, those of the Arduino core's HardwareSerial. `run_isrs`
serialises them exactly as the chip's interrupt controller would (the lower vector wins a tie,
one main instruction between two ISRs, firmware_model/interrupts.py) for as long as no other
source requests; a single ISR is a run of one. The chip (firmware_model/atmega328p.py) owns
the arbitration with the other sources.

Times here are CPU cycles (ints), except the TX line's stop-bit times (ns, `take_tx`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from firmware_model.errors import FirmwareConfigError
from firmware_model.interrupts import (
    ENTRY_CYCLES,
    MAIN_INSTRUCTIONS_BETWEEN,
    NEVER,
    VECTORS,
    InterruptController,
    InterruptSource,
)
from firmware_model.uart_sampling import (
    LinkVerdict,
    ReceiverTiming,
    SenderBaud,
    analyse_link,
    received_byte,
)

__all__ = ["UsartSetting", "usart_setting_for", "Usart0", "BITS_PER_FRAME", "RX_FIFO_DEPTH"]

_V_RX: Final = VECTORS["USART_RX"]
_V_UDRE: Final = VECTORS["USART_UDRE"]
_U2X0_BIT: Final = 1  # UCSR0A bit 1 (datasheet, avr-libc iom328p.h)
BITS_PER_FRAME: Final = 10  # 8N1: start + 8 data + stop
_UBRR_MAX: Final = 4095
RX_FIFO_DEPTH: Final = 2  # UDR0 receive buffer: two bytes (datasheet "USART Receiver")


@dataclass(frozen=True)
class UsartSetting:
    """The baud generator's configuration and what it gives, all as exact integers."""

    f_cpu_hz: int
    baud_nominal: int
    u2x: bool
    ubrr: int

    @property
    def clocks_per_bit(self) -> int:
        """CPU clocks per bit: (UBRR+1)*8 with U2X, *16 without."""
        return (self.ubrr + 1) * (8 if self.u2x else 16)

    @property
    def byte_cycles(self) -> int:
        """CPU cycles of one 8N1 frame (10 bits)."""
        return BITS_PER_FRAME * self.clocks_per_bit

    @property
    def actual_baud(self) -> tuple[int, int]:
        """Actual baud as an exact ratio (numerator, denominator) = (f_cpu, clocks per bit)."""
        return self.f_cpu_hz, self.clocks_per_bit

    @property
    def actual_baud_int(self) -> int:
        """Actual baud, floored to an integer (111,111 at 8 MHz / 115200)."""
        return self.f_cpu_hz // self.clocks_per_bit

    @property
    def error_ppm(self) -> int:
        """(actual - nominal) / nominal in parts per million, rounded to nearest (-35,494)."""
        num = (self.f_cpu_hz - self.baud_nominal * self.clocks_per_bit) * 1_000_000
        den = self.baud_nominal * self.clocks_per_bit
        # round half away from zero on an exact ratio
        q, r = divmod(abs(num), den)
        if 2 * r >= den:
            q += 1
        return q if num >= 0 else -q

    @property
    def capacity_bytes_per_s(self) -> tuple[int, int]:
        """Line capacity in bytes/s as an exact ratio (f_cpu, byte cycles)."""
        return self.f_cpu_hz, self.byte_cycles

    def byte_ns(self) -> int:
        """One frame's duration in ns, floored (exact at 8 MHz: 90,000 ns)."""
        return self.byte_cycles * 1_000_000_000 // self.f_cpu_hz

    @property
    def registers(self) -> dict[str, int]:
        """UBRR0H/L and UCSR0A as the firmware writes them."""
        return {
            "UBRR0H": self.ubrr >> 8,
            "UBRR0L": self.ubrr & 0xFF,
            "UCSR0A": (1 << _U2X0_BIT) if self.u2x else 0,
        }


def usart_setting_for(f_cpu_hz: int, baud: int) -> UsartSetting:
    """U2X and UBRR for `baud` at `f_cpu_hz`, chosen as Arduino's HardwareSerial::begin does."""
    if f_cpu_hz <= 0 or baud <= 0:
        raise FirmwareConfigError(f"usart: f_cpu_hz and baud must be > 0, got {f_cpu_hz}, {baud}")
    u2x = True
    ubrr = (f_cpu_hz // 4 // baud - 1) // 2
    if (f_cpu_hz == 16_000_000 and baud == 57600) or ubrr > _UBRR_MAX:
        u2x = False
        ubrr = (f_cpu_hz // 8 // baud - 1) // 2
    if ubrr < 0 or ubrr > _UBRR_MAX:
        raise FirmwareConfigError(
            f"usart: baud {baud} is not reachable at f_cpu {f_cpu_hz} Hz (UBRR would be {ubrr})"
        )
    return UsartSetting(f_cpu_hz, baud, u2x, ubrr)


class Usart0:
    """USART0: RX FIFO and ring, TX ring and line, its two interrupt sources, counters.

    `ic` is the chip's interrupt controller; `rx_isr_cycles` and `udre_isr_cycles` the
    occupancy of the two ISRs (cost table); `ns_num / ns_den` the chip clock's F_CPU / 1e9 in
    lowest terms, for the TX line's stop-bit times in ns.
    """

    def __init__(self, setting: UsartSetting, rx_buffer_bytes: int = 64, tx_buffer_bytes: int = 64,
                 *, ic: InterruptController | None = None, rx_isr_cycles: int = 0,
                 udre_isr_cycles: int = 0, ns_num: int = 1, ns_den: int = 125) -> None:
        if rx_buffer_bytes < 2 or tx_buffer_bytes < 2:
            raise FirmwareConfigError("usart: ring buffers need at least 2 bytes")
        self.setting = setting
        self.byte_cycles = setting.byte_cycles
        self.rx_size = rx_buffer_bytes
        self.tx_size = tx_buffer_bytes
        self.ic = ic if ic is not None else InterruptController()
        self.rx_isr_cycles = rx_isr_cycles
        self.udre_isr_cycles = udre_isr_cycles
        self._ns_num = ns_num
        self._ns_den = ns_den
        self.rx_source: InterruptSource = _RxCompleteIsr(self)
        self.udre_source: InterruptSource = _DataRegisterEmptyIsr(self)
        self.rx_link: LinkVerdict | None = None
        self._misread: list[int] | None = None
        self.reset()

    def reset(self) -> None:
        """Power-on state: empty FIFO and rings, idle line, zero counters."""
        # a list of byte values, not a bytearray: compiled, list.extend/append/index are
        # primitives, the bytearray's are generic method calls
        self.rx_ring: list[int] = []
        self.rx_ring_times: list[int] = []  # cycle each byte in the RX ring was put there
        self.tx_ring: list[int] = []  # byte values, a list for the same reason as rx_ring
        self.tx_ring_times: list[int] = []  # when each queued byte became available (cycles)
        self.shift_end = 0  # cycle at which the TX shift register finishes its byte
        self.udr_empty_at = 0  # cycle at which UDR0 became (or becomes) empty
        # the RX line: each byte's stop-bit end (cycles) and the byte, not yet taken by the ISR
        self._rx_t: list[int] = []
        self._rx_b: list[int] = []
        self._rx_i = 0
        # the TX line: each byte's stop-bit end (ns) and the byte, drained by take_tx
        self._line_t: list[int] = []
        self._line_b: list[int] = []
        self.rx_bytes = 0  # bytes that reached the RX ring
        self.rx_dor = 0  # hardware overruns (DOR0): lost in the FIFO
        self.rx_ring_drops = 0  # bytes the ISR read but the ring had no room for
        self.rx_misread = 0  # bytes this receiver read as another value (baud mismatch)
        self.tx_bytes = 0  # bytes completed on the TX line
        self.tx_queued = 0  # bytes accepted into the TX ring

    # RX line ------------------------------------------------------------------------------

    def listen_to(self, sender: SenderBaud, f_cpu_hz: int) -> LinkVerdict:
        """The RXD line is driven at `sender`'s baud: how this receiver (at `f_cpu_hz`) reads
        it, and from now on each byte as it reads it."""
        rx = ReceiverTiming(f_cpu_hz, self.setting.ubrr, self.setting.u2x)
        verdict = analyse_link(sender, rx)
        self.rx_link = verdict
        self._misread = None if verdict.data_ok and verdict.stop_ok else [
            received_byte(sender, rx, b, next_start=True)[0] for b in range(256)]
        return verdict

    @property
    def rx_line_last(self) -> int:
        """The stop-bit cycle of the last byte on the RX line not yet taken, or -1."""
        return self._rx_t[-1] if len(self._rx_t) > self._rx_i else -1

    def rx_line(self, cycles: list[int], data: bytes) -> None:
        """Bytes whose stop bits end at `cycles` (in order, none before the last) on RXD."""
        table = self._misread
        if table is None:
            self._rx_b.extend(data)
            self._rx_t.extend(cycles)
            return
        read = [table[b] for b in data]
        self.rx_misread += sum(1 for a, b in zip(read, data, strict=True) if a != b)
        self._rx_b.extend(read)
        self._rx_t.extend(cycles)

    @property
    def rx_capacity(self) -> int:
        """Bytes the RX ring can hold (size - 1: head == tail means empty)."""
        return self.rx_size - 1

    def rx_take(self) -> tuple[bytes, list[int]]:
        """The main loop reads every byte in the RX ring: (bytes, put cycle of each)."""
        data = bytes(self.rx_ring)
        times = self.rx_ring_times
        self.rx_ring = []
        self.rx_ring_times = []
        return data, times

    def rx_unread(self, data: bytes, times: list[int]) -> None:
        """Give back bytes the main loop has not consumed yet (they stay first in the ring)."""
        self.rx_ring[:0] = list(data)
        self.rx_ring_times[:0] = times

    # TX side ------------------------------------------------------------------------------

    @property
    def tx_capacity(self) -> int:
        """Bytes the TX ring can hold (size - 1)."""
        return self.tx_size - 1

    def tx_free(self) -> int:
        """Free bytes in the TX ring (Serial.availableForWrite)."""
        return self.tx_size - 1 - len(self.tx_ring)

    def tx_enqueue(self, data: bytes, cycle: int) -> int:
        """Serial.write into the TX ring at `cycle`; returns how many bytes fitted."""
        n = min(len(data), self.tx_free())
        if n:
            self.tx_ring.extend(data[:n])
            self.tx_ring_times.extend([cycle] * n)
            self.tx_queued += n
        return n

    def udre_request(self) -> int:
        """Cycle at which the UDRE interrupt is requested next (NEVER: ring empty, UDRIE off)."""
        if not self.tx_ring:
            return NEVER
        t = self.tx_ring_times[0]
        return t if t > self.udr_empty_at else self.udr_empty_at

    def rx_request(self) -> int:
        """Cycle at which the next RX complete interrupt is requested (NEVER: line idle)."""
        return self._rx_t[self._rx_i] if self._rx_i < len(self._rx_t) else NEVER

    def take_tx(self, t_ns: int) -> tuple[list[int], bytes]:
        """The TX line's bytes whose stop bits end by `t_ns`: (times in ns, bytes). They are
        stamped when shifted out, in order."""
        line_t = self._line_t
        k = len(line_t)
        while k and line_t[k - 1] > t_ns:
            k -= 1
        if k == len(line_t):
            data = bytes(self._line_b)
            self._line_t = []
            self._line_b = []
            return line_t, data
        times = line_t[:k]
        data = bytes(self._line_b[:k])
        if k:
            del line_t[:k]
            del self._line_b[:k]
        return times, data

    # the two ISRs -------------------------------------------------------------------------

    def run_isrs(self, stop: int, others: int, want: int,
                 done: Callable[[], bool] | None) -> tuple[bool, int]:
        """USART_RX and USART_UDRE ISRs, serialised by the interrupt controller's rules (RX
        wins ties: lower vector), while no other source has requested (`others`: its earliest
        request; the other sources all have lower vectors, so one pending when the CPU is free
        goes first) and until `stop`. Stops early once the RX ring holds `want` bytes, or `done()`
        holds (checked after each ISR, with the rings up to date).

        Returns (that condition was met, the last ISR's end cycle or -1 when none ran); the
        controller's `busy_until` and statistics include every ISR run.
        """
        ic = self.ic
        rx_t = self._rx_t
        rx_b = self._rx_b
        i = self._rx_i
        n = len(rx_t)
        # The rings change only here while the loop runs, and are updated in bulk (before
        # done() looks at them, and at the end): the bytes put into the RX ring are
        # rx_b[run0:run0 + len(new_t)] (a full ring stays full until the main loop reads it,
        # so the bytes put are a prefix of those read; new_t holds their put cycles), and
        # the k bytes taken from the TX ring are its first k.
        ring = self.rx_ring
        ring_times = self.rx_ring_times
        ring_len = len(ring)
        run0 = i
        new_t: list[int] = []
        rx_cap = self.rx_size - 1
        txr = self.tx_ring
        txt = self.tx_ring_times
        k = 0
        tx_n = len(txr)
        busy = ic.busy_until
        rx_cost = self.rx_isr_cycles
        ud_cost = self.udre_isr_cycles
        bc = self.byte_cycles
        shift_end = self.shift_end
        udr_empty = self.udr_empty_at
        line_t = self._line_t
        line_b = self._line_b
        ns_num, ns_den = self._ns_num, self._ns_den
        tracing = ic.spans is not None  # a trace's ISR spans (InterruptController.note_span)
        rx_runs = rx_lat = rx_max = ud_runs = ud_lat = ud_max = 0
        put = drops = 0
        end = -1
        hit = False
        while True:
            r_rx = rx_t[i] if i < n else NEVER
            if k < tx_n:
                t0 = txt[k]
                r_ud = t0 if t0 > udr_empty else udr_empty
            else:
                r_ud = NEVER
            r = r_rx if r_rx < r_ud else r_ud
            start = r if r > busy else busy
            # another source pending when the CPU is free has a lower vector: it goes first
            if start >= others or start >= stop:
                break
            if r_rx <= start:
                # bytes completing while the 2-byte FIFO is full are lost (DOR0)
                j = i + RX_FIFO_DEPTH
                if j < n and rx_t[j] <= start:
                    m = j
                    while m < n and rx_t[m] <= start:
                        m += 1
                    self.rx_dor += m - j
                    del rx_t[j:m]
                    del rx_b[j:m]
                    n = len(rx_t)
                end = start + rx_cost
                if tracing:
                    ic.note_span(start, end, _V_RX)
                lat = start - r_rx + ENTRY_CYCLES
                rx_runs += 1
                rx_lat += lat
                if lat > rx_max:
                    rx_max = lat
                if ring_len < rx_cap:  # _rx_complete_irq: a full ring drops the byte
                    new_t.append(end)
                    ring_len += 1
                    put += 1
                else:
                    drops += 1
                i += 1
            else:
                # UDR0 empty: the ring's next byte moves into UDR0, and onto the line when the
                # shift register is free; UDR0 is empty again when it moves there
                end = start + ud_cost
                if tracing:
                    ic.note_span(start, end, _V_UDRE)
                lat = start - r_ud + ENTRY_CYCLES
                ud_runs += 1
                ud_lat += lat
                if lat > ud_max:
                    ud_max = lat
                k += 1
                s0 = end if end > shift_end else shift_end
                shift_end = s0 + bc
                udr_empty = s0
                line_t.append((shift_end * ns_den + ns_num - 1) // ns_num)  # clock.ns_at
            busy = end + MAIN_INSTRUCTIONS_BETWEEN
            if ring_len >= want:
                hit = True
                break
            if done is not None:
                self.shift_end = shift_end
                self.udr_empty_at = udr_empty
                if new_t:
                    ring.extend(rx_b[run0:run0 + len(new_t)])
                    ring_times.extend(new_t)
                    new_t = []
                run0 = i
                if k:
                    line_b.extend(txr[:k])
                    if k == len(txr):  # the usual case: a fresh list is cheaper than a del
                        txr = self.tx_ring = []
                        txt = self.tx_ring_times = []
                    else:
                        del txr[:k]
                        del txt[:k]
                    k = 0
                if done():
                    hit = True
                    break
                tx_n = len(txr)
        if new_t:
            ring.extend(rx_b[run0:run0 + len(new_t)])
            ring_times.extend(new_t)
        if k:
            line_b.extend(txr[:k])
            if k == len(txr):
                self.tx_ring = []
                self.tx_ring_times = []
            else:
                del txr[:k]
                del txt[:k]
        if end >= 0:
            ic.busy_until = busy
        self.shift_end = shift_end
        self.udr_empty_at = udr_empty
        self.rx_bytes += put
        self.rx_ring_drops += drops
        self.tx_bytes += ud_runs
        if rx_runs:
            ic.account(_V_RX, rx_runs, rx_runs * rx_cost, rx_max, rx_lat)
        if ud_runs:
            ic.account(_V_UDRE, ud_runs, ud_runs * ud_cost, ud_max, ud_lat)
        if i > 4096:
            del rx_t[:i]
            del rx_b[:i]
            i = 0
        self._rx_i = i
        return hit, end


class _RxCompleteIsr(InterruptSource):
    """USART_RX: a byte in UDR0; the ISR moves it into the RX ring."""

    def __init__(self, usart: Usart0) -> None:
        super().__init__(_V_RX)
        self.usart = usart

    def request(self) -> int:
        return self.usart.rx_request()

    def run(self, start: int) -> int:
        return self.usart.run_isrs(start + 1, NEVER, NEVER, None)[1]


class _DataRegisterEmptyIsr(InterruptSource):
    """USART_UDRE: UDR0 empty with bytes in the TX ring; the ISR moves the next one into UDR0."""

    def __init__(self, usart: Usart0) -> None:
        super().__init__(_V_UDRE)
        self.usart = usart

    def request(self) -> int:
        return self.usart.udre_request()

    def run(self, start: int) -> int:
        return self.usart.run_isrs(start + 1, NEVER, NEVER, None)[1]
