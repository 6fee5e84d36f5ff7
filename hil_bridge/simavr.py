"""The flight firmware's real binary as the flight CPU: an avr-gcc ELF run on simavr, in lockstep.

`SimavrFlightCpu` has the flight CPU's pins (hil_bridge/boards.py `FlightCpuPins`, the calls the
ATmega328P model offers: `listen_to`, `uart_rx_block`, `icp1_edges`, `run_until`), so the
co-simulation flies it in the model's place. Behind them is the runner `tools/avr/
simavr_board.c`, a child process linked with libsimavr that executes the binary cycle by cycle
with the chip's USART0 and Timer1 written to the datasheet; its docstring has the protocol
and why its peripherals are its own. Each `run_until` is one round trip on its pipes: the
window's RX bytes and ICP1 edges go in as cycles (the model's clock rule,
firmware_model/clock.py: an event is seen at the first cycle at or after it), and out come
the TX bytes with their stop-bit cycles, the writes to the four PWM compare registers, and
per loop tick the cycles each task took (the firmware's task markers). The PWM pins are the
model's own timers (firmware_model/timers.py `PwmOutputs`) driven by those writes, so the
wire carries what the model's would for the same compare values.

Why a child process and not ctypes on a shared library: simavr aborts the process on some
firmware faults (an invalid opcode under some builds, a bad IO registration) and keeps global
state (its logger); a child that dies is one clear error here, not a dead interpreter; and
one round trip per 5 ms step costs about 20 us against the ~40 ms of simulation it carries,
so the pipe is not what limits the speed.

Times: the runner counts cycles from the instant the firmware releases its timers (its
setup()'s GTCCR write), which is the model's time zero; crt0 and setup() run before it.
"""

from __future__ import annotations

import bisect
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from firmware_model.atmega328p import FirmwareOutputs
from firmware_model.clock import ChipClock, cycle_at, ns_at
from firmware_model.flight_firmware import TickRecord
from firmware_model.settings import FirmwareSettings
from firmware_model.timers import PwmOutputs
from firmware_model.uart_sampling import (
    LinkVerdict,
    ReceiverTiming,
    SenderBaud,
    analyse_link,
    received_byte,
)
from firmware_model.usart import UsartSetting, usart_setting_for
from hil_bridge.errors import BridgeError
from hil_bridge.simavr_pipe import RunnerPipe

__all__ = ["SimavrError", "SimavrFlightCpu", "elf_symbols", "RunnerCounters"]

_U64: Final = struct.Struct("<Q")
_TX: Final = struct.Struct("<QB")
_OCR: Final = struct.Struct("<QBB")
_TICK: Final = struct.Struct("<QQ9I")
_COUNTERS: Final = struct.Struct("<4IQQ")
_PAINT: Final = 0xA5  # the runner fills SRAM with it, so the stack's deepest point shows
_DATA_OFFSET: Final = 0x800000  # avr-gcc's ELF address of data space
_RAMEND: Final = 0x8FF
# the registers the runner reports at the timers' release, in its order
_REGS: Final = ("TCCR0A", "TCCR0B", "TCCR2A", "TCCR2B", "TCCR1A", "TCCR1B", "UCSR0B", "UCSR0C",
                "UBRR0L", "UBRR0H", "U2X")
_CS_T01: Final = {1: 1, 8: 2, 64: 3, 256: 4, 1024: 5}
_CS_T2: Final = {1: 1, 8: 2, 32: 3, 64: 4, 128: 5, 256: 6, 1024: 7}


class SimavrError(BridgeError):
    """The runner failed, or the binary is not configured as the settings say."""


@dataclass(frozen=True)
class RunnerCounters:
    """What the runner's peripherals counted: RX bytes lost in the 2-byte FIFO (DOR0), ICP1
    captures overwritten before the ISR read them, inputs given after the chip had passed
    them, UDR0 writes while UDRE0 was clear; ISR cycles and simavr steps in all."""

    rx_dor: int
    capture_overwrites: int
    late_inputs: int
    udr_collisions: int
    isr_cycles: int
    steps: int


