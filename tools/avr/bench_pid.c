/*
 * Bench for kl_pid_step (kl_pid.c). Input: u16 N, then N vectors of
 *   kp_q16 s32, ki_q20 s32, kd_q16 s32, i_lim_q20 s32, out_lim_mv s16, wrap u8,
 *   i_acc s32, setpoint_cdeg s16, angle_cdeg s16, rate_mrad_s s16   (little-endian)
 * Output per vector: i_acc s32, p_mv, i_mv, d_mv, u_mv s16. Record 0 is an empty bracket.
 */
#include "kaylion_bench.h"
#include "kl_kernels.h"

static kl_pid_cfg_t cfg;
static kl_pid_state_t st;

int main(void)
{
    uint16_t n = bench_in_u16();
    BENCH_START_EXACT();
    BENCH_STOP_EXACT();
    BENCH_END_RECORD();
    while (n--) {
        cfg.kp_q16 = (int32_t)bench_in_u32();
        cfg.ki_q20 = (int32_t)bench_in_u32();
        cfg.kd_q16 = (int32_t)bench_in_u32();
        cfg.i_lim_q20 = (int32_t)bench_in_u32();
        cfg.out_lim_mv = (int16_t)bench_in_u16();
        cfg.wrap_angle = bench_in_u8();
        st.i_acc = (int32_t)bench_in_u32();
        int16_t sp = (int16_t)bench_in_u16();
        int16_t ang = (int16_t)bench_in_u16();
        int16_t rate = (int16_t)bench_in_u16();
        KL_BARRIER();
        BENCH_START_EXACT();
        kl_pid_step(&cfg, &st, sp, ang, rate);
        BENCH_STOP_EXACT();
        KL_BARRIER();
        bench_out_u32((uint32_t)st.i_acc);
        bench_out_u16((uint16_t)st.p_mv);
        bench_out_u16((uint16_t)st.i_mv);
        bench_out_u16((uint16_t)st.d_mv);
        bench_out_u16((uint16_t)st.u_mv);
        BENCH_END_RECORD();
    }
    bench_exit();
    return 0;
}
