"""The flight firmware's PPM task: decode the DelTang Rx31d SumPPM train from Timer1 captures.

What it models: task (2) of the chapter's list (SEED_FACTS "read the PPM signal from the
receiver"), as Betaflight decodes PPM (WIRE_FORMATS §3 [BF rx_pwm.c, rx.c]), on ICP1 captures of
one edge direction (ICES1; the period between same-direction edges is one channel: separator +
channel time, as receivers measure):
- Periods are unsigned 16-bit differences of successive ICR1 values ((now - last) & 0xFFFF), so
  a frame across a TCNT1 wrap decodes correctly; a gap longer than the 65.536 ms wrap (8 MHz, /8)
  aliases to a short value: it then looks like an extra channel, which the count rule rejects,
  and the loss timeout (longer than one wrap) resets the decoder as well.
- A period above `sync_gap_us` (Betaflight 2700 us) is the frame gap: the pulses collected since
  the previous gap form a frame, accepted only if there are exactly `channels` of them (7 for
  DelTang SumPPM); otherwise the frame is rejected (counted). So a frame is delivered at the
  first edge after its gap (latency = the gap, ~8-15 ms at 22.5 ms frames).
- A period outside (min_pulse_us, max_pulse_us) exclusive (Betaflight 750..2250 us), or more
  pulses than `channels`, discards the frame in progress and waits for the next gap.
- Loss: no accepted frame for `loss_timeout_ms` (default 100 ms, ~4.4 frames of 22.5 ms) by the
  firmware clock: the main-loop part declares the signal lost and resets the ISR's sync.
- The ISR part (`capture`) runs in TIMER1_CAPT; the main-loop part (`poll`) copies the latest
  frame (the copy sits between cli/sei on the chip) and converts ticks to us.

Against Betaflight's own decoder (`ppmEdgeCallback`, src/main/drivers/rx/rx_pwm.c at Betaflight
0094ad7e; protocols.ppm.BETAFLIGHT_RULES): the sync, the pulse bounds and what a bad pulse or
a frame of the wrong count does are the same, and once Betaflight has locked its channel count
both accept the same frames (tests/firmware/test_ppm_decoder.py holds them equal on one stream).
It differs on purpose in one place: Betaflight learns the count, publishing nothing until a
count has held for PPM_STABLE_FRAMES_REQUIRED_COUNT (25) frames and the sync after (the 27th
complete frame, 0.6 s at 22.5 ms), because it must work with any receiver; this firmware is
built for one receiver whose SumPPM is always 7 channels [DT], so the count is the build's
`channels` and a frame is accepted from the first complete one. A receiver sending another
count is a fault here (every frame rejected, then the loss timeout), where Betaflight would
relock to it after 27 frames.

Units: Timer1 ticks (prescaler / F_CPU; 1 us at 8 MHz with /8) inside the ISR; us at the outputs;
the firmware clock is a u32 count of Timer1 ticks.
"""

from __future__ import annotations

from firmware_model.cycles import CostTable
from firmware_model.errors import FirmwareConfigError

__all__ = ["PpmDecoder"]


