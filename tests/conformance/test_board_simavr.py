"""`kaylion board --simavr --pty`: the flight binary on simavr, in real time, its USART0 on a
pseudo-terminal, driven by `kaylion hil` as the real board would be (two processes, a pty pair
each for the UART and the radio), as tests/hil_bridge/test_hil.py drives the model's board."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conformance.avr_required import require_avr_tools

require_avr_tools()

pytestmark = pytest.mark.avr

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "pty_hover.toml"  # hover, the IMU timeout at 1 s


def test_hil_flies_the_binary_behind_a_pty(tmp_path: Path) -> None:
    board = subprocess.Popen(
        [sys.executable, "-m", "tools", "board", str(SCENARIO), "--pty", "--simavr",
         "--duration", "16", "--out", str(tmp_path / "board")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        uart = board.stdout.readline().split()[1]
        radio = board.stdout.readline().split()[1]
        hil = subprocess.run(
            [sys.executable, "-m", "tools", "hil", str(SCENARIO), "--port", uart, "--pctx",
             radio, "--duration", "12", "--out", str(tmp_path / "pc")],
            cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert hil.returncode == 0, hil.stderr
        board.wait(timeout=60)
        said = board.stdout.read()
        assert board.returncode == 0, board.stderr.read()
    finally:
        if board.poll() is None:
            board.kill()
            board.wait()
        for stream in (board.stdout, board.stderr):
            stream.close()
    assert "the flight binary on simavr" in said and "MHz" in said, said
    link = json.loads((tmp_path / "pc" / "link.json").read_text())
    assert link["records_received"] > 300 and link["crc_failures"] == 0, hil.stdout
    # the PC's sticks reached the binary (PCTx -> PPM -> ICP1) and it armed: the records on the
    # board's own card (the OpenLog on the binary's TX line) say so
    from firmware_model.checks import FLAG_BITS
    from protocols.logrecord import decode_card

    logs = sorted((p.name, p.read_bytes()) for p in (tmp_path / "board" / "sd").glob("LOG*.TXT"))
    flags = [r.values[-1] for r in decode_card(logs).records]
    assert any(f >> FLAG_BITS["armed"] & 1 for f in flags), f"it armed: {hil.stdout} / {said}"
    # How well it then flies depends on this machine keeping the binary in real time (simavr
    # runs it at 1-2.4x on 2 shared cores, less the board's own work: the README's figures),
    # which a test cannot promise, so the climb is reported, not asserted; the closed loop's
    # tolerances are tests/conformance/test_flight_binary.py's, in emulated time.
    with (tmp_path / "pc" / "truth.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) > 1000  # the PC flew the vehicle throughout
    assert len(flags) > 1000


def test_the_speed_benchmark_prints_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    """`kaylion bench --simavr`: the figures are printed, not asserted (they are this machine's)."""
    from tools.cli import main

    assert main(["bench", "--simavr", "--seconds", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["windows"] == 100  # 0.5 s of 5 ms steps
    assert report["simavr_mhz"] >= report["simulated_mhz"] > 0
    assert 0 < report["lockstep_share"] < 1 and report["round_trip_us"] > 0
    assert main(["bench", "--simavr", "--seconds", "0"]) == 2
