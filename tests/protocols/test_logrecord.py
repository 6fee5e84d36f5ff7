import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.crc import crc16_xmodem
from protocols.errors import BuildError, ProtocolError
from protocols.logrecord import (
    CTYPES,
    DEFAULT_LAYOUT,
    LogField,
    LogHeaderError,
    LogRecord,
    LogRecordFramer,
    binary_record_size,
    decode_binary,
    decode_card,
    decode_text,
    encode_binary,
    encode_text,
    format_header,
    fuzz_targets,
    parse_header,
)
from protocols.stream import BadData
from tests.protocols.codec_check import check_codec

L = DEFAULT_LAYOUT


def vals(seq, fill=7):
    return [seq] + [fill] * (len(L) - 1)


def test_golden_binary_and_text():
    small = (LogField("seq", "u16", "1"), LogField("x", "s16", "mm"))
    rec = check_codec(
        lambda v: encode_binary(small, v),
        lambda b: list(decode_binary(small, b)),
        [0x0102, -2],
        size=binary_record_size(small),
    )
    body = bytes([4, 0x02, 0x01, 0xFE, 0xFF])
    assert rec == b"\xa5\x5a" + body + crc16_xmodem(body).to_bytes(2, "big")
    assert encode_text(small, [7, -30]) == b"7,-30\r\n"
    assert encode_text(small, {"seq": 0, "x": 5}) == b"0,5\r\n"
    assert format_header(small, "text") == b"#KLOG1,text,seq:u16:1,x:s16:mm\r\n"
    assert binary_record_size(L) == 42


def test_build_errors():
    for bad in ([70000, 0], [0, 40000], [0, 1.5], [0], [0, True]):
        with pytest.raises(BuildError):
            encode_binary((LogField("seq", "u16", "1"), LogField("x", "s16", "mm")), bad)
    for layout in (
        (LogField("x", "u16", "1"),),
        (LogField("seq", "u16", "1"), LogField("a", "f32", "1")),
        (LogField("seq", "u16", "1"), LogField("a,b", "u8", "1")),
        (LogField("seq", "u16", "1"),) + tuple(LogField(f"f{i}", "u32", "1") for i in range(64)),
    ):
        with pytest.raises(BuildError):
            format_header(layout, "bin")
    with pytest.raises(BuildError):
        format_header(L, "csv")


@pytest.mark.parametrize(
    "line",
    [
        b"",
        b"#KLOG2,bin,seq:u16:1",
        b"#KLOG1,hex,seq:u16:1\r\n",
        b"#KLOG1,bin,seq:u16",
        b"#KLOG1,bin,x:u16:1",
        b"#KLOG1,bin\xff",
    ],
)
def test_header_errors(line):
    with pytest.raises(LogHeaderError):
        parse_header(line)


names = st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=6)


@st.composite
def layout_and_values(draw):
    extra = draw(
        st.lists(
            st.tuples(names, st.sampled_from(sorted(CTYPES)), names),
            max_size=12,
            unique_by=lambda t: t[0],
        )
    )
    layout = (LogField("seq", "u16", "1"),) + tuple(LogField("f_" + n, c, u) for n, c, u in extra)
    values = [draw(st.integers(CTYPES[f.ctype][1], CTYPES[f.ctype][2])) for f in layout]
    return layout, values


@settings(max_examples=150, deadline=None)
@given(layout_and_values(), st.sampled_from(["text", "bin"]))
def test_round_trip(case, form):
    layout, values = case
    assert parse_header(format_header(layout, form)) == (form, layout)
    if form == "bin":
        check_codec(
            lambda v: encode_binary(layout, v),
            lambda b: list(decode_binary(layout, b)),
            values,
            size=binary_record_size(layout),
        )
    else:
        check_codec(
            lambda v: encode_text(layout, v), lambda b: list(decode_text(layout, b)), values
        )
    framer = LogRecordFramer(layout, form)
    enc = encode_binary if form == "bin" else encode_text
    stream = enc(layout, values) * 3
    out = [o for i in range(0, len(stream), 5) for o in framer.feed(stream[i : i + 5])]
    assert [o.values for o in out] == [tuple(values)] * 3 and framer.bytes_skipped == 0


