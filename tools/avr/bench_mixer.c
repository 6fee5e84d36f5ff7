/*
 * Bench for kl_mix (kl_mixer.c). Input: u16 N, then N vectors of
 *   vbat_mv s16, k_q16 s16, throttle_mv s16, roll_mv s16, pitch_mv s16, yaw_mv s16, armed u8
 * Output per vector: motor_mv[4] s16, compare[4] u8, throttle_mv s32, saturated u8.
 * Record 0 is an empty bracket.
 */
#include "kaylion_bench.h"
#include "kl_kernels.h"

static kl_mix_cfg_t cfg;
static kl_mix_out_t out;

int main(void)
{
    uint16_t n = bench_in_u16();
    BENCH_START_EXACT();
    BENCH_STOP_EXACT();
    BENCH_END_RECORD();
    while (n--) {
        cfg.vbat_mv = (int16_t)bench_in_u16();
        cfg.k_q16 = (int16_t)bench_in_u16();
        int16_t t = (int16_t)bench_in_u16();
        int16_t r = (int16_t)bench_in_u16();
        int16_t p = (int16_t)bench_in_u16();
        int16_t y = (int16_t)bench_in_u16();
        uint8_t armed = bench_in_u8();
        KL_BARRIER();
        BENCH_START_EXACT();
        kl_mix(&cfg, t, r, p, y, armed, &out);
        BENCH_STOP_EXACT();
        KL_BARRIER();
        for (uint8_t i = 0; i < 4; i++)
            bench_out_u16((uint16_t)out.motor_mv[i]);
        for (uint8_t i = 0; i < 4; i++)
            bench_out_u8(out.compare[i]);
        bench_out_u32((uint32_t)out.throttle_mv);
        bench_out_u8(out.saturated);
        BENCH_END_RECORD();
    }
    bench_exit();
    return 0;
}
