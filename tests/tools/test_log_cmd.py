"""`kaylion log decode|stats|plot` on cards built with protocols.logrecord's encoders."""

import csv
import io
import json
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.checks import FLAG_BITS
from plant.simulator import TRUTH_COLUMNS
from protocols.logrecord import (
    DEFAULT_LAYOUT,
    binary_record_size,
    encode_binary,
    encode_text,
    format_header,
)
from tools import plots
from tools.card import LogToolError, load_card, write_decoded_csv
from tools.cli import main

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NAMES = [f.name for f in DEFAULT_LAYOUT]
ARMED = 1 << FLAG_BITS["armed"]
LATE = 1 << FLAG_BITS["late"]
DROPPED = 1 << FLAG_BITS["log_dropped"]
IMU_LOST = 1 << FLAG_BITS["imu_lost"]


def values(seq: int) -> dict[str, int]:
    """A record whose fields all depend on seq (no byte pattern A5 5A in the payload)."""
    flags = (ARMED if seq >= 3 else 0) | (LATE if seq == 7 else 0)
    flags |= (DROPPED if seq == 16 else 0) | (IMU_LOST if seq in (12, 13) else 0)
    return {
        "seq": seq, "t_ms": 1000 + 20 * seq, "roll": -1234 + seq, "pitch": 500, "yaw": 17999,
        "p": -2500, "q": 1000, "r": -1, "thr": 1500, "ail": 1000, "ele": 2000, "rud": 1500,
        "u_roll": -300, "u_pitch": 200, "u_yaw": 0, "m1": 10, "m2": 128, "m3": 200, "m4": 255,
        "flags": flags,
    }


PRE_CARD = b"\x00\xffboot noise"  # LOG00000.TXT: no header
JUNK = b"junk\r\n"  # before flight 1's header
GARBAGE = b"garbage!"  # spliced after record 3 (no 0xA5 in it)
BIN_SEQS = [0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12, 13, 14, 16, 17, 18, 19]  # 5 CRC-bad, 15 lost
TEXT_SEQS = [0, 1, 2, 3, 4]
BAD_LINE = b"not,a,record\r\n"


def build_card(root):
    """Flight folder root/ with sd/: four LOG files, two flights (bin across two files, then
    text), garbage, one CRC failure, a lost record and a truncated last record."""
    sd = root / "sd"
    sd.mkdir(parents=True)
    (sd / "CONFIG.TXT").write_bytes(b"115200,26,3,0,1,1,0,100,60\r\n"
                                    b"baud,escape,esc#,mode,verb,echo,ignoreRX")
    (sd / "LOG00000.TXT").write_bytes(PRE_CARD)
    stream = bytearray(JUNK + format_header(DEFAULT_LAYOUT, "bin"))
    offsets = {}
    for seq in range(20):
        if seq == 15:
            continue
        rec = bytearray(encode_binary(DEFAULT_LAYOUT, values(seq)))
        if seq == 5:
            rec[10] ^= 0x01  # CRC failure
        offsets[seq] = len(stream)
        stream += rec
        if seq == 3:
            stream += GARBAGE
    split = offsets[10] + 17  # record 10 straddles the two files (OpenLog ROTATE)
    (sd / "LOG00001.TXT").write_bytes(bytes(stream[:split]))
    (sd / "LOG00002.TXT").write_bytes(bytes(stream[split:]))
    text = bytearray(format_header(DEFAULT_LAYOUT, "text"))
    for seq in TEXT_SEQS:
        text += encode_text(DEFAULT_LAYOUT, values(seq))
    text += BAD_LINE
    partial = encode_text(DEFAULT_LAYOUT, values(5))[:9]  # truncated last record
    text += partial
    (sd / "LOG00003.TXT").write_bytes(bytes(text))
    return {"offsets": offsets, "split": split, "partial": partial}


@pytest.fixture
def card(tmp_path):
    info = build_card(tmp_path / "flight")
    info["root"] = tmp_path / "flight"
    return info


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("kaylion: error: ")
    return lines[0]


# ---------------------------------------------------------------------------------- decode