class PpmDecoder:
    """Integer PPM decoder: `capture(icr1)` is the ISR body, `poll(now_ticks)` the main task.

    After `poll`, `channels_us` holds the last accepted frame (us per channel, in frame order)
    and `lost` says whether the signal is lost. Both parts return the cycles of the path they
    took: the kernel-level ops ppm_isr_* (interrupt entry to RETI) and ppm_poll_* of the cost
    table, measured on simavr.
    """

    def __init__(
        self,
        *,
        f_cpu_hz: int,
        timer1_prescaler: int,
        channels: int = 7,
        sync_gap_us: int = 2700,
        min_pulse_us: int = 750,
        max_pulse_us: int = 2250,
        loss_timeout_ms: int = 100,
        costs: CostTable,
    ) -> None:
        if channels < 1:
            raise FirmwareConfigError("ppm: channels must be >= 1")
        self.f_cpu_hz = f_cpu_hz
        self.prescaler = timer1_prescaler
        self.n_channels = channels
        # compile-time constants in Timer1 ticks (#define SYNC_TICKS US_TO_TICKS(2700) ...)
        self.sync_ticks = self._us_to_ticks(sync_gap_us)
        self.min_ticks = self._us_to_ticks(min_pulse_us)
        self.max_ticks = self._us_to_ticks(max_pulse_us)
        self.loss_ticks = loss_timeout_ms * f_cpu_hz // timer1_prescaler // 1000
        if self.max_ticks > 0xFFFF or self.sync_ticks > 0xFFFF:
            raise FirmwareConfigError("ppm: pulse limits exceed the 16-bit Timer1 range")
        self._init_costs(costs)
        # ticks -> us as the poll does it per channel (numerator, and whether it is the
        # identity: 1 tick = 1 us at 8 MHz with /8, the flight build)
        self._us_num = timer1_prescaler * 1_000_000
        self._ticks_are_us = self._us_num == f_cpu_hz
        self.reset()

    def _us_to_ticks(self, us: int) -> int:
        return us * self.f_cpu_hz // self.prescaler // 1_000_000

    def ticks_to_us(self, ticks: int) -> int:
        """Timer1 ticks -> us, floored (identity at 8 MHz with /8)."""
        return ticks * self.prescaler * 1_000_000 // self.f_cpu_hz

    def _init_costs(self, costs: CostTable) -> None:
        # One kernel-level op per path, measured on avr-gcc + simavr (tools/avr/bench_ppm.c,
        # built for several channel counts): the frame copies are a base plus a per-channel op.
        c = costs.cycles
        n = self.n_channels
        num = self.prescaler * 1_000_000
        if num == self.f_cpu_hz:  # 1 tick = 1 us (8 MHz, /8): the measured build, no conversion
            conv = 0
        elif self.f_cpu_hz % num == 0 and (self.f_cpu_hz // num) & (self.f_cpu_hz // num - 1) == 0:
            conv = ((self.f_cpu_hz // num).bit_length() - 1) * c("shift16_bit")
        else:
            conv = c("mul_u16_u16_u32") + c("div_u32")
        self.isr_first_cycles = c("ppm_isr_first")
        self.isr_unsynced_cycles = c("ppm_isr_unsynced")
        self.isr_store_cycles = c("ppm_isr_store")
        self.isr_reject_cycles = c("ppm_isr_reject")
        self.isr_sync_reject_cycles = c("ppm_isr_sync_reject")
        self.isr_sync_unsynced_cycles = c("ppm_isr_sync_unsynced")
        self.isr_sync_accept_cycles = c("ppm_isr_sync_accept") + n * c("ppm_isr_copy_channel")
        self.poll_idle_cycles = c("ppm_poll_idle")
        self.poll_idle_lost_cycles = c("ppm_poll_idle_lost")
        self.poll_loss_cycles = c("ppm_poll_loss")
        self.poll_new_frame_cycles = (c("ppm_poll_new_frame")
                                      + n * (c("ppm_poll_copy_channel") + conv))

    def reset(self) -> None:
        """Power-on state: unsynchronised, no frame, signal lost."""
        self.have_last = False
        self.last_icr = 0
        self.synced = False
        self.index = 0
        self.work = [0] * self.n_channels
        self.frame_ticks = [0] * self.n_channels
        self.frame_counter = 0  # u8 on the chip; only compared for change
        self.seen_counter = 0
        self.channels_us: tuple[int, ...] = (0,) * self.n_channels
        self.last_frame_ticks = 0
        self.lost = True
        self.ever_received = False
        self.frames_ok = 0
        self.frames_rejected = 0
        self.pulses_invalid = 0
        self.captures = 0
        self.losses = 0
        # each loss: (the poll's now_ticks, the Timer1 ticks since the frame before it). How
        # far past loss_ticks tells whether the tick before sat on the limit
        # (tools/avr/flight_conformance.py)
        self.loss_log: list[tuple[int, int]] = []

    # ISR part ------------------------------------------------------------------------------

    def capture(self, icr1: int) -> int:
        """TIMER1_CAPT body with ICR1 = `icr1`; returns the cycles the ISR took."""
        self.captures += 1
        if not self.have_last:
            self.have_last = True
            self.last_icr = icr1
            return self.isr_first_cycles
        period = (icr1 - self.last_icr) & 0xFFFF
        self.last_icr = icr1
        if period > self.sync_ticks:
            cycles = self.isr_sync_unsynced_cycles
            if self.synced:
                if self.index == self.n_channels:
                    self.frame_ticks = self.work[:]
                    self.frame_counter = (self.frame_counter + 1) & 0xFF
                    self.frames_ok += 1
                    cycles = self.isr_sync_accept_cycles
                else:
                    self.frames_rejected += 1
                    cycles = self.isr_sync_reject_cycles
            self.synced = True
            self.index = 0
            return cycles
        if not self.synced:
            return self.isr_unsynced_cycles
        if self.min_ticks < period < self.max_ticks and self.index < self.n_channels:
            self.work[self.index] = period
            self.index += 1
            return self.isr_store_cycles
        if not self.min_ticks < period < self.max_ticks:
            self.pulses_invalid += 1
        self.frames_rejected += 1
        self.synced = False
        return self.isr_reject_cycles

    # main-loop part ------------------------------------------------------------------------

    def poll(self, now_ticks: int) -> int:
        """The PPM task at firmware time `now_ticks` (u32 Timer1 ticks); returns its cycles."""
        if self.frame_counter != self.seen_counter:
            self.seen_counter = self.frame_counter
            if self._ticks_are_us:
                self.channels_us = tuple(self.frame_ticks)
            else:  # ticks_to_us per channel, inline (a generator of method calls when compiled)
                num, f = self._us_num, self.f_cpu_hz
                self.channels_us = tuple([t * num // f for t in self.frame_ticks])
            self.last_frame_ticks = now_ticks
            self.lost = False
            self.ever_received = True
            return self.poll_new_frame_cycles
        if self.lost:
            return self.poll_idle_lost_cycles
        elapsed = (now_ticks - self.last_frame_ticks) & 0xFFFFFFFF
        if elapsed > self.loss_ticks:
            self.lost = True
            self.losses += 1
            self.loss_log.append((now_ticks, elapsed))
            self.synced = False  # a long gap may have aliased over the 16-bit wrap
            self.have_last = False
            return self.poll_loss_cycles
        return self.poll_idle_cycles
