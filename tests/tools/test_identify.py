"""kaylion identify: the fits recover the vehicle file's constants from noisy synthetic bench
data (tools/bench_synth.py: eqs 11.10, 11.11, 11.17 through plant/motor.py, with noise), within
stated tolerances, with confidence intervals that hold the truth; bad CSVs are one line."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import plant
from tools import bench_synth
from tools.cli import main
from tools.identify import MOTOR_COLUMNS, THRUST_COLUMNS, fit_motor, fit_thrust, read_bench_csv

PARAMS = plant.load_vehicle()


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    return bench_synth.write(tmp_path_factory.mktemp("bench"), seed=3)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_thrust_fit_recovers_k_t_and_k_q(seed):
    # 1 % proportional and 2 mN / 5 uN m absolute noise: the gradients within 2 %
    table = bench_synth.thrust_table(PARAMS, np.random.default_rng(seed))
    fit = fit_thrust(table[:, 0], table[:, 1], table[:, 2])
    for est, true in ((fit.k_t, PARAMS.rotor.k_t), (fit.k_q, PARAMS.rotor.k_q)):
        assert est.value == pytest.approx(true, rel=0.02)
        assert est.ci_low < true < est.ci_high
        assert est.ci_high - est.ci_low < 0.05 * true


def test_thrust_fit_is_the_line_through_the_origin():
    omega = np.array([1000.0, 1500.0, 2000.0])
    fit = fit_thrust(omega, 2e-8 * omega ** 2, 1e-10 * omega ** 2)
    assert fit.k_t.value == pytest.approx(2e-8, rel=1e-12)
    assert fit.thrust_residual_rms_n == pytest.approx(0.0, abs=1e-15)


def test_motor_fit_recovers_eq_11_17(bench):
    data = read_bench_csv(bench[1], MOTOR_COLUMNS)
    fit = fit_motor(data["t_s"], data["input"], data["omega_rad_s"])
    mo = PARAMS.motor
    # 10 rad/s of speed noise on 2,400 samples through four steps
    assert fit.k_m.value == pytest.approx(mo.k_m_rad_s_per_v, rel=0.005)
    assert fit.offset.value == pytest.approx(mo.delta_offset_v, abs=0.01)
    assert fit.t_m.value == pytest.approx(mo.t_m_s, rel=0.01)
    for est, true in ((fit.k_m, mo.k_m_rad_s_per_v), (fit.offset, mo.delta_offset_v),
                      (fit.t_m, mo.t_m_s)):
        assert est.ci_low < true < est.ci_high
    assert fit.residual_rms_rad_s == pytest.approx(bench_synth.SPEED_NOISE_RAD_S, rel=0.1)


def test_motor_fit_needs_two_driven_levels():
    t = np.arange(100) / 100
    from tools.identify import IdentifyError

    with pytest.raises(IdentifyError, match="two input levels"):
        fit_motor(t, np.full(100, 3.0), np.full(100, 1400.0))


def test_cli_json_and_toml_fragment(bench, tmp_path, capsys):
    frag = tmp_path / "rotor.toml"
    assert main(["identify", "thrust", str(bench[0]), "--json", "--toml", str(frag)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["k_T"] == pytest.approx(PARAMS.rotor.k_t, rel=0.03)
    assert set(out) >= {"k_T", "k_Q", "k_T_ci95", "k_Q_ci95"}
    doc = tomllib.loads(frag.read_text())
    assert doc["rotor"]["k_t"]["value"] == pytest.approx(out["k_T"], rel=1e-5)
    assert doc["rotor"]["k_t"]["unit"] == "N/(rad/s)^2"
    assert main(["identify", "motor", str(bench[1]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["K_m"] == pytest.approx(PARAMS.motor.k_m_rad_s_per_v, rel=0.005)
    assert {"K_m", "offset", "T_m"} <= set(out)


def test_fragment_flies_in_a_vehicle_file(bench, tmp_path):
    """The fragment's entries replace the vehicle file's and the file still loads."""
    from importlib import resources

    from tools.toml_write import dumps

    frag = tmp_path / "motor.toml"
    assert main(["identify", "motor", str(bench[1]), "--toml", str(frag)]) == 0
    vehicle = tomllib.loads(resources.files("plant").joinpath("vehicles/kaylion.toml")
                            .read_text())
    vehicle["motor"].update(tomllib.loads(frag.read_text())["motor"])
    path = tmp_path / "vehicle.toml"
    path.write_text(dumps(vehicle))
    loaded = plant.load_vehicle(str(path))
    assert loaded.motor.t_m_s == pytest.approx(PARAMS.motor.t_m_s, rel=0.01)


@pytest.mark.parametrize("kind,text,needle", [
    ("thrust", "omega_rad_s,thrust_N,torque_Nm\n1000,0.03,1e-4\n1500,x,2e-4\n", "line 3"),
    ("thrust", "omega_rad_s,thrust_N,torque_Nm\n1000,0.03\n", "line 2"),
    ("thrust", "omega_rad_s,thrust_N\n1000,0.03\n", "lacks column(s) torque_Nm"),
    ("thrust", "omega_rad_s,thrust_N,torque_Nm\n1000,0.03,1e-4\n1500,nan,1e-4\n2000,1,1\n",
     "line 3"),
    ("motor", "t_s,input,omega_rad_s\n0,2,100\n0.1,2,\n", "line 3"),
    ("motor", "", "empty file"),
])
def test_malformed_csv_is_one_line_naming_the_line(tmp_path, capsys, kind, text, needle):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    assert main(["identify", kind, str(path)]) == 2
    err = capsys.readouterr().err
    assert needle in err and str(path) in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_missing_file_is_one_line(tmp_path, capsys):
    assert main(["identify", "motor", str(tmp_path / "nope.csv")]) == 2
    err = capsys.readouterr().err
    assert "nope.csv" in err and err.count("\n") == 1


def test_thrust_columns_are_the_issue_s():
    assert THRUST_COLUMNS == ("omega_rad_s", "thrust_N", "torque_Nm")
