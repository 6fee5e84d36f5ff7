"""The whole flight firmware in C, built with avr-gcc and flown on simavr, against the model.

One short flight with faults (tests/data/conformance_faults.toml: IMU corruption, a PPM loss,
an IMU loss) is recorded from the model and replayed into the model and the binary
(tools/avr/flight_conformance.py); the long one is `python -m tools.avr.flight_conformance`
with its figures in the README. Then `hover` and `attitude_steps` flown closed loop by the
binary against the model's flights (`python -m tools.avr.flight_conformance --closed-loop`).
"""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from firmware_model.flight_firmware import TASKS, FlightFirmware
from firmware_model.settings import FirmwareSettings
from tests.conformance.avr_required import require_avr_tools
from tools.avr.firmware import build_esc, build_flight, settings_header
from tools.avr.flight_conformance import (
    CLOSED_LOOP,
    CLOSED_LOOP_TOLERANCE,
    CYCLE_TOLERANCE,
    Comparison,
    compare,
    flight_figures,
    record_flight,
    replay,
    truth_difference,
    with_pacing,
)
from tools.scenario import load_scenario

require_avr_tools()

pytestmark = pytest.mark.avr

SCENARIO = Path(__file__).resolve().parents[1] / "data" / "conformance_faults.toml"


@pytest.fixture(scope="module", params=["imu", "timer"])
def flown(request: pytest.FixtureRequest,
          avr_build_dir: Path) -> tuple[Comparison, object, object, FirmwareSettings]:
    """The flight replayed with each pacing: a tick per IMU packet, or TIMER1_COMPA's (whose
    IMU task parses on while bytes come, and whose PPM poll follows that parse)."""
    from tools.avr.board import simavr_flight_cpu

    windows, settings = record_flight(with_pacing(load_scenario(str(SCENARIO)), request.param))
    assert settings.pacing == request.param
    model = replay(FlightFirmware(settings), windows)
    cpu = simavr_flight_cpu(settings, avr_build_dir)
    binary = replay(cpu, windows)
    names = tuple(f.name for f in FlightFirmware(settings).logger.layout)
    c = compare(model, binary, names, windows[-1].t_end_ns / 1e9, settings=settings)
    return c, model, binary, settings


def test_the_firmware_builds_and_fits(avr_build_dir: Path) -> None:
    flight = build_flight(FirmwareSettings.load(), avr_build_dir)
    esc = build_esc(avr_build_dir)
    assert 4000 < flight.flash_bytes <= 32 * 1024 and flight.sram_static_bytes <= 1024
    assert esc.flash_bytes <= 1024 and esc.sram_static_bytes <= 16  # the ESC model says 10
    for image in (flight, esc):
        records = image.hex.read_text().split()
        assert records[-1] == ":00000001FF"  # Intel HEX end-of-file
        for rec in records:  # every record's checksum
            raw = bytes.fromhex(rec[1:])
            assert sum(raw) & 0xFF == 0, rec


def test_the_header_is_the_models_folding() -> None:
    from firmware_model.pid import gains_from_decimal

    s = FirmwareSettings.load()
    h = settings_header(s)
    g = gains_from_decimal(*s.gains("yaw"), loop_hz=s.loop_hz, scale=s.output_scale("yaw"))
    assert f"#define KL_PID_YAW_KP_Q16 {g.kp_q16}L" in h
    changed = settings_header(s.with_overrides(gains_yaw=("5.00", "0.75", "0.10")))
    assert changed != h and f"#define KL_PID_YAW_KP_Q16 {g.kp_q16}L" not in changed


def test_a_new_settings_key_reaches_the_c(monkeypatch: pytest.MonkeyPatch) -> None:
    """A key the TOML gains (issue 15's control.roll_sign) is emitted as it stands."""
    import tools.avr.firmware as fw

    s = FirmwareSettings.load()

    class WithSign:
        def __getattr__(self, name: str):
            return -1 if name == "roll_sign" else getattr(s, name)

    schema = (*fw.SETTINGS_SCHEMA, ("control", "roll_sign", "roll_sign", None))
    monkeypatch.setattr(fw, "SETTINGS_SCHEMA", schema)
    assert "#define KL_CFG_CONTROL_ROLL_SIGN -1" in fw.settings_header(WithSign())  # type: ignore[arg-type]


