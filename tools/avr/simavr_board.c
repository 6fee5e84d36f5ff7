/*
 * The flight firmware's binary as a board: libsimavr runs the ATmega328P's CPU on the ELF, in
 * lockstep with a driver on stdin/stdout (hil_bridge/simavr.py), which hands it the RX bytes
 * and ICP1 edges of a window and asks it to run to the window's end; it answers with what left
 * the chip: TX bytes with their stop-bit cycles, the PWM compare writes, and per loop tick the
 * cycles of each task (the firmware's GPIOR0 task markers, flight.h) and of the ISRs.
 *
 * The CPU is simavr's; the four peripherals the firmware uses are this bench's, written to
 * the datasheet (and to firmware_model/usart.py, timers.py, which model the same), because
 * simavr 1.6's own differ from the chip where the firmware's log depends on it:
 *   - USART0: simavr's UDR write puts the byte "on the wire" at once and raises UDRE again
 *     only when the byte is done (avr_uart.c avr_uart_udr_write / avr_uart_txc_raise: one
 *     byte in flight, no double buffer), so the TX ring drains a byte late and a record that
 *     fits on the chip may not; it raises RXC a whole byte time after the byte arrived (the
 *     rx pump starts at the first byte) and buffers 64 bytes where the chip has 2 (DOR). Here:
 *     UDR0 + shift register, UDRE set when UDR0 moves into the shift register, a byte's stop
 *     bit ends (UBRR+1)*8 (U2X) * 10 cycles after it starts; RX into a 2-byte FIFO at the
 *     byte's stop bit, RXC while it holds a byte, DOR0 when a third arrives.
 *   - Timer1: TCNT1, the 16-bit TEMP register shared by TCNT1/ICR1/OCR1A, input capture on
 *     ICP1 (ICES1 edge, ICR1 latched at the edge, a capture before the ISR read overwrites),
 *     OCR1A and OCR1B compare (OCF1x one timer tick after TCNT1 == OCR1x, datasheet "Setting
 *     of OCF1x, with Prescaler").
 *   - Timer0/Timer2: only their compare registers are observed; the driver derives the pins
 *     (fast PWM, OCR double-buffered at BOTTOM) with firmware_model/timers.py PwmOutputs.
 *   - GTCCR: the instant the firmware releases the prescalers (TSM to 0) is time zero, the
 *     firmware clock's and the PWM timers' first BOTTOM; every cycle the driver names is
 *     counted from it.
 * And two corrections to simavr's core, both to the datasheet (p.35): an interrupt's response
 * takes 4 cycles (simavr charges none: the vector's JMP is all it counts), and after RETI or
 * SEI one main instruction runs before the next interrupt (simavr runs two).
 *
 * Protocol (little-endian; the driver writes a command, the runner answers those marked =>):
 *   'B'                         => 'B' u64 origin, then the registers at the release:
 *                                  TCCR0A TCCR0B TCCR2A TCCR2B TCCR1A TCCR1B UCSR0B UCSR0C
 *                                  UBRR0L UBRR0H U2X (u8 each)
 *   'R' u32 n, n x (u64 cycle, u8 byte)     RX bytes, each at its stop bit's end
 *   'E' u32 n, n x (u64 cycle, u8 level)    ICP1 pin levels (changes)
 *   'U' u64 limit               => 'U' u64 now, then the window's outputs:
 *       u32 n, n x (u64 stop cycle, u8 byte)                    TX bytes
 *       u32 n, n x (u64 cycle, u8 channel 0..3, u8 value)        OCR0A OCR0B OCR2A OCR2B writes
 *       u32 n, n x (u64 start, u64 end, u32 imu ppm checks control pwm log isr parse drains)
 *                                  ticks: imu includes parse, the idle loop's parsing since
 *                                  the last tick, in `drains` runs (its PARSE markers)
 *       u32 rx_dor, capture_overwrites, late_inputs, udr_collisions; u64 isr_cycles, instructions
 *   'M' u16 address, u16 length => 'M' the bytes of data memory there
 *   'P'                         => 'P' u32 n, n x (u32 flash byte address, u64 executions,
 *                                  u64 cycles): every instruction run since time zero, with
 *                                  the cycles each call of simavr charged it (the profile)
 *   'Q'                         (quit)
 * Cycles in commands and answers count from the origin.
 *
 * Usage: simavr_board FIRMWARE.elf [F_CPU]
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "avr_ioport.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_interrupts.h"
#include "sim_io.h"

#define LOCKSTEP_NAME "simavr_board"
#include "simavr_lockstep.h"

typedef unsigned long long u64;

/* ATmega328P data-space addresses (avr-libc iom328p.h) */
enum {
    A_GPIOR0 = 0x3E, A_GTCCR = 0x43, A_TCCR0A = 0x44, A_TCCR0B = 0x45, A_TCNT0 = 0x46,
    A_OCR0A = 0x47, A_OCR0B = 0x48, A_TIFR1 = 0x36, A_TIMSK1 = 0x6F, A_TCCR1A = 0x80,
    A_TCCR1B = 0x81, A_TCCR1C = 0x82, A_TCNT1L = 0x84, A_TCNT1H = 0x85, A_ICR1L = 0x86,
    A_ICR1H = 0x87, A_OCR1AL = 0x88, A_OCR1AH = 0x89, A_OCR1BL = 0x8A, A_OCR1BH = 0x8B,
    A_TCCR2A = 0xB0, A_TCCR2B = 0xB1, A_TCNT2 = 0xB2, A_OCR2A = 0xB3, A_OCR2B = 0xB4,
    A_UCSR0A = 0xC0, A_UCSR0B = 0xC1, A_UCSR0C = 0xC2, A_UBRR0L = 0xC4, A_UBRR0H = 0xC5,
    A_UDR0 = 0xC6,
};
#define RXC0 7
#define UDRE0 5
#define DOR0 3
#define U2X0 1
#define RXCIE0 7
#define UDRIE0 5
#define RXEN0 4
#define TXEN0 3
#define ICF1 5
#define OCF1A 1
#define OCF1B 2
#define ICIE1 5
#define OCIE1A 1
#define OCIE1B 2
#define ICES1 6
#define TSM 7
/* vector numbers as avr-libc counts them (RESET = 0) */
#define V_TIMER1_CAPT 10
#define V_TIMER1_COMPA 11
#define V_TIMER1_COMPB 12
#define V_USART_RX 18
#define V_USART_UDRE 19

