"""Vn100Framer: mixed streams, any chunking, garbage splicing, bit flips, truncation, accounting."""

from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.stream import BadData
from protocols.vn100 import AsciiFrame, BinaryFrame, Vn100Framer, build_ascii, build_binary
from protocols.vn100.registers import error_reply, write_binary_output
from tests.protocols.test_vn100_common import GOLDEN_0009

F32 = st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-99, max_value=99)


def run(stream: bytes, cuts: list[int], framer: Vn100Framer | None = None) -> tuple[list, Vn100Framer]:
    framer = framer or Vn100Framer()
    out: list = []
    edges = sorted({0, len(stream), *(c % (len(stream) + 1) for c in cuts)})
    for a, b in zip(edges, edges[1:], strict=False):
        out.extend(framer.feed(stream[a:b]))
    out.extend(framer.flush())
    return out, framer


def good(out: list) -> list[bytes]:
    return [item.raw for item in out if isinstance(item, BinaryFrame | AsciiFrame)]


frames = st.one_of(
    st.tuples(F32, F32, F32).map(lambda v: build_binary({"yaw_pitch_roll": v, "time_startup": 7})),
    st.tuples(F32, F32, F32, F32, F32, F32, F32, F32, F32).map(
        lambda v: build_binary({"yaw_pitch_roll": v[:3], "angular_rate": v[3:6], "accel": v[6:]})),
    st.lists(F32, min_size=12, max_size=12).map(lambda v: build_ascii("VNYMR", v)),
    st.just(GOLDEN_0009),
    st.just(error_reply(12)),
    st.just(write_binary_output(1, 2, 8, 1, 0x0128)),
)
garbage = st.lists(st.sampled_from([0xFA, 0x24, 0x01, 0x09, 0x0D, 0x0A, 0x2A, 0x00, 0x41, 0x2C]) | st.integers(0, 255),
                   max_size=30).map(bytes)


def test_mixed_stream_byte_by_byte() -> None:
    ymr = build_ascii("VNYMR", [1.0] * 12)
    stream = b"junk" + GOLDEN_0009 + ymr + GOLDEN_0009 + error_reply(3)
    out, framer = run(stream, list(range(len(stream))))
    assert good(out) == [GOLDEN_0009, ymr, GOLDEN_0009, error_reply(3)]
    assert b"".join(item.raw for item in out) == stream
    assert framer.counters.frames == 4 and framer.bytes_skipped == 4
    binary = [item for item in out if isinstance(item, BinaryFrame)]
    assert binary[0].values["time_startup"] == 43_000_006_000 and binary[0].fields == (0x0009,)
    ascii_frames = [item for item in out if isinstance(item, AsciiFrame)]
    assert ascii_frames[0].kind == "VNYMR" and ascii_frames[0].content == (1.0,) * 12


@settings(max_examples=120, deadline=None)
@given(st.lists(st.tuples(garbage, frames), min_size=1, max_size=6), garbage, st.lists(st.integers(0, 2000)))
def test_spliced_garbage_loses_no_frame(parts: list, tail: bytes, cuts: list[int]) -> None:
    stream = b"".join(g + f for g, f in parts) + tail
    out, framer = run(stream, cuts)
    assert b"".join(item.raw for item in out) == stream
    got = good(out)
    expected = [f for _, f in parts]
    # every good frame comes out, in order; garbage may at most add frames of its own
    it = iter(got)
    assert all(any(g == f for g in it) for f in expected)
    assert framer.counters.frames == len(got)
    assert sum(len(i.raw) for i in out if isinstance(i, BadData)) == framer.bytes_skipped


@settings(max_examples=60, deadline=None)
@given(frames, st.data())
def test_bit_flip_never_yields_the_original(frame: bytes, data: st.DataObject) -> None:
    bit = data.draw(st.integers(0, len(frame) * 8 - 1))
    bad = bytearray(frame)
    bad[bit // 8] ^= 1 << (bit % 8)
    after = build_binary({"accel": (1.0, 2.0, 3.0)})  # not a value `frames` can draw
    out, _ = run(bytes(bad) + after, data.draw(st.lists(st.integers(0, 200), max_size=5)))
    assert frame not in good(out)
    assert good(out)[-1] == after  # the good frame behind the corrupt one survives


def test_corrupt_length_does_not_swallow_next_frame() -> None:
    bad = bytearray(build_binary({"accel": (0.0, 0.0, -9.8)}))
    bad[2] = 0xFF  # the mask now claims a far longer packet
    bad[3] = 0x7F
    stream = bytes(bad) + GOLDEN_0009 + GOLDEN_0009
    out, framer = run(stream, [])
    assert good(out) == [GOLDEN_0009, GOLDEN_0009]
    # with the configured layouts the good frames come out without waiting for a flush
    framer = Vn100Framer(layouts=[(0x01, (0x0009,))])
    live = list(framer.feed(stream))
    assert good(live) == [GOLDEN_0009, GOLDEN_0009]


def test_checksum_failure_is_counted_and_resumes_after_sync() -> None:
    bad = bytearray(GOLDEN_0009)
    bad[10] ^= 0x40
    out, framer = run(bytes(bad) + GOLDEN_0009, [])
    assert framer.checksum_failures == 1
    assert good(out) == [GOLDEN_0009]
    assert isinstance(out[0], BadData) and out[0].raw == bytes(bad)


@settings(max_examples=60, deadline=None)
@given(frames, st.data())
def test_truncated_frame_reported_by_flush(frame: bytes, data: st.DataObject) -> None:
    cut = data.draw(st.integers(1, len(frame) - 1))
    framer = Vn100Framer()
    out = list(framer.feed(GOLDEN_0009 + frame[:cut]))
    assert good(out) == [GOLDEN_0009]
    assert framer.pending == cut
    tail = list(framer.flush())
    assert [i.raw for i in tail] == [frame[:cut]]
    assert isinstance(tail[0], BadData) and "truncated" in tail[0].reason
    assert framer.truncations == 1 and framer.pending == 0


def test_overlong_sentence_does_not_stall() -> None:
    stream = b"$VNYMR," + b"1" * 400 + GOLDEN_0009
    framer = Vn100Framer()
    out = list(framer.feed(stream))
    assert good(out) == [GOLDEN_0009]
    assert framer.pending == 0
    stream = b"$" + b"A" * 300
    out = list(framer.feed(stream))
    assert framer.pending < 256 and b"".join(i.raw for i in out) == stream[: len(stream) - framer.pending]
