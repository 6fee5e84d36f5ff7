"""How an AVR USART receiver samples a frame sent at another baud rate.

Two chips on one UART line each derive their bit time from their own clock: the VN-100 sends at
an exact 115,200 baud, the ATmega328P at 8 MHz receives at 111,111 (UBRR 8, U2X), and the
OpenLog's ATmega328 at 16 MHz receives the flight CPU's 111,111 at 117,647 (UBRR 16, U2X)
(WIRE_FORMATS §4). Whether the bytes survive depends on where the receiver's samples land in the
sender's bits, which this module computes exactly, in integers.

Receiver model (ATmega328P datasheet, USART "Data Reception", as simavr's avr_uart.c times it):
the line is sampled 16 times per bit (8 with U2X), each sample period `UBRR+1` CPU clocks. The
first low sample after a high one starts a frame; each bit k (0 = start, 1..8 = data LSB first,
9 = stop) is the majority of samples 8, 9, 10 of that bit (4, 5, 6 with U2X), counting the first
low sample as sample 1 of bit 0. A stop bit read as 0 is a framing error (the data byte is still
delivered; the Arduino core, like OpenLog's SerialPort, does not discard it). The receiver
starts hunting for the next start bit after the middle stop-bit sample, so when it is slower
than the sender and frames come back to back, the next start edge must fall after that moment
or the frame boundary is lost.

The sample clock's phase against the sender's start edge is not known on real hardware; the
model takes the start edge to fall half a sample period before the first low sample (the mean
case) and reports the margin, so a link within a fraction of a sample of failing shows as
marginal rather than as fine. [UNCONFIRMED: datasheet figures not retrieved; the sample
positions are the ones simavr and the datasheet's figure 20-6 describe.]

A sender's baud is an exact ratio `num / den` (an AVR sender's is f_cpu / (8 or 16 * (UBRR+1))).
Time unit: 1 / (2 * num * f_cpu) seconds, so that the sender's bit (2 * f_cpu * den units), the
receiver's sample period (2 * (UBRR+1) * num units) and half a sample are integers.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.errors import FirmwareConfigError

BITS_PER_FRAME = 10  # 8N1: start, 8 data, stop


@dataclass(frozen=True, slots=True)
class ReceiverTiming:
    """An AVR USART receiver: CPU clock, UBRR and U2X."""

    f_cpu_hz: int
    ubrr: int
    u2x: bool

    @property
    def samples_per_bit(self) -> int:
        return 8 if self.u2x else 16

    @property
    def majority_samples(self) -> tuple[int, int, int]:
        return (4, 5, 6) if self.u2x else (8, 9, 10)


@dataclass(frozen=True, slots=True)
class LinkVerdict:
    """What a receiver makes of a sender's frames.

    `data_ok`: at least two of each data bit's three majority samples fall inside that bit, so
    every byte value is read right. `stop_ok`: likewise for the stop bit (no framing errors). `back_to_back_ok`: consecutive frames with no idle between
    them keep their boundaries. `margin_ppm`: the smallest distance of any majority sample from
    an edge of the bit it must read, in millionths of a sender bit (negative when a sample
    lands in the wrong bit).
    """

    data_ok: bool
    stop_ok: bool
    back_to_back_ok: bool
    margin_ppm: int
    rate_error_ppm: int  # receiver baud against sender baud, (rx - tx) / tx


@dataclass(frozen=True, slots=True)
class SenderBaud:
    """A sender's exact baud rate, `num / den` bits per second."""

    num: int
    den: int = 1

    @classmethod
    def of_avr(cls, f_cpu_hz: int, ubrr: int, u2x: bool) -> SenderBaud:
        return cls(f_cpu_hz, (8 if u2x else 16) * (ubrr + 1))


def _bit_units(rx: ReceiverTiming, sender: SenderBaud) -> int:
    return 2 * rx.f_cpu_hz * sender.den


def _sample_times(rx: ReceiverTiming, sender: SenderBaud) -> list[tuple[int, int, int]]:
    """Majority-sample instants of bits 0..9, in module time units from the start edge."""
    period = 2 * (rx.ubrr + 1) * sender.num
    first = period // 2  # start edge half a sample before the first low sample
    n = rx.samples_per_bit
    out = []
    for bit in range(BITS_PER_FRAME):
        out.append(tuple(first + (bit * n + m - 1) * period for m in rx.majority_samples))
    return out


def _check(sender: SenderBaud, rx: ReceiverTiming) -> None:
    if sender.num <= 0 or sender.den <= 0 or rx.f_cpu_hz <= 0 or not 0 <= rx.ubrr <= 4095:
        raise FirmwareConfigError(
            f"UART link needs baud > 0, f_cpu > 0, UBRR 0..4095 (got {sender.num}/{sender.den}"
            f", {rx.f_cpu_hz}, {rx.ubrr})")


def analyse_link(sender: SenderBaud, rx: ReceiverTiming) -> LinkVerdict:
    """Whether `rx` reads frames sent at the `sender`'s exact baud correctly."""
    _check(sender, rx)
    bit = _bit_units(rx, sender)
    samples = _sample_times(rx, sender)
    margin = None
    data_ok = stop_ok = True
    for k, times in enumerate(samples):
        middle = times[1]
        m = min(middle - k * bit, (k + 1) * bit - middle)
        margin = m if margin is None else min(margin, m)
        inside = sum(1 for t in times if k * bit <= t < (k + 1) * bit)
        if inside < 2:
            if k == BITS_PER_FRAME - 1:
                stop_ok = False
            else:
                data_ok = False
    # The receiver hunts for the next start edge after the middle stop-bit sample.
    hunt_from = samples[-1][1]
    back_to_back_ok = data_ok and stop_ok and hunt_from < BITS_PER_FRAME * bit
    # rx baud = f_cpu / (n (UBRR+1)); error = rx / tx - 1 with tx = num / den
    rx_den = rx.samples_per_bit * (rx.ubrr + 1)
    rate_error_ppm = (rx.f_cpu_hz * sender.den - sender.num * rx_den) * 1_000_000 // (
        sender.num * rx_den)
    return LinkVerdict(
        data_ok=data_ok,
        stop_ok=stop_ok,
        back_to_back_ok=back_to_back_ok,
        margin_ppm=(margin or 0) * 1_000_000 // bit,
        rate_error_ppm=rate_error_ppm,
    )


def received_byte(sender: SenderBaud, rx: ReceiverTiming, sent: int,
                  next_start: bool = False) -> tuple[int, bool]:
    """The byte `rx` reads when `sent` is framed at the `sender`'s baud, and whether FE is set.

    `next_start` says another frame follows with no idle time, so the line is low (its start
    bit) after this frame's stop bit; otherwise the line idles high.
    """
    _check(sender, rx)
    bit = _bit_units(rx, sender)

    def level(t: int) -> int:
        index = t // bit
        if index == 0:
            return 0
        if index <= 8:
            return (sent >> (index - 1)) & 1
        if index == 9:
            return 1
        if index == BITS_PER_FRAME and next_start:
            return 0
        return 1

    bits = []
    for times in _sample_times(rx, sender):
        ones = sum(level(t) for t in times)
        bits.append(1 if ones >= 2 else 0)
    value = 0
    for i in range(8):
        value |= bits[1 + i] << i
    return value, bits[9] == 0
