"""Whole-flight conformance: one recorded flight's wire inputs into the firmware model and into
the flight binary on simavr; their TX streams, motor commands and cycles compared.

What it checks (issue 13, item 3): the kernel conformance (tools/avr/conformance.py) proves the
kernels one call at a time; this proves the program. A flight of the model is flown and the
flight CPU's inputs are recorded window by window as the co-simulation handed them over (the
VN-100 bytes on RXD, faults applied, and the ICP1 levels, with their ns). Both CPUs are then
given exactly those windows, open loop (`replay`), and compared:

- TX: the log streams byte for byte; where they differ, the decoded records field by field
  (`Comparison.record_differences`), and the offset of the binary's stop-bit times from the
  model's;
- motor commands: every compare value each of the four PWM timers took, and from which BOTTOM
  (`PwmOutputs.history`), equal or not;
- cycles: per tick, the work of each task and their sum, binary against model (the binary's
  as its task markers bracket them, flight.h), as a distribution of the relative difference;
- faults: the record at which each first shows failsafe, PPM lost and IMU lost; and the
  parser's and the checks' counters at the end (the replay runs DRAIN_NS past the last window
  with no input, so both have parsed every byte: the model takes a packet's bytes when they
  are all there, the binary as they come).

A difference is explained when it is the same value at a time the two put on either side of a
boundary: a record's t_ms one apart where the two ticks' clock reads straddle a millisecond
(the model's tick start is an estimate, within tens of cycles of the binary's), a compare
value taking effect one PWM period apart where the two writes straddle a BOTTOM, and (with the
loop paced by Timer1, whose ticks keep one phase) a PPM loss judged a tick apart where the
model's tick sat on the loss limit exactly (`_loss_a_tick_apart`: that record and its tick's
motor commands). Anything else is unexplained (`Comparison.unexplained`).

`python -m tools.avr.flight_conformance [SCENARIO] [--duration S] [--pacing timer]` prints the
README's table; the default scenario is `attitude_steps_faults` (attitude steps with IMU
corruption, a PPM loss and an IMU loss), flown with the firmware's own pacing unless
`--pacing` says otherwise. `--closed-loop` instead flies `hover` and `attitude_steps` closed loop with
the model and with the binary and prints their figures side by side (`closed_loop`).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.checks import FLAG_BITS
from firmware_model.flight_firmware import TASKS, FlightFirmware, TickRecord
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import SenderBaud
from hil_bridge.kaylion import VN100_BAUD
from protocols.logrecord import decode_card

__all__ = ["Window", "InputRecorder", "record_flight", "replay", "Replay", "Comparison",
           "compare", "format_comparison", "CYCLE_TOLERANCE", "CLOSED_LOOP",
           "CLOSED_LOOP_TOLERANCE", "truth_difference", "flight_figures", "closed_loop",
           "format_closed_loop", "add_flight_arguments", "with_pacing", "main"]

CYCLE_TOLERANCE = 0.05  # a tick's cycles, binary against model
# the counters both keep (the binary's uint16 ones compared as such)
COUNTERS = ("imu_good", "imu_crc_failures", "imu_header_failures", "imu_bytes_skipped", "state",
            "imu_lost", "ppm_lost")


@dataclass
class Window:
    """One co-simulation step's inputs to the flight CPU: RX bytes (stop-bit ns), ICP1 levels
    (the level from the first time on, toggling), and the time it was run to."""

    t_end_ns: int
    rx_times: list[int] = field(default_factory=list)
    rx_data: bytes = b""
    icp_level: int = 0
    icp_times: list[int] = field(default_factory=list)


class InputRecorder:
    """The flight CPU's pins, passed through to `cpu` and recorded window by window."""

    def __init__(self, cpu: Any) -> None:
        self.cpu = cpu
        self.windows: list[Window] = []
        self._pending = Window(0)

    def listen_to(self, sender: Any) -> Any:
        return self.cpu.listen_to(sender)

    def uart_rx_block(self, times_ns: list[int], data: bytes) -> None:
        self._pending.rx_times = list(times_ns)
        self._pending.rx_data = bytes(data)
        self.cpu.uart_rx_block(times_ns, data)

    def icp1_edges(self, level0: int, times_ns: list[int]) -> None:
        self._pending.icp_level = level0
        self._pending.icp_times = list(times_ns)
        self.cpu.icp1_edges(level0, times_ns)

    def run_until(self, t_ns: int) -> Any:
        self._pending.t_end_ns = t_ns
        self.windows.append(self._pending)
        self._pending = Window(0)
        return self.cpu.run_until(t_ns)


