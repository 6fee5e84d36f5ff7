/*
 * Arming, disarming and failsafe: the C of firmware_model/checks.py, line for line (its
 * docstring has the rules). Times are u32 Timer1 ticks; differences wrap mod 2^32.
 */
#include "flight.h"

kl_checks_t kl_checks;

void kl_checks_reset(void)
{
    kl_checks.state = KL_DISARMED;
    kl_checks.gesture = 0;
    kl_checks.gesture_since = 0;
    kl_checks.failsafe_since = 0;
    kl_checks.last_imu_ticks = 0;
    kl_checks.imu_lost = 1;
}

void kl_checks_imu_packet(uint32_t now)
{
    kl_checks.last_imu_ticks = now;
    kl_checks.imu_lost = 0;
}

void kl_checks_update(uint32_t now, uint8_t ppm_lost, uint16_t thr_us, uint16_t rud_us)
{
    kl_checks_t *c = &kl_checks;
    if (now - c->last_imu_ticks > KL_IMU_TIMEOUT_TICKS)
        c->imu_lost = 1;
    if (c->imu_lost) {
        c->state = KL_DISARMED; /* motors off at once */
        c->gesture = 0;
        return;
    }
    uint8_t state = c->state;
    if (state == KL_FAILSAFE) {
        if (!ppm_lost)
            c->state = KL_ARMED;
        else if (now - c->failsafe_since >= KL_FAILSAFE_DISARM_TICKS)
            c->state = KL_DISARMED;
        c->gesture = 0;
        return;
    }
    if (ppm_lost) {
        if (state == KL_ARMED) {
            c->state = KL_FAILSAFE;
            c->failsafe_since = now;
        }
        c->gesture = 0;
        return;
    }
    int8_t gesture = 0;
    if (thr_us < KL_THR_LOW_US) {
        if (state == KL_DISARMED && rud_us > KL_RUD_RIGHT_US)
            gesture = 1;
        else if (state == KL_ARMED && rud_us < KL_RUD_LEFT_US)
            gesture = -1;
    }
    if (gesture != c->gesture) {
        c->gesture = gesture;
        c->gesture_since = now;
    } else if (gesture && now - c->gesture_since >= KL_ARM_HOLD_TICKS) {
        c->state = gesture > 0 ? KL_ARMED : KL_DISARMED;
        c->gesture = 0;
    }
}

uint8_t kl_checks_flags(uint8_t ppm_lost)
{
    uint8_t f = 0;
    if (kl_checks.state != KL_DISARMED)
        f |= KL_FLAG_ARMED;
    if (kl_checks.state == KL_FAILSAFE)
        f |= KL_FLAG_FAILSAFE;
    if (ppm_lost)
        f |= KL_FLAG_PPM_LOST;
    if (kl_checks.imu_lost)
        f |= KL_FLAG_IMU_LOST;
    return f;
}
