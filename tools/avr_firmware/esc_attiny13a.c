/*
 * The KayLion brushed ESC (ATtiny13A at 9.6 MHz): measure the flight CPU's PWM command on PB3,
 * drive the MOSFET with Timer0's fast PWM on OC0A (PB0). The model of this program, and where
 * its design comes from, is firmware_model/esc_attiny13a.py (WIRE_FORMATS §5):
 *   - Timer0 at F_CPU / 8 (0.833 us a tick), fast PWM (4.69 kHz), overflow every 256 ticks;
 *   - PCINT0 (PB3, any edge): a u16 timestamp (software overflow count << 8 | TCNT0, corrected
 *     for an overflow not yet serviced); a rising edge measures the period, a falling edge the
 *     high time and flags the main loop once two rising edges have been seen;
 *   - TIM0_OVF: overflow count, and the idle count of overflows without an edge: the pin held
 *     high for FULL_ON_OVF is the 100 % command (OCR0A 255), held low for TIMEOUT_OVF a lost
 *     command (OCR0A 0, the measurement starts afresh);
 *   - main loop: d = (high * 256 + period / 2) / period, the command's (OCR + 1) as a ratio
 *     of its own period (the two RC oscillators' mismatch cancels); OCR0A = 0 for d == 0 (and
 *     OC0A disconnected, so the MOSFET sees 0 %, not fast PWM's 1/256 spike), 255 for
 *     d >= 256, else d - 1. OCR0A is double-buffered: a write takes effect at the next BOTTOM.
 * Fuses: the internal 9.6 MHz RC without CKDIV8 (lfuse 0x7A); setup also clears the clock
 * prescaler, so a chip with the factory CKDIV8 runs at 9.6 MHz as well.
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <stdint.h>

#define FULL_ON_OVF 11 /* 2.13..2.35 ms: longer than one 2.048 ms command period */
#define TIMEOUT_OVF 29 /* 6.0..6.2 ms: about three periods */
#define CMD_PIN PB3
#define OUT_PIN PB0

static volatile uint8_t ovf, idle, rises, flag;
static volatile uint16_t t_rise, period, high;

static void set_output(uint8_t ocr)
{
    OCR0A = ocr;
    if (ocr)
        TCCR0A |= _BV(COM0A1);
    else
        TCCR0A &= ~_BV(COM0A1);
}

ISR(PCINT0_vect)
{
    uint8_t t = TCNT0;
    uint8_t o = ovf;
    if ((TIFR0 & _BV(TOV0)) && t < 128)
        o++; /* the overflow happened before this read, its ISR has not run */
    uint16_t now = (uint16_t)o << 8 | t;
    idle = 0;
    if (PINB & _BV(CMD_PIN)) {
        period = now - t_rise;
        t_rise = now;
        if (rises < 2)
            rises++;
    } else {
        high = now - t_rise;
        if (rises >= 2 && period)
            flag = 1;
    }
}

ISR(TIM0_OVF_vect)
{
    ovf++;
    uint8_t i = idle;
    if (i != 255)
        idle = ++i;
    if (PINB & _BV(CMD_PIN)) {
        if (i == FULL_ON_OVF)
            set_output(255);
    } else if (i == TIMEOUT_OVF) {
        set_output(0);
        rises = 0;
    }
}

int main(void)
{
    CLKPR = _BV(CLKPCE);
    CLKPR = 0; /* 9.6 MHz, whatever CKDIV8 says */
    DDRB = _BV(OUT_PIN);
    TCCR0A = _BV(WGM01) | _BV(WGM00); /* fast PWM, OC0A connected once there is a command */
    TCCR0B = _BV(CS01);               /* F_CPU / 8 */
    TIMSK0 = _BV(TOIE0);
    PCMSK = _BV(PCINT3);
    GIMSK = _BV(PCIE);
    sei();
    for (;;) {
        if (!flag)
            continue;
        cli();
        uint16_t h = high, p = period;
        flag = 0;
        sei();
        uint32_t d = (((uint32_t)h << 8) + (p >> 1)) / p;
        uint8_t ocr = d == 0 ? 0 : d >= 256 ? 255 : (uint8_t)(d - 1);
        cli(); /* TCCR0A is shared with the overflow ISR's set_output */
        set_output(ocr);
        sei();
    }
}
