"""ATtiny13A ESC model: duty follows the 488 Hz command, timeout, RAM and ISR budgets."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.cycles import default_costs
from firmware_model.esc_attiny13a import ISR_BUDGET_CYCLES, SRAM_BYTES, Attiny13aEsc, EscInputError

PERIOD_NS = 2_048_000  # 8 MHz / (64 * 256)
COSTS = default_costs()
ESC_PWM_PERIOD_NS = 256 * 8 * 1_000_000_000 // 9_400_000 + 1  # slowest RC clock in the test


def _drive(esc, t0, ocrs):
    """Flight-CPU fast PWM: high (OCR+1)*8 us each period; 255 = constantly high."""
    t = t0
    for ocr in ocrs:
        if ocr < 255:
            esc.feed_edge(t, 1)
            esc.feed_edge(t + (ocr + 1) * 8000, 0)
        else:
            esc.feed_edge(t, 1)
        t += PERIOD_NS
    return t


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 254), st.integers(0, 254), st.integers(9_400_000, 9_800_000))
def test_duty_follows_within_one_period(a, b, f_cpu):
    esc = Attiny13aEsc(f_cpu_hz=f_cpu)  # RC oscillator off nominal: the ratio still holds
    t = _drive(esc, 5_000, [a] * 4)
    assert esc.ocr0a == a or a == 0
    t_change = t
    t = _drive(esc, t, [b] * 2)
    esc.advance(t)
    assert esc.ocr0a == b
    if a != b and b != 0:
        ev = [e for e in esc.take_duty_events() if e[0] >= t_change]
        # The ESC can only know the new duty when the first new pulse has ended; its pin-change
        # ISR and the duty division then run, and OCR0A is written at the next Timer0
        # overflow: one ESC PWM period (256 ticks) at most after that.
        # From off (a == 0 is a one-count spike the ESC reads as "no command") it must first
        # re-acquire the period: the documented first-output latency of two rising edges.
        pulses = 1 if a != 0 else 2
        pulse_end = t_change + (pulses - 1) * PERIOD_NS + (b + 1) * 8000
        assert ev and ev[0][1] == b
        compute_ns = (COSTS.cycles("pin_change_isr") + COSTS.cycles("esc_duty_update")) \
            * 1_000_000_000 // f_cpu + 1
        assert ev[0][0] <= pulse_end + compute_ns + ESC_PWM_PERIOD_NS


def test_full_on_and_loss_timeout():
    esc = Attiny13aEsc()
    t = _drive(esc, 0, [100] * 4)
    esc.feed_edge(t, 1)  # then held high: 100 %
    esc.advance(t + PERIOD_NS + 500_000)
    assert esc.ocr0a == 255
    esc.feed_edge(t + 3 * PERIOD_NS, 0)  # wire goes low and stays: command lost
    esc.advance(t + 3 * PERIOD_NS + 6_000_000)
    assert esc.ocr0a == 255
    esc.advance(t + 3 * PERIOD_NS + 6_500_000)  # stated: 29 overflows = 6.0..6.2 ms (+ 1 PWM cycle)
    assert esc.ocr0a == 0
    assert esc.take_duty_events()[-1][1] == 0


def test_first_output_needs_a_full_period():
    esc = Attiny13aEsc()
    esc.feed_edge(1000, 1)
    esc.feed_edge(1000 + 808_000, 0)
    esc.advance(1000 + PERIOD_NS - 1)
    assert esc.duty_events == []
    _drive(esc, 1000 + PERIOD_NS, [100])
    esc.advance(1000 + 2 * PERIOD_NS)
    assert esc.ocr0a == 100


def test_ram_and_isr_budgets():
    esc = Attiny13aEsc()
    assert esc.ram_bytes <= SRAM_BYTES
    c = esc.meter.costs
    assert c.cycles("pin_change_isr") <= ISR_BUDGET_CYCLES
    assert c.cycles("timer_ovf_isr") <= ISR_BUDGET_CYCLES
    t = _drive(esc, 0, [128] * 50)
    load = esc.isr_load(t)
    edges = 100
    assert esc.meter.by_task["pcint"] == edges * c.cycles("pin_change_isr")
    assert 0 < load.ppm < 100_000  # under 10 % of the CPU


def test_bad_input():
    esc = Attiny13aEsc()
    esc.advance(10_000)
    with pytest.raises(EscInputError):
        esc.feed_edge(5_000, 1)
    with pytest.raises(EscInputError):
        esc.feed_edge(20_000, 2)
