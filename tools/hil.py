"""Hardware in the loop from a scenario: the PC side against a board (`kaylion hil`), the firmware
model as a board (`kaylion board`), and replays of their captures (`kaylion replay`).

The scenario decides the parts as for an emulated flight (tools/flight.py: the vehicle, the
firmware settings, the VN-100 model, the sticks, the ground station, the faults);
hil_bridge/hil.py and hil_bridge/board.py wire them to the ports and run them against the wall
clock. The files each run writes are a flight's (tools/flight_files.py): the card (on the PC,
the one the OpenLog would have held from the board's log stream; on the board, its own),
truth.csv and sticks.csv where there is a plant and sticks, and a report (link.json, or
budget.json for the board).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import plant as plant_pkg
from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.logger import LAYOUTS
from firmware_model.openlog_firmware import OpenLogDevice, SdCard
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import SenderBaud
from firmware_model.usart import usart_setting_for
from hil_bridge.board import BoardSide, replay_board, wire_board
from hil_bridge.capture import Capture, CaptureWriter, Chunk
from hil_bridge.hil import NO_RECORDS_S, HilSide, wire_pc_side
from hil_bridge.loop import CoSimulation
from hil_bridge.ports import Port, PortError, PtyPair, ReconnectingPort, SerialPort
from hil_bridge.realtime import WallClock
from plant.imperfections import vn100_errors
from plant.sensors import Vn100Model
from plant.simulator import TRUTH_COLUMNS, Plant
from protocols import pctx
from protocols.logrecord import LogRecordFramer, parse_header
from protocols.stream import BadData
from tools.errors import UsageError
from tools.flight import (
    NS_PER_S,
    TRUTH_RATE_HZ,
    StickRecorder,
    airframe_faults,
    channel_order,
    firmware_settings,
    height_hold,
    prepare_card,
    sensor_config,
    stick_program,
    vehicle_build,
)
from tools.scenario import REST_US, Scenario
from tools.traces import TraceFile, TraceInfo

__all__ = ["run_hil", "run_board", "replay", "HilRun", "BoardRun", "ReplayResult",
           "open_uart", "open_pctx", "check_sticks_reach_board", "PC_STEP_NS",
           "BOARD_STEP_NS"]

PC_STEP_NS = 5_000_000  # the plant's step (tools/flight.py's default)
BOARD_STEP_NS = 1_000_000  # the board has no plant: a finer step, a smaller added latency


def _note(line: str) -> None:
    print(f"kaylion: {line}", file=sys.stderr, flush=True)


def open_uart(url: str, baud: int, clock: WallClock, *, reconnect: bool = True,
              notes: Callable[[str], None] = _note) -> ReconnectingPort:
    """The port at `url` (a PortError line if it cannot be opened at all), reopened when it
    goes away."""
    return ReconnectingPort(lambda: SerialPort(url, baud), url, clock.now_s, notes,
                            reconnect=reconnect)


def open_pctx(spec: str, clock: WallClock) -> tuple[Any, Any]:
    """`--pctx`: (serial port, hid device); "none" is (None, None). A URL (or a tty path) is a
    serial PCTx stand-in (`kaylion board --radio`); "usb" is the first PCTx on USB by its
    vendor and product IDs, a /dev/hidraw path (or another hidapi path) that one, both through
    hidapi."""
    if spec == "none":
        return None, None
    if "://" in spec or "/dev/tty" in spec or "/dev/pts/" in spec or "/tmp/" in spec:
        return open_uart(spec, 115200, clock), None
    try:
        import hid  # type: ignore[import-not-found]  # the optional extra: pip install '.[hil]'
    except ImportError:
        raise UsageError(f"--pctx {spec}: a PCTx on USB needs the hidapi package "
                         "(pip install -e '.[hil]'); a serial stand-in is given by URL") from None
    try:
        device = hid.device()
        if spec == "usb":
            device.open(pctx.USB_VID, pctx.USB_PID)
        else:
            device.open_path(spec.encode())
    except (OSError, ValueError) as err:
        where = (f"no PCTx (USB {pctx.USB_VID:04x}:{pctx.USB_PID:04x}) found"
                 if spec == "usb" else "cannot open the PCTx")
        raise UsageError(f"--pctx {spec}: {where}: {err} (is it plugged in, and may this "
                         "user open its hidraw device?)") from err
    return None, device


def _capture_header(side: str, scenario: Scenario, seed: int, step_ns: int,
                    extra: dict[str, Any]) -> dict[str, Any]:
    return {"side": side, "scenario": scenario.name, "scenario_source": scenario.source,
            "seed": seed, "step_ns": step_ns, "firmware": dict(scenario.firmware), **extra}


@dataclass
class HilRun:
    side: HilSide
    card: SdCard
    sticks: StickRecorder | None
    duration_ns: int
    interrupted: bool
    notes: list[str] = field(default_factory=list)
    trace: TraceInfo | None = None

    def report(self) -> dict[str, Any]:
        r = self.side.report()
        r["interrupted"] = self.interrupted
        r["notes"] = list(self.notes)
        return r


def run_hil(scenario: Scenario, uart: Any, *, seed: int | None = None,
            duration_s: float | None = None, pctx_port: Any = None, pctx_hid: Any = None,
            clock: WallClock | None = None, capture_path: str | Path | None = None,
            card: SdCard | None = None, vehicle_path: str | None = None,
            lead_ns: int = 1_000_000,
            status: Callable[[HilSide, float], None] | None = None,
            trace: TraceFile | None = None) -> HilRun:
    """The PC side against a board on `uart` (hil_bridge/hil.py), for the scenario's duration
    (or `duration_s`) of wall time; `trace`: its wires (no flight CPU markers: the CPU is the
    board)."""
    clock = clock or WallClock()
    seed = scenario.seed if seed is None else seed
    s = firmware_settings(scenario)
    check_sticks_reach_board(scenario, pctx_port is not None or pctx_hid is not None)
    params = plant_pkg.load_vehicle(vehicle_path)
    rng = np.random.default_rng(seed)
    # the vehicle the board flies is a build, as in an emulated flight of the same seed
    build = vehicle_build(scenario, params, seed)
    plant = Plant(params, dt_s=PC_STEP_NS * 1e-9, soc0=scenario.battery_soc, build=build)
    sensor = Vn100Model(sensor_config(scenario, s), rng, vn100_errors(build, params))
    card = prepare_card(card if card is not None else SdCard(), s.baud)
    setting = usart_setting_for(s.f_cpu_hz, s.baud)
    openlog = OpenLogDevice(card, SenderBaud.of_avr(s.f_cpu_hz, setting.ubrr, setting.u2x),
                            seed=int(rng.integers(2**31)))
    failures, disturbances = airframe_faults(scenario)
    capture = None
    if capture_path is not None:
        capture = CaptureWriter(capture_path, _capture_header(
            "pc", scenario, seed, PC_STEP_NS, {"board_baud": s.baud, "vn100_baud": 115200}))
    side = wire_pc_side(
        plant=plant, sensor=sensor, settings=s,
        escs=[Attiny13aEsc(f_cpu_hz=build.esc_f_cpu_hz(i)) for i in range(4)],
        openlog=openlog, uart=uart, clock=clock, step_ns=PC_STEP_NS,
        truth_every_ns=NS_PER_S // TRUTH_RATE_HZ, sticks=stick_program(scenario),
        channel_order=channel_order(s), pctx_port=pctx_port, pctx_hid=pctx_hid,
        height_hold=height_hold(scenario, params),
        trainer_adds_stick=scenario.pilot is not None and scenario.pilot.add_sticks,
        throttle_rest_us=float(REST_US["throttle"]), motor_failures=failures,
        disturbances=disturbances, capture=capture, lead_ns=lead_ns)
    sticks = None
    if side.transmitter is not None:
        sticks = StickRecorder()
        side.transmitter.rf.taps.append(sticks)
    duration_ns = int(round((duration_s or scenario.duration_s) * NS_PER_S))
    sim = CoSimulation(side.components, PC_STEP_NS)
    if trace is not None:
        trace.attach(side.wires)
    notes: list[str] = []
    said: dict[str, bool] = {}

    def progress(_frac: float) -> None:
        now = clock.now_s()
        if not side.adapter_in.bytes_received and now > NO_RECORDS_S and not said.get("none"):
            said["none"] = True
            line = no_records_line(side)
            notes.append(line)
            _note(line)
        if status is not None:
            status(side, now)

    try:
        sim.run(duration_ns, progress, finish_on_interrupt=True)
    finally:
        if capture is not None:
            capture.close()
    if side.adapter_in.bytes_received and not side.board.records:
        notes.append(no_records_line(side))
    gap_ms = side.adapter_out.longest_gap_ns * 1e-6
    if gap_ms > side.imu_timeout_ms:
        notes.append(f"the longest wait between two VN-100 packets sent was {gap_ms:.0f} ms, "
                     f"over the firmware's IMU timeout ({side.imu_timeout_ms} ms): the board "
                     "saw its IMU lost (this machine was too busy to keep time?)")
    info = None if trace is None else trace.finish(sim.t_ns, f"kaylion hil {scenario.name}")
    return HilRun(side, card, sticks, duration_ns, sim.interrupted, notes, info)


def check_sticks_reach_board(scenario: Scenario, has_pctx: bool) -> None:
    """A scenario flown by the ground station's height hold needs a PCTx to reach the board."""
    if scenario.pilot is not None and not has_pctx:
        raise UsageError(f"{scenario.source}: its throttle comes from the ground station's "
                         "height hold, which reaches the board only through a PCTx (--pctx)")


