"""Timer1 input capture and Timer0/Timer2 fast-PWM compare outputs."""

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.timers import PwmOutputs, Timer1Capture
from protocols.pwm import FLIGHT_TIMER0


def test_capture_tick_is_1us_at_8mhz_and_wraps_at_16_bits():
    t = Timer1Capture(8_000_000, 8)
    assert t.edge(8 * 1234, 1) == 1234
    assert t.edge(8 * 1300, 0) is None  # ICES1 selects rising edges only
    assert t.edge(8 * (65536 + 7), 1) == 7  # wrapped


def test_falling_edge_select():
    t = Timer1Capture(8_000_000, 8, capture_rising=False)
    assert t.edge(800, 1) is None
    assert t.edge(1600, 0) == 200


def test_pwm_frequency_is_488_hz_at_8mhz_n64():
    p = PwmOutputs(8_000_000, 64)
    assert p.frequency == (8_000_000, 16384)  # 488.28125 Hz


def test_ocr_update_takes_effect_at_next_bottom():
    p = PwmOutputs(8_000_000, 64)
    eff = p.write(0, 100, 5000)
    assert eff == 16384
    assert p.ocr_at(0, 16383) == 0 and p.ocr_at(0, 16384) == 100
    assert p.write(0, 100, 20000) is None  # unchanged value: no update


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 255), st.integers(1, 5))
def test_edges_match_protocols_pwm(ocr, periods):
    p = PwmOutputs(8_000_000, 64)
    p.write(1, ocr, 0)
    t0 = p.period_cycles
    mine = [(c * 125, lvl) for c, lvl in p.edges(1, t0, t0 + periods * p.period_cycles)]
    ref = [(e.t_ns, e.level) for e in FLIGHT_TIMER0.edges(ocr, t0 * 125, periods)]
    # protocols.pwm ends a train with the last falling edge; ours stops at the window end
    assert mine == ref[: len(mine)]
    assert len(mine) in (len(ref), 1)
