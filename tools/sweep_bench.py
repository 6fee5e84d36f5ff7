"""How fast `kaylion sweep` flies on this machine: vehicle-seconds per wall-second with 1 and 2
workers (or any list), and the scaling efficiency, `kaylion bench --sweep`.

The same sweep for each worker count: `flights` flights of the `bench` scenario (arm, take off,
hover), seeds 1..flights, `seconds` simulated each, on a LocalCluster of that many processes
(tools/sweep_run.py, the sweep's own code path). The rate is vehicle-seconds over the wall time
from the first flight handed to the cluster to the last row back (the cluster's start and
close, a few seconds each, are reported apart); efficiency with n workers = rate(n) / (n x
rate(1)). Each flight's CPU time is measured in its worker too: when it stays the same with
more workers while the wall time per flight grows, the workers are waiting for a core (other
work on the machine), not for each other.
"""

from __future__ import annotations

import tempfile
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
            timings: dict[str, float] = {}
            results = run_tasks(tasks, workers=n, timings=timings)
            simulated = flights * seconds
            rows.append({"workers": n, "flights": flights, "simulated_s": simulated,
                         "flying_wall_s": timings["flying_s"],
                         "cluster_start_s": timings["start_s"],
                         "cluster_close_s": timings["close_s"],
                         "vehicle_s_per_wall_s": simulated / timings["flying_s"],
                         "flight_wall_s_mean": sum(r["_wall_s"] for r in results) / flights,
                         "flight_cpu_s_mean": sum(r["_cpu_s"] for r in results) / flights})
    base = rows[0]["vehicle_s_per_wall_s"] / rows[0]["workers"]
    for r in rows:
        r["efficiency"] = r["vehicle_s_per_wall_s"] / (r["workers"] * base)
    return {"scenario": "bench", "seconds_per_flight": seconds, "rows": rows,
            "load_average": _load()}


def _load() -> list[float] | None:
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return None


def format_sweep_report(report: dict[str, Any]) -> list[str]:
    lines = [f"sweep benchmark: {report['rows'][0]['flights']} flights of "
             f"{report['scenario']}, {report['seconds_per_flight']:g} s simulated each",
             f"{'workers':>7} {'wall s':>7} {'vehicle-s per wall-s':>21} {'efficiency':>11} "
             f"{'a flight: wall s':>17} {'CPU s':>6} {'cluster start/close s':>22}"]
    for r in report["rows"]:
        lines.append(f"{r['workers']:>7} {r['flying_wall_s']:7.1f} "
                     f"{r['vehicle_s_per_wall_s']:21.1f} {100 * r['efficiency']:10.0f}% "
                     f"{r['flight_wall_s_mean']:17.2f} {r['flight_cpu_s_mean']:6.2f} "
                     f"{r['cluster_start_s']:10.1f} / {r['cluster_close_s']:.1f}")
    load = report.get("load_average")
    lines.append("(wall s: the first flight handed over to the last row back; efficiency = "
                 "rate(n) / (n x rate(1))" + (f"; load average {load[0]:.2f} {load[1]:.2f} "
                                               f"{load[2]:.2f}" if load else "") + ")")
    return lines