def record_flight(scenario: Any, duration_s: float | None = None,
                  seed: int | None = None) -> tuple[list[Window], FirmwareSettings]:
    """Fly `scenario` with the model (closed loop) and record the flight CPU's inputs."""
    from tools.flight import Flight

    flight = Flight(scenario, duration_s=duration_s, seed=seed)
    recorder = InputRecorder(flight.firmware)
    flight.vehicle.avr.cpu = recorder
    flight.run()
    return recorder.windows, flight.settings


@dataclass
class Replay:
    """What a CPU did with the recorded inputs."""

    tx_times: list[int]
    tx_data: bytes
    motor_history: list[list[tuple[int, int]]]  # per PWM channel: (effective cycle, OCR)
    ticks: list[TickRecord]
    wall_s: float
    end_ns: int = 0  # what it was run to
    extra: dict[str, Any] = field(default_factory=dict)


DRAIN_NS = 20_000_000  # after the last window, this long without input (module docstring)


def replay(cpu: Any, windows: list[Window], drain_ns: int = DRAIN_NS) -> Replay:
    """Feed `windows` to `cpu` (anything with the flight CPU's pins) as the loop did, then run
    it `drain_ns` further with no input, so that the bytes still arriving at the end are
    parsed by both CPUs before their counters are read (the model parses a packet's bytes
    when they are all there, the binary as they come)."""
    cpu.listen_to(SenderBaud(VN100_BAUD))
    times: list[int] = []
    data = bytearray()
    started = time.perf_counter()
    ends = [w.t_end_ns for w in windows]
    if windows and drain_ns > 0:
        ends.append(windows[-1].t_end_ns + drain_ns)
    for i, t_end in enumerate(ends):
        w = windows[i] if i < len(windows) else None
        if w is not None and w.rx_times:
            cpu.uart_rx_block(w.rx_times, w.rx_data)
        if w is not None and w.icp_times:
            cpu.icp1_edges(w.icp_level, w.icp_times)
        out = cpu.run_until(t_end)
        times.extend(out.tx_times)
        data += out.tx_data
    wall = time.perf_counter() - started
    history = [list(h) for h in cpu.pwm.history]
    extra: dict[str, Any] = {}
    if hasattr(cpu, "finish"):  # the binary: its own counters, read from its RAM
        extra = cpu.finish()
    else:  # the model: the same counters (hil_bridge/simavr.py firmware_state)
        rx = cpu.imu_rx
        extra = {"imu_good": rx.good, "imu_crc_failures": rx.crc_failures,
                 "imu_header_failures": rx.header_failures,
                 "imu_bytes_skipped": rx.bytes_skipped & 0xFFFF, "state": cpu.checks.state,
                 "imu_lost": cpu.checks.imu_lost, "ppm_lost": cpu.ppm.lost,
                 "ppm_loss_log": list(cpu.ppm.loss_log),
                 "isr_stats": {name: (st.runs, st.cycles)
                               for name, st in cpu.interrupts.stats().items()}}
    return Replay(times, bytes(data), history, list(cpu.ticks), wall, ends[-1] if ends else 0,
                  extra)


def _records(tx: bytes) -> dict[int, tuple[int, ...]]:
    """The log records of a TX stream by their position in it (seq wraps, positions do not)."""
    card = decode_card([("LOG00000.TXT", tx)])
    return dict(enumerate(r.values for r in card.records))


