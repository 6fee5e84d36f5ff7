"""Bad input through `kaylion`: every bad option, file or value gets one line
`kaylion: error: ...` naming the option or the file and key, and the reason, with exit code 2;
never a traceback, never Python's own message."""

from pathlib import Path

import pytest

from protocols.logrecord import DEFAULT_LAYOUT, encode_binary, format_header
from tools.cli import build_parser, main
from tools.errors import InputFileError, UsageError

SHORT = "0.05"  # simulated seconds, where a command would otherwise fly
SCHEDULE_HEADER = "t_s,duty1,duty2,duty3,duty4\n"
GOOD_ROW = "0,0.5,0.5,0.5,0.5\n"


def one_line_error(capsys, argv, *fragments, absent=()):
    """Run `kaylion argv`: exit 2, one stderr line naming every fragment; that line."""
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("kaylion: error: "), line
    for fragment in fragments:
        assert str(fragment) in line, (fragment, line)
    for fragment in ("[Errno", "__init__()", "got an unexpected keyword", *absent):
        assert fragment not in line, (fragment, line)
    return line


def raised_by(argv):
    """The exception the subcommand raises for `argv` (what tools/cli.py catches)."""
    args = build_parser().parse_args([str(a) for a in argv])
    with pytest.raises(Exception) as info:
        args.func(args)
    return info.value


# ------------------------------------------------------------------------ options


OPTION_CASES = [
    (["fly", "--seed", "-5", "--duration", SHORT], "--seed", "0..9223372036854775807, got -5"),
    (["fly", "--seed", str(2**63), "--duration", SHORT], "--seed", str(2**63)),
    (["fly", "--duration", "nan"], "--duration", "got nan"),
    (["fly", "--duration", "inf"], "--duration", "got inf"),
    (["fly", "--duration", "-1"], "--duration", "0.01..86400"),
    (["fly", "--duration", "0"], "--duration", "0.01..86400"),
    (["fly", "--plant-rate", "0"], "--plant-rate", "got 0"),
    (["fly", "--plant-rate", "-200"], "--plant-rate", "got -200"),
    (["fly", "--plant-rate", "7"], "--plant-rate", "divide 1e9"),
    (["bench", "--seconds", "nan"], "--seconds", "got nan"),
    (["bench", "--seconds", "inf"], "--seconds", "got inf"),
    (["bench", "--seconds", "0"], "--seconds", "0.01..86400"),
    (["bench", "--seconds", "-1"], "--seconds", "0.01..86400"),
    (["bench", "--plant-rate", "0"], "--plant-rate", "got 0"),
    (["bench", "--repeat", "0"], "--repeat", "1..100"),
    (["bench", "--repeat", "-1"], "--repeat", "got -1"),
    (["budget", "--seconds", "nan"], "--seconds", "got nan"),
    (["budget", "--seconds", "inf"], "--seconds", "got inf"),
    (["budget", "--seconds", "-1"], "--seconds", "0.1..600"),
    (["budget", "--seconds", "0"], "--seconds", "0.1..600"),
    (["budget", "--seconds", "abc"], "--seconds", "not a number"),
    (["budget", "--fcpu", "0"], "--fcpu", "must be in 100000..20000000, got 0"),
    (["budget", "--fcpu", "-8000000"], "--fcpu", "got -8000000"),
    (["budget", "--fcpu", "8000001"], "--fcpu", "not a multiple of timer1_prescaler 8"),
    (["budget", "--fcpu", "100000"], "--fcpu 100000", "baud 115200 is not reachable"),
    (["budget", "--baud", "0"], "--baud", "must be in 300..2000000, got 0"),
    (["budget", "--baud", "3000000"], "--baud", "got 3000000"),
    (["budget", "--imu-rate", "0"], "--imu-rate", "must be in 1..800, got 0"),
    (["budget", "--imu-rate", "1000"], "--imu-rate", "got 1000"),
    (["results", "q"], "'q'", "a, b, c, d, e"),
]


@pytest.mark.parametrize(("argv", "option", "reason"), OPTION_CASES,
                         ids=[" ".join(c[0]) for c in OPTION_CASES])
def test_bad_option_is_one_line_naming_it(tmp_path, capsys, argv, option, reason):
    if argv[0] == "fly":
        argv = [*argv, "--out", tmp_path / "o", "--no-progress"]
    one_line_error(capsys, argv, option, reason, absent=("kaylion_firmware.toml",))
    assert isinstance(raised_by(argv), UsageError)