/* the task markers of flight.h */
enum { M_IDLE = 1, M_PARSE, M_TICK, M_PPM, M_CHECKS, M_CONTROL, M_PWM, M_LOG, M_TICK_END,
       M_BOOT, M_IMU };
enum { T_IMU, T_PPM, T_CHECKS, T_CONTROL, T_PWM, T_LOG, T_COUNT };

typedef struct { u64 cycle; uint8_t kind, value; } event_t; /* kind: 0 RX byte, 1 ICP1 level */

static struct {
    avr_t *avr;
    int released;
    u64 origin;
    /* external events, in time order, consumed from `next` */
    event_t *ev;
    size_t n_ev, cap_ev, next_ev;
    u64 limit;
    int stop;
    /* USART0 */
    uint8_t ucsr0a, ucsr0b, ucsr0c, ubrrl, ubrrh;
    uint8_t fifo[2], fifo_n;
    u64 shift_end;       /* absolute cycle the shift register's byte ends */
    int udr_full;        /* UDR0 holds a byte waiting for the shift register */
    uint8_t udr_byte;
    u64 byte_cycles;
    /* Timer1 */
    uint8_t tccr1a, tccr1b, timsk1, tifr1, temp, icp_level;
    uint16_t icr1, ocr1[2], tcnt1_start;
    u64 comp_at[2];      /* absolute cycle OCF1A / OCF1B is set next, 0: none */
    /* Timer0/2 registers as written */
    uint8_t tccr0a, tccr0b, tccr2a, tccr2b;
    /* interrupts */
    avr_int_vector_t v_rx, v_udre, v_capt, v_comp[2];
    u64 isr_start, isr_cycles;
    int in_isr;
    /* task accounting */
    int task;            /* marker of the running segment */
    u64 seg_start, seg_isr; /* its start and the ISR cycles at its start */
    u64 acc[T_COUNT], parse_acc, tick_start, tick_isr;
    uint32_t drains, tick_parse, tick_drains;
    int in_tick;
    /* counters */
    uint32_t rx_dor, capture_overwrites, late_inputs, udr_collisions;
    u64 instructions;
    /* the profile: per flash word, executions and cycles (ISR entries charged to the vector) */
    u64 *prof_n, *prof_c;
    /* outputs of the window */
    unsigned char *tx, *ocr, *ticks;
    size_t tx_n, tx_cap, ocr_n, ocr_cap, ticks_n, ticks_cap;
    uint32_t tx_count, ocr_count, tick_count;
} B;

