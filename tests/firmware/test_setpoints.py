"""Stick mapping: deadband, limits, symmetry, heading integration and wrap."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.errors import FirmwareConfigError
from firmware_model.setpoints import SetpointConfig, StickMapper

CFG = SetpointConfig(max_angle_cdeg=3000, deadband_us=10, max_yaw_rate_cdeg_s=18000,
                     loop_hz=200, throttle_max_mv=3700)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 3000))
def test_angle_limits_and_symmetry(w):
    m = StickMapper(CFG)
    a = m.angle_cdeg(w)
    assert abs(a) <= 3000
    if 1000 <= w <= 2000:
        assert m.angle_cdeg(3000 - w) == -a


def test_angle_points():
    m = StickMapper(CFG)
    assert m.angle_cdeg(1500) == 0 and m.angle_cdeg(1510) == 0 and m.angle_cdeg(1490) == 0
    assert m.angle_cdeg(2000) == 3000 and m.angle_cdeg(1000) == -3000
    assert m.angle_cdeg(1755) == 1500
    assert m.throttle_mv(1000) == 0 and m.throttle_mv(2000) == 3700 and m.throttle_mv(1500) == 1850


def test_heading_rate_integrates_and_wraps():
    m = StickMapper(CFG)
    m.reset_heading(17000)
    # full right rudder, 180 deg/s for 0.1 s (20 loops) -> +18 deg, wrapping past +180
    for _ in range(20):
        sp = m.update(1000, 1500, 1500, 2000)
    assert sp.yaw_cdeg == 17000 + 1800 - 36000
    for _ in range(20):
        sp = m.update(1000, 1500, 1500, 1500)
    assert sp.yaw_cdeg == 17000 + 1800 - 36000


def test_bad_config():
    with pytest.raises(FirmwareConfigError):
        SetpointConfig(3000, 600, 18000, 200, 3700)
    with pytest.raises(FirmwareConfigError):
        SetpointConfig(3000, 10, 18000, 0, 3700)
