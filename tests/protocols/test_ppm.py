from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.edges import Edge
from protocols.errors import BuildError, ProtocolError
from protocols.ppm import (
    ARDUPILOT_RULES,
    BETAFLIGHT_RULES,
    DEFAULT_RULES,
    MULTIWII_RULES,
    PpmDecodeRules,
    PpmEdgeDecoder,
    PpmFormat,
    PpmFrame,
    PpmRejected,
    edges_from_bytes,
    encode_frame,
    encode_stream,
    fuzz_targets,
)

WIDTHS = [1000, 1500, 2000, 1200, 1100, 1900, 1500]
FMT = PpmFormat()
LOOSE = PpmDecodeRules(min_channels=1, max_channels=12, min_width_us=300, max_width_us=2700)


def decode(edges, rules=DEFAULT_RULES, end=None, measure_level=1):
    d = PpmEdgeDecoder(rules, measure_level)
    out = list(d.feed(edges))
    if end is not None:
        out += list(d.idle(end))
    return d, out


def test_encode_frame_shape():
    edges = encode_frame(WIDTHS, FMT, 1000)
    assert len(edges) == 2 * 8
    assert edges[0] == Edge(1000, 0) and edges[1] == Edge(301_000, 1)  # idle high, low separator
    assert edges[2].t_ns - edges[0].t_ns == 1_000_000
    inv = encode_frame(WIDTHS, PpmFormat(idle_high=False), 0)
    assert inv[0] == Edge(0, 1) and inv[1] == Edge(300_000, 0)


@pytest.mark.parametrize(
    "widths",
    [[0] + WIDTHS[1:], [-5] + WIDTHS[1:], [300] + WIDTHS[1:], [3200] * 7, WIDTHS[:6], [1.5] * 7],
)
def test_encode_rejects(widths):
    with pytest.raises(BuildError):
        encode_frame(widths, FMT, 0)


def test_first_frame_needs_a_sync_gap_then_all_decode():
    d, out = decode(encode_stream([WIDTHS] * 4, FMT, 0), end=10**9)
    assert [f.widths_us for f in out] == [tuple(WIDTHS)] * 3
    assert out[0].t_ns == FMT.frame_ns + 300_000  # first rising edge after the gap
    assert d.frames == 3 and d.rejected == 0


@st.composite
def ppm_case(draw):
    channels = draw(st.integers(1, 12))
    sep = draw(st.sampled_from([300, 400]))
    widths = draw(st.lists(st.integers(sep + 1, 2600), min_size=channels, max_size=channels))
    gap = draw(st.integers(2701, 9000))
    fmt = PpmFormat(
        frame_ns=(sum(widths) + gap) * 1000,
        separator_ns=sep * 1000,
        idle_high=draw(st.booleans()),
        channels=channels,
    )
    return fmt, widths


@settings(max_examples=150, deadline=None)
@given(ppm_case(), st.integers(0, 1), st.integers(0, 10**12))
def test_round_trip(case, measure_level, t0):
    fmt, widths = case
    edges = encode_stream([widths] * 3, fmt, t0)
    d, out = decode(edges, LOOSE, end=edges[-1].t_ns + 10**8, measure_level=measure_level)
    assert [f.widths_us for f in out] == [tuple(widths)] * 2
    assert [f.widths_ns for f in out] == [tuple(w * 1000 for w in widths)] * 2


def test_missing_edge_rejects_frame_and_resyncs():
    edges = encode_stream([WIDTHS] * 4, FMT, 0)
    for lost in (21, 22):  # a rising and a falling edge inside frame 2
        d, out = decode(edges[:lost] + edges[lost + 1 :], end=10**9)
        assert [type(o) for o in out] == [PpmRejected, PpmFrame, PpmFrame]
        assert out[0].reason == "missing edge" and d.rejected == 1 and d.frames == 2


REJECTING = PpmDecodeRules(invalid_pulse="reject")  # ArduPilot's bounds, Betaflight's verdict


def test_extra_edge_pair_splits_a_channel():
    edges = encode_stream([WIDTHS] * 4, FMT, 0)
    t = edges[21].t_ns + 50_000  # edges[21] is a rising edge (end of a separator)
    glitch = edges[:22] + [Edge(t, 0), Edge(t + 2000, 1)] + edges[22:]
    # ArduPilot skips the 52 us runt and takes the rest of the channel as the channel
    d, out = decode(glitch, end=10**9)
    assert [type(o) for o in out] == [PpmFrame] * 3
    assert out[0].widths_ns[2] == (WIDTHS[2] - 52) * 1000
    d, out = decode(glitch, REJECTING, end=10**9)
    assert [type(o) for o in out] == [PpmRejected, PpmFrame, PpmFrame]
    assert out[0].reason == "pulse out of range"