static void put(unsigned char **buf, size_t *n, size_t *cap, const void *p, size_t len)
{
    if (*n + len > *cap) {
        *cap = (*n + len) * 2 + 256;
        *buf = realloc(*buf, *cap);
        if (!*buf)
            die("out of memory");
    }
    memcpy(*buf + *n, p, len);
    *n += len;
}
#define PUT(which, value)                                                                    \
    do {                                                                                     \
        __typeof__(value) v_ = (value);                                                      \
        put(&B.which, &B.which##_n, &B.which##_cap, &v_, sizeof v_);                         \
    } while (0)

static u64 now(void) { return B.avr->cycle; }
static u64 rel(u64 cycle) { return cycle - B.origin; }

/* ---- interrupts: each of ours pending exactly while its flag and enable are both set ---- */

static void want(avr_int_vector_t *v, int cond)
{
    if (cond && !v->pending)
        avr_raise_interrupt(B.avr, v);
    else if (!cond && v->pending)
        avr_clear_interrupt(B.avr, v);
}

static void update_irqs(void)
{
    want(&B.v_rx, B.fifo_n && (B.ucsr0b >> RXCIE0 & 1));
    want(&B.v_udre, !B.udr_full && (B.ucsr0b >> UDRIE0 & 1) && (B.ucsr0b >> TXEN0 & 1));
    want(&B.v_capt, (B.tifr1 >> ICF1 & 1) && (B.timsk1 >> ICIE1 & 1));
    want(&B.v_comp[0], (B.tifr1 >> OCF1A & 1) && (B.timsk1 >> OCIE1A & 1));
    want(&B.v_comp[1], (B.tifr1 >> OCF1B & 1) && (B.timsk1 >> OCIE1B & 1));
}

/* the enable bits simavr's dispatcher reads, mirrored into data space */
static void mirror(void)
{
    B.avr->data[A_UCSR0B] = B.ucsr0b;
    B.avr->data[A_TIMSK1] = B.timsk1;
}


static void on_running(struct avr_irq_t *irq, uint32_t value, void *param)
{
    avr_int_vector_t *v = param;
    if (value) {
        /* the chip's response: PC pushed, I cleared, 4 cycles before the vector's JMP */
        B.isr_start = now();
        B.avr->cycle += 4;
        B.in_isr = 1;
        if (v == &B.v_capt)
            B.tifr1 &= ~(1 << ICF1); /* cleared by hardware when the vector executes */
        if (v == &B.v_comp[0])
            B.tifr1 &= ~(1 << OCF1A);
        if (v == &B.v_comp[1])
            B.tifr1 &= ~(1 << OCF1B);
        update_irqs();
    } else if (B.in_isr) {
        B.isr_cycles += now() + 4 - B.isr_start; /* RETI: 4 cycles from its start */
        B.in_isr = 0;
    }
}

static void init_vector(avr_int_vector_t *v, uint8_t number, uint16_t enable_reg, uint8_t bit)
{
    memset(v, 0, sizeof *v);
    v->vector = number;
    v->enable = (avr_regbit_t){.reg = enable_reg, .bit = bit, .mask = 1};
    avr_register_vector(B.avr, v);
    avr_irq_register_notify(v->irq + AVR_INT_IRQ_RUNNING, on_running, v);
}

/* ---- Timer1 ---- */

static int t1_prescaler(void)
{
    static const int div[8] = {0, 1, 8, 64, 256, 1024, 0, 0};
    return div[B.tccr1b & 7];
}

static uint16_t tcnt1_at(u64 cycle)
{
    int p = t1_prescaler();
    if (!B.released || !p || cycle < B.origin)
        return B.tcnt1_start;
    return (uint16_t)(B.tcnt1_start + (cycle - B.origin) / p);
}

static void schedule_comp(int ch);
static void arm_timer(void);

static const uint8_t comp_flag[2] = {OCF1A, OCF1B}, comp_enable[2] = {OCIE1A, OCIE1B};

static void comp_fire(int ch)
{
    B.tifr1 |= 1 << comp_flag[ch];
    B.comp_at[ch] = 0;
    schedule_comp(ch);
    update_irqs();
}

/* OCF1x is set at the timer tick after TCNT1 == OCR1x: when TCNT1 becomes OCR1x + 1 */
static void schedule_comp(int ch)
{
    int p = t1_prescaler();
    B.comp_at[ch] = 0;
    if (!B.released || !p || !(B.timsk1 >> comp_enable[ch] & 1))
        return;
    u64 c = now() > B.origin ? now() : B.origin;
    u64 k_now = (c - B.origin) / p; /* timer ticks so far: TCNT1 = start + k_now */
    uint16_t d = (uint16_t)(B.ocr1[ch] + 1 - B.tcnt1_start - (uint16_t)k_now);
    B.comp_at[ch] = B.origin + (k_now + (d ? d : 65536u)) * p;
    arm_timer();
}

static void schedule_compares(void)
{
    schedule_comp(0);
    schedule_comp(1);
}

/* ---- USART0 ---- */

static void usart_baud(void)
{
    u64 per_bit = ((u64)((B.ubrrh << 8) | B.ubrrl) + 1) * ((B.ucsr0a >> U2X0 & 1) ? 8 : 16);
    B.byte_cycles = per_bit * 10; /* 8N1: start, 8 data, stop */
}

static void tx_emit(u64 stop_cycle, uint8_t byte)
{
    u64 r = rel(stop_cycle);
    PUT(tx, r);
    PUT(tx, byte);
    B.tx_count++;
}

/* the byte in UDR0 moves into the shift register when it frees, UDRE0 is set again */
static void udr_to_shift(u64 t)
{
    if (B.udr_full && B.shift_end <= t) {
        u64 s0 = B.shift_end;
        B.shift_end = s0 + B.byte_cycles;
        tx_emit(B.shift_end, B.udr_byte);
        B.udr_full = 0;
        update_irqs();
    }
}

static void udr_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    if (!(B.ucsr0b >> TXEN0 & 1))
        return;
    u64 w = now();
    if (B.udr_full) {
        B.udr_collisions++; /* written while UDRE0 was clear: the chip ignores it */
        return;
    }
    if (B.shift_end <= w) {
        B.shift_end = w + B.byte_cycles;
        tx_emit(B.shift_end, v);
    } else {
        B.udr_full = 1;
        B.udr_byte = v;
        arm_timer();
    }
    update_irqs();
}

