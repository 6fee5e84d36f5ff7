"""`kaylion plant trim` and `kaylion plant run` through tools.cli.main."""

import csv
import re

import pytest

from plant import ScheduleError
from plant.schedule import parse_duty_schedule
from plant.simulator import TRUTH_COLUMNS
from tools.cli import main


def test_trim(capsys):
    assert main(["plant", "trim"]) == 0
    out = capsys.readouterr().out
    omega = float(re.search(r"hover rotor speed: ([\d.]+) rad/s \((\d+) rpm\)", out).group(1))
    assert omega == pytest.approx(1532, abs=1)
    duty = float(re.search(r"hover duty \(full battery\): ([\d.]+)", out).group(1))
    assert 0.5 < duty < 0.95
    amps = float(re.search(r"loaded, ([\d.]+) A", out).group(1))
    assert 1.0 < amps < 3.0
    endurance = float(re.search(r"hover endurance .*: ([\d.]+) s", out).group(1))
    assert endurance == pytest.approx(480, rel=0.1)


def test_run_writes_truth(tmp_path):
    inputs = tmp_path / "in.csv"
    inputs.write_text("t_s,duty1,duty2,duty3,duty4\n0,0.95,0.95,0.95,0.95\n0.2,0.8,0.8,0.8,0.8\n0.5,0,0,0,0\n")
    out = tmp_path / "truth.csv"
    assert main(["plant", "run", str(inputs), "--out", str(out), "--rate", "50"]) == 0
    rows = list(csv.reader(out.open()))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    data = [[float(v) for v in r] for r in rows[1:]]
    assert len(data) == 26  # 0 .. 0.5 s at 50 Hz
    assert [r[0] for r in data] == pytest.approx([k * 0.02 for k in range(26)])
    z = [r[3] for r in data]
    assert min(z) < 0.0  # it took off at 0.95
    assert data[0][13] == 0.0 and data[5][13] > 500.0  # rotor 1 spun up
    assert data[-1][19] < 1.0  # charge used


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("t,duty1,duty2,duty3,duty4\n0,0,0,0,0\n", "row 1: header"),
        ("t_s,duty1,duty2,duty3,duty4\n0,0.5,abc,0,0\n", "row 2: duty2 is not a number"),
        ("t_s,duty1,duty2,duty3,duty4\n0,0,0,0,0\n0.5,0,0,0,0\n0.5,0,0,0,0\n", "row 4: t_s"),
        ("t_s,duty1,duty2,duty3,duty4\n0,0,0,0,1.2\n", "row 2: duty4 1.2 is outside 0..1"),
        ("t_s,duty1,duty2,duty3,duty4\n0,0,0,0\n", "row 2: expected 5 values"),
        ("", "empty file"),
    ],
)
def test_run_malformed_csv(tmp_path, capsys, text, fragment):
    inputs = tmp_path / "bad.csv"
    inputs.write_text(text)
    rc = main(["plant", "run", str(inputs), "--out", str(tmp_path / "t.csv")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1
    assert str(inputs) in err and fragment in err


def test_run_bad_vehicle(tmp_path, capsys):
    rc = main(["plant", "trim", "--vehicle", str(tmp_path / "none.toml")])
    assert rc == 2
    assert "none.toml" in capsys.readouterr().err


def test_schedule_hold():
    sched = parse_duty_schedule(["t_s,duty1,duty2,duty3,duty4", "0.1,0.5,0.5,0.5,0.5", "", "0.3,1,1,1,1"])
    assert sched.at(0.0) == (0.0, 0.0, 0.0, 0.0)
    assert sched.at(0.2) == (0.5, 0.5, 0.5, 0.5)
    assert sched.at(0.3) == (1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ScheduleError, match="no data rows"):
        parse_duty_schedule(["t_s,duty1,duty2,duty3,duty4"], "x.csv")
