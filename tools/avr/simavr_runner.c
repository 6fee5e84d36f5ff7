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
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"

static FILE *input;
static unsigned long long start_cycle, measured;
static unsigned char record[4096];
static size_t record_len;
static int overflow;

static uint8_t read_input(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    int c = fgetc(input);
    return c == EOF ? 0 : (uint8_t)c;
}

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
    if (argc < 3) {
        fprintf(stderr, "usage: %s FIRMWARE.elf INPUT.bin [MCU] [F_CPU]\n", argv[0]);
        return 2;
    }
    const char *mcu = argc > 3 ? argv[3] : "atmega328p";
    unsigned long f_cpu = argc > 4 ? strtoul(argv[4], NULL, 10) : 8000000UL;
    input = fopen(argv[2], "rb");
    if (!input) {
        fprintf(stderr, "cannot open input %s\n", argv[2]);
        return 2;
    }
    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(argv[1], &firmware)) {
        fprintf(stderr, "cannot read firmware %s\n", argv[1]);
        return 2;
    }
    avr_t *avr = avr_make_mcu_by_name(mcu);
    if (!avr) {
        fprintf(stderr, "unknown MCU %s\n", mcu);
        return 2;
    }
    avr_init(avr);
    avr->frequency = f_cpu;
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &firmware);
    avr_register_io_read(avr, 0x4B, read_input, NULL);
    avr_register_io_write(avr, 0x3E, write_output, NULL);
    avr_register_io_write(avr, 0x4A, write_marker, NULL);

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
