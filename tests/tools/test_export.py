"""`kaylion log export`: a flight's log, truth, sticks and budget as ULog, MCAP and CSV, read back
with pyulog, mcap's own reader and the csv module, every value equal to the card decoder's
(tools/card.py, through tools/tables.py), truth.csv's, sticks.csv's and budget.json's; and the
usual one-line errors for a card or a file that cannot be read."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader
from pyulog import ULog

from tools.card import load_card
from tools.cli import main
from tools.export import flat_figures
from tools.tables import read_sticks, read_truth


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory):
    """The IMU-corruption flight (CRC failures, failsafe-free, a landing so the card syncs)."""
    out = tmp_path_factory.mktemp("export") / "flight"
    assert main(["fly", "imu_corruption", "--out", str(out), "--no-progress"]) == 0
    return out


def _decoded(flight_dir):
    """The card decoder's records: (layout field names, values per record)."""
    card = load_card(flight_dir)
    layout = [f.name for f in card.decode.flights[-1].layout]
    return layout, [r for r in card.decode.records if r.flight == len(card.decode.flights)]


def _export(flight_dir, fmt, capsys):
    out = flight_dir.parent / f"flight.{fmt}"
    assert main(["log", "export", str(flight_dir), "--format", fmt, "--out", str(out)]) == 0
    note = capsys.readouterr().err
    assert f"as {fmt} -> {out}" in note
    return out


