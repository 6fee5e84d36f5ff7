"""SRAM accounting of the flight firmware against the ATmega328P's 2048 bytes.

What it models: the .data/.bss the firmware's C globals would take (each buffer and state the
model keeps, at its C size) plus a stated stack estimate, against the 2 KB of SRAM at
0x0100-0x08FF (WIRE_FORMATS §4 "Clock / memory"). Sizes follow the C types the model mirrors
(u8/u16/s16/s32 fields; Arduino's HardwareSerial ring buffers with u8 head/tail). Constant
strings (the log header) live in flash (PSTR) and cost no SRAM.

Stack estimate [estimate, to be measured with avr-gcc -fstack-usage]: the deepest main-loop
chain (main -> loop -> control -> pid step -> __mulsi3) at ~24 bytes per frame over 5 frames
(return addresses 2 B each, saved registers, locals), plus one ISR frame (PC 2, SREG and ~12
call-clobbered registers pushed, ~16 B) and the ring-buffer ISR's locals: 160 bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.settings import FirmwareSettings
from firmware_model.vn100_rx import binary_layout_for

__all__ = ["SRAM_BYTES", "STACK_ESTIMATE_BYTES", "SramItem", "SramReport", "sram_usage"]

SRAM_BYTES = 2048
STACK_ESTIMATE_BYTES = 160
ARDUINO_CORE_BYTES = 9 + 2  # timer0_millis (4), timer0_overflow_count (4), timer0_fract (1); __brkval etc.


@dataclass(frozen=True)
class SramItem:
    """One SRAM consumer: name, bytes, and what it is."""

    name: str
    bytes: int
    what: str


@dataclass(frozen=True)
class SramReport:
    """Items, their total, the capacity and whether it fits."""

    items: tuple[SramItem, ...]
    capacity: int

    @property
    def total(self) -> int:
        """Bytes used (static data plus the stack estimate)."""
        return sum(item.bytes for item in self.items)

    @property
    def fits(self) -> bool:
        """True when the total is within SRAM."""
        return self.total <= self.capacity


def sram_usage(settings: FirmwareSettings, log_record_bytes: int) -> SramReport:
    """SRAM use of the firmware built with `settings`; `log_record_bytes` is the longest log
    record the logger formats (its buffer)."""
    s = settings
    if s.imu_format == "binary":
        _, packet_len, _ = binary_layout_for(s.imu_groups, s.imu_fields)
        parser = SramItem("vn100_parser", packet_len + 4,
                          f"binary packet buffer {packet_len} B + index, state, running CRC")
    else:
        parser = SramItem("vn100_parser", 12 * 4 + 8,
                          "streaming $VNYMR parser: 12 s32 accumulators + index, sign, checksum")
    n = s.ppm_channels
    items = (
        SramItem("serial_rx_ring", s.rx_buffer_bytes + 2, "HardwareSerial RX ring + u8 head/tail"),
        SramItem("serial_tx_ring", s.tx_buffer_bytes + 2, "HardwareSerial TX ring + u8 head/tail"),
        SramItem("serial_object", 8, "HardwareSerial register pointers and flags"),
        parser,
        SramItem("imu_sample", 9 * 2 + 6, "9 s16 fixed-point fields + 3 u16 counters"),
        SramItem("ppm_isr", 2 * n + 2 + 1 + 1 + 1, "work widths u16 x n, last ICR1, index, sync, counter"),
        SramItem("ppm_frame", 2 * n + 4 + 2, "last frame u16 x n, last-frame time u32, flags"),
        SramItem("checks", 4 + 4 + 4 + 2, "gesture and failsafe timestamps u32, state, gesture"),
        SramItem("setpoints", 4 + 2 * 3, "yaw heading accumulator s32, roll/pitch/throttle"),
        SramItem("pid_states", 3 * (4 + 2 * 4), "per axis: i_acc s32, P/I/D/u terms s16"),
        SramItem("mixer_out", 4 + 4 * 2, "4 compare u8, 4 motor s16"),
        SramItem("log_record", log_record_bytes + 2 + 2 + 1, "record buffer, seq u16, dropped u16, countdown"),
        SramItem("loop_clock", 4 + 2 + 1, "firmware clock u32, last TCNT1, tick flag"),
        SramItem("arduino_core", ARDUINO_CORE_BYTES, "millis/micros state, heap pointers"),
        SramItem("stack", STACK_ESTIMATE_BYTES, "estimate, see module docstring"),
    )
    return SramReport(items, SRAM_BYTES)
