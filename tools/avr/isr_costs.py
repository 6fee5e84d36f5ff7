"""What each of the flight binary's ISRs costs on simavr, against what the model charges.

One recorded flight (tools/avr/flight_conformance.py `record_flight`, its loop paced as asked)
is replayed into the model and into the binary. The binary's profile (every instruction's
executions and cycles, tools/avr/simavr_board.c 'P') gives each vector's entries and cycles
from the response to the RETI's end (hil_bridge/simavr.py `vector_cycles`); the model's own
tally (`InterruptController.stats`) gives what it charged for the same vector. A vector whose
cycles depend on its path (the PPM capture) is compared as a mean over the flight.

TIMER1_COMPA (the timer-paced loop's) has two paths: it sets the tick flag, or finds it still
set and counts a missed tick; each is measured from the profile (`two_paths`). TIMER1_COMPB
(the IMU-paced loop's watchdog) has one. `--write PATH` rewrites the ops the model charges for
those that ran, `timer1_compa_isr` and `timer1_compa_missed` (`--pacing timer`) or
`timer1_compb_isr` (IMU pacing): nothing else measures them. USART_RX and USART_UDRE stay
counted from the disassembly (`uart_rx_isr`, `uart_udre_isr`); this prints how they compare.

    python -m tools.avr.isr_costs [SCENARIO] [--duration S] [--pacing imu|timer] [--write PATH]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.flight_firmware import FlightFirmware
from firmware_model.interrupts import VECTOR_NAMES
from tools.avr.bench import toolchain_versions
from tools.avr.calibrate import append_ops, rewrite_cost_table
from tools.avr.flight_conformance import add_flight_arguments, record_flight, replay, with_pacing

__all__ = ["IsrCost", "measure", "costs", "two_paths", "ProfileShapeError", "compa_paths",
           "format_table", "source_text", "COMPA_OP", "COMPA_MISSED_OP", "COMPB_OP", "main"]

COMPA_OP = "timer1_compa_isr"  # the path that sets the tick flag
COMPA_MISSED_OP = "timer1_compa_missed"  # the path that finds it set: a missed tick counted
COMPB_OP = "timer1_compb_isr"  # the IMU watchdog's compare (IMU pacing), one path
_V_COMPA_LIBC = 11  # avr-libc's TIMER1_COMPA_vect


@dataclass(frozen=True)
class IsrCost:
    """One vector over one flight: entries and cycles, the model's and the binary's."""

    name: str
    model_runs: int
    model_cycles: int
    binary_entries: int
    binary_cycles: int

    @property
    def model_mean(self) -> float:
        return self.model_cycles / self.model_runs if self.model_runs else 0.0

    @property
    def binary_mean(self) -> float:
        return self.binary_cycles / self.binary_entries if self.binary_entries else 0.0


def measure(scenario: Any, duration_s: float | None = None, pacing: str | None = None,
            build_dir: Path | None = None) -> tuple[list[IsrCost], dict[str, Any]]:
    """Record `scenario` (its pacing overridden when `pacing` is given), replay it into the
    model and the binary; the per-vector costs, and the binary's counters (`finish`)."""
    from tools.avr.board import simavr_flight_cpu

    windows, settings = record_flight(with_pacing(scenario, pacing), duration_s)
    charged = replay(FlightFirmware(settings), windows).extra["isr_stats"]
    cpu = simavr_flight_cpu(settings, build_dir)
    final = replay(cpu, windows).extra
    return costs(charged, final["vector_cycles"]), {
        **final, "settings": settings, "symbols": cpu.symbols,
        "seconds": windows[-1].t_end_ns / 1e9 if windows else 0.0}


def costs(charged: dict[str, tuple[int, int]],
          vector_cycles: dict[int, tuple[int, int]]) -> list[IsrCost]:
    """Per vector, the model's (runs, cycles) by name against the binary's (entries, cycles)
    by avr-libc vector number (RESET 0, the model's datasheet numbering less one)."""
    binary = {VECTOR_NAMES[n + 1]: v for n, v in vector_cycles.items()}
    out = []
    for name in sorted(set(charged) | set(binary)):
        runs, cycles = charged.get(name, (0, 0))
        entries, spent = binary.get(name, (0, 0))
        out.append(IsrCost(name, runs, cycles, entries, spent))
    return out


class ProfileShapeError(Exception):
    """An ISR's profile does not split into the two paths `two_paths` assumes."""


def two_paths(table: list[tuple[int, int, int]], start: int, size: int, vector: int,
              entries: int, b_runs: int) -> tuple[int, int]:
    """The cycles, response to RETI's end, of each path of a two-path ISR from the binary's
    profile: (path A, path B), B the one taken `b_runs` of its `entries` times. Each of its
    instructions (its vector-table JMP included) ran on both paths, on A's runs only or on
    B's only, or is a branch on both whose cycles differ between them, solved from its total;
    the response's 4 cycles are the runner's."""
    a_runs = entries - b_runs
    if not 0 < b_runs < entries or a_runs == b_runs:
        raise ProfileShapeError(f"{b_runs} of {entries} runs: the two paths cannot be told apart")
    a = b = 4
    for addr, execs, cycles in table:
        if not (start <= addr < start + size or addr == 4 * vector):
            continue
        if execs == entries and cycles % execs == 0:
            a += cycles // execs
            b += cycles // execs
        elif execs == entries:  # a branch taken on one path only
            split = [(x, y) for x in range(1, 5) for y in range(1, 5)
                     if a_runs * x + b_runs * y == cycles]
            if len(split) != 1:
                raise ProfileShapeError(f"0x{addr:04x}: {cycles} cycles in {execs} runs")
            a += split[0][0]
            b += split[0][1]
        elif execs in (a_runs, b_runs) and cycles % execs == 0:
            if execs == a_runs:
                a += cycles // execs
            else:
                b += cycles // execs
        else:
            raise ProfileShapeError(f"0x{addr:04x}: {execs} runs of {entries}, {cycles} cycles")
    return a, b


