/*
 * The ESC firmware's binary as an ESC: libsimavr runs the ATtiny13A's CPU on the ELF, in
 * lockstep with a driver on stdin/stdout (hil_bridge/simavr_esc.py), which hands it the
 * command pin's (PB3) level changes of a window and asks it to run to the window's end; it
 * answers with the gate's duty changes: OC0A's compare value in effect while OC0A is
 * connected, 0 while it is not (the firmware's "off").
 *
 * The pattern is the flight board's (tools/avr/simavr_board.c): the CPU is simavr's, the two
 * peripherals the firmware uses are this bench's, written to the datasheet (and to
 * firmware_model/esc_attiny13a.py, which models the same), so that what is compared is the
 * firmware, not simavr's peripheral models:
 *   - Timer0: TCNT0 = (cycles since time zero) / 8 mod 256 for CS0 = 2 (the firmware's only
 *     setting), TOV0 at each BOTTOM (every 2048 cycles), the TIM0_OVF interrupt while TOV0
 *     and TOIE0, TOV0 cleared by the vector or a one written to TIFR0; fast PWM's OCR0A
 *     double-buffered: a write takes effect at the next BOTTOM; COM0A1 (TCCR0A) connects
 *     OC0A at once.
 *   - PB3's pin change: PINB reads the level the driver gave; a change with PCINT3 in PCMSK
 *     sets PCIF, the PCINT0 interrupt while PCIF and PCIE (GIMSK); PCIF cleared by the
 *     vector or a one written to GIFR.
 *   - Time zero is the TCCR0B write that starts Timer0 (the model's time zero, its first
 *     BOTTOM); crt0 and the setup before it run at boot.
 * The core corrections are the flight board's: 4 cycles of interrupt response, one main
 * instruction after RETI/SEI before the next interrupt.
 *
 * Protocol (little-endian; the runner answers the commands marked =>):
 *   'B'                         => 'B' u64 origin
 *   'E' u32 n, n x (u64 cycle, u8 level)    PB3 levels (a level PB3 has already is no change)
 *   'U' u64 limit               => 'U' u64 now, u32 n, n x (u64 cycle, u8 duty) gate changes,
 *                                  u64 isr_cycles, u64 instructions
 *   'Q'                         (quit)
 * Cycles in commands and answers count from the origin; running to `limit` runs the cycles
 * before it.
 *
 * Usage: simavr_esc FIRMWARE.elf [F_CPU]
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_interrupts.h"
#include "sim_io.h"

#define LOCKSTEP_NAME "simavr_esc"
#include "simavr_lockstep.h"

typedef unsigned long long u64;

/* ATtiny13A data-space addresses (avr-libc iotn13a.h, I/O + 0x20) */
enum {
    A_PCMSK = 0x35, A_PINB = 0x36, A_TCCR0A = 0x4F, A_TCNT0 = 0x52, A_TCCR0B = 0x53,
    A_OCR0A = 0x56, A_TIFR0 = 0x58, A_TIMSK0 = 0x59, A_GIFR = 0x5A, A_GIMSK = 0x5B,
};
#define TOV0 1
#define TOIE0 1
#define PCIF 5
#define PCIE 5
#define COM0A1 7
#define CMD_BIT 3
#define V_PCINT0 2
#define V_TIM0_OVF 3
#define OVF_CYCLES 2048u /* 256 ticks of F_CPU / 8 */

typedef struct { u64 cycle; uint8_t level; } event_t;

static struct {
    avr_t *avr;
    int released, stop, in_isr;
    u64 origin, limit, next_ovf, isr_start, isr_cycles, instructions;
    event_t *ev;
    size_t n_ev, cap_ev, next_ev;
    uint8_t tccr0a, tccr0b, tifr0, timsk0, gifr, gimsk, pcmsk, pin;
    uint8_t ocr_buf, ocr_active, duty;
    avr_int_vector_t v_pcint, v_ovf;
    unsigned char *out;
    size_t out_n, out_cap;
    uint32_t out_count;
} E;

static u64 now(void) { return E.avr->cycle; }

static void want(avr_int_vector_t *v, int cond)
{
    if (cond && !v->pending)
        avr_raise_interrupt(E.avr, v);
    else if (!cond && v->pending)
        avr_clear_interrupt(E.avr, v);
}

static void update_irqs(void)
{
    want(&E.v_ovf, (E.tifr0 >> TOV0 & 1) && (E.timsk0 >> TOIE0 & 1));
    want(&E.v_pcint, (E.gifr >> PCIF & 1) && (E.gimsk >> PCIE & 1));
}

