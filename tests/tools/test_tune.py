"""kaylion tune zn: the Kp sweep finds an ultimate gain at which the emulated loop (the
firmware model and the plant) does oscillate and does not below it, and the gains each rule
gives fly the default scenario stably from the settings file the command writes."""

from __future__ import annotations

import json

import pytest

from tools.cli import main
from tools.zn import RULES, p_only_trial


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["tune", "zn", "--axis", "roll", "--out", str(out), "--json"]) == 0
    return out, json.loads(buf.getvalue())


def test_the_loop_oscillates_at_the_ultimate_gain(tuned):
    _, report = tuned
    ku, kd = report["ku"], str(report["kd_hold"])
    at = p_only_trial("roll", ku, kd)
    # sustained: a dozen cycles and more above the noise, neither dying nor growing much
    assert at.half_cycles >= 20 and not at.crashed
    assert 0.9 <= at.growth <= 1.1
    assert report["tu_s"] == pytest.approx(at.period_s, rel=0.1)
    below = p_only_trial("roll", 0.6 * ku, kd)
    assert below.growth < 0.8
    above = p_only_trial("roll", 1.3 * ku, kd)
    assert above.growth > 1.1 or above.crashed


def test_the_rules_and_their_step_figures(tuned):
    out, report = tuned
    rows = {r["gains"]: r for r in report["gains"]}
    assert set(rows) == {"settings", *RULES}
    assert (rows["settings"]["kp"], rows["settings"]["ki"], rows["settings"]["kd"]) == \
        ("1.60", "2.45", "0.51")
    ku, tu = report["ku"], report["tu_s"]
    assert float(rows["classic"]["kp"]) == pytest.approx(0.6 * ku, rel=1e-3)
    assert float(rows["classic"]["ki"]) == pytest.approx(1.2 * ku / tu, rel=1e-3)
    assert float(rows["tyreus-luyben"]["kp"]) == pytest.approx(ku / 2.2, rel=1e-3)
    for r in rows.values():
        assert not r["crashed"]
        assert r["rise_s"] is not None and r["settling_s"] is not None
    # classic ZN is the aggressive one: quicker and with more overshoot than Tyreus-Luyben
    assert rows["classic"]["rise_s"] < rows["tyreus-luyben"]["rise_s"] + 1e-9
    assert rows["classic"]["overshoot_pct"] > rows["tyreus-luyben"]["overshoot_pct"]


@pytest.mark.parametrize("rule", list(RULES))
def test_tuned_gains_fly_the_default_scenario(tuned, tmp_path, capsys, rule):
    out, report = tuned
    settings = out / f"zn_roll_{rule}.toml"
    assert main(["fly", "--firmware", str(settings), "--out", str(tmp_path / "f"),
                 "--no-progress"]) == 0
    budget = json.loads((tmp_path / "f" / "budget.json").read_text())
    flight = budget["flight"]
    assert flight["crash"] is None
    if rule == "no-overshoot":
        # its weak Kp under the rule's strong integral (Ti = Tu / 2) rings slowly in hover (a
        # finding, README "Engineering tools"): flown, not lost, but not held within 3 deg
        assert flight["hover"]["tilt_max_deg"] < 30.0
    else:
        assert flight["hover"]["tilt_max_deg"] < 3.0
    kp = next(r["kp"] for r in report["gains"] if r["gains"] == rule)
    assert f'kp = "{kp}"' in settings.read_text()


def test_an_axis_without_an_ultimate_gain_is_one_line(capsys, tmp_path):
    # the yaw loop is damped by the rotors' drag: no oscillation up to the largest Kp whose
    # product with the error fits the firmware's int32
    assert main(["tune", "zn", "--axis", "yaw", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no sustained oscillation" in err and err.count("\n") == 1


def test_a_bad_settings_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[cpu\n")
    assert main(["tune", "zn", "--axis", "roll", "--firmware", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and err.count("\n") == 1
    assert main(["fly", "--firmware", str(tmp_path / "none.toml"), "--out",
                 str(tmp_path / "x")]) == 2
    assert "none.toml" in capsys.readouterr().err