def test_every_single_bit_flip_detected():
    rec = encode_binary(L, vals(1234, 99))
    for bit in range(len(rec) * 8):
        bad = bytearray(rec)
        bad[bit // 8] ^= 1 << (bit % 8)
        framer = LogRecordFramer(L, "bin")
        out = list(framer.feed(bytes(bad))) + list(framer.flush())
        assert not any(isinstance(o, LogRecord) for o in out), bit
        assert sum(len(o.raw) for o in out) == len(rec)


@settings(max_examples=120, deadline=None)
@given(
    st.lists(st.binary(max_size=80), min_size=6, max_size=6), st.sampled_from([b"", b"\xa5\x5a*"])
)
def test_garbage_between_records_loses_nothing(garbage, lure):
    records = [encode_binary(L, vals(i, i)) for i in range(6)]
    stream = b"".join(lure + g + r for g, r in zip(garbage, records, strict=True))
    framer = LogRecordFramer(L, "bin")
    out = list(framer.feed(stream)) + list(framer.flush())
    assert [o.seq for o in out if isinstance(o, LogRecord)] == list(range(6))
    assert sum(len(o.raw) for o in out) == len(stream)
    assert framer.bytes_skipped == len(stream) - 6 * 42


def test_text_garbage_lines_and_truncation():
    framer = LogRecordFramer(L, "text")
    stream = encode_text(L, vals(1)) + b"hello\r\n" + encode_text(L, vals(2)) + b"3,4,5"
    out = list(framer.feed(stream))
    assert [type(o) for o in out] == [LogRecord, BadData, LogRecord]
    tail = list(framer.flush())
    assert tail == [BadData(b"3,4,5", "truncated record")] and framer.truncated == 1
    assert decode_text(L, encode_text(L, vals(-0 + 5))) == tuple(vals(5))
    for bad in (b"01,2", b"-0,1", b"+1,2", b"1,,2"):
        with pytest.raises(ProtocolError):
            decode_text((LogField("seq", "u16", "1"), LogField("x", "s8", "1")), bad)


def test_truncated_binary_record_reported():
    framer = LogRecordFramer(L, "bin")
    list(framer.feed(encode_binary(L, vals(1)) + encode_binary(L, vals(2))[:30]))
    tail = list(framer.flush())
    assert len(tail) == 1 and tail[0].reason == "truncated record" and len(tail[0].raw) == 30


@pytest.mark.parametrize("form", ["bin", "text"])
def test_decode_card_split_across_files(form):
    enc = encode_binary if form == "bin" else encode_text
    flight1 = b"".join(enc(L, vals(i)) for i in range(10) if i != 4)  # seq 4 lost
    header1 = format_header(L, form)
    cut = len(header1) + 3 * len(enc(L, vals(0))) + 5  # mid-record
    stream1 = header1 + flight1
    flight2 = b"".join(enc(L, vals(i)) for i in (65534, 65535, 0, 1))  # wraps, no gap
    files = [
        ("LOG00003.TXT", b"boot text\r\n" + format_header(L, form) + flight2 + enc(L, vals(2))[:9]),
        ("LOG00001.TXT", stream1[:cut]),
        ("LOG00002.TXT", stream1[cut:]),
    ]
    card = decode_card(files)
    f1, f2 = card.flights
    assert (f1.records, f1.seq_gaps, f1.missing_records, f1.truncated_tail) == (9, 1, 1, False)
    assert (f2.records, f2.seq_gaps, f2.truncated_tail, f2.file) == (4, 0, True, "LOG00003.TXT")
    assert f2.bytes_skipped == len(b"boot text\r\n") + 9
    split = [r for r in card.records if r.flight == 1][3]
    assert (split.file, split.offset, split.seq) == (
        "LOG00001.TXT",
        len(header1) + 3 * len(enc(L, vals(0))),
        3,
    )
    after = [r for r in card.records if r.flight == 1][4]
    assert after.file == "LOG00002.TXT" and after.offset == len(enc(L, vals(0))) - 5
    assert card.skipped[0].reason == "before header" and card.skipped[0].raw == b"boot text\r\n"
    assert [r.seq for r in card.records if r.flight == 2] == [65534, 65535, 0, 1]


def test_card_without_header_is_reported():
    card = decode_card([("LOG00000.TXT", b"junk"), ("LOG00001.TXT", b"")])
    assert card.flights == () and card.skipped[0].flight == 0 and card.skipped[0].raw == b"junk"


def test_fuzz_only_protocol_errors():
    rng = random.Random(5)
    good = format_header(L, "bin") + b"".join(encode_binary(L, vals(i)) for i in range(4))
    for _ in range(200):
        data = bytearray(
            good if rng.random() < 0.5 else bytes(rng.randrange(256) for _ in range(100))
        )
        for _ in range(rng.randrange(6)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        for target in fuzz_targets().values():
            try:
                target(bytes(data[: rng.randrange(len(data) + 1)]))
            except ProtocolError:
                pass


@settings(max_examples=200, deadline=None)
@given(layout_and_values(), st.data())
def test_decoder_equals_the_construct_struct(case, data):
    """decode_binary unpacks with struct (protocols/logrecord.py `_payload_struct`); the construct
    Struct the encoder uses must read every record with a good CRC to the same values."""
    from protocols.logrecord import payload_size, record_struct

    layout, _values = case
    payload = data.draw(st.binary(min_size=payload_size(layout), max_size=payload_size(layout)))
    body = bytes([payload_size(layout)]) + payload
    record = b"\xa5\x5a" + body + crc16_xmodem(body).to_bytes(2, "big")
    theirs = record_struct(layout).parse(record).body.value.payload
    assert decode_binary(layout, record) == tuple(theirs[f.name] for f in layout)
