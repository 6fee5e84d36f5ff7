"""PPM decoder task on Timer1 captures (Betaflight rules, WIRE_FORMATS §3)."""

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.cycles import default_costs
from firmware_model.ppm_decoder import PpmDecoder
from firmware_model.timers import Timer1Capture
from protocols.ppm import (
    BETAFLIGHT_RULES,
    RX31D_FORMAT,
    PpmDecodeRules,
    PpmEdgeDecoder,
    PpmFrame,
    encode_stream,
)
from tests.protocols.test_ppm import frames_of

F = 8_000_000


def make():
    dec = PpmDecoder(f_cpu_hz=F, timer1_prescaler=8, channels=7, costs=default_costs())
    return dec, Timer1Capture(F, 8)


def feed(dec, timer, edges, offset_cycles=0):
    for e in edges:
        icr = timer.edge(e.t_ns // 125 + offset_cycles, e.level)
        if icr is not None:
            dec.capture(icr)


def stream(frames, t0_ns=0):
    """Edges of `frames` with one lead-in frame (the decoder's first gap) and one trailing frame
    (whose first edge ends the last frame's gap), so every frame of `frames` can be delivered."""
    pad = [1500] * 7
    return encode_stream([pad, *frames, pad], RX31D_FORMAT, t0_ns)


widths = st.lists(st.integers(1000, 2000), min_size=7, max_size=7)


@settings(max_examples=60, deadline=None)
@given(st.lists(widths, min_size=2, max_size=5), st.integers(0, 1 << 20))
def test_clean_frames_decode_exactly_to_1us(frames, offset):
    dec, timer = make()
    feed(dec, timer, stream(frames, 1_000_000), offset)
    # a frame is delivered at the first edge after its gap
    assert dec.frames_ok == len(frames)
    dec.poll(0)
    assert dec.channels_us == tuple(frames[-1])
    assert dec.frames_rejected == 0


def test_frames_across_the_16bit_wrap():
    dec, timer = make()
    frames = [[1100, 1200, 1300, 1400, 1500, 1600, 1700]] * 6
    # start 30 ms before TCNT1 wraps (65.536 ms at 1 us per tick)
    feed(dec, timer, stream(frames, 35_000_000 - 22_500_000))
    assert dec.frames_ok == 6 and dec.frames_rejected == 0
    dec.poll(0)
    assert dec.channels_us == tuple(frames[0])


def test_missing_edge_rejects_that_frame_only():
    dec, timer = make()
    frames = [[1200] * 7] * 4
    edges = stream(frames)
    per = len(edges) // 6
    del edges[2 * per + 5: 2 * per + 7]  # a falling/rising pair of frame 2 lost: 6 channels
    feed(dec, timer, edges)
    assert dec.frames_rejected >= 1
    assert dec.frames_ok == 3  # frames 1, 3 and 4


def test_extra_edge_rejects_that_frame():
    dec, timer = make()
    frames = [[2000] * 7] * 3
    edges = stream(frames)
    rises = [e for e in edges if e.level == 1]
    t = rises[8 + 3].t_ns + 1_000_000  # a glitch in the middle of channel 4 of frame 1
    from protocols.edges import Edge
    edges += [Edge(t, 0), Edge(t + 100_000, 1)]
    edges.sort(key=lambda e: e.t_ns)
    feed(dec, timer, edges)
    assert dec.frames_rejected == 1 and dec.frames_ok == 2


def test_out_of_range_pulse_discards_the_frame():
    dec, timer = make()
    frames = [[1500] * 7, [1500, 1500, 2400, 1500, 1500, 1500, 1500], [1500] * 7, [1500] * 7]
    feed(dec, timer, stream(frames))
    assert dec.pulses_invalid == 1
    assert dec.frames_ok == 3


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-3, 3), min_size=64, max_size=64))
def test_jitter_of_a_few_us_is_within_the_jitter(jitter):
    from protocols.edges import Edge
    dec, timer = make()
    frames = [[1500] * 7] * 3
    edges = stream(frames)
    edges = [Edge(e.t_ns + 1000 * jitter[i % 64] + 10_000, e.level) for i, e in enumerate(edges)]
    feed(dec, timer, edges)
    assert dec.frames_ok == 3
    dec.poll(0)
    assert all(abs(w - 1500) <= 7 for w in dec.channels_us)


def test_loss_declared_after_the_timeout():
    dec, timer = make()
    feed(dec, timer, stream([[1500] * 7]))
    dec.poll(60_000)  # ticks of 1 us
    assert not dec.lost
    dec.poll(60_000 + 100_000)
    assert not dec.lost  # exactly the timeout: not yet
    dec.poll(60_000 + 100_001)
    assert dec.lost and dec.losses == 1


