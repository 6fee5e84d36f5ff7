"""How fast `kaylion sweep` flies on this machine: vehicle-seconds per wall-second with 1 and 2
workers (or any list), and the scaling efficiency, `kaylion bench --sweep`.

The same sweep for each worker count: `flights` flights of the `bench` scenario (arm, take off,
hover), seeds 1..flights, `seconds` simulated each, on a LocalCluster of that many processes
(tools/sweep_run.py, the sweep's own code path). The wall time is measured from the first
flight handed to the cluster to the last row back, and again including the cluster's start
and stop. Efficiency with n workers = rate(n) / (n x rate(1)).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from tools.sweep_run import FlightTask, run_tasks
from tools.toml_write import dumps

__all__ = ["bench_sweep", "format_sweep_report"]


def bench_sweep(flights: int = 8, seconds: float = 30.0, workers: tuple[int, ...] = (1, 2)
                ) -> dict[str, Any]:
    import tomllib

    from tools.scenario import scenario_source

    text, _, _ = scenario_source("bench")
    doc = tomllib.loads(text)
    rows = []
    with tempfile.TemporaryDirectory(prefix="kaylion-sweep-bench-") as tmp:
        tasks = []
        for i in range(flights):
            path = Path(tmp) / f"flight{i}.toml"
            path.write_text(dumps({**doc, "seed": i + 1, "duration_s": seconds}))
            tasks.append(FlightTask(i, str(path), None, None, False))
        for n in workers:
            first: list[float] = []

            def progress(done: int, total: int, first: list[float] = first) -> None:
                if not first:
                    first.append(time.perf_counter())

            started = time.perf_counter()
            results = run_tasks(tasks, workers=n, progress=progress)
            total_wall = time.perf_counter() - started
            flying = sum(r["_wall_s"] for r in results)
            rows.append({"workers": n, "flights": flights, "simulated_s": flights * seconds,
                         "wall_s_with_cluster": total_wall,
                         "vehicle_s_per_wall_s_with_cluster": flights * seconds / total_wall,
                         "flight_wall_s_sum": flying,
                         "vehicle_s_per_wall_s": flights * seconds / (flying / n)})
    base = rows[0]["vehicle_s_per_wall_s_with_cluster"] / rows[0]["workers"]
    for r in rows:
        r["efficiency"] = r["vehicle_s_per_wall_s_with_cluster"] / (r["workers"] * base)
    return {"scenario": "bench", "seconds_per_flight": seconds, "rows": rows}


def format_sweep_report(report: dict[str, Any]) -> list[str]:
    lines = [f"sweep benchmark: {report['rows'][0]['flights']} flights of "
             f"{report['scenario']}, {report['seconds_per_flight']:g} s simulated each",
             f"{'workers':>7} {'wall s':>8} {'vehicle-s per wall-s':>21} {'efficiency':>11} "
             f"{'per flight (inside a worker)':>29}"]
    for r in report["rows"]:
        lines.append(f"{r['workers']:>7} {r['wall_s_with_cluster']:8.1f} "
                     f"{r['vehicle_s_per_wall_s_with_cluster']:21.1f} "
                     f"{100 * r['efficiency']:10.0f}% "
                     f"{r['flight_wall_s_sum'] / r['flights']:27.2f} s")
    lines.append("(wall s: from starting the LocalCluster to its last row, start and stop "
                 "included; efficiency = rate(n) / (n x rate(1)))")
    return lines
