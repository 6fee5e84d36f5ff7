"""Emulated flights end to end: reproducibility, the default flight, faults, the CLI."""

import json

import numpy as np
import pytest

from firmware_model.checks import DISARMED
from protocols.logrecord import decode_card
from tests.tools.controller_checks import (
    check_attitude_steps,
    check_disturbance,
    check_failsafe,
    check_hover,
)
from tests.tools.flights import flown, flown_ideal
from tools.cli import main
from tools.outcome import find_crash, truth_array


def test_same_seed_same_bytes_other_seed_other_noise():
    a, _ = flown.__wrapped__("hover", 1)  # two real flights, not the cached one
    b, _ = flown.__wrapped__("hover", 1)
    c, _ = flown.__wrapped__("hover", 2)
    assert len(a.card[a.log_name]) > 100_000  # a whole flight's log, synced
    assert a.card == b.card and a.truth == b.truth
    assert a.truth != c.truth and a.card != c.card


def test_default_flight_takes_off_holds_attitude_and_lands():
    result, budget = flown("hover")
    tr = truth_array(result.truth, result.truth_columns)
    alt = -tr["z"]
    airborne = alt > 0.05
    assert alt.max() > 0.8  # climbed to the 1 m target
    assert airborne.sum() / 100 > 12  # seconds in the air
    # the hover holds attitude: tilt bounded but not zero, heading held, every PID output
    # working (tests/tools/controller_checks.py; the mutants of test_mutants.py fail it)
    check_hover(result)
    assert alt[-1] < 0.01 and find_crash(tr) is None  # back on the ground, intact
    assert result.firmware.checks.state == 0  # disarmed at the end
    assert budget["fits"] and budget["flight"]["crash"] is None
    # the ground station held it over the pad
    assert np.hypot(tr["x"], tr["y"])[-1] < 0.5


def test_the_default_flight_is_a_built_vehicle_and_ideal_is_the_chapters():
    result, budget = flown("hover")
    assert not budget["vehicle"]["ideal"]
    b = budget["vehicle"]["build"]
    assert len(set(b["k_t_factor"])) == 4 and len(set(b["esc_f_cpu_hz"])) == 4
    hover = budget["flight"]["hover"]
    assert min(hover["attitude_rms_deg"][:2]) > 0.05  # it wanders
    assert min(hover["effort_nonzero"]) > 0.5  # and the controller works all the time
    ideal, ideal_budget = flown_ideal("hover")
    assert ideal_budget["vehicle"]["ideal"]
    tr = truth_array(ideal.truth, ideal.truth_columns)
    assert np.abs(tr["phi"]).max() < 1e-9 and np.abs(tr["theta"]).max() < 1e-9
    assert tuple(ideal_budget["flight"]["hover"]["effort_nonzero"][:2]) == (0.0, 0.0)


def test_card_decodes_and_logged_attitude_matches_truth():
    result, _ = flown("hover")
    logs = sorted((n, d) for n, d in result.card.items() if n.startswith("LOG"))
    card = decode_card(logs)
    recs = [r for r in card.records if r.file == result.log_name]
    assert len(recs) > 3000
    tr = truth_array(result.truth, result.truth_columns)
    t_log = np.array([r.values[1] for r in recs]) / 1000.0
    roll_log = np.radians(np.array([r.values[2] for r in recs]) / 100.0)
    pitch_log = np.radians(np.array([r.values[3] for r in recs]) / 100.0)
    roll_true = np.interp(t_log, tr["t"], tr["phi"])
    pitch_true = np.interp(t_log, tr["t"], tr["theta"])
    # the VN-100 reports its own axes' attitude: the body's, turned by its mounting, and
    # tilted by its accelerometer bias (small angles near level)
    b = result.build
    g = 9.781
    roll_off = b.imu_mount_rad[0] - b.accel_bias_m_s2[1] / g
    pitch_off = b.imu_mount_rad[1] + b.accel_bias_m_s2[0] / g
    # VN-100 model noise 0.05 deg (1 sigma) and one loop of latency at < 1 deg/s of motion,
    # while it hovers (the take-off's lurch moves faster)
    hover = np.interp(t_log, tr["t"], -tr["z"]) > 0.5
    assert np.degrees(np.abs(roll_log - roll_true - roll_off))[hover].max() < 0.5
    assert np.degrees(np.abs(pitch_log - pitch_true - pitch_off))[hover].max() < 0.5


def test_attitude_steps_are_followed():
    result, _ = flown("attitude_steps")
    check_attitude_steps(result)


def test_a_disturbance_settles_and_is_damped():
    result, _ = flown("disturbance")
    check_disturbance(result)