def test_cycles_per_path():
    c = default_costs().cycles
    dec = PpmDecoder(f_cpu_hz=F, timer1_prescaler=8, channels=7, costs=default_costs())
    t = 0
    assert dec.capture(t) == c("ppm_isr_first")
    t += 1500
    assert dec.capture(t) == c("ppm_isr_unsynced")
    t += 5000
    assert dec.capture(t & 0xFFFF) == c("ppm_isr_sync_unsynced")
    for _ in range(7):
        t += 1500
        assert dec.capture(t & 0xFFFF) == c("ppm_isr_store")
    t += 5000
    assert dec.capture(t & 0xFFFF) == c("ppm_isr_sync_accept") + 7 * c("ppm_isr_copy_channel")
    assert dec.poll(0) == c("ppm_poll_new_frame") + 7 * c("ppm_poll_copy_channel")
    assert dec.poll(10) == c("ppm_poll_idle")
    t += 100  # too short a pulse: the frame in progress is dropped
    assert dec.capture(t & 0xFFFF) == c("ppm_isr_reject")
    t += 5000
    assert dec.capture(t & 0xFFFF) == c("ppm_isr_sync_unsynced")
    t += 1500
    dec.capture(t & 0xFFFF)
    t += 5000
    assert dec.capture(t & 0xFFFF) == c("ppm_isr_sync_reject")  # one pulse, not seven
    assert dec.poll(200_000) == c("ppm_poll_loss") and dec.lost
    assert dec.poll(200_001) == c("ppm_poll_idle_lost")


def test_channel_count_scales_the_frame_copies():
    c = default_costs().cycles
    d5 = PpmDecoder(f_cpu_hz=F, timer1_prescaler=8, channels=5, costs=default_costs())
    d9 = PpmDecoder(f_cpu_hz=F, timer1_prescaler=8, channels=9, costs=default_costs())
    assert d9.isr_sync_accept_cycles - d5.isr_sync_accept_cycles == 4 * c("ppm_isr_copy_channel")
    assert d9.poll_new_frame_cycles - d5.poll_new_frame_cycles == 4 * c("ppm_poll_copy_channel")
    # 16 MHz with /8: ticks are half microseconds, one right shift per channel more
    d16 = PpmDecoder(f_cpu_hz=16_000_000, timer1_prescaler=8, channels=7, costs=default_costs())
    assert d16.poll_new_frame_cycles == (c("ppm_poll_new_frame")
                                         + 7 * (c("ppm_poll_copy_channel") + c("shift16_bit")))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(750, 2250), min_size=7, max_size=7),
       st.sampled_from([(16_000_000, 8), (8_000_000, 64), (12_000_000, 8)]))
def test_poll_converts_ticks_to_us_at_any_clock(ticks, clock):
    # the poll's inline conversion is ticks_to_us per channel (not only the 1 tick = 1 us case)
    f, prescaler = clock
    dec = PpmDecoder(f_cpu_hz=f, timer1_prescaler=prescaler, channels=7, costs=default_costs())
    dec.frame_ticks = list(ticks)
    dec.frame_counter = 1
    dec.poll(0)
    assert dec.channels_us == tuple(dec.ticks_to_us(t) for t in ticks)


# Betaflight's pulse and frame rules with the count fixed at 7 instead of learnt
BETAFLIGHT_FIXED_7 = PpmDecodeRules(sync_gap_us=2700, sync_inclusive=False, min_width_us=750,
                                    max_width_us=2250, min_channels=7, max_channels=7,
                                    invalid_pulse="reject", overflow="reject")


def test_the_firmware_decodes_as_betaflight_with_its_count_fixed_not_learnt():
    """The firmware's decoder against Betaflight's (rx_pwm.c `ppmEdgeCallback`, Betaflight
    0094ad7e; protocols.ppm.BETAFLIGHT_RULES) on one stream with a 6-channel frame, an
    out-of-range pulse, an 8-channel frame and a runt: it accepts exactly the frames
    Betaflight's rules accept with the count fixed at 7, and differs from Betaflight on purpose
    in one place: Betaflight learns the count, publishing nothing until the 27th frame of one
    count (PPM_STABLE_FRAMES_REQUIRED_COUNT 25), where the firmware's count is the build's
    7 (DelTang SumPPM is always 7 channels) and it accepts from the first complete frame."""
    good = [1100, 1200, 1300, 1400, 1500, 1600, 1700]
    edges = frames_of((31, good), (1, good[:6]), (5, good), (1, [1100, 1200, 2400, 1400, 1500,
                       1600, 1700]), (3, good), (1, good + [1500]), (3, good),
                      (1, [1100, 500, 1300, 1400, 1500, 1600, 1700]), (3, good), (1, good))
    dec, timer = make()
    accepted = []
    for e in edges:
        icr = timer.edge(e.t_ns // 125, e.level)
        if icr is not None:
            before = dec.frames_ok
            dec.capture(icr)
            if dec.frames_ok != before:
                accepted.append(tuple(dec.frame_ticks))
    fixed = [o for o in PpmEdgeDecoder(BETAFLIGHT_FIXED_7).feed(edges)]
    betaflight = [o for o in PpmEdgeDecoder(BETAFLIGHT_RULES).feed(edges)]
    assert len(fixed) == len(betaflight) == 48  # every complete frame (all but the first), judged
    as_us = [tuple(int(w) for w in o.widths_us) for o in fixed if isinstance(o, PpmFrame)]
    assert accepted == as_us and len(accepted) == 44  # the four faulty frames rejected
    ok_fixed = [isinstance(o, PpmFrame) for o in fixed]
    ok_bf = [isinstance(o, PpmFrame) for o in betaflight]
    assert ok_bf[26:] == ok_fixed[26:]  # once Betaflight has locked its count: the same
    assert ok_fixed[:26] == [True] * 26 and ok_bf[:26] == [False] * 26
