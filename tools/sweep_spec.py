"""A sweep's specification: which scenario, which axes to vary, as a grid or random samples;
and the flights it expands to, each a scenario file (and vehicle file) of its own that
`kaylion fly` flies alone.

    scenario = "gust"                  # a built-in name or a path (relative to this file)
    mode = "grid"                      # "grid" (every combination) or "random"
    samples = 20                       # random: how many flights
    sample_seed = 1                    # random: the sampling's own seed
    duration_s = 15.0                  # optional: the scenario's duration
    vehicle = "my_vehicle.toml"        # optional: the vehicle file (default: KayLion)
    firmware = "tuned.toml"            # optional: a firmware settings file

    [axes]                             # each key a list of values (grid, random: a choice)
    seed = [1, 2, 3]                   # or in random mode { integers = [1, 1000] }
    "firmware.gains_roll" = [["1.60", "2.45", "0.51"], ["2.40", "2.45", "0.51"]]
    "vehicle.rigid_body.m" = { uniform = [0.030, 0.040] }   # random: uniform, loguniform
    "imperfections.k_t_spread" = [0.0, 0.02]
    "faults.imu_corruption.rate" = [0.001, 0.004]           # every fault of that kind
    "disturbances.gust.force_n" = [[0.0, 0.01, 0.0], [0.0, 0.02, 0.0]]
    "sensor.gyro_noise_rad_s" = [0.001, 0.003]
    "battery.soc" = [0.6, 1.0]

Axis keys: `seed` and `duration_s` (the scenario's), `firmware.FIELD` (a scenario
`[firmware]` override, by FirmwareSettings field), `sensor.KEY`, `imperfections.KEY`,
`battery.soc`, `faults.KIND.KEY` and `disturbances.KIND.KEY` (set on every fault or
disturbance of that kind the scenario has; `scale` multiplies a disturbance's vector), and
`vehicle.SECTION.KEY` (the value of that vehicle-file entry). Each flight's values go into its
own scenario TOML (and vehicle TOML, when a vehicle axis is swept), which are checked as any
scenario or vehicle file is before anything flies: a bad value is one `SweepError` line naming
the spec, the axis and the flight.

A vehicle file's two fitted values are fitted again for each flight's file when it is loaded
(plant/calibration.py): delta* to the 16 g full-throttle thrust, and the battery's usable
capacity to the 8-minute hover at that file's own mass and constants. So a sweep of
`vehicle.rigid_body.m` flies vehicles that each hover 8 minutes at their mass, not the KayLion
carrying more; endurance against mass needs that fit held, which the vehicle file cannot yet
say.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

import plant
from firmware_model import FirmwareModelError
from firmware_model.settings import FirmwareSettings
from tools.scenario import ScenarioError, load_scenario, scenario_source
from tools.toml_write import dumps

__all__ = ["SweepError", "SweepSpec", "FlightSpec", "load_spec", "expand", "write_flight_files"]

MODES = ("grid", "random")
_TOP_KEYS = {"scenario", "mode", "samples", "sample_seed", "duration_s", "vehicle", "firmware",
             "ideal", "axes", "description"}
_GROUPS = ("firmware", "sensor", "imperfections", "battery", "faults", "disturbances", "vehicle")
_RANDOM_KINDS = ("uniform", "loguniform", "integers", "choice")
MAX_FLIGHTS = 100_000


class SweepError(Exception):
    """A sweep spec cannot be used; the message names the spec file, the key and the reason."""


@dataclass(frozen=True)
class SweepSpec:
    source: str
    scenario: str  # a built-in name or a resolved path
    mode: str
    samples: int
    sample_seed: int
    duration_s: float | None
    vehicle: str | None
    firmware: str | None
    ideal: bool
    axes: dict[str, Any]


@dataclass(frozen=True)
class FlightSpec:
    """One flight of a sweep: its index and the value of every axis."""

    index: int
    values: dict[str, Any]


def _fail(source: str, key: str, reason: str) -> SweepError:
    return SweepError(f"{source}: {key}: {reason}")


def _resolve(base: Path, value: str) -> str:
    p = Path(value)
    return str(p if p.is_absolute() else base / p)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec (module docstring)."""
    path = Path(path)
    src = str(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise SweepError(f"{src}: cannot read sweep spec: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise SweepError(f"{src}: not UTF-8 text: {err.reason}") from err
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{src}: malformed TOML: {err}") from err
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise _fail(src, unknown[0], f"unknown key (known: {', '.join(sorted(_TOP_KEYS))})")

    def get(key: str, kind: type | tuple[type, ...], default: Any) -> Any:
        value = doc.get(key, default)
        if value is not default and (isinstance(value, bool) and bool not in
                                     (kind if isinstance(kind, tuple) else (kind,))
                                     or not isinstance(value, kind)):
            raise _fail(src, key, f"expected {getattr(kind, '__name__', kind)}, got {value!r}")
        return value

    base = path.parent
    scenario = get("scenario", str, "hover")
    if scenario.endswith(".toml") or "/" in scenario:
        scenario = _resolve(base, scenario)
    mode = get("mode", str, "grid")
    if mode not in MODES:
        raise _fail(src, "mode", f"{mode!r} is not one of {', '.join(MODES)}")
    samples = get("samples", int, 0)
    if mode == "random" and not 1 <= samples <= MAX_FLIGHTS:
        raise _fail(src, "samples", f"random mode needs 1..{MAX_FLIGHTS} samples, got {samples}")
    duration = get("duration_s", (int, float), None)
    if duration is not None and not 0.01 <= duration <= 24 * 3600:
        raise _fail(src, "duration_s", f"must be 0.01..86400 s, got {duration}")
    vehicle = get("vehicle", str, None)
    firmware = get("firmware", str, None)
    axes = get("axes", dict, {})
    for key, value in axes.items():
        _check_axis(src, mode, key, value)
    spec = SweepSpec(src, scenario, mode, samples, get("sample_seed", int, 1),
                     None if duration is None else float(duration),
                     None if vehicle is None else _resolve(base, vehicle),
                     None if firmware is None else _resolve(base, firmware),
                     get("ideal", bool, False), dict(axes))
    try:
        load_scenario(spec.scenario)
    except ScenarioError as err:
        raise _fail(src, "scenario", str(err)) from None
    if spec.firmware is not None:
        try:
            FirmwareSettings.load(spec.firmware)
        except FirmwareModelError as err:
            raise _fail(src, "firmware", str(err)) from None
    if spec.vehicle is not None:
        try:
            plant.load_vehicle(spec.vehicle)
        except plant.PlantError as err:
            raise _fail(src, "vehicle", str(err)) from None
    return spec


def _check_axis(src: str, mode: str, key: str, value: Any) -> None:
    where = f"axes.{key}"
    parts = key.split(".")
    if key not in ("seed", "duration_s") and (parts[0] not in _GROUPS or len(parts) < 2):
        raise _fail(src, where, "unknown axis (seed, duration_s, or firmware.FIELD, "
                                "sensor.KEY, imperfections.KEY, battery.soc, faults.KIND.KEY, "
                                "disturbances.KIND.KEY, vehicle.SECTION.KEY)")
    if parts[0] in ("faults", "disturbances", "vehicle") and len(parts) != 3:
        raise _fail(src, where, f"a {parts[0]} axis is {parts[0]}.KIND.KEY")
    if isinstance(value, list):
        if not value:
            raise _fail(src, where, "needs at least one value")
        return
    if isinstance(value, dict) and mode == "random" and len(value) == 1:
        (kind, args), = value.items()
        if kind not in _RANDOM_KINDS:
            raise _fail(src, where, f"{kind!r} is not one of {', '.join(_RANDOM_KINDS)}")
        if kind == "choice":
            if not isinstance(args, list) or not args:
                raise _fail(src, where, "choice needs a list of values")
            return
        if (not isinstance(args, list) or len(args) != 2
                or not all(isinstance(a, int | float) and not isinstance(a, bool) for a in args)
                or not args[0] <= args[1]):
            raise _fail(src, where, f"{kind} needs [low, high] numbers, low <= high, got {args!r}")
        if kind == "loguniform" and args[0] <= 0:
            raise _fail(src, where, "loguniform needs low > 0")
        if kind == "integers" and not all(isinstance(a, int) for a in args):
            raise _fail(src, where, "integers needs integer bounds")
        return
    raise _fail(src, where, "expected a list of values" + (
        " or { uniform | loguniform | integers | choice = ... }" if mode == "random" else
        " (random draws need mode = \"random\")"))


def _draw(rng: np.random.Generator, axis: Any) -> Any:
    if isinstance(axis, list):
        return axis[int(rng.integers(len(axis)))]
    (kind, args), = axis.items()
    if kind == "choice":
        return args[int(rng.integers(len(args)))]
    if kind == "integers":
        return int(rng.integers(args[0], args[1] + 1))
    if kind == "uniform":
        return float(rng.uniform(args[0], args[1]))
    return float(math.exp(rng.uniform(math.log(args[0]), math.log(args[1]))))


def expand(spec: SweepSpec) -> list[FlightSpec]:
    """The flights: every combination of the axes (grid, in the spec's key order, the last
    axis fastest), or `samples` draws from the spec's own seeded generator (random)."""
    keys = list(spec.axes)
    if spec.mode == "grid":
        total = math.prod(len(spec.axes[k]) for k in keys)
        if total > MAX_FLIGHTS:
            raise _fail(spec.source, "axes", f"the grid has {total} flights (at most "
                                             f"{MAX_FLIGHTS})")
        combos = itertools.product(*(spec.axes[k] for k in keys))
        return [FlightSpec(i, dict(zip(keys, c, strict=True))) for i, c in enumerate(combos)]
    rng = np.random.default_rng(spec.sample_seed)
    return [FlightSpec(i, {k: _draw(rng, spec.axes[k]) for k in keys})
            for i in range(spec.samples)]


def _apply(doc: dict[str, Any], vehicle: dict[str, Any] | None, key: str, value: Any,
           fail) -> None:
    parts = key.split(".")
    group = parts[0]
    if key in ("seed", "duration_s"):
        doc[key] = value
    elif group in ("firmware", "sensor", "imperfections", "battery"):
        doc.setdefault(group, {})[parts[1]] = value
    elif group in ("faults", "disturbances"):
        kind, field = parts[1], parts[2]
        items = [t for t in doc.get(group, []) if t.get("kind") == kind]
        if not items:
            raise fail(f"the scenario has no {group[:-1]} of kind {kind!r}")
        for item in items:
            if group == "disturbances" and field == "scale":
                vec = "force_n" if kind == "gust" else "moment_nm"
                if not isinstance(value, int | float) or isinstance(value, bool):
                    raise fail(f"scale must be a number, got {value!r}")
                item[vec] = [float(v) * value for v in item[vec]]
            else:
                item[field] = value
    else:  # vehicle.SECTION.KEY
        section, name = parts[1], parts[2]
        assert vehicle is not None
        entry = vehicle.get(section, {}).get(name)
        if not isinstance(entry, dict):
            raise fail(f"the vehicle file has no [{section}] {name}")
        entry["value"] = value


def _vehicle_doc(path: str | None) -> dict[str, Any]:
    if path is None:
        text = resources.files("plant").joinpath("vehicles/kaylion.toml").read_text()
        return tomllib.loads(text)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise SweepError(f"{path}: cannot read the vehicle file: {err}") from err


def write_flight_files(spec: SweepSpec, flight: FlightSpec, folder: Path
                       ) -> tuple[Path, Path | None]:
    """The flight's scenario file (and vehicle file when a vehicle axis is swept) in `folder`,
    each checked as `kaylion fly` will read it; SweepError naming the axis at fault."""
    text, _source, default_name = scenario_source(spec.scenario)
    doc = tomllib.loads(text)
    doc.setdefault("name", default_name)
    if spec.duration_s is not None:
        doc["duration_s"] = spec.duration_s
    vehicle = copy.deepcopy(_vehicle_doc(spec.vehicle)) if any(
        k.startswith("vehicle.") for k in flight.values) else None
    for key, value in flight.values.items():
        def fail(reason: str, key: str = key) -> SweepError:
            return _fail(spec.source, f"axes.{key}", f"flight {flight.index}: {reason}")
        _apply(doc, vehicle, key, value, fail)
    folder.mkdir(parents=True, exist_ok=True)
    values = json.dumps(flight.values, sort_keys=True)
    scenario_path = folder / "scenario.toml"
    scenario_path.write_text(dumps(doc, f"flight {flight.index} of the sweep {spec.source}: "
                                        f"{values}"))
    vehicle_path = None
    if vehicle is not None:
        vehicle_path = folder / "vehicle.toml"
        vehicle_path.write_text(dumps(vehicle, f"vehicle of flight {flight.index} of the sweep "
                                               f"{spec.source}"))
    try:
        load_scenario(str(scenario_path))
        if vehicle_path is not None or spec.vehicle is not None:
            plant.load_vehicle(str(vehicle_path or spec.vehicle))
    except (ScenarioError, plant.PlantError) as err:
        raise SweepError(f"{spec.source}: flight {flight.index} ({values}): {err}") from None
    return scenario_path, vehicle_path
