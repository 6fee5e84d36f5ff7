/*
 * Log record formatter: the C twin of firmware_model/logger.py FlightLogger.format, for the
 * DEFAULT_LAYOUT of protocols/logrecord.py. Text: decimal values (no leading zeros, '-' for
 * negatives) comma-separated, CR LF; digits come utoa-style (v % 10, v /= 10: one division
 * call for both), uint16_t arithmetic for 8/16-bit fields and uint32_t for 32-bit ones.
 * Binary: A5 5A, LEN, the packed little-endian record, CRC-16/XMODEM over LEN + payload
 * (avr-libc _crc_xmodem_update) MSB first. Bytes go out through kl_serial_write
 * (Serial.write), which the bench links to its own TX ring.
 */
#include <util/crc16.h>

#include "kl_kernels.h"

static void put_u16(uint16_t v)
{
    char digits[5];
    uint8_t n = 0;
    do {
        digits[n++] = '0' + v % 10;
        v /= 10;
    } while (v);
    while (n)
        kl_serial_write(digits[--n]);
}

static void put_s16(int16_t v)
{
    if (v < 0) {
        kl_serial_write('-');
        put_u16(-(uint16_t)v); /* unsigned negation: right for INT16_MIN too */
    } else {
        put_u16((uint16_t)v);
    }
}

static void put_u32(uint32_t v)
{
    char digits[10];
    uint8_t n = 0;
    do {
        digits[n++] = '0' + v % 10;
        v /= 10;
    } while (v);
    while (n)
        kl_serial_write(digits[--n]);
}

void kl_log_text(const kl_log_rec_t *r)
{
    put_u16(r->seq);
    kl_serial_write(',');
    put_u32(r->t_ms);
    const int16_t *s = &r->roll;
    for (uint8_t i = 0; i < 6; i++) {
        kl_serial_write(',');
        put_s16(s[i]);
    }
    const uint16_t *u = &r->thr;
    for (uint8_t i = 0; i < 4; i++) {
        kl_serial_write(',');
        put_u16(u[i]);
    }
    s = &r->u_roll;
    for (uint8_t i = 0; i < 3; i++) {
        kl_serial_write(',');
        put_s16(s[i]);
    }
    const uint8_t *b = &r->m1;
    for (uint8_t i = 0; i < 5; i++) {
        kl_serial_write(',');
        put_u16(b[i]);
    }
    kl_serial_write('\r');
    kl_serial_write('\n');
}

void kl_log_bin(const kl_log_rec_t *r)
{
    const uint8_t *p = (const uint8_t *)r;
    uint8_t len = sizeof *r;
    uint16_t crc = _crc_xmodem_update(0, len);
    kl_serial_write(0xA5);
    kl_serial_write(0x5A);
    kl_serial_write(len);
    for (uint8_t i = 0; i < len; i++) {
        uint8_t c = p[i];
        crc = _crc_xmodem_update(crc, c);
        kl_serial_write(c);
    }
    kl_serial_write(crc >> 8);
    kl_serial_write((uint8_t)crc);
}
