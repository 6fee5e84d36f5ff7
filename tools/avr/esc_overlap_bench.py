"""How much running the four ESC binaries at once buys: a hover with `--escs simavr` flown with
the runners at once (the loop posts each window and reads it when the gate is read,
hil_bridge/boards.py `Esc`) and a round trip at a time, alternated, each flight's wall time and
real-time factor printed.

    python -m tools.avr.esc_overlap_bench [--seconds 6] [--rounds 2]

The same flight both ways (tests/conformance/test_esc_binary.py checks it byte for byte); only
the wall time differs. Needs avr-gcc and simavr, as `--escs simavr` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from typing import Any

import tools.avr.board as board


class InTurn:
    """An ESC binary without `post`: the loop drives it a round trip at a time."""

    def __init__(self, esc: Any) -> None:
        self._esc = esc

    def __getattr__(self, name: str) -> Any:
        if name in ("post", "collect"):
            raise AttributeError(name)
        return getattr(self._esc, name)


def fly(seconds: float, at_once: bool) -> float:
    """Wall seconds of a `seconds` hover on the four ESC binaries."""
    from tools.flight import Flight
    from tools.scenario import load_scenario

    real = board.simavr_escs
    if not at_once:
        board.simavr_escs = lambda clocks, build_dir=None: [InTurn(e) for e in
                                                           real(clocks, build_dir)]
    try:
        scenario = dataclasses.replace(load_scenario("hover"), duration_s=seconds)
        started = time.perf_counter()
        Flight(scenario, escs="simavr").run()
        return time.perf_counter() - started
    finally:
        board.simavr_escs = real


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.avr.esc_overlap_bench",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="hover length (default 6)")
    parser.add_argument("--rounds", type=int, default=2, help="pairs of flights (default 2)")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.rounds <= 0:
        print("esc_overlap_bench: --seconds and --rounds must be positive", file=sys.stderr)
        return 2
    try:
        for _ in range(args.rounds):
            for at_once in (False, True):
                wall = fly(args.seconds, at_once)
                print(f"{'at once' if at_once else 'in turn'}: {args.seconds:g} s flown in "
                      f"{wall:.2f} s ({args.seconds / wall:.2f}x real time)", flush=True)
    except board.FirmwareBuildError as err:
        print(f"esc_overlap_bench: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
