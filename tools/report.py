"""What a flight did, as the files and the summary a user reads: the flight's budget report
(`flight_report`: the firmware's cycle, UART and SRAM budget, each wire's losses and verdicts,
the flight's outcome and what its card says) and the summary lines `kaylion fly` prints."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_model.checks import FLAG_BITS, STATE_NAMES
from plant.imperfections import vibration_report
from protocols import openlog
from protocols.logrecord import DEFAULT_LAYOUT, decode_card
from tools.budget import binary_budget_report, budget_report
from tools.flight import FlightResult
from tools.hazards import openlog_escape_warnings
from tools.native import status as native_status
from tools.outcome import (
    EFFORT_FIELDS,
    HOVER_ALTITUDE_M,
    HOVER_SETTLE_S,
    find_crash,
    hover_statistics,
    truth_array,
)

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
        "escape_char": ol.config.escape_char if ol.config else None,
        "escape_count": ol.config.escape_count if ol.config else None,
        "escape_runs": result.escape_runs, "escaped": _escaped(ol),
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
                          "frames_suppressed": result.radio_loss.frames_lost,
                          "separators_lost": result.separators_lost}
    report["imu_link"]["binary_packets_added"] = result.binary_packets_added
    report["imu_link"]["binary_packets_with_dollar"] = result.binary_packets_with_dollar
    if binary:
        report["log_records_dropped"] = fw.final["log_dropped"]
        report["rx_overruns"] = fw.counters.rx_dor
    else:
        report["log_records_dropped"] = fw.logger.dropped
        report["rx_overruns"] = fw.usart.rx_dor + fw.usart.rx_ring_drops
    report["flight"] = flight_outcome(result)
    if ol.config is not None:  # the card OpenLog booted with, not the one kaylion would make
        report["warnings"] = openlog_escape_warnings(fw.settings, ol.config,
                                                     runs=result.escape_runs, escaped=_escaped(ol))
    report["vehicle"] = vehicle_report(result)
    for name, v in report["links"].items():
        if not (v["data_ok"] and v["stop_ok"]):
            report["fits"] = False
            report["problems"].append(f"uart link {name}: bytes misread "
                                      f"(receiver {v['rate_error_ppm'] / 1e4:+.2f} % off)")
    return report


def _escaped(ol: Any) -> bool:
    """OpenLog left logging for its command shell: it sent `~` and its prompt `>`."""
    return openlog.ESCAPE_ACK + openlog.COMMAND_PROMPT in ol.tx


def vehicle_report(result: FlightResult) -> dict[str, Any]:
    """The vehicle flown: ideal, or the build drawn (plant/imperfections.py) and how much of
    its vibration the VN-100 passes at hover speed."""
    build = result.build
    sensor = result.vehicle.vn100.model
    cfg = sensor.config
    params = result.vehicle.airframe.plant.params
    vib = vibration_report(sensor.errors, params.hover_omega_rad_s, cfg.filter_window_s,
                           1e9 / cfg.period_ns)
    return {"ideal": build.is_ideal, "seed": result.seed, "build": build.summary(),
            "vibration": vib, "vn100_filter_window_s": cfg.filter_window_s}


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
    names = [f.name for f in DEFAULT_LAYOUT]
    cols = [names.index("t_ms")] + [names.index(n) for n in EFFORT_FIELDS]
    logged = np.array([[r.values[c] for c in cols] for r in mine], dtype=float).reshape(-1, 4)
    hover = hover_statistics(tr, logged[:, 0] / 1000.0, logged[:, 1:])
    return {
        "hover": None if hover is None else hover.as_dict(),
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
        stuck = fw.unfinished_tick
        if stuck is not None and fw.now - stuck[0] > fw.period_cycles:
            fw_line += (f"; the tick begun at {fw.cycles_to_ns(stuck[0]) / 1e9:.2f} s never "
                        "ended" + (" (its IMU task still parsing)" if stuck[1] else ""))
        log_sent, log_dropped = fw.logger.records, fw.logger.dropped
    lines = [
        f"scenario {result.scenario.name} ({result.scenario.description or 'no description'})",
        f"flew {sim_s:.1f} s simulated in {wall_s:.1f} s ({sim_s / wall_s:.1f}x real time), "
        f"seed {result.seed}, {native_status().label}",
        f"altitude max {max(alt, default=0.0):.2f} m, airborne {len(airborne) / 100:.1f} s, "
        f"max tilt in the air {tilt:.2f} deg, battery {truth[-1][idx['vbat']]:.2f} V "
        f"soc {100 * truth[-1][idx['soc']]:.0f} %",
        fw_line,
        *_esc_lines(result, sim_s),
        f"log: {log_sent} records sent, {log_dropped} dropped in the TX ring; "
        f"OpenLog wrote {ol['recorded']} of {ol['received']} bytes to {ol['log_file']} "
        f"(ring-full {ol['dropped_ring_full']}, wrong baud {ol['dropped_wrong_baud']}, "
        f"unsynced at power-off {ol['lost_unsynced']})",
        *_hover_lines(budget["flight"]["hover"]),
        _vehicle_line(budget["vehicle"]),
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
    lines += [f"warning: {w}" for w in budget.get("warnings", [])]
    return lines


def _esc_lines(result: FlightResult, sim_s: float) -> list[str]:
    """A line for ESCs run as the binary on simavr (hil_bridge/simavr_esc.py), none else."""
    escs = [part.esc for part in result.vehicle.escs]
    if not escs or not hasattr(escs[0], "instructions"):
        return []
    cycles = sum(e.now for e in escs)
    wall = sum(e.wall_s for e in escs)
    isr = max(e.isr_cycles / e.now for e in escs if e.now) if cycles else 0.0
    duty = "/".join(str(e.ocr0a) for e in escs)
    return [f"ESCs (the binary on simavr): {len(escs)} runners, duty {duty} at the end, ISR load up to {100 * isr:.1f} %; simavr "
            f"{cycles / wall / 1e6 if wall else 0.0:.1f} MHz, "
            f"{len(escs) * sim_s / wall if wall else 0.0:.2f}x real time per ESC runner, "
            f"{sim_s / wall if wall else 0.0:.2f}x for the four"]


def _crash_line(flight: dict[str, Any]) -> str:
    crash = flight["crash"]
    return "crash: none" if crash is None else f"CRASH at {crash['t_s']:.2f} s: {crash['reason']}"


def _hover_lines(hover: dict[str, Any] | None) -> list[str]:
    if hover is None:
        return [f"hover: never above {HOVER_ALTITUDE_M} m for {HOVER_SETTLE_S:g} s"]
    rms = hover["attitude_rms_deg"]
    mean, std, nz = hover["effort_mean_mv"], hover["effort_std_mv"], hover["effort_nonzero"]
    return [f"hover ({hover['seconds']:.1f} s above {HOVER_ALTITUDE_M} m, from "
            f"{HOVER_SETTLE_S:g} s after rising above it): "
            f"max tilt {hover['tilt_max_deg']:.2f} deg, attitude RMS roll {rms[0]:.2f} "
            f"pitch {rms[1]:.2f} yaw {rms[2]:.2f} deg about its mean",
            f"controller effort u_roll/u_pitch/u_yaw: trim {mean[0]:+.0f}/{mean[1]:+.0f}/"
            f"{mean[2]:+.0f} mV, corrections {std[0]:.1f}/{std[1]:.1f}/{std[2]:.1f} mV RMS about "
            f"it, not 0 in {100 * nz[0]:.0f}/{100 * nz[1]:.0f}/{100 * nz[2]:.0f} % of records"]


def _vehicle_line(vehicle: dict[str, Any]) -> str:
    if vehicle["ideal"]:
        return "vehicle: ideal (the chapter's symmetric KayLion)"
    b = vehicle["build"]
    vib = vehicle["vibration"]

    def spread(key: str) -> str:
        return f"{min(b[key]):.3f}-{max(b[key]):.3f}"

    clocks = b["esc_f_cpu_hz"]
    return (f"vehicle: built from seed {vehicle['seed']}: motor k_T x{spread('k_t_factor')}, "
            f"K_m x{spread('k_m_factor')}; CG {math.hypot(*b['cg_offset_mm']):.2f} mm off; "
            f"VN-100 {max(abs(v) for v in b['imu_mount_deg']):.2f} deg off square; ESC clocks "
            f"{min(clocks) / 1e6:.2f}-{max(clocks) / 1e6:.2f} MHz; vibration at hover "
            f"{vib['accel_1rev_m_s2']:.2f} m/s^2 at {vib['rotor_hz']:.0f} Hz, the VN-100 passes "
            f"{100 * vib['pass_1rev']:.0f} % (aliased to {vib['alias_1rev_hz']:.0f} Hz)")