static uint8_t udr_read(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    if (!B.fifo_n)
        return 0;
    uint8_t c = B.fifo[0];
    B.fifo[0] = B.fifo[1];
    B.fifo_n--;
    update_irqs();
    return c;
}

static void rx_byte(uint8_t byte)
{
    if (!(B.ucsr0b >> RXEN0 & 1))
        return;
    if (B.fifo_n == 2) {
        B.rx_dor++;
        B.ucsr0a |= 1 << DOR0;
        return;
    }
    B.fifo[B.fifo_n++] = byte;
    update_irqs();
}

static void icp_level(u64 cycle, uint8_t level)
{
    if (level == B.icp_level)
        return;
    B.icp_level = level;
    int rising = (B.tccr1b >> ICES1) & 1;
    if ((level != 0) != rising)
        return;
    if (B.tifr1 >> ICF1 & 1)
        B.capture_overwrites++;
    B.icr1 = tcnt1_at(cycle);
    B.tifr1 |= 1 << ICF1;
    update_irqs();
}

/* ---- the one simavr cycle timer: the next external event, UDR0 move, OCF1x, or the limit ---- */

static u64 next_due(void)
{
    u64 t = B.limit;
    if (B.next_ev < B.n_ev && B.ev[B.next_ev].cycle < t)
        t = B.ev[B.next_ev].cycle;
    if (B.udr_full && B.shift_end < t)
        t = B.shift_end;
    for (int ch = 0; ch < 2; ch++)
        if (B.comp_at[ch] && B.comp_at[ch] < t)
            t = B.comp_at[ch];
    return t;
}

