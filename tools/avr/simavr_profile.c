/*
 * A profiling variant of simavr_runner.c: the same GPIOR0/1/2 bench protocol, but instead of
 * records it prints, for every flash address executed while the bracket (GPIOR1 = 1 .. 2) is
 * open, "<byte address hex> <executions> <cycles>" summed over the whole run. libsimavr's
 * avr_run() executes one instruction per call, so the cycle delta of each call belongs to the
 * instruction at the PC before it. tools/avr_conformance.py --profile maps the addresses to
 * functions and mnemonics (avr-objdump) to say where a kernel's cycles go.
 *
 * Usage: simavr_profile FIRMWARE.elf INPUT.bin [MCU] [F_CPU]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"

#define FLASH_BYTES 0x8000

static FILE *input;
static int open_bracket;
static unsigned long long execs[FLASH_BYTES / 2], cycles[FLASH_BYTES / 2];

static uint8_t read_input(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    int c = fgetc(input);
    return c == EOF ? 0 : (uint8_t)c;
}

static void write_output(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param) {}

static void write_marker(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    if (v == 1)
        open_bracket = 1;
    else if (v == 2)
        open_bracket = 0;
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
    while (state != cpu_Done && state != cpu_Crashed) {
        avr_flashaddr_t pc = avr->pc;
        avr_cycle_count_t before = avr->cycle;
        int was_open = open_bracket;
        state = avr_run(avr);
        if (was_open && pc < FLASH_BYTES) {
            execs[pc / 2]++;
            cycles[pc / 2] += avr->cycle - before;
        }
    }
    for (unsigned i = 0; i < FLASH_BYTES / 2; i++)
        if (execs[i])
            printf("%x %llu %llu\n", i * 2, execs[i], cycles[i]);
    return state == cpu_Done ? 0 : 1;
}
