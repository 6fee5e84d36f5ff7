/*
 * PPM decoder: the C twin of firmware_model/ppm_decoder.py (WIRE_FORMATS §3, Betaflight rule:
 * a period above SYNC_TICKS is the frame gap, a frame is accepted with exactly 7 pulses each
 * inside (MIN_TICKS, MAX_TICKS) exclusive). TIMER1_CAPT is the ISR part, kl_ppm_poll the
 * main-loop part. Configuration: the defaults are F_CPU 8 MHz, Timer1 prescaler 8 (1 tick =
 * 1 us) and kaylion_firmware.toml's [ppm]; the firmware build takes them from kl_settings.h.
 */
#include <avr/interrupt.h>
#include <avr/io.h>

#include "kl_kernels.h"

/* The harness passes these from kaylion_firmware.toml (tools/avr/conformance.py ppm_defines);
 * the defaults are that file's values. */
#ifndef SYNC_TICKS
#define SYNC_TICKS 2700u
#endif
#ifndef MIN_TICKS
#define MIN_TICKS 750u
#endif
#ifndef MAX_TICKS
#define MAX_TICKS 2250u
#endif
#ifndef LOSS_TICKS
#define LOSS_TICKS 100000UL /* 100 ms */
#endif
#ifndef TICKS_TO_US
#define TICKS_TO_US(t) (t)   /* 8 MHz / 8: one tick is one microsecond */
#endif

volatile kl_ppm_isr_t kl_ppm_isr;
kl_ppm_main_t kl_ppm_main;
#ifdef KL_BENCH
volatile uint16_t kl_bench_icr1;
#endif

ISR(TIMER1_CAPT_vect)
{
    uint16_t now = KL_ICR1;
    if (!kl_ppm_isr.have_last) {
        kl_ppm_isr.have_last = 1;
        kl_ppm_isr.last_icr = now;
        return;
    }
    uint16_t period = now - kl_ppm_isr.last_icr; /* unsigned: right across the TCNT1 wrap */
    kl_ppm_isr.last_icr = now;
    if (period > SYNC_TICKS) {
        if (kl_ppm_isr.synced && kl_ppm_isr.index == KL_PPM_CHANNELS) {
            for (uint8_t n = 0; n < KL_PPM_CHANNELS; n++)
                kl_ppm_isr.frame_ticks[n] = kl_ppm_isr.work[n];
            kl_ppm_isr.frame_counter++;
        }
        kl_ppm_isr.synced = 1;
        kl_ppm_isr.index = 0;
        return;
    }
    if (!kl_ppm_isr.synced)
        return;
    uint8_t i = kl_ppm_isr.index;
    if (period > MIN_TICKS && period < MAX_TICKS && i < KL_PPM_CHANNELS) {
        kl_ppm_isr.work[i] = period;
        kl_ppm_isr.index = i + 1;
    } else {
        kl_ppm_isr.synced = 0;
    }
}

void kl_ppm_reset(void)
{
    uint8_t n;
    kl_ppm_isr.have_last = 0;
    kl_ppm_isr.synced = 0;
    kl_ppm_isr.index = 0;
    kl_ppm_isr.last_icr = 0;
    kl_ppm_isr.frame_counter = 0;
    for (n = 0; n < KL_PPM_CHANNELS; n++) {
        kl_ppm_isr.work[n] = 0;
        kl_ppm_isr.frame_ticks[n] = 0;
        kl_ppm_main.channels_us[n] = 0;
    }
    kl_ppm_main.seen_counter = 0;
    kl_ppm_main.last_frame_ticks = 0;
    kl_ppm_main.lost = 1;
}

void kl_ppm_poll(uint32_t now_ticks)
{
    uint8_t sreg = SREG;
    cli();
    uint8_t counter = kl_ppm_isr.frame_counter;
    if (counter != kl_ppm_main.seen_counter) {
        kl_ppm_main.seen_counter = counter;
        for (uint8_t n = 0; n < KL_PPM_CHANNELS; n++)
            kl_ppm_main.channels_us[n] = TICKS_TO_US(kl_ppm_isr.frame_ticks[n]);
        SREG = sreg;
        kl_ppm_main.last_frame_ticks = now_ticks;
        kl_ppm_main.lost = 0;
        return;
    }
    SREG = sreg;
    if (!kl_ppm_main.lost && now_ticks - kl_ppm_main.last_frame_ticks > LOSS_TICKS) {
        kl_ppm_main.lost = 1;
        cli(); /* a long gap may have aliased over the 16-bit wrap: resync the ISR */
        kl_ppm_isr.synced = 0;
        kl_ppm_isr.have_last = 0;
        SREG = sreg;
    }
}
