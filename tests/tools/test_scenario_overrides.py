"""A scenario's [firmware] and [sensor] overrides are checked when the file is parsed: a bad one
gets one line naming the scenario file, the table and key, and the reason (never the packaged
firmware settings file, never Python's own message)."""

import dataclasses

import pytest

from plant.sensors import Vn100Config
from tests.tools.test_bad_input import SHORT, one_line_error
from tools.scenario import SENSOR_KEYS, ScenarioError, load_scenario, parse_scenario

SCENARIO_CASES = [
    ('[firmware]\nbaud = "fast"', "firmware.baud: must be an integer, got 'fast'"),
    ("[firmware]\nbaud = 9600.0", "firmware.baud: must be an integer, got 9600.0"),
    ("[firmware]\nnosuch = 1", "firmware.nosuch: unknown key (known: arm_hold_ms, "),
    ('[firmware]\norigin = "x"', "firmware.origin: unknown key"),
    ("[firmware]\nuart.baud = 9600", "firmware.uart: unknown key"),
    ("[firmware]\nppm_channels = 6",
     "firmware.ppm_channels: channel_map names 7 channels but ppm_channels is 6"),
    ("[firmware]\nf_cpu_hz = 8000001",
     "firmware.f_cpu_hz: f_cpu_hz 8000001 is not a multiple of timer1_prescaler 8"),
    ('[firmware]\ngains_roll = ["1e9", "0", "0"]', "firmware.gains_roll: gains must be decimal"),
    ("[firmware]\nf_cpu_hz = 100000",
     "firmware.f_cpu_hz: the firmware cannot run with it: usart: baud 115200"),
    ("[firmware]\nimu_fields = 0", "firmware.imu_fields: the firmware cannot run with it"),
    ("[firmware]\nbaud = 2000000", "firmware.baud: the OpenLog takes 300..1000000 baud"),
    ('[firmware]\nppm_channels = 8\nchannel_map = ["thr", "ail", "ele", "rud", "aux1", "aux2", '
     '"aux3", "aux4"]', "firmware.channel_map: 'aux4' is not a channel"),
    ("[firmware]\nimu_rate_hz = 150", "firmware.imu_rate_hz: the VN-100 outputs 800 Hz / an "
     "integer divisor in 4..20 (40-200 Hz), got 150"),
    ("[sensor]\nnoise = 3", "sensor.noise: unknown key (known: accel_bias_m_s2, "),
    ("[sensor]\nrate_hz = 150", "sensor.rate_hz: the VN-100 outputs 800 Hz"),
    ("[sensor]\nrate_hz = true", "sensor.rate_hz: expected float, got bool True"),
    ('[sensor]\nattitude_noise_deg = "x"', "sensor.attitude_noise_deg: expected float"),
    ("[sensor]\ngyro_noise_rad_s = -1", "sensor.gyro_noise_rad_s: -1.0 is outside 0.0..10.0"),
    ("[sensor]\ngyro_noise_rad_s = 1e300", "sensor.gyro_noise_rad_s: 1e+300 is outside"),
    ("[sensor]\ntemperature_c = nan", "sensor.temperature_c: must be finite"),
    ("[sensor]\nlatency_ns = -1", "sensor.latency_ns: -1 is outside 0..1000000000"),
    ("[sensor]\nlatency_ns = 1.5", "sensor.latency_ns: expected int, got float 1.5"),
    ("[sensor]\ngyro_bias_rad_s = [1, 2]", "sensor.gyro_bias_rad_s: expected 3 finite numbers"),
    ("[sensor]\naccel_bias_m_s2 = [1e300, 0, 0]", "sensor.accel_bias_m_s2: each component"),
    ('[sensor]\nground_altitude_m = "high"', "sensor.ground_altitude_m: expected float"),
    ("[sensor]\nground_pressure_kpa = 0", "sensor.ground_pressure_kpa: 0.0 is outside"),
    ("[sensor]\nimu_filter_window = 0", "sensor.imu_filter_window: 0 is outside 1..64"),
    ("[firmware]\nroll_sign = 2", "firmware.roll_sign: must be one of [1, -1], got 2"),
    ("[firmware]\nyaw_sign = true", "firmware.yaw_sign: must be one of [1, -1], got True"),
    ("[imperfections]\ncg_offset = -0.001",
     "imperfections.cg_offset: -0.001 m is out of range [0, 0.01]"),
    ('[imperfections]\nk_t_spread = "big"', "imperfections.k_t_spread: expected a number"),
    ("[imperfections]\nk_t_spread = true", "imperfections.k_t_spread: expected a number"),
    ("[imperfections]\nimu_misalignment = 45", "imperfections.imu_misalignment: 45 deg is out"),
    ("[imperfections]\nesc_clock_tolerance = nan", "imperfections.esc_clock_tolerance: nan"),
    ("[imperfections]\nspread = 0.1", "imperfections.spread: unknown key (known: ideal, "),
    ('[imperfections]\nideal = "yes"', "imperfections.ideal: expected bool, got str"),
    ("imperfections = 3", "imperfections: expected dict, got int 3"),
    ("[pilot]\naltitude_m = [[0, 1]]\nposition_hold = 1",
     "pilot.position_hold: expected bool, got int 1"),
    ("[pilot]\naltitude_m = [[0, 1]]\nposition_limit_us = 900",
     "pilot.position_limit_us: 900.0 is outside 0.0..500.0"),
]