def test_single_extra_edge_rejects_frame():
    edges = encode_stream([WIDTHS] * 4, FMT, 0)
    d, out = decode(edges[:21] + [Edge(edges[20].t_ns + 10, 1)] + edges[21:], end=10**9)
    assert isinstance(out[0], PpmRejected) and d.frames == 2


def test_out_of_range_pulse_per_rules():
    frames = [WIDTHS, [650] + WIDTHS[1:], WIDTHS, WIDTHS]
    edges = encode_stream(frames, FMT, 0)
    _, out = decode(edges, REJECTING, end=10**9)
    assert isinstance(out[0], PpmRejected) and out[0].reason == "pulse out of range"
    assert out[0].widths_ns[0] == 650_000
    _, out = decode(edges, ARDUPILOT_RULES, end=10**9)
    assert out[0].widths_us == tuple(WIDTHS[1:])
    _, out = decode(edges, MULTIWII_RULES, end=10**9)
    assert out[0].widths_ns[0] is None and out[0].widths_us[1:] == tuple(WIDTHS[1:])


def test_jitter_is_measured_not_filtered():
    edges = encode_stream([WIDTHS] * 3, FMT, 0)
    jittered = [Edge(e.t_ns + (3000 if i % 4 == 1 else 0), e.level) for i, e in enumerate(edges)]
    _, out = decode(jittered, end=10**9)
    assert len(out) == 2 and all(isinstance(o, PpmFrame) for o in out)
    assert any(f.widths_ns != tuple(w * 1000 for w in WIDTHS) for f in out)
    assert all(
        abs(a - w * 1000) <= 3000 for f in out for a, w in zip(f.widths_ns, WIDTHS, strict=True)
    )


def test_min_channels_and_expected():
    fmt4 = PpmFormat(channels=4)
    _, out = decode(encode_stream([WIDTHS[:4]] * 3, fmt4, 0), ARDUPILOT_RULES, end=10**9)
    assert all(o.reason == "too few channels" for o in out)
    rules7 = PpmDecodeRules(expected_channels=7)
    _, out = decode(encode_stream([WIDTHS] * 2, FMT, 0), rules7, end=10**9)
    assert isinstance(out[0], PpmFrame)


def frames_of(*counts_and_widths):
    """Edges of consecutive 22.5 ms frames, each (count, widths) repeated count times."""
    edges, k = [], 0
    for count, widths in counts_and_widths:
        fmt = PpmFormat(channels=len(widths))
        for _ in range(count):
            edges += encode_frame(widths, fmt, k * FMT.frame_ns)
            k += 1
    return edges


def test_ardupilot_skips_a_bad_pulse_and_publishes_the_frame_shifted():
    """AP_RCProtocol_PPMSum::process_pulse (ArduPilot 083c2710,
    libraries/AP_RCProtocol/AP_RCProtocol_PPMSum.cpp lines 52-59): a width outside 700..2300 us
    is not stored and `_channel_counter` does not advance; at the sync the frame is published
    if it has MIN_RCIN_CHANNELS = 5 (lines 36-38)."""
    for bad in (2400, 500):  # too long a pulse; a runt
        widths = [1000, 1500, bad, 1200, 1100, 1900, 1500]
        _, out = decode(frames_of((1, WIDTHS), (1, widths), (1, WIDTHS)), end=10**11)
        assert [o.widths_us for o in out] == [(1000, 1500, 1200, 1100, 1900, 1500), tuple(WIDTHS)]
    two_bad = [1000, 2400, 1500, 2400, 1100, 1900, 1500]  # 5 left: still published
    three_bad = [1000, 2400, 1500, 2400, 1100, 2400, 1500]  # 4 left: not
    _, out = decode(frames_of((1, WIDTHS), (1, two_bad), (1, three_bad), (1, WIDTHS)), end=10**11)
    assert out[0].widths_us == (1000, 1500, 1100, 1900, 1500)
    assert isinstance(out[1], PpmRejected) and out[1].reason == "too few channels"


