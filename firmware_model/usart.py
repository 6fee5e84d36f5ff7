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

Times here are CPU cycles (ints). The interrupt timing (when an ISR actually runs) belongs to the
caller (firmware_model/flight.py, firmware_model/interrupts.py); this class holds the state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from firmware_model.errors import FirmwareConfigError

__all__ = ["REGISTERS", "BITS", "UsartSetting", "usart_setting_for", "Usart0", "BITS_PER_FRAME", "RX_FIFO_DEPTH"]

# Register addresses (data space) and bit positions, ATmega328P datasheet / avr-libc iom328p.h.
REGISTERS: Final[dict[str, int]] = {
    "UCSR0A": 0xC0, "UCSR0B": 0xC1, "UCSR0C": 0xC2, "UBRR0L": 0xC4, "UBRR0H": 0xC5, "UDR0": 0xC6,
}
BITS: Final[dict[str, tuple[str, int]]] = {
    "RXC0": ("UCSR0A", 7), "TXC0": ("UCSR0A", 6), "UDRE0": ("UCSR0A", 5), "FE0": ("UCSR0A", 4),
    "DOR0": ("UCSR0A", 3), "UPE0": ("UCSR0A", 2), "U2X0": ("UCSR0A", 1), "MPCM0": ("UCSR0A", 0),
    "RXCIE0": ("UCSR0B", 7), "TXCIE0": ("UCSR0B", 6), "UDRIE0": ("UCSR0B", 5),
    "RXEN0": ("UCSR0B", 4), "TXEN0": ("UCSR0B", 3),
    "UCSZ01": ("UCSR0C", 2), "UCSZ00": ("UCSR0C", 1),
}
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
            "UCSR0A": (1 << BITS["U2X0"][1]) if self.u2x else 0,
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
    """USART0 state: RX FIFO and ring, TX ring and line, counters. Times in CPU cycles."""

    def __init__(self, setting: UsartSetting, rx_buffer_bytes: int = 64, tx_buffer_bytes: int = 64):
        if rx_buffer_bytes < 2 or tx_buffer_bytes < 2:
            raise FirmwareConfigError("usart: ring buffers need at least 2 bytes")
        self.setting = setting
        self.byte_cycles = setting.byte_cycles
        self.rx_size = rx_buffer_bytes
        self.tx_size = tx_buffer_bytes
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
        self.rx_bytes = 0  # bytes that reached the RX ring
        self.rx_dor = 0  # hardware overruns (DOR0): lost in the FIFO
        self.rx_ring_drops = 0  # bytes the ISR read but the ring had no room for
        self.tx_bytes = 0  # bytes completed on the TX line
        self.tx_queued = 0  # bytes accepted into the TX ring

    # RX side ------------------------------------------------------------------------------

    @property
    def rx_capacity(self) -> int:
        """Bytes the RX ring can hold (size - 1: head == tail means empty)."""
        return self.rx_size - 1

    def rx_isr_put(self, byte: int, cycle: int) -> None:
        """The USART_RX ISR body: UDR0 -> RX ring, dropping (counted) when the ring is full."""
        ring = self.rx_ring
        if len(ring) >= self.rx_size - 1:
            self.rx_ring_drops += 1
            return
        ring.append(byte)
        self.rx_ring_times.append(cycle)
        self.rx_bytes += 1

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

    def udre_request(self) -> int | None:
        """Cycle at which the UDRE interrupt is requested next (None: ring empty, UDRIE off)."""
        if not self.tx_ring:
            return None
        t = self.tx_ring_times[0]
        return t if t > self.udr_empty_at else self.udr_empty_at

    def udre_isr(self, cycle: int) -> tuple[int, int]:
        """The USART_UDRE ISR body at `cycle`: ring -> UDR0 -> line.

        Returns (stop-bit end cycle, byte). UDR0 is empty again when the byte enters the shift
        register.
        """
        byte = self.tx_ring[0]
        del self.tx_ring[0]
        del self.tx_ring_times[0]
        start = cycle if cycle > self.shift_end else self.shift_end
        end = start + self.byte_cycles
        self.shift_end = end
        self.udr_empty_at = start
        self.tx_bytes += 1
        return end, byte
