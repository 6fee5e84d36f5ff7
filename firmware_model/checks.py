"""The flight firmware's "decode and check" task: arming, disarming and failsafe.

What it models: task (3) of the chapter's list (SEED_FACTS "decode and check the data"). The
chapter gives no arming or failsafe rules; these follow the usual hobby conventions, with
MultiWii's failsafe shape (WIRE_FORMATS §3 [MW]: level and a fixed throttle first, disarm
later) [UNCONFIRMED for the KayLion firmware]:
- Arm: disarmed, PPM and IMU both healthy, throttle below `arm_throttle_low_us` and rudder above
  `arm_rudder_right_us`, held continuously for `arm_hold_ms` (default 1 s).
- Disarm: throttle low and rudder below `arm_rudder_left_us`, held for `arm_hold_ms`.
- PPM lost while armed (ppm_decoder's loss timeout, default 100 ms): FAILSAFE: the control law
  holds the attitude level and heading, with the throttle fixed at `failsafe_throttle_us` (a
  slow descent [UNCONFIRMED: depends on hover throttle]); after `failsafe_disarm_ms` (default
  10 s) in failsafe the vehicle disarms. A valid PPM frame before that returns control to the
  pilot.
- IMU lost (no good packet for `imu_timeout_ms`, default 50 ms = 10 packets at 200 Hz): motors
  off at once (disarm); arming is refused until packets return.
Times are the firmware clock: u32 Timer1 ticks (1 us at 8 MHz, /8), differences mod 2**32.
"""

from __future__ import annotations

from typing import Final

from firmware_model.cycles import CostTable
from firmware_model.settings import FirmwareSettings

__all__ = ["DISARMED", "ARMED", "FAILSAFE", "FlightChecks", "FLAG_BITS", "FLAG_ARMED",
           "FLAG_FAILSAFE", "FLAG_PPM_LOST", "FLAG_IMU_LOST", "FLAG_LOG_DROPPED", "FLAG_LATE"]

DISARMED: Final = 0
ARMED: Final = 1
FAILSAFE: Final = 2
STATE_NAMES: Final = {DISARMED: "disarmed", ARMED: "armed", FAILSAFE: "failsafe"}

# Log record `flags` byte (u8), bit positions.
FLAG_BITS: Final[dict[str, int]] = {
    "armed": 0,  # motors enabled (armed or failsafe)
    "failsafe": 1,  # PPM lost while armed: level + fixed throttle
    "ppm_lost": 2,
    "imu_lost": 3,
    "log_dropped": 4,  # at least one log record was dropped since the previous logged one
    "late": 5,  # this tick started late (the previous one overran)
}

# The same bits as masks, for the per-tick code (a module Final compiles to a C constant; a
# FLAG_BITS lookup is a dict probe by string). test_checks holds them equal to FLAG_BITS.
FLAG_ARMED: Final = 1 << 0
FLAG_FAILSAFE: Final = 1 << 1
FLAG_PPM_LOST: Final = 1 << 2
FLAG_IMU_LOST: Final = 1 << 3
FLAG_LOG_DROPPED: Final = 1 << 4
FLAG_LATE: Final = 1 << 5

_U32: Final = 0xFFFFFFFF


class FlightChecks:
    """Arming / failsafe state machine; `update` once per loop tick."""

    def __init__(self, settings: FirmwareSettings, costs: CostTable) -> None:
        s = settings
        self.hold_ticks = s.ms_to_timer1_ticks(s.arm_hold_ms)
        self.failsafe_disarm_ticks = s.ms_to_timer1_ticks(s.failsafe_disarm_ms)
        self.imu_timeout_ticks = s.ms_to_timer1_ticks(s.imu_timeout_ms)
        self.thr_low = s.arm_throttle_low_us
        self.rud_right = s.arm_rudder_right_us
        self.rud_left = s.arm_rudder_left_us
        self.failsafe_throttle_us = s.failsafe_throttle_us
        # one figure for every path: measured on the flight binary (costs.toml fw_checks)
        self.update_cycles = costs.cycles("fw_checks")
        self.reset()

    def reset(self) -> None:
        """Power-on: disarmed, no gesture in progress."""
        self.state = DISARMED
        self.gesture = 0  # +1 arming gesture held, -1 disarming gesture held, 0 none
        self.gesture_since = 0
        self.failsafe_since = 0
        self.last_imu_ticks = 0
        self.imu_lost = True
        self.arms = 0
        self.disarms = 0
        self.failsafes = 0
        self.failsafe_disarms = 0
        self.imu_cutoffs = 0

    @property
    def motors_enabled(self) -> bool:
        """True when the mixer's output reaches the ESCs (armed or failsafe)."""
        return self.state != DISARMED

    def imu_packet(self, now_ticks: int) -> None:
        """A good IMU packet was received at `now_ticks`."""
        self.last_imu_ticks = now_ticks
        self.imu_lost = False

    def update(self, now_ticks: int, ppm_lost: bool, thr_us: int, rud_us: int) -> int:
        """One check step; returns its cycles. State in `state`, `imu_lost`."""
        if (now_ticks - self.last_imu_ticks) & _U32 > self.imu_timeout_ticks:
            self.imu_lost = True
        if self.imu_lost:
            if self.state != DISARMED:
                self.state = DISARMED
                self.imu_cutoffs += 1
                self.disarms += 1
            self.gesture = 0
            return self.update_cycles
        state = self.state
        if state == FAILSAFE:
            if not ppm_lost:
                self.state = ARMED
            elif (now_ticks - self.failsafe_since) & _U32 >= self.failsafe_disarm_ticks:
                self.state = DISARMED
                self.failsafe_disarms += 1
                self.disarms += 1
            self.gesture = 0
            return self.update_cycles
        if ppm_lost:
            if state == ARMED:
                self.state = FAILSAFE
                self.failsafe_since = now_ticks
                self.failsafes += 1
            self.gesture = 0
            return self.update_cycles
        gesture = 0
        if thr_us < self.thr_low:
            if state == DISARMED and rud_us > self.rud_right:
                gesture = 1
            elif state == ARMED and rud_us < self.rud_left:
                gesture = -1
        if gesture != self.gesture:
            self.gesture = gesture
            self.gesture_since = now_ticks
        elif gesture and (now_ticks - self.gesture_since) & _U32 >= self.hold_ticks:
            if gesture == 1:
                self.state = ARMED
                self.arms += 1
            else:
                self.state = DISARMED
                self.disarms += 1
            self.gesture = 0
        return self.update_cycles

    def flags(self, ppm_lost: bool) -> int:
        """The state bits of the log `flags` byte (armed, failsafe, ppm_lost, imu_lost)."""
        f = 0
        if self.state != DISARMED:
            f |= FLAG_ARMED
        if self.state == FAILSAFE:
            f |= FLAG_FAILSAFE
        if ppm_lost:
            f |= FLAG_PPM_LOST
        if self.imu_lost:
            f |= FLAG_IMU_LOST
        return f
