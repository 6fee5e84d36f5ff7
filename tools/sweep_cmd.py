"""`kaylion sweep SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]`: many emulated
flights at once, over the axes of a spec (tools/sweep_spec.py), flown on Dask
(tools/sweep_run.py: a LocalCluster of N processes by default, the cluster at ADDRESS when
given).

Writes DIR/flights/NNNN/scenario.toml (and vehicle.toml) for every flight, DIR/results.csv and
DIR/results.parquet (one row a flight: its index, its axis values, its seed, the figures of
tools/sweep_run.py, and the `kaylion fly` command that flies it alone to the same card bytes),
DIR/sweep.json (the spec, the wall time, vehicle-seconds per wall-second) and, with the plot
extra, DIR/summary_AXIS.png per axis (max tilt, settling time and height error against the
axis, crashes marked). A progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from tools.errors import UsageError
from tools.sweep_run import ROW_FIGURES, FlightTask, require_sweep_extra, run_tasks
from tools.sweep_spec import SweepSpec, expand, load_spec, write_flight_files

__all__ = ["register", "sweep", "table_columns"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep", help="fly many flights over the axes of a spec, in parallel (Dask)",
        description=__doc__.split("\n\n")[0])
    p.add_argument("spec", type=Path, help="sweep spec TOML (tools/sweep_spec.py)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--workers", type=int, default=2,
                   help="local worker processes (default 2; ignored with --scheduler)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler's address (tcp://HOST:PORT) to run the flights on")
    p.add_argument("--no-plots", action="store_true", help="no summary plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _cell(value: Any) -> Any:
    """A table cell: lists and tables of an axis as JSON text, numbers and text as they are."""
    return json.dumps(value) if isinstance(value, list | dict) else value


def table_columns(spec: SweepSpec) -> list[str]:
    axes = [f"axis:{k}" for k in spec.axes]
    return ["index", *axes, "seed", *ROW_FIGURES, "command"]


def _fly_command(scenario: Path, vehicle: str | None, firmware: str | None, ideal: bool) -> str:
    words = ["kaylion", "fly", str(scenario), "--out", "OUT"]
    if vehicle:
        words += ["--vehicle", vehicle]
    if firmware:
        words += ["--firmware", firmware]
    if ideal:
        words.append("--ideal")
    return shlex.join(words)


def sweep(spec: SweepSpec, out: Path, workers: int = 2, scheduler: str | None = None,
          progress: bool = False) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Fly the spec's flights; (the table's rows, the sweep's report)."""
    from tools.scenario import load_scenario

    flights = expand(spec)
    tasks, seeds, commands = [], {}, {}
    for f in flights:
        scenario, vehicle = write_flight_files(spec, f, out / "flights" / f"{f.index:04d}")
        vehicle_path = str(vehicle) if vehicle is not None else spec.vehicle
        tasks.append(FlightTask(f.index, str(scenario), vehicle_path, spec.firmware, spec.ideal))
        seeds[f.index] = load_scenario(str(scenario)).seed
        commands[f.index] = _fly_command(scenario, vehicle_path, spec.firmware, spec.ideal)
    bar = None
    if progress:
        require_sweep_extra("tqdm")
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="flight", file=sys.stderr, desc="sweep")

    def tick(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    started = time.perf_counter()
    try:
        raw = run_tasks(tasks, workers=workers, scheduler=scheduler, progress=tick)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - started
    rows = []
    for f, r in zip(flights, raw, strict=True):
        row: dict[str, Any] = {"index": f.index}
        row.update({f"axis:{k}": _cell(v) for k, v in f.values.items()})
        row["seed"] = seeds[f.index]
        row.update({k: r[k] for k in ROW_FIGURES})
        row["command"] = commands[f.index]
        rows.append(row)
    simulated = sum(r["simulated_s"] for r in raw)
    report = {"spec": spec.source, "scenario": spec.scenario, "mode": spec.mode,
              "flights": len(rows), "workers": None if scheduler else workers,
              "scheduler": scheduler, "wall_s": wall, "simulated_s": simulated,
              "vehicle_s_per_wall_s": simulated / wall if wall > 0 else None,
              "crashes": sum(1 for r in rows if r["crash"])}
    return rows, report


def write_table(rows: list[dict[str, Any]], columns: list[str], out: Path) -> tuple[Path, Path]:
    """results.csv and results.parquet in `out`."""
    require_sweep_extra("pyarrow")
    import pyarrow as pa
    import pyarrow.parquet as pq

    csv_path, parquet_path = out / "results.csv", out / "results.parquet"
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows({k: ("" if r.get(k) is None else r.get(k)) for k in columns} for r in rows)
    table = pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows])
    pq.write_table(table, parquet_path)
    return csv_path, parquet_path


