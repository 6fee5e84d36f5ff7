"""Calibrate the model's charges for the flight binary's own code (costs.toml fw_*, vn_idle_*).

The kernels' figures come from their benches (tools/avr/calibrate.py --kernels). What the
whole firmware adds around them (a tick's entry, the PPM task's channel reads, the checks, the
stick mapping and the control task's branches, the heading reset, the OCR writes, a log
record's fields and commit, the idle loop's per-byte cost and its wake-up before a tick) is
measured here on the binary itself: one recorded flight (tools/avr/flight_conformance.py) is
replayed into the model and into the binary on simavr, and each op is the mean of what the
binary's task took beyond the model's kernel charges, over the ticks that run it; the wake-up
is the median of how much later the binary's tick starts than the model's. Three passes,
each replaying the model with the previous pass's figures, settle them to the cycle.

    python -m tools.avr.flight_calibrate [SCENARIO] [--duration S] [--write PATH]

`--write` rewrites those ops' cycles and sources in PATH in place (calibrate.py's
`rewrite_cost_table`); every other line is kept.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from firmware_model.checks import FLAG_BITS
from firmware_model.cycles import CostTable
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.settings import FirmwareSettings
from protocols.logrecord import decode_card
from tools.avr.bench import toolchain_versions
from tools.avr.calibrate import rewrite_cost_table
from tools.avr.flight_conformance import Replay, Window, record_flight, replay

__all__ = ["GLUE_OPS", "fit", "calibrate", "main"]

GLUE_OPS = ("fw_tick", "fw_tick_imu", "fw_ppm_task", "fw_checks", "fw_control",
            "fw_reset_heading", "fw_pwm", "fw_log_record", "vn_idle_byte", "vn_idle_wake")
_SKIP = 2  # the boot's first ticks (the RX backlog of the log start delay) fit nothing
_ARMED = 1 << FLAG_BITS["armed"]


def _heading_resets(tx: bytes, ticks: int, thr_low_us: int) -> list[bool]:
    """Per tick, whether it reset the heading (armed with the throttle low, or just armed),
    from the binary's own log: a record per tick, `seq` its tick's number."""
    card = decode_card([("LOG00000.TXT", tx)])
    armed: dict[int, tuple[bool, int]] = {}
    base = 0
    last = -1
    for r in card.records:
        seq = r.values[0]
        if seq < last:
            base += 0x10000  # seq wrapped
        last = seq
        armed[base + seq] = (bool(r.values[-1] & _ARMED), r.values[8])
    out = []
    for i in range(ticks):
        enabled, thr = armed.get(i, (False, 0))
        before = armed.get(i - 1, (False, 0))[0]
        out.append(enabled and (thr < thr_low_us or not before))
    return out


def fit(model: Replay, binary: Replay, parse: list[tuple[int, int]], costs: CostTable,
        thr_low_us: int) -> dict[str, tuple[float, int]]:
    """Each glue op's figure from one pair of replays, as (cycles, ticks it rests on)."""
    c = costs.cycles
    n = min(len(model.ticks), len(binary.ticks), len(parse))
    resets = _heading_resets(binary.tx_data, n, thr_low_us)
    rows = [(model.ticks[i], binary.ticks[i], parse[i][0], resets[i]) for i in range(_SKIP, n)]
    out: dict[str, tuple[float, int]] = {}

    def mean(name: str, values: list[float]) -> None:
        if values:
            out[name] = (statistics.fmean(values), len(values))

    mean("fw_tick", [b.imu - bp for m, b, bp, _ in rows if not m.new_imu])
    tick = out.get("fw_tick", (c("fw_tick"), 0))[0]
    mean("fw_tick_imu", [b.imu - bp - tick for m, b, bp, _ in rows if m.new_imu])
    old_loop = {True: c("fw_tick") + c("fw_tick_imu"), False: c("fw_tick")}
    kernel = sum(m.imu - old_loop[m.new_imu] - m.imu_bytes * c("vn_idle_byte")
                 for m, _b, _bp, _r in rows)
    nbytes = sum(m.imu_bytes for m, _b, _bp, _r in rows)
    if nbytes:
        out["vn_idle_byte"] = ((sum(bp for _m, _b, bp, _r in rows) - kernel) / nbytes, nbytes)
    mean("fw_ppm_task", [b.ppm - (m.ppm - c("fw_ppm_task")) for m, b, _bp, _r in rows])
    mean("fw_checks", [b.checks for _m, b, _bp, _r in rows])
    mean("fw_pwm", [b.pwm for _m, b, _bp, _r in rows])
    mean("fw_control", [b.control - (m.control - c("fw_control"))
                        for m, b, _bp, reset in rows if not reset])
    control = out.get("fw_control", (c("fw_control"), 0))[0]
    mean("fw_reset_heading", [b.control - (m.control - c("fw_control") - c("fw_reset_heading"))
                              - control for m, b, _bp, reset in rows if reset])
    mean("fw_log_record", [b.log - (m.log - c("fw_log_record")) for m, b, _bp, _r in rows])
    # a tick whose window an ISR fell in starts later on both; the median is the plain start
    starts = [b.start_cycle - m.start_cycle for m, b, _bp, _r in rows if m.new_imu]
    if starts:
        out["vn_idle_wake"] = (c("vn_idle_wake") + statistics.median(starts), len(starts))
    return out


