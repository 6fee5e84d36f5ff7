"""kaylion sweep: a small sweep gives the same table on 1 worker, on 2 and on a Dask
LocalCluster given by its address, and a row flown alone with `kaylion fly` gives the card
bytes the sweep recorded; the spec's axes expand and bad specs are one line."""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

import pytest

from tools.cli import main
from tools.sweep_run import card_digest
from tools.sweep_spec import expand, load_spec, write_flight_files

SPEC = """
scenario = "gust"
duration_s = 16.0
[axes]
seed = [3, 4]
"disturbances.gust.scale" = [0.5, 2.0]
"""


def _table(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:  # the command names the sweep's own folder
        r["command"] = r["command"].replace(str(out), "OUT")
    return rows


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "gusts.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def one_worker(spec, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep1")
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    return out


def test_table_has_a_row_per_flight(one_worker):
    rows = _table(one_worker)
    assert len(rows) == 4
    assert [r["index"] for r in rows] == ["0", "1", "2", "3"]
    assert [(r["axis:seed"], r["axis:disturbances.gust.scale"]) for r in rows] == [
        ("3", "0.5"), ("3", "2.0"), ("4", "0.5"), ("4", "2.0")]
    for r in rows:
        assert r["crash"] == "False"
        assert float(r["max_tilt_deg"]) > 0.0 and r["overruns"] == "0"
        assert 0.0 < float(r["budget_margin_pct"]) < 100.0
        assert float(r["height_error_m"]) < 0.5
    # the gust (10-12 s) four times as strong: seed 3's build settles from the weak one
    # within 4 s, not from the strong one (seed 4's from neither); every flight's card differs
    assert float(rows[0]["settle_s"]) < 4.0 and rows[1]["settle_s"] == ""
    assert len({r["card_sha256"] for r in rows}) == 4
    import pyarrow.parquet as pq

    table = pq.read_table(one_worker / "results.parquet").to_pylist()
    assert [t["card_sha256"] for t in table] == [r["card_sha256"] for r in rows]
    assert list((one_worker).glob("summary_*.png"))


def test_two_workers_and_a_local_cluster_give_the_same_table(spec, one_worker, tmp_path):
    from distributed import LocalCluster

    two = tmp_path / "two"
    assert main(["sweep", str(spec), "--out", str(two), "--workers", "2", "--no-progress",
                 "--no-plots"]) == 0
    assert _table(two) == _table(one_worker)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        dask = tmp_path / "dask"
        assert main(["sweep", str(spec), "--out", str(dask), "--scheduler",
                     cluster.scheduler_address, "--no-progress", "--no-plots"]) == 0
    assert _table(dask) == _table(one_worker)


def test_a_row_flown_alone_gives_the_same_card(one_worker, tmp_path):
    row = _table(one_worker)[3]
    scenario = one_worker / "flights" / "0003" / "scenario.toml"
    assert row["command"] == f"kaylion fly {'OUT'}/flights/0003/scenario.toml --out OUT"
    alone = tmp_path / "alone"
    assert main(["fly", str(scenario), "--out", str(alone), "--no-progress"]) == 0
    card = {p.name: p.read_bytes() for p in (alone / "sd").iterdir()}
    assert card_digest(card) == row["card_sha256"]


def test_random_axes_and_a_vehicle_axis(tmp_path):
    path = tmp_path / "random.toml"
    path.write_text("""
scenario = "hover"
mode = "random"
samples = 5
sample_seed = 9
[axes]
seed = { integers = [1, 100] }
"vehicle.rigid_body.m" = { uniform = [0.030, 0.036] }
"firmware.gains_roll" = [["1.60", "2.45", "0.51"], ["2.2", "2.1", "0.68"]]
"imperfections.k_t_spread" = { loguniform = [0.005, 0.05] }
""")
    spec = load_spec(path)
    flights = expand(spec)
    assert len(flights) == 5 and flights == expand(spec)  # the sampling is seeded
    assert all(0.030 <= f.values["vehicle.rigid_body.m"] <= 0.036 for f in flights)
    scenario, vehicle = write_flight_files(spec, flights[2], tmp_path / "f2")
    assert vehicle is not None
    doc = tomllib.loads(vehicle.read_text())
    assert doc["rigid_body"]["m"]["value"] == flights[2].values["vehicle.rigid_body.m"]
    sc = tomllib.loads(scenario.read_text())
    assert sc["seed"] == flights[2].values["seed"]
    assert sc["firmware"]["gains_roll"] == flights[2].values["firmware.gains_roll"]


@pytest.mark.parametrize("text,needle", [
    ("scenario = \"gust\"\n[axes\n", "malformed TOML"),
    ("[axes]\n\"wind.speed\" = [1]\n", "axes.wind.speed: unknown axis"),
    ("[axes]\n\"faults.imu_corruption.rate\" = [0.01]\n", "no fault of kind 'imu_corruption'"),
    ("[axes]\n\"firmware.baud\" = [\"fast\"]\n", "firmware.baud"),
    ("[axes]\nseed = { uniform = [1, 2] }\n", "random draws need mode"),
    ("scenario = \"nope\"\n", "no built-in scenario named 'nope'"),
    ("[axes]\n\"vehicle.rigid_body.mass\" = [0.03]\n", "no [rigid_body] mass"),
    ("firmware = \"none.toml\"\n", "firmware: "),
    ("vehicle = \"none.toml\"\n", "vehicle: "),
])
def test_bad_spec_is_one_line(tmp_path, capsys, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert needle in err and str(path) in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_missing_spec_is_one_line(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "none.toml" in capsys.readouterr().err