static avr_cycle_count_t on_timer(struct avr_t *avr, avr_cycle_count_t when, void *param)
{
    u64 t = when;
    while (B.next_ev < B.n_ev && B.ev[B.next_ev].cycle <= t) {
        event_t *e = &B.ev[B.next_ev++];
        if (e->kind == 0)
            rx_byte(e->value);
        else
            icp_level(e->cycle, e->value);
    }
    udr_to_shift(t);
    for (int ch = 0; ch < 2; ch++)
        if (B.comp_at[ch] && B.comp_at[ch] <= t)
            comp_fire(ch);
    if (B.limit <= t) {
        B.stop = 1;
        return 0;
    }
    u64 n = next_due();
    return n > t ? n : t + 1;
}

static void arm_timer(void)
{
    u64 t = next_due();
    u64 c = now();
    avr_cycle_timer_register(B.avr, t > c ? t - c : 0, on_timer, NULL);
}

/* ---- register handlers ---- */

static void io_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param);
static uint8_t io_read(struct avr_t *avr, avr_io_addr_t addr, void *param);

static void task_marker(uint8_t id);

static void io_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    switch (addr) {
    case A_GPIOR0:
        avr->data[addr] = v;
        task_marker(v);
        return;
    case A_GTCCR:
        avr->data[addr] = v & ~(1 << TSM);
        if (v >> TSM & 1)
            return;
        if (!B.released) {
            B.released = 1;
            B.origin = now() + 1; /* the timers count from the cycle after the OUT */
            schedule_compares();
        }
        return;
    case A_TCCR0A: B.tccr0a = v; break;
    case A_TCCR0B: B.tccr0b = v; break;
    case A_TCCR2A: B.tccr2a = v; break;
    case A_TCCR2B: B.tccr2b = v; break;
    case A_OCR0A: case A_OCR0B: case A_OCR2A: case A_OCR2B:
        avr->data[addr] = v;
        if (B.released) {
            uint8_t ch = addr == A_OCR0A ? 0 : addr == A_OCR0B ? 1 : addr == A_OCR2A ? 2 : 3;
            u64 r = rel(now());
            PUT(ocr, r);
            PUT(ocr, ch);
            PUT(ocr, v);
            B.ocr_count++;
        }
        return;
    case A_TCCR1A: B.tccr1a = v; break;
    case A_TCCR1B: B.tccr1b = v; schedule_compares(); break;
    case A_TIMSK1: B.timsk1 = v; mirror(); schedule_compares(); update_irqs(); return;
    case A_TIFR1: B.tifr1 &= ~v; update_irqs(); return; /* a one clears the flag */
    case A_TCNT1H: case A_ICR1H: case A_OCR1AH: case A_OCR1BH: B.temp = v; return;
    case A_TCNT1L:
        if (B.released)
            die("TCNT1 written after the timers started (not modelled)");
        B.tcnt1_start = (uint16_t)(B.temp << 8 | v);
        return;
    case A_ICR1L: return; /* ICR1 is an input in normal mode */
    case A_OCR1AL: B.ocr1[0] = (uint16_t)(B.temp << 8 | v); schedule_comp(0); return;
    case A_OCR1BL: B.ocr1[1] = (uint16_t)(B.temp << 8 | v); schedule_comp(1); return;
    case A_UCSR0A:
        B.ucsr0a = (B.ucsr0a & ~(1 << U2X0)) | (v & (1 << U2X0));
        usart_baud();
        return;
    case A_UCSR0B: B.ucsr0b = v; mirror(); update_irqs(); return;
    case A_UCSR0C: B.ucsr0c = v; return;
    case A_UBRR0L: B.ubrrl = v; usart_baud(); return;
    case A_UBRR0H: B.ubrrh = v & 0x0F; usart_baud(); return;
    case A_UDR0: udr_write(avr, addr, v, param); return;
    default: break;
    }
    avr->data[addr] = v;
}