def test_decode_csv_rows_and_values(card, capsys, tmp_path):
    out = tmp_path / "decoded.csv"
    code, stdout, err = run(["log", "decode", str(card["root"]), "--csv", str(out)], capsys)
    assert code == 0 and stdout == ""
    rows = list(csv.DictReader(out.open(newline="")))
    assert len(rows) == len(BIN_SEQS) + len(TEXT_SEQS)
    header = next(csv.reader(out.open(newline="")))
    assert header[:3 + len(NAMES)] == ["flight", "file", "offset", *NAMES]
    assert header[3 + len(NAMES):] == ["t_s", "roll_deg", "pitch_deg", "yaw_deg",
                                       "p_rad_s", "q_rad_s", "r_rad_s"]
    assert [int(r["seq"]) for r in rows] == BIN_SEQS + TEXT_SEQS
    assert [r["flight"] for r in rows] == ["1"] * len(BIN_SEQS) + ["2"] * len(TEXT_SEQS)
    by_seq = {int(r["seq"]): r for r in rows if r["flight"] == "1"}
    for seq, row in by_seq.items():
        assert {n: int(row[n]) for n in NAMES} == values(seq)
    r6 = by_seq[6]
    assert (r6["t_s"], r6["roll_deg"], r6["yaw_deg"]) == ("1.120", "-12.28", "179.99")
    assert (r6["p_rad_s"], r6["q_rad_s"], r6["r_rad_s"]) == ("-2.500", "1.000", "-0.001")
    # file and offset point at the record's first byte in its file
    assert (by_seq[0]["file"], int(by_seq[0]["offset"])) == ("LOG00001.TXT",
                                                            card["offsets"][0])
    assert (by_seq[10]["file"], int(by_seq[10]["offset"])) == ("LOG00001.TXT",
                                                              card["offsets"][10])
    assert (by_seq[11]["file"], int(by_seq[11]["offset"])) == (
        "LOG00002.TXT", card["offsets"][11] - card["split"])
    data = (card["root"] / "sd" / by_seq[11]["file"]).read_bytes()
    at = int(by_seq[11]["offset"])
    assert data[at:at + binary_record_size(DEFAULT_LAYOUT)] == encode_binary(DEFAULT_LAYOUT,
                                                                             values(11))
    text_rows = [r for r in rows if r["flight"] == "2"]
    assert {r["file"] for r in text_rows} == {"LOG00003.TXT"}
    assert [int(r["roll"]) for r in text_rows] == [values(s)["roll"] for s in TEXT_SEQS]
    # the summary on stderr
    assert "decoded 23 records in 2 flight(s) from 4 LOG file(s)" in err
    skipped = (len(PRE_CARD) + len(JUNK) + len(GARBAGE) + binary_record_size(DEFAULT_LAYOUT)
               + len(BAD_LINE) + len(card["partial"]))
    assert f"{skipped} bytes skipped" in err


def test_decode_to_stdout_same_as_file_and_dir_or_sd(card, capsys, tmp_path):
    out = tmp_path / "a.csv"
    assert main(["log", "decode", str(card["root"]), "--csv", str(out)]) == 0
    capsys.readouterr()
    code, stdout, _ = run(["log", "decode", str(card["root"] / "sd")], capsys)
    assert code == 0
    assert stdout == out.read_text()


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=20 * 42 + 60), max_size=4),
       form=st.sampled_from(["bin", "text"]))
def test_decode_survives_any_file_split(tmp_path_factory, cuts, form):
    encode = encode_binary if form == "bin" else encode_text
    stream = format_header(DEFAULT_LAYOUT, form) + b"".join(
        encode(DEFAULT_LAYOUT, values(s)) for s in range(20))
    bounds = sorted({0, len(stream), *(c for c in cuts if c < len(stream))})
    header_len = len(format_header(DEFAULT_LAYOUT, form))
    # a cut inside the header would leave a file without a header line: not a flight start
    bounds = [b for b in bounds if b == 0 or b >= header_len]
    sd = tmp_path_factory.mktemp("split") / "sd"
    sd.mkdir()
    for i, (a, b) in enumerate(zip(bounds, bounds[1:], strict=False)):
        (sd / f"LOG{i:05d}.TXT").write_bytes(stream[a:b])
    buf = io.StringIO()
    assert write_decoded_csv(load_card(sd), buf) == 20
    rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert [{n: int(r[n]) for n in NAMES} for r in rows] == [values(s) for s in range(20)]


# ---------------------------------------------------------------------------------- stats


