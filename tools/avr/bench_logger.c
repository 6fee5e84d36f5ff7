/*
 * Bench for the log record formatter (kl_logger.c). Input: u16 N, then N vectors of
 *   form u8 (0 = text, 1 = binary), then the kl_log_rec_t fields in order, little-endian.
 * Output per vector: the record's bytes as kl_serial_write received them. The TX ring is
 * Serial's: uint8_t head/tail, volatile (shared with the UDRE ISR), here 256 bytes so a whole
 * record fits; it is emptied between records outside the bracket. Record 0 is an empty bracket.
 */
#include "kaylion_bench.h"
#include "kl_kernels.h"

static uint8_t tx_buf[256];
static volatile uint8_t tx_head, tx_tail;

uint8_t kl_serial_write(uint8_t c)
{
    uint8_t i = tx_head + 1;
    if (i == tx_tail)
        return 0;
    tx_buf[tx_head] = c;
    tx_head = i;
    return 1;
}

static kl_log_rec_t rec;

int main(void)
{
    uint16_t n = bench_in_u16();
    BENCH_START_EXACT();
    BENCH_STOP_EXACT();
    BENCH_END_RECORD();
    while (n--) {
        uint8_t form = bench_in_u8();
        uint8_t *p = (uint8_t *)&rec;
        for (uint8_t i = 0; i < sizeof rec; i++)
            p[i] = bench_in_u8();
        tx_head = 0;
        tx_tail = 0;
        KL_BARRIER();
        BENCH_START_EXACT();
        if (form)
            kl_log_bin(&rec);
        else
            kl_log_text(&rec);
        BENCH_STOP_EXACT();
        KL_BARRIER();
        for (uint8_t i = 0; i != tx_head; i++)
            bench_out_u8(tx_buf[i]);
        BENCH_END_RECORD();
    }
    bench_exit();
    return 0;
}
