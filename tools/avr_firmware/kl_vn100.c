/*
 * VN-100 binary packet receiver: the C twin of firmware_model/vn100_rx.py Vn100BinaryReceiver
 * (WIRE_FORMATS §1.1 layout and CRC-16/XMODEM, §1.3 receiver): hunt for sync 0xFA, compare the
 * header (groups 0x01, fields 0x0128 little-endian), run the CRC byte by byte over groups..CRC
 * (avr-libc _crc_xmodem_update), a packet is good when it ends at 0. On a header mismatch or a
 * CRC failure the search resumes one byte after the failed sync byte: the held bytes are
 * shifted down by one and examined again (STYLE.md "Codecs").
 * Float fields -> fixed: sat16((int32_t)(f * S)), S = 100.0f (deg -> cdeg, m/s^2 -> cm/s^2)
 * or 1000.0f (rad/s -> mrad/s), avr-libc soft float. Out of range the cast is undefined C;
 * avr-libc's __fixsfsi returns INT32_MIN for NaN, +-inf and |f * S| >= 2^31, so those fields
 * read -32768, and the model (firmware_model/vn100_rx.py float32_convert) does the same.
 */
#include <string.h>
#include <util/crc16.h>

#include "kl_kernels.h"

#define SYNC 0xFA
#define HEADER_END 4 /* sync + groups + 2 field bytes */
#define YPR_OFFSET KL_VN_YPR_OFFSET
#define RATE_OFFSET KL_VN_RATE_OFFSET
#define ACCEL_OFFSET KL_VN_ACCEL_OFFSET

static const uint8_t header[HEADER_END - 1] = KL_VN_HEADER;
static uint8_t buf[KL_VN_PACKET_LEN];
static uint8_t held;    /* bytes in buf (buf[0] is a sync byte once checked > 0) */
static uint8_t checked; /* bytes of buf already examined */
static uint16_t crc;

kl_imu_sample_t kl_vn_sample;
kl_vn_counters_t kl_vn_counters;

void kl_vn_reset(void)
{
    held = 0;
    checked = 0;
    crc = 0;
    memset(&kl_vn_counters, 0, sizeof kl_vn_counters);
    memset(&kl_vn_sample, 0, sizeof kl_vn_sample);
}

static int16_t sat16(int32_t v)
{
    return v > 32767L ? 32767 : v < -32768L ? -32768 : (int16_t)v;
}

static int16_t to_fixed(const uint8_t *p, float scale)
{
    union {
        uint32_t u;
        float f;
    } x;
    memcpy(&x.u, p, 4); /* little-endian on the wire and on the AVR */
    return sat16((int32_t)(x.f * scale));
}

static void decode(void)
{
    kl_vn_sample.yaw = to_fixed(buf + YPR_OFFSET, 100.0f);
    kl_vn_sample.pitch = to_fixed(buf + YPR_OFFSET + 4, 100.0f);
    kl_vn_sample.roll = to_fixed(buf + YPR_OFFSET + 8, 100.0f);
    kl_vn_sample.p = to_fixed(buf + RATE_OFFSET, 1000.0f);
    kl_vn_sample.q = to_fixed(buf + RATE_OFFSET + 4, 1000.0f);
    kl_vn_sample.r = to_fixed(buf + RATE_OFFSET + 8, 1000.0f);
#if ACCEL_OFFSET >= 0
    kl_vn_sample.ax = to_fixed(buf + ACCEL_OFFSET, 100.0f);
    kl_vn_sample.ay = to_fixed(buf + ACCEL_OFFSET + 4, 100.0f);
    kl_vn_sample.az = to_fixed(buf + ACCEL_OFFSET + 8, 100.0f);
#endif
}

/* Drop buf[0] (a non-sync byte, or the sync byte of a failed packet) and examine again. */
static void drop_first(void)
{
    kl_vn_counters.bytes_skipped++;
    held--;
    memmove(buf, buf + 1, held);
    checked = 0;
}

/* Examine the held bytes from `checked` on: the backlog after a failure (and the general
 * case of the fast path below, same rules). */
static void examine(void)
{
    while (checked < held) {
        uint8_t k = checked;
        uint8_t b = buf[k];
        if (k == 0) {
            if (b != SYNC) {
                drop_first();
                continue;
            }
            crc = 0;
            checked = 1;
            continue;
        }
        if (k < HEADER_END && b != header[k - 1]) {
            kl_vn_counters.header_failures++;
            drop_first();
            continue;
        }
        crc = _crc_xmodem_update(crc, b);
        checked = k + 1;
        if (checked == KL_VN_PACKET_LEN) {
            if (crc != 0) {
                kl_vn_counters.crc_failures++;
                drop_first();
                continue;
            }
            decode();
            kl_vn_counters.good++;
            held = 0;
            checked = 0;
        }
    }
}

void kl_vn_rx_byte(uint8_t c)
{
    /* held < KL_VN_PACKET_LEN here: a full buffer is always consumed below */
    if (held == 0 && c != SYNC) { /* hunting: the common case between packets */
        kl_vn_counters.bytes_skipped++;
        return;
    }
    buf[held++] = c;
    examine();
}

void kl_vn_task(void)
{
    int16_t c;
    while ((c = kl_serial_read()) >= 0)
        kl_vn_rx_byte((uint8_t)c);
}
