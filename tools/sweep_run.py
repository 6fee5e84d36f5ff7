"""Flying a sweep's flights in parallel: one row of figures per flight, on Dask.

Every sweep runs on a `dask.distributed` client, the same code path whatever the cluster: a
`LocalCluster` of `workers` processes (one thread each: a flight is pure Python, so threads
would share one interpreter lock) by default, or the scheduler at `scheduler` (a
`tcp://HOST:PORT` address, e.g. of `dask scheduler` with `dask worker`s on other machines that
have kaylion installed and can read the sweep's folder). A flight is a `FlightTask`: the paths
of its scenario and vehicle files, as `kaylion fly` would be given them, so each row is flown
exactly as `kaylion fly ROW.scenario --vehicle ROW.vehicle` flies it alone: the same card bytes
(`card_sha256`).

A row's figures (`ROW_FIGURES`): crash (tools/outcome.py `find_crash`), the largest tilt in
the air, the settling time after the first disturbance (tools/results.py
`disturbance_settling`: within 1 deg of the trim and 0.1 rad/s, for good until the descent),
the RMS height error against the ground station's target while it is above 0.5 m, the log
records lost (dropped in the TX ring plus missing on the card), the firmware's overruns and the
cycle budget's margin at the worst tick, and the time in the air (above 5 cm: an endurance).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FlightTask", "fly_task", "run_tasks", "ROW_FIGURES", "card_digest",
           "require_sweep_extra"]

ROW_FIGURES = ("crash", "crash_t_s", "max_tilt_deg", "settle_s", "height_error_m",
               "records_lost", "overruns", "budget_margin_pct", "airborne_s", "simulated_s",
               "card_sha256")


@dataclass(frozen=True)
class FlightTask:
    index: int
    scenario: str
    vehicle: str | None
    firmware: str | None
    ideal: bool


def require_sweep_extra(*modules: str) -> None:
    """SweepError naming the install command when a module of the `sweep` extra is missing."""
    import importlib.util

    from tools.sweep_spec import SweepError

    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise SweepError(f"kaylion sweep needs {', '.join(missing)}: pip install -e '.[sweep]'")


def card_digest(card: dict[str, bytes]) -> str:
    """SHA-256 over the card's files (name and bytes, in name order)."""
    h = hashlib.sha256()
    for name in sorted(card):
        h.update(name.encode() + b"\0" + len(card[name]).to_bytes(8, "little") + card[name])
    return h.hexdigest()


def _height_error(result: Any) -> float | None:
    pilot = result.scenario.pilot
    if pilot is None:
        return None
    from tools.outcome import HOVER_ALTITUDE_M, truth_array

    tr = truth_array(result.truth, result.truth_columns)
    t = tr["t"]
    target = np.array([pilot.target_m(x) for x in t])
    hold = (t >= pilot.start_s) & (t < pilot.end_s) & (target > HOVER_ALTITUDE_M)
    if not hold.any():
        return None
    return float(np.sqrt(np.mean((-tr["z"][hold] - target[hold]) ** 2)))


def fly_task(task: FlightTask) -> dict[str, Any]:
    """Fly one flight and return its row of figures (module docstring)."""
    from tools.flight import Flight
    from tools.outcome import find_crash, truth_array
    from tools.report import flight_report
    from tools.results import disturbance_settling
    from tools.scenario import load_scenario

    flight = Flight(load_scenario(task.scenario), vehicle_path=task.vehicle,
                    firmware_path=task.firmware, ideal=task.ideal)
    started, cpu = time.perf_counter(), time.process_time()
    result = flight.run()
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    seconds = flight.duration_ns / 1e9
    report = flight_report(result, seconds)
    tr = truth_array(result.truth, result.truth_columns)
    crash = find_crash(tr)
    airborne = -tr["z"] > 0.05
    tilt = np.degrees(np.maximum(np.abs(tr["phi"]), np.abs(tr["theta"])))
    settling = disturbance_settling(result)
    loop = report["loop"]
    fl = report["flight"]
    return {
        "index": task.index,
        "crash": crash is not None,
        "crash_t_s": None if crash is None else crash.t_s,
        "max_tilt_deg": float(tilt[airborne].max()) if airborne.any() else 0.0,
        "settle_s": None if settling is None else settling[0],
        "height_error_m": _height_error(result),
        "records_lost": int(report["log_records_dropped"] + fl["card_missing_records"]),
        "overruns": int(loop["overruns"]),
        "budget_margin_pct": float(loop["margin_pct"]),
        "airborne_s": float(fl["airborne_s"]),
        "simulated_s": seconds,
        "card_sha256": card_digest(result.card),
        "_wall_s": wall,
        "_cpu_s": cpu,
    }


def run_tasks(tasks: Sequence[FlightTask], workers: int = 1, scheduler: str | None = None,
              progress: Callable[[int, int], None] | None = None,
              timings: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """Fly every task on a Dask client (module docstring); rows in task order. `timings`, when
    given, gets the wall seconds of the cluster's start (`start_s`), of the flights from the
    first handed over to the last row back (`flying_s`) and of the close (`close_s`)."""
    import logging

    require_sweep_extra("distributed")
    from distributed import Client, LocalCluster, as_completed

    clock = {"t0": time.perf_counter()}
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout=10)
    try:
        client.wait_for_workers(1, timeout=60)
        clock["submit"] = time.perf_counter()
        futures = client.map(fly_task, list(tasks), pure=False)
        rows = []
        for done, future in enumerate(as_completed(futures), start=1):
            rows.append(future.result())
            if progress is not None:
                progress(done, len(futures))
        clock["done"] = time.perf_counter()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if timings is not None:
        timings.update(start_s=clock["submit"] - clock["t0"],
                       flying_s=clock["done"] - clock["submit"],
                       close_s=time.perf_counter() - clock["done"])
    return sorted(rows, key=lambda r: r["index"])
