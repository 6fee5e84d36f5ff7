/*
 * Fixed-point attitude PID step: the C twin of firmware_model/pid.py `pid_step` (chapter
 * 11.4.3, Table 11.6 gains; Q formats and rounding in pid.py's docstring).
 */
#include "kl_kernels.h"

#define ERROR_LIMIT_CDEG 18000L

/* x / 2^bits rounded half away from zero. Magnitudes in uint32_t: |x| + half never overflows. */
static inline int32_t rshift_round(int32_t x, uint8_t bits)
{
    uint32_t half = 1UL << (bits - 1);
    if (x >= 0)
        return (int32_t)(((uint32_t)x + half) >> bits);
    return -(int32_t)((-(uint32_t)x + half) >> bits);
}

static inline int16_t sat_sym16(int32_t x)
{
    return x > 32767L ? 32767 : x < -32767L ? -32767 : (int16_t)x;
}

void kl_pid_step(const kl_pid_cfg_t *cfg, kl_pid_state_t *st, int16_t setpoint_cdeg,
                 int16_t angle_cdeg, int16_t rate_mrad_s)
{
    /* int32_t: two int16_t angles can differ by more than INT16_MAX */
    int32_t e = (int32_t)setpoint_cdeg - angle_cdeg;
    if (cfg->wrap_angle) {
        while (e >= ERROR_LIMIT_CDEG)
            e -= 2 * ERROR_LIMIT_CDEG;
        while (e < -ERROR_LIMIT_CDEG)
            e += 2 * ERROR_LIMIT_CDEG;
    } else if (e < -ERROR_LIMIT_CDEG) {
        e = -ERROR_LIMIT_CDEG;
    } else if (e > ERROR_LIMIT_CDEG) {
        e = ERROR_LIMIT_CDEG;
    }
    int16_t rate = rate_mrad_s == INT16_MIN ? -32767 : rate_mrad_s;

    int32_t p = rshift_round(cfg->kp_q16 * e, 16);
    int32_t i_acc = st->i_acc + cfg->ki_q20 * e;
    int32_t i_lim = cfg->i_lim_q20;
    if (i_acc < -i_lim)
        i_acc = -i_lim;
    else if (i_acc > i_lim)
        i_acc = i_lim;
    int32_t i = rshift_round(i_acc, 20);
    int32_t d = -rshift_round(cfg->kd_q16 * (int32_t)rate, 16);
    int32_t lim = cfg->out_lim_mv;
    int32_t u = p + i + d;
    if (u < -lim)
        u = -lim;
    else if (u > lim)
        u = lim;
    st->i_acc = i_acc;
    st->p_mv = sat_sym16(p);
    st->i_mv = (int16_t)i;
    st->d_mv = sat_sym16(d);
    st->u_mv = (int16_t)u;
}