def test_stats_json_counts(card, capsys):
    code, stdout, _ = run(["log", "stats", str(card["root"]), "--json"], capsys)
    assert code == 0
    s = json.loads(stdout)
    assert [f["name"] for f in s["files"]] == [f"LOG0000{i}.TXT" for i in range(4)]
    assert s["openlog_config"]["baud"] == 115200
    assert s["skipped_before_first_flight"] == {"bytes": len(PRE_CARD),
                                                "files": ["LOG00000.TXT"]}
    f1, f2 = s["flights"]
    assert f1["files"] == ["LOG00001.TXT", "LOG00002.TXT"] and f2["files"] == ["LOG00003.TXT"]
    assert (f1["form"], f2["form"]) == ("bin", "text")
    assert f1["records"] == len(BIN_SEQS) and f2["records"] == len(TEXT_SEQS)
    assert (f1["seq_gaps"], f1["missing_records"], f1["seq_repeats"]) == (2, 2, 0)
    assert f1["crc_failures"] == 1 and f2["crc_failures"] == 0
    size = binary_record_size(DEFAULT_LAYOUT)
    assert f1["bytes_skipped"] == len(JUNK) + len(GARBAGE) + size
    assert f1["skipped_by_reason"]["CRC mismatch"] == {"chunks": 1, "bytes": 1}
    assert f1["skipped_by_reason"]["before header"]["bytes"] == len(JUNK)
    assert f2["bytes_skipped"] == len(BAD_LINE) + len(card["partial"])
    assert f2["skipped_by_reason"]["bad text record"] == {"chunks": 1, "bytes": len(BAD_LINE)}
    assert (f1["truncated_tail"], f2["truncated_tail"]) == (False, True)
    assert (f1["first_t_ms"], f1["last_t_ms"]) == (1000, 1380)
    assert f1["duration_s"] == pytest.approx(0.38)
    assert f1["record_rate_hz"] == pytest.approx((len(BIN_SEQS) - 1) / 0.38)
    flagged = f1["flag_records"]
    assert flagged["late"] == 1 and flagged["log_dropped"] == 1
    assert flagged["imu_lost"] == 2 and flagged["failsafe"] == 0
    assert flagged["armed"] == sum(1 for q in BIN_SEQS if q >= 3)
    assert f1["armed_s"] == pytest.approx((1380 - 1060) / 1000)  # armed from seq 3 on
    assert f2["armed_s"] == pytest.approx((1080 - 1060) / 1000)


def test_stats_text(card, capsys):
    code, stdout, _ = run(["log", "stats", str(card["root"] / "sd")], capsys)
    assert code == 0
    assert "2 flight(s)" in stdout
    assert "flight 1 (bin, 20 fields): LOG00001.TXT, LOG00002.TXT" in stdout
    assert "seq gaps 2 (2 records missing, 0 repeats)" in stdout
    assert "crc failures 1" in stdout
    assert "truncated tail: yes" in stdout
    assert f"before the first flight: {len(PRE_CARD)} bytes skipped" in stdout


# ---------------------------------------------------------------------------------- plot


def write_truth_and_sticks(root):
    t = np.arange(0.0, 1.5, 0.01)
    with (root / "truth.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRUTH_COLUMNS)
        for tk in t:
            row = dict.fromkeys(TRUTH_COLUMNS, 0.0)
            row.update(t=tk, phi=0.1 * np.sin(tk), omega1=2000.0, vbat=4.1, soc=0.9)
            w.writerow(f"{row[c]:.6g}" for c in TRUTH_COLUMNS)
    with (root / "sticks.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "thr", "ail", "ele", "rud", "aux1", "aux2", "aux3"])
        for k in range(60):
            w.writerow([f"{k * 0.0225:.4f}", 1500, 1500, 1500, 1500, 1000, 1000, 1000])


def test_plot_writes_a_png(card, capsys, tmp_path):
    write_truth_and_sticks(card["root"])
    out = tmp_path / "flight.png"
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(out), "--flight", "1"],
                       capsys)
    assert code == 0, err
    data = out.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 1000
    assert "flight 1 of 2" in err


def test_plot_without_truth_notes_it(card, capsys, tmp_path):
    out = tmp_path / "last.png"
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(out)], capsys)
    assert code == 0
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    assert "truth.csv not found" in err and "flight 2 of 2" in err


def test_plot_malformed_truth_is_one_line(card, capsys, tmp_path):
    write_truth_and_sticks(card["root"])
    truth = card["root"] / "truth.csv"
    lines = truth.read_text().splitlines()
    lines[3] = lines[3].replace("0", "x", 1)
    truth.write_text("\n".join(lines) + "\n")
    out = tmp_path / "bad.png"
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(out)], capsys)
    assert code == 2
    assert "truth.csv: line 4" in one_line_error(err)
    assert not out.exists()


def test_plot_truth_missing_columns(card, capsys, tmp_path):
    (card["root"] / "truth.csv").write_text("t,x,y\n0,0,0\n")
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(tmp_path / "x.png")],
                       capsys)
    assert code == 2
    assert "lacks column(s) phi, theta, psi, p, q, r" in one_line_error(err)