TRACE_CASES = [
    (["--trace-window", "1:2"], "--trace-window", "give --trace FILE.vcd too"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "3"], "--trace-window 3", "expected START:END"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "a:b"], "--trace-window a:b", "as numbers"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "2:1"], "--trace-window 2:1",
     "END must be after START"),
    (["--trace", "{tmp}/t.vcd", "--trace-window=-1:2"], "--trace-window -1:2", ">= 0 s"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "nan:"], "--trace-window nan:", "finite"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "1:inf"], "--trace-window 1:inf", "finite"),
    (["--trace", "{tmp}/t.vcd", "--trace-window", "0.05:1"], "--trace-window 0.05:1",
     "starts at or after the run's end (0.05 s)"),
    (["--trace", "{tmp}/no/such/t.vcd"], "--trace {tmp}/no/such/t.vcd",
     "cannot write: No such file or directory"),
    (["--trace", "{tmp}"], "--trace {tmp}", "cannot write: Is a directory"),
]


@pytest.mark.parametrize(("extra", "option", "reason"), TRACE_CASES,
                         ids=[" ".join(c[0]) for c in TRACE_CASES])
def test_a_bad_trace_option_is_one_line_before_anything_flies(tmp_path, capsys, extra, option,
                                                              reason):
    extra = [e.format(tmp=tmp_path) for e in extra]
    argv = ["fly", "--duration", SHORT, "--out", tmp_path / "o", "--no-progress", *extra]
    one_line_error(capsys, argv, option.format(tmp=tmp_path), reason)
    assert not (tmp_path / "o").exists(), "it stopped before flying"
    assert isinstance(raised_by(argv), UsageError)


def test_replay_and_board_check_the_trace_options_too(tmp_path, capsys):
    capture = Path(__file__).resolve().parents[1] / "data" / "board_hover.capture.gz"
    one_line_error(capsys, ["replay", capture, "--out", tmp_path / "r", "--trace-window", "1:2"],
                   "--trace-window", "--trace FILE.vcd")
    one_line_error(capsys, ["board", "--pty", "--duration", "1", "--trace", tmp_path / "b.vcd",
                            "--trace-window", "5:6"], "--trace-window 5:6", "run's end (1 s)")


@pytest.mark.parametrize(("key", "line", "reason"), [
    ("cg_offset", 'cg_offset = { value = 0.02, unit = "m", source = "x" }',
     "[imperfections] cg_offset: 0.02 m is out of range [0, 0.01]"),
    ("k_t_spread", 'k_t_spread = { value = "2 %", unit = "1", source = "x" }',
     "[imperfections] k_t_spread: expected a number, got '2 %'"),
    ("rotor_radius", 'rotor_radius = { value = 27.5, unit = "mm", source = "x" }',
     "[imperfections] rotor_radius: unit must be 'm', got 'mm'"),
])
def test_fly_vehicle_file_with_a_bad_imperfection(tmp_path, capsys, key, line, reason):
    from importlib import resources

    text = resources.files("plant").joinpath("vehicles", "kaylion.toml").read_text("utf-8")
    lines = [line if row.startswith(f"{key} =") else row for row in text.splitlines()]
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_text("\n".join(lines) + "\n")
    one_line_error(capsys, ["fly", "--vehicle", vehicle, "--out", tmp_path / "o", "--duration",
                            SHORT, "--no-progress"], f"{vehicle}: {reason}")


def test_fly_ideal_flies_the_chapters_vehicle(tmp_path, capsys):
    assert main(["fly", "--ideal", "--out", str(tmp_path / "o"), "--duration", "0.5",
                 "--no-progress"]) == 0
    assert "vehicle: ideal" in capsys.readouterr().out
    assert main(["fly", "--out", str(tmp_path / "p"), "--duration", "0.5", "--no-progress"]) == 0
    assert "vehicle: built from seed 1" in capsys.readouterr().out


def test_fly_out_that_is_a_file(tmp_path, capsys):
    out = tmp_path / "o.txt"
    out.write_text("not a folder")
    argv = ["fly", "--out", out, "--duration", SHORT]
    one_line_error(capsys, argv, f"--out {out}", "not a folder")
    assert isinstance(raised_by(argv), UsageError)


