/*
 * A cycle-exact test bench around libsimavr (Debian: simavr, libsimavr-dev) for the kaylion
 * conformance kernels. It loads an AVR ELF built with avr-gcc and runs it to completion,
 * giving the firmware three I/O registers of the ATmega328P's general-purpose I/O:
 *
 *   GPIOR2 (data 0x4B) read : the next byte of the input file (0 after its end)
 *   GPIOR0 (data 0x3E) write: one output byte, appended to the current record
 *   GPIOR1 (data 0x4A) write: 1 = start the cycle counter, 2 = stop it (the count is kept),
 *                             3 = end of record: print "<cycles> <output bytes in hex>\n"
 *
 * simavr's avr->cycle is the simulated CPU cycle count, so no timer bracket is needed; the
 * constant cost of the marker writes themselves is measured by the harness with an empty
 * bracket and subtracted. The program ends when the firmware sleeps with interrupts off.
 *
 * Usage: simavr_runner FIRMWARE.elf INPUT.bin [MCU] [F_CPU]
 */
#include "simavr_bench_setup.h"

static unsigned long long start_cycle, measured;
static unsigned char record[4096];
static size_t record_len;
static int overflow;

static void write_output(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    if (record_len < sizeof record)
        record[record_len++] = v;
    else
        overflow = 1;
}

static void write_marker(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    if (v == 1) {
        start_cycle = avr->cycle;
    } else if (v == 2) {
        measured = avr->cycle - start_cycle;
    } else if (v == 3) {
        printf("%llu ", measured);
        for (size_t i = 0; i < record_len; i++)
            printf("%02x", record[i]);
        putchar('\n');
        record_len = 0;
        measured = 0;
    }
}

int main(int argc, char **argv)
{
    avr_t *avr = bench_setup(argc, argv, write_output, write_marker);
    if (!avr)
        return 2;

    int state = cpu_Running;
    while (state != cpu_Done && state != cpu_Crashed)
        state = avr_run(avr);
    fflush(stdout);
    if (overflow) {
        fprintf(stderr, "output record longer than %zu bytes\n", sizeof record);
        return 3;
    }
    return state == cpu_Done ? 0 : 1;
}