@pytest.mark.parametrize("name, text, message", [
    ("truth.csv", ",".join(TRUTH_COLUMNS) + "\n", "no data rows"),
    ("truth.csv", "", "empty file"),
    ("truth.csv", ",".join(TRUTH_COLUMNS) + "\n" + ",".join(["0"] * 19) + "\n",
     "line 2: 19 values for 20 columns"),
    ("truth.csv", ",".join(TRUTH_COLUMNS) + "\n" + ",".join(["1"] * 20) + "\n"
     + ",".join(["0"] * 20) + "\n", "not finite and non-decreasing"),
    ("sticks.csv", "thr,ail\n1500,1500\n", "lacks column(s) t"),
])
def test_plot_bad_csv_inputs(card, capsys, tmp_path, name, text, message):
    write_truth_and_sticks(card["root"])
    (card["root"] / name).write_text(text)
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(tmp_path / "x.png")],
                       capsys)
    assert code == 2
    line = one_line_error(err)
    assert name in line and message in line


def test_plot_flight_out_of_range(card, capsys, tmp_path):
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(tmp_path / "x.png"),
                        "--flight", "3"], capsys)
    assert code == 2
    assert "1..2" in one_line_error(err)


def test_plot_without_matplotlib_names_the_extra(card, capsys, tmp_path, monkeypatch):
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError
    code, _, err = run(["log", "plot", str(card["root"]), "--out", str(tmp_path / "x.png")],
                       capsys)
    assert code == 2
    assert "pip install -e '.[plot]'" in one_line_error(err)


def test_bode_helper(tmp_path):
    f = np.logspace(-1, 2, 50)
    corner_hz = 3.0
    curve = plots.BodeCurve.from_complex("1st order", f, 1.0 / (1.0 + 1j * f / corner_hz))
    at = np.argmin(np.abs(f - corner_hz))
    h = 1.0 / (1.0 + 1j * f[at] / corner_hz)
    assert curve.magnitude_db[at] == pytest.approx(20 * np.log10(abs(h)))
    assert curve.phase_deg[-1] < -80 and curve.phase_deg[0] > -2
    out = tmp_path / "bode.png"
    plots.plot_bode([curve], out, magnitude_lines_db=(-3.0,), phase_lines_deg=(-180.0,))
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    with pytest.raises(plots.PlotError):
        plots.BodeCurve("bad", f, f[:-1], f)
    with pytest.raises(plots.PlotError):
        plots.Series("bad", np.zeros(3), np.zeros(4))


# ---------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("sub", [["decode"], ["stats"], ["plot", "--out", "x.png"]])
def test_missing_folder_is_one_line(tmp_path, capsys, sub):
    missing = tmp_path / "nope"
    code, _, err = run(["log", sub[0], str(missing), *sub[1:]], capsys)
    assert code == 2
    assert "no such folder" in one_line_error(err)


def test_folder_without_log_files(tmp_path, capsys):
    (tmp_path / "sd").mkdir()
    (tmp_path / "sd" / "CONFIG.TXT").write_text("9600")
    code, _, err = run(["log", "stats", str(tmp_path)], capsys)
    assert code == 2
    assert "no LOG#####.TXT files" in one_line_error(err)


def test_card_with_only_garbage(tmp_path, capsys):
    (tmp_path / "LOG00000.TXT").write_bytes(bytes(range(256)) * 3)
    code, _, err = run(["log", "decode", str(tmp_path)], capsys)
    assert code == 2
    assert "no #KLOG1 header" in one_line_error(err)


def test_a_file_is_not_a_folder(tmp_path, capsys):
    path = tmp_path / "LOG00000.TXT"
    path.write_bytes(format_header(DEFAULT_LAYOUT, "text"))
    code, _, err = run(["log", "stats", str(path)], capsys)
    assert code == 2
    assert "not a folder" in one_line_error(err)


def test_load_card_raises_the_tool_error(tmp_path):
    with pytest.raises(LogToolError, match="no such folder"):
        load_card(tmp_path / "missing")


def test_a_reader_that_leaves_is_not_an_error(tmp_path):
    """`kaylion log decode DIR | head -1`: the reader leaves and the pipe breaks under the CSV;
    exit 0, and nothing on stderr but the summary (no "Broken pipe" error line, no traceback).
    The read end is closed before the command starts, so the first write breaks for certain."""
    import os
    import subprocess

    sd = tmp_path / "sd"
    sd.mkdir()
    log = format_header(DEFAULT_LAYOUT, "bin") + b"".join(
        encode_binary(DEFAULT_LAYOUT, values(seq)) for seq in range(200))
    (sd / "LOG00001.TXT").write_bytes(log)
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "tools.cli", "log", "decode", str(tmp_path)],
                              stdout=write_end, stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(write_end)
    err = proc.stderr.decode()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "error" not in err and "Broken pipe" not in err, err