static uint8_t io_read(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    switch (addr) {
    case A_TCNT1L: {
        uint16_t t = tcnt1_at(now());
        B.temp = t >> 8;
        return (uint8_t)t;
    }
    case A_ICR1L: B.temp = B.icr1 >> 8; return (uint8_t)B.icr1;
    case A_OCR1AL: B.temp = B.ocr1[0] >> 8; return (uint8_t)B.ocr1[0];
    case A_OCR1BL: B.temp = B.ocr1[1] >> 8; return (uint8_t)B.ocr1[1];
    case A_TCNT1H: case A_ICR1H: case A_OCR1AH: case A_OCR1BH: return B.temp;
    case A_TIFR1: return B.tifr1;
    case A_TIMSK1: return B.timsk1;
    case A_TCCR1A: return B.tccr1a;
    case A_TCCR1B: return B.tccr1b;
    case A_UCSR0A:
        return (uint8_t)(B.ucsr0a | (B.fifo_n ? 1 << RXC0 : 0) | (B.udr_full ? 0 : 1 << UDRE0));
    case A_UCSR0B: return B.ucsr0b;
    case A_UCSR0C: return B.ucsr0c;
    case A_UDR0: return udr_read(avr, addr, param);
    default: return avr->data[addr];
    }
}

static void take_register(avr_io_addr_t addr)
{
    avr_io_addr_t a = AVR_DATA_TO_IO(addr);
    B.avr->io[a].r.c = io_read;
    B.avr->io[a].r.param = NULL;
    B.avr->io[a].w.c = io_write;
    B.avr->io[a].w.param = NULL;
}

/* ---- task accounting: each marker closes the running segment ---- */

static void close_segment(u64 at)
{
    u64 net = at - B.seg_start - (B.isr_cycles - B.seg_isr);
    switch (B.task) {
    case M_PARSE: B.parse_acc += net; break;
    case M_TICK: case M_IMU: B.acc[T_IMU] += net; break;
    case M_PPM: B.acc[T_PPM] += net; break;
    case M_CHECKS: B.acc[T_CHECKS] += net; break;
    case M_CONTROL: B.acc[T_CONTROL] += net; break;
    case M_PWM: B.acc[T_PWM] += net; break;
    case M_LOG: B.acc[T_LOG] += net; break;
    default: break;
    }
}

static void task_marker(uint8_t id)
{
    u64 at = now();
    close_segment(at);
    if (id == M_TICK && !B.in_tick) {
        B.in_tick = 1;
        B.tick_start = at;
        B.tick_isr = B.isr_cycles;
        memset(B.acc, 0, sizeof B.acc);
        B.acc[T_IMU] = B.parse_acc;
        B.tick_parse = (uint32_t)B.parse_acc;
        B.tick_drains = B.drains;
        B.parse_acc = 0;
        B.drains = 0;
    } else if (id == M_TICK_END && B.in_tick) {
        B.in_tick = 0;
        u64 s = rel(B.tick_start), e = rel(at);
        PUT(ticks, s);
        PUT(ticks, e);
        for (int i = 0; i < T_COUNT; i++) {
            uint32_t c = (uint32_t)B.acc[i];
            PUT(ticks, c);
        }
        uint32_t isr = (uint32_t)(B.isr_cycles - B.tick_isr);
        PUT(ticks, isr);
        PUT(ticks, B.tick_parse);
        PUT(ticks, B.tick_drains);
        B.tick_count++;
    }
    if (id == M_PARSE)
        B.drains++;
    B.task = id;
    B.seg_start = at;
    B.seg_isr = B.isr_cycles;
}

