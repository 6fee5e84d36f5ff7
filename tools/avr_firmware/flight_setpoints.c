/*
 * Stick widths (us) -> setpoints: the C of firmware_model/setpoints.py StickMapper (its
 * docstring has the mapping), with the Q constants it folds, generated into kl_settings.h.
 */
#include "flight.h"

#define HALF_TURN (18000L << KL_SP_YAW_Q)
#define FULL_TURN (36000L << KL_SP_YAW_Q)

static int32_t yaw_acc; /* heading setpoint, cdeg in Q(KL_SP_YAW_Q) */

static uint16_t clamp_us(uint16_t w)
{
    return w < KL_SP_MIN_US ? KL_SP_MIN_US : w > KL_SP_MAX_US ? KL_SP_MAX_US : w;
}

/* Deflection from centre after the clamp and the deadband, -span..span us. */
static int16_t stick(uint16_t width_us)
{
    int16_t x = (int16_t)clamp_us(width_us) - KL_SP_CENTRE_US;
    if (x > KL_SP_DEADBAND_US)
        x -= KL_SP_DEADBAND_US;
    else if (x < -KL_SP_DEADBAND_US)
        x += KL_SP_DEADBAND_US;
    else
        return 0;
    return x < -KL_SP_SPAN_US ? -KL_SP_SPAN_US : x > KL_SP_SPAN_US ? KL_SP_SPAN_US : x;
}

static int16_t angle_cdeg(uint16_t width_us)
{
    int16_t x = stick(width_us);
    uint16_t mag = x >= 0 ? (uint16_t)x : (uint16_t)-x;
    int32_t a = ((int32_t)mag * KL_SP_ANGLE_K_Q16 + (1L << 15)) >> 16;
    if (a > KL_SP_MAX_ANGLE_CDEG)
        a = KL_SP_MAX_ANGLE_CDEG;
    return x >= 0 ? (int16_t)a : -(int16_t)a;
}

static int16_t throttle_mv(uint16_t width_us)
{
    int32_t t = ((int32_t)(clamp_us(width_us) - KL_SP_MIN_US) * KL_SP_THR_K_Q16 + (1L << 15)) >> 16;
    return t < KL_SP_THROTTLE_MAX_MV ? (int16_t)t : KL_SP_THROTTLE_MAX_MV;
}

void kl_setpoints_reset_heading(int16_t yaw_cdeg)
{
    int32_t y = ((int32_t)yaw_cdeg + 18000) % 36000; /* Python's %: non-negative */
    if (y < 0)
        y += 36000;
    yaw_acc = (y - 18000) << KL_SP_YAW_Q;
}

void kl_setpoints_update(uint16_t thr, uint16_t ail, uint16_t ele, uint16_t rud,
                         kl_setpoints_t *out)
{
    int32_t acc = yaw_acc + (int32_t)stick(rud) * KL_SP_YAW_K;
    if (acc >= HALF_TURN)
        acc -= FULL_TURN;
    else if (acc < -HALF_TURN)
        acc += FULL_TURN;
    yaw_acc = acc;
    out->roll_cdeg = angle_cdeg(ail);
    out->pitch_cdeg = angle_cdeg(ele);
    out->yaw_cdeg = (int16_t)(acc >> KL_SP_YAW_Q);
    out->throttle_mv = throttle_mv(thr);
}