def test_the_tx_streams_are_byte_identical(flown: tuple) -> None:
    c, _, _, s = flown
    assert c.unexplained == [], c.unexplained
    assert min(c.tx_bytes) > 40_000 and abs(c.tx_bytes[0] - c.tx_bytes[1]) <= 2
    # the same bytes, but for a t_ms either side of a millisecond now and then, and with the
    # timer's pacing the PPM loss judged a tick apart at its limit (both explained)
    assert len({d[0] for d in c.record_differences}) <= 3, c.explained
    if s.pacing == "imu":
        assert c.tx_identical_to_end and not c.losses_a_tick_apart
    else:
        assert len(c.losses_a_tick_apart) <= 1
        assert all(d[1] == "t_ms" or d[0] in c.losses_a_tick_apart for d in c.record_differences)


def test_the_motor_commands_are_identical(flown: tuple) -> None:
    c, model, binary, _ = flown
    for ha, hb in zip(model.motor_history, binary.motor_history, strict=True):
        if not c.losses_a_tick_apart:
            assert [v for _, v in ha] == [v for _, v in hb]
        assert len(ha) > 100  # the flight commanded the motors
    assert not any("motor" in d for d in c.unexplained)


def test_each_ticks_cycles_agree(flown: tuple) -> None:
    c = flown[0]
    rel = c.tick_rel
    assert len(rel) > 1000
    assert statistics.median(abs(r) for r in rel) < 0.01
    assert c.within_tolerance >= 0.97, c.within_tolerance
    # what a tick gains the next loses: the bytes of a resync counted a tick apart
    m_sum = sum(c.task_means[t][0] for t in TASKS)
    b_sum = sum(c.task_means[t][1] for t in TASKS)
    assert abs(b_sum - m_sum) / m_sum < 0.01
    for task in ("ppm", "control", "pwm", "log"):
        within = sum(1 for r in c.task_rel[task] if abs(r) <= CYCLE_TOLERANCE)
        # a loss judged a tick apart: that tick's and the next one's PPM task differ
        assert within >= len(c.task_rel[task]) - 2 * len(c.losses_a_tick_apart), task


def test_the_faults_drive_both_into_the_same_state_at_the_same_record(flown: tuple) -> None:
    """The PPM loss puts both in failsafe, the IMU corruption both in IMU loss (disarmed), at
    the same log record; the parsers counted the same corrupt packets."""
    c, model, binary, _ = flown
    for flag in ("armed", "failsafe", "ppm_lost", "imu_lost"):
        m, b = c.first_records[flag]
        if flag in ("failsafe", "ppm_lost") and min(m, b) in c.losses_a_tick_apart:
            assert abs(m - b) == 1, (flag, m, b)
        else:
            assert m is not None and m == b, (flag, m, b)
    assert c.first_records["failsafe"][0] < c.first_records["imu_lost"][0]
    for k, (m, b) in c.counters.items():
        if k == "imu_bytes_skipped":  # one byte the boot's end keeps or drops (README)
            assert abs(m - b) <= 1, (k, m, b)
        else:
            assert m == b, (k, m, b)
    assert c.counters["imu_crc_failures"][0] > 20
    assert c.counters["state"][0] == 0  # disarmed by the IMU loss, not re-armed


def test_each_isr_costs_the_binary_what_the_model_charges(flown: tuple) -> None:
    """The binary's profile split by vector adds up to the runner's own ISR count; each vector
    ran as often in both (the watchdog's TIMER1_COMPB within 2 runs); the model's cycles are
    within 2 % of the binary's, and the Timer1 compares' (measured by tools/avr/isr_costs.py)
    the same to the cycle a run."""
    from tools.avr.isr_costs import costs

    _, model, binary, s = flown
    vec = binary.extra["vector_cycles"]
    assert sum(cycles for _, cycles in vec.values()) == binary.extra["isr_cycles"] > 0
    per_vector = {c.name: c for c in costs(model.extra["isr_stats"], vec)}
    for name, c in per_vector.items():
        if name == "TIMER1_COMPB":
            # the IMU watchdog: a lost packet puts the next tick on its deadline, where the
            # tick's re-arm (fw_watchdog_arm cycles after its clock read) races the match
            assert s.pacing == "imu" and abs(c.model_runs - c.binary_entries) <= 2, c
            assert c.model_mean == c.binary_mean and c.binary_entries > 30
            continue
        assert c.model_runs == c.binary_entries > 0, name
        assert abs(c.binary_cycles - c.model_cycles) / c.model_cycles < 0.02, name
    if s.pacing == "timer":
        compa = per_vector["TIMER1_COMPA"]
        assert compa.model_cycles == compa.binary_cycles


