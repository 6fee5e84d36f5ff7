"""The sticks' way to the flight CPU: ground station, transmitter, radio link and receiver.

- `GroundStation`: the chapter's indoor autonomous mode, closing the height loop from
  VICON-like position truth (`vicon`, a BodyLine) and, with a `PositionHold`, the horizontal
  loop over the pad (aileron and elevator from the position error in the vehicle's heading
  axes), and putting them on the trainer port (`pctx`, a ValueLine of (throttle us, aileron
  offset us, elevator offset us), or None outside its window), as the PCTx cable does. Floats
  are fine here: this is the ground, not the AVR.
- `Transmitter`: samples the pilot's sticks (a function of time: the scenario's stick
  program) at each frame instant, every 22.5 ms, mixes in the trainer's throttle and adds its
  aileron and elevator offsets to the sticks, and sends the frame's channel widths (us,
  floats, in the receiver's channel order) over `rf`.
- `TrainerTransmitter`: a transmitter whose every channel comes from its trainer port (a PCTx
  on it, driven by a PC: `trainer` carries each report's channel widths); it sends the last
  widths it got every frame, the sticks' rest positions before the first.
- `Rx31dReceiver`: each frame that arrives over the radio becomes one SumPPM frame on `ppm`
  (`protocols.ppm`), the widths latched at the frame's start in whole microseconds, as a
  transmitter's encoder quantises. When no frame arrives (the radio link is lost: a fault on
  the `rf` wire) the line idles: the DelTang's no-pulses failsafe.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

from hil_bridge.loop import Part
from hil_bridge.wires import BodyLine, EdgeLine, ValueLine, Wire
from protocols import ppm

__all__ = ["HeightHold", "PositionHold", "GroundStation", "Transmitter", "TrainerTransmitter",
           "Rx31dReceiver",
           "vertical_speed_ned"]

NS_PER_S: Final = 1_000_000_000
THROTTLE_MIN_US: Final = 1000.0
THROTTLE_MAX_US: Final = 2000.0


@dataclass(frozen=True)
class PositionHold:
    """The ground station's loop over the pad (x = y = 0, NED) on aileron and elevator: PID on
    the position error in the vehicle's heading axes (us of stick per m, per m s, per m/s),
    each offset clamped to +-limit_us and sent in whole us. A built vehicle's VN-100 is not
    square to its frame, so the firmware's level is a tilt and the vehicle would drift off;
    the pilot (or the chapter's VICON autopilot) holds it over the pad."""

    kp_us_per_m: float
    ki_us_per_m_s: float
    kd_us_per_m_s: float
    limit_us: float


@dataclass(frozen=True)
class HeightHold:
    """The ground station's height loop: its window (s), target altitude profile (m, a
    function of time in s), update rate, PID gains and throttle feed-forward (us), and the
    horizontal loop (`position`, None: the sticks alone)."""

    start_s: float
    end_s: float
    target_m: Callable[[float], float]
    rate_hz: float
    kp_us_per_m: float
    ki_us_per_m_s: float
    kd_us_per_m_s: float
    hover_us: float
    position: PositionHold | None = None


def vertical_speed_ned(state: Any) -> float:
    """d(z)/dt in NED from body velocity and attitude (positive down)."""
    u, v, w = state.velocity_body_m_s
    phi, theta, _ = state.euler_rad
    return (-math.sin(theta) * u + math.cos(theta) * math.sin(phi) * v
            + math.cos(theta) * math.cos(phi) * w)


class GroundStation(Part):
    """Height hold on the throttle channel, updated at its rate (module docstring)."""

    def __init__(self, name: str, hold: HeightHold, vicon: BodyLine, pctx: ValueLine) -> None:
        super().__init__(name)
        self.hold = hold
        self.vicon = vicon
        self.pctx = pctx
        self._integral = 0.0
        self._next_ns = 0
        self._value_us = 1000.0
        self._last_t: float | None = None
        # the horizontal loop: its gains as plain floats (compiled, each read of the frozen
        # dataclass is a generic lookup), the integrals of the forward and right errors (m s)
        # and its offsets (us)
        pos = hold.position
        self._holds_position = pos is not None
        self._pos_kp = pos.kp_us_per_m if pos is not None else 0.0
        self._pos_ki = pos.ki_us_per_m_s if pos is not None else 0.0
        self._pos_kd = pos.kd_us_per_m_s if pos is not None else 0.0
        self._pos_limit = pos.limit_us if pos is not None else 0.0
        self._i_fwd = 0.0
        self._i_right = 0.0
        self._aileron_us = 0.0
        self._elevator_us = 0.0

    def ports(self) -> dict[str, Wire]:
        return {"vicon": self.vicon, "pctx": self.pctx}

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        # it reads the cameras only at its update instants inside its window
        if self._needs_truth(t_ns):
            state = self.vicon.sample()
            dt = 0.0 if self._last_t is None else t_ns * 1e-9 - self._last_t
            value = self.throttle_us(t_ns, -state.position_m[2], -vertical_speed_ned(state))
            if self._holds_position:
                self._hold_position(state, dt)
        else:  # it returns its held value (or None) without reading them
            value = self.throttle_us(t_ns, 0.0, 0.0)
        if value is None:
            self.pctx.send(t_ns, None)
            self._i_fwd = self._i_right = self._aileron_us = self._elevator_us = 0.0
        else:
            self.pctx.send(t_ns, (value, self._aileron_us, self._elevator_us))

    def _hold_position(self, state: Any, dt: float) -> None:
        """The aileron and elevator offsets (us) that bring the vehicle back over the pad."""
        position: tuple[float, float, float] = state.position_m
        euler: tuple[float, float, float] = state.euler_rad
        velocity: tuple[float, float, float] = state.velocity_body_m_s
        x, y, _z = position
        psi = euler[2]
        c, s = math.cos(psi), math.sin(psi)
        e_fwd = -(c * x + s * y)  # the pad, ahead (+) of the vehicle, m
        e_right = -(-s * x + c * y)
        u, v, _w = velocity
        lim = self._pos_limit
        kp, ki, kd = self._pos_kp, self._pos_ki, self._pos_kd
        pd_fwd = kp * e_fwd - kd * u
        pd_right = kp * e_right - kd * v
        # the integrals run only while the loop is not at its limit (no wind-up on the way
        # back from far off)
        if -lim < pd_fwd + ki * self._i_fwd < lim:
            self._i_fwd = min(max(self._i_fwd + e_fwd * dt, -2.0), 2.0)
        if -lim < pd_right + ki * self._i_right < lim:
            self._i_right = min(max(self._i_right + e_right * dt, -2.0), 2.0)
        fwd = pd_fwd + ki * self._i_fwd
        right = pd_right + ki * self._i_right
        # nose down (elevator below centre) to go forward, right roll (aileron above) to go right
        self._elevator_us = float(round(min(max(-fwd, -lim), lim)))
        self._aileron_us = float(round(min(max(right, -lim), lim)))

    def _needs_truth(self, t_ns: int) -> bool:
        t_s = t_ns * 1e-9
        h = self.hold
        return h.start_s <= t_s < h.end_s and t_ns >= self._next_ns

    def throttle_us(self, t_ns: int, altitude_m: float, climb_m_s: float) -> float | None:
        """The ground station's throttle at `t_ns`, or None outside its active window."""
        t_s = t_ns * 1e-9
        h = self.hold
        if not h.start_s <= t_s < h.end_s:
            self._last_t = None
            return None
        if t_ns >= self._next_ns:
            dt = 0.0 if self._last_t is None else t_s - self._last_t
            self._last_t = t_s
            self._next_ns = t_ns + int(NS_PER_S / h.rate_hz)
            error = h.target_m(t_s) - altitude_m
            self._integral = min(max(self._integral + error * dt, -5.0), 5.0)
            u = (h.hover_us + h.kp_us_per_m * error + h.ki_us_per_m_s * self._integral
                 - h.kd_us_per_m_s * climb_m_s)
            self._value_us = min(max(u, THROTTLE_MIN_US), THROTTLE_MAX_US)
        return self._value_us


class Transmitter(Part):
    """The pilot's transmitter (module docstring).

    `sticks(t_ns)` gives the seven stick positions (us) in the stick program's order, the
    throttle first; `order` maps the receiver's channels to them. A trainer throttle
    (`trainer`, None: no trainer wire) replaces the throttle stick, or with
    `trainer_adds_stick` is offset by the stick's distance from its rest `throttle_rest_us`
    (a chirp on a held height).
    """

    def __init__(self, name: str, sticks: Callable[[int], list[float]], order: list[int],
                 frame_ns: int, rf: ValueLine, trainer: ValueLine | None = None,
                 trainer_adds_stick: bool = False,
                 throttle_rest_us: float = THROTTLE_MIN_US) -> None:
        super().__init__(name)
        self.sticks = sticks
        self.order = order
        self.frame_ns = frame_ns
        self.rf = rf
        self.trainer = trainer
        self.trainer_adds_stick = trainer_adds_stick
        self.throttle_rest_us = throttle_rest_us
        self._next_frame_ns = frame_ns
        self._trainer_us: float | None = None
        self._trainer_aileron_us = 0.0
        self._trainer_elevator_us = 0.0
        self.frames_sent = 0

    def ports(self) -> dict[str, Wire]:
        ports: dict[str, Wire] = {"rf": self.rf}
        if self.trainer is not None:
            ports["trainer"] = self.trainer
        return ports

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        if self.trainer is not None:
            for _t, value in self.trainer.take():
                if value is None:
                    self._trainer_us = None
                    self._trainer_aileron_us = self._trainer_elevator_us = 0.0
                else:
                    self._trainer_us, self._trainer_aileron_us, self._trainer_elevator_us = value
        frames: list[tuple[int, Any]] = []
        while self._next_frame_ns < t_end_ns:
            t0 = self._next_frame_ns
            self._next_frame_ns += self.frame_ns
            frames.append((t0, self.frame(t0)))
        if frames:
            self.frames_sent += len(frames)
            self.rf.send_many(frames)

    def frame(self, t_ns: int) -> list[float]:
        """The channel widths (us) sent for the frame starting at `t_ns`."""
        widths = self.sticks(t_ns)
        thr = self._trainer_us
        if thr is not None:
            if self.trainer_adds_stick:
                thr += widths[0] - self.throttle_rest_us
            widths[0] = min(max(thr, THROTTLE_MIN_US), THROTTLE_MAX_US)
            # the ground station's horizontal loop moves the sticks off where the pilot holds them
            if self._trainer_aileron_us != 0.0:
                widths[1] = min(max(widths[1] + self._trainer_aileron_us, THROTTLE_MIN_US),
                                THROTTLE_MAX_US)
            if self._trainer_elevator_us != 0.0:
                widths[2] = min(max(widths[2] + self._trainer_elevator_us, THROTTLE_MIN_US),
                                THROTTLE_MAX_US)
        return [widths[i] for i in self.order]


class TrainerTransmitter(Part):
    """A transmitter passing its trainer port's channels on (module docstring)."""

    def __init__(self, name: str, rest_us: list[float], frame_ns: int, trainer: ValueLine,
                 rf: ValueLine) -> None:
        super().__init__(name)
        self.widths = list(rest_us)
        self.frame_ns = frame_ns
        self.trainer = trainer
        self.rf = rf
        self._next_frame_ns = frame_ns
        self.reports = 0

    def ports(self) -> dict[str, Wire]:
        return {"trainer": self.trainer, "rf": self.rf}

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        for _t, widths in self.trainer.take():
            self.reports += 1
            n = len(self.widths)
            self.widths = [float(widths[i]) if i < len(widths) else self.widths[i]
                           for i in range(n)]
        frames: list[tuple[int, Any]] = []
        while self._next_frame_ns < t_end_ns:
            frames.append((self._next_frame_ns, list(self.widths)))
            self._next_frame_ns += self.frame_ns
        if frames:
            self.rf.send_many(frames)


class Rx31dReceiver(Part):
    """The DelTang Rx31d: radio frames in, SumPPM out (module docstring)."""

    def __init__(self, name: str, fmt: ppm.PpmFormat, rf: ValueLine, out: EdgeLine) -> None:
        super().__init__(name)
        self.fmt = fmt
        self.rf = rf
        self.out = out
        self._active = 1 - fmt.idle_level
        self.frames = 0
        self.last_widths_us: tuple[int, ...] = ()

    def ports(self) -> dict[str, Wire]:
        return {"rf": self.rf, "ppm": self.out}

    def advance(self, t_ns: int, t_end_ns: int) -> None:
        received = self.rf.take()
        if not received:
            return
        fmt = self.fmt
        times: list[int] = []
        for t0, widths_us in received:
            widths = tuple(int(round(w)) for w in widths_us)
            self.last_widths_us = widths
            self.frames += 1
            times.extend(ppm.frame_edge_times(list(widths[: fmt.channels]), fmt, t0))
        # every frame starts with the active level and ends idle, so the pin alternates
        self.out.send(self._active, times)
