"""Hardware in the loop with no hardware: `kaylion board` (the firmware model behind a port) and
`kaylion hil` (the emulated vehicle driving it), as two processes, over a pseudo-terminal pair,
over socket:// through a relay, through a pulled and re-plugged cable; the captures they
record, replayed; and the errors of a bad port."""

from __future__ import annotations

import csv
import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hil_bridge.capture import read_capture
from hil_bridge.ports import PtyPair
from tests.tools.traces import read_vcd, uart_bytes
from tools.cli import main
from tools.hil import log_records

ROOT = Path(__file__).resolve().parents[2]


def _kaylion(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tools", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _board_pty(tmp: Path, seconds: float) -> tuple[subprocess.Popen, str, str]:
    board = _kaylion("board", "--pty", "--duration", str(seconds), "--out", str(tmp / "board"),
                     "--record", str(tmp / "board.capture"))
    uart = board.stdout.readline().split()[1]
    radio = board.stdout.readline().split()[1]
    return board, uart, radio


def _stop(board: subprocess.Popen) -> None:
    """The board outlives the PC side by design (a slow start of either must not end the
    flight early); Ctrl-C ends it, its files written."""
    if board.poll() is None:
        board.send_signal(signal.SIGINT)
    _out, err = board.communicate(timeout=60)
    assert board.returncode in (0, 130), err


def _truth(out: Path) -> list[dict[str, float]]:
    with (out / "truth.csv").open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _climbs_and_holds(out: Path, hold_from_s: float) -> None:
    rows = _truth(out)
    alt = [-r["z"] for r in rows]
    assert max(alt) > 0.8, "it climbed to the 1 m target"
    held = [-r["z"] for r in rows if r["t"] >= hold_from_s]
    assert held and min(held) > 0.6 and max(held) < 1.4, "and held it"


def _same_traffic(tmp: Path) -> None:
    board, pc = read_capture(tmp / "board.capture"), read_capture(tmp / "pc.capture")
    _t, sent = pc.stream("tx")
    _t, got = board.stream("rx")
    assert got == sent, "the board received exactly the VN-100 packets the PC sent"
    board_records = log_records(board.stream("tx")[1])
    pc_records = log_records(pc.stream("rx")[1])
    assert len(pc_records) > 300
    # every record the PC decoded is one the board sent, in order, none missing in between
    first = board_records.index(pc_records[0])
    assert board_records[first:first + len(pc_records)] == pc_records


def _stalled(out: Path) -> str | None:
    """Why a real-time run says nothing of the bridge: the PC side was held up longer than
    the firmware's IMU timeout (a loaded machine), so the board rightly saw its IMU lost."""
    link = json.loads((out / "link.json").read_text())
    if link["longest_send_gap_ms"] > link["imu_timeout_ms"]:
        return (f"this machine held the PC side up {link['longest_send_gap_ms']:.0f} ms, over "
                f"the firmware's {link['imu_timeout_ms']} ms IMU timeout")
    return None


def _in_real_time(fly: Callable[[Path], Path], tmp: Path) -> Path:
    """Fly once (into a folder whose pc/ the PC side writes), and once more if the machine
    stalled the first run past the IMU timeout; skip (saying why) only if it stalled both: a
    closed loop in real time needs the time."""
    why = None
    for attempt in ("a", "b"):
        out = fly(tmp / attempt)
        why = _stalled(out / "pc")
        if why is None:
            return out
    pytest.skip(f"{why}, twice")


def test_board_on_a_pty_and_hil_fly_a_closed_loop_hover(tmp_path):
    def fly(tmp: Path) -> Path:
        tmp.mkdir()
        board, uart, radio = _board_pty(tmp, 120)
        hil = subprocess.run([sys.executable, "-m", "tools", "hil", "--port", uart, "--pctx",
                              radio, "--duration", "12", "--out", str(tmp / "pc"),
                              "--record", str(tmp / "pc.capture")],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert hil.returncode == 0, hil.stderr
        _stop(board)
        return tmp

    tmp = _in_real_time(fly, tmp_path)
    _climbs_and_holds(tmp / "pc", hold_from_s=8.0)
    _same_traffic(tmp)
    link = json.loads((tmp / "pc" / "link.json").read_text())
    assert link["records_received"] > 300 and link["crc_failures"] == 0
    assert link["latency_ms"]["count"] > 300 and link["port_gaps_s"] == []
    assert link["cpu_share"] < 0.9, "it sleeps between steps instead of spinning"
    cards = [p.name for p in (tmp / "pc" / "sd").iterdir()]
    assert "LOG00000.TXT" in cards and "CONFIG.TXT" in cards


def _bytes_in(times, data, start_ns, end_ns, baud):
    """The bytes whose whole frame (start bit to stop bit, ending at its stamp) is inside the
    window, as a UART reading only the window's waveform gets them (tests/tools/traces.py)."""
    frame_ns = int(10e9 // baud)  # whole ns, as the trace draws a frame (hil_bridge/trace.py)
    return [b for t, b in zip(times, data, strict=True)
            if start_ns <= t - frame_ns and t <= end_ns]


def _read_as_traced(times, data, num: int, den: int, trace_start_ns: int,
                    window: tuple[int, int]) -> list[int]:
    """What a UART reading `window` gets from these bytes drawn as a trace begun at
    `trace_start_ns` draws them: a receiver joining a line that runs back to back finds its
    first frame only after the line has idled (tests/tools/traces.py uart_bytes)."""
    from hil_bridge.trace import uart_waveform
    from tests.tools.traces import Pin

    t, levels = uart_waveform(np.array(times, np.int64), np.frombuffer(bytes(data), np.uint8),
                              num, den)
    i = int(np.searchsorted(t, trace_start_ns, side="right"))
    pin = Pin(int(levels[i - 1]) if i else 1, [int(x) for x in t[i:]], [int(x) for x in levels[i:]])
    return [b for _t, b in uart_bytes(pin, num / den, *window)]


def test_board_and_hil_trace_their_wires(tmp_path):
    """`--trace` on both sides: the PC's VN-100 line carries the packets it sent, the board's
    RXD and TXD what its capture holds; the board's trace has the firmware's markers, the PC's
    (whose CPU is the board) the board's PWM pins as its log records set them and the ESCs."""
    board = _kaylion("board", "--pty", "--duration", "5", "--record", str(tmp_path / "b.capture"),
                     "--trace", str(tmp_path / "b.vcd"), "--trace-window", "2:4")
    uart = board.stdout.readline().split()[1]
    radio = board.stdout.readline().split()[1]
    hil = subprocess.run([sys.executable, "-m", "tools", "hil", "--port", uart, "--pctx", radio,
                          "--duration", "3.5", "--record", str(tmp_path / "pc.capture"),
                          "--trace", str(tmp_path / "h.vcd"), "--trace-window", "2:3"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert hil.returncode == 0, hil.stderr
    assert "trace: " in hil.stdout and "2.000..3.000 s" in hil.stdout
    board.wait(timeout=60)
    assert board.returncode == 0, board.stderr.read()
    pc_vcd, board_vcd = read_vcd(tmp_path / "h.vcd"), read_vcd(tmp_path / "b.vcd")
    assert {"vn100_tx", "board_txd", "board_oc0a", "esc4_gate"} <= set(pc_vcd.pins)
    assert "avr_tick" not in pc_vcd.pins
    assert {"avr_rxd", "avr_txd", "rx31d_ppm", "avr_oc2b", "avr_tick", "avr_isr",
            "avr_armed"} <= set(board_vcd.pins)
    window = (2_000_000_000 + 5_000_000, 3_000_000_000 - 5_000_000)
    sent = _bytes_in(*read_capture(tmp_path / "pc.capture").stream("tx"), *window, 115200)
    traced = [b for _t, b in uart_bytes(pc_vcd.pins["vn100_tx"], 115200, *window)]
    assert len(sent) > 6_000 and traced == sent
    captured = read_capture(tmp_path / "b.capture")
    window = (2_000_000_000 + 5_000_000, 4_000_000_000 - 5_000_000)
    for pin, direction, (num, den) in (("avr_rxd", "rx", (115200, 1)),
                                       ("avr_txd", "tx", (8_000_000, 72))):
        want = _bytes_in(*captured.stream(direction), *window, num / den)
        got = [b for _t, b in uart_bytes(board_vcd.pins[pin], num / den, *window)]
        # the trace begins at 2 s: when the line runs back to back past the 5 ms margin (a
        # late tick's record behind the last), the read joins it at its next idle, as the
        # capture's bytes drawn from 2 s are read
        assert got == _read_as_traced(*captured.stream(direction), num, den, 2_000_000_000,
                                      window), pin
        assert 0 <= len(want) - len(got) < 200 and got == want[len(want) - len(got):], pin


class Relay:
    """TCP on loopback: pairs of listening ports, each pair joined byte for byte once both
    ends have connected (the test's stand-in for a serial line over the network)."""

    def __init__(self, pairs: int) -> None:
        self.servers = []
        for _ in range(2 * pairs):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            s.listen(1)
            self.servers.append(s)
        self.ports = [s.getsockname()[1] for s in self.servers]
        self.stop = threading.Event()
        self.threads = [threading.Thread(target=self._join, args=(self.servers[2 * k],
                                                                 self.servers[2 * k + 1]))
                        for k in range(pairs)]
        for t in self.threads:
            t.start()

    def _join(self, a_srv, b_srv) -> None:
        a_srv.settimeout(30)
        b_srv.settimeout(30)
        a, _ = a_srv.accept()
        b, _ = b_srv.accept()
        peer = {a: b, b: a}
        while not self.stop.is_set():
            ready, _, _ = select.select([a, b], [], [], 0.05)
            for s in ready:
                data = s.recv(65536)
                if not data:
                    self.stop.set()
                    break
                peer[s].sendall(data)
        a.close()
        b.close()

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(timeout=10)
        for s in self.servers:
            s.close()


def test_the_same_flight_over_socket_urls_on_loopback(tmp_path):
    def fly(tmp: Path) -> Path:
        tmp.mkdir()
        relay = Relay(pairs=2)
        p = relay.ports
        try:
            board = _kaylion("board", "--port", f"socket://127.0.0.1:{p[0]}",
                             "--radio", f"socket://127.0.0.1:{p[2]}", "--duration", "120",
                             "--record", str(tmp / "board.capture"))
            time.sleep(1.0)
            hil = subprocess.run([sys.executable, "-m", "tools", "hil", "--port",
                                  f"socket://127.0.0.1:{p[1]}", "--pctx",
                                  f"socket://127.0.0.1:{p[3]}", "--duration", "11",
                                  "--out", str(tmp / "pc"), "--record",
                                  str(tmp / "pc.capture")],
                                 cwd=ROOT, capture_output=True, text=True, timeout=120)
            assert hil.returncode == 0, hil.stderr
            _stop(board)
        finally:
            relay.close()
        return tmp

    tmp = _in_real_time(fly, tmp_path)
    _climbs_and_holds(tmp / "pc", hold_from_s=8.0)
    _same_traffic(tmp)


def test_a_pulled_cable_is_a_gap_and_the_bridge_reconnects(tmp_path):
    # The board on pty A; the PC on pty B, through a symlink (as /dev/serial/by-id/... is);
    # the test joins A and B, pulls B out mid-flight and plugs a new one in under the link.
    board_uart, board_radio, pc_radio = PtyPair(), PtyPair(), PtyPair()
    link = tmp_path / "adapter"
    pc_uart = PtyPair()
    os.symlink(pc_uart.path, link)
    state = {"pc": pc_uart, "stop": False, "pulled": False}

    def wire():
        while not state["stop"]:
            pc = state["pc"]
            for src, dst in ((board_uart.port, pc.port if not state["pulled"] else None),
                             (board_radio.port, None), (pc_radio.port, board_radio.port)):
                data = src.read_available()
                if data and dst is not None:
                    dst.write(data)
            if not state["pulled"]:
                data = pc.port.read_available()
                if data:
                    board_uart.port.write(data)
            time.sleep(0.0005)

    wiring = threading.Thread(target=wire)
    wiring.start()
    board = _kaylion("board", "--port", board_uart.path, "--radio", board_radio.path,
                     "--duration", "120")
    hil = _kaylion("hil", "--port", str(link), "--pctx", pc_radio.path, "--duration", "11",
                   "--out", str(tmp_path / "pc"), "--record", str(tmp_path / "pc.capture"))
    try:
        assert hil.stderr.readline().startswith("hil:")  # its port is open: its clock runs
        time.sleep(7.0)  # flying at 1 m by now
        state["pulled"] = True  # the adapter comes out: its pty goes away
        state["pc"].close()
        time.sleep(0.6)
        fresh = PtyPair()  # and a new one is plugged in, under the same name
        os.unlink(link)
        os.symlink(fresh.path, link)
        state["pc"] = fresh
        state["pulled"] = False
        out, err = hil.communicate(timeout=60)
        assert hil.returncode == 0, err
        _stop(board)
    finally:
        state["stop"] = True
        wiring.join(timeout=10)
        for p in (board_uart, board_radio, pc_radio, state["pc"]):
            p.close()
    report = json.loads((tmp_path / "pc" / "link.json").read_text())
    gaps = report["port_gaps_s"]
    assert len(gaps) == 1 and gaps[0][1] is not None, gaps  # lost once, and back
    went, back = gaps[0]
    assert 2.0 < went < 8.0 and 0.5 < back - went < 3.0  # its clock starts when it is up
    assert "lost" in err and "back after" in err  # said once each
    # nothing received before the gap is lost: every record that came is on the PC's card
    pc = read_capture(tmp_path / "pc.capture")
    before = [c for c in pc.chunks_of("rx") if c.times[-1] < went * 1e9]
    came = log_records(b"".join(c.data for c in before))
    on_card = log_records(b"".join(p.read_bytes() for p in sorted(
        (tmp_path / "pc" / "sd").glob("LOG*.TXT"))))
    assert len(came) > 100 and came == on_card[:len(came)]
    after = [c for c in pc.chunks_of("rx") if c.times[0] > back * 1e9]
    assert after, "the board's log came again after the reconnection"


def test_ctrl_c_stops_both_sides_with_every_file_written(tmp_path):
    board, uart, radio = _board_pty(tmp_path, 30)
    hil = _kaylion("hil", "--port", uart, "--pctx", radio, "--duration", "30",
                   "--out", str(tmp_path / "pc"), "--record", str(tmp_path / "pc.capture"))
    try:
        started = hil.stderr.readline()  # "hil: ... on PORT": its ports are open, it runs
        assert started.startswith("hil:"), started
        time.sleep(5.0)  # armed and logging by now
        hil.send_signal(signal.SIGINT)
        out, err = hil.communicate(timeout=30)
        board.send_signal(signal.SIGINT)
        board.communicate(timeout=30)
    finally:
        for p in (hil, board):
            if p.poll() is None:
                p.kill()
    assert hil.returncode == 130 and "interrupted" in out, err
    assert board.returncode == 130
    assert "Traceback" not in err
    link = json.loads((tmp_path / "pc" / "link.json").read_text())
    assert link["interrupted"] and link["records_received"] > 100
    # the capture is whole to its last line, and every record it holds is on the PC's card
    pc = read_capture(tmp_path / "pc.capture")
    came = log_records(pc.stream("rx")[1])
    on_card = log_records(b"".join(p.read_bytes() for p in sorted(
        (tmp_path / "pc" / "sd").glob("LOG*.TXT"))))
    assert len(came) == link["records_received"]
    assert on_card and came[:len(on_card)] == on_card
    assert (tmp_path / "pc" / "truth.csv").exists() and (tmp_path / "board" / "sd").is_dir()
    assert log_records(read_capture(tmp_path / "board.capture").stream("tx")[1])


def test_replaying_the_committed_board_capture_gives_its_log_byte_for_byte(tmp_path, capsys):
    capture = ROOT / "tests" / "data" / "board_hover.capture.gz"
    assert main(["replay", str(capture), "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "byte for byte" in out
    cap = read_capture(capture)
    assert cap.header["side"] == "board" and len(log_records(cap.stream("tx")[1])) > 100
    assert (tmp_path / "r" / "sd" / "LOG00000.TXT").exists()


def test_a_replay_that_differs_says_where(tmp_path, capsys):
    cap = read_capture(ROOT / "tests" / "data" / "board_hover.capture.gz")
    # the same capture with one VN-100 byte changed late in the flight
    from hil_bridge.capture import CaptureWriter

    path = tmp_path / "changed.capture"
    w = CaptureWriter(path, {k: v for k, v in cap.header.items() if k != "kaylion_capture"})
    rx = [i for i, c in enumerate(cap.chunks) if c.direction == "rx"]
    victim = rx[len(rx) * 4 // 5]  # late in the flight, while it logs
    for i, c in enumerate(cap.chunks):
        data = c.data
        if i == victim:
            data = bytes([data[0], data[1] ^ 0x10]) + data[2:]
        w.write(c.direction, list(c.times), data, at=c.at)
    w.close()
    assert main(["replay", str(path), "--out", str(tmp_path / "r")]) == 1
    assert "differs" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "says"), [
    (["hil", "--port", "nosuch://x"], "nosuch://x"),
    (["hil", "--port", "/dev/kaylion-absent"], "/dev/kaylion-absent: cannot open"),
    (["hil", "--port", "loop://", "--duration", "nan"], "--duration"),
    (["hil", "--port", "loop://", "--lead-ms", "9"], "--lead-ms"),
    (["hil", "--port", "loop://", "--pctx", "/dev/hidraw-kaylion-absent"],
     "--pctx /dev/hidraw-kaylion-absent"),
    (["hil", "--port", "loop://", "--pctx", "none"], "reaches the board only through a PCTx"),
    (["board"], "--pty or --port"),
    (["board", "--port", "nosuch://y"], "nosuch://y"),
    (["replay", "/tmp/kaylion-absent.capture", "--out", "/tmp/x"], "cannot read"),
    (["imu", "--port", "/dev/kaylion-absent"], "/dev/kaylion-absent: cannot open"),
])
def test_bad_ports_and_options_are_one_line(args, says, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kaylion: error:") and says in err[0], err


def test_a_malformed_capture_names_its_line(tmp_path, capsys):
    bad = tmp_path / "bad.capture"
    bad.write_text('{"kaylion_capture": 1, "side": "board"}\n{"d": "rx", "t": [1], "x": "zz"}\n')
    assert main(["replay", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "line 2" in capsys.readouterr().err
