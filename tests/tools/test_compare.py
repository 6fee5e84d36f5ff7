"""kaylion compare and kaylion fly --replay-inputs: a flight compared with itself, or with its
inputs replayed on the same vehicle, is a perfect fit; replayed on a vehicle with other
parameters, the fit shows the difference; a chirp gives a frequency response and bandwidth."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_model.settings import FirmwareSettings
from tools.cli import main
from tools.zn import settings_text

SHORT = ["--duration", "12", "--no-progress"]
CHIRP = """
name = "chirp_short"
duration_s = 22.0
seed = 3
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 1.5
end_s = 3.0
value_us = 2000
[[sticks]]
channel = "elevator"
kind = "chirp"
start_s = 9.0
end_s = 21.0
centre_us = 1500
amplitude_us = 50
f0_hz = 0.3
f1_hz = 3.0
[pilot]
start_s = 3.5
end_s = 22.0
altitude_m = [[3.5, 0.0], [6.0, 1.0], [22.0, 1.0]]
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("flights") / "recorded"
    assert main(["fly", "--out", str(out), *SHORT]) == 0
    return out


def _report(capsys, *args: str) -> dict:
    capsys.readouterr()
    assert main(["compare", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _fits(report: dict) -> dict[str, dict]:
    return {c["channel"]: c for c in report["channels"]}


def test_a_flight_against_itself_is_perfect(recorded, capsys):
    fits = _fits(_report(capsys, str(recorded), str(recorded)))
    assert {"roll", "pitch", "yaw", "p", "q", "r", "u_roll"} <= set(fits)
    for f in fits.values():
        assert f["rms"] == 0.0
        assert f["vaf_pct"] == 100.0
        assert f["correlation"] in (None, pytest.approx(1.0))
        assert f["delay_s"] in (None, 0.0)


def test_replayed_inputs_fly_the_same_bytes(recorded, tmp_path, capsys):
    replay = tmp_path / "replay"
    assert main(["fly", "--replay-inputs", str(recorded), "--out", str(replay), *SHORT]) == 0
    assert (replay / "sd" / "LOG00000.TXT").read_bytes() == \
        (recorded / "sd" / "LOG00000.TXT").read_bytes()
    fits = _fits(_report(capsys, str(recorded / "sd"), str(replay)))
    assert all(f["rms"] == 0.0 for f in fits.values())


def test_altered_gains_show_the_difference(recorded, tmp_path, capsys):
    settings = FirmwareSettings.load().with_overrides(gains_roll=("4.00", "2.45", "0.51"))
    path = tmp_path / "hot_roll.toml"
    path.write_text(settings_text(settings, "roll Kp 4.00"))
    altered = tmp_path / "altered"
    assert main(["fly", "--replay-inputs", str(recorded), "--firmware", str(path),
                 "--out", str(altered), *SHORT]) == 0
    report = _report(capsys, str(recorded), str(altered), "--plot", str(tmp_path / "o.png"))
    fits = _fits(report)
    assert fits["u_roll"]["rms"] > 1.0  # mV: the roll PID works differently
    assert fits["u_roll"]["vaf_pct"] < 99.0
    assert fits["roll"]["rms"] > 0.0
    assert (tmp_path / "o.png").stat().st_size > 10_000
    # on the ground (arming, before the lift-off) the vehicle sits the same in both flights,
    # while the roll PID's P term already answers the same attitude error with its other Kp
    still = _fits(_report(capsys, str(recorded), str(altered), "--span", "0:3"))
    assert still["roll"]["rms"] == 0.0 and still["pitch"]["rms"] == 0.0
    assert still["u_roll"]["rms"] > 0.0 and still["u_pitch"]["rms"] == 0.0


def test_chirp_response_and_bandwidth(tmp_path, capsys):
    scenario = tmp_path / "chirp.toml"
    scenario.write_text(CHIRP)
    flown = tmp_path / "chirp"
    assert main(["fly", str(scenario), "--out", str(flown), "--no-progress"]) == 0
    report = _report(capsys, str(flown), str(flown), "--chirp", "ele",
                     "--bode", str(tmp_path / "bode.png"))
    chirp = report["chirp"]
    assert chirp["output"] == "pitch"
    assert 8.5 < chirp["window_s"][0] < 9.5 and 20.9 < chirp["window_s"][1] <= 21.1
    assert chirp["bandwidth_recorded_hz"] == chirp["bandwidth_simulated_hz"]
    # the elevator_chirp result (b) puts pitch's -3 dB at 0.8 Hz; this short, fast chirp too
    assert chirp["bandwidth_recorded_hz"] is not None and \
        0.5 < chirp["bandwidth_recorded_hz"] < 1.5
    assert chirp["recorded"] == chirp["simulated"]
    assert [round(r["f_hz"]) for r in chirp["recorded"]] == [0, 1, 2, 3]
    assert (tmp_path / "bode.png").exists()


def test_bad_input_is_one_line(recorded, tmp_path, capsys):
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "none"), str(recorded)]) == 2
    err = capsys.readouterr().err
    assert "none" in err and err.count("\n") == 1
    assert main(["compare", str(recorded), str(recorded), "--chirp", "foo"]) == 2
    assert "no 'foo' channel" in capsys.readouterr().err
    assert main(["compare", str(recorded), str(recorded), "--chirp", "ele", "--window",
                 "5:x"]) == 2
    assert "--window" in capsys.readouterr().err
    bad = tmp_path / "sticks.csv"
    bad.write_text("t,thr\n0.0,1000\n0.0225,abc\n")
    assert main(["fly", "--replay-inputs", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "line 3" in err and err.count("\n") == 1