def elf_symbols(elf: Path) -> dict[str, tuple[int, int]]:
    """{name: (value, size)} of an ELF32 little-endian file's symbol table (data symbols of an
    AVR ELF have values from 0x800000: data space)."""
    raw = elf.read_bytes()
    if raw[:4] != b"\x7fELF" or raw[4] != 1 or raw[5] != 1:
        raise SimavrError(f"{elf}: not a 32-bit little-endian ELF")
    shoff, = struct.unpack_from("<I", raw, 0x20)
    shentsize, shnum = struct.unpack_from("<HH", raw, 0x2E)
    sections = [struct.unpack_from("<10I", raw, shoff + i * shentsize) for i in range(shnum)]
    out: dict[str, tuple[int, int]] = {}
    for sh in sections:
        if sh[1] != 2:  # SHT_SYMTAB
            continue
        strtab = sections[sh[6]]
        for off in range(sh[4], sh[4] + sh[5], 16):
            name_i, value, size = struct.unpack_from("<III", raw, off)
            start = strtab[4] + name_i
            name = raw[start:raw.index(b"\0", start)].decode(errors="replace")
            if name:
                out[name] = (value, size)
    return out


class SimavrFlightCpu:
    """The binary as the flight CPU (module docstring). `runner` is the built
    tools/avr/simavr_board.c; `settings` are those the binary was built with (its registers
    are checked against them at boot)."""

    def __init__(self, elf: Path, runner: Path, settings: FirmwareSettings) -> None:
        self.elf = elf
        self.settings = settings
        self.clock = ChipClock(settings.f_cpu_hz)
        self._num, self._den = self.clock.num, self.clock.den
        self.usart_setting: UsartSetting = usart_setting_for(settings.f_cpu_hz, settings.baud)
        self.pwm = PwmOutputs(settings.f_cpu_hz, settings.pwm_prescaler)
        self.period_cycles = settings.loop_period_cycles
        self.symbols = elf_symbols(elf)
        self._pipe = RunnerPipe(runner, [str(elf), str(settings.f_cpu_hz)], SimavrError,
                                "simavr runner")
        self.rx_link: LinkVerdict | None = None
        self._misread: list[int] | None = None
        self.rx_misread = 0
        self.ticks: list[TickRecord] = []
        self.parse: list[tuple[int, int]] = []  # per tick: the idle loop's parse cycles, runs
        self.overruns = 0
        self.now = 0  # the chip's cycle, from its time zero
        self._pin_cycle = 0
        self._tx_t: list[int] = []
        self._tx_b = bytearray()
        self.tx_bytes = 0
        self.counters = RunnerCounters(0, 0, 0, 0, 0, 0)
        self.wall_s = 0.0  # wall time spent in the runner's windows (its speed)
        self.final: dict[str, Any] | None = None  # `finish`'s read of the binary's state
        self.registers = self._boot()

    # ------------------------------------------------------------------------------ runner

    def _boot(self) -> dict[str, int]:
        """crt0 and setup() up to the timers' release; the registers then, checked against the
        settings the binary was built from."""
        self._pipe.send(b"B")
        self._pipe.expect(b"B")
        self.origin_cycle = _U64.unpack(self._pipe.read(8))[0]
        regs = dict(zip(_REGS, self._pipe.read(len(_REGS)), strict=True))
        s, u = self.settings, self.usart_setting
        want = {
            "TCCR0A": 0xA3, "TCCR2A": 0xA3,  # fast PWM, OC0A/OC0B (OC2A/OC2B) non-inverting
            "TCCR0B": _CS_T01[s.pwm_prescaler], "TCCR2B": _CS_T2[s.pwm_prescaler],
            "TCCR1A": 0,
            "TCCR1B": (0x40 if s.ppm_capture_edge == "rising" else 0) | _CS_T01[s.timer1_prescaler],
            "UCSR0C": 0x06, "UBRR0L": u.ubrr & 0xFF, "UBRR0H": u.ubrr >> 8, "U2X": int(u.u2x),
        }
        wrong = [f"{k} = 0x{regs[k]:02X}, settings want 0x{v:02X}" for k, v in want.items()
                 if regs[k] != v]
        if wrong:
            self.close()
            raise SimavrError(f"{self.elf.name} was not built for these settings: "
                              + "; ".join(wrong))
        return regs

    def read_memory(self, address: int, length: int) -> bytes:
        """`length` bytes of the chip's data space from `address`."""
        self._pipe.send(b"M" + struct.pack("<HH", address, length))
        self._pipe.expect(b"M")
        return self._pipe.read(length)

    def read_symbol(self, name: str) -> bytes:
        """The bytes of a global of the binary (by its ELF symbol)."""
        if name not in self.symbols:
            raise SimavrError(f"{self.elf.name} has no symbol {name!r}")
        value, size = self.symbols[name]
        return self.read_memory(value - _DATA_OFFSET, size)

    def stack_bytes(self) -> int:
        """The deepest the stack went so far: from RAMEND down to the lowest byte written
        above the static data (the runner painted SRAM before boot)."""
        end = self.symbols.get("__bss_end", self.symbols.get("_end", (0, 0)))[0] - _DATA_OFFSET
        mem = self.read_memory(end, _RAMEND + 1 - end)
        for i, b in enumerate(mem):
            if b != _PAINT:
                return len(mem) - i
        return 0

    def profile_table(self) -> list[tuple[int, int, int]]:
        """(flash byte address, executions, cycles) of every instruction run since time zero;
        an ISR's entry, the runner's 4 response cycles, is charged to the instruction before
        it."""
        self._pipe.send(b"P")
        self._pipe.expect(b"P")
        n, = struct.unpack("<I", self._pipe.read(4))
        return list(struct.iter_unpack("<IQQ", self._pipe.read(n * 20)))

    def profile(self, table: list[tuple[int, int, int]] | None = None) -> dict[str, int]:
        """Cycles per function of the binary since time zero (its ELF symbols), from
        `table` (profile_table's, read now when not given)."""
        funcs = sorted((v, v + size, name) for name, (v, size) in self.symbols.items()
                       if size and v < _DATA_OFFSET)
        out: dict[str, int] = {}
        starts = [f[0] for f in funcs]
        for addr, _execs, cycles in (self.profile_table() if table is None else table):
            i = bisect.bisect_right(starts, addr) - 1
            name = funcs[i][2] if i >= 0 and addr < funcs[i][1] else f"0x{addr:04x}"
            out[name] = out.get(name, 0) + cycles
        return out

    def vector_cycles(self, table: list[tuple[int, int, int]]) -> dict[int, tuple[int, int]]:
        """Per interrupt vector the binary defines: (entries, cycles from the response to the
        RETI's end), from a profile_table. An entry is an execution of its function's first
        instruction; its cycles are the function's, its vector-table JMP's and the 4 response
        cycles the runner adds (charged to the instruction the interrupt followed)."""
        at = {addr: (execs, cycles) for addr, execs, cycles in table}
        out: dict[int, tuple[int, int]] = {}
        for name, (start, size) in self.symbols.items():
            if not name.startswith("__vector_") or not size or start >= _DATA_OFFSET:
                continue
            n = int(name[len("__vector_"):])
            entries = at.get(start, (0, 0))[0]
            if not entries:
                continue
            body = sum(c for a, (_e, c) in at.items() if start <= a < start + size)
            jmp = at.get(4 * n, (0, 0))[1]  # the 328P's table: a 4-byte JMP per vector
            out[n] = (entries, body + jmp + 4 * entries)
        return out

    def close(self) -> None:
        """Stop the runner."""
        self._pipe.close()

    # ------------------------------------------------------------------------------ pins

    def listen_to(self, sender: SenderBaud) -> LinkVerdict:
        """RXD is driven at `sender`'s baud: how USART0 reads it (firmware_model/usart.py
        `Usart0.listen_to`: a byte it cannot read cleanly arrives as what it reads)."""
        u = self.usart_setting
        rx = ReceiverTiming(self.settings.f_cpu_hz, u.ubrr, u.u2x)
        verdict = analyse_link(sender, rx)
        self.rx_link = verdict
        self._misread = None if verdict.data_ok and verdict.stop_ok else [
            received_byte(sender, rx, b, next_start=True)[0] for b in range(256)]
        return verdict

    def uart_rx_block(self, times_ns: list[int], data: bytes) -> None:
        """Bytes on RXD, each with the ns its stop bit ends."""
        if len(times_ns) != len(data):
            raise SimavrError(f"uart_rx_block: {len(times_ns)} times for {len(data)} bytes")
        if not data:
            return
        if self._misread is not None:
            read = bytes(self._misread[b] for b in data)
            self.rx_misread += sum(1 for a, b in zip(read, data, strict=True) if a != b)
            data = read
        num, den = self._num, self._den
        body = b"".join(_TX.pack(cycle_at(t, num, den), b) for t, b in zip(times_ns, data,
                                                                              strict=True))
        self._pipe.send(b"R" + struct.pack("<I", len(data)) + body)

    def icp1_edges(self, level0: int, times_ns: list[int]) -> None:
        """The ICP1 pin at `level0` from times_ns[0], toggling at each later time."""
        if not times_ns:
            return
        num, den = self._num, self._den
        body = b"".join(_TX.pack(cycle_at(t, num, den), (level0 + i) & 1)
                        for i, t in enumerate(times_ns))
        self._pipe.send(b"E" + struct.pack("<I", len(times_ns)) + body)

    def run_until(self, t_ns: int) -> FirmwareOutputs:
        """Run every cycle that starts before t_ns; what left TXD and the PWM pins."""
        num, den = self._num, self._den
        end = cycle_at(t_ns, num, den)
        started = time.perf_counter()
        try:
            with self._pipe.round_trip():  # Ctrl-C waits for the reply (RunnerPipe)
                self._window(end)
        finally:
            self.wall_s += time.perf_counter() - started
        # the TX bytes whose stop bits end by t_ns (firmware_model/usart.py take_tx)
        k = len(self._tx_t)
        while k and self._tx_t[k - 1] > t_ns:
            k -= 1
        tx_times, tx_data = self._tx_t[:k], bytes(self._tx_b[:k])
        del self._tx_t[:k]
        del self._tx_b[:k]
        self.tx_bytes += k
        start = self._pin_cycle
        if end < start:
            end = start
        levels, pin_times = self.pwm.edge_times_all(start, end)
        self._pin_cycle = end
        return FirmwareOutputs(tx_times, tx_data, levels, pin_times)

    def _window(self, end: int) -> None:
        """One round trip: run the chip to cycle `end`; take what it did."""
        num, den = self._num, self._den
        self._pipe.send(b"U" + _U64.pack(end))
        self._pipe.expect(b"U")
        self.now = _U64.unpack(self._pipe.read(8))[0]
        n, = struct.unpack("<I", self._pipe.read(4))
        for stop, b in _TX.iter_unpack(self._pipe.read(n * _TX.size)):
            self._tx_t.append(ns_at(stop, num, den))
            self._tx_b.append(b)
        n, = struct.unpack("<I", self._pipe.read(4))
        pwm = self.pwm
        for cycle, ch, value in _OCR.iter_unpack(self._pipe.read(n * _OCR.size)):
            pwm.write(ch, value, cycle)
        n, = struct.unpack("<I", self._pipe.read(4))
        for start, stop, imu, ppm, chk, ctl, pw, lg, isr, parse, drains in _TICK.iter_unpack(
                self._pipe.read(n * _TICK.size)):
            self.ticks.append(TickRecord(start, stop, 0, imu, ppm, chk, ctl, pw, lg, isr, True, drains))
            self.parse.append((parse, drains))
            if stop - start > self.period_cycles:
                self.overruns += 1
        self.counters = RunnerCounters(*_COUNTERS.unpack(self._pipe.read(_COUNTERS.size)))

    # ------------------------------------------------------------------------------ state

    def finish(self) -> dict[str, Any]:
        """At the end of a flight: the binary's state, its stack's deepest point and its
        cycles per function, kept in `final`; then the runner stops."""
        if self.final is None:
            table = self.profile_table()
            self.final = {**self.firmware_state(), "stack_bytes": self.stack_bytes(),
                          "function_cycles": self.profile(table),
                          "vector_cycles": self.vector_cycles(table), "profile_table": table,
                          "isr_cycles": self.counters.isr_cycles}
            self.close()
        return self.final

    def firmware_state(self) -> dict[str, Any]:
        """The binary's own counters and state, read from its RAM (flight.h, kl_kernels.h)."""
        good, crc, header, skipped = struct.unpack("<4H", self.read_symbol("kl_vn_counters"))
        ticks, records, dropped, missed = struct.unpack("<4I", self.read_symbol("kl_stats"))
        checks = self.read_symbol("kl_checks")
        ppm = self.read_symbol("kl_ppm_main")
        return {"imu_good": good, "imu_crc_failures": crc, "imu_header_failures": header,
                "imu_bytes_skipped": skipped, "ticks": ticks, "log_records": records,
                "log_dropped": dropped, "missed_ticks": missed, "state": checks[0],
                "imu_lost": bool(checks[2]), "ppm_lost": bool(ppm[-1])}