def _first_with(records: dict[int, tuple[int, ...]], bit: str) -> int | None:
    mask = 1 << FLAG_BITS[bit]
    return next((i for i, v in records.items() if v[-1] & mask), None)


def _pct(values: list[float], q: float) -> float:
    if not values:
        return 0.0
    s = sorted(values)
    return s[min(len(s) - 1, int(q * (len(s) - 1) + 0.5))]


@dataclass
class Comparison:
    """The model against the binary on one recorded flight (module docstring)."""

    seconds: float
    tx_bytes: tuple[int, int]  # model, binary
    tx_identical: bool
    tx_identical_to_end: bool  # identical up to the flight's end (the last byte either side)
    counters: dict[str, tuple[Any, Any]]  # the parser's and the checks' counters: model, binary
    first_tx_difference: int | None
    record_differences: list[tuple[int, str, int, int]]  # (record, field, model, binary)
    tx_time_offsets_ns: tuple[float, float, float]  # binary - model: min, median, max
    motors_identical: bool
    motor_differences: list[str]
    ticks: tuple[int, int]
    tick_rel: list[float]  # per tick (binary - model) / model of the work cycles
    task_rel: dict[str, list[float]]
    task_means: dict[str, tuple[float, float]]  # model, binary
    first_records: dict[str, tuple[int | None, int | None]]  # flag -> (model, binary)
    walls: tuple[float, float]
    binary: dict[str, Any]
    explained: list[str] = field(default_factory=list)
    unexplained: list[str] = field(default_factory=list)
    # records at which the two judged a PPM loss a tick apart, at the limit (explained)
    losses_a_tick_apart: list[int] = field(default_factory=list)

    @property
    def within_tolerance(self) -> float:
        """The fraction of ticks whose work cycles agree within CYCLE_TOLERANCE."""
        if not self.tick_rel:
            return 0.0
        return sum(1 for r in self.tick_rel if abs(r) <= CYCLE_TOLERANCE) / len(self.tick_rel)


_PPM_LOST = 1 << FLAG_BITS["ppm_lost"]


