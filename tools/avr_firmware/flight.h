/*
 * The KayLion flight firmware (ATmega328P): what its translation units share. The Python
 * model of the same program is firmware_model/flight_firmware.py; each part here names the
 * model module it follows. Settings come from kl_settings.h, generated at build time from
 * firmware_model/kaylion_firmware.toml (tools/avr/firmware.py).
 */
#ifndef KL_FLIGHT_H
#define KL_FLIGHT_H

#include <avr/io.h>
#include <stdint.h>

#include "kl_kernels.h"

/* Settings the TOML may not have yet: an axis's sign defaults to +1 (not reversed). */
#ifndef KL_CFG_CONTROL_ROLL_SIGN
#define KL_CFG_CONTROL_ROLL_SIGN 1
#endif
#ifndef KL_CFG_CONTROL_PITCH_SIGN
#define KL_CFG_CONTROL_PITCH_SIGN 1
#endif
#ifndef KL_CFG_CONTROL_YAW_SIGN
#define KL_CFG_CONTROL_YAW_SIGN 1
#endif

/*
 * Task markers: one OUT to GPIOR0 (2 cycles with its LDI) at each task boundary, so a bench
 * (tools/avr/simavr_board.c) can charge each task its cycles; on a real board GPIOR0 is an
 * unused general-purpose register and the markers cost 0.1 % of a tick. The same binary is
 * flown and flashed.
 */
enum {
    KL_MARK_IDLE = 1,   /* the idle loop: waiting (not work) */
    KL_MARK_PARSE,      /* the idle loop parsing RX bytes (the IMU task's work before a tick) */
    KL_MARK_TICK,       /* a tick starts: the loop's own overhead and the clock read */
    KL_MARK_PPM,
    KL_MARK_CHECKS,
    KL_MARK_CONTROL,
    KL_MARK_PWM,
    KL_MARK_LOG,
    KL_MARK_TICK_END,   /* back to the idle loop */
    KL_MARK_BOOT,       /* setup(): the log header line */
    KL_MARK_IMU,        /* timer pacing: the tick's IMU task */
};
#define KL_MARK(id) (GPIOR0 = (id))

/* ---- the firmware clock (flight_usart.c): u32 Timer1 ticks since the timers started ---- */
uint32_t kl_clock(void);

/* ---- USART0 (flight_usart.c): Arduino HardwareSerial's rings and ISRs ---- */
void kl_usart_init(void);
uint8_t kl_serial_available(void);
extern volatile uint8_t kl_rx_head, kl_rx_tail;
/* The idle loop's poll: two loads and a compare, so a byte is seen within a few cycles. */
static inline uint8_t kl_rx_waiting(void) { return kl_rx_head != kl_rx_tail; }
/* Serial.write with blocking (the boot's header line). */
void kl_serial_write_blocking(uint8_t c);
/* A log record: kl_serial_write (kl_kernels.h) queues its bytes unseen by the UDRE ISR;
 * commit makes them its (1) or drops them all when one did not fit (0). */
void kl_record_begin(void);
uint8_t kl_record_commit(void);

/* ---- arming and failsafe (flight_checks.c, firmware_model/checks.py) ---- */
#define KL_DISARMED 0
#define KL_ARMED 1
#define KL_FAILSAFE 2
#define KL_FLAG_ARMED 0x01
#define KL_FLAG_FAILSAFE 0x02
#define KL_FLAG_PPM_LOST 0x04
#define KL_FLAG_IMU_LOST 0x08
#define KL_FLAG_LOG_DROPPED 0x10
#define KL_FLAG_LATE 0x20
typedef struct {
    uint8_t state;
    int8_t gesture; /* +1 arming gesture held, -1 disarming, 0 none */
    uint8_t imu_lost;
    uint32_t gesture_since, failsafe_since, last_imu_ticks;
} kl_checks_t;
extern kl_checks_t kl_checks;
void kl_checks_reset(void);
void kl_checks_imu_packet(uint32_t now);
void kl_checks_update(uint32_t now, uint8_t ppm_lost, uint16_t thr_us, uint16_t rud_us);
uint8_t kl_checks_flags(uint8_t ppm_lost);

/* ---- stick mapping (flight_setpoints.c, firmware_model/setpoints.py) ---- */
typedef struct {
    int16_t roll_cdeg, pitch_cdeg, yaw_cdeg, throttle_mv;
} kl_setpoints_t;
void kl_setpoints_reset_heading(int16_t yaw_cdeg);
void kl_setpoints_update(uint16_t thr, uint16_t ail, uint16_t ele, uint16_t rud,
                         kl_setpoints_t *out);

#endif