def _same_truth_and_sticks(flight_dir, truth, sticks) -> None:
    want_truth, want_sticks = read_truth(flight_dir), read_sticks(flight_dir)
    assert set(truth) - {"timestamp"} == set(want_truth.dtype.names)  # ULog adds its timestamp
    assert set(sticks) - {"timestamp"} == set(want_sticks.dtype.names)
    for name in want_truth.dtype.names:
        assert np.array_equal(np.asarray(truth[name], float), want_truth[name]), name
    for name in want_sticks.dtype.names:
        assert np.array_equal(np.asarray(sticks[name], float), want_sticks[name]), name
    # and the file itself, not only its reader: truth.csv's rows, its last altitude
    with (flight_dir / "truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(want_truth) and float(rows[-1]["z"]) == truth["z"][-1]


def test_ulog_round_trip_equals_the_card_decoder(flight_dir, capsys):
    ulog = ULog(str(_export(flight_dir, "ulog", capsys)))
    assert not ulog.file_corruption
    topics = {d.name: d.data for d in ulog.data_list}
    assert set(topics) == {"kaylion_log", "kaylion_truth", "kaylion_sticks"}
    log = topics["kaylion_log"]
    layout, records = _decoded(flight_dir)
    assert len(records) > 4000 and len(log["timestamp"]) == len(records)
    for i, name in enumerate(layout):
        assert log[name].tolist() == [r.values[i] for r in records], name
    t_ms = [r.values[layout.index("t_ms")] for r in records]
    assert log["timestamp"].tolist() == [t * 1000 for t in t_ms]
    assert log["roll_deg"].tolist() == [r.values[layout.index("roll")] / 100 for r in records]
    assert log["offset"].tolist() == [r.offset for r in records]
    _same_truth_and_sticks(flight_dir, topics["kaylion_truth"], topics["kaylion_sticks"])
    assert topics["kaylion_truth"]["timestamp"][1] == 10_000, "truth at 100 Hz, in us"
    budget = json.loads((flight_dir / "budget.json").read_text())
    figures = flat_figures(budget)
    info = ulog.msg_info_dict
    assert len(figures) > 100
    assert {k: info[k] for k in figures} == figures
    assert info["budget.loop.cycles_max"] == budget["loop"]["cycles_max"]
    assert info["sys_name"] == "KayLion" and info["kaylion.log_layout"].startswith("seq:u16:1,")


def test_mcap_round_trip_equals_the_card_decoder(flight_dir, capsys):
    path = _export(flight_dir, "mcap", capsys)
    messages: dict[str, list] = {}
    schemas = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            schemas[channel.topic] = json.loads(schema.data)
            messages.setdefault(channel.topic, []).append((message.log_time,
                                                           json.loads(message.data)))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert set(messages) == {"/kaylion/log", "/kaylion/truth", "/kaylion/sticks",
                             "/kaylion/budget"}
    layout, records = _decoded(flight_dir)
    log = messages["/kaylion/log"]
    assert len(log) == len(records)
    for (t, m), r in zip(log, records, strict=True):
        assert [m[name] for name in layout] == list(r.values)
        assert t == m["t_ms"] * 1_000_000 and m["offset"] == r.offset
        assert m["roll_deg"] == r.values[layout.index("roll")] / 100
    props = schemas["/kaylion/log"]["properties"]
    assert props["roll"] == {"type": "integer", "description": "unit: cdeg"}
    assert props["roll_deg"]["description"] == "unit: deg"
    assert schemas["/kaylion/truth"]["properties"]["vbat"]["description"] == "unit: V"

    def columns(topic):
        rows = [m for _t, m in messages[topic]]
        return {k: [row[k] for row in rows] for k in rows[0]}

    _same_truth_and_sticks(flight_dir, columns("/kaylion/truth"), columns("/kaylion/sticks"))
    (budget_t, budget), = messages["/kaylion/budget"]
    assert budget == json.loads((flight_dir / "budget.json").read_text())
    assert budget_t == log[0][0] and metadata["kaylion"]["flight"] == "1"


def test_csv_round_trip_equals_the_card_decoder(flight_dir, capsys):
    path = _export(flight_dir, "csv", capsys)
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    layout, records = _decoded(flight_dir)
    logs = [r for r in rows if r["log/seq"]]
    assert len(logs) == len(records)
    for row, rec in zip(logs, records, strict=True):
        assert [int(row[f"log/{n}"]) for n in layout] == list(rec.values)
        assert float(row["t_s"]) == rec.values[layout.index("t_ms")] / 1000
        assert float(row["log/p_rad_s"]) == rec.values[layout.index("p")] / 1000
    times = [float(r["t_s"]) for r in rows]
    assert times == sorted(times), "one table in time order"
    truth = [r for r in rows if r["truth/t"]]
    sticks = [r for r in rows if r["sticks/t"]]
    assert len(logs) + len(truth) + len(sticks) == len(rows)
    _same_truth_and_sticks(
        flight_dir, {k[6:]: [float(r[k]) for r in truth] for k in rows[0] if k[:6] == "truth/"},
        {k[7:]: [float(r[k]) for r in sticks] for k in rows[0] if k[:7] == "sticks/"})


def test_an_earlier_flight_goes_out_without_the_last_ones_truth(flight_dir, tmp_path, capsys):
    two = tmp_path / "two"
    shutil.copytree(flight_dir, two)
    assert main(["fly", "hover", "--duration", "6", "--out", str(two), "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "first.ulog"
    assert main(["log", "export", str(two), "--format", "ulog", "--out", str(out),
                 "--flight", "1"]) == 0
    err = capsys.readouterr().err
    assert "flight 1 of 2" in err and "left out" in err
    topics = {d.name for d in ULog(str(out)).data_list}
    assert topics == {"kaylion_log"}


@pytest.mark.parametrize("fmt", ["ulog", "mcap", "csv"])
def test_a_malformed_card_is_one_line(tmp_path, capsys, fmt):
    sd = tmp_path / "f" / "sd"
    sd.mkdir(parents=True)
    (sd / "LOG00000.TXT").write_bytes(bytes(range(256)) * 8)
    assert main(["log", "export", str(tmp_path / "f"), "--format", fmt, "--out",
                 str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("kaylion: error: ") and "no #KLOG1 header" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "x").exists()


def test_bad_files_beside_the_card_and_an_unwritable_out_are_one_line(flight_dir, tmp_path,
                                                                      capsys):
    bad_budget, bad_truth = tmp_path / "b1", tmp_path / "b2"
    shutil.copytree(flight_dir, bad_budget)
    shutil.copytree(flight_dir, bad_truth)
    (bad_budget / "budget.json").write_text("{not json")
    (bad_truth / "truth.csv").write_text("t,x\n0,1\n")
    cases = [
        (bad_budget, "ulog", tmp_path / "a.ulog", [], "budget.json: not a budget.json"),
        (bad_truth, "csv", tmp_path / "a.csv", [], "truth.csv: header lacks column(s)"),
        (flight_dir, "mcap", tmp_path / "no" / "a.mcap", [], "cannot write: No such file"),
        (flight_dir, "ulog", tmp_path / "b.ulog", ["--flight", "3"],
         "flight 3: the card has flight(s) 1..1"),
    ]
    for folder, fmt, out, extra, reason in cases:
        assert main(["log", "export", str(folder), "--format", fmt, "--out", str(out),
                     *extra]) == 2, reason
        err = capsys.readouterr().err.strip()
        assert err.startswith("kaylion: error: ") and reason in err and "\n" not in err, err