@pytest.mark.parametrize(("table", "reason"), SCENARIO_CASES,
                         ids=[c[0].replace("\n", " ")[:48] for c in SCENARIO_CASES])
def test_scenario_override_names_scenario_file_and_key(tmp_path, capsys, table, reason):
    path = tmp_path / "s.toml"
    path.write_text(f"duration_s = {SHORT}\n{table}\n")
    one_line_error(capsys, ["fly", path, "--out", tmp_path / "o", "--no-progress"],
                   f"{path}: {reason}", absent=("kaylion_firmware.toml", "Vn100Config"))
    with pytest.raises(ScenarioError):  # at parse time, before any flight is built
        load_scenario(str(path))


def test_good_overrides_parse_as_written():
    text = ('duration_s = 1.0\n[firmware]\nbaud = 125000\nppm_channels = 4\n'
            'channel_map = ["thr", "ail", "ele", "rud"]\nimu_rate_hz = 50\n'
            '[sensor]\ngyro_noise_rad_s = 2e-3\ngyro_bias_rad_s = [0.01, 0, 0]\n'
            'latency_ns = 1000000\n')
    sc = parse_scenario(text, "x.toml")
    assert sc.firmware == {"baud": 125000, "ppm_channels": 4,
                           "channel_map": ["thr", "ail", "ele", "rud"], "imu_rate_hz": 50}
    assert sc.sensor == {"gyro_noise_rad_s": 2e-3, "gyro_bias_rad_s": [0.01, 0, 0],
                         "latency_ns": 1000000}
    assert parse_scenario("duration_s = 1.0\n[sensor]\nrate_hz = 100\n").sensor == {"rate_hz": 100}


def test_sensor_keys_are_vn100config_fields():
    assert set(SENSOR_KEYS) == {f.name for f in dataclasses.fields(Vn100Config) if f.init}


def test_imperfection_overrides_reach_the_build_and_ideal_turns_them_off():
    from plant import load_vehicle
    from tools.flight import vehicle_build

    params = load_vehicle()
    text = "duration_s = 1.0\n[imperfections]\ncg_offset = 0.002\nk_t_spread = 0\n"
    sc = parse_scenario(text, "x.toml")
    assert sc.imperfections == {"cg_offset": 0.002, "k_t_spread": 0.0}
    build = vehicle_build(sc, params, 1)
    assert build.k_t == (1.0, 1.0, 1.0, 1.0) and len(set(build.k_m)) == 4
    assert max(abs(v) for v in build.cg_offset_m) > 0.0
    default = vehicle_build(parse_scenario("duration_s = 1.0\n"), params, 1)
    # the same draws, scaled by the new spread (one spread moves no other draw)
    assert build.cg_offset_m == pytest.approx(tuple(4 * v for v in default.cg_offset_m))
    ideal = parse_scenario("duration_s = 1.0\n[imperfections]\nideal = true\n")
    assert vehicle_build(ideal, params, 1).is_ideal
    assert vehicle_build(sc, params, 1, ideal=True).is_ideal