/* ---- running ---- */

static void run(void)
{
    avr_t *avr = B.avr;
    B.stop = 0;
    while (!B.stop) {
        avr_flashaddr_t pc = avr->pc;
        u64 before = avr->cycle;
        int state = avr_run(avr);
        B.instructions++;
        if (pc < avr->flashend + 1u) { /* libsimavr 1.6 runs one instruction per call */
            B.prof_n[pc >> 1]++;
            B.prof_c[pc >> 1] += avr->cycle - before;
        }
        if (state == cpu_Done || state == cpu_Crashed)
            die("the firmware stopped (%s) at pc 0x%04x", state == cpu_Done ? "done" : "crashed",
                avr->pc);
        /* after RETI or SEI one instruction, not simavr's two, before the next interrupt */
        if (avr->interrupt_state < 0)
            avr->interrupt_state = avr_has_pending_interrupts(avr) ? 1 : 0;
    }
}

static void add_events(uint8_t kind)
{
    uint32_t n;
    read_exact(&n, 4);
    if (B.next_ev > 0) { /* drop the consumed ones */
        memmove(B.ev, B.ev + B.next_ev, (B.n_ev - B.next_ev) * sizeof *B.ev);
        B.n_ev -= B.next_ev;
        B.next_ev = 0;
    }
    if (B.n_ev + n > B.cap_ev) {
        B.cap_ev = (B.n_ev + n) * 2 + 64;
        B.ev = realloc(B.ev, B.cap_ev * sizeof *B.ev);
        if (!B.ev)
            die("out of memory");
    }
    /* merge by cycle: RX and ICP1 arrive as two sorted runs */
    size_t start = B.n_ev;
    for (uint32_t i = 0; i < n; i++) {
        u64 cycle;
        uint8_t value;
        read_exact(&cycle, 8);
        read_exact(&value, 1);
        u64 abs_cycle = cycle + B.origin;
        if (abs_cycle < now()) {
            abs_cycle = now();
            B.late_inputs++;
        }
        B.ev[B.n_ev++] = (event_t){abs_cycle, kind, value};
    }
    /* insertion merge of the new run into the pending ones (both short per window) */
    for (size_t i = start; i < B.n_ev; i++) {
        event_t e = B.ev[i];
        size_t j = i;
        while (j > B.next_ev && B.ev[j - 1].cycle > e.cycle) {
            B.ev[j] = B.ev[j - 1];
            j--;
        }
        B.ev[j] = e;
    }
}

static void boot(void)
{
    B.limit = (u64)-1;
    B.stop = 0;
    u64 cap = 100000000ULL; /* crt0 and setup() take well under this */
    while (!B.released) {
        int state = avr_run(B.avr);
        if (state == cpu_Done || state == cpu_Crashed || B.avr->cycle > cap)
            die("the firmware never released its timers (GTCCR TSM): not the KayLion flight "
                "firmware?");
        if (B.avr->interrupt_state < 0)
            B.avr->interrupt_state = avr_has_pending_interrupts(B.avr) ? 1 : 0;
    }
    write_out("B", 1);
    write_out(&B.origin, 8);
    uint8_t regs[11] = {B.tccr0a, B.tccr0b, B.tccr2a, B.tccr2b, B.tccr1a, B.tccr1b, B.ucsr0b,
                        B.ucsr0c, B.ubrrl, B.ubrrh, (uint8_t)(B.ucsr0a >> U2X0 & 1)};
    write_out(regs, sizeof regs);
    fflush(stdout);
}