def _table_with(text: str, figures: dict[str, int]) -> tuple[str, CostTable]:
    new = rewrite_cost_table(text, {op: (v, "calibration pass") for op, v in figures.items()})
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(new)
    try:
        return new, CostTable.load(fh.name)
    finally:
        Path(fh.name).unlink()


def calibrate(windows: list[Window], settings: FirmwareSettings, binary: Replay,
              parse: list[tuple[int, int]], table_text: str, passes: int = 3
              ) -> dict[str, tuple[int, int]]:
    """The glue ops' figures, (cycles, ticks), from `binary` (a replay of `windows` on the
    binary) and the model replayed with each pass's table."""
    text = table_text
    figures: dict[str, tuple[int, int]] = {}
    for _ in range(passes):
        _, table = _table_with(text, {op: v for op, (v, _n) in figures.items()})
        model = replay(FlightFirmware(settings, table), windows)
        got = fit(model, binary, parse, table, settings.arm_throttle_low_us)
        figures = {op: (max(1, round(v)), n) for op, (v, n) in got.items()}
    return figures


def source_text(op: str, ticks: int, scenario: str, seconds: float,
                versions: dict[str, str]) -> str:
    """The `source` string of a glue op measured on the binary."""
    return (f"measured: the flight binary (tools/avr_firmware, avr-gcc {versions.get('avr-gcc', '?')} "
            f"-Os -mmcu=atmega328p, avr-libc {versions.get('avr-libc', '?')}) on simavr "
            f"{versions.get('simavr', '?')} (tools/avr/simavr_board.c, its task markers), mean "
            f"beyond the model's kernel charges over {ticks} {'bytes' if op == 'vn_idle_byte' else 'ticks'} "
            f"of {scenario} ({seconds:.0f} s){', median start offset' if op == 'vn_idle_wake' else ''}; "
            "regenerate: python -m tools.avr.flight_calibrate --write firmware_model/costs.toml")


def main(argv: list[str] | None = None) -> int:
    from tools.avr.board import simavr_flight_cpu
    from tools.avr.firmware import FirmwareBuildError
    from tools.scenario import load_scenario

    p = argparse.ArgumentParser(prog="python -m tools.avr.flight_calibrate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", nargs="?", default="attitude_steps_faults")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--write", type=Path, default=None, metavar="PATH")
    args = p.parse_args(argv)
    table_path = Path(__file__).resolve().parents[2] / "firmware_model" / "costs.toml"
    scenario = load_scenario(args.scenario)
    windows, settings = record_flight(scenario, args.duration)
    try:
        cpu: Any = simavr_flight_cpu(settings)
    except FirmwareBuildError as err:
        print(f"flight_calibrate: {err}", file=sys.stderr)
        return 2
    binary = replay(cpu, windows)
    figures = calibrate(windows, settings, binary, cpu.parse, table_path.read_text())
    seconds = windows[-1].t_end_ns / 1e9
    versions = toolchain_versions()
    for op in GLUE_OPS:
        v, n = figures.get(op, (None, 0))
        print(f"{op:18s} {v if v is not None else '(not run)':>6} cycles  ({n})")
    if args.write is not None:
        updates = {op: (v, source_text(op, n, scenario.name, seconds, versions))
                   for op, (v, n) in figures.items()}
        args.write.write_text(rewrite_cost_table(args.write.read_text(), updates))
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