def test_betaflight_publishes_its_first_frame_at_the_27th():
    """ppmEdgeCallback (Betaflight 0094ad7e, src/main/drivers/rx/rx_pwm.c): at each sync a count
    equal to the previous frame's counts `stableFramesSeenCount` up to
    PPM_STABLE_FRAMES_REQUIRED_COUNT = 25, and only at the next such sync sets `numChannels`;
    a frame is published when `pulseIndex == numChannels && tracking`."""
    # 31 frames: 30 complete ones (the first has no gap before it)
    d, out = decode(encode_stream([WIDTHS] * 31, FMT, 0), BETAFLIGHT_RULES, end=10**11)
    assert [isinstance(o, PpmFrame) for o in out] == [False] * 26 + [True] * 4
    assert {o.reason for o in out[:26]} == {"channel count not locked"}


def test_betaflight_keeps_its_locked_count_through_a_glitch_frame():
    """rx_pwm.c (Betaflight 0094ad7e) `ppmEdgeCallback`: a count different from the previous
    frame's only resets `stableFramesSeenCount` (`else { ppmDev.stableFramesSeenCount = 0; }`);
    `numChannels` keeps its locked value, so the next 7-channel frame is published again."""
    six = WIDTHS[:6]
    _, out = decode(frames_of((31, WIDTHS), (1, six), (12, WIDTHS)), BETAFLIGHT_RULES, end=10**11)
    published = [isinstance(o, PpmFrame) for o in out]
    assert published == [False] * 26 + [True] * 4 + [False] + [True] * 12
    assert out[30].reason == "channel count is not the locked one"
    # a glitch frame with a bad pulse likewise costs only itself
    bad = [1000, 1500, 2400, 1200, 1100, 1900, 1500]
    _, out = decode(frames_of((31, WIDTHS), (1, bad), (3, WIDTHS)), BETAFLIGHT_RULES, end=10**11)
    assert [isinstance(o, PpmFrame) for o in out][26:] == [True] * 4 + [False] + [True] * 3
    # a new count is learnt as the first was: 27 frames of it
    eight = WIDTHS + [1500]
    _, out = decode(frames_of((31, WIDTHS), (30, eight)), BETAFLIGHT_RULES, end=10**11)
    assert [len(o.widths_ns) for o in out if isinstance(o, PpmFrame)] == [7] * 4 + [8] * 4


def test_multiwii_keeps_twelve_channels_of_a_ppm_sum_stream():
    """MultiWii e957a70 def.h lines 1860-1866: RC_CHANS is 12 when SERIAL_SUM_PPM is defined;
    RX.cpp `rxInt` (lines 286-298) stores a pulse only while `chan < RC_CHANS`."""
    twelve = [1000 + 50 * k for k in range(12)]
    fourteen = twelve + [1500, 1500]
    fmt = PpmFormat(frame_ns=25_000_000, channels=12)
    _, out = decode(encode_stream([twelve] * 3, fmt, 0), MULTIWII_RULES, end=10**9)
    assert [o.widths_us for o in out] == [tuple(twelve)] * 2
    fmt14 = PpmFormat(frame_ns=28_000_000, channels=14)
    _, out = decode(encode_stream([fourteen] * 3, fmt14, 0), MULTIWII_RULES, end=10**9)
    assert [o.widths_us for o in out] == [tuple(twelve)] * 2


def test_ardupilot_publishes_at_max_channels():
    rules = PpmDecodeRules(max_channels=5)
    _, out = decode(encode_stream([WIDTHS] * 3, FMT, 0), rules, end=10**9)
    assert [f.widths_us for f in out] == [tuple(WIDTHS[:5])] * 2


def test_sync_threshold_inclusive_vs_exclusive():
    # A gap period of exactly 2700 us syncs ArduPilot (>=) but not Betaflight (>).
    widths = [1000] * 4
    fmt = PpmFormat(frame_ns=6_700_000, channels=4)
    edges = encode_stream([widths] * 3, fmt, 0)
    _, out = decode(edges, PpmDecodeRules(min_channels=4), end=10**9)
    assert len(out) == 2
    _, out = decode(edges, PpmDecodeRules(min_channels=4, sync_inclusive=False), end=10**9)
    assert out == []


def test_widths_us_are_exact():
    f = PpmFrame(0, (1_500_500,))
    assert f.widths_us == (Fraction(30010, 20),)


def test_fuzz_only_protocol_errors():
    import random

    rng = random.Random(1234)
    targets = fuzz_targets()
    good = bytes(b for e in encode_stream([WIDTHS] * 3, FMT, 0) for b in (0, 0))
    for _ in range(150):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        for target in targets.values():
            try:
                target(data)
                target(good[: rng.randrange(len(good))] + data)
            except ProtocolError:
                pass
    assert len(edges_from_bytes(b"\x00\x10\x80\x10\xff\xff")) == 3