def no_records_line(side: HilSide) -> str:
    """What to say when the board sends no log records back."""
    if side.adapter_in.bytes_received == 0:
        return (f"no log records from the board in {NO_RECORDS_S:.0f} s: nothing came back "
                "at all. Is its TX (PD1) on the adapter's RX, and the adapter at the "
                "firmware's baud? (The firmware logs from 1 s after reset; one built with "
                "log.when = \"armed\" sends nothing until it is armed.)")
    return (f"{side.adapter_in.bytes_received} bytes came back from the board but no log "
            "record decoded: is the adapter at the firmware's baud, and is its log layout "
            "the firmware settings' (or did its #KLOG1 header come)?")


def write_hil_outputs(out: Path, run: HilRun) -> dict[str, Any]:
    """DIR as `kaylion fly` writes it: sd/, truth.csv, sticks.csv; and link.json."""
    out.mkdir(parents=True, exist_ok=True)
    sd = out / "sd"
    sd.mkdir(exist_ok=True)
    for name, data in run.card.snapshot().items():
        (sd / name).write_bytes(data)
    _write_truth(out / "truth.csv", run.side.airframe.truth)
    if run.sticks is not None:
        _write_sticks(out / "sticks.csv", run.sticks.rows)
    report = run.report()
    (out / "link.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    return report


def _write_truth(path: Path, rows: list[tuple[float, ...]]) -> None:
    import csv

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRUTH_COLUMNS)
        w.writerows([f"{v:.9g}" for v in row] for row in rows)


