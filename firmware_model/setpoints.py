"""Stick-to-setpoint mapping of the flight firmware: PPM channel widths (us) -> PID setpoints.

What it models: how the firmware turns the pilot's channels (DelTang Rx31d PPM, decoded to
widths in us; 1000..2000, centre 1500, WIRE_FORMATS §3 conventions) into
- roll / pitch angle setpoints in cdeg (the chapter stabilises attitude, section 11.4.3; the
  maximum angle is a setting), with a centre deadband;
- a yaw heading setpoint in cdeg: the chapter's yaw gains (Table 11.6: Kp 4.00, Ki 0.75,
  Kd 0.10) act on an angle, so yaw is heading-hold; the rudder stick commands a heading rate
  that integrates into the setpoint once per loop, wrapping at +-180 deg [design choice: the
  chapter does not describe the stick mapping];
- the throttle as the base motor command in mV (0 at 1000 us, throttle_max_mv at 2000 us).
All integer: each scale is a Q16 (yaw: Q15 accumulator) constant folded once from the settings.
Widths outside min_us..max_us are clamped first. Sign: a width above centre gives a positive
angle / heading rate (NED: right roll, nose up, nose right); channel reversal for the pilot's
feel is left to the transmitter [UNCONFIRMED: the chapter does not say].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from firmware_model.errors import FirmwareConfigError
from firmware_model.records import Record

__all__ = ["SetpointConfig", "Setpoints", "StickMapper", "YAW_Q"]

_Q: Final = 16
YAW_Q: Final = 15  # 36000 cdeg << 15 still fits in s32
_HALF_TURN: Final = 18000 << YAW_Q
_FULL_TURN: Final = 36000 << YAW_Q


@dataclass(frozen=True)
class SetpointConfig:
    """Stick mapping settings (values come from kaylion_firmware.toml).

    max_angle_cdeg: roll/pitch setpoint at full stick; deadband_us: half-width around centre
    that maps to 0; max_yaw_rate_cdeg_s: heading rate at full rudder; loop_hz: the rate
    `update` is called at; throttle_max_mv: base motor command at full throttle.
    """

    max_angle_cdeg: int
    deadband_us: int
    max_yaw_rate_cdeg_s: int
    loop_hz: int
    throttle_max_mv: int
    min_us: int = 1000
    centre_us: int = 1500
    max_us: int = 2000

    def __post_init__(self) -> None:
        if not self.min_us < self.centre_us < self.max_us:
            raise FirmwareConfigError("need min_us < centre_us < max_us")
        half = min(self.centre_us - self.min_us, self.max_us - self.centre_us)
        if not 0 <= self.deadband_us < half:
            raise FirmwareConfigError(f"deadband_us {self.deadband_us} outside 0..{half - 1}")
        if not 0 < self.max_angle_cdeg <= 9000:
            raise FirmwareConfigError(f"max_angle_cdeg {self.max_angle_cdeg} outside 1..9000")
        if not 0 <= self.max_yaw_rate_cdeg_s <= 72000:
            raise FirmwareConfigError(
                f"max_yaw_rate_cdeg_s {self.max_yaw_rate_cdeg_s} outside 0..72000")
        if self.loop_hz <= 0:
            raise FirmwareConfigError(f"loop_hz must be > 0, got {self.loop_hz}")
        if not 0 < self.throttle_max_mv <= 5000:
            raise FirmwareConfigError(f"throttle_max_mv {self.throttle_max_mv} outside 1..5000")


class Setpoints(Record):
    """One loop's setpoints: angles in cdeg (s16), throttle base command in mV."""

    _fields = ("roll_cdeg", "pitch_cdeg", "yaw_cdeg", "throttle_mv")

    def __init__(self, roll_cdeg: int, pitch_cdeg: int, yaw_cdeg: int, throttle_mv: int) -> None:
        self.roll_cdeg = roll_cdeg
        self.pitch_cdeg = pitch_cdeg
        self.yaw_cdeg = yaw_cdeg
        self.throttle_mv = throttle_mv


def _div_round(n: int, d: int) -> int:
    return (2 * n + d) // (2 * d)