def test_nothing_is_lost_between_firmware_and_card_but_what_openlog_counts():
    result, budget = flown("hover")
    ol = result.openlog.stats
    # the firmware logs to the end: at most the bytes in UDR and the shift register when the
    # power goes never reach OpenLog
    assert 0 <= result.firmware.usart.tx_bytes - ol.received <= 2
    dropped = (ol.dropped_ring_full + ol.dropped_wrong_baud + ol.dropped_not_logging)
    assert ol.recorded + dropped == ol.received
    assert len(result.card[result.log_name]) == ol.recorded - ol.lost_unsynced
    assert budget["openlog"]["recorded"] == ol.recorded


def test_a_hover_cut_off_in_the_air_keeps_its_log_but_the_last_half_second():
    # `kaylion fly --duration 20`: the power goes while it hovers, logging at 200 Hz. OpenLog
    # synced the file at an empty read every ~500 ms (OpenLog.ino HEAD 140fe56 appendFile,
    # lines 609 and 632), so the card keeps every record up to the last sync.
    result, budget = flown("hover", duration_s=20.0)
    fl, ol = budget["flight"], budget["openlog"]
    assert result.firmware.checks.state != DISARMED  # still flying when the power went
    sent = result.firmware.logger.records
    assert fl["log_records_on_card"] >= sent - 0.6 * 200 and fl["log_records_on_card"] > 3500
    assert 0 < ol["lost_unsynced"] < 0.6 * 200 * 42  # at most ~0.6 s of 42-byte records
    assert ol["syncs"] >= 35  # about two a second from 1 s on


def test_ppm_loss_engages_failsafe_and_recovers():
    result, budget = flown("ppm_loss")
    fl = budget["flight"]
    assert fl["records_failsafe"] > 100  # 3 s of loss at 200 Hz, less the 100 ms detection
    assert fl["records_ppm_lost"] >= fl["records_failsafe"]
    assert fl["crash"] is None
    assert budget["ppm_link"]["frames_suppressed"] > 100
    # failsafe reached and flown level, then the pilot has it back in the air
    check_failsafe(result, budget)


def test_imu_corruption_is_rejected_counted_and_survived():
    result, budget = flown("imu_corruption")
    link = budget["imu_link"]
    assert link["bytes_corrupted"] > 0 and link["bytes_dropped"] > 0
    assert budget["imu"]["crc_failures"] > 0
    assert budget["imu"]["crc_failures"] <= link["bytes_corrupted"] + link["bytes_dropped"] + 1
    assert budget["flight"]["crash"] is None
    # the hover (8-20 s, all of it under corruption) holds attitude through it
    check_hover(result)


def test_motor_failure_crashes_and_is_detected():
    result, budget = flown("motor_failure")
    crash = budget["flight"]["crash"]
    assert crash is not None and crash["t_s"] >= 12.0


def test_cli_writes_the_folder_and_a_second_flight_takes_the_next_log(tmp_path, capsys):
    out = tmp_path / "flight"
    assert main(["fly", "hover", "--out", str(out), "--duration", "8", "--no-progress"]) == 0
    first = capsys.readouterr().out
    assert "LOG00000.TXT" in first
    names = sorted(p.name for p in (out / "sd").iterdir())
    assert names == ["CONFIG.TXT", "LOG00000.TXT"]
    budget = json.loads((out / "budget.json").read_text())
    for key in ("loop", "uart", "sram_bytes", "fits", "openlog", "links", "flight"):
        assert key in budget
    header = (out / "truth.csv").read_text().splitlines()[0]
    assert header == ("t,x,y,z,u,v,w,phi,theta,psi,p,q,r,omega1,omega2,omega3,omega4,"
                      "vbat,ibat,soc")
    assert main(["fly", "hover", "--out", str(out), "--duration", "8", "--no-progress"]) == 0
    assert "LOG00001.TXT" in capsys.readouterr().out
    assert (out / "sd" / "LOG00001.TXT").stat().st_size > 0


@pytest.mark.parametrize("args, message", [
    (["fly", "no_such_scenario", "--out", "X"], "no built-in scenario"),
    (["fly", "missing.toml", "--out", "X"], "cannot read scenario"),
])
def test_cli_bad_scenario_is_one_line_exit_2(tmp_path, capsys, args, message):
    args = [str(tmp_path / a) if a in ("X", "missing.toml") else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_malformed_scenario_names_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = 5\n[[sticks]]\nchannel = "aileron"\nkind = "wobble"\n')
    assert main(["fly", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "sticks[0].kind" in err