def _write_sticks(path: Path, rows: list[tuple[float, ...]]) -> None:
    import csv

    from tools.flight_files import STICK_COLUMNS

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        n = len(rows[0]) if rows else len(STICK_COLUMNS)
        w.writerow(STICK_COLUMNS[:n])
        w.writerows([f"{row[0]:.6f}", *(int(v) for v in row[1:])] for row in rows)


@dataclass
class BoardRun:
    side: BoardSide
    card: SdCard
    interrupted: bool
    duration_ns: int
    trace: TraceInfo | None = None


def _board_parts(scenario: Scenario, seed: int, card: SdCard | None, radio: bool,
                 simavr: bool = False) -> tuple[Any, OpenLogDevice, SdCard, dict[str, Any]]:
    s = firmware_settings(scenario)
    if scenario.pilot is not None and not radio:
        raise UsageError(f"{scenario.source}: its throttle comes from the ground station's "
                         "height hold, which needs the plant's truth: run the board with a "
                         "radio (--radio) and the ground station on the PC (kaylion hil)")
    rng = np.random.default_rng(seed)
    if simavr:  # the flight binary on simavr (tools/avr/board.py) in the model's place
        from tools.avr.board import simavr_flight_cpu

        fw: Any = simavr_flight_cpu(s)
    else:
        fw = FlightFirmware(s)
    card = prepare_card(card if card is not None else SdCard(), s.baud)
    setting = usart_setting_for(s.f_cpu_hz, s.baud)
    ol = OpenLogDevice(card, SenderBaud.of_avr(s.f_cpu_hz, setting.ubrr, setting.u2x),
                       seed=int(rng.integers(2**31)))
    rest = [float(REST_US[ch]) for ch in ("throttle", "aileron", "elevator", "rudder",
                                          "aux1", "aux2", "aux3")]
    order = channel_order(s)
    sticks = {"sticks": stick_program(scenario), "channel_order": order,
              "rest_us": [rest[i] for i in order]}
    return fw, ol, card, sticks


