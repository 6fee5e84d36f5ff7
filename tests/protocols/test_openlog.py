import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.errors import BuildError, ProtocolError
from protocols.openlog import (
    BOOT_SEQUENCE,
    MODE_ROTATE,
    RESET_DEFAULTS,
    VIRGIN_EEPROM,
    EscapeDetector,
    OpenLogConfig,
    config_file_bytes,
    format_config,
    fuzz_targets,
    log_file_name,
    next_log_file,
    parse_config,
    parse_config_report,
)
from tests.protocols.codec_check import check_codec

RESET_FILE = (
    b"9600,26,3,0,1,1,0,100,60\r\nbaud,escape,esc#,mode,verb,echo,ignoreRX,maxFilesize,maxFilenum"
)


def test_reset_defaults_file_bytes():
    check_codec(
        config_file_bytes,
        lambda b: parse_config(b.decode()),
        RESET_DEFAULTS,
        wire=RESET_FILE,
        size=len(RESET_FILE),
    )
    assert parse_config("9600,26,3,0,1,1,0,100,60") == RESET_DEFAULTS
    assert config_file_bytes(VIRGIN_EEPROM).startswith(b"9600,26,3,0,1,1,0,255,255\r\n")


def test_old_four_field_form():
    parsed = parse_config_report("57600,26,10,1\r\nbaud,escape,esc#,mode")
    assert parsed.config == OpenLogConfig(57600, 26, 10, 1, 1, 1, 0, 100, 100)
    assert {c.field for c in parsed.corrections} == {
        "verbose",
        "echo",
        "ignore_rx",
        "max_filesize_mb",
        "max_filenum",
    }
    assert all(c.reason == "missing" for c in parsed.corrections)


@pytest.mark.parametrize(
    ("text", "field", "value"),
    [
        ("299,26,3,0,1,1,0,100,60", "baud", 9600),
        ("1000001,26,3,0,1,1,0,100,60", "baud", 9600),
        ("9600,0,3,0,1,1,0,100,60", "escape_char", 26),
        ("9600,128,3,0,1,1,0,100,60", "escape_char", 26),
        ("9600,26,255,0,1,1,0,100,60", "escape_count", 3),
        ("9600,26,3,4,1,1,0,100,60", "mode", 0),
        ("9600,26,3,0,2,1,0,100,60", "verbose", 1),
        ("9600,26,3,0,1,7,0,100,60", "echo", 1),
        ("9600,26,3,0,1,1,9,100,60", "ignore_rx", 0),
        ("9600,282,3,0,1,1,0,100,60", "escape_char", 26),  # atoi into a byte: 282 -> 26
        ("9600,26,3,0,1,1,0,300,60", "max_filesize_mb", 44),  # 300 & 0xFF
    ],
)
def test_corrections(text, field, value):
    parsed = parse_config_report(text)
    assert getattr(parsed.config, field) == value
    assert [c.field for c in parsed.corrections] == [field]


def test_limits_accepted_unchanged():
    parsed = parse_config_report("300,127,254,3,0,0,1,0,0")
    assert parsed.corrections == ()
    assert parse_config("1000000,1,0,2,1,1,0,255,255").baud == 1_000_000


def test_parse_stops_at_non_digit_and_line_limit():
    assert parse_config("115200,26 ,3,2") == OpenLogConfig(115200, 26, 3, 0, 1, 1, 0, 100, 100)
    assert parse_config("").baud == 9600
    # Only 31 chars are read: "10099" is cut to "1009", then wraps to a byte (1009 & 0xFF).
    assert parse_config("115200,103,214,1,1,1,1,255,10099").max_filenum == 1009 & 0xFF
    # A field longer than 7 chars loses its 8th char; the rest is the next field.
    assert parse_config("123456789,26").escape_char == 9


def test_format_rejects_impossible():
    for cfg in (
        OpenLogConfig(baud=100),
        OpenLogConfig(escape_char=0),
        OpenLogConfig(mode=4),
        OpenLogConfig(max_filenum=256),
        OpenLogConfig(echo=True),
    ):
        with pytest.raises(BuildError):
            format_config(cfg)


configs = st.builds(
    OpenLogConfig,
    st.integers(300, 1_000_000),
    st.integers(1, 127),
    st.integers(0, 254),
    st.integers(0, 3),
    st.integers(0, 1),
    st.integers(0, 1),
    st.integers(0, 1),
    st.integers(0, 255),
    st.integers(0, 255),
)


