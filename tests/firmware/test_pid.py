"""Fixed-point PID against its exact Fraction twin; limits and symmetry."""

from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.errors import FirmwareConfigError
from firmware_model.pid import (
    I_FRAC_BITS,
    PI,
    PidAxis,
    PidLimits,
    PidState,
    exact_gains,
    gains_from_decimal,
    pid_error_bound_mv,
    pid_reference,
    pid_step,
)

TABLE_11_6 = {"pitch": ("1.60", "2.45", "0.51"), "yaw": ("4.00", "0.75", "0.10")}
S = settings(max_examples=60, deadline=None)
E_MAX = 18000
R_MAX = 32767

steps_st = st.lists(
    st.tuples(st.integers(-3000, 3000), st.integers(-18000, 17999), st.integers(-R_MAX, R_MAX)),
    min_size=1, max_size=40)


def test_gain_constants_fold_exactly():
    g = gains_from_decimal("1.60", "2.45", "0.51", loop_hz=200)
    # Kp 1.60 V/rad = 1600 mV * pi/18000 per cdeg, Q16
    assert abs(Fraction(g.kp_q16, 1 << 16) - Fraction(1600, 18000) * PI) <= Fraction(1, 1 << 17)
    assert abs(Fraction(g.ki_q20, 1 << 20) - Fraction(2450, 18000 * 200) * PI) <= Fraction(
        1, 1 << 21)
    assert g.kd_q16 == round(Fraction("0.51") * (1 << 16))
    with pytest.raises(FirmwareConfigError):
        gains_from_decimal("abc", "0", "0", loop_hz=200)
    with pytest.raises(FirmwareConfigError):
        gains_from_decimal("-1", "0", "0", loop_hz=200)
    with pytest.raises(FirmwareConfigError):
        gains_from_decimal("1", "0", "0", loop_hz=0)
    with pytest.raises(FirmwareConfigError):
        gains_from_decimal("20.0", "0", "0", loop_hz=200)


@S
@given(steps_st, st.sampled_from(sorted(TABLE_11_6)), st.integers(50, 1023),
       st.integers(200, 4000))
def test_fixed_point_tracks_exact_reference(steps, axis, i_lim, out_lim):
    kp, ki, kd = TABLE_11_6[axis]
    limits = PidLimits(i_lim, out_lim, wrap_angle=(axis == "yaw"))
    g = gains_from_decimal(kp, ki, kd, loop_hz=200)
    ex = exact_gains(kp, ki, kd, loop_hz=200)
    state, i_exact = PidState(), Fraction(0)
    for n, (sp, ang, rate) in enumerate(steps, start=1):
        state = pid_step(g, limits, state, sp, ang, rate)
        u_exact, i_exact = pid_reference(ex, limits, i_exact, sp, ang, rate)
        assert abs(state.u_mv - u_exact) <= pid_error_bound_mv(n, E_MAX, R_MAX)
        assert abs(state.i_acc) <= i_lim << I_FRAC_BITS
        assert abs(state.i_mv) <= i_lim
        assert abs(state.u_mv) <= out_lim


def test_integral_saturates_and_output_clamps():
    g = gains_from_decimal("1.60", "2.45", "0.51", loop_hz=200)
    limits = PidLimits(300, 1000)
    s = PidState()
    for _ in range(2000):
        s = pid_step(g, limits, s, 3000, 0, 0)
    assert s.i_acc == 300 << I_FRAC_BITS and s.i_mv == 300
    assert s.u_mv == 1000  # P 838 + I 300 > limit
    # winding back: the clamp means it starts unwinding at once
    s2 = pid_step(g, limits, s, -3000, 0, 0)
    assert s2.i_acc == (300 << I_FRAC_BITS) - 3000 * g.ki_q20


@S
@given(steps_st, st.integers(50, 1023), st.integers(200, 4000))
def test_symmetric_negation(steps, i_lim, out_lim):
    g = gains_from_decimal("1.60", "2.45", "0.51", loop_hz=200)
    limits = PidLimits(i_lim, out_lim)
    a = b = PidState()
    for sp, ang, rate in steps:
        a = pid_step(g, limits, a, sp, ang, rate)
        b = pid_step(g, limits, b, -sp, -ang, -rate)
        assert b == a.negated()


def test_derivative_on_measurement_and_yaw_wrap():
    g = gains_from_decimal("1.60", "0", "0.51", loop_hz=200)
    s = pid_step(g, PidLimits(100, 4000), PidState(), 0, 0, 1000)  # 1 rad/s nose-up rate
    assert s.d_mv == -510 and s.p_mv == 0
    gy = gains_from_decimal("4.00", "0", "0", loop_hz=200)
    s = pid_step(gy, PidLimits(100, 4000, wrap_angle=True), PidState(), 17900, -17900, 0)
    assert s.p_mv == round(Fraction(-200 * 4000, 18000) * PI)  # -2 deg, not +358 deg


def _pid_step_by_ctypes(gains, limits, state, sp, angle, rate):
    """pid_step as first written, with the fixedpoint helpers by ctype name."""
    from firmware_model.fixedpoint import sat_sym, to_s16, to_s32
    from firmware_model.pid import wrap_cdeg

    e = to_s32(sp - angle)
    e = wrap_cdeg(e) if limits.wrap_angle else max(-18000, min(e, 18000))
    rate = sat_sym(rate, "s16")

    def rnd(x, bits):
        half = 1 << (bits - 1)
        return (x + half) >> bits if x >= 0 else -((-x + half) >> bits)

    p = rnd(gains.kp_q16 * e, 16)
    i_lim = limits.i_limit_mv << I_FRAC_BITS
    i_acc = max(-i_lim, min(i_lim, state.i_acc + gains.ki_q20 * e))
    i = rnd(i_acc, I_FRAC_BITS)
    d = -rnd(gains.kd_q16 * rate, 16)
    u = max(-limits.out_limit_mv, min(limits.out_limit_mv, p + i + d))
    return PidState(i_acc, to_s16(sat_sym(p, "s16")), i, to_s16(sat_sym(d, "s16")), u)


@S
@given(st.lists(st.tuples(st.integers(-40000, 40000), st.integers(-40000, 40000),
                          st.integers(-70000, 70000)), min_size=1, max_size=30),
       st.sampled_from(["pitch", "yaw"]), st.sampled_from(["1", "1.9"]))
def test_step_equals_the_ctype_helpers(steps, axis, scale):
    # rates beyond s16 saturate; scale 1.9: the largest gains that pass the s32 checks
    g = gains_from_decimal(*TABLE_11_6[axis], loop_hz=200, scale=scale)
    lim = PidLimits(300, 32767, axis == "yaw")
    a = b = PidState()
    axis = PidAxis(g, lim)
    for sp, angle, rate in steps:
        a = pid_step(g, lim, a, sp, angle, rate)
        b = _pid_step_by_ctypes(g, lim, b, sp, angle, rate)
        assert a == b
        assert axis.step(sp, angle, rate) == a.u_mv and axis.state == a  # its int-held state
    axis.state = PidState(i_acc=12345)
    assert axis.state == PidState(12345)
    axis.reset()
    assert axis.state == PidState()
