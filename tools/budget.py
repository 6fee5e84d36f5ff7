"""The flight firmware's cycle, bandwidth and SRAM budget, on a synthetic flight or a flown one.

`budget_report(firmware, seconds)` runs the firmware model (firmware_model/flight_firmware.py,
inputs already given) to `seconds` and reports, per task and per tick, cycles (mean, max)
against the budget (F_CPU / loop rate), ISR load, the worst tick (its work against the loop
periods it had, `tick_periods`: the margin), overruns, UART bytes per
second each way against capacity, the baud error and SRAM use; `fits` is false when any budget
is exceeded, and `format_report` says which and by how much.

`feed_synthetic_flight(firmware, seconds)` gives the firmware a synthetic input stream: VN-100
packets at the IMU rate (protocols.vn100, binary or $VNYMR), each byte timed at the AVR's
actual baud (back to back, so a stream longer than the line simply queues), and PPM frames
(protocols.ppm, DelTang Rx31d format) with an arming gesture for 1.5 s, then hover sticks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from firmware_model.errors import FirmwareConfigError
from firmware_model.flight_firmware import TASKS, FlightFirmware
from firmware_model.settings import FirmwareSettings
from firmware_model.sram import sram_usage
from protocols import openlog
from protocols.ppm import RX31D_FORMAT, encode_stream
from protocols.vn100 import build_ascii, build_binary
from tools.hazards import card_config, openlog_escape_warnings

__all__ = ["budget_report", "binary_budget_report", "feed_synthetic_flight", "format_report"]

ARM_SECONDS = 1.5
HOVER_US = 1500

# Common group field bit -> protocols.vn100 sample key and synthetic hover values.
_FIELD_SAMPLES: dict[int, tuple[str, tuple]] = {
    0: ("time_startup", ()),
    3: ("yaw_pitch_roll", (12.5, -0.75, 1.25)),
    4: ("quaternion", (0.0, 0.0, 0.0, 1.0)),
    5: ("angular_rate", (0.002, -0.003, 0.001)),
    8: ("accel", (0.05, -0.04, -9.78)),
    9: ("imu", (0.05, -0.04, -9.78, 0.002, -0.003, 0.001)),
    10: ("mag_pres", (0.2, 0.0, 0.4, 25.0, 101.3)),
}
_YMR_VALUES = (12.5, -0.75, 1.25, 0.2, 0.0, 0.4, 0.05, -0.04, -9.78, 0.002, -0.003, 0.001)


def _imu_packet(settings: FirmwareSettings, k: int, t_ns: int) -> bytes:
    if settings.imu_format == "ascii":
        return build_ascii("VNYMR", _YMR_VALUES)
    sample: dict[str, Any] = {}
    for bit, (key, values) in _FIELD_SAMPLES.items():
        if settings.imu_fields >> bit & 1:
            sample[key] = t_ns if key == "time_startup" else values
    unknown = settings.imu_fields & ~sum(1 << b for b in _FIELD_SAMPLES)
    if unknown:
        raise FirmwareConfigError(f"budget: no synthetic values for IMU field bits {unknown:#06x}")
    return build_binary(sample)


def feed_synthetic_flight(firmware: FlightFirmware, seconds: float) -> dict[str, int]:
    """Give `firmware` the synthetic IMU and PPM inputs for `seconds`; returns what was offered
    (IMU bytes the sensor configuration asks for per second, packets sent, PPM frames)."""
    s = firmware.settings
    end_ns = int(seconds * 1_000_000_000)
    byte_ns = firmware.usart.setting.byte_ns()
    period_ns = 1_000_000_000 // s.imu_rate_hz
    times: list[int] = []
    data = bytearray()
    line_free = 0
    k = 0
    packet_len = 0
    while k * period_ns < end_ns:
        pkt = _imu_packet(s, k, k * period_ns)
        packet_len = len(pkt)
        t = max(k * period_ns + 500_000, line_free)
        if t >= end_ns:
            break
        for byte in pkt:
            t += byte_ns
            times.append(t)
            data.append(byte)
        line_free = t
        k += 1
    firmware.uart_rx_block(times, bytes(data))
    frames = []
    n_frames = end_ns // RX31D_FORMAT.frame_ns
    # the arming gesture starts once the firmware's loop runs (after its log start delay)
    first_arm = (s.log_start_delay_ms * 1_000_000) // RX31D_FORMAT.frame_ns + 1
    arm_frames = first_arm + int(ARM_SECONDS * 1e9) // RX31D_FORMAT.frame_ns
    for i in range(n_frames):
        sticks = {name: HOVER_US for name in s.channel_map}
        if i < arm_frames:
            sticks["thr"] = 1000
            sticks["rud"] = 2000
        frames.append([sticks[name] for name in s.channel_map])
    edges = encode_stream(frames, RX31D_FORMAT, 0)  # the ICP1 pin: alternating levels
    if edges:
        firmware.icp1_edges(edges[0].level, [edge.t_ns for edge in edges])
    return {"imu_packets": k, "imu_packet_bytes": packet_len, "ppm_frames": n_frames}


def _settings_summary(s: FirmwareSettings) -> dict[str, Any]:
    """The settings a budget depends on most, for the report's reader."""
    return {"f_cpu_hz": s.f_cpu_hz, "baud": s.baud, "loop_hz": s.loop_hz, "pacing": s.pacing,
            "imu_format": s.imu_format, "imu_rate_hz": s.imu_rate_hz, "log_form": s.log_form,
            "log_decimation": s.log_decimation}


