"""Arming, disarming and failsafe state machine (firmware clock: 1 us ticks at 8 MHz)."""

from firmware_model.checks import (
    ARMED,
    DISARMED,
    FAILSAFE,
    FLAG_ARMED,
    FLAG_BITS,
    FLAG_FAILSAFE,
    FLAG_IMU_LOST,
    FLAG_LATE,
    FLAG_LOG_DROPPED,
    FLAG_PPM_LOST,
    FlightChecks,
)
from firmware_model.cycles import default_costs
from firmware_model.settings import FirmwareSettings

MS = 1000  # ticks per ms


def make():
    c = FlightChecks(FirmwareSettings.load(), default_costs())
    return c


def run(c, t0_ms, t1_ms, ppm_lost, thr, rud, imu=True):
    for t in range(t0_ms, t1_ms, 5):
        if imu:
            c.imu_packet(t * MS)
        c.update(t * MS, ppm_lost, thr, rud)


def test_arms_after_gesture_held_one_second():
    c = make()
    run(c, 0, 990, False, 1000, 2000)
    assert c.state == DISARMED
    run(c, 990, 1010, False, 1000, 2000)
    assert c.state == ARMED and c.arms == 1


def test_interrupted_gesture_does_not_arm():
    c = make()
    run(c, 0, 600, False, 1000, 2000)
    run(c, 600, 610, False, 1000, 1500)
    run(c, 610, 1200, False, 1000, 2000)
    assert c.state == DISARMED


def test_disarm_gesture():
    c = make()
    run(c, 0, 1100, False, 1000, 2000)
    run(c, 1100, 2200, False, 1000, 1000)
    assert c.state == DISARMED and c.disarms == 1


def test_ppm_loss_failsafe_then_disarm():
    c = make()
    run(c, 0, 1100, False, 1000, 2000)
    run(c, 1100, 1200, False, 1500, 1500)
    run(c, 1200, 1205, True, 1500, 1500)
    assert c.state == FAILSAFE
    run(c, 1205, 1200 + 9990, True, 1500, 1500)
    assert c.state == FAILSAFE
    run(c, 1200 + 9990, 1200 + 10010, True, 1500, 1500)
    assert c.state == DISARMED and c.failsafe_disarms == 1


def test_ppm_back_returns_control():
    c = make()
    run(c, 0, 1100, False, 1000, 2000)
    run(c, 1100, 1300, True, 1500, 1500)
    run(c, 1300, 1305, False, 1500, 1500)
    assert c.state == ARMED


def test_imu_loss_cuts_motors_and_blocks_arming():
    c = make()
    run(c, 0, 1100, False, 1000, 2000)
    run(c, 1100, 1200, False, 1500, 1500, imu=False)  # 100 ms without a packet > 50 ms
    assert c.state == DISARMED and c.imu_cutoffs == 1 and c.imu_lost
    run(c, 1200, 2500, False, 1000, 2000, imu=False)
    assert c.state == DISARMED


def test_no_arming_without_ppm():
    c = make()
    run(c, 0, 2000, True, 1000, 2000)
    assert c.state == DISARMED


def test_flag_masks_are_the_flag_bits():
    masks = {"armed": FLAG_ARMED, "failsafe": FLAG_FAILSAFE, "ppm_lost": FLAG_PPM_LOST,
             "imu_lost": FLAG_IMU_LOST, "log_dropped": FLAG_LOG_DROPPED, "late": FLAG_LATE}
    assert masks == {name: 1 << bit for name, bit in FLAG_BITS.items()}
