/*
 * The KayLion flight firmware's main program: setup, the boot's log header, the 200 Hz loop
 * and its six tasks in the chapter's order: (1) IMU (kl_vn100.c), (2) PPM (kl_ppm.c),
 * (3) checks (flight_checks.c), (4) control (flight_setpoints.c, kl_pid.c, kl_mixer.c),
 * (5) PWM (the four OCRs), (6) log (kl_logger.c). The model of this program is
 * firmware_model/flight_firmware.py; where this file makes a choice the model leaves open it
 * says so.
 *
 * Pacing (setting loop.pacing):
 * - imu: the idle loop parses RX bytes as they come; a tick runs as soon as a good packet
 *   completes, stamped with the firmware clock read at its start. With no packet for
 *   loop.imu_watchdog_periods loop periods a tick runs anyway: Timer1's compare B, re-armed
 *   at every tick, flags the deadline; the tick is stamped with the deadline when the loop
 *   was waiting (the model starts it there), with the clock when the loop was busy parsing
 *   or ticking as it passed (the model starts it when that work ends).
 *   The tick is "late" when the byte completing its packet was already in the RX ring when
 *   the previous tick ended.
 * - timer: TIMER1_COMPA fires every loop period (OCR1A += period) and sets a flag; the tick
 *   parses whatever the ring holds. A flag set again before the loop took it is a missed
 *   tick; a tick whose flag was set while the previous one ran is late.
 *
 * Time: setup() halts the timers' prescalers (GTCCR TSM), configures Timer0/1/2 and releases
 * them together: that instant is the firmware clock's zero and the PWM timers' first BOTTOM,
 * the model's power-on (firmware_model/timers.py). Everything before it is crt0 and setup.
 */
#include <avr/interrupt.h>
#include <avr/pgmspace.h>

#include "flight.h"

static const char log_header[] PROGMEM = KL_LOG_HEADER;

static kl_pid_cfg_t pid_cfg[3] = {
    {KL_PID_ROLL_KP_Q16, KL_PID_ROLL_KI_Q20, KL_PID_ROLL_KD_Q16, KL_PID_I_LIM_Q20,
     KL_PID_OUT_LIM_MV, 0},
    {KL_PID_PITCH_KP_Q16, KL_PID_PITCH_KI_Q20, KL_PID_PITCH_KD_Q16, KL_PID_I_LIM_Q20,
     KL_PID_OUT_LIM_MV, 0},
    {KL_PID_YAW_KP_Q16, KL_PID_YAW_KI_Q20, KL_PID_YAW_KD_Q16, KL_PID_I_LIM_Q20,
     KL_PID_OUT_LIM_MV, 1},
};
static kl_pid_state_t pid_state[3];
static kl_mix_cfg_t mix_cfg = {KL_MIX_VBAT_MV, KL_MIX_K_Q16};
static kl_mix_out_t mix_out;
static kl_log_rec_t rec;

static kl_imu_sample_t imu; /* the last good packet (zeros before the first) */
static uint8_t have_imu;
static uint8_t armed_prev, armed_prev_log, disarm_pending;
static uint32_t disarmed_at;
static uint16_t log_countdown, log_seq;
static uint8_t log_dropped_since_last;
static uint32_t last_tick_start;
#if !KL_PACING_TIMER
/* Set when a tick ends with bytes in the RX ring, cleared when the idle loop finds it empty:
 * a packet completed while it is set had its last byte waiting, so its tick is late. */
static uint8_t rx_backlog;
#endif

/* What a flight's report reads back from RAM (tools/avr, hil_bridge/simavr.py): counters. */
struct {
    uint32_t ticks, records, dropped, missed_ticks;
} kl_stats;

#if KL_PACING_TIMER
static volatile uint8_t tick_flag;

ISR(TIMER1_COMPA_vect)
{
    OCR1A += KL_LOOP_TICKS;
    if (tick_flag)
        kl_stats.missed_ticks++;
    else
        tick_flag = 1;
}
#endif

#if !KL_PACING_TIMER
#if KL_WATCHDOG_TICKS > 0xFFFF
#error "loop.imu_watchdog_periods: the watchdog deadline must fit Timer1's 16 bits"
#endif
static volatile uint8_t watchdog_due;

ISR(TIMER1_COMPB_vect)
{
    watchdog_due = 1;
}

/* The watchdog's deadline, KL_WATCHDOG_TICKS after `from` (a tick's start). */
static void watchdog_arm(uint32_t from)
{
    uint8_t sreg = SREG;
    cli(); /* OCR1B's high byte goes through the TEMP register the capture ISR shares */
    OCR1B = (uint16_t)(from + KL_WATCHDOG_TICKS);
    TIFR1 = _BV(OCF1B);
    watchdog_due = 0;
    SREG = sreg;
}
#endif

/* The integrators restart; the other terms are outputs each step writes anew. */
static inline void pid_reset(void)
{
    pid_state[0].i_acc = 0;
    pid_state[1].i_acc = 0;
    pid_state[2].i_acc = 0;
}

