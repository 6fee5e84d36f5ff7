"""What a flight did, as the files and the summary a user reads: the flight's budget report
(`flight_report`: the firmware's cycle, UART and SRAM budget, each wire's losses and verdicts,
the flight's outcome and what its card says) and the summary lines `kaylion fly` prints."""

from __future__ import annotations

import math
from typing import Any

from firmware_model.checks import FLAG_BITS, STATE_NAMES
from protocols.logrecord import decode_card
from tools.budget import binary_budget_report, budget_report
from tools.flight import FlightResult
from tools.native import status as native_status
from tools.outcome import find_crash, truth_array

__all__ = ["flight_report", "flight_outcome", "summary_lines"]


def flight_report(result: FlightResult, seconds: float) -> dict[str, Any]:
    """`kaylion budget`'s report for this flight, plus each wire's losses and verdicts."""
    fw = result.firmware
    binary = not hasattr(fw, "imu_rx")  # the flight binary on simavr, not the model
    report = binary_budget_report(fw, seconds) if binary else budget_report(fw, seconds)
    ol = result.openlog
    v = result.vehicle
    s = ol.stats
    report["openlog"] = {
        "log_file": result.log_name, "baud": ol.baud,
        "received": s.received, "recorded": s.recorded,
        "dropped_ring_full": s.dropped_ring_full, "dropped_wrong_baud": s.dropped_wrong_baud,
        "dropped_not_logging": s.dropped_not_logging, "lost_unsynced": s.lost_unsynced,
        "syncs": s.syncs, "sleeps": s.sleeps, "rotations": s.rotations,
        "block_writes": s.block_writes, "stalls": s.stalls,
        "max_ring_fill": s.max_ring_fill,
    }
    report["links"] = {
        "vn100_to_flight_cpu": _verdict(fw.rx_link if binary else fw.usart.rx_link),
        "flight_cpu_to_openlog": _verdict(ol.link),
    }
    faults = result.imu_faults
    report["imu_link"] = {"packets": v.vn100.packets, "bytes_sent": v.vn100.bytes_sent,
                          "bytes_corrupted": faults.bytes_corrupted,
                          "bytes_dropped": faults.bytes_dropped,
                          "bytes_misread": fw.rx_misread if binary else fw.usart.rx_misread,
                          "late_bytes": fw.counters.late_inputs if binary else fw.late_rx_bytes}
    report["ppm_link"] = {"frames": v.rx31d.frames,
                          "frames_suppressed": result.radio_loss.frames_lost}
    if binary:
        report["log_records_dropped"] = fw.final["log_dropped"]
        report["rx_overruns"] = fw.counters.rx_dor
    else:
        report["log_records_dropped"] = fw.logger.dropped
        report["rx_overruns"] = fw.usart.rx_dor + fw.usart.rx_ring_drops
    report["flight"] = flight_outcome(result)
    for name, v in report["links"].items():
        if not (v["data_ok"] and v["stop_ok"]):
            report["fits"] = False
            report["problems"].append(f"uart link {name}: bytes misread "
                                      f"(receiver {v['rate_error_ppm'] / 1e4:+.2f} % off)")
    return report


def flight_outcome(result: FlightResult) -> dict[str, Any]:
    """Crash, altitude and what the card says about this flight's log."""
    tr = truth_array(result.truth, result.truth_columns)
    crash = find_crash(tr)
    logs = {name: data for name, data in result.card.items() if name.startswith("LOG")}
    card = decode_card(sorted(logs.items()))
    mine = [r for r in card.records if r.file == result.log_name]
    flags = [r.values[-1] for r in mine]

    def count(bit: str) -> int:
        return sum(1 for f in flags if f >> FLAG_BITS[bit] & 1)

    stats = [f for f in card.flights if f.file == result.log_name]
    return {
        "crash": None if crash is None else {"t_s": crash.t_s, "reason": crash.reason},
        "max_altitude_m": float(-tr["z"].min()),
        "airborne_s": float(((-tr["z"]) > 0.05).sum() / 100.0),
        "log_records_on_card": len(mine),
        "records_armed": count("armed"),
        "records_failsafe": count("failsafe"),
        "records_ppm_lost": count("ppm_lost"),
        "records_imu_lost": count("imu_lost"),
        "records_log_dropped_flag": count("log_dropped"),
        "card_seq_gaps": sum(f.seq_gaps for f in stats),
        "card_missing_records": sum(f.missing_records for f in stats),
        "card_crc_failures": sum(f.crc_failures for f in stats),
        "card_bytes_skipped": sum(f.bytes_skipped for f in stats),
    }


