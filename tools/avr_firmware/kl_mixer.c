/*
 * X-layout motor mixer: the C twin of firmware_model/mixer.py `mix` (eq. 11.13 signs,
 * "reduce throttle first" at the top, per-motor clip at 0, mV -> 8-bit compare).
 *
 * The motor differentials and sums are int32_t: with int16_t commands |diff| <= 3 * 32768, so
 * int16_t sums would wrap for large commands (a full-scale motor flipping to off), int32_t
 * never does. After the clamps every motor is in 0..vbat_mv, so the outputs are int16_t.
 * Python's ints then equal the C values on every int16_t input (firmware_model/mixer.py).
 */
#include "kl_kernels.h"

static inline uint8_t mv_to_compare(int16_t mv, int16_t k_q16)
{
    int32_t c = (((int32_t)mv * k_q16 + (1L << 15)) >> 16) - 1;
    return c < 0 ? 0 : c > 255 ? 255 : (uint8_t)c;
}

void kl_mix(const kl_mix_cfg_t *cfg, int16_t throttle_mv, int16_t roll_mv, int16_t pitch_mv,
            int16_t yaw_mv, uint8_t armed, kl_mix_out_t *out)
{
    uint8_t n;
    if (!armed) {
        for (n = 0; n < 4; n++) {
            out->motor_mv[n] = 0;
            out->compare[n] = 0;
        }
        out->throttle_mv = 0;
        out->saturated = 0;
        return;
    }
    int16_t top = cfg->vbat_mv;
    int32_t diff[4];
    /* m1 = T - R + P + Y, m2 = T + R + P - Y, m3 = T + R - P + Y, m4 = T - R - P - Y */
    diff[0] = (int32_t)pitch_mv - roll_mv + yaw_mv;
    diff[1] = (int32_t)roll_mv + pitch_mv - yaw_mv;
    diff[2] = (int32_t)roll_mv - pitch_mv + yaw_mv;
    diff[3] = -(int32_t)roll_mv - pitch_mv - yaw_mv;
    int16_t t = throttle_mv < 0 ? 0 : throttle_mv > top ? top : throttle_mv;
    uint8_t saturated = t != throttle_mv;
    int32_t dmax = diff[0];
    for (n = 1; n < 4; n++)
        if (diff[n] > dmax)
            dmax = diff[n];
    /* t may go negative (down to -3 * 32768 + 0): int32_t as well */
    int32_t tt = t;
    int32_t excess = tt + dmax - top;
    if (excess > 0) {
        tt -= excess;
        saturated = 1;
    }
    for (n = 0; n < 4; n++) {
        int32_t m = tt + diff[n];
        if (m < 0) {
            m = 0;
            saturated = 1;
        } else if (m > top) {
            m = top;
            saturated = 1;
        }
        out->motor_mv[n] = (int16_t)m;
        out->compare[n] = mv_to_compare((int16_t)m, cfg->k_q16);
    }
    out->throttle_mv = tt;
    out->saturated = saturated;
}
