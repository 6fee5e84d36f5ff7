/*
 * USART0 as Arduino's HardwareSerial drives it, and the firmware clock
 * (firmware_model/usart.py, firmware_model/flight_firmware.py).
 *
 * RX: USART_RX moves each byte from UDR0 into a KL_RX_BUFFER ring (head/tail u8, size - 1
 * usable; a full ring drops the byte), the ISR costs.toml `uart_rx_isr` counts. The IMU task
 * reads it with kl_serial_read (kl_kernels.h), as bench_vn100.c does.
 * TX: USART_UDRE moves the next byte of a KL_TX_BUFFER ring into UDR0 and turns itself off
 * when the ring is empty (`uart_udre_isr`). A log record is written into the ring beyond the
 * head the ISR sees and made its at once (kl_record_commit), or dropped whole when a byte did
 * not fit: the model's "the record into the TX ring at the end of the log segment, or
 * dropped" (firmware_model/logger.py). The boot's header line is Serial.print's blocking
 * write, byte by byte.
 *
 * Clock: Timer1 counts from the instant main() releases the timers (GTCCR), at F_CPU / the
 * prescaler; kl_clock extends its 16 bits in software on each read, so it must be read at
 * least once per wrap (65.536 ms at 1 us a tick: the idle loop reads it on every pass). TCNT1
 * is read with interrupts off: its high byte comes through the TEMP register that the capture
 * ISR's ICR1 read shares.
 */
#include <avr/interrupt.h>

#include "flight.h"

#define RX_MASK (KL_RX_BUFFER - 1)
#define TX_MASK (KL_TX_BUFFER - 1)

static uint8_t rx_buf[KL_RX_BUFFER];
volatile uint8_t kl_rx_head, kl_rx_tail; /* the idle loop's poll reads them (flight.h) */
#define rx_head kl_rx_head
#define rx_tail kl_rx_tail
static uint8_t tx_buf[KL_TX_BUFFER];
static volatile uint8_t tx_head, tx_tail; /* head: the last byte the UDRE ISR may send */
static uint8_t tx_fill;                   /* a record's bytes so far run from tx_head to here */
static uint8_t tx_overflow;

void kl_usart_init(void)
{
    UBRR0H = (uint8_t)(KL_UBRR >> 8);
    UBRR0L = (uint8_t)KL_UBRR;
    UCSR0A = KL_U2X ? _BV(U2X0) : 0;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t i = (rx_head + 1) & RX_MASK;
    if (i != rx_tail) {
        rx_buf[rx_head] = c;
        rx_head = i;
    }
}

ISR(USART_UDRE_vect)
{
    uint8_t t = tx_tail;
    UDR0 = tx_buf[t];
    t = (t + 1) & TX_MASK;
    tx_tail = t;
    if (t == tx_head)
        UCSR0B &= ~_BV(UDRIE0);
}

int16_t kl_serial_read(void)
{
    uint8_t t = rx_tail;
    if (t == rx_head)
        return -1;
    uint8_t c = rx_buf[t];
    rx_tail = (t + 1) & RX_MASK;
    return c;
}

uint8_t kl_serial_available(void)
{
    return (uint8_t)(rx_head - rx_tail) & RX_MASK;
}

void kl_serial_write_blocking(uint8_t c)
{
    uint8_t i = (tx_head + 1) & TX_MASK;
    while (i == tx_tail) {
    }
    tx_buf[tx_head] = c;
    uint8_t sreg = SREG;
    cli(); /* UCSR0B is shared with the ISR, which may clear UDRIE0 between our read and write */
    tx_head = i;
    UCSR0B |= _BV(UDRIE0);
    SREG = sreg;
}

void kl_record_begin(void)
{
    tx_fill = tx_head;
    tx_overflow = 0;
}

uint8_t kl_serial_write(uint8_t c)
{
    uint8_t i = (tx_fill + 1) & TX_MASK;
    if (i == tx_tail) {
        tx_overflow = 1;
        return 0;
    }
    tx_buf[tx_fill] = c;
    tx_fill = i;
    return 1;
}

uint8_t kl_record_commit(void)
{
    if (tx_overflow)
        return 0;
    uint8_t sreg = SREG;
    cli();
    tx_head = tx_fill;
    UCSR0B |= _BV(UDRIE0);
    SREG = sreg;
    return 1;
}

static uint16_t clock_hi, clock_last;

uint32_t kl_clock(void)
{
    uint8_t sreg = SREG;
    cli();
    uint16_t t = TCNT1;
    SREG = sreg;
    if (t < clock_last)
        clock_hi++;
    clock_last = t;
    return ((uint32_t)clock_hi << 16) | t;
}
