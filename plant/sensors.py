"""VN-100 sensor model: what the VectorNav VN-100 would report for the plant's truth.

Outputs (WIRE_FORMATS s1.1, Common group fields and units): TimeStartup (ns), YawPitchRoll
(degrees), Quaternion (x, y, z, w, scalar last), AngularRate (rad/s), Accel (m/s^2, specific
force: at rest level it reads about [0, 0, -g] in body NED axes, as VectorNav does), Imu
(uncompensated accel then gyro), MagPres (magnetometer Gauss x3, temperature C, pressure kPa).

Output rate: the VN-100 divides its 800 Hz IMU rate by an integer RateDivisor (WIRE_FORMATS
s1.1, [APVN], [FDCL]); the chapter's firmware runs at 40-200 Hz (chapter 11.3), so the rate must
be 800 / d for d in 4..20. Measurements are taken at whole multiples of the period from power-on
and emitted `latency_ns` later; the values are the truth at the measurement instant (the latest
plant step at or before it).

Noise and bias (ESTIMATE, not from a datasheet: the manual was not retrieved): white Gaussian
noise per sample on every channel; constant gyro and accel biases appear in the uncompensated
Imu field only (the compensated fields are what the VN-100 reports after its own bias
calibration). Attitude noise is added to yaw/pitch/roll and the quaternion is built from the
noisy angles, so the two agree. Earth field: ESTIMATE for Singapore (WMM, about 0.41 G
horizontal, -0.10 G vertical, declination about 0), fixed in NED and rotated into body axes.
Pressure: ISA barometric formula at the ground altitude minus z. Randomness only from the
`numpy.random.Generator` passed in.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Final

import numpy as np

from plant.dynamics import quaternion_from_euler
from plant.errors import StateError
from plant.simulator import PlantState

IMU_RATE_HZ: Final = 800  # VN-100 internal IMU rate, WIRE_FORMATS s1.1 [APVN, FDCL, VNLIB]
MIN_DIVISOR: Final = 4  # 200 Hz, chapter 11.3 upper rate
MAX_DIVISOR: Final = 20  # 40 Hz, chapter 11.3 lower rate
_NS_PER_IMU_TICK: Final = 1_000_000_000 // IMU_RATE_HZ  # 1.25 ms exactly

# draws per sample, in this order: attitude (yaw, pitch, roll), gyro, accel, mag, temp, pressure
_DRAWS: Final = 14


def _vec3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    if len(value) != 3 or not all(math.isfinite(v) for v in value):
        raise StateError(f"Vn100Config.{name}: expected 3 finite numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True)
class Vn100Config:
    """Sensor settings. Noise values are 1-sigma per sample; biases are constant.

    The three vectors take any 3 numbers (a scenario file gives lists) and are kept as tuples
    of floats.
    """

    rate_hz: float = 100.0
    latency_ns: int = 0
    attitude_noise_deg: float = 0.05
    gyro_noise_rad_s: float = 1e-3
    accel_noise_m_s2: float = 1e-2
    mag_noise_gauss: float = 1e-3
    temperature_noise_c: float = 0.02
    pressure_noise_kpa: float = 2e-3
    gyro_bias_rad_s: Sequence[float] = (0.0, 0.0, 0.0)
    accel_bias_m_s2: Sequence[float] = (0.0, 0.0, 0.0)
    earth_field_ned_gauss: Sequence[float] = (0.41, 0.0, -0.10)
    temperature_c: float = 30.0
    ground_pressure_kpa: float = 101.325
    ground_altitude_m: float = 0.0
    divisor: int = field(init=False)

    def __post_init__(self) -> None:
        d = IMU_RATE_HZ / self.rate_hz if self.rate_hz > 0 else math.inf
        divisor = round(d) if math.isfinite(d) else 0
        if not (MIN_DIVISOR <= divisor <= MAX_DIVISOR and abs(d - divisor) < 1e-9):
            raise StateError(
                f"Vn100Config.rate_hz: {self.rate_hz!r} is not 800 Hz / an integer divisor "
                f"in {MIN_DIVISOR}..{MAX_DIVISOR} (40-200 Hz)"
            )
        object.__setattr__(self, "divisor", divisor)
        if not (isinstance(self.latency_ns, int) and self.latency_ns >= 0):
            raise StateError(f"Vn100Config.latency_ns: must be an int >= 0, got {self.latency_ns!r}")
        for name in (
            "attitude_noise_deg", "gyro_noise_rad_s", "accel_noise_m_s2", "mag_noise_gauss",
            "temperature_noise_c", "pressure_noise_kpa",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise StateError(f"Vn100Config.{name}: must be finite and >= 0, got {v!r}")
        for name in ("gyro_bias_rad_s", "accel_bias_m_s2", "earth_field_ned_gauss"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        if not (self.ground_pressure_kpa > 0.0 and math.isfinite(self.temperature_c)):
            raise StateError("Vn100Config: ground pressure must be > 0 and temperature finite")

    @property
    def period_ns(self) -> int:
        """Output period in ns (divisor x 1.25 ms)."""
        return self.divisor * _NS_PER_IMU_TICK

    def __reduce__(self) -> tuple[type[Vn100Config], tuple[object, ...]]:
        # pickle and copy rebuild through __init__ (see PlantState.__reduce__)
        return (Vn100Config, tuple(getattr(self, f.name) for f in fields(self) if f.init))


@dataclass(init=False)  # its own __init__, as PlantState's
class Vn100Sample:
    """One VN-100 output: emitted at time_ns, measured at measured_ns (ns since power-on)."""

    time_ns: int
    measured_ns: int
    yaw_pitch_roll_deg: tuple[float, float, float]
    quaternion_xyzw: tuple[float, float, float, float]
    angular_rate_rad_s: tuple[float, float, float]
    accel_m_s2: tuple[float, float, float]
    uncomp_accel_m_s2: tuple[float, float, float]
    uncomp_gyro_rad_s: tuple[float, float, float]
    mag_gauss: tuple[float, float, float]
    temperature_c: float
    pressure_kpa: float

    def __init__(self, time_ns: int, measured_ns: int,
                 yaw_pitch_roll_deg: tuple[float, float, float],
                 quaternion_xyzw: tuple[float, float, float, float],
                 angular_rate_rad_s: tuple[float, float, float],
                 accel_m_s2: tuple[float, float, float],
                 uncomp_accel_m_s2: tuple[float, float, float],
                 uncomp_gyro_rad_s: tuple[float, float, float],
                 mag_gauss: tuple[float, float, float], temperature_c: float,
                 pressure_kpa: float) -> None:
        self.time_ns = time_ns
        self.measured_ns = measured_ns
        self.yaw_pitch_roll_deg = yaw_pitch_roll_deg
        self.quaternion_xyzw = quaternion_xyzw
        self.angular_rate_rad_s = angular_rate_rad_s
        self.accel_m_s2 = accel_m_s2
        self.uncomp_accel_m_s2 = uncomp_accel_m_s2
        self.uncomp_gyro_rad_s = uncomp_gyro_rad_s
        self.mag_gauss = mag_gauss
        self.temperature_c = temperature_c
        self.pressure_kpa = pressure_kpa

    def __reduce__(self) -> tuple[type[Vn100Sample], tuple[object, ...]]:
        # pickle and copy rebuild through __init__ (see PlantState.__reduce__)
        return (Vn100Sample, tuple(getattr(self, f.name) for f in fields(self)))

    def as_vn100_sample(self) -> dict[str, Any]:
        """The fields under the names the VN-100 codec uses (TimeStartup = measurement time)."""
        return {
            "time_startup": self.measured_ns,
            "yaw_pitch_roll": self.yaw_pitch_roll_deg,
            "quaternion": self.quaternion_xyzw,
            "angular_rate": self.angular_rate_rad_s,
            "accel": self.accel_m_s2,
            "imu": (*self.uncomp_accel_m_s2, *self.uncomp_gyro_rad_s),
            "mag_pres": (*self.mag_gauss, self.temperature_c, self.pressure_kpa),
        }


def pressure_kpa(altitude_m: float, ground_pressure_kpa: float) -> float:
    """ISA troposphere static pressure (kPa) at `altitude_m` above a ground at that pressure.

    The formula reaches 0 at 44.3 km above the ground; higher up it reads 0 (a negative base
    to a fractional power would be complex)."""
    base = 1.0 - 2.25577e-5 * altitude_m
    return ground_pressure_kpa * math.pow(base if base > 0.0 else 0.0, 5.25588)


class Vn100Model:
    """Turns a stream of plant truth into VN-100 samples at the configured rate and latency.

    Call `update(state)` after every plant step (states in time order); it returns the samples
    whose emission time has been reached, oldest first.
    """

    def __init__(self, config: Vn100Config, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise StateError("Vn100Model: rng must be a numpy.random.Generator")
        self.config = config
        self._rng = rng
        self._history: deque[PlantState] = deque()
        self._next_k = 0

    def update(self, state: PlantState) -> list[Vn100Sample]:
        """Record `state` and return every sample now due (emission time <= state.time_ns)."""
        hist = self._history
        if hist and state.time_ns < hist[-1].time_ns:
            raise StateError("Vn100Model.update: states must come in time order")
        hist.append(state)
        cfg = self.config
        period = cfg.period_ns
        out: list[Vn100Sample] = []
        while True:
            measured = self._next_k * period
            emit = measured + cfg.latency_ns
            if emit > state.time_ns:
                break
            # latest truth at or before the measurement instant (or the oldest we have)
            while len(hist) > 1 and hist[1].time_ns <= measured:
                hist.popleft()
            out.append(self.measure(hist[0], measured, emit))
            self._next_k += 1
        return out

    def update_stepped(self, time_ns: int, dt_ns: int,
                       state: Callable[[], PlantState]) -> list[Vn100Sample]:
        """`update(state())` for a plant stepped every `dt_ns` from 0, calling `state()` only
        when that truth will be measured.

        Call it at every step (time_ns = 0, dt, 2 dt, ... in order). The truth at time_ns is
        the one `update` would measure for an instant m exactly when time_ns <= m <
        time_ns + dt_ns (the next step's truth supersedes it after that); only those truths
        are built and kept, so the samples (values and noise draws) are those of `update`.
        """
        period = self.config.period_ns
        k = self._next_k
        m = k * period
        if m < time_ns:  # the next instant not yet measured that this truth could serve
            k = -(-time_ns // period)
            m = k * period
        if m < time_ns + dt_ns:
            return self.update(state())
        if self._next_k * period + self.config.latency_ns > time_ns:
            return []
        # a sample whose truth is already kept is due now: emit it without a new truth
        return self._emit(time_ns)

    def _emit(self, time_ns: int) -> list[Vn100Sample]:
        hist = self._history
        cfg = self.config
        period = cfg.period_ns
        out: list[Vn100Sample] = []
        while True:
            measured = self._next_k * period
            emit = measured + cfg.latency_ns
            if emit > time_ns:
                break
            while len(hist) > 1 and hist[1].time_ns <= measured:
                hist.popleft()
            out.append(self.measure(hist[0], measured, emit))
            self._next_k += 1
        return out

    def measure(self, truth: PlantState, measured_ns: int, emit_ns: int) -> Vn100Sample:
        """One sample of `truth` (noise drawn from the model's generator)."""
        cfg = self.config
        # one draw of _DRAWS per sample, as plain floats (same values, no numpy per channel)
        n: list[float] = self._rng.standard_normal(_DRAWS).tolist()
        phi, theta, psi = truth.euler_rad
        att = cfg.attitude_noise_deg
        yaw = math.degrees(psi) + att * n[0]
        pitch = math.degrees(theta) + att * n[1]
        roll = math.degrees(phi) + att * n[2]
        qw, qx, qy, qz = quaternion_from_euler(
            math.radians(roll), math.radians(pitch), math.radians(yaw)
        )
        p, q, r = truth.rates_rad_s
        gn = cfg.gyro_noise_rad_s
        gx, gy, gz = p + gn * n[3], q + gn * n[4], r + gn * n[5]
        fx, fy, fz = truth.specific_force_m_s2
        an = cfg.accel_noise_m_s2
        ax, ay, az = fx + an * n[6], fy + an * n[7], fz + an * n[8]
        # earth field into body axes: R_n/b(q)^T e, R_n/b as plant.dynamics.rotation_from_quaternion
        tw, tx, ty, tz = truth.quaternion_wxyz
        ex, ey, ez = cfg.earth_field_ned_gauss
        mn = cfg.mag_noise_gauss
        mag_x = (
            (1.0 - 2.0 * (ty * ty + tz * tz)) * ex
            + 2.0 * (tx * ty + tw * tz) * ey
            + 2.0 * (tx * tz - tw * ty) * ez
        ) + mn * n[9]
        mag_y = (
            2.0 * (tx * ty - tw * tz) * ex
            + (1.0 - 2.0 * (tx * tx + tz * tz)) * ey
            + 2.0 * (ty * tz + tw * tx) * ez
        ) + mn * n[10]
        mag_z = (
            2.0 * (tx * tz + tw * ty) * ex
            + 2.0 * (ty * tz - tw * tx) * ey
            + (1.0 - 2.0 * (tx * tx + ty * ty)) * ez
        ) + mn * n[11]
        temp = cfg.temperature_c + cfg.temperature_noise_c * n[12]
        altitude = cfg.ground_altitude_m - truth.position_m[2]
        pres = pressure_kpa(altitude, cfg.ground_pressure_kpa) + cfg.pressure_noise_kpa * n[13]
        bgx, bgy, bgz = cfg.gyro_bias_rad_s
        bax, bay, baz = cfg.accel_bias_m_s2
        # positional, in field order: a frozen dataclass's keyword call costs a third more
        return Vn100Sample(
            emit_ns,  # time_ns
            measured_ns,  # measured_ns
            (yaw, pitch, roll),  # yaw_pitch_roll_deg
            (qx, qy, qz, qw),  # quaternion_xyzw
            (gx, gy, gz),  # angular_rate_rad_s
            (ax, ay, az),  # accel_m_s2
            (ax + bax, ay + bay, az + baz),  # uncomp_accel_m_s2
            (gx + bgx, gy + bgy, gz + bgz),  # uncomp_gyro_rad_s
            (mag_x, mag_y, mag_z),  # mag_gauss
            temp,  # temperature_c
            pres,  # pressure_kpa
        )
