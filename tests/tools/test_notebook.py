"""The notebook API: `import kaylion` (the folder tools/kaylion/, installed under that name),
`kaylion.fly`, `kaylion.read_card`, `kaylion.read_truth`, `kaylion.read_sticks`: the functions
the `kaylion` command runs, returning numpy structured arrays (pandas DataFrames on request,
when pandas is installed)."""

from __future__ import annotations

import sys

import kaylion
import numpy as np
import pytest

from tools import flown as flown_module
from tools import tables
from tools.card import LogToolError, load_card
from tools.cli import main


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same flight (to its landing, so the card is synced) from Python and the command."""
    out = tmp_path_factory.mktemp("nb") / "cli"
    assert main(["fly", "hover", "--seed", "3", "--out", str(out), "--no-progress"]) == 0
    return kaylion.fly("hover", seed=3), out


def test_the_api_is_the_commands_functions():
    assert kaylion.fly is flown_module.fly and kaylion.read_card is tables.read_card
    assert kaylion.__file__.endswith("tools/kaylion/__init__.py")
    assert kaylion.__name__ == "kaylion"


def test_fly_from_python_gives_the_cards_bytes_of_kaylion_fly(pair):
    flown, out = pair
    on_disk = {p.name: p.read_bytes() for p in (out / "sd").iterdir()}
    assert flown.card == on_disk and sum(len(d) for d in on_disk.values()) > 50_000
    assert flown.out is None and flown.trace is None


def test_arrays_are_the_card_decoders_records(pair):
    flown, out = pair
    card = kaylion.read_card(out)
    assert card.dtype == flown.records.dtype and np.array_equal(card, flown.records)
    decoded = load_card(out).decode
    names = [f.name for f in decoded.flights[0].layout]
    assert len(card) == len(decoded.records) > 1000
    for i, name in enumerate(names):
        assert card[name].tolist() == [r.values[i] for r in decoded.records], name
    assert card.dtype["roll"] == np.dtype("<i2") and card.dtype["t_ms"] == np.dtype("<u4")
    assert card["roll_deg"].tolist() == (card["roll"] / 100).tolist()
    assert set(card["file"]) == {"LOG00000.TXT"} and card["flight"].tolist() == [1] * len(card)


def test_truth_and_sticks_as_arrays(pair):
    flown, out = pair
    truth, sticks = kaylion.read_truth(out), kaylion.read_sticks(out / "sticks.csv")
    assert truth.dtype.names == flown.truth.dtype.names and len(truth) == len(flown.truth) == 3001
    for name in truth.dtype.names:  # truth.csv holds 9 significant digits
        assert np.allclose(truth[name], flown.truth[name], rtol=1e-8, atol=1e-12), name
    assert sticks.dtype == flown.sticks.dtype and sticks.dtype["thr"] == np.dtype("<u2")
    assert np.allclose(sticks["t"], flown.sticks["t"], rtol=0, atol=1e-6)  # 6 decimals
    for name in sticks.dtype.names[1:]:
        assert np.array_equal(sticks[name], flown.sticks[name]), name
    assert flown.budget["loop"]["cycles_max"] > 0


def test_a_card_of_two_layouts_is_read_one_flight_at_a_time(tmp_path):
    sd = tmp_path / "sd"
    sd.mkdir()
    (sd / "LOG00000.TXT").write_bytes(b"#KLOG1,text,seq:u16:1,t_ms:u32:ms\r\n0,5\r\n1,10\r\n")
    (sd / "LOG00001.TXT").write_bytes(b"#KLOG1,text,seq:u16:1,x:s16:1\r\n0,-7\r\n")
    with pytest.raises(LogToolError, match="different log layouts: read one at a time"):
        kaylion.read_card(tmp_path)
    first, second = kaylion.read_card(tmp_path, 1), kaylion.read_card(sd, 2)
    assert first["t_ms"].tolist() == [5, 10] and first["t_s"].tolist() == [0.005, 0.01]
    assert second.dtype["x"] == np.dtype("<i2") and second["x"].tolist() == [-7]
    assert second["file"].tolist() == ["LOG00001.TXT"] and second["flight"].tolist() == [2]
    with pytest.raises(LogToolError, match="flight 3: the card has flight"):
        kaylion.read_card(tmp_path, 3)


def test_frames_need_pandas(pair, monkeypatch):
    flown, out = pair
    monkeypatch.setitem(sys.modules, "pandas", None)  # as on a machine without it
    with pytest.raises(ImportError, match="pip install pandas"):
        kaylion.read_truth(out, as_frame=True)


def test_frames_with_pandas(pair):
    pytest.importorskip("pandas", reason="pandas is not a dependency; the frames need it")
    flown, out = pair
    frame = kaylion.read_card(out, as_frame=True)
    assert list(frame.columns) == list(flown.records.dtype.names)
    assert frame["roll"].tolist() == flown.records["roll"].tolist()
    assert flown.frame("truth")["z"].tolist() == flown.truth["z"].tolist()


def test_fly_ideal_is_the_chapters_vehicle_as_with_the_command():
    ideal, built = kaylion.fly("hover", duration_s=0.5, ideal=True), kaylion.fly("hover",
                                                                                duration_s=0.5)
    assert ideal.result.build.is_ideal and not built.result.build.is_ideal
    assert ideal.budget["vehicle"]["ideal"] and not built.budget["vehicle"]["ideal"]
