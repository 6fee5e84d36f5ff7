/*
 * The firmware side of simavr_runner.c's test bench: read input bytes, emit output bytes,
 * bracket the code under measurement. Header-only so each kernel's bench is one C file.
 */
#ifndef KAYLION_BENCH_H
#define KAYLION_BENCH_H

#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <stdint.h>

#define BENCH_START() (GPIOR1 = 1)
#define BENCH_STOP() (GPIOR1 = 2)
#define BENCH_END_RECORD() (GPIOR1 = 3)

/*
 * The same start/stop markers as fixed instruction sequences that touch only r0
 * (__tmp_reg__, free in inline asm): the compiler cannot hoist their constants into
 * registers, so every bracket carries the same marker cost and the bench's empty bracket
 * (built with the same macros) is exactly what to subtract.
 */
#define BENCH_START_EXACT()                                                                  \
    __asm__ __volatile__("mov r0, __zero_reg__\n\tinc r0\n\tout %0, r0"                     \
                         ::"I"(_SFR_IO_ADDR(GPIOR1)) : "memory")
#define BENCH_STOP_EXACT()                                                                   \
    __asm__ __volatile__("mov r0, __zero_reg__\n\tinc r0\n\tinc r0\n\tout %0, r0"            \
                         ::"I"(_SFR_IO_ADDR(GPIOR1)) : "memory")

static inline uint8_t bench_in_u8(void) { return GPIOR2; }
static inline uint16_t bench_in_u16(void)
{
    uint16_t lo = GPIOR2;
    return lo | ((uint16_t)GPIOR2 << 8);
}
static inline uint32_t bench_in_u32(void)
{
    uint32_t lo = bench_in_u16();
    return lo | ((uint32_t)bench_in_u16() << 16);
}
static inline void bench_out_u8(uint8_t v) { GPIOR0 = v; }
static inline void bench_out_u16(uint16_t v)
{
    GPIOR0 = (uint8_t)v;
    GPIOR0 = (uint8_t)(v >> 8);
}
static inline void bench_out_u32(uint32_t v)
{
    bench_out_u16((uint16_t)v);
    bench_out_u16((uint16_t)(v >> 16));
}

/* Ends the simulation: simavr stops when the CPU sleeps with interrupts off. */
static inline void bench_exit(void)
{
    cli();
    sleep_enable();
    sleep_cpu();
    for (;;) {
    }
}

#endif
