/*
 * What the lockstep runners (simavr_board.c, simavr_esc.c) share: the driver's pipe (a short
 * read or write means the driver went away: exit 0), errors (one line with the runner's name,
 * LOCKSTEP_NAME, defined before this is included: exit 3), and "FIRMWARE.elf [F_CPU]" loaded
 * into a fresh MCU (usage: exit 2).
 */
#ifndef SIMAVR_LOCKSTEP_H
#define SIMAVR_LOCKSTEP_H

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sim_avr.h"
#include "sim_elf.h"

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, LOCKSTEP_NAME ": ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    exit(3);
}

static void read_exact(void *p, size_t n)
{
    if (fread(p, 1, n, stdin) != n)
        exit(0); /* the driver went away */
}

static void write_out(const void *p, size_t n)
{
    if (fwrite(p, 1, n, stdout) != n)
        exit(0);
}

static void quiet_logger(struct avr_t *avr, const int level, const char *format, va_list ap)
{
    if (level <= LOG_ERROR)
        vfprintf(stderr, format, ap);
}

/* argv's ELF loaded into a fresh `mcu` at argv's F_CPU, else `default_hz` */
static avr_t *lockstep_load(int argc, char **argv, const char *mcu, unsigned long default_hz)
{
    if (argc < 2) {
        fprintf(stderr, "usage: %s FIRMWARE.elf [F_CPU]\n", argv[0]);
        exit(2);
    }
    avr_global_logger_set(quiet_logger);
    elf_firmware_t firmware;
    memset(&firmware, 0, sizeof firmware);
    if (elf_read_firmware(argv[1], &firmware))
        die("cannot read firmware %s", argv[1]);
    avr_t *avr = avr_make_mcu_by_name(mcu);
    if (!avr)
        die("libsimavr has no %s", mcu);
    avr_init(avr);
    avr->frequency = argc > 2 ? strtoul(argv[2], NULL, 10) : default_hz;
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &firmware);
    return avr;
}

#endif