def _stats(values: list[int]) -> dict[str, float]:
    if not values:
        return {"mean": 0.0, "max": 0}
    return {"mean": sum(values) / len(values), "max": max(values)}


def tick_periods(ticks: Sequence[Any], period_cycles: int, pacing: str,
                 booted_cycle: int | None) -> list[int]:
    """How many loop periods of cycles each tick's work had: 1, or, when the loop is paced by
    the IMU, the whole periods since the tick before (at least 1).

    An IMU-paced tick is charged the parse of every byte since the last tick, most of it done
    in the gaps between the bytes, before the tick starts (firmware_model/flight_firmware.py).
    After a packet the CRC rejected, the next good one ends about two periods after the last
    tick, and its tick is charged the parse of both: up to 52,000 cycles at 1 % of IMU bytes
    corrupted, against 40,000 in one period, spent over two without making any tick late or
    long. Held to one period such a tick read as an overrun the firmware rightly did not count.
    A timer-paced tick parses in the tick, and a period it misses is counted (`missed_ticks`)."""
    if pacing == "timer":
        return [1] * len(ticks)
    out = []
    prev = booted_cycle if booted_cycle is not None else ticks[0].start_cycle if ticks else 0
    for t in ticks:
        out.append(max(1, round((t.start_cycle - prev) / period_cycles)))
        prev = t.start_cycle
    return out


def _worst_tick(totals: list[int], periods: list[int], budget: int,
                overruns: int) -> tuple[int | None, float, str | None]:
    """The tick with the largest share of the cycles its periods had, that share, and the
    loop's problem line when the share is over 1 or the firmware counted overruns."""
    if not totals:
        return None, 0.0, f"loop: {overruns} overruns" if overruns else None
    worst = max(range(len(totals)), key=lambda i: totals[i] / periods[i])
    have = budget * periods[worst]
    share = totals[worst] / have
    if share <= 1 and not overruns:
        return worst, share, None
    return worst, share, (f"loop: worst tick {totals[worst]} cycles against a budget of {have} "
                          f"({100 * (share - 1):+.1f} %), {overruns} overruns")


