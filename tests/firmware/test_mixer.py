"""Mixer signs against eq. 11.13 and compare-value saturation."""

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.mixer import MIX_SIGNS, MixerConfig, mix, mv_to_compare

CFG = MixerConfig(3700)
S = settings(max_examples=200, deadline=None)


def _moments(m):
    # eq. 11.13 with positive k_T-like weights (thrust ~ command here), Q ~ T
    t1, t2, t3, t4 = m
    return (t2 + t3 - t1 - t4, t1 + t2 - t3 - t4, t1 - t2 + t3 - t4)


def test_each_axis_gives_its_moment_sign():
    for axis in range(3):
        for sign in (1, -1):
            cmd = [0, 0, 0]
            cmd[axis] = 200 * sign
            out = mix(CFG, 1800, *cmd)
            mom = _moments(out.motor_mv)
            assert mom[axis] * sign > 0
            assert all(mom[j] == 0 for j in range(3) if j != axis)
            assert not out.saturated


@S
@given(st.integers(-1000, 6000), st.integers(-5000, 5000), st.integers(-5000, 5000),
       st.integers(-5000, 5000))
def test_saturation_bounds(thr, r, p, y):
    out = mix(CFG, thr, r, p, y)
    assert all(0 <= c <= 255 for c in out.compare)
    assert all(0 <= m <= 3700 for m in out.motor_mv)
    assert out.throttle_mv <= max(0, min(thr, 3700))


def test_reduce_throttle_first_keeps_differential():
    out = mix(CFG, 3600, 300, 0, 0)
    assert out.saturated and out.throttle_mv == 3400
    assert out.motor_mv == (3100, 3700, 3700, 3100)
    assert _moments(out.motor_mv)[0] == 4 * 300


def test_disarmed_and_scale():
    assert mix(CFG, 2000, 100, 100, 100, armed=False).compare == (0, 0, 0, 0)
    k = CFG.compare_k_q16
    assert mv_to_compare(3700, k) == 255
    assert mv_to_compare(0, k) == 0
    assert mv_to_compare(1850, k) == 127  # half of 256 counts, minus one


@settings(max_examples=300, deadline=None)
@given(st.integers(1000, 5000), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-32768, 32767), st.integers(-32768, 32767))
def test_int16_extremes_never_wrap(vbat, thr, r, p, y):
    # the C sums are int32_t (kl_mixer.c): the motor with the largest differential is never
    # turned off by a wrap, every motor stays in 0..vbat, and the top reduction is exact
    cfg = MixerConfig(vbat)
    out = mix(cfg, thr, r, p, y)
    diff = [-r + p + y, r + p - y, r - p + y, -r - p - y]
    assert all(0 <= m <= vbat for m in out.motor_mv)
    t = min(max(thr, 0), vbat)
    expect_t = t - max(0, t + max(diff) - vbat)
    assert out.throttle_mv == expect_t
    assert out.motor_mv == tuple(min(max(expect_t + d, 0), vbat) for d in diff)
    big = diff.index(max(diff))
    if max(diff) > 0 and expect_t + max(diff) > 0:
        assert out.motor_mv[big] == min(expect_t + max(diff), vbat)


def test_mixer_charges_the_path_it_takes():
    from firmware_model.cycles import CycleMeter
    from firmware_model.mixer import Mixer

    m = CycleMeter()
    mixer = Mixer(CFG, m)
    mixer(1800, 0, 0, 0, armed=True)
    assert m.total == m.costs.cycles("mix")
    mixer(1800, 0, 0, 0, armed=False)
    assert m.total == m.costs.cycles("mix") + m.costs.cycles("mix_disarmed")


def _mix_by_signs(cfg, thr, roll, pitch, yaw):
    """The mixer as the module docstring states it, over MIX_SIGNS: the twin of the
    motor-by-motor `mix`."""
    top = cfg.vbat_nominal_mv
    diff = [sr * roll + sp * pitch + sy * yaw for sr, sp, sy in MIX_SIGNS]
    t = min(max(thr, 0), top)
    saturated = t != thr
    if t + max(diff) - top > 0:
        t -= t + max(diff) - top
        saturated = True
    motors = []
    for d in diff:
        m = t + d
        saturated |= not 0 <= m <= top
        motors.append(min(max(m, 0), top))
    k = cfg.compare_k_q16
    return tuple(motors), tuple(mv_to_compare(m, k) for m in motors), t, saturated


@S
@given(st.integers(1000, 5000), st.integers(-40000, 40000),
       *[st.integers(-32768, 32767)] * 3)
def test_written_out_mix_equals_the_sign_table(vbat, thr, roll, pitch, yaw):
    cfg = MixerConfig(vbat)
    out = mix(cfg, thr, roll, pitch, yaw)
    assert (out.motor_mv, out.compare, out.throttle_mv, out.saturated) == _mix_by_signs(
        cfg, thr, roll, pitch, yaw)
