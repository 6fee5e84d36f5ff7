"""The USART receiver sampling model against hand-computed cases and its own consistency."""

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.uart_sampling import (
    ReceiverTiming,
    SenderBaud,
    analyse_link,
    received_byte,
)

AVR_8MHZ_115200 = ReceiverTiming(8_000_000, 8, True)  # 111,111 baud (WIRE_FORMATS §4)
OPENLOG_16MHZ_115200 = ReceiverTiming(16_000_000, 16, True)  # 117,647 baud


def test_rate_error_of_8mhz_avr_against_exact_115200_is_minus_3_5_percent():
    verdict = analyse_link(SenderBaud(115200), AVR_8MHZ_115200)
    assert verdict.rate_error_ppm == -35494  # 111111.1 / 115200 - 1
    assert verdict.data_ok and verdict.stop_ok and verdict.back_to_back_ok


def test_matched_clocks_sample_near_bit_centres():
    rx = ReceiverTiming(8_000_000, 8, True)
    verdict = analyse_link(SenderBaud.of_avr(8_000_000, 8, True), rx)
    assert verdict.rate_error_ppm == 0
    # The middle sample sits 1/16 bit past the centre (half a U2X sample period).
    assert verdict.margin_ppm == 500_000 - 62_500


def test_flight_cpu_to_openlog_is_marginal_but_reads():
    # 111,111 baud into 117,647: the stop bit's middle sample lands 3 % of a bit inside it.
    verdict = analyse_link(SenderBaud.of_avr(8_000_000, 8, True), OPENLOG_16MHZ_115200)
    assert verdict.rate_error_ppm == 58823
    assert verdict.data_ok and verdict.stop_ok
    assert 0 < verdict.margin_ppm < 50_000


def test_8_5_percent_error_breaks_the_link():
    # 8 MHz, normal speed, UBRR 3 gives 125,000 baud for a 115,200 sender (+8.5 %).
    rx = ReceiverTiming(8_000_000, 3, False)
    verdict = analyse_link(SenderBaud(115200), rx)
    assert not verdict.data_ok
    assert verdict.margin_ppm < 0
    misread = [b for b in range(256) if received_byte(SenderBaud(115200), rx, b) != (b, False)]
    assert misread


@settings(max_examples=200, deadline=None)
@given(
    baud=st.sampled_from([9600, 38400, 57600, 115200, 230400]),
    f_cpu=st.sampled_from([8_000_000, 9_600_000, 16_000_000]),
    u2x=st.booleans(),
    ubrr_delta=st.integers(-3, 3),
)
def test_a_clean_verdict_reads_every_byte(baud, f_cpu, u2x, ubrr_delta):
    n = 8 if u2x else 16
    ubrr = max(0, round(f_cpu / (n * baud)) - 1 + ubrr_delta)
    rx = ReceiverTiming(f_cpu, ubrr, u2x)
    verdict = analyse_link(SenderBaud(baud), rx)
    if verdict.data_ok and verdict.stop_ok:
        for b in range(256):
            assert received_byte(SenderBaud(baud), rx, b) == (b, False)
