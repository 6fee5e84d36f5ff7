/*
 * X-layout motor mixer: the C twin of firmware_model/mixer.py `mix` (eq. 11.13 signs,
 * "reduce throttle first" at the top, per-motor clip at 0, mV -> 8-bit compare).
 *
 * The motor sums are int16_t, as the model's cost (MIX_OPS: add16) assumes. They are exact
 * while |roll| + |pitch| + |yaw| + vbat_mv <= 32767; outside that the sums wrap (computed
 * through uint16_t so the wrap is defined, not UB) where the Python model's ints do not.
 */
#include "kl_kernels.h"

static inline int16_t add16(int16_t a, int16_t b) { return (int16_t)((uint16_t)a + (uint16_t)b); }
static inline int16_t sub16(int16_t a, int16_t b) { return (int16_t)((uint16_t)a - (uint16_t)b); }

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
    int16_t diff[4];
    /* m1 = T - R + P + Y, m2 = T + R + P - Y, m3 = T + R - P + Y, m4 = T - R - P - Y */
    diff[0] = add16(sub16(pitch_mv, roll_mv), yaw_mv);
    diff[1] = sub16(add16(roll_mv, pitch_mv), yaw_mv);
    diff[2] = add16(sub16(roll_mv, pitch_mv), yaw_mv);
    diff[3] = sub16(sub16(0, add16(roll_mv, pitch_mv)), yaw_mv);
    int16_t t = throttle_mv < 0 ? 0 : throttle_mv > top ? top : throttle_mv;
    uint8_t saturated = t != throttle_mv;
    int16_t dmax = diff[0];
    for (n = 1; n < 4; n++)
        if (diff[n] > dmax)
            dmax = diff[n];
    int16_t excess = sub16(add16(t, dmax), top);
    if (excess > 0) {
        t = sub16(t, excess);
        saturated = 1;
    }
    for (n = 0; n < 4; n++) {
        int16_t m = add16(t, diff[n]);
        if (m < 0) {
            m = 0;
            saturated = 1;
        } else if (m > top) {
            m = top;
            saturated = 1;
        }
        out->motor_mv[n] = m;
        out->compare[n] = mv_to_compare(m, cfg->k_q16);
    }
    out->throttle_mv = t;
    out->saturated = saturated;
}
