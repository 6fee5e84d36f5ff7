/*
 * What simavr_runner.c and simavr_profile.c share: parse "FIRMWARE.elf INPUT.bin [MCU] [F_CPU]",
 * open the input, load the ELF into a fresh MCU, and wire the bench protocol's three GPIOR
 * registers (GPIOR2 read: next input byte; GPIOR0 write: output byte; GPIOR1 write: marker) to
 * the caller's handlers. Returns the MCU, or NULL after printing why (exit status 2).
 */
#ifndef SIMAVR_BENCH_SETUP_H
#define SIMAVR_BENCH_SETUP_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_io.h"

static FILE *bench_input;

static uint8_t bench_read_input(struct avr_t *avr, avr_io_addr_t addr, void *param)
{
    int c = fgetc(bench_input);
    return c == EOF ? 0 : (uint8_t)c;
}

static avr_t *bench_setup(int argc, char **argv, avr_io_write_t write_output,
                          avr_io_write_t write_marker)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s FIRMWARE.elf INPUT.bin [MCU] [F_CPU]\n", argv[0]);
        return NULL;
    }
    const char *mcu = argc > 3 ? argv[3] : "atmega328p";
    unsigned long f_cpu = argc > 4 ? strtoul(argv[4], NULL, 10) : 8000000UL;
    bench_input = fopen(argv[2], "rb");
    if (!bench_input) {
        fprintf(stderr, "cannot open input %s\n", argv[2]);
        return NULL;
    }
    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(argv[1], &firmware)) {
        fprintf(stderr, "cannot read firmware %s\n", argv[1]);
        return NULL;
    }
    avr_t *avr = avr_make_mcu_by_name(mcu);
    if (!avr) {
        fprintf(stderr, "unknown MCU %s\n", mcu);
        return NULL;
    }
    avr_init(avr);
    avr->frequency = f_cpu;
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &firmware);
    avr_register_io_read(avr, 0x4B, bench_read_input, NULL);   /* GPIOR2 */
    avr_register_io_write(avr, 0x3E, write_output, NULL);      /* GPIOR0 */
    avr_register_io_write(avr, 0x4A, write_marker, NULL);      /* GPIOR1 */
    return avr;
}

#endif