def run_board(scenario: Scenario, uart: Any, *, radio: Any = None, seed: int | None = None,
              duration_s: float | None = None, clock: WallClock | None = None,
              capture_path: str | Path | None = None, card: SdCard | None = None,
              status: Callable[[BoardSide, float], None] | None = None,
              trace: TraceFile | None = None, simavr: bool = False) -> BoardRun:
    """The firmware model (or, `simavr`, the flight binary on simavr) as a board on `uart`
    (hil_bridge/board.py), in real time; `trace`: its wires and (the model's) the firmware's
    markers."""
    clock = clock or WallClock()
    seed = scenario.seed if seed is None else seed
    fw, ol, card, sticks = _board_parts(scenario, seed, card, radio is not None, simavr)
    capture = None
    if capture_path is not None:
        capture = CaptureWriter(capture_path, _capture_header(
            "board", scenario, seed, BOARD_STEP_NS, {"radio": radio is not None}))
    side = wire_board(firmware=fw, openlog=ol, clock=clock, uart=uart, radio=radio,
                      capture=capture, **sticks)
    duration_ns = int(round((duration_s or scenario.duration_s) * NS_PER_S))
    sim = CoSimulation(side.components, BOARD_STEP_NS)
    if trace is not None:
        trace.attach(side.wires, None if simavr else fw, "avr")

    def progress(_frac: float) -> None:
        if status is not None:
            status(side, clock.now_s())

    try:
        sim.run(duration_ns, progress, finish_on_interrupt=True)
    finally:
        if capture is not None:
            capture.close()
        if simavr:
            fw.finish()
    info = None if trace is None else trace.finish(sim.t_ns, f"kaylion board {scenario.name}")
    return BoardRun(side, card, sim.interrupted, duration_ns, info)


@dataclass
class ReplayResult:
    side: BoardSide
    card: SdCard
    tx_times: list[int]
    tx_data: bytes
    recorded: bytes  # what the capture's side sent (board: its TX; pc: the board's log)
    same: bool
    differences: list[str]
    records: int
    trace: TraceInfo | None = None