/* (6) log: a record every log.decimation-th tick while the log.when policy logs. */
static void log_task(uint32_t now, uint8_t enabled, uint8_t ppm_lost, uint8_t late,
                     uint16_t thr, uint16_t ail, uint16_t ele, uint16_t rud, const int16_t *u)
{
    if (enabled)
        disarm_pending = 0;
    else if (!disarm_pending && armed_prev_log) {
        disarm_pending = 1;
        disarmed_at = now;
    }
    armed_prev_log = enabled;
    uint8_t log_now = KL_LOG_ALWAYS || enabled ||
                      (disarm_pending && now - disarmed_at < KL_LOG_TAIL_TICKS);
    if (!log_now)
        return;
    if (log_countdown) { /* the decimation counter: this tick does not log */
        log_countdown--;
        return;
    }
    log_countdown = KL_LOG_DECIMATION - 1;
    uint8_t flags = kl_checks_flags(ppm_lost);
    if (log_dropped_since_last)
        flags |= KL_FLAG_LOG_DROPPED;
    if (late)
        flags |= KL_FLAG_LATE;
    rec.seq = log_seq++;
    rec.t_ms = now / KL_TICKS_PER_MS;
    rec.roll = imu.roll;
    rec.pitch = imu.pitch;
    rec.yaw = imu.yaw;
    rec.p = imu.p;
    rec.q = imu.q;
    rec.r = imu.r;
    rec.thr = thr;
    rec.ail = ail;
    rec.ele = ele;
    rec.rud = rud;
    rec.u_roll = u[0];
    rec.u_pitch = u[1];
    rec.u_yaw = u[2];
    rec.m1 = mix_out.compare[0];
    rec.m2 = mix_out.compare[1];
    rec.m3 = mix_out.compare[2];
    rec.m4 = mix_out.compare[3];
    rec.flags = flags;
    kl_record_begin();
#if KL_LOG_BIN
    kl_log_bin(&rec);
#else
    kl_log_text(&rec);
#endif
    if (kl_record_commit()) {
        kl_stats.records++;
        log_dropped_since_last = 0;
    } else {
        kl_stats.dropped++;
        log_dropped_since_last = 1;
    }
}

/* One tick at firmware time `now` (Timer1 ticks): tasks (2) to (6); (1) ran before it. */
static void tick(uint32_t now, uint8_t new_imu, uint8_t late)
{
    last_tick_start = now;
#if !KL_PACING_TIMER
    watchdog_arm(now);
#endif
    kl_stats.ticks++;
    if (new_imu) {
        imu = kl_vn_sample;
        have_imu = 1;
        kl_checks_imu_packet(now);
    }
    KL_MARK(KL_MARK_PPM); /* (2) */
    kl_ppm_poll(now);
    uint16_t thr = kl_ppm_main.channels_us[KL_CH_THR];
    uint16_t ail = kl_ppm_main.channels_us[KL_CH_AIL];
    uint16_t ele = kl_ppm_main.channels_us[KL_CH_ELE];
    uint16_t rud = kl_ppm_main.channels_us[KL_CH_RUD];
    uint8_t ppm_lost = kl_ppm_main.lost;
    KL_MARK(KL_MARK_CHECKS); /* (3) */
    kl_checks_update(now, ppm_lost, thr, rud);
    KL_MARK(KL_MARK_CONTROL); /* (4) */
    uint8_t enabled = kl_checks.state != KL_DISARMED;
    if (kl_checks.state == KL_FAILSAFE) {
        thr = KL_FAILSAFE_THROTTLE_US;
        ail = ele = rud = 1500;
    }
    /* On arming, and while the throttle is still low, the PIDs restart and the heading
     * setpoint follows the vehicle (flight_firmware.py says why). */
    if (enabled && (thr < KL_THR_LOW_US || !armed_prev)) {
        pid_reset();
        kl_setpoints_reset_heading(imu.yaw);
    }
    armed_prev = enabled;
    kl_setpoints_t sp;
    kl_setpoints_update(thr, ail, ele, rud, &sp);
    int16_t u[3] = {0, 0, 0};
    if (have_imu) {
        kl_pid_step(&pid_cfg[0], &pid_state[0], sp.roll_cdeg, imu.roll, imu.p);
        kl_pid_step(&pid_cfg[1], &pid_state[1], sp.pitch_cdeg, imu.pitch, imu.q);
        kl_pid_step(&pid_cfg[2], &pid_state[2], sp.yaw_cdeg, imu.yaw, imu.r);
        u[0] = pid_state[0].u_mv;
        u[1] = pid_state[1].u_mv;
        u[2] = pid_state[2].u_mv;
#if KL_CFG_CONTROL_ROLL_SIGN < 0
        u[0] = -u[0];
#endif
#if KL_CFG_CONTROL_PITCH_SIGN < 0
        u[1] = -u[1];
#endif
#if KL_CFG_CONTROL_YAW_SIGN < 0
        u[2] = -u[2];
#endif
    }
    if (!enabled)
        pid_reset();
    kl_mix(&mix_cfg, sp.throttle_mv, u[0], u[1], u[2], enabled, &mix_out);
    KL_MARK(KL_MARK_PWM); /* (5): double-buffered, effective at the next BOTTOM */
    OCR0A = mix_out.compare[0];
    OCR0B = mix_out.compare[1];
    OCR2A = mix_out.compare[2];
    OCR2B = mix_out.compare[3];
    KL_MARK(KL_MARK_LOG); /* (6) */
    log_task(now, enabled, ppm_lost, late, thr, ail, ele, rud, u);
    KL_MARK(KL_MARK_TICK_END);
}

