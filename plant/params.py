"""Vehicle parameters: the TOML file format, its schema, and the frozen values the plant uses.

The default vehicle is `plant/vehicles/kaylion.toml` (package data), holding the chapter's values
(shared/SEED_FACTS.md, chapter eqs 11.18-11.27) and the marked estimates of WIRE_FORMATS s7.
Each entry is `key = { value = ..., unit = "...", source = "..." }`; the schema below gives every
key's type, unit and allowed range, and a file must match it exactly (no missing, no unknown keys).

Two values are derived when loading (plant/calibration.py), never typed into the file:
`MotorParams.delta_offset_v` (from the 16 g full-throttle thrust) and
`BatteryParams.usable_capacity_fraction` (from the 8-minute hover endurance). Both are fitted to
the nominal (chapter) vehicle; a drawn build's motors then differ from it.

The `[imperfections]` section (plant/imperfections.py: the spreads a batch of parts shows, each
entry in the same { value, unit, source } form; schema `plant.imperfections.SPEC_SCHEMA`) is
optional: a file without it describes the ideal, symmetric vehicle. When present, every key of
it must be there.

Reading a user-named file here is the one I/O this package does, by design of the issue: the
loader must name that file in its errors.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from plant.errors import ParameterError
from plant.imperfections import IDEAL_SPEC, SPEC_SCHEMA, ImperfectionSpec


@dataclass(frozen=True)
class Spec:
    """Schema of one key: kind is "float" or "float_list"; range is inclusive."""

    kind: str
    unit: str
    low: float
    high: float
    min_len: int = 0


# section -> key -> Spec. Ranges are physical plausibility bounds, wide enough for other micro
# quads, narrow enough to catch unit slips (grams for kilograms, rpm for rad/s).
SCHEMA: dict[str, dict[str, Spec]] = {
    "rigid_body": {
        "m": Spec("float", "kg", 1e-3, 10.0),
        "arm_length": Spec("float", "m", 1e-3, 2.0),
        "jxx": Spec("float", "kg m^2", 1e-9, 1.0),
        "jyy": Spec("float", "kg m^2", 1e-9, 1.0),
        "jzz": Spec("float", "kg m^2", 1e-9, 1.0),
    },
    "environment": {
        "g": Spec("float", "m/s^2", 9.7, 9.9),
    },
    "rotor": {
        "k_t": Spec("float", "N/(rad/s)^2", 1e-12, 1e-4),
        "k_q": Spec("float", "N m/(rad/s)^2", 1e-15, 1e-5),
        "j_r": Spec("float", "kg m^2", 1e-12, 1e-3),
    },
    "motor": {
        "k_m": Spec("float", "rad/s/V", 1.0, 1e5),
        "t_m": Spec("float", "s", 1e-4, 10.0),
        "kv": Spec("float", "rpm/V", 10.0, 1e5),
        "full_throttle_thrust": Spec("float", "g", 0.1, 1e4),
        "no_load_current": Spec("float", "A", 0.0, 100.0),
        "winding_resistance": Spec("float", "ohm", 0.0, 100.0),
    },
    "battery": {
        "capacity": Spec("float", "mAh", 1.0, 1e6),
        "ocv_soc": Spec("float_list", "1", 0.0, 1.0, min_len=2),
        "ocv_v": Spec("float_list", "V", 0.5, 5.0, min_len=2),
        "internal_resistance": Spec("float", "ohm", 0.0, 10.0),
        "cutoff_voltage": Spec("float", "V", 0.5, 5.0),
        "avionics_current": Spec("float", "A", 0.0, 100.0),
        "hover_endurance": Spec("float", "s", 1.0, 1e6),
    },
}


@dataclass(frozen=True)
class RigidBodyParams:
    """Mass and geometry: mass_kg (eq 11.18), arm_length_m (eq 11.19), inertia kg m^2 (eq 11.21)."""

    mass_kg: float
    arm_length_m: float
    jxx_kg_m2: float
    jyy_kg_m2: float
    jzz_kg_m2: float


@dataclass(frozen=True)
class EnvironmentParams:
    """Gravity (eq 11.20), m/s^2."""

    gravity_m_s2: float


@dataclass(frozen=True)
class RotorParams:
    """k_t in N/(rad/s)^2 (eq 11.23), k_q in N m/(rad/s)^2 (eq 11.24), j_r_kg_m2 (eq 11.22)."""

    k_t: float
    k_q: float
    j_r_kg_m2: float


@dataclass(frozen=True)
class MotorParams:
    """Eq 11.17 constants and the electrical estimates; delta_offset_v is derived when loading."""

    k_m_rad_s_per_v: float
    t_m_s: float
    kv_rpm_per_v: float
    full_throttle_thrust_g: float
    no_load_current_a: float
    winding_resistance_ohm: float
    delta_offset_v: float

    @property
    def k_t_nm_per_a(self) -> float:
        """Torque constant K_t = K_e (N m/A), from the kV rating."""
        return 60.0 / (2.0 * math.pi * self.kv_rpm_per_v)


@dataclass(frozen=True)
class BatteryParams:
    """1S LiPo; ocv_* ascending in SoC; usable_capacity_fraction is derived when loading."""

    capacity_mah: float
    ocv_soc: tuple[float, ...]
    ocv_v: tuple[float, ...]
    internal_resistance_ohm: float
    cutoff_v: float
    avionics_current_a: float
    hover_endurance_target_s: float
    usable_capacity_fraction: float


@dataclass(frozen=True)
class VehicleParams:
    """Everything the plant needs about one airframe; `source` names the file it came from."""

    source: str
    rigid_body: RigidBodyParams
    environment: EnvironmentParams
    rotor: RotorParams
    motor: MotorParams
    battery: BatteryParams
    imperfections: ImperfectionSpec = IDEAL_SPEC

    @property
    def hover_omega_rad_s(self) -> float:
        """Rotor speed (rad/s) at which 4 k_T Omega^2 = m g (eqs 11.10, 11.12)."""
        rb = self.rigid_body
        return math.sqrt(rb.mass_kg * self.environment.gravity_m_s2 / (4.0 * self.rotor.k_t))

    @property
    def full_throttle_omega_rad_s(self) -> float:
        """Rotor speed (rad/s) giving the bench's full-throttle thrust (grams-force, local g)."""
        thrust_n = self.motor.full_throttle_thrust_g * 1e-3 * self.environment.gravity_m_s2
        return math.sqrt(thrust_n / self.rotor.k_t)