def budget_report(firmware: FlightFirmware, seconds: float,
                  card: openlog.OpenLogConfig | None = None) -> dict[str, Any]:
    """Run `firmware` (inputs already given) for `seconds` and build the budget report.
    `card`: the OpenLog CONFIG.TXT the log goes to (default: the card kaylion prepares), for
    the hazards it meets (`warnings`, tools/hazards.py)."""
    s = firmware.settings
    firmware.run_until(int(seconds * 1_000_000_000))
    ticks = [t for t in firmware.ticks]
    budget = firmware.period_cycles
    elapsed = firmware.now
    setting = firmware.usart.setting
    per_task = {task: _stats([getattr(t, task) for t in ticks]) for task in TASKS}
    per_task["isr"] = _stats([t.isr for t in ticks])
    totals = [t.work_cycles + t.isr for t in ticks]
    periods = tick_periods(ticks, budget, s.pacing, firmware.booted_cycle)
    worst_i, worst_share, loop_problem = _worst_tick(totals, periods, budget, firmware.overruns)
    stuck = firmware.unfinished_tick
    if stuck is not None and firmware.now - stuck[0] > budget:
        start, in_imu = stuck
        why = (": its IMU task reads until the RX ring is empty, and the bytes come faster "
               "than it parses them" if in_imu else "")
        stuck_line = (f"loop: the tick begun at {firmware.cycles_to_ns(start) / 1e6:.1f} ms "
                      f"had not ended {(firmware.now - start) // budget} periods later{why}")
        loop_problem = stuck_line if loop_problem is None else f"{loop_problem}; {stuck_line}"
    capacity = s.f_cpu_hz / setting.byte_cycles
    packet_bytes = firmware.imu_rx.packet_len if s.imu_format == "binary" else len(
        build_ascii("VNYMR", _YMR_VALUES))
    rx_demand = packet_bytes * s.imu_rate_hz
    lg = firmware.logger
    made = lg.records + lg.dropped
    log_rate = s.loop_hz / s.log_decimation
    mean_record = lg.bytes_formatted / made if made else float(lg.max_record_len)
    tx_demand = mean_record * log_rate
    sram = sram_usage(s, lg.max_record_len)
    loop_max = max(totals) if totals else 0
    problems = []
    if loop_problem:
        problems.append(loop_problem)
    if rx_demand > capacity:
        problems.append(
            f"uart rx: the IMU stream needs {rx_demand:.0f} B/s, the line carries {capacity:.0f} "
            f"B/s ({100 * (rx_demand - capacity) / capacity:+.1f} %)")
    if tx_demand > capacity:
        problems.append(
            f"uart tx: the log needs {tx_demand:.0f} B/s, the line carries {capacity:.0f} B/s "
            f"({100 * (tx_demand - capacity) / capacity:+.1f} %)")
    if lg.max_record_len > firmware.usart.tx_capacity:
        problems.append(
            f"uart tx: a {lg.max_record_len}-byte log record can never fit the "
            f"{firmware.usart.tx_capacity}-byte TX ring ({lg.dropped} records dropped)")
    if not sram.fits:
        problems.append(f"sram: {sram.total} B used of {sram.capacity} B "
                        f"(+{sram.total - sram.capacity} B)")
    ic = firmware.interrupts
    return {
        "settings": _settings_summary(s),
        "seconds": seconds,
        "loop": {
            "cycles_budget": budget,
            "cycles_mean": sum(totals) / len(totals) if totals else 0.0,
            "cycles_max": loop_max,
            "margin_pct": 100 * (1 - worst_share),
            "overruns": firmware.overruns,
            "late_ticks": firmware.ticks_late,
            "missed_ticks": firmware.missed_ticks,
            "ticks": len(ticks),
            "ticks_with_imu": sum(1 for t in ticks if t.new_imu),
            "per_task": per_task,
            "worst_tick": None if worst_i is None else {
                "index": worst_i, "t_ms": firmware.cycles_to_ns(ticks[worst_i].start_cycle) / 1e6,
                "cycles": totals[worst_i], "periods": periods[worst_i],
                "budget_cycles": budget * periods[worst_i]},
            "cpu_load_pct": 100 * (sum(t.work_cycles for t in ticks) + ic.isr_cycles) / elapsed
            if elapsed else 0.0,
        },
        "isr": {
            "load_pct": 100 * ic.isr_cycles / elapsed if elapsed else 0.0,
            "vectors": {name: {"runs": v.runs, "cycles": v.cycles, "max_latency": v.max_latency}
                        for name, v in ic.stats().items()},
        },
        "uart": {
            "baud_nominal": s.baud,
            "baud_actual": setting.f_cpu_hz / setting.clocks_per_bit,
            "baud_error_pct": setting.error_ppm / 10_000,
            "u2x": setting.u2x,
            "ubrr": setting.ubrr,
            "rx_bytes_per_s": rx_demand,
            "tx_bytes_per_s": tx_demand,
            "capacity_bytes_per_s": capacity,
            "rx_received_bytes": firmware.usart.rx_bytes,
            "rx_overruns_dor": firmware.usart.rx_dor,
            "rx_ring_drops": firmware.usart.rx_ring_drops,
            "tx_bytes": firmware.usart.tx_bytes,
            "log_records": lg.records,
            "log_records_dropped": lg.dropped,
        },
        "imu": {"good": firmware.imu_rx.good, "crc_failures": firmware.imu_rx.crc_failures,
                "bytes_skipped": firmware.imu_rx.bytes_skipped},
        "ppm": {"frames_ok": firmware.ppm.frames_ok, "frames_rejected": firmware.ppm.frames_rejected},
        "sram_bytes": sram.total,
        "sram_capacity": sram.capacity,
        "sram_items": {item.name: item.bytes for item in sram.items},
        "fits": not problems,
        "problems": problems,
        "warnings": openlog_escape_warnings(s, card if card is not None else card_config(s.baud)),
    }