/* the gate's duty: the compare value in effect while OC0A is connected, else 0 */
static void update_duty(u64 at)
{
    uint8_t d = (E.tccr0a >> COM0A1 & 1) ? E.ocr_active : 0;
    if (d == E.duty || !E.released)
        return;
    E.duty = d;
    u64 r = at - E.origin;
    if (E.out_n + 9 > E.out_cap) {
        E.out_cap = E.out_cap * 2 + 256;
        E.out = realloc(E.out, E.out_cap);
        if (!E.out)
            die("out of memory");
    }
    memcpy(E.out + E.out_n, &r, 8);
    E.out[E.out_n + 8] = d;
    E.out_n += 9;
    E.out_count++;
}

static void on_running(struct avr_irq_t *irq, uint32_t value, void *param)
{
    avr_int_vector_t *v = param;
    if (value) {
        E.isr_start = now();
        E.avr->cycle += 4; /* the chip's response: PC pushed, I cleared */
        E.in_isr = 1;
        if (v == &E.v_ovf)
            E.tifr0 &= ~(1 << TOV0);
        else
            E.gifr &= ~(1 << PCIF);
        update_irqs();
    } else if (E.in_isr) {
        E.isr_cycles += now() + 4 - E.isr_start;
        E.in_isr = 0;
    }
}

static void init_vector(avr_int_vector_t *v, uint8_t number, uint16_t enable_reg, uint8_t bit)
{
    memset(v, 0, sizeof *v);
    v->vector = number;
    v->enable = (avr_regbit_t){.reg = enable_reg, .bit = bit, .mask = 1};
    avr_register_vector(E.avr, v);
    avr_irq_register_notify(v->irq + AVR_INT_IRQ_RUNNING, on_running, v);
}

/* ---- the one cycle timer: the next pin change, BOTTOM, or the limit ---- */

static u64 next_due(void)
{
    u64 t = E.limit;
    if (E.next_ev < E.n_ev && E.ev[E.next_ev].cycle < t)
        t = E.ev[E.next_ev].cycle;
    if (E.released && E.next_ovf < t)
        t = E.next_ovf;
    return t;
}

static void pin_level(uint8_t level)
{
    if (level == E.pin)
        return;
    E.pin = level;
    if (E.pcmsk >> CMD_BIT & 1) {
        E.gifr |= 1 << PCIF;
        update_irqs();
    }
}

static avr_cycle_count_t on_timer(struct avr_t *avr, avr_cycle_count_t when, void *param)
{
    u64 t = when;
    while (E.next_ev < E.n_ev && E.ev[E.next_ev].cycle <= t)
        pin_level(E.ev[E.next_ev++].level);
    while (E.released && E.next_ovf <= t) {
        E.tifr0 |= 1 << TOV0;
        E.ocr_active = E.ocr_buf; /* fast PWM: OCR0A's buffer at BOTTOM */
        update_duty(E.next_ovf);
        E.next_ovf += OVF_CYCLES;
        update_irqs();
    }
    if (E.limit <= t) {
        E.stop = 1;
        return 0;
    }
    u64 n = next_due();
    return n > t ? n : t + 1;
}

static void arm_timer(void)
{
    u64 t = next_due(), c = now();
    avr_cycle_timer_register(E.avr, t > c ? t - c : 0, on_timer, NULL);
}

/* ---- registers ---- */

static void io_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    avr->data[addr] = v;
    switch (addr) {
    case A_TCCR0A: E.tccr0a = v; update_duty(now()); return;
    case A_TCCR0B:
        E.tccr0b = v;
        if ((v & 7) && (v & 7) != 2)
            die("TCCR0B clock select %d: only F_CPU / 8 is modelled", v & 7);
        if ((v & 7) && !E.released) {
            E.released = 1;
            E.origin = now() + 1; /* the timer counts from the cycle after the OUT */
            E.next_ovf = E.origin + OVF_CYCLES;
        }
        return;
    case A_TCNT0:
        if (E.released)
            die("TCNT0 written after the timer started (not modelled)");
        return;
    case A_OCR0A: E.ocr_buf = v; return;
    case A_TIFR0: E.tifr0 &= ~v; update_irqs(); return;
    case A_TIMSK0: E.timsk0 = v; update_irqs(); return;
    case A_GIFR: E.gifr &= ~v; update_irqs(); return;
    case A_GIMSK: E.gimsk = v; update_irqs(); return;
    case A_PCMSK: E.pcmsk = v; return;
    default: return;
    }
}

