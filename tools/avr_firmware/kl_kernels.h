/*
 * C reference of the KayLion flight firmware's kernels, integer for integer the algorithms of
 * the Python model in firmware_model/ (pid.py, mixer.py, ...). Each kernel lives in its own
 * translation unit (kl_<kernel>.c) so a bench cannot constant-fold it into its caller; the
 * benches (bench_<kernel>.c) feed it vectors through kaylion_bench.h.
 *
 * Types are the firmware's: int16_t angles/commands, int32_t Q accumulators. Where a sum could
 * exceed its C type the code says which input range keeps it exact.
 */
#ifndef KL_KERNELS_H
#define KL_KERNELS_H

#include <stdint.h>

#ifdef KL_FIRMWARE
/* The flight firmware build: the constants generated from kaylion_firmware.toml
 * (tools/avr/firmware.py). The benches pass theirs with -D, or take the defaults below. */
#include "kl_settings.h"
#endif

/* A compiler barrier: keeps memory accesses on their side of a bench marker. */
#define KL_BARRIER() __asm__ __volatile__("" ::: "memory")

/* ---- PID (firmware_model/pid.py pid_step) ---- */
typedef struct {
    int32_t kp_q16;    /* mV per cdeg, Q16 */
    int32_t ki_q20;    /* mV per cdeg-step, Q20 */
    int32_t kd_q16;    /* mV per mrad/s, Q16 */
    int32_t i_lim_q20; /* i_limit_mv << 20 (a folded constant on the chip) */
    int16_t out_lim_mv;
    uint8_t wrap_angle; /* yaw: the error wraps into -18000..17999 cdeg */
} kl_pid_cfg_t;

typedef struct {
    int32_t i_acc; /* Q20 mV */
    int16_t p_mv, i_mv, d_mv, u_mv;
} kl_pid_state_t;

void kl_pid_step(const kl_pid_cfg_t *cfg, kl_pid_state_t *st, int16_t setpoint_cdeg,
                 int16_t angle_cdeg, int16_t rate_mrad_s);

/* ---- X mixer (firmware_model/mixer.py mix) ---- */
typedef struct {
    int16_t vbat_mv; /* nominal battery, mV: full scale of a motor command */
    int16_t k_q16;   /* 256 / vbat_mv in Q16 (folded constant) */
} kl_mix_cfg_t;

typedef struct {
    int16_t motor_mv[4];
    uint8_t compare[4];
    int32_t throttle_mv; /* after "reduce throttle first": down to vbat_mv - 3 * 32768 */
    uint8_t saturated;
} kl_mix_out_t;

void kl_mix(const kl_mix_cfg_t *cfg, int16_t throttle_mv, int16_t roll_mv, int16_t pitch_mv,
            int16_t yaw_mv, uint8_t armed, kl_mix_out_t *out);

/* ---- PPM decoder (firmware_model/ppm_decoder.py PpmDecoder), 8 MHz, Timer1 /8: 1 tick = 1 us ---- */
#ifndef KL_PPM_CHANNELS /* the harness builds other counts to fit the per-channel copy */
#define KL_PPM_CHANNELS 7
#endif
typedef struct {
    uint8_t have_last, synced, index;
    uint16_t last_icr;
    uint16_t work[KL_PPM_CHANNELS];
    uint16_t frame_ticks[KL_PPM_CHANNELS];
    uint8_t frame_counter;
} kl_ppm_isr_t;

typedef struct {
    uint8_t seen_counter;
    uint16_t channels_us[KL_PPM_CHANNELS];
    uint32_t last_frame_ticks;
    uint8_t lost;
} kl_ppm_main_t;

extern volatile kl_ppm_isr_t kl_ppm_isr;
extern kl_ppm_main_t kl_ppm_main;
/* The capture register the ISR reads: ICR1 on the chip, a RAM word in the bench (both LDS). */
#ifdef KL_BENCH
extern volatile uint16_t kl_bench_icr1;
#define KL_ICR1 kl_bench_icr1
#else
#define KL_ICR1 ICR1
#endif
void kl_ppm_reset(void);
void kl_ppm_poll(uint32_t now_ticks);

/* ---- log record formatter (firmware_model/logger.py, protocols/logrecord.py DEFAULT_LAYOUT) ---- */
typedef struct __attribute__((packed)) {
    uint16_t seq;
    uint32_t t_ms;
    int16_t roll, pitch, yaw; /* cdeg */
    int16_t p, q, r;          /* mrad/s */
    uint16_t thr, ail, ele, rud; /* us */
    int16_t u_roll, u_pitch, u_yaw;
    uint8_t m1, m2, m3, m4, flags;
} kl_log_rec_t;

/* Serial.write: one byte into the TX ring; returns 0 when the ring is full. */
uint8_t kl_serial_write(uint8_t c);
void kl_log_text(const kl_log_rec_t *r);
void kl_log_bin(const kl_log_rec_t *r);

/* ---- VN-100 binary packet receiver (firmware_model/vn100_rx.py Vn100BinaryReceiver) ---- */
/* Common group 0x01, fields 0x0128 (YawPitchRoll | AngularRate | Accel): 42-byte packet, the
 * defaults; the firmware build takes the configured output's layout from kl_settings.h. */
#ifndef KL_VN_PACKET_LEN
#define KL_VN_PACKET_LEN 42
#define KL_VN_HEADER {0x01, 0x28, 0x01}
#define KL_VN_YPR_OFFSET 4
#define KL_VN_RATE_OFFSET 16
#define KL_VN_ACCEL_OFFSET 28
#endif
typedef struct {
    int16_t yaw, pitch, roll; /* cdeg */
    int16_t p, q, r;          /* mrad/s */
    int16_t ax, ay, az;       /* cm/s^2 */
} kl_imu_sample_t;

typedef struct {
    uint16_t good, crc_failures, header_failures, bytes_skipped;
} kl_vn_counters_t;

extern kl_imu_sample_t kl_vn_sample; /* the latest good packet */
extern kl_vn_counters_t kl_vn_counters;
void kl_vn_reset(void);
void kl_vn_rx_byte(uint8_t c);
/* The IMU task: drain the RX ring (Serial.read) through the receiver. */
int16_t kl_serial_read(void);
void kl_vn_task(void);

#endif
