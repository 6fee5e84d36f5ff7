"""Log records: the contract's bytes, checked with protocols.logrecord."""

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.cycles import default_costs
from firmware_model.logger import FlightLogger
from protocols.logrecord import (
    DEFAULT_LAYOUT,
    decode_binary,
    decode_text,
    encode_binary,
    encode_text,
    parse_header,
)

RANGES = {"u8": (0, 255), "u16": (0, 65535), "s16": (-32768, 32767), "u32": (0, 2**32 - 1)}
values = st.tuples(*[st.integers(*RANGES[f.ctype]) for f in DEFAULT_LAYOUT[1:]])


@settings(max_examples=100, deadline=None)
@given(values, st.sampled_from(["bin", "text"]), st.integers(0, 65535))
def test_records_are_the_protocols_bytes(vals, form, seq):
    lg = FlightLogger("default", form, 1, default_costs())
    lg.seq = seq
    record, cycles = lg.format(vals)
    full = (seq, *vals)
    if form == "bin":
        assert record == encode_binary(DEFAULT_LAYOUT, full)
        assert decode_binary(DEFAULT_LAYOUT, record) == full
    else:
        assert record == encode_text(DEFAULT_LAYOUT, full)
        assert decode_text(DEFAULT_LAYOUT, record) == full
    assert cycles > 0 and lg.seq == (seq + 1) & 0xFFFF


def test_header_parses():
    for form in ("bin", "text"):
        lg = FlightLogger("default", form, 1, default_costs())
        assert parse_header(lg.header) == (form, tuple(DEFAULT_LAYOUT))


def test_text_costs_more_than_binary():
    vals = (123456, -1234, 567, 17999, -32, 45, 6, 1500, 1500, 1500, 1500, -300, 200, 10,
            120, 130, 140, 150, 1)
    b = FlightLogger("default", "bin", 1, default_costs()).format(vals)
    t = FlightLogger("default", "text", 1, default_costs()).format(vals)
    assert len(t[0]) > len(b[0]) and t[1] > b[1]


def test_decimation():
    lg = FlightLogger("default", "bin", 4, default_costs())
    assert [lg.due() for _ in range(9)] == [True, False, False, False, True, False, False, False,
                                            True]


def test_text_cycles_count_digits_and_signs():
    c = default_costs().cycles
    lg = FlightLogger("default", "text", 1, default_costs())
    lg.seq = 12345  # 5 digits
    vals = [0] * (len(DEFAULT_LAYOUT) - 1)
    vals[0] = 4_000_000_000  # t_ms, u32: 10 digits
    vals[1] = -250  # roll, s16: a sign and 3 digits
    record, cycles = lg.format(vals)
    n16 = 5 + 3 + (len(vals) - 2)  # every other field is a single 0
    assert record.startswith(b"12345,4000000000,-250,0,")
    assert cycles == (c("log_text_record") + n16 * c("log_text_digit16")
                      + 10 * c("log_text_digit32") + c("log_text_minus"))
    _, bin_cycles = FlightLogger("default", "bin", 1, default_costs()).format(vals)
    assert bin_cycles == c("log_bin_record")
    assert lg.write_cycles == c("serial_write")


WRAP = {"u8": 8, "u16": 16, "s16": 16, "u32": 32}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-(1 << 40), 1 << 40), min_size=len(DEFAULT_LAYOUT) - 1,
                max_size=len(DEFAULT_LAYOUT) - 1), st.sampled_from(["bin", "text"]))
def test_out_of_range_values_wrap_as_c_stores_them(vals, form):
    # the binary form packs in-range values directly and wraps the others: both give the
    # bytes of the two's-complement wrap into each field's ctype
    lg = FlightLogger("default", form, 1, default_costs())
    record, _ = lg.format(vals)
    wrapped = [0]
    for v, f in zip(vals, DEFAULT_LAYOUT[1:], strict=True):
        bits = WRAP[f.ctype]
        w = v & ((1 << bits) - 1)
        if f.ctype.startswith("s") and w >> (bits - 1):
            w -= 1 << bits
        wrapped.append(w)
    encode = encode_binary if form == "bin" else encode_text
    assert record == encode(DEFAULT_LAYOUT, tuple(wrapped))