DEFAULT_VEHICLE = "kaylion.toml"


def _check_entry(source: str, section: str, key: str, entry: Any, spec: Spec) -> Any:
    where = f"{source}: [{section}] {key}"
    if not isinstance(entry, dict):
        raise ParameterError(f"{where}: expected a table {{ value, unit, source }}, got {entry!r}")
    missing = [k for k in ("value", "unit", "source") if k not in entry]
    if missing:
        raise ParameterError(f"{where}: missing {', '.join(missing)}")
    extra = sorted(set(entry) - {"value", "unit", "source"})
    if extra:
        raise ParameterError(f"{where}: unknown field(s) {', '.join(extra)}")
    if not isinstance(entry["source"], str) or not entry["source"].strip():
        raise ParameterError(f"{where}: source must be a non-empty string")
    if entry["unit"] != spec.unit:
        raise ParameterError(f"{where}: unit must be {spec.unit!r}, got {entry['unit']!r}")
    value = entry["value"]
    values = value if spec.kind == "float_list" else [value]
    if spec.kind == "float_list":
        if not isinstance(value, list):
            raise ParameterError(f"{where}: expected a list of numbers, got {value!r}")
        if len(value) < spec.min_len:
            raise ParameterError(f"{where}: expected at least {spec.min_len} numbers")
    for v in values:
        # bool is an int in Python, but `true` is never a valid number in a parameter file.
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ParameterError(f"{where}: expected a number, got {v!r}")
        if not math.isfinite(v) or not spec.low <= v <= spec.high:
            raise ParameterError(
                f"{where}: {v!r} {spec.unit} is out of range [{spec.low:g}, {spec.high:g}]"
            )
    if spec.kind == "float_list":
        return tuple(float(v) for v in value)
    return float(value)


# The optional section, as Specs of the same form as SCHEMA's.
IMPERFECTIONS_SCHEMA: dict[str, Spec] = {
    key: Spec("float", unit, low, high) for key, (unit, low, high) in SPEC_SCHEMA.items()
}


def _imperfections(source: str, doc: dict[str, Any]) -> ImperfectionSpec:
    table = doc.get("imperfections")
    if table is None:
        return IDEAL_SPEC
    if not isinstance(table, dict):
        raise ParameterError(f"{source}: [imperfections]: expected a table")
    for key in sorted(set(table) - set(IMPERFECTIONS_SCHEMA)):
        raise ParameterError(f"{source}: [imperfections] {key}: unknown key")
    values = {}
    for key, spec in IMPERFECTIONS_SCHEMA.items():
        if key not in table:
            raise ParameterError(f"{source}: [imperfections] {key}: missing key")
        values[key] = _check_entry(source, "imperfections", key, table[key], spec)
    return ImperfectionSpec(**values)