@settings(max_examples=150, deadline=None)
@given(configs)
def test_config_round_trip(cfg):
    data = check_codec(format_config, parse_config, cfg)
    assert parse_config_report(data).corrections == ()


def test_file_names():
    assert log_file_name(1) == "LOG00001.TXT" and log_file_name(65535) == "LOG65535.TXT"
    with pytest.raises(BuildError):
        log_file_name(65536)
    assert BOOT_SEQUENCE == b"12<"


def test_next_log_file():
    """OpenLog.ino `newLog` at HEAD 140fe56 (lines 294-412)."""
    # Erased EEPROM: start at 0.
    assert next_log_file(0xFFFF, {}).name == "LOG00000.TXT"
    first = next_log_file(0xFFFF, {})
    assert first.eeprom_after == 1 and not first.reused_empty
    # The number is used as stored: HEAD comments out the decrement (line 344, since 52bf9b1)
    assert next_log_file(5, {}).name == "LOG00005.TXT"  # LOG00004.TXT where it decremented
    choice = next_log_file(5, {"LOG00005.TXT": 10})
    assert (choice.name, choice.eeprom_after) == ("LOG00006.TXT", 7)
    # An existing empty file at the number is reused and EEPROM is untouched (lines 370-378);
    # one below the number is not looked at.
    reuse = next_log_file(2, {"LOG00002.TXT": 0})
    assert (reuse.name, reuse.reused_empty, reuse.eeprom_after) == ("LOG00002.TXT", True, 2)
    assert next_log_file(2, {"LOG00001.TXT": 0}).name == "LOG00002.TXT"
    assert next_log_file(65534, {}).error == "!Too many logs:1!"
    assert next_log_file(65532, {"LOG65532.TXT": 1, "LOG65533.TXT": 1}).error == "!Too many logs:2!"


def test_rotate_wraps_past_max_filenum_and_takes_the_file_blindly():
    """OpenLog.ino HEAD 140fe56 `newLog`: in MODE_ROTATE a number above setting_max_filenumber
    becomes 0 (lines 329-332), the name is taken without the existence search (lines 348-353)
    and number+1 stored; appendFile opens it O_TRUNC (lines 465-471)."""
    rotate = next_log_file(3, {"LOG00000.TXT": 100, "LOG00002.TXT": 5}, mode=MODE_ROTATE,
                           max_filenum=2)
    assert (rotate.name, rotate.eeprom_after, rotate.truncate) == ("LOG00000.TXT", 1, True)
    same = next_log_file(2, {"LOG00002.TXT": 5}, mode=MODE_ROTATE, max_filenum=2)
    assert (same.name, same.eeprom_after, same.reused_empty) == ("LOG00002.TXT", 3, False)
    assert next_log_file(0xFFFF, {}, mode=MODE_ROTATE, max_filenum=0).name == "LOG00000.TXT"
    assert next_log_file(65534, {}, mode=MODE_ROTATE, max_filenum=9).error == "!Too many logs:1!"
    assert not next_log_file(3, {}).truncate
    with pytest.raises(BuildError):
        next_log_file(3, {}, mode=MODE_ROTATE, max_filenum=256)


def test_escape_detector_rules():
    d = EscapeDetector(26, 3)
    assert not d.feed(b"\x1a\x1a") and d.feed(b"\x1a")  # consecutive across chunks
    d = EscapeDetector(26, 3)
    assert not d.feed(b"\x1a\x1a") and not d.feed(b"x\x1a\x1a\x1a")  # first byte not esc: reset
    d = EscapeDetector(26, 3)
    assert not d.feed(b"\x1a\x1aA\x1a")  # interrupted
    assert d.feed(b"\x1a\x1a")  # 1 (from the last chunk) + 2
    d = EscapeDetector(26, 3)
    assert d.feed(b"\x1a\x1a\x1aAT+")  # count reached inside the chunk: scan stops
    d = EscapeDetector(26, 3)
    d.feed(b"\x1a\x1a")
    d.reset()
    assert not d.feed(b"\x1a")
    assert not any(EscapeDetector(26, 0).feed(b"\x1a" * 10) for _ in range(3))


def test_fuzz_only_protocol_errors():
    rng = random.Random(99)
    for _ in range(300):
        data = bytes(rng.choice(b"0123456789,,,\r\nx\x1a") for _ in range(rng.randrange(60)))
        for target in fuzz_targets().values():
            try:
                target(data)
            except ProtocolError:
                pass