def format_table(costs: list[IsrCost]) -> str:
    """The per-vector comparison (Markdown)."""
    lines = ["| vector | model runs | binary entries | model mean cycles | binary mean cycles "
             "| (binary - model) / model |", "|---|---:|---:|---:|---:|---:|"]
    for c in costs:
        rel = (f"{100 * (c.binary_mean - c.model_mean) / c.model_mean:+.1f} %"
               if c.model_mean else "-")
        lines.append(f"| {c.name} | {c.model_runs} | {c.binary_entries} | {c.model_mean:.1f} | "
                     f"{c.binary_mean:.1f} | {rel} |")
    return "\n".join(lines)


def compa_paths(final: dict[str, Any], symbols: dict[str, tuple[int, int]]) -> tuple[int, int]:
    """TIMER1_COMPA's two paths on the binary, (flag set, missed tick), from a timer-paced
    replay's `finish` (its profile table and its own missed-tick count)."""
    start, size = symbols["__vector_11"]
    entries = final["vector_cycles"][_V_COMPA_LIBC][0]
    return two_paths(final["profile_table"], start, size, _V_COMPA_LIBC, entries,
                     final["missed_ticks"])


def source_text(vector: str, path: str, runs: int, scenario: str, seconds: float,
                pacing: str, versions: dict[str, str]) -> str:
    """The `source` string of an ISR path measured on the binary."""
    return (f"measured: the flight binary's {vector} (tools/avr_firmware/flight_main.c, "
            f"avr-gcc {versions.get('avr-gcc', '?')} -Os -mmcu=atmega328p, avr-libc "
            f"{versions.get('avr-libc', '?')}) on simavr {versions.get('simavr', '?')} "
            f"(tools/avr/simavr_board.c's profile), response to RETI's end, {path} "
            f"({runs} runs in {scenario}, {seconds:.0f} s, {pacing} pacing); regenerate: python -m "
            f"tools.avr.isr_costs --pacing {pacing} --write firmware_model/costs.toml")


def main(argv: list[str] | None = None) -> int:
    from tools.avr.firmware import FirmwareBuildError
    from tools.scenario import ScenarioError, load_scenario

    p = argparse.ArgumentParser(prog="python -m tools.avr.isr_costs",
                                description=__doc__.split("\n\n")[0])
    add_flight_arguments(p)
    p.add_argument("--write", type=Path, default=None, metavar="PATH",
                   help="rewrite the Timer1 compare ISRs' ops that ran in this cost table")
    args = p.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        per_vector, final = measure(scenario, args.duration, args.pacing)
    except (FirmwareBuildError, ScenarioError) as err:
        print(f"isr_costs: {err}", file=sys.stderr)
        return 2
    print(format_table(per_vector))
    total = sum(c.binary_cycles for c in per_vector)
    print(f"\nbinary: {total} ISR cycles by vector, {final['isr_cycles']} by the runner's own "
          f"count from response to RETI")
    by_name = {c.name: c for c in per_vector if c.binary_entries}
    versions = toolchain_versions() if args.write is not None else {}
    where = (scenario.name, final["seconds"], final["settings"].pacing, versions)
    rows: dict[str, tuple[int, str]] = {}
    compa = by_name.get("TIMER1_COMPA")
    if compa is not None:
        try:
            flag_set, missed = compa_paths(final, final["symbols"])
        except ProfileShapeError as err:
            print(f"isr_costs: TIMER1_COMPA: {err}", file=sys.stderr)
            return 2
        n_missed = final["missed_ticks"]
        print(f"TIMER1_COMPA on the binary: {flag_set} cycles setting the tick flag "
              f"({compa.binary_entries - n_missed} runs), {missed} counting a missed tick "
              f"({n_missed})")
        rows[COMPA_OP] = (flag_set, source_text("TIMER1_COMPA", "the flag-set path",
                                                compa.binary_entries - n_missed, *where))
        rows[COMPA_MISSED_OP] = (missed, source_text("TIMER1_COMPA", "the missed-tick path",
                                                     n_missed, *where))
    compb = by_name.get("TIMER1_COMPB")
    if compb is not None:
        if compb.binary_cycles % compb.binary_entries:
            print(f"isr_costs: TIMER1_COMPB: {compb.binary_cycles} cycles in "
                  f"{compb.binary_entries} runs: more than one path", file=sys.stderr)
            return 2
        rows[COMPB_OP] = (compb.binary_cycles // compb.binary_entries, source_text(
            "TIMER1_COMPB", "its one path", compb.binary_entries, *where))
    if args.write is not None:
        if not rows:
            print("isr_costs: neither TIMER1_COMPA nor TIMER1_COMPB ran: nothing to write",
                  file=sys.stderr)
            return 2
        text = args.write.read_text()
        for op, row in rows.items():
            text = (rewrite_cost_table(text, {op: row}) if f"[ops.{op}]" in text
                    else append_ops(text, {op: row}))
        args.write.write_text(text)
        print("wrote " + ", ".join(f"{op} = {v}" for op, (v, _) in rows.items())
              + f" to {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
