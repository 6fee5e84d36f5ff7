"""The flight firmware's binary as a flight CPU: build it and its simavr runner, start the board.

`simavr_flight_cpu(settings)` is what `kaylion fly --board simavr` and `kaylion board --simavr`
fly: the flight firmware built for `settings` (tools/avr/firmware.py, cached) on the lockstep
runner tools/avr/simavr_board.c (tools/avr/bench.py builds it against libsimavr), behind the
flight CPU's pins (hil_bridge/simavr.py). Fails with one line naming what is missing.

`simavr_escs(clocks)` is what `kaylion fly --escs simavr` flies: the ESC firmware
(tools/avr_firmware/esc_attiny13a.c) on the lockstep runner tools/avr/simavr_esc.c, one
runner per ESC, each on its own clock (hil_bridge/simavr_esc.py).
"""

from __future__ import annotations

from pathlib import Path

from firmware_model.settings import FirmwareSettings
from hil_bridge.simavr import SimavrFlightCpu
from hil_bridge.simavr_esc import SimavrEsc
from tools.avr.bench import BOARD_SOURCE, ESC_SOURCE, AvrBenchError, build_runner, missing_tools
from tools.avr.firmware import FirmwareBuildError, build_esc, build_flight, default_build_dir

__all__ = ["simavr_flight_cpu", "simavr_escs", "BoardBuildError", "bench_simavr",
           "format_bench_simavr"]


class BoardBuildError(FirmwareBuildError):
    """The simavr board cannot be made here (a tool or library missing, a build failing)."""


def simavr_flight_cpu(settings: FirmwareSettings, build_dir: Path | None = None
                      ) -> SimavrFlightCpu:
    """The flight binary for `settings` on simavr, booted to its time zero."""
    where = _tools_or_fail("--board simavr", build_dir)
    image = build_flight(settings, where)
    runner = _runner(where, BOARD_SOURCE)
    cpu = SimavrFlightCpu(image.elf, runner, settings)
    cpu.image = image  # its flash and SRAM, for the flight's budget report
    return cpu


def simavr_escs(f_cpu_hz: list[int], build_dir: Path | None = None) -> list[SimavrEsc]:
    """One ESC binary on simavr per clock in `f_cpu_hz` (the built vehicle's ESCs), booted to
    their time zero."""
    where = _tools_or_fail("--escs simavr", build_dir)
    image = build_esc(where)
    runner = _runner(where, ESC_SOURCE)
    escs: list[SimavrEsc] = []
    try:
        for f in f_cpu_hz:
            escs.append(SimavrEsc(image.elf, runner, f))
    except BaseException:
        for esc in escs:
            esc.close()
        raise
    return escs


def _tools_or_fail(what: str, build_dir: Path | None) -> Path:
    missing = missing_tools()
    if missing:
        raise BoardBuildError(f"{what} needs {', '.join(missing)} (apt-get install -y "
                              "gcc-avr avr-libc binutils-avr simavr libsimavr-dev gcc)")
    return build_dir if build_dir is not None else default_build_dir()


def _runner(where: Path, source: Path) -> Path:
    try:
        return build_runner(where, source)
    except AvrBenchError as err:
        raise BoardBuildError(" ".join(str(err).splitlines()[:2])) from err


def bench_simavr(scenario_name: str = "bench", seconds: float = 20.0,
                 round_trips: int = 2000) -> dict[str, float]:
    """How fast the binary runs on simavr (`kaylion bench --simavr`): `scenario_name` flown
    closed loop by the binary for `seconds`, then `round_trips` empty windows (a run_until to
    where the chip already is: the pipe's round trip alone).

    Returns: simulated_mhz (the chip's cycles per second of the runner's windows, round trips
    included), simavr_mhz (the same less the round trips: simavr and the peripherals alone),
    round_trip_us, windows (run_until calls of the flight), lockstep_share (of the runner's
    wall time, the round trips), runner_real_time (simulated seconds per wall second in the
    runner's windows, lockstep included), flight_real_time (the whole co-simulated flight:
    plant, sensor, ESCs, OpenLog and the loop around the runner), seconds, f_cpu_mhz, and the
    machine's load average as it started, with its CPU count."""
    import os
    import time

    from tools.flight import Flight
    from tools.scenario import load_scenario

    flight = Flight(load_scenario(scenario_name), duration_s=seconds, board="simavr")
    cpu = flight.firmware
    counting = _CountingWindows(cpu)
    flight.vehicle.avr.cpu = counting
    load = os.getloadavg()[0]
    started = time.perf_counter()
    try:
        flight.simulation.run(flight.duration_ns, None, None)
        wall = time.perf_counter() - started
        runner_wall, cycles, windows = cpu.wall_s, cpu.now, counting.windows
        t_ns = flight.duration_ns
        before = cpu.wall_s
        for _ in range(round_trips):
            cpu.run_until(t_ns)  # nothing left to run: the pipe's round trip
        trip = (cpu.wall_s - before) / round_trips
    finally:
        cpu.finish()
    sim_s = flight.duration_ns / 1e9
    pure = runner_wall - windows * trip
    return {"seconds": sim_s, "windows": windows, "simulated_mhz": cycles / runner_wall / 1e6,
            "simavr_mhz": cycles / pure / 1e6 if pure > 0 else float("nan"),
            "round_trip_us": trip * 1e6, "lockstep_share": windows * trip / runner_wall,
            "runner_real_time": sim_s / runner_wall, "flight_real_time": sim_s / wall,
            "f_cpu_mhz": flight.settings.f_cpu_hz / 1e6, "load_average": load,
            "cpus": os.cpu_count() or 0}


def format_bench_simavr(r: dict[str, float]) -> list[str]:
    return [
        f"the flight binary on simavr: {r['seconds']:.0f} s of bench flight, {r['windows']:.0f} "
        f"lockstep windows (load average {r['load_average']:.2f} on {r['cpus']:.0f} CPUs)",
        f"simavr: {r['simavr_mhz']:.1f} MHz simulated without the round trips, "
        f"{r['simulated_mhz']:.1f} MHz with them ({r['round_trip_us']:.1f} us a round trip, "
        f"{100 * r['lockstep_share']:.1f} % of the runner's time)",
        f"real-time factor: {r['runner_real_time']:.2f}x in the runner's windows (lockstep "
        f"included; the chip runs at {r['f_cpu_mhz']:g} MHz), {r['flight_real_time']:.2f}x for "
        "the whole "
        "co-simulated flight",
    ]


class _CountingWindows:
    """The flight CPU's pins, passed through, counting the loop's run_until calls."""

    def __init__(self, cpu: SimavrFlightCpu) -> None:
        self.cpu = cpu
        self.windows = 0

    def listen_to(self, sender):  # type: ignore[no-untyped-def]
        return self.cpu.listen_to(sender)

    def uart_rx_block(self, times_ns: list[int], data: bytes) -> None:
        self.cpu.uart_rx_block(times_ns, data)

    def icp1_edges(self, level0: int, times_ns: list[int]) -> None:
        self.cpu.icp1_edges(level0, times_ns)

    def run_until(self, t_ns: int):  # type: ignore[no-untyped-def]
        self.windows += 1
        return self.cpu.run_until(t_ns)
