/*
 * Bench for the VN-100 binary receiver (kl_vn100.c). Input: u16 N, then N chunks: u8 length
 * (1..41), then that many UART bytes. Each chunk is put into the 64-byte RX ring outside the
 * bracket (as the RX ISR would have), then the IMU task drains it inside the bracket.
 * Output per chunk: counters good, crc_failures, header_failures, bytes_skipped (u16 each),
 * then u8 1 and the sample (9 x s16) if a packet completed in this chunk, else u8 0.
 * Record 0 is an empty bracket.
 */
#include "kaylion_bench.h"
#include "kl_kernels.h"

static uint8_t rx_buf[64];
static volatile uint8_t rx_head, rx_tail;

int16_t kl_serial_read(void)
{
    uint8_t t = rx_tail;
    if (t == rx_head)
        return -1;
    uint8_t c = rx_buf[t];
    rx_tail = (t + 1) & 63;
    return c;
}

int main(void)
{
    kl_vn_reset();
    uint16_t n = bench_in_u16();
    BENCH_START_EXACT();
    BENCH_STOP_EXACT();
    BENCH_END_RECORD();
    while (n--) {
        uint8_t len = bench_in_u8();
        while (len--) {
            rx_buf[rx_head] = bench_in_u8();
            rx_head = (rx_head + 1) & 63;
        }
        uint16_t good = kl_vn_counters.good;
        KL_BARRIER();
        BENCH_START_EXACT();
        kl_vn_task();
        BENCH_STOP_EXACT();
        KL_BARRIER();
        bench_out_u16(kl_vn_counters.good);
        bench_out_u16(kl_vn_counters.crc_failures);
        bench_out_u16(kl_vn_counters.header_failures);
        bench_out_u16(kl_vn_counters.bytes_skipped);
        if (kl_vn_counters.good != good) {
            const int16_t *s = &kl_vn_sample.yaw;
            bench_out_u8(1);
            for (uint8_t i = 0; i < 9; i++)
                bench_out_u16((uint16_t)s[i]);
        } else {
            bench_out_u8(0);
        }
        BENCH_END_RECORD();
    }
    bench_exit();
    return 0;
}