def summary_plots(rows: list[dict[str, Any]], spec: SweepSpec, out: Path) -> list[Path]:
    """One PNG per axis: max tilt, settling time and height error against the axis value."""
    import numpy as np

    from tools import plots as pl

    paths = []
    for key in spec.axes:
        col = f"axis:{key}"
        labels = [r[col] for r in rows]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in labels)
        if numeric:
            x = np.array(labels, dtype=float)
            xlabel = key
        else:  # lists or text: their order of first appearance
            order = list(dict.fromkeys(str(v) for v in labels))
            x = np.array([order.index(str(v)) for v in labels], dtype=float)
            xlabel = f"{key} (value #: " + "; ".join(f"{i} = {v}" for i, v in
                                                      enumerate(order))[:150] + ")"
        crash = np.array([r["crash"] for r in rows])
        dots = (("linestyle", ""), ("marker", "o"))
        crosses = (("linestyle", ""), ("marker", "x"), ("color", "red"))
        panels = []
        for name, unit in (("max_tilt_deg", "deg"), ("settle_s", "s"), ("height_error_m", "m")):
            y = np.array([np.nan if r[name] is None else r[name] for r in rows], dtype=float)
            if np.all(np.isnan(y)):
                continue
            series = [pl.Series("flight", x[~crash], y[~crash], dots)]
            if crash.any():
                series.append(pl.Series("crashed", x[crash], y[crash], crosses))
            panels.append(pl.Panel(f"{name} ({unit})", tuple(series)))
        if not panels:
            continue
        path = out / f"summary_{key.replace('.', '_').replace(':', '_')}.png"
        pl.plot_time_series(panels, path, xlabel=xlabel,
                            title=f"sweep of {spec.scenario}: {len(rows)} flights")
        paths.append(path)
    return paths


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.workers <= 256:
        raise UsageError(f"--workers: must be 1..256, got {args.workers}")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    spec = load_spec(args.spec)
    require_sweep_extra("distributed", "pyarrow")
    out.mkdir(parents=True, exist_ok=True)
    rows, report = sweep(spec, out, args.workers, args.scheduler,
                         progress=not args.no_progress and sys.stderr.isatty())
    csv_path, parquet_path = write_table(rows, table_columns(spec), out)
    plots: list[Path] = []
    if not args.no_plots:
        from tools.plots import PlotUnavailable

        try:
            plots = summary_plots(rows, spec, out)
        except PlotUnavailable as err:
            print(f"kaylion: no summary plots: {err}", file=sys.stderr)
    report["plots"] = [str(p) for p in plots]
    (out / "sweep.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    where = report["scheduler"] or f"{report['workers']} local worker(s)"
    print(f"sweep {spec.source}: {report['flights']} flights of {spec.scenario} on {where}, "
          f"{report['crashes']} crashed; {report['simulated_s']:.0f} vehicle-seconds in "
          f"{report['wall_s']:.1f} s wall ({report['vehicle_s_per_wall_s']:.1f} per second)")
    print(f"wrote {csv_path}, {parquet_path}, {out / 'sweep.json'}"
          + "".join(f", {p}" for p in plots))
    return 0
