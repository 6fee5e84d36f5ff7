"""`kaylion bench`: how fast the emulated flight runs, and where the wall time goes
(tools/bench.py: what is flown and measured); with `--hil`, how well the real-time loop keeps
time against the virtual board (tools/bench_hil.py: jitter, latency, CPU); with `--simavr`, how
fast the flight binary runs on simavr (tools/avr/board.py `bench_simavr`); with `--sweep`, how
many vehicle-seconds `kaylion sweep` flies per wall-second on 1 and 2 workers
(tools/sweep_bench.py)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

from tools.bench import BENCH_SCENARIO, bench, format_report
from tools.errors import UsageError
from tools.flight import DEFAULT_PLANT_RATE_HZ

NS_PER_S = 1_000_000_000


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench", help="fly the reference scenario and print the real-time factor and breakdown",
        description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default=None,
                   help="a built-in scenario name or a .toml path (default: bench)")
    p.add_argument("--seconds", type=float, default=None,
                   help="simulated seconds (default 60); with --hil, wall seconds (default 20)")
    p.add_argument("--hil", action="store_true",
                   help="measure the real-time loop instead: the PC side against "
                   "`kaylion board --pty` (send jitter, latency, CPU)")
    p.add_argument("--simavr", action="store_true",
                   help="measure the flight binary on simavr instead (tools/avr/board.py): "
                   "simulated MHz, the lockstep's round trip, real-time factors")
    p.add_argument("--sweep", action="store_true",
                   help="measure `kaylion sweep` instead: vehicle-seconds per wall-second "
                   "with 1 and 2 workers and the scaling efficiency")
    p.add_argument("--flights", type=int, default=8, help="with --sweep: flights per run")
    p.add_argument("--plant-rate", type=int, default=DEFAULT_PLANT_RATE_HZ,
                   help=f"plant integration rate in Hz (default {DEFAULT_PLANT_RATE_HZ})")
    p.add_argument("--repeat", type=int, default=1, help="runs of each kind, the best is kept")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.hil:
        return run_hil_bench(args)
    if args.simavr:
        return run_simavr_bench(args)
    if args.sweep:
        return run_sweep_bench(args)
    if args.seconds is None:
        args.seconds = 60.0
    if not 0.01 <= args.seconds <= 24 * 3600:
        raise UsageError(f"--seconds: must be 0.01..86400 s, got {args.seconds}")
    if not 50 <= args.plant_rate <= 100_000 or NS_PER_S % args.plant_rate:
        raise UsageError(f"--plant-rate: must divide 1e9 ns evenly, 50..100000 Hz "
                         f"(got {args.plant_rate})")
    if not 1 <= args.repeat <= 100:
        raise UsageError(f"--repeat: must be 1..100, got {args.repeat}")
    report = bench(args.scenario or BENCH_SCENARIO, args.seconds, args.plant_rate, args.repeat)
    return _print(report, format_report, args.json)


def run_simavr_bench(args: argparse.Namespace) -> int:
    from tools.avr.board import bench_simavr, format_bench_simavr

    seconds = 20.0 if args.seconds is None else args.seconds
    if not 0.1 <= seconds <= 3600:
        raise UsageError(f"--seconds: must be 0.1..3600 s with --simavr, got {seconds}")
    report = bench_simavr(args.scenario or BENCH_SCENARIO, seconds)
    return _print(report, format_bench_simavr, args.json)


def _print(report: dict, lines: Callable[[dict], list[str]], as_json: bool) -> int:
    if as_json:
        print(json.dumps(report, indent=2, sort_keys=True))
    else:
        for line in lines(report):
            print(line)
    return 0


def run_hil_bench(args: argparse.Namespace) -> int:
    from tools.bench_hil import bench_hil, format_hil_report

    seconds = 20.0 if args.seconds is None else args.seconds
    if not 2.0 <= seconds <= 3600:
        raise UsageError(f"--seconds: with --hil, 2..3600 s of wall time, got {seconds}")
    report = bench_hil(seconds, args.scenario or BENCH_SCENARIO)
    return _print(report, format_hil_report, args.json)


def run_sweep_bench(args: argparse.Namespace) -> int:
    from tools.sweep_bench import bench_sweep, format_sweep_report

    seconds = 30.0 if args.seconds is None else args.seconds
    if not 1.0 <= seconds <= 3600:
        raise UsageError(f"--seconds: with --sweep, 1..3600 s per flight, got {seconds}")
    if not 2 <= args.flights <= 1000:
        raise UsageError(f"--flights: must be 2..1000, got {args.flights}")
    report = bench_sweep(args.flights, seconds)
    return _print(report, format_sweep_report, args.json)
