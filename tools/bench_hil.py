"""How well the real-time loop keeps time: `kaylion bench --hil`.

It flies the two-terminal flight of the README's "Hardware in the loop" in one command: the
firmware model as a board (`kaylion board --pty`) in a child process, and the PC side
(`tools.hil.run_hil`) in this one over the board's pseudo-terminals, UART and radio, for
`seconds` of wall time, on the benchmark scenario by default (arm, take off to 1 m, hover).
The figures are the link report's (hil_bridge/hil.py), measured on the real code path:

- send jitter: how far after its due instant each VN-100 packet was written to the port;
- latency: from a VN-100 packet's sample instant to the first log record that reflects it
  (the board's 200 Hz tick, its log record and the UART time of both lines are in it);
- late packets (over 1 ms late), port gaps, records and CRC failures;
- the CPU share of each process (its CPU time over its wall time: 1.0 is a core spinning).

The board's ticks, frames and records come from its own line (`board: ... ticks ...`).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Final

from hil_bridge.realtime import WallClock
from tools.errors import UsageError
from tools.flight import firmware_settings
from tools.hil import HilRun, open_pctx, open_uart, run_hil
from tools.native import status as native_status
from tools.scenario import load_scenario

__all__ = ["bench_hil", "format_hil_report"]

ROOT: Final = Path(__file__).resolve().parents[1]
BOARD_EXTRA_S: Final = 3.0  # the board outlives the PC side: it must not leave first


def _child_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bench_hil(seconds: float = 20.0, scenario_name: str = "bench",
              board_record: Path | None = None) -> dict[str, Any]:
    """Fly the virtual board and the PC side against each other; the link report with the
    board's own figures added (keys: see `kaylion bench --hil --json`). `board_record`: the
    board's capture (how tests/data/board_hover.capture.gz is made)."""
    scenario = load_scenario(scenario_name)
    with tempfile.TemporaryDirectory(prefix="kaylion-bench-hil-") as tmp:
        cmd = [sys.executable, "-m", "tools", "board", "--pty",
               "--duration", f"{seconds + BOARD_EXTRA_S:.1f}", "--out", str(Path(tmp) / "board"),
               scenario_name]
        if board_record is not None:
            cmd += ["--record", str(board_record)]
        cpu0 = _child_cpu_s()
        board_started = time.perf_counter()
        board = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            run = _fly_against(board, scenario, seconds)
            out, err = board.communicate(timeout=seconds + 60)
        finally:
            if board.poll() is None:
                board.kill()
                board.wait()
        board_wall = time.perf_counter() - board_started
    if board.returncode != 0:
        raise UsageError(f"bench --hil: the board exited {board.returncode}: {err.strip()}")
    report = run.report()
    report["seconds"] = seconds
    report["scenario"] = scenario.name
    report["native"] = native_status().label
    report["board_cpu_share"] = (_child_cpu_s() - cpu0) / board_wall
    report["board_line"] = next((ln for ln in out.splitlines() if ln.startswith("board:")), "")
    return report


def _fly_against(board: subprocess.Popen, scenario: Any, seconds: float) -> HilRun:
    """The PC side on the ptys the board printed, for `seconds`."""
    assert board.stdout is not None
    paths = [board.stdout.readline().split() for _ in range(2)]
    if not all(len(p) > 1 for p in paths):
        raise UsageError("bench --hil: the board did not start: "
                         + (board.stderr.read() if board.stderr else "").strip())
    clock = WallClock()
    uart = open_uart(paths[0][1], firmware_settings(scenario).baud, clock)
    pctx_port, _hid = open_pctx(paths[1][1], clock)
    try:
        return run_hil(scenario, uart, duration_s=seconds, pctx_port=pctx_port, clock=clock)
    finally:
        uart.close()
        pctx_port.close()


def main(argv: list[str] | None = None) -> int:
    """`python -m tools.bench_hil --board-record PATH [--seconds S] [SCENARIO]`: record the
    virtual board's capture of a closed-loop flight (tests/data/board_hover.capture.gz is
    `--seconds 6 hover`)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m tools.bench_hil", description=main.__doc__)
    ap.add_argument("scenario", nargs="?", default="hover")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--board-record", type=Path, required=True)
    args = ap.parse_args(argv)
    report = bench_hil(args.seconds, args.scenario, board_record=args.board_record)
    for line in format_hil_report(report):
        print(line)
    return 0


def format_hil_report(r: dict[str, Any]) -> list[str]:
    """The human-readable lines of a `bench --hil` report."""

    def pct(d: dict[str, Any]) -> str:
        if not d["count"]:
            return "none measured"
        return (f"p50 {d['p50']:.2f} ms, p90 {d['p90']:.2f} ms, p99 {d['p99']:.2f} ms, "
                f"max {d['max']:.2f} ms ({d['count']})")

    return [
        f"hil: {r['scenario']}, {r['seconds']:.0f} s of wall time on a pseudo-terminal pair, "
        f"{r['native']}",
        f"send jitter: {pct(r['send_jitter_ms'])}; longest wait between packets "
        f"{r['longest_send_gap_ms']:.1f} ms (the firmware's IMU timeout: {r['imu_timeout_ms']} ms)",
        f"latency, VN-100 packet to the log record reflecting it: {pct(r['latency_ms'])}; "
        f"{r['latency_ambiguous_records']} records left out (an attitude several packets had)",
        f"packets {r['packets_sent']}, late {r['late_packets']}; records {r['records_received']}"
        f", CRC failures {r['crc_failures']}, port gaps {len(r['port_gaps_s'])}",
        f"CPU: PC side {100 * r['cpu_share']:.0f} % of a core, board "
        f"{100 * r['board_cpu_share']:.0f} %",
        r["board_line"],
    ] + [f"note: {n}" for n in r["notes"]]


if __name__ == "__main__":
    sys.exit(main())