def test_an_os_error_names_the_path_not_errno(tmp_path, capsys):
    blocker = tmp_path / "f.txt"
    blocker.write_text("")
    one_line_error(capsys, ["fly", "--out", blocker / "sub", "--duration", SHORT, "--no-progress"],
                   f"{blocker / 'sub'}: Not a directory")


# ------------------------------------------------------------------------ plant run

PLANT_OPTION_CASES = [
    ("--dt", "nan"), ("--dt", "0"), ("--dt", "-1"), ("--dt", "inf"), ("--dt", "1e300"),
    ("--dt", "10"), ("--dt", "1e-10"), ("--dt", "1.5e-9"),
    ("--rate", "nan"), ("--rate", "0"), ("--rate", "-1"), ("--rate", "inf"),
    ("--rate", "1e300"), ("--rate", "1e-300"), ("--rate", "300"), ("--rate", "2000"),
    ("--duration", "nan"), ("--duration", "-1"), ("--duration", "inf"),
    ("--duration", "1e300"),
]


@pytest.fixture
def schedule(tmp_path):
    path = tmp_path / "in.csv"
    path.write_text(SCHEDULE_HEADER + GOOD_ROW + "0.01,0.5,0.5,0.5,0.5\n")
    return path


@pytest.mark.parametrize(("option", "value"), PLANT_OPTION_CASES,
                         ids=[f"{o} {v}" for o, v in PLANT_OPTION_CASES])
def test_plant_run_bad_option(tmp_path, capsys, schedule, option, value):
    argv = ["plant", "run", schedule, "--out", tmp_path / "t.csv", option, value]
    one_line_error(capsys, argv, f"{option}: ")
    assert isinstance(raised_by(argv), UsageError)


def test_plant_run_out_that_is_a_folder(tmp_path, capsys, schedule):
    one_line_error(capsys, ["plant", "run", schedule, "--out", tmp_path],
                   f"--out {tmp_path}: cannot write: Is a directory")


CSV_CASES = [
    ("not_utf8", SCHEDULE_HEADER.encode() + b"0,0.5,0.5,0.5,\xff\n", "row 2: not UTF-8 text"),
    ("utf16", "\ufeff".encode("utf-16-le") + SCHEDULE_HEADER.encode("utf-16-le"),
     "row 1: not UTF-8 text"),
    ("empty", b"", "row 1: empty file"),
    ("blank", b"\n \n", "empty file"),
    ("missing_columns", b"t_s,duty1,duty2\n0,0.5,0.5\n", "row 1: header must be"),
    ("header_only", SCHEDULE_HEADER.encode(), "no data rows"),
    ("short_row", SCHEDULE_HEADER.encode() + b"0,0.5,0.5,0.5\n", "row 2: expected 5 values"),
    ("not_a_number", SCHEDULE_HEADER.encode() + b"0,0.5,x,0.5,0.5\n",
     "row 2: duty2 is not a number"),
    ("nan", SCHEDULE_HEADER.encode() + b"0,0.5,0.5,nan,0.5\n", "row 2: duty3 is not finite"),
    ("inf", SCHEDULE_HEADER.encode() + b"inf,0.5,0.5,0.5,0.5\n", "row 2: t_s is not finite"),
    ("overflow", SCHEDULE_HEADER.encode() + b"1e400,0.5,0.5,0.5,0.5\n", "t_s is not finite"),
    ("not_increasing", SCHEDULE_HEADER.encode() + b"1,0,0,0,0\n0.5,0,0,0,0\n",
     "row 3: t_s 0.5 does not increase"),
    ("duty_range", SCHEDULE_HEADER.encode() + b"0,0,0,0,1.5\n", "row 2: duty4 1.5 is outside"),
    ("too_long", SCHEDULE_HEADER.encode() + b"0,0,0,0,0\n1e12,0,0,0,0\n", "past the 86400 s"),
]


@pytest.mark.parametrize(("name", "data", "reason"), CSV_CASES, ids=[c[0] for c in CSV_CASES])
def test_plant_run_malformed_csv_names_file_line_reason(tmp_path, capsys, name, data, reason):
    path = tmp_path / f"{name}.csv"
    path.write_bytes(data)
    one_line_error(capsys, ["plant", "run", path, "--out", tmp_path / "t.csv"], path, reason)