def test_the_tx_line_runs_back_to_back(flown: tuple) -> None:
    """Within a record the binary's bytes leave one frame apart (the double-buffered UDR0)."""
    _, _, binary, s = flown
    from firmware_model.usart import usart_setting_for

    byte_ns = usart_setting_for(s.f_cpu_hz, s.baud).byte_ns()
    gaps = [b - a for a, b in zip(binary.tx_times, binary.tx_times[1:], strict=False)]
    assert statistics.median(gaps) == byte_ns
    assert min(gaps) == byte_ns


def test_the_binary_flies_hover_and_its_card_decodes(tmp_path: Path) -> None:
    """Closed loop: `kaylion fly hover --board simavr` climbs to 1 m and holds, as the model;
    its card decodes with `kaylion log decode`."""
    from tools.cli import main

    seconds = CLOSED_LOOP["hover"]
    out = tmp_path / "sim"
    assert main(["fly", "hover", "--board", "simavr", "--duration", str(seconds), "--out",
                 str(out), "--no-progress"]) == 0
    assert main(["log", "decode", str(out / "sd"), "--csv", str(tmp_path / "log.csv")]) == 0
    rows = (tmp_path / "log.csv").read_text().splitlines()
    assert len(rows) > 190 * (seconds - 2)  # a record per tick from 1 s on, less the card's tail
    binary = _truth(out / "truth.csv")
    f = flight_figures(binary)
    assert f["peak_m"] > 0.95 and abs(f["final_m"] - 1.0) < 0.05  # climbed, settled at 1 m
    assert f["final_tilt_deg"] < 3.0  # and holds the attitude level (the built vehicle rocks
    # as it lifts off, the model's as much: the tolerances below)
    _within_tolerance(truth_difference(_model_truth("hover", seconds), binary))


def test_the_binary_flies_attitude_steps_as_the_model(tmp_path: Path) -> None:
    """Closed loop: the 6 deg roll and pitch steps of `attitude_steps`, flown by the binary,
    follow the model's flight within the tolerances the README states."""
    from tools.cli import main

    seconds = CLOSED_LOOP["attitude_steps"]
    out = tmp_path / "sim"
    assert main(["fly", "attitude_steps", "--board", "simavr", "--duration", str(seconds),
                 "--out", str(out), "--no-progress"]) == 0
    binary = _truth(out / "truth.csv")
    model = _model_truth("attitude_steps", seconds)
    fb, fm = flight_figures(binary), flight_figures(model)
    assert 4.5 < abs(fb["roll_step_deg"]) < 7.5 and 4.5 < abs(fb["pitch_step_deg"]) < 7.5
    assert abs(fb["roll_step_deg"] - fm["roll_step_deg"]) < 0.3
    assert abs(fb["pitch_step_deg"] - fm["pitch_step_deg"]) < 0.3
    _within_tolerance(truth_difference(model, binary))


def _within_tolerance(diff: dict[str, float]) -> None:
    for k, tol in CLOSED_LOOP_TOLERANCE.items():
        assert diff[k] < tol, (k, diff)


def _truth(path: Path):
    import numpy as np

    raw = np.genfromtxt(path, delimiter=",", names=True)
    return {k: raw[k] for k in raw.dtype.names}


def _model_truth(name: str, seconds: float):
    from tools.flight import Flight
    from tools.outcome import truth_array

    m = Flight(load_scenario(name), duration_s=seconds).run()
    return truth_array(m.truth, m.truth_columns)