def _verdict(v) -> dict[str, Any]:
    return {"data_ok": v.data_ok, "stop_ok": v.stop_ok, "back_to_back_ok": v.back_to_back_ok,
            "margin_pct_of_bit": v.margin_ppm / 1e4, "rate_error_ppm": v.rate_error_ppm}


def summary_lines(result: FlightResult, budget: dict[str, Any], wall_s: float) -> list[str]:
    truth = result.truth
    cols = result.truth_columns
    idx = {c: i for i, c in enumerate(cols)}
    sim_s = truth[-1][idx["t"]] if truth else 0.0
    alt = [-row[idx["z"]] for row in truth]
    airborne = [row for row in truth if -row[idx["z"]] > 0.05]
    tilt = max((math.degrees(max(abs(r[idx["phi"]]), abs(r[idx["theta"]]))) for r in airborne),
               default=0.0)
    fw = result.firmware
    ol = budget["openlog"]
    if budget.get("board") == "simavr":
        st, b = fw.final, budget["binary"]
        fw_line = (f"firmware (the binary on simavr): {len(fw.ticks)} ticks, {fw.overruns} "
                   f"overruns, ends {STATE_NAMES.get(st['state'], st['state'])}, imu good "
                   f"{st['imu_good']} crc fail {st['imu_crc_failures']}; flash "
                   f"{b['flash_bytes']} B, SRAM {b['sram_static_bytes']} B + stack "
                   f"{b['stack_bytes']} B; simavr {b['simulated_mhz']:.1f} MHz")
        log_sent, log_dropped = st["log_records"], st["log_dropped"]
    else:
        fw_line = (f"firmware: {len(fw.ticks)} ticks, {fw.overruns} overruns, ends "
                   f"{STATE_NAMES.get(fw.checks.state, fw.checks.state)}, "
                   f"imu good {fw.imu_rx.good} crc fail {fw.imu_rx.crc_failures}, "
                   f"ppm frames {fw.ppm.frames_ok} rejected {fw.ppm.frames_rejected}")
        log_sent, log_dropped = fw.logger.records, fw.logger.dropped
    lines = [
        f"scenario {result.scenario.name} ({result.scenario.description or 'no description'})",
        f"flew {sim_s:.1f} s simulated in {wall_s:.1f} s ({sim_s / wall_s:.1f}x real time), "
        f"seed {result.seed}, {native_status().label}",
        f"altitude max {max(alt, default=0.0):.2f} m, airborne {len(airborne) / 100:.1f} s, "
        f"max tilt in the air {tilt:.2f} deg, battery {truth[-1][idx['vbat']]:.2f} V "
        f"soc {100 * truth[-1][idx['soc']]:.0f} %",
        fw_line,
        f"log: {log_sent} records sent, {log_dropped} dropped in the TX ring; "
        f"OpenLog wrote {ol['recorded']} of {ol['received']} bytes to {ol['log_file']} "
        f"(ring-full {ol['dropped_ring_full']}, wrong baud {ol['dropped_wrong_baud']}, "
        f"unsynced at power-off {ol['lost_unsynced']})",
        _crash_line(budget["flight"]),
        f"card: {budget['flight']['log_records_on_card']} records decode from {ol['log_file']}, "
        f"{budget['flight']['records_failsafe']} in failsafe, "
        f"{budget['flight']['card_missing_records']} missing, "
        f"{budget['flight']['card_crc_failures']} CRC failures",
        f"budget: loop {budget['loop']['cycles_mean']:.0f} mean / {budget['loop']['cycles_max']} "
        f"max of {budget['loop']['cycles_budget']} cycles, fits: "
        f"{'yes' if budget['fits'] else 'NO'}",
    ]
    lines += [f"  - {p}" for p in budget["problems"]]
    return lines


def _crash_line(flight: dict[str, Any]) -> str:
    crash = flight["crash"]
    return "crash: none" if crash is None else f"CRASH at {crash['t_s']:.2f} s: {crash['reason']}"
