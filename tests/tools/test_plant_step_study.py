"""The default plant step (5 ms) is as close to a fine-step reference as 1 ms is
(tools/plant_step_study.py; the README's "Plant step" figures)."""

import pytest

from tools.plant_step_study import main, study


@pytest.mark.slow
def test_default_step_is_as_close_to_5_khz_as_1_khz():
    rows = study("attitude_steps", [5000, 1000, 200], duration_s=12.0)
    fine, default = rows
    assert fine["rate_hz"] == 1000 and default["rate_hz"] == 200
    att_1k, att_200 = fine["attitude deg"][1], default["attitude deg"][1]
    assert att_200 < 0.5  # RMS attitude difference, deg
    assert att_200 < 1.5 * att_1k + 0.05
    assert default["height m"][0] < 0.01


def test_bad_rates_are_refused(capsys):
    assert main(["--rates", "1000"]) == 2
    assert main(["--rates", "1000", "333"]) == 2
    assert "--rates" in capsys.readouterr().out
