"""Vehicle file: chapter values, derived values, and one clear ParameterError per defect."""

import dataclasses
import math
import re
from importlib import resources

import pytest

from plant import ParameterError, load_vehicle
from plant.params import IMPERFECTIONS_SCHEMA, SCHEMA, parse_vehicle

DEFAULT_TEXT = resources.files("plant").joinpath("vehicles", "kaylion.toml").read_text("utf-8")


def test_chapter_values(params):
    assert params.rigid_body.mass_kg == 0.032
    assert params.rigid_body.arm_length_m == 0.058
    assert (params.rigid_body.jxx_kg_m2, params.rigid_body.jyy_kg_m2, params.rigid_body.jzz_kg_m2) == (
        3.0738e-5, 3.0849e-5, 5.9680e-5)
    assert params.environment.gravity_m_s2 == 9.781
    assert params.rotor.k_t == 3.334e-8 and params.rotor.k_q == 1.058e-10
    assert params.rotor.j_r_kg_m2 == 5.897e-8
    assert params.motor.k_m_rad_s_per_v == 803.9 and params.motor.t_m_s == 0.0821


def test_derived_speeds(params):
    # SEED_FACTS: hover 1,532 rad/s (14,630 rpm), 16 g at 2,167 rad/s, bandwidth 1.94 Hz
    assert params.hover_omega_rad_s == pytest.approx(1532, abs=0.5)
    assert params.hover_omega_rad_s * 60 / (2 * math.pi) == pytest.approx(14630, abs=5)
    assert params.full_throttle_omega_rad_s == pytest.approx(2167, abs=1)
    assert 1 / (2 * math.pi * params.motor.t_m_s) == pytest.approx(1.94, abs=0.005)


def test_every_entry_has_unit_and_source():
    import tomllib

    doc = tomllib.loads(DEFAULT_TEXT)
    for section, keys in {**SCHEMA, "imperfections": IMPERFECTIONS_SCHEMA}.items():
        for key, spec in keys.items():
            assert doc[section][key]["unit"] == spec.unit
            assert doc[section][key]["source"].strip()


def test_the_packaged_vehicle_has_its_imperfections_and_a_file_without_them_is_ideal(params):
    assert not params.imperfections.is_ideal
    assert params.imperfections.frame_first_mode == 971.92  # chapter 11.2
    section = DEFAULT_TEXT.index("\n[imperfections]\n")
    ideal = parse_vehicle(DEFAULT_TEXT[:section], "ideal.toml")
    assert ideal.imperfections.is_ideal
    assert dataclasses.replace(ideal, source=params.source,
                               imperfections=params.imperfections) == params


def _replace_line(key: str, new_line: str) -> str:
    lines = DEFAULT_TEXT.splitlines()
    hits = [i for i, line in enumerate(lines) if re.match(rf"{key}\s*=", line)]
    assert len(hits) == 1, key
    lines[hits[0]] = new_line
    return "\n".join(lines) + "\n"


def _write(tmp_path, text):
    path = tmp_path / "vehicle.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("key", "line", "reason"),
    [
        ("m", "", "missing key"),
        ("m", 'm = { value = "heavy", unit = "kg", source = "x" }', "expected a number"),
        ("m", "m = { value = true, unit = \"kg\", source = \"x\" }", "expected a number"),
        ("m", 'm = { value = -1.0, unit = "kg", source = "x" }', "out of range"),
        ("m", 'm = { value = 32.0, unit = "g", source = "x" }', "unit must be 'kg'"),
        ("k_t", 'k_t = { value = 3.334e-8, source = "x" }', "missing unit"),
        ("m", "m = 0.032", "expected a table"),
        ("g", 'g = { value = 98.1, unit = "m/s^2", source = "x" }', "out of range"),
        ("ocv_v", 'ocv_v = { value = [3.3, 4.2], unit = "V", source = "x" }', "entries"),
        ("cg_offset", 'cg_offset = { value = 0.5, unit = "m", source = "x" }', "out of range"),
        ("cg_offset", 'cg_offset = { value = 0.5, unit = "mm", source = "x" }',
         "unit must be 'm'"),
        ("k_m_spread", "", "missing key"),
        ("k_m_spread", 'k_m_spread = { value = "3 %", unit = "1", source = "x" }',
         "expected a number"),
        ("esc_clock_tolerance", 'esc_clock_tolerance = { value = 0.1, unit = "1" }',
         "missing source"),
    ],
)
def test_bad_entry_names_file_and_key(tmp_path, key, line, reason):
    path = _write(tmp_path, _replace_line(key, line))
    with pytest.raises(ParameterError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert str(path) in message
    assert key in message
    assert reason in message


def test_unknown_key(tmp_path):
    text = DEFAULT_TEXT.replace("[rigid_body]\n", '[rigid_body]\nmass = { value = 1.0, unit = "kg", source = "x" }\n')
    with pytest.raises(ParameterError, match=r"vehicle\.toml: \[rigid_body\] mass: unknown key"):
        load_vehicle(_write(tmp_path, text))


def test_malformed_toml(tmp_path):
    path = _write(tmp_path, DEFAULT_TEXT + "\n[broken\n")
    with pytest.raises(ParameterError, match=r"vehicle\.toml: malformed TOML"):
        load_vehicle(path)


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ParameterError, match=r"nope\.toml: cannot read vehicle file"):
        load_vehicle(path)


def test_unreachable_full_throttle_is_reported():
    # a motor gain too small for 16 g at 4.2 V cannot be fitted
    text = _replace_line("k_m", 'k_m = { value = 300.0, unit = "rad/s/V", source = "x" }')
    with pytest.raises(ParameterError, match=r"k_m"):
        parse_vehicle(text, "weak.toml")


def test_file_round_trip_equals_packaged(tmp_path, params):
    loaded = load_vehicle(_write(tmp_path, DEFAULT_TEXT))
    assert loaded.motor == params.motor and loaded.battery == params.battery