def test_plant_run_missing_inputs(tmp_path, capsys):
    path = tmp_path / "none.csv"
    one_line_error(capsys, ["plant", "run", path, "--out", tmp_path / "t.csv"],
                   f"{path}: cannot read: No such file or directory")


def test_plant_run_takes_a_utf8_byte_order_mark(tmp_path, capsys):
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (SCHEDULE_HEADER + GOOD_ROW).encode())
    assert main(["plant", "run", str(path), "--out", str(tmp_path / "t.csv"),
                 "--duration", "0.01"]) == 0
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------------ fly's card folder


def test_fly_eeprom_image_of_the_wrong_size(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    image = out / "openlog_eeprom.bin"
    image.write_bytes(b"abc")
    argv = ["fly", "--out", out, "--duration", SHORT, "--no-progress"]
    one_line_error(capsys, argv, image, "1024 bytes, this is 3")
    assert isinstance(raised_by(argv), InputFileError)


def test_fly_eeprom_image_that_is_a_folder(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "openlog_eeprom.bin").mkdir(parents=True)
    one_line_error(capsys, ["fly", "--out", out, "--duration", SHORT, "--no-progress"],
                   out / "openlog_eeprom.bin", "cannot read the OpenLog EEPROM image")


def test_fly_card_folder_that_is_a_file(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "sd").write_text("")
    one_line_error(capsys, ["fly", "--out", out, "--duration", SHORT, "--no-progress"],
                   f"{out / 'sd'}: exists and is not a folder")


# ------------------------------------------------------------------------ results, log


def test_results_plots_that_is_a_file(tmp_path, capsys):
    plots = tmp_path / "p.png"
    plots.write_text("")
    argv = ["results", "d", "--plots", plots]
    one_line_error(capsys, argv, f"--plots {plots}", "not a folder")
    assert isinstance(raised_by(argv), UsageError)


def _card(root):
    sd = root / "sd"
    sd.mkdir(parents=True)
    record = {f.name: 0 for f in DEFAULT_LAYOUT} | {"t_ms": 1000}
    (sd / "LOG00000.TXT").write_bytes(format_header(DEFAULT_LAYOUT, "bin")
                                      + encode_binary(DEFAULT_LAYOUT, record))
    return root


@pytest.mark.parametrize(("argv", "fragments"), [
    (["log", "stats", "{tmp}/none"], ("{tmp}/none", "no such folder")),
    (["log", "stats", "{tmp}/empty"], ("{tmp}/empty", "no LOG#####.TXT files")),
    (["log", "decode", "{tmp}/file.txt"], ("{tmp}/file.txt", "not a folder")),
    (["log", "stats", "{tmp}/nocard"], ("{tmp}/nocard/sd", "no LOG#####.TXT files")),
    (["log", "decode", "{tmp}/card", "--csv", "{tmp}"], ("{tmp}", "cannot write")),
    (["log", "plot", "{tmp}/card", "--out", "{tmp}/x.png", "--flight", "0"],
     ("--flight 0", "1..1")),
    (["log", "plot", "{tmp}/card", "--out", "{tmp}/x.png", "--flight", "99"],
     ("--flight 99", "1..1")),
    (["log", "plot", "{tmp}/card", "--out", "{tmp}/x.txt"],
     ("--out {tmp}/x.txt", ".txt is not an image format")),
])
def test_log_bad_folder_or_option(tmp_path, capsys, argv, fragments):
    pytest.importorskip("matplotlib")
    (tmp_path / "empty").mkdir()
    (tmp_path / "nocard" / "sd").mkdir(parents=True)
    (tmp_path / "file.txt").write_text("")
    _card(tmp_path / "card")
    fill = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    one_line_error(capsys, fill, *(f.replace("{tmp}", str(tmp_path)) for f in fragments))


@pytest.mark.parametrize("argv", [["firmware", "build"],
                                  ["fly", "hover", "--board", "simavr", "--duration", SHORT],
                                  ["fly", "hover", "--escs", "simavr", "--duration", SHORT]])
def test_the_firmware_without_avr_gcc_is_one_line(argv, capsys, monkeypatch, tmp_path):
    # no avr-gcc on the PATH (nor the host compiler the simavr runner needs)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setenv("KAYLION_AVR_BUILD", str(tmp_path / "build"))
    argv = [*argv, "--out", tmp_path / "out"] if argv[0] == "fly" else argv
    one_line_error(capsys, argv, "avr-gcc")
