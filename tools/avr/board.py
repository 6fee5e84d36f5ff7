"""The flight firmware's binary as a flight CPU: build it and its simavr runner, start the board.

`simavr_flight_cpu(settings)` is what `kaylion fly --board simavr` and `kaylion board --simavr`
fly: the flight firmware built for `settings` (tools/avr/firmware.py, cached) on the lockstep
runner tools/avr/simavr_board.c (tools/avr/bench.py builds it against libsimavr), behind the
flight CPU's pins (hil_bridge/simavr.py). Fails with one line naming what is missing.
"""

from __future__ import annotations

from pathlib import Path

from firmware_model.settings import FirmwareSettings
from hil_bridge.simavr import SimavrFlightCpu
from tools.avr.bench import BOARD_SOURCE, AvrBenchError, build_runner, missing_tools
from tools.avr.firmware import FirmwareBuildError, build_flight, default_build_dir

__all__ = ["simavr_flight_cpu", "BoardBuildError"]


class BoardBuildError(FirmwareBuildError):
    """The simavr board cannot be made here (a tool or library missing, a build failing)."""


def simavr_flight_cpu(settings: FirmwareSettings, build_dir: Path | None = None
                      ) -> SimavrFlightCpu:
    """The flight binary for `settings` on simavr, booted to its time zero."""
    missing = missing_tools()
    if missing:
        raise BoardBuildError(f"--board simavr needs {', '.join(missing)} (apt-get install -y "
                              "gcc-avr avr-libc binutils-avr simavr libsimavr-dev gcc)")
    where = build_dir if build_dir is not None else default_build_dir()
    image = build_flight(settings, where)
    try:
        runner = build_runner(where, BOARD_SOURCE)
    except AvrBenchError as err:
        raise BoardBuildError(" ".join(str(err).splitlines()[:2])) from err
    cpu = SimavrFlightCpu(image.elf, runner, settings)
    cpu.image = image  # its flash and SRAM, for the flight's budget report
    return cpu