def replay(capture: Capture, scenario: Scenario, *, seed: int | None = None,
           trace: TraceFile | None = None) -> ReplayResult:
    """Feed a capture's RX stream (and radio) into the firmware model in emulated time.

    A board capture (`side` "board"): its recorded inputs at their recorded times; the TX line
    then carries, byte for byte, what the board sent. A PC capture (a real board's run): the
    VN-100 bytes the PC sent (its "tx") go into the model; the model's log is compared record
    by record with what the board sent back (its "rx"). `trace`: the replay's wires and the
    firmware's markers."""
    side_name = capture.header.get("side")
    seed = capture.header.get("seed", scenario.seed) if seed is None else seed
    if side_name == "board":
        feed, recorded_dir = capture, "tx"
        radio = bool(capture.chunks_of("radio"))
    elif side_name == "pc":
        # what the PC sent is what the board received
        feed = Capture(capture.header, [Chunk("rx" if c.direction == "tx" else "radio",
                                              c.times, c.data, None)
                                        for c in capture.chunks if c.direction != "rx"])
        recorded_dir = "rx"
        radio = bool(feed.chunks_of("radio"))
    else:
        raise UsageError(f"capture side {side_name!r}: expected 'board' or 'pc'")
    fw, ol, card, sticks = _board_parts(scenario, int(seed), None, radio)
    side = wire_board(firmware=fw, openlog=ol, clock=WallClock(), replay=feed, **sticks)
    if trace is not None:
        trace.attach(side.wires, fw, "avr")
    step = int(capture.header.get("step_ns", BOARD_STEP_NS))
    if side_name == "pc":
        step = BOARD_STEP_NS
    end = capture.end_ns + step
    duration = -(-end // step) * step
    times, data = replay_board(side, duration, step)
    info = None if trace is None else trace.finish(duration, "kaylion replay")
    _t, recorded = capture.stream(recorded_dir)
    if side_name == "board":
        n = min(len(data), len(recorded))
        same = data[:n] == recorded[:n] and len(recorded) <= len(data)
        diffs = [] if same else [_first_difference(data, recorded)]
        records = _count_records(recorded)
    else:
        diffs = _record_differences(data, recorded)
        same = not diffs
        records = _count_records(recorded)
    return ReplayResult(side, card, times, data, recorded, same, diffs, records, info)


def _first_difference(a: bytes, b: bytes) -> str:
    n = min(len(a), len(b))
    for i in range(n):
        if a[i] != b[i]:
            return f"byte {i}: replay {a[i]:#04x}, capture {b[i]:#04x}"
    return f"lengths: replay {len(a)} bytes, capture {len(b)}"


def log_records(stream: bytes, settings: FirmwareSettings | None = None) -> list[tuple[int, ...]]:
    """The log records of a TX stream, in the layout its #KLOG header line gives, or without
    one (a stream joined after the board's boot) the firmware settings' layout."""
    i = stream.find(b"#KLOG")
    end = stream.find(b"\r\n", i) if i >= 0 else -1
    if end >= 0:
        form, layout = parse_header(stream[i:end + 2])
        body = stream[end + 2:]
    else:
        s = settings if settings is not None else FirmwareSettings.load()
        form, layout, body = s.log_form, LAYOUTS[s.log_layout], stream
    framer = LogRecordFramer(layout, form)
    return [r.values for r in framer.feed(body) if not isinstance(r, BadData)]


def _count_records(stream: bytes) -> int:
    return len(log_records(stream))


def _record_differences(model: bytes, board: bytes, most: int = 20) -> list[str]:
    """Record by record (by seq) where the model's log and the board's differ."""
    a = {r[0]: r for r in log_records(model)}
    b = {r[0]: r for r in log_records(board)}
    out = []
    for seq in sorted(set(a) | set(b)):
        if a.get(seq) != b.get(seq):
            out.append(f"seq {seq}: model {a.get(seq)}, board {b.get(seq)}")
            if len(out) >= most:
                break
    return out


def make_pty(label: str) -> PtyPair:
    """A pseudo-terminal pair for `kaylion board --pty` (its path printed for the other end)."""
    try:
        return PtyPair()
    except OSError as err:
        raise PortError(f"--pty: cannot make a pseudo-terminal for the {label}: {err}") from err


def as_port(pair: PtyPair) -> Port:
    return pair.port