def _validate(source: str, doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for section in sorted(set(doc) - set(SCHEMA) - {"imperfections"}):
        raise ParameterError(f"{source}: [{section}]: unknown section")
    for section, keys in SCHEMA.items():
        table = doc.get(section)
        if table is None:
            raise ParameterError(f"{source}: [{section}]: missing section")
        if not isinstance(table, dict):
            raise ParameterError(f"{source}: [{section}]: expected a table")
        for key in sorted(set(table) - set(keys)):
            raise ParameterError(f"{source}: [{section}] {key}: unknown key")
        out[section] = {}
        for key, spec in keys.items():
            if key not in table:
                raise ParameterError(f"{source}: [{section}] {key}: missing key")
            out[section][key] = _check_entry(source, section, key, table[key], spec)
    return out


def _cross_check(source: str, v: dict[str, dict[str, Any]]) -> None:
    bat = v["battery"]
    soc, ocv = bat["ocv_soc"], bat["ocv_v"]
    if len(soc) != len(ocv):
        raise ParameterError(
            f"{source}: [battery] ocv_v: has {len(ocv)} entries but ocv_soc has {len(soc)}"
        )
    if soc[0] != 0.0 or soc[-1] != 1.0 or any(b <= a for a, b in zip(soc, soc[1:], strict=False)):
        raise ParameterError(
            f"{source}: [battery] ocv_soc: must rise strictly from 0 to 1, got {list(soc)}"
        )
    if any(b < a for a, b in zip(ocv, ocv[1:], strict=False)):
        raise ParameterError(f"{source}: [battery] ocv_v: must not fall as SoC rises")
    if not ocv[0] < bat["cutoff_voltage"] < ocv[-1]:
        raise ParameterError(
            f"{source}: [battery] cutoff_voltage: must lie inside the OCV table "
            f"({ocv[0]} .. {ocv[-1]} V)"
        )


def parse_vehicle(text: str, source: str = "<string>") -> VehicleParams:
    """Validate the TOML `text` (named `source` in errors) and derive the calibrated values."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(f"{source}: malformed TOML: {err}") from err
    v = _validate(source, doc)
    _cross_check(source, v)
    imperfections = _imperfections(source, doc)
    rb, env, ro, mo, ba = (v[s] for s in ("rigid_body", "environment", "rotor", "motor", "battery"))
    params = VehicleParams(
        source=source,
        rigid_body=RigidBodyParams(rb["m"], rb["arm_length"], rb["jxx"], rb["jyy"], rb["jzz"]),
        environment=EnvironmentParams(env["g"]),
        rotor=RotorParams(ro["k_t"], ro["k_q"], ro["j_r"]),
        motor=MotorParams(
            k_m_rad_s_per_v=mo["k_m"],
            t_m_s=mo["t_m"],
            kv_rpm_per_v=mo["kv"],
            full_throttle_thrust_g=mo["full_throttle_thrust"],
            no_load_current_a=mo["no_load_current"],
            winding_resistance_ohm=mo["winding_resistance"],
            delta_offset_v=math.nan,
        ),
        battery=BatteryParams(
            capacity_mah=ba["capacity"],
            ocv_soc=ba["ocv_soc"],
            ocv_v=ba["ocv_v"],
            internal_resistance_ohm=ba["internal_resistance"],
            cutoff_v=ba["cutoff_voltage"],
            avionics_current_a=ba["avionics_current"],
            hover_endurance_target_s=ba["hover_endurance"],
            usable_capacity_fraction=math.nan,
        ),
        imperfections=imperfections,
    )
    # Imported here: calibration needs the dataclasses above.
    from plant import calibration

    try:
        offset = calibration.fit_delta_offset_v(params)
        params = dataclasses.replace(
            params, motor=dataclasses.replace(params.motor, delta_offset_v=offset)
        )
        fraction = calibration.fit_usable_capacity_fraction(params)
    except ParameterError as err:
        raise ParameterError(f"{source}: {err}") from err
    return dataclasses.replace(
        params, battery=dataclasses.replace(params.battery, usable_capacity_fraction=fraction)
    )


def ideal(params: VehicleParams) -> VehicleParams:
    """`params` with no imperfections (the chapter's symmetric vehicle)."""
    return dataclasses.replace(params, imperfections=IDEAL_SPEC)


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle file; None loads the packaged KayLion vehicle."""
    if path is None:
        ref = resources.files("plant").joinpath("vehicles", DEFAULT_VEHICLE)
        return parse_vehicle(ref.read_text(encoding="utf-8"), f"plant/vehicles/{DEFAULT_VEHICLE}")
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ParameterError(f"{source}: cannot read vehicle file: {reason}") from err
    return parse_vehicle(text, source)