static uint8_t io_read(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    switch (addr) {
    case A_TCNT0:
        return E.released && now() >= E.origin ? (uint8_t)((now() - E.origin) / 8) : 0;
    case A_TIFR0: return E.tifr0;
    case A_GIFR: return E.gifr;
    case A_PINB: return (uint8_t)(E.pin << CMD_BIT) | (avr->data[0x38] & 1);
    case A_TCCR0A: return E.tccr0a;
    case A_TCCR0B: return E.tccr0b;
    case A_OCR0A: return E.ocr_buf;
    default: return avr->data[addr];
    }
}

static void take_register(avr_io_addr_t addr)
{
    avr_io_addr_t a = AVR_DATA_TO_IO(addr);
    E.avr->io[a].r.c = io_read;
    E.avr->io[a].r.param = NULL;
    E.avr->io[a].w.c = io_write;
    E.avr->io[a].w.param = NULL;
}

/* ---- running ---- */

static void step(void)
{
    int state = avr_run(E.avr);
    E.instructions++;
    if (state == cpu_Done || state == cpu_Crashed)
        die("the firmware stopped (%s) at pc 0x%04x", state == cpu_Done ? "done" : "crashed",
            E.avr->pc);
    if (E.avr->interrupt_state < 0)
        E.avr->interrupt_state = avr_has_pending_interrupts(E.avr) ? 1 : 0;
}

static void boot(void)
{
    E.limit = (u64)-1;
    while (!E.released) {
        step();
        if (E.avr->cycle > 10000000ULL)
            die("the firmware never started Timer0 (TCCR0B): not the KayLion ESC firmware?");
    }
    write_out("B", 1);
    write_out(&E.origin, 8);
    fflush(stdout);
}

static void add_events(void)
{
    uint32_t n;
    read_exact(&n, 4);
    if (E.next_ev > 0) {
        memmove(E.ev, E.ev + E.next_ev, (E.n_ev - E.next_ev) * sizeof *E.ev);
        E.n_ev -= E.next_ev;
        E.next_ev = 0;
    }
    if (E.n_ev + n > E.cap_ev) {
        E.cap_ev = (E.n_ev + n) * 2 + 64;
        E.ev = realloc(E.ev, E.cap_ev * sizeof *E.ev);
        if (!E.ev)
            die("out of memory");
    }
    for (uint32_t i = 0; i < n; i++) {
        u64 cycle;
        uint8_t level;
        read_exact(&cycle, 8);
        read_exact(&level, 1);
        u64 c = cycle + E.origin;
        if (c < now())
            c = now(); /* given after the chip passed it: seen now */
        E.ev[E.n_ev++] = (event_t){c, level ? 1 : 0};
    }
}

static void run_until(void)
{
    u64 limit;
    read_exact(&limit, 8);
    E.limit = limit + E.origin;
    if (E.limit > now()) {
        arm_timer();
        E.stop = 0;
        while (!E.stop)
            step();
    }
    u64 r = now() - E.origin;
    write_out("U", 1);
    write_out(&r, 8);
    write_out(&E.out_count, 4);
    write_out(E.out, E.out_n);
    write_out(&E.isr_cycles, 8);
    write_out(&E.instructions, 8);
    fflush(stdout);
    E.out_n = 0;
    E.out_count = 0;
}

int main(int argc, char **argv)
{
    avr_t *avr = lockstep_load(argc, argv, "attiny13", 9600000UL);
    E.avr = avr;
    static const avr_io_addr_t mine[] = {A_PCMSK, A_PINB, A_TCCR0A, A_TCNT0, A_TCCR0B,
                                         A_OCR0A, A_TIFR0, A_TIMSK0, A_GIFR, A_GIMSK};
    for (size_t i = 0; i < sizeof mine / sizeof mine[0]; i++)
        take_register(mine[i]);
    init_vector(&E.v_pcint, V_PCINT0, A_GIMSK, PCIE);
    init_vector(&E.v_ovf, V_TIM0_OVF, A_TIMSK0, TOIE0);
    for (;;) {
        int cmd = getchar();
        switch (cmd) {
        case 'B': boot(); break;
        case 'E': add_events(); break;
        case 'U': run_until(); break;
        case EOF:
        case 'Q': return 0;
        default: die("unknown command %d", cmd);
        }
    }
}
