"""`kaylion hil`, `kaylion board`, `kaylion replay`: hardware in the loop (tools/hil.py).

    kaylion hil --port URL [--pctx usb|PATH|URL|none] [SCENARIO] [--duration S] [--out DIR]
    kaylion board (--pty | --port URL) [--radio URL] [--simavr] [SCENARIO] [--duration S] [--out DIR]
    kaylion replay CAPTURE --out DIR
    kaylion imu --port URL [--configure] [--record CAPTURE] [--duration S]

`hil` is the PC side: the emulated vehicle (plant, VN-100, ESCs, motors, sticks) driving a
flight board on the port in real time; it writes DIR as `kaylion fly` does, the card from the
board's log stream, and link.json (the link report). `board` is the firmware model (or with
`--simavr` the flight binary run on simavr) as that board, behind a port or a pseudo-terminal
it makes (`--pty` prints the paths of the UART and
the radio first, one line each). `replay` feeds a capture's recorded input stream into the
firmware model in emulated time and says where its log and the capture's differ. `--record
CAPTURE` on `hil` and `board` writes every byte of each direction with its time
(hil_bridge/capture.py). `imu` reads a real VN-100 (or anything speaking its protocol),
configured with `--configure` for the firmware's binary output and verified register by
register (hil_bridge/imu.py), and prints its samples live.

`hil`, `board` and `replay` take `--trace FILE.vcd [--trace-window START:END]` as `kaylion fly`
does (tools/traces.py): their wires (and, on `board` and `replay`, the firmware model's markers).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from firmware_model.checks import STATE_NAMES
from hil_bridge.capture import read_capture
from hil_bridge.realtime import WallClock
from tools.errors import UsageError
from tools.flight_files import read_card
from tools.hil import (
    check_sticks_reach_board,
    make_pty,
    open_pctx,
    open_uart,
    replay,
    run_board,
    run_hil,
    write_hil_outputs,
)
from tools.scenario import builtin_scenarios, load_scenario
from tools.traces import add_trace_arguments, open_trace

__all__ = ["register"]


def _duration(value: float | None) -> float | None:
    if value is not None and not 0.1 <= value <= 24 * 3600:
        raise UsageError(f"--duration: must be 0.1..86400 s, got {value}")
    return value


def _out(path: Path | None) -> Path | None:
    if path is not None and path.exists() and not path.is_dir():
        raise UsageError(f"--out {path}: exists and is not a folder")
    return path


def cmd_hil(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    duration = _duration(args.duration)
    out = _out(args.out)
    if not 0.1 <= args.lead_ms <= 4.0:
        raise UsageError(f"--lead-ms: must be 0.1..4.0 ms, got {args.lead_ms}")
    clock = WallClock()
    from tools.flight import firmware_settings

    s = firmware_settings(scenario)
    uart = open_uart(args.port, s.baud, clock, reconnect=not args.no_reconnect)
    pctx_port, pctx_hid = open_pctx(args.pctx, clock)
    check_sticks_reach_board(scenario, args.pctx != "none")
    trace = open_trace(args.trace, args.trace_window, duration or scenario.duration_s)
    card = read_card(out / "sd") if out is not None else None
    print(f"hil: {scenario.name} on {args.port} for {duration or scenario.duration_s:.1f} s, "
          f"sticks {'by PCTx on ' + args.pctx if args.pctx != 'none' else 'from the board'}",
          file=sys.stderr, flush=True)
    run = run_hil(scenario, uart, seed=args.seed, duration_s=duration, pctx_port=pctx_port,
                  pctx_hid=pctx_hid, clock=clock, capture_path=args.record, card=card,
                  lead_ns=int(args.lead_ms * 1e6), trace=trace)
    uart.close()
    if pctx_port is not None:
        pctx_port.close()
    report = run.report() if out is None else write_hil_outputs(out, run)
    for line in summary(report):
        print(line)
    if run.trace is not None:
        print(run.trace.line())
    if out is not None:
        print(f"wrote {out / 'sd'}, {out / 'truth.csv'}, {out / 'link.json'}")
    return 130 if run.interrupted else 0


def summary(r: dict) -> list[str]:
    """The lines `kaylion hil` prints of its link report."""
    j, lat = r["send_jitter_ms"], r["latency_ms"]

    def pct(d: dict) -> str:
        if not d["count"]:
            return "none measured"
        return f"p50 {d['p50']:.2f} ms, p99 {d['p99']:.2f} ms, max {d['max']:.2f} ms"

    lines = [
        f"sent {r['packets_sent']} VN-100 packets ({r['bytes_sent']} bytes, "
        f"{r['late_packets']} late by over 1 ms); send jitter {pct(j)}; longest wait "
        f"between packets {r['longest_send_gap_ms']:.1f} ms",
        f"received {r['bytes_received']} bytes, {r['records_received']} log records, "
        f"{r['crc_failures']} CRC failures, {r['bytes_skipped']} bytes skipped; "
        f"longest silence {r['longest_silence_ms']:.0f} ms",
        f"latency, VN-100 packet to the first log record that reflects it: {pct(lat)}"
        + (f" ({r['latency_ambiguous_records']} records left out: their attitude was in "
           "several packets)" if r["latency_ambiguous_records"] else ""),
        f"port gaps: {len(r['port_gaps_s'])}"
        + "".join(f" [{a:.2f} s, {'never back' if b is None else f'{b:.2f} s'}]"
                  for a, b in r["port_gaps_s"])
        + f"; CPU {100 * r['cpu_share']:.0f} % of one core",
    ]
    ol = r["openlog"]
    lines.append(f"card: OpenLog wrote {ol['recorded']} of {ol['received']} bytes (ring-full "
                 f"{ol['dropped_ring_full']}, wrong baud {ol['dropped_wrong_baud']}, unsynced at "
                 f"power-off {ol['lost_unsynced']}; the capture keeps every byte)")
    lines += [f"note: {n}" for n in r["notes"]]
    if r.get("interrupted"):
        lines.append("interrupted: stopped at Ctrl-C, files written")
    return lines


def cmd_board(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    duration = _duration(args.duration)
    out = _out(args.out)
    if args.pty == (args.port is not None):
        raise UsageError("board: give --pty or --port URL (one of them)")
    trace = open_trace(args.trace, args.trace_window, duration or scenario.duration_s)
    clock = WallClock()
    from tools.flight import firmware_settings

    s = firmware_settings(scenario)
    pairs = []
    if args.pty:
        uart_pair = make_pty("UART")
        pairs.append(uart_pair)
        uart = uart_pair.port
        print(f"uart: {uart_pair.path}  (the board's USART0: VN-100 bytes in, its log out)",
              flush=True)
        radio = None
        if args.radio is None:
            radio_pair = make_pty("radio")
            pairs.append(radio_pair)
            radio = radio_pair.port
            print(f"radio: {radio_pair.path}  (PCTx reports in: kaylion hil --pctx)", flush=True)
    else:
        uart = open_uart(args.port, s.baud, clock)
        radio = None
    if args.radio is not None:
        radio = open_uart(args.radio, 115200, clock) if args.radio != "none" else None
    card = read_card(out / "sd") if out is not None else None
    run = run_board(scenario, uart, radio=radio, seed=args.seed, duration_s=duration,
                    clock=clock, capture_path=args.record, card=card, trace=trace,
                    simavr=args.simavr)
    for p in pairs:
        p.close()
    fw = run.side.firmware
    seconds = run.duration_ns / 1e9
    if args.simavr:
        st = fw.final
        print(f"board (the flight binary on simavr): {len(fw.ticks)} ticks, imu good "
              f"{st['imu_good']} crc fail {st['imu_crc_failures']}, log records "
              f"{st['log_records']}, ends {STATE_NAMES.get(st['state'], st['state'])}; simavr "
              f"{fw.now / fw.wall_s / 1e6:.1f} MHz, {seconds / fw.wall_s:.2f}x real time in its "
              "windows")
    else:
        print(f"board: {len(fw.ticks)} ticks, imu good {fw.imu_rx.good} crc fail "
              f"{fw.imu_rx.crc_failures}, ppm frames {fw.ppm.frames_ok}, log records "
              f"{fw.logger.records}, ends {STATE_NAMES.get(fw.checks.state, fw.checks.state)}")
    if run.trace is not None:
        print(run.trace.line())
    if out is not None:
        sd = out / "sd"
        sd.mkdir(parents=True, exist_ok=True)
        for name, data in run.card.snapshot().items():
            (sd / name).write_bytes(data)
        from tools.budget import binary_budget_report, budget_report

        budget = (binary_budget_report(fw, seconds) if args.simavr
                  else budget_report(fw, seconds))
        (out / "budget.json").write_text(json.dumps(budget, indent=2, sort_keys=True) + "\n")
        print(f"wrote {sd}, {out / 'budget.json'}")
    return 130 if run.interrupted else 0


def cmd_replay(args: argparse.Namespace) -> int:
    capture = read_capture(args.capture)
    name = capture.header.get("scenario_source") or capture.header.get("scenario")
    source = str(name)
    scenario = load_scenario(source[len("<built-in "):-1] if source.startswith("<built-in ")
                             else source)
    out = _out(args.out)
    trace = open_trace(args.trace, args.trace_window)
    result = replay(capture, scenario, trace=trace)
    assert out is not None
    sd = out / "sd"
    sd.mkdir(parents=True, exist_ok=True)
    for fname, data in result.card.snapshot().items():
        (sd / fname).write_bytes(data)
    side = capture.header.get("side")
    if result.same:
        print(f"replay of a {side} capture: the model's log equals the capture's, byte for "
              f"byte ({len(result.recorded)} bytes, {result.records} records)")
    else:
        print(f"replay of a {side} capture: the model's log differs from the capture's:")
        for d in result.differences:
            print(f"  {d}")
    if result.trace is not None:
        print(result.trace.line())
    print(f"wrote {sd}")
    return 0 if result.same else 1


def cmd_imu(args: argparse.Namespace) -> int:
    from hil_bridge.capture import CaptureWriter
    from hil_bridge.imu import ImuReader, configure_vn100
    from tools.flight import firmware_settings

    duration = _duration(args.duration)
    s = firmware_settings(load_scenario(None))
    clock = WallClock()
    port = open_uart(args.port, args.baud, clock)
    capture = None
    if args.record is not None:
        capture = CaptureWriter(args.record, {"side": "imu", "port": args.port,
                                              "baud": args.baud})
    try:
        if args.configure:
            steps = configure_vn100(port, divisor=800 // s.imu_rate_hz, groups=s.imu_groups,
                                    fields=s.imu_fields, baud=args.baud)
            for step in steps:
                print(f"register {step.register}: {step.wrote.strip().decode()} -> read back "
                      f"{step.read_back}: ok")
        reader = ImuReader()
        t_end = clock.now_s() + (duration or 5.0)
        next_line = 0.0
        while clock.now_s() < t_end:
            data = port.read_available()
            if data:
                if capture is not None:
                    t = clock.now_ns()
                    capture.write("rx", [t] * len(data), data)
                reader.feed(data)
            now = clock.now_s()
            if reader.last and now >= next_line and not args.quiet:
                v = reader.last
                ypr = v.get("yaw_pitch_roll", (0, 0, 0))
                print(f"{now:7.2f} s  yaw {ypr[0]:7.2f}  pitch {ypr[1]:6.2f}  roll {ypr[2]:6.2f}"
                      f" deg  ({reader.samples} samples, {reader.bad} bad)", flush=True)
                next_line = now + 0.1
            clock.sleep_until(clock.now_ns() + 1_000_000)
    finally:
        port.close()
        if capture is not None:
            capture.close()
    rate = reader.samples / (duration or 5.0)
    print(f"imu: {reader.samples} binary samples ({rate:.0f} Hz), {reader.ascii} sentences, "
          f"{reader.bad} bad stretches ({reader.bytes_skipped} bytes skipped)")
    if reader.samples == 0 and reader.ascii == 0:
        print("imu: nothing decoded: is a VN-100 on the port, at this baud?")
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    epilog = "built-in scenarios: " + ", ".join(builtin_scenarios())
    p = subparsers.add_parser(
        "hil", help="the emulated vehicle driving a flight board on a serial port, real time",
        description=__doc__.split("\n\n")[0], epilog=epilog)
    p.add_argument("scenario", nargs="?", default=None, help="built-in name or .toml path")
    p.add_argument("--port", required=True, metavar="URL",
                   help="the USB-serial adapter: /dev/ttyUSB0, socket://HOST:PORT, a pty ...")
    p.add_argument("--pctx", default="none", metavar="usb|PATH|URL|none",
                   help="the PCTx carrying the sticks: usb (the first PCTx, by its USB IDs) or "
                        "a /dev/hidraw path (both through hidapi), a serial URL (kaylion "
                        "board's radio), or none: the board has its own (default)")
    p.add_argument("--duration", type=float, default=None, help="wall seconds (default: the "
                                                                "scenario's)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--out", type=Path, default=None, help="write the card, truth and link.json")
    p.add_argument("--record", type=Path, default=None, metavar="CAPTURE",
                   help="record every byte each way with its time")
    p.add_argument("--lead-ms", type=float, default=1.0,
                   help="read the board this long before each 5 ms step ends (default 1.0)")
    p.add_argument("--no-reconnect", action="store_true", help="stop trying when the port goes")
    add_trace_arguments(p)
    p.set_defaults(func=cmd_hil)

    b = subparsers.add_parser(
        "board", help="the firmware model as a flight board behind a serial port, real time",
        description="The firmware model as a flight board behind a serial port (module "
                    "docstring of tools/hil_cmd.py).", epilog=epilog)
    b.add_argument("scenario", nargs="?", default=None,
                   help="built-in name or .toml path (its sticks, when there is no radio)")
    b.add_argument("--pty", action="store_true", help="make pseudo-terminals and print them")
    b.add_argument("--port", default=None, metavar="URL", help="the board's UART port")
    b.add_argument("--radio", default=None, metavar="URL|none",
                   help="PCTx reports in (default with --pty: a pty of its own)")
    b.add_argument("--duration", type=float, default=None, help="wall seconds")
    b.add_argument("--seed", type=int, default=None)
    b.add_argument("--out", type=Path, default=None, help="write the board's card and budget")
    b.add_argument("--record", type=Path, default=None, metavar="CAPTURE")
    b.add_argument("--simavr", action="store_true",
                   help="the flight firmware's binary (avr-gcc, run on simavr) as the board, "
                        "not the model")
    add_trace_arguments(b)
    b.set_defaults(func=cmd_board)

    r = subparsers.add_parser(
        "replay", help="a capture's input stream into the firmware model; compare its log",
        description="Feed a capture's recorded input stream into the firmware model in "
                    "emulated time and compare its log with the capture's.")
    r.add_argument("capture", type=Path, metavar="CAPTURE")
    r.add_argument("--out", type=Path, required=True, help="write the replayed card here")
    add_trace_arguments(r)
    r.set_defaults(func=cmd_replay)

    m = subparsers.add_parser(
        "imu", help="read a real VN-100 on a port (and configure it for the firmware)",
        description="Read a VN-100 on a serial port, decode its samples live, count errors.")
    m.add_argument("--port", required=True, metavar="URL")
    m.add_argument("--baud", type=int, default=115200)
    m.add_argument("--configure", action="store_true",
                   help="async output off, binary output 1 for the firmware at its rate, the "
                        "baud; each verified by reading it back")
    m.add_argument("--duration", type=float, default=None, help="seconds to read (default 5)")
    m.add_argument("--record", type=Path, default=None, metavar="CAPTURE")
    m.add_argument("--quiet", action="store_true", help="no live sample lines")
    m.set_defaults(func=cmd_imu)