def binary_budget_report(cpu: Any, seconds: float) -> dict[str, Any]:
    """The budget of the flight binary flown on simavr (hil_bridge/simavr.py, finished): each
    tick's cycles per task as the binary's task markers bracket them, its ISR load, what it
    counted in RAM, and its flash, static SRAM and deepest stack. The keys are
    `budget_report`'s where the binary has the figure."""
    s = cpu.settings
    final = cpu.final if cpu.final is not None else cpu.finish()
    ticks = cpu.ticks
    budget = cpu.period_cycles
    per_task = {task: _stats([getattr(t, task) for t in ticks]) for task in TASKS}
    per_task["isr"] = _stats([t.isr for t in ticks])
    totals = [t.work_cycles + t.isr for t in ticks]
    loop_max = max(totals) if totals else 0
    _, worst_share, loop_problem = _worst_tick(
        totals, tick_periods(ticks, budget, s.pacing, None), budget, cpu.overruns)
    elapsed = cpu.now
    c = cpu.counters
    image = getattr(cpu, "image", None)
    problems = []
    if loop_problem:
        problems.append(loop_problem)
    sram_used = (image.sram_static_bytes if image else 0) + final["stack_bytes"]
    if sram_used > 2048:
        problems.append(f"sram: {sram_used} B used of 2048 B")
    return {
        "board": "simavr",
        "settings": _settings_summary(s),
        "seconds": seconds,
        "loop": {
            "cycles_budget": budget,
            "cycles_mean": sum(totals) / len(totals) if totals else 0.0,
            "cycles_max": loop_max,
            "margin_pct": 100 * (1 - worst_share),
            "overruns": cpu.overruns,
            "missed_ticks": final["missed_ticks"],
            "ticks": len(ticks),
            "per_task": per_task,
            "cpu_load_pct": 100 * (sum(t.work_cycles for t in ticks) + c.isr_cycles) / elapsed
            if elapsed else 0.0,
        },
        "isr": {"load_pct": 100 * c.isr_cycles / elapsed if elapsed else 0.0},
        "uart": {"rx_overruns_dor": c.rx_dor, "tx_bytes": cpu.tx_bytes,
                 "log_records": final["log_records"], "log_records_dropped": final["log_dropped"]},
        "imu": {"good": final["imu_good"], "crc_failures": final["imu_crc_failures"],
                "bytes_skipped": final["imu_bytes_skipped"]},
        "binary": {
            "elf": str(cpu.elf), "flash_bytes": image.flash_bytes if image else None,
            "sram_static_bytes": image.sram_static_bytes if image else None,
            "stack_bytes": final["stack_bytes"],
            "simulated_mhz": elapsed / cpu.wall_s / 1e6 if cpu.wall_s else None,
            "real_time_factor": seconds / cpu.wall_s if cpu.wall_s else None,
            "capture_overwrites": c.capture_overwrites, "late_inputs": c.late_inputs,
        },
        "fits": not problems,
        "problems": problems,
    }


def format_report(report: dict[str, Any]) -> str:
    """The text form of a budget report."""
    loop = report["loop"]
    uart = report["uart"]
    lines = [
        f"loop: {loop['cycles_mean']:.0f} cycles mean, {loop['cycles_max']} max per tick "
        f"against {loop['cycles_budget']} ({loop['ticks']} ticks, {loop['overruns']} overruns, "
        f"{loop['late_ticks']} late, {loop['missed_ticks']} missed)",
    ]
    for task, st in loop["per_task"].items():
        lines.append(f"  {task:8s} mean {st['mean']:8.0f}  max {st['max']:6d}")
    if loop["worst_tick"]:
        w = loop["worst_tick"]
        of = "" if w["periods"] == 1 else f", {w['periods']} periods after the last tick"
        lines.append(f"  worst tick #{w['index']} at {w['t_ms']:.1f} ms: {w['cycles']} cycles of "
                     f"{w['budget_cycles']}{of} ({loop['margin_pct']:.1f} % margin)")
    lines.append(f"isr load: {report['isr']['load_pct']:.1f} %, cpu load {loop['cpu_load_pct']:.1f} %")
    lines.append(
        f"uart: {uart['baud_actual']:.0f} baud actual for {uart['baud_nominal']} "
        f"({uart['baud_error_pct']:+.2f} %, U2X={int(uart['u2x'])}, UBRR={uart['ubrr']}); "
        f"rx {uart['rx_bytes_per_s']:.0f} B/s, tx {uart['tx_bytes_per_s']:.0f} B/s, "
        f"capacity {uart['capacity_bytes_per_s']:.0f} B/s")
    lines.append(f"sram: {report['sram_bytes']} of {report['sram_capacity']} bytes")
    if report["fits"]:
        lines.append("fits: yes")
    else:
        lines.append("fits: NO")
        lines.extend(f"  - {p}" for p in report["problems"])
    lines.extend(f"warning: {w}" for w in report.get("warnings", []))
    return "\n".join(lines)