static void setup(void)
{
    kl_usart_init();
    DDRD |= _BV(PD6) | _BV(PD5) | _BV(PD3); /* OC0A motor 1, OC0B motor 2, OC2B motor 4 */
    DDRB |= _BV(PB3);                       /* OC2A motor 3; ICP1 (PB0) stays an input */
    GTCCR = _BV(TSM) | _BV(PSRASY) | _BV(PSRSYNC); /* every prescaler held in reset */
    TCCR0A = _BV(COM0A1) | _BV(COM0B1) | _BV(WGM01) | _BV(WGM00); /* fast PWM, non-inverting */
    TCCR0B = KL_T0_CS;
    TCCR2A = _BV(COM2A1) | _BV(COM2B1) | _BV(WGM21) | _BV(WGM20);
    TCCR2B = KL_T2_CS;
    TCCR1A = 0; /* normal mode: free running */
    TCCR1B = (KL_T1_ICES ? _BV(ICES1) : 0) | KL_T1_CS;
    TCNT0 = 0;
    TCNT2 = 0;
    TCNT1 = 0;
#if KL_PACING_TIMER
    OCR1A = KL_LOOP_TICKS;
    TIFR1 = _BV(ICF1) | _BV(OCF1A);
    TIMSK1 = _BV(ICIE1) | _BV(OCIE1A);
#else
    OCR1B = KL_WATCHDOG_TICKS; /* the first deadline, re-armed by every tick */
    TIFR1 = _BV(ICF1) | _BV(OCF1B);
    TIMSK1 = _BV(ICIE1) | _BV(OCIE1B);
#endif
    kl_ppm_reset();
    kl_vn_reset();
    kl_checks_reset();
    GTCCR = 0; /* the timers start together: the firmware clock's zero */
}

int main(void)
{
    cli();
    setup();
    sei();
    /* setup() waits for the logger to come up, then the header line, blocking */
    while (kl_clock() < KL_LOG_START_TICKS) {
    }
    KL_MARK(KL_MARK_BOOT);
    for (const char *p = log_header; pgm_read_byte(p); p++)
        kl_serial_write_blocking(pgm_read_byte(p));
    KL_MARK(KL_MARK_IDLE);
    last_tick_start = kl_clock();
#if KL_PACING_TIMER
    tick_flag = 0; /* ticks due during the boot are stale */
    for (;;) {
        uint8_t late = tick_flag;
        while (!tick_flag) {
        }
        tick_flag = 0;
        KL_MARK(KL_MARK_TICK);
        uint32_t now = kl_clock();
        KL_MARK(KL_MARK_IMU); /* (1): whatever the ring holds */
        uint16_t good = kl_vn_counters.good;
        kl_vn_task();
        KL_MARK(KL_MARK_TICK);
        tick(now, kl_vn_counters.good != good, late);
        KL_MARK(KL_MARK_IDLE);
    }
#else
    watchdog_arm(last_tick_start);
    rx_backlog = kl_serial_available() != 0; /* what piled up during the boot */
    for (;;) {
        /* the poll: the ring's head and the watchdog's flag, a few cycles a pass */
        uint8_t busy = 1; /* the first pass: the loop has just parsed or ticked */
        while (!kl_rx_waiting()) {
            if (watchdog_due) {
                /* no packet for the watchdog's periods: the checks must see the IMU loss */
                KL_MARK(KL_MARK_TICK);
                uint32_t now = kl_clock(); /* read even when unused: it extends TCNT1 */
                tick(busy ? now : last_tick_start + KL_WATCHDOG_TICKS, 0, 0);
                rx_backlog = kl_serial_available() != 0;
                KL_MARK(KL_MARK_IDLE);
            }
            busy = 0;
        }
        /* (1): parse as the bytes come, up to the end of a good packet */
        KL_MARK(KL_MARK_PARSE);
        uint16_t good = kl_vn_counters.good;
        int16_t c;
        while ((c = kl_serial_read()) >= 0) {
            kl_vn_rx_byte((uint8_t)c);
            if (kl_vn_counters.good != good) {
                KL_MARK(KL_MARK_TICK);
                tick(kl_clock(), 1, rx_backlog);
                rx_backlog = kl_serial_available() != 0;
                break;
            }
        }
        if (c < 0)
            rx_backlog = 0;
        KL_MARK(KL_MARK_IDLE);
    }
#endif
}
