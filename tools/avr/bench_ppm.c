/*
 * Bench for the PPM decoder (kl_ppm.c), built with -DKL_BENCH. Input: u16 N, then N events:
 *   u8 kind; kind 0 = capture: u16 ICR1 value, run TIMER1_CAPT; kind 1 = poll: u32 now_ticks.
 * The ISR is entered with CALL (4 cycles) and leaves with its RETI (4): the harness adds the
 * hardware's extra entry cost (response 4 + vector JMP 3 - CALL 4 = 3) from the datasheet,
 * never simavr's own interrupt entry, which counts about 4 cycles short (WIRE_FORMATS §4 BENCH).
 * Output per event: have_last, synced, index u8; last_icr u16; work[7], frame_ticks[7] u16;
 * frame_counter, seen_counter u8; channels_us[7] u16; last_frame_ticks u32; lost u8.
 * Record 0 is an empty bracket.
 */
#include "kaylion_bench.h"
#include "kl_kernels.h"

extern void TIMER1_CAPT_vect(void);

int main(void)
{
    uint8_t n;
    kl_ppm_reset();
    uint16_t count = bench_in_u16();
    BENCH_START_EXACT();
    BENCH_STOP_EXACT();
    BENCH_END_RECORD();
    while (count--) {
        uint8_t kind = bench_in_u8();
        if (kind == 0) {
            kl_bench_icr1 = bench_in_u16();
            KL_BARRIER();
            BENCH_START_EXACT();
            TIMER1_CAPT_vect();
            BENCH_STOP_EXACT();
        } else {
            uint32_t now = bench_in_u32();
            KL_BARRIER();
            BENCH_START_EXACT();
            kl_ppm_poll(now);
            BENCH_STOP_EXACT();
        }
        cli(); /* the ISR's RETI set I; no interrupt source is enabled, but keep it closed */
        KL_BARRIER();
        bench_out_u8(kl_ppm_isr.have_last);
        bench_out_u8(kl_ppm_isr.synced);
        bench_out_u8(kl_ppm_isr.index);
        bench_out_u16(kl_ppm_isr.last_icr);
        for (n = 0; n < KL_PPM_CHANNELS; n++)
            bench_out_u16(kl_ppm_isr.work[n]);
        for (n = 0; n < KL_PPM_CHANNELS; n++)
            bench_out_u16(kl_ppm_isr.frame_ticks[n]);
        bench_out_u8(kl_ppm_isr.frame_counter);
        bench_out_u8(kl_ppm_main.seen_counter);
        for (n = 0; n < KL_PPM_CHANNELS; n++)
            bench_out_u16(kl_ppm_main.channels_us[n]);
        bench_out_u32(kl_ppm_main.last_frame_ticks);
        bench_out_u8(kl_ppm_main.lost);
        BENCH_END_RECORD();
    }
    bench_exit();
    return 0;
}
