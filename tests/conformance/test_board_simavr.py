"""`kaylion board --simavr --pty`: the flight binary on simavr, in real time, its USART0 on a
pseudo-terminal, driven by `kaylion hil` as the real board would be (two processes, a pty pair
each for the UART and the radio), as tests/hil_bridge/test_hil.py drives the model's board."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conformance.avr_required import require_avr_tools

require_avr_tools()

pytestmark = pytest.mark.avr

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "pty_hover.toml"  # hover, the IMU timeout at 1 s
LAGGED_MS = 250  # latency p50 over this: the board ran behind real time (a loaded machine)


def _fly(tmp: Path) -> tuple[str, str, dict]:
    """The board on its ptys, the PC side for 10 s, then Ctrl-C to the board (it outlives the
    PC by design, as in test_hil.py); (the PC's output, the board's, the link report)."""
    tmp.mkdir()
    board = subprocess.Popen(
        [sys.executable, "-m", "tools", "board", str(SCENARIO), "--pty", "--simavr",
         "--duration", "120", "--out", str(tmp / "board")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        uart = board.stdout.readline().split()[1]
        radio = board.stdout.readline().split()[1]
        hil = subprocess.run(
            [sys.executable, "-m", "tools", "hil", str(SCENARIO), "--port", uart, "--pctx",
             radio, "--duration", "10", "--out", str(tmp / "pc")],
            cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert hil.returncode == 0, hil.stderr
        board.send_signal(signal.SIGINT)
        said, err = board.communicate(timeout=60)
        assert board.returncode in (0, 130), err
    finally:
        if board.poll() is None:
            board.kill()
            board.communicate()
    return hil.stdout, said, json.loads((tmp / "pc" / "link.json").read_text())


def _armed_records(tmp: Path) -> tuple[int, int]:
    """(records, records with the armed flag) on the board's own card (the OpenLog on the
    binary's TX line; the PC's copy of the log has no header when it joined late)."""
    from firmware_model.checks import FLAG_BITS
    from protocols.logrecord import decode_card

    logs = sorted((p.name, p.read_bytes()) for p in (tmp / "board" / "sd").glob("LOG*.TXT"))
    flags = [r.values[-1] for r in decode_card(logs).records]
    return len(flags), sum(1 for f in flags if f >> FLAG_BITS["armed"] & 1)


def test_hil_flies_the_binary_behind_a_pty(tmp_path: Path) -> None:
    """The link works and the PC's sticks (PCTx -> the radio -> PPM on ICP1) arm the binary.
    How well it then flies depends on this machine keeping the binary in real time (simavr
    runs it at 1-2.4x on 2 shared cores, less the board's own work: the README's figures),
    which a test cannot promise, so the climb is not asserted; the closed loop's tolerances
    are tests/conformance/test_flight_binary.py's, in emulated time. A run the machine held
    behind real time is flown once more, and skipped (saying so) only if both were."""
    why = ""
    for attempt in ("a", "b"):
        tmp = tmp_path / attempt
        pc, said, link = _fly(tmp)
        assert "the flight binary on simavr" in said and "MHz" in said, said
        assert link["crc_failures"] == 0, pc
        records, armed = _armed_records(tmp)
        lag = link["latency_ms"]["p50"]
        if link["records_received"] > 300 and records > 1000 and armed:
            with (tmp / "pc" / "truth.csv").open() as fh:
                assert len(list(csv.DictReader(fh))) > 800  # the PC flew the vehicle throughout
            return
        assert lag > LAGGED_MS, f"not lagging ({lag:.0f} ms), yet: {pc} / {said}"
        why = f"the board ran {lag:.0f} ms behind real time (latency p50)"
    pytest.skip(f"{why}, twice: this machine cannot keep simavr in real time now")


def test_the_speed_benchmark_prints_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """`kaylion bench --simavr`: the figures are printed, not asserted (they are this machine's)."""
    from tools.cli import main

    assert main(["bench", "--simavr", "--seconds", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["windows"] == 100  # 0.5 s of 5 ms steps
    assert report["simavr_mhz"] >= report["simulated_mhz"] > 0
    assert 0 < report["lockstep_share"] < 1 and report["round_trip_us"] > 0
    assert main(["bench", "--simavr", "--seconds", "0"]) == 2