static void run_until(void)
{
    u64 limit;
    read_exact(&limit, 8);
    B.limit = limit + B.origin;
    if (B.limit > now()) {
        arm_timer();
        run();
    }
    u64 r = rel(now());
    write_out("U", 1);
    write_out(&r, 8);
    write_out(&B.tx_count, 4);
    write_out(B.tx, B.tx_n);
    write_out(&B.ocr_count, 4);
    write_out(B.ocr, B.ocr_n);
    write_out(&B.tick_count, 4);
    write_out(B.ticks, B.ticks_n);
    uint32_t counters[4] = {B.rx_dor, B.capture_overwrites, B.late_inputs, B.udr_collisions};
    write_out(counters, sizeof counters);
    write_out(&B.isr_cycles, 8);
    write_out(&B.instructions, 8);
    fflush(stdout);
    B.tx_n = B.ocr_n = B.ticks_n = 0;
    B.tx_count = B.ocr_count = B.tick_count = 0;
}

static void read_memory(void)
{
    uint16_t addr, len;
    read_exact(&addr, 2);
    read_exact(&len, 2);
    if ((uint32_t)addr + len > (uint32_t)B.avr->ramend + 1)
        die("memory read past RAMEND");
    write_out("M", 1);
    write_out(B.avr->data + addr, len);
    fflush(stdout);
}

static void profile(void)
{
    uint32_t words = (avr_flashaddr_t)(B.avr->flashend + 1) / 2, n = 0;
    for (uint32_t i = 0; i < words; i++)
        n += B.prof_n[i] != 0;
    write_out("P", 1);
    write_out(&n, 4);
    for (uint32_t i = 0; i < words; i++) {
        if (!B.prof_n[i])
            continue;
        uint32_t a = i * 2;
        write_out(&a, 4);
        write_out(&B.prof_n[i], 8);
        write_out(&B.prof_c[i], 8);
    }
    fflush(stdout);
}

int main(int argc, char **argv)
{
    avr_t *avr = lockstep_load(argc, argv, "atmega328p", 8000000UL);
    B.avr = avr;
    B.prof_n = calloc((avr->flashend + 1) / 2, sizeof *B.prof_n);
    B.prof_c = calloc((avr->flashend + 1) / 2, sizeof *B.prof_c);
    if (!B.prof_n || !B.prof_c)
        die("out of memory");
    /* paint the SRAM above the registers so the driver can find the stack's deepest point */
    memset(avr->data + 0x100, 0xA5, avr->ramend + 1 - 0x100);
    static const avr_io_addr_t mine[] = {
        A_GPIOR0, A_GTCCR, A_TCCR0A, A_TCCR0B, A_OCR0A, A_OCR0B, A_TCCR2A, A_TCCR2B, A_OCR2A,
        A_OCR2B, A_TIFR1, A_TIMSK1, A_TCCR1A, A_TCCR1B, A_TCNT1L, A_TCNT1H, A_ICR1L, A_ICR1H,
        A_OCR1AL, A_OCR1AH, A_OCR1BL, A_OCR1BH, A_UCSR0A, A_UCSR0B, A_UCSR0C, A_UBRR0L,
        A_UBRR0H, A_UDR0};
    for (size_t i = 0; i < sizeof mine / sizeof mine[0]; i++)
        take_register(mine[i]);
    init_vector(&B.v_capt, V_TIMER1_CAPT, A_TIMSK1, ICIE1);
    init_vector(&B.v_comp[0], V_TIMER1_COMPA, A_TIMSK1, OCIE1A);
    init_vector(&B.v_comp[1], V_TIMER1_COMPB, A_TIMSK1, OCIE1B);
    init_vector(&B.v_rx, V_USART_RX, A_UCSR0B, RXCIE0);
    init_vector(&B.v_udre, V_USART_UDRE, A_UCSR0B, UDRIE0);
    B.icp_level = 0;
    usart_baud();
    for (;;) {
        int cmd = getchar();
        switch (cmd) {
        case 'B': boot(); break;
        case 'R': add_events(0); break;
        case 'E': add_events(1); break;
        case 'U': run_until(); break;
        case 'M': read_memory(); break;
        case 'P': profile(); break;
        case EOF:
        case 'Q': return 0;
        default: die("unknown command %d", cmd);
        }
    }
}