def _loss_a_tick_apart(model: Replay, ra: dict[int, tuple[int, ...]],
                       rb: dict[int, tuple[int, ...]], s: FirmwareSettings,
                       isr_ticks: int) -> dict[int, str]:
    """The records at which one CPU judged a PPM loss and the other judged it at the next
    tick, because the model's time since the last frame sat at the limit: with the loop paced
    by Timer1 its ticks keep one phase, so the tick that judges a loss sees the limit (a whole
    number of loop periods) exactly, and a clock read an ISR delays, or a tick start the busy
    wait shifts, by a cycle or two puts the binary's past it, or short of it. Record -> why."""
    out: dict[int, str] = {}
    t1_per_ms = s.f_cpu_hz // s.timer1_prescaler // 1000
    limit = s.ppm_loss_timeout_ms * t1_per_ms
    period = s.timer1_ticks_per_loop
    losses = {now // t1_per_ms: elapsed for now, elapsed in model.extra.get("ppm_loss_log", [])}
    for rec in sorted(set(ra) & set(rb)):
        va, vb, na, nb = ra[rec], rb[rec], ra.get(rec + 1), rb.get(rec + 1)
        lost_a, lost_b = bool(va[-1] & _PPM_LOST), bool(vb[-1] & _PPM_LOST)
        if lost_a == lost_b or na is None or nb is None or not (na[-1] & nb[-1] & _PPM_LOST):
            continue
        if lost_b:  # the binary a tick early: the model's own loss is the next record's
            elapsed = losses.get(na[1])
            if elapsed is not None and elapsed - period == limit:
                out[rec] = (f"the binary judged the PPM loss a tick before the model, whose "
                            f"tick here was {limit} Timer1 ticks after the last frame: the "
                            "limit exactly")
        else:  # the model a tick early, its clock read delayed past the limit by an ISR
            elapsed = losses.get(va[1])
            if elapsed is not None and 0 < elapsed - limit <= isr_ticks:
                out[rec] = (f"the model judged the PPM loss a tick before the binary, "
                            f"{elapsed - limit} Timer1 ticks past the limit (an ISR's length)")
    return out


def _explain(model: Replay, binary: Replay, ra: dict[int, tuple[int, ...]],
             rb: dict[int, tuple[int, ...]], diffs: list[tuple[int, str, int, int]],
             clock_read: int, cycles_per_ms: int, pwm_period: int,
             losses: dict[int, str]) -> tuple[list[str], list[str]]:
    """(explained, unexplained) differences (module docstring); `losses`, the records at
    which the two judged a PPM loss a tick apart (_loss_a_tick_apart), explain every field
    of theirs and the motor commands of their tick and the next."""
    good: list[str] = [f"record {rec}: {why}" for rec, why in losses.items()]
    bad: list[str] = []
    windows: list[tuple[int, int]] = []  # motor commands the loss's tick wrote (cycles)
    for rec in losses:
        tick = ra[rec][0]
        if 0 <= tick and tick + 1 < len(model.ticks):
            windows.append((model.ticks[tick].start_cycle,
                            model.ticks[tick + 1].end_cycle + 2 * pwm_period))
    for rec, name, x, y in diffs:
        if rec in losses:
            continue
        v = ra.get(rec)
        tick = v[0] if v is not None else -1  # seq: its tick's number (a record every tick)
        if name == "t_ms" and abs(x - y) == 1 and 0 <= tick < min(len(model.ticks), len(binary.ticks)):
            tm = model.ticks[tick].start_cycle + clock_read
            tb = binary.ticks[tick].start_cycle + clock_read
            if tm // cycles_per_ms != tb // cycles_per_ms:
                good.append(f"record {rec}: t_ms {x} / {y}, the ticks' clock reads {tb - tm:+d} "
                            "cycles apart across a millisecond")
                continue
        bad.append(f"record {rec}: {name} model {x}, binary {y}")
    def outside(h: list[tuple[int, int]]) -> list[tuple[int, int]]:
        return [e for e in h if not any(a <= e[0] <= b for a, b in windows)]

    for ch, (ha, hb) in enumerate(zip(model.motor_history, binary.motor_history, strict=True)):
        if ha == hb:
            continue
        if windows:
            oa, ob = outside(ha), outside(hb)
            if oa == ob:
                good.append(f"motor {ch + 1}: the same compare values but in the tick of a PPM "
                            "loss judged a tick apart and the next")
                continue
            if [v for _, v in oa] == [v for _, v in ob]:
                ha, hb = oa, ob  # the a-period-apart test below, the rest
        if [v for _, v in ha] != [v for _, v in hb]:
            bad.append(f"motor {ch + 1}: the compare values differ")
            continue
        shifted = [(a, b) for (a, _), (b, _) in zip(ha, hb, strict=True) if a != b]
        if all(abs(a - b) == pwm_period for a, b in shifted):
            good.append(f"motor {ch + 1}: the same {len(ha)} compare values, {len(shifted)} of "
                        "them from a PWM period apart (their writes across a BOTTOM)")
        else:
            bad.append(f"motor {ch + 1}: a compare value taking effect more than a period apart")
    return good, bad


def compare(model: Replay, binary: Replay, layout_names: tuple[str, ...], seconds: float,
            binary_extra: dict[str, Any] | None = None,
            settings: FirmwareSettings | None = None) -> Comparison:
    """Compare two replays of the same inputs (model first); `settings` (the flight's) to
    explain the differences."""
    a, b = model.tx_data, binary.tx_data
    first = next((i for i in range(min(len(a), len(b))) if a[i] != b[i]),
                 None if len(a) == len(b) else min(len(a), len(b)))
    ra, rb = _records(a), _records(b)
    diffs = []
    for i in sorted(set(ra) | set(rb)):
        va, vb = ra.get(i), rb.get(i)
        if va is None or vb is None:
            diffs.append((i, "(record missing)", int(va is not None), int(vb is not None)))
            continue
        for name, x, y in zip(layout_names, va, vb, strict=True):
            if x != y:
                diffs.append((i, name, x, y))
    offsets = [tb - ta for ta, tb in zip(model.tx_times, binary.tx_times, strict=False)]
    motor = []
    for ch, (ha, hb) in enumerate(zip(model.motor_history, binary.motor_history, strict=True)):
        if ha != hb:
            k = next((i for i in range(min(len(ha), len(hb))) if ha[i] != hb[i]),
                     min(len(ha), len(hb)))
            motor.append(f"motor {ch + 1}: first differs at change #{k}: model "
                         f"{ha[k] if k < len(ha) else None}, binary {hb[k] if k < len(hb) else None}")
    n = min(len(model.ticks), len(binary.ticks))
    tick_rel = []
    task_rel: dict[str, list[float]] = {t: [] for t in TASKS}
    for tm, tb in zip(model.ticks[:n], binary.ticks[:n], strict=True):
        if tm.work_cycles:
            tick_rel.append((tb.work_cycles - tm.work_cycles) / tm.work_cycles)
        for task in TASKS:
            x, y = getattr(tm, task), getattr(tb, task)
            if x:
                task_rel[task].append((y - x) / x)
    means = {t: (statistics.fmean(getattr(x, t) for x in model.ticks[:n]) if n else 0.0,
                 statistics.fmean(getattr(x, t) for x in binary.ticks[:n]) if n else 0.0)
             for t in (*TASKS, "isr")}
    firsts = {bit: (_first_with(ra, bit), _first_with(rb, bit))
              for bit in ("armed", "failsafe", "ppm_lost", "imu_lost", "log_dropped", "late")}
    s = settings if settings is not None else FirmwareSettings.load()
    fw = FlightFirmware(s)
    longest_isr = max(fw.costs.cycles(op) for op in fw.costs.ops() if op.endswith("_isr")
                      or op.startswith("ppm_isr"))
    losses = _loss_a_tick_apart(model, ra, rb, s, -(-longest_isr // s.timer1_prescaler))
    good, bad = _explain(model, binary, ra, rb, diffs, fw.costs.cycles("fw_clock_read"),
                         s.f_cpu_hz // 1000, fw.pwm.period_cycles, losses)
    common = min(len(a), len(b))
    if len(a) != len(b):
        # the flight ends between the two streams' stop bits of their last bytes
        who, times = ("binary", binary.tx_times) if len(b) > len(a) else ("model", model.tx_times)
        end_ns = model.end_ns
        spread = max((abs(o) for o in offsets), default=0)
        extra = times[common:]
        if all(t > end_ns - spread for t in extra):
            good.append(f"TX: the {who}'s last {len(extra)} byte(s) end their stop bits "
                        f"{(end_ns - extra[0]) / 1e3:.1f} us before the replay's end, inside the "
                        f"streams' stop-bit offset ({spread / 1e3:.1f} us); the other's after it")
        else:
            bad.append(f"TX: the {who} sent {len(extra)} more byte(s), earlier than the end")
    counters = {k: (model.extra.get(k), binary.extra.get(k)) for k in COUNTERS}
    return Comparison(
        seconds=seconds, tx_bytes=(len(a), len(b)), tx_identical=a == b,
        tx_identical_to_end=not any(x.startswith("TX:") for x in bad) and all(
            d[1] == "t_ms" for d in diffs) and (a[:common] == b[:common] or len(
                {d[0] for d in diffs}) == len([x for x in good if x.startswith("record")])),
        counters=counters,
        first_tx_difference=first, record_differences=diffs,
        tx_time_offsets_ns=(min(offsets, default=0), statistics.median(offsets) if offsets
                            else 0, max(offsets, default=0)),
        motors_identical=not motor, motor_differences=motor,
        ticks=(len(model.ticks), len(binary.ticks)), tick_rel=tick_rel, task_rel=task_rel,
        task_means=means, first_records=firsts, walls=(model.wall_s, binary.wall_s),
        binary=binary_extra or {}, explained=good, unexplained=bad,
        losses_a_tick_apart=sorted(losses))


def run_comparison(scenario: Any, duration_s: float | None = None,
                   build_dir: Path | None = None) -> Comparison:
    """Record `scenario`'s flight with the model, replay it into a fresh model and into the
    binary on simavr, compare."""
    from tools.avr.board import simavr_flight_cpu

    windows, settings = record_flight(scenario, duration_s)
    seconds = windows[-1].t_end_ns / 1e9 if windows else 0.0
    model = replay(FlightFirmware(settings), windows)
    cpu = simavr_flight_cpu(settings, build_dir)
    binary = replay(cpu, windows)
    image = getattr(cpu, "image", None)
    extra = {"flash_bytes": image.flash_bytes if image else None,
             "sram_static_bytes": image.sram_static_bytes if image else None,
             "stack_bytes": binary.extra.get("stack_bytes"),
             "simulated_mhz": cpu.now / cpu.wall_s / 1e6 if cpu.wall_s else None,
             "real_time_factor": seconds / binary.wall_s if binary.wall_s else None}
    names = tuple(f.name for f in FlightFirmware(settings).logger.layout)
    return compare(model, binary, names, seconds, extra, settings)


def _motor_agreement(c: Comparison) -> str:
    if c.motors_identical:
        return "identical"
    if not any(x.startswith("motor") for x in c.unexplained):
        return "the same values in the same order; a few a PWM period apart, explained below"
    return "differ"


def _tx_agreement(c: Comparison) -> str:
    records = len({d[0] for d in c.record_differences})
    if c.tx_identical:
        return "identical"
    if c.tx_identical_to_end and not records:
        return "identical to the replay's end (its last byte either side of it)"
    some = f"{records} record" if records == 1 else f"{records} records"
    if c.tx_identical_to_end:
        whose = f"{some}'s" if records == 1 else f"{some}'"
        return f"identical but for {whose} t_ms, each explained below"
    if not any(x.startswith("record") for x in c.unexplained):
        return f"identical but for {some}, each explained below"
    return f"differ from byte {c.first_tx_difference}, {records} records"


def format_comparison(c: Comparison) -> str:
    """The comparison as the README shows it (Markdown)."""
    def pct(x: float) -> str:
        return f"{100 * x:+.1f} %"

    rel = c.tick_rel
    lines = [
        f"{c.seconds:.1f} s of flight, {c.ticks[0]} ticks (model) / {c.ticks[1]} (binary)",
        "",
        "| | model | binary | agreement |",
        "|---|---:|---:|---|",
        f"| TX bytes | {c.tx_bytes[0]} | {c.tx_bytes[1]} | "
        + _tx_agreement(c) + " |",
        f"| motor commands (OCR changes) | | | {_motor_agreement(c)} |",
    ]
    for bit, (m, b) in c.first_records.items():
        lines.append(f"| first record with {bit} | {m} | {b} | "
                     f"{'same' if m == b else 'differs'} |")
    for k, (m, b) in c.counters.items():
        lines.append(f"| {k} at the end | {m} | {b} | {'same' if m == b else 'differs'} |")
    lines.append(f"| TX stop-bit times, binary - model | | | min {c.tx_time_offsets_ns[0] / 1e3:.1f} us, "
                 f"median {c.tx_time_offsets_ns[1] / 1e3:.1f} us, max "
                 f"{c.tx_time_offsets_ns[2] / 1e3:.1f} us |")
    lines += ["", "| cycles per tick | model mean | binary mean | (binary - model) / model: p1 | "
              "median | p99 | max abs | within 5 % |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for task in (*TASKS, "work"):
        r = rel if task == "work" else c.task_rel[task]
        if task == "work":
            mm = sum(c.task_means[t][0] for t in TASKS)
            bm = sum(c.task_means[t][1] for t in TASKS)
        else:
            mm, bm = c.task_means[task]
        within = sum(1 for x in r if abs(x) <= CYCLE_TOLERANCE)
        lines.append(f"| {task} | {mm:.0f} | {bm:.0f} | {pct(_pct(r, 0.01))} | "
                     f"{pct(_pct(r, 0.5))} | {pct(_pct(r, 0.99))} | "
                     f"{100 * max((abs(x) for x in r), default=0):.1f} % | {within} of {len(r)} |")
    mi, bi = c.task_means["isr"]
    lines.append(f"| isr (in the tick) | {mi:.0f} | {bi:.0f} | | | | | |")
    outside = [i for i, x in enumerate(rel) if abs(x) > CYCLE_TOLERANCE]
    if outside:
        lines += ["", "ticks outside 5 %: " + ", ".join(
            f"#{i} ({pct(rel[i])})" for i in outside[:12]) + (" ..." if len(outside) > 12 else "")]
    if c.explained:
        lines += ["", "differences explained (the same value, either side of a boundary):"]
        lines += [f"- {d}" for d in c.explained]
    if c.unexplained:
        lines += ["", "differences NOT explained:"]
        lines += [f"- {d}" for d in c.unexplained]
    b = c.binary
    if b:
        lines += ["", f"binary: flash {b.get('flash_bytes')} B, SRAM {b.get('sram_static_bytes')} B "
                  f"static + {b.get('stack_bytes')} B stack; simavr "
                  f"{(b.get('simulated_mhz') or 0):.1f} MHz simulated, "
                  f"{(b.get('real_time_factor') or 0):.2f}x real time with the lockstep; "
                  f"replay wall: model {c.walls[0]:.1f} s, binary {c.walls[1]:.1f} s"]
    return "\n".join(lines)


# Closed loop (issue 13, item 3): `hover` and `attitude_steps` flown by the binary against the
# model's own flight of the same scenario. The tolerances the tests hold them to (README):
CLOSED_LOOP: dict[str, float] = {"hover": 12.0, "attitude_steps": 16.0}  # scenario -> seconds
CLOSED_LOOP_TOLERANCE = {"z_m": 0.03, "phi_deg": 0.5, "theta_deg": 0.5}


def truth_difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float]:
    """RMS of b - a over their common rows (truth arrays at the same plant step): height in
    m, roll and pitch in degrees, and the largest |difference| of each."""
    import numpy as np

    n = min(len(a["t"]), len(b["t"]))
    dz = b["z"][:n] - a["z"][:n]
    out = {"z_m": float(np.sqrt(np.mean(dz ** 2))), "z_max_m": float(np.max(np.abs(dz)))}
    for k in ("phi", "theta"):
        d = np.degrees(b[k][:n] - a[k][:n])
        out[f"{k}_deg"] = float(np.sqrt(np.mean(d ** 2)))
        out[f"{k}_max_deg"] = float(np.max(np.abs(d)))
    return out


def flight_figures(tr: dict[str, Any]) -> dict[str, float]:
    """A flight's figures the chapter's results rest on: peak and final height (m), the mean
    roll in the roll step's last second and pitch in the pitch step's (deg, attitude_steps:
    9-11 s and 13-15 s), the largest tilt in the air and in the last 2 s (deg)."""
    import numpy as np

    t, alt = tr["t"], -tr["z"]
    tilt = np.degrees(np.maximum(abs(tr["phi"]), abs(tr["theta"])))
    out = {"peak_m": float(alt.max()), "final_m": float(alt[t > t[-1] - 1.0].mean())}
    roll = (t > 10.0) & (t < 11.0)
    pitch = (t > 14.0) & (t < 15.0)
    if roll.any() and pitch.any():
        out["roll_step_deg"] = float(np.degrees(tr["phi"][roll]).mean())
        out["pitch_step_deg"] = float(np.degrees(tr["theta"][pitch]).mean())
    airborne = alt > 0.05
    out["max_tilt_deg"] = float(tilt[airborne].max()) if airborne.any() else 0.0
    last = t > t[-1] - 2.0
    out["final_tilt_deg"] = float(tilt[last].max())
    return out


def closed_loop(name: str, seconds: float) -> tuple[dict[str, float], dict[str, float],
                                                     dict[str, float], float]:
    """`name` flown closed loop by the model and by the binary: (model's figures, binary's,
    their truth difference, the binary flight's real-time factor)."""
    from tools.flight import Flight
    from tools.outcome import truth_array
    from tools.scenario import load_scenario

    scenario = load_scenario(name)
    m = Flight(scenario, duration_s=seconds).run()
    started = time.perf_counter()
    b = Flight(scenario, duration_s=seconds, board="simavr").run()
    wall = time.perf_counter() - started
    tm = truth_array(m.truth, m.truth_columns)
    tb = truth_array(b.truth, b.truth_columns)
    return flight_figures(tm), flight_figures(tb), truth_difference(tm, tb), seconds / wall


def format_closed_loop(rows: list[tuple[str, float, tuple]]) -> str:
    """The closed-loop table (Markdown): per scenario the model's and the binary's figures."""
    lines = ["| flight | figure | model | binary |", "|---|---|---:|---:|"]
    for name, seconds, (fm, fb, diff, _rt) in rows:
        for k in fm:
            lines.append(f"| {name} ({seconds:.0f} s) | {k} | {fm[k]:.3f} | {fb[k]:.3f} |")
        lines.append(f"| {name} | RMS difference: height / roll / pitch | | "
                     f"{100 * diff['z_m']:.2f} cm / {diff['phi_deg']:.3f} deg / "
                     f"{diff['theta_deg']:.3f} deg |")
        lines.append(f"| {name} | largest difference: height / roll / pitch | | "
                     f"{100 * diff['z_max_m']:.2f} cm / {diff['phi_max_deg']:.3f} deg / "
                     f"{diff['theta_max_deg']:.3f} deg |")
    tol = CLOSED_LOOP_TOLERANCE
    lines += ["", f"tolerance (the tests): RMS height {100 * tol['z_m']:.0f} cm, roll and pitch "
              f"{tol['phi_deg']} deg"]
    return "\n".join(lines)


def add_flight_arguments(p: argparse.ArgumentParser) -> None:
    """The recorded flight's arguments, shared by the tools that replay one: its scenario,
    duration and the loop's pacing."""
    p.add_argument("scenario", nargs="?", default="attitude_steps_faults")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds")
    p.add_argument("--pacing", choices=("imu", "timer"), default=None,
                   help="the loop's pacing (firmware setting loop.pacing) for this flight")


def with_pacing(scenario: Any, pacing: str | None) -> Any:
    """`scenario` with its firmware's loop pacing overridden (None: as it is)."""
    if pacing is None:
        return scenario
    return dataclasses.replace(scenario, firmware={**scenario.firmware, "pacing": pacing})


def main(argv: list[str] | None = None) -> int:
    from tools.avr.firmware import FirmwareBuildError
    from tools.scenario import load_scenario

    p = argparse.ArgumentParser(prog="python -m tools.avr.flight_conformance",
                                description=__doc__.split("\n\n")[0])
    add_flight_arguments(p)
    p.add_argument("--closed-loop", action="store_true",
                   help="instead: hover and attitude_steps flown closed loop by the model and "
                        "by the binary, their figures side by side")
    args = p.parse_args(argv)
    try:
        if args.closed_loop:
            rows = [(name, secs, closed_loop(name, secs)) for name, secs in CLOSED_LOOP.items()]
            print(format_closed_loop(rows))
            return 0
        c = run_comparison(with_pacing(load_scenario(args.scenario), args.pacing), args.duration)
    except FirmwareBuildError as err:
        print(f"flight_conformance: {err}", file=sys.stderr)
        return 2
    print(format_comparison(c))
    return 0 if not c.unexplained else 1


if __name__ == "__main__":
    sys.exit(main())