class StickMapper:
    """Maps widths to setpoints; keeps the integrated heading setpoint (Q15 cdeg)."""

    def __init__(self, cfg: SetpointConfig) -> None:
        self.cfg = cfg
        span = min(cfg.centre_us - cfg.min_us, cfg.max_us - cfg.centre_us) - cfg.deadband_us
        self._span_us = span
        self._angle_k_q16 = _div_round(cfg.max_angle_cdeg << _Q, span)
        self._yaw_k = _div_round(cfg.max_yaw_rate_cdeg_s << YAW_Q, span * cfg.loop_hz)
        self._thr_k_q16 = _div_round(cfg.throttle_max_mv << _Q, cfg.max_us - cfg.min_us)
        # the settings the per-loop mapping reads, as plain ints on the mapper (read once here,
        # not through the config object on every stick of every loop)
        self._min_us = cfg.min_us
        self._centre_us = cfg.centre_us
        self._max_us = cfg.max_us
        self._deadband_us = cfg.deadband_us
        self._max_angle_cdeg = cfg.max_angle_cdeg
        self._throttle_max_mv = cfg.throttle_max_mv
        self._yaw_acc = 0

    def _stick(self, width_us: int) -> int:
        """Deflection from centre in us after clamping and deadband (-span..span)."""
        lo = self._min_us
        hi = self._max_us
        w = lo if width_us < lo else hi if width_us > hi else width_us
        x = w - self._centre_us
        db = self._deadband_us
        if x > db:
            x -= db
        elif x < -db:
            x += db
        else:
            return 0
        span = self._span_us
        return -span if x < -span else span if x > span else x

    def angle_cdeg(self, width_us: int) -> int:
        """Roll/pitch setpoint for one stick, cdeg, |value| <= max_angle_cdeg, odd-symmetric."""
        x = self._stick(width_us)
        a = ((x if x >= 0 else -x) * self._angle_k_q16 + (1 << (_Q - 1))) >> _Q
        if a > self._max_angle_cdeg:
            a = self._max_angle_cdeg
        return a if x >= 0 else -a

    def throttle_mv(self, width_us: int) -> int:
        """Base motor command in mV, 0..throttle_max_mv."""
        lo = self._min_us
        hi = self._max_us
        w = lo if width_us < lo else hi if width_us > hi else width_us
        t = ((w - lo) * self._thr_k_q16 + (1 << (_Q - 1))) >> _Q
        return t if t < self._throttle_max_mv else self._throttle_max_mv

    @property
    def yaw_cdeg(self) -> int:
        """Current heading setpoint, cdeg in -18000..17999."""
        return self._yaw_acc >> YAW_Q

    def reset_heading(self, yaw_cdeg: int) -> None:
        """Hold the given heading (call at arming with the measured yaw)."""
        y = (yaw_cdeg + 18000) % 36000 - 18000
        self._yaw_acc = y << YAW_Q

    def update(self, thr_us: int, ail_us: int, ele_us: int, rud_us: int) -> Setpoints:
        """One loop: map the sticks, integrate the heading rate, wrap at +-180 deg."""
        roll, pitch, yaw, thr = self.update_values(thr_us, ail_us, ele_us, rud_us)
        return Setpoints(roll, pitch, yaw, thr)

    def update_values(self, thr_us: int, ail_us: int, ele_us: int,
                      rud_us: int) -> tuple[int, int, int, int]:
        """`update` as the Setpoints' values (roll, pitch, yaw cdeg, throttle mV): a tuple of
        ints, no object, for the loop tick."""
        x = self._stick(rud_us)
        # the sign split off the product: compiled, a negative operand leaves the native path
        acc = self._yaw_acc + (x * self._yaw_k if x >= 0 else -(-x * self._yaw_k))
        if acc >= _HALF_TURN:
            acc -= _FULL_TURN
        elif acc < -_HALF_TURN:
            acc += _FULL_TURN
        self._yaw_acc = acc
        return (self.angle_cdeg(ail_us), self.angle_cdeg(ele_us), acc >> YAW_Q,
                self.throttle_mv(thr_us))
