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

A built vehicle's VN-100 (`errors`, plant/imperfections.py `Vn100Errors`; None for the
chapter's ideal one): the sensor's axes are turned from the body's by its mounting
misalignment, so it measures and reports the attitude of its own axes and rates and specific
force in them; the gyro and accelerometer have a constant bias and a scale-factor error; the
accelerometer bias also tilts the attitude solution, which levels on gravity (roll by -b_y / g,
pitch by +b_x / g). Frame vibration at each rotor's frequency (a rotating imbalance force, once
per revolution, and a thrust ripple, twice) shakes the sensor: force / m on the accelerometer,
the moment's integral / J on the gyro. The VN-100 averages its IMU samples over its filter
window (`imu_filter_window` samples at 800 Hz, its IMU Filtering Configuration register; the
factory window was not retrieved: 4, 5 ms, is an ESTIMATE), so its output carries the mean of
the vibration over the window before each measurement instant: |sinc(pi f T)| of it, aliased.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Final

import numpy as np

from plant.dynamics import euler_from_quaternion, quaternion_from_euler
from plant.errors import StateError
from plant.imperfections import Vn100Errors
from plant.simulator import PlantState

IMU_RATE_HZ: Final = 800  # VN-100 internal IMU rate, WIRE_FORMATS s1.1 [APVN, FDCL, VNLIB]
MIN_DIVISOR: Final = 4  # 200 Hz, chapter 11.3 upper rate
MAX_DIVISOR: Final = 20  # 40 Hz, chapter 11.3 lower rate
_NS_PER_IMU_TICK: Final = 1_000_000_000 // IMU_RATE_HZ  # 1.25 ms exactly
_TWO_PI: Final = 2.0 * math.pi
_DEG: Final = 180.0 / math.pi  # (math.degrees and radians are generic calls compiled)
_RAD: Final = math.pi / 180.0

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
    imu_filter_window: int = 4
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
        if not (isinstance(self.imu_filter_window, int) and 1 <= self.imu_filter_window <= 64):
            raise StateError(f"Vn100Config.imu_filter_window: must be an int in 1..64, got "
                             f"{self.imu_filter_window!r}")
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

    @property
    def filter_window_s(self) -> float:
        """The IMU filter's averaging window (s): imu_filter_window samples at 800 Hz."""
        return self.imu_filter_window / IMU_RATE_HZ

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

    def __init__(self, config: Vn100Config, rng: np.random.Generator,
                 errors: Vn100Errors | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise StateError("Vn100Model: rng must be a numpy.random.Generator")
        self.config = config
        self._rng = rng
        self.errors = errors
        self._window_s = config.filter_window_s
        # the build's errors as plain floats on the model (compiled, each read of the frozen
        # dataclass's fields would be a generic attribute lookup)
        e = errors
        self._built = e is not None
        self._vibrates = e is not None and e.vibrates
        m = e.mount if e is not None else (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
        self._m00, self._m01, self._m02 = m[0], m[1], m[2]
        self._m10, self._m11, self._m12 = m[3], m[4], m[5]
        self._m20, self._m21, self._m22 = m[6], m[7], m[8]
        qm = e.mount_q if e is not None else (1.0, 0.0, 0.0, 0.0)
        self._mw, self._mx, self._my, self._mz = qm[0], qm[1], qm[2], qm[3]
        zero3 = (0.0, 0.0, 0.0)
        one3 = (1.0, 1.0, 1.0)
        gb = e.gyro_bias if e is not None else zero3
        ab = e.accel_bias if e is not None else zero3
        gs = e.gyro_scale if e is not None else one3
        as_ = e.accel_scale if e is not None else one3
        self._bgx, self._bgy, self._bgz = gb[0], gb[1], gb[2]
        self._bax, self._bay, self._baz = ab[0], ab[1], ab[2]
        self._gsx, self._gsy, self._gsz = gs[0], gs[1], gs[2]
        self._asx, self._asy, self._asz = as_[0], as_[1], as_[2]
        self._g = e.gravity_m_s2 if e is not None else 9.81
        # per rotor (lists of floats, read by constant index): spin, hub x and y, imbalance
        # (kg m) and its angle, ripple force per Omega^2 and its phase
        self._spin: list[float] = [1.0, -1.0, 1.0, -1.0]
        self._rx: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._ry: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._imb: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._imb_phase: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._ripple: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._ripple_phase: list[float] = [0.0, 0.0, 0.0, 0.0]
        self._inv_m = 1.0
        self._hub_jxx = self._hub_jyy = 0.0
        self._inv_jxx = self._inv_jyy = self._inv_jzz = 0.0
        self._inv_mode = 0.0
        if e is not None:
            for i in range(4):
                self._spin[i] = float(e.spin[i])
                self._rx[i] = float(e.rotor_xy[i][0])
                self._ry[i] = float(e.rotor_xy[i][1])
                self._imb[i] = float(e.imbalance_kg_m[i])
                self._imb_phase[i] = float(e.imbalance_phase_rad[i])
                self._ripple[i] = float(e.blade_pass_ripple * e.k_t[i])
                self._ripple_phase[i] = float(e.ripple_phase_rad[i])
            jxx, jyy, jzz = e.inertia_kg_m2
            self._inv_m = 1.0 / e.mass_kg
            self._hub_jxx = e.hub_height_m / jxx
            self._hub_jyy = e.hub_height_m / jyy
            self._inv_jxx, self._inv_jyy, self._inv_jzz = 1.0 / jxx, 1.0 / jyy, 1.0 / jzz
            self._inv_mode = 1.0 / e.frame_mode_hz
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
        if self._built:
            return self._measure_built(truth, measured_ns, emit_ns, n)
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
        return self._sample(truth, measured_ns, emit_ns, n, (yaw, pitch, roll),
                            (qx, qy, qz, qw), (gx, gy, gz), (ax, ay, az), tw, tx, ty, tz)

    def _sample(self, truth: PlantState, measured_ns: int, emit_ns: int, n: list[float],
                ypr: tuple[float, float, float], quat_xyzw: tuple[float, float, float, float],
                gyro: tuple[float, float, float], accel: tuple[float, float, float],
                tw: float, tx: float, ty: float, tz: float) -> Vn100Sample:
        """The sample of these attitude, rate and accel outputs: the magnetometer (the earth
        field in the axes of the attitude (tw, tx, ty, tz)), temperature, pressure and the
        uncompensated fields (the configured biases), noise draws `n`."""
        cfg = self.config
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
        gx, gy, gz = gyro
        ax, ay, az = accel
        # positional, in field order: a frozen dataclass's keyword call costs a third more
        return Vn100Sample(
            emit_ns,  # time_ns
            measured_ns,  # measured_ns
            ypr,  # yaw_pitch_roll_deg
            quat_xyzw,  # quaternion_xyzw
            gyro,  # angular_rate_rad_s
            accel,  # accel_m_s2
            (ax + bax, ay + bay, az + baz),  # uncomp_accel_m_s2
            (gx + bgx, gy + bgy, gz + bgz),  # uncomp_gyro_rad_s
            (mag_x, mag_y, mag_z),  # mag_gauss
            temp,  # temperature_c
            pres,  # pressure_kpa
        )

    def _measure_built(self, truth: PlantState, measured_ns: int, emit_ns: int,
                       n: list[float]) -> Vn100Sample:
        """`measure` for a built vehicle's VN-100 (module docstring), noise draws `n`."""
        cfg = self.config
        g = self._g
        # the sensor axes' attitude: q_n/s = q_n/b (x) q_b/s
        tw, tx, ty, tz = truth.quaternion_wxyz
        mw, mx, my, mz = self._mw, self._mx, self._my, self._mz
        sw = tw * mw - tx * mx - ty * my - tz * mz
        sx = tw * mx + tx * mw + ty * mz - tz * my
        sy = tw * my - tx * mz + ty * mw + tz * mx
        sz = tw * mz + tx * my - ty * mx + tz * mw
        phi, theta, psi = euler_from_quaternion(sw, sx, sy, sz)
        bax, bay, baz = self._bax, self._bay, self._baz
        att = cfg.attitude_noise_deg
        yaw = psi * _DEG + att * n[0]
        pitch = (theta + bax / g) * _DEG + att * n[1]
        roll = (phi - bay / g) * _DEG + att * n[2]
        qw, qx, qy, qz = quaternion_from_euler(roll * _RAD, pitch * _RAD, yaw * _RAD)
        p, q, r = truth.rates_rad_s
        fx, fy, fz = truth.specific_force_m_s2
        if self._vibrates:
            w1, w2, w3, w4 = truth.omega_rad_s
            a1, a2, a3, a4 = truth.rotor_phase_rad
            # four calls written out (compiled, a loop over a tuple of tuples is generic)
            p1, q1, r1, x1, y1, z1 = self._rotor_vibration(0, w1, a1)
            p2, q2, r2, x2, y2, z2 = self._rotor_vibration(1, w2, a2)
            p3, q3, r3, x3, y3, z3 = self._rotor_vibration(2, w3, a3)
            p4, q4, r4, x4, y4, z4 = self._rotor_vibration(3, w4, a4)
            p = p + (p1 + p2 + p3 + p4)
            q = q + (q1 + q2 + q3 + q4)
            r = r + (r1 + r2 + r3 + r4)
            fx = fx + (x1 + x2 + x3 + x4)
            fy = fy + (y1 + y2 + y3 + y4)
            fz = fz + (z1 + z2 + z3 + z4)
        # body -> sensor axes: R_b/s^T
        gn = cfg.gyro_noise_rad_s
        gx = self._gsx * (self._m00 * p + self._m10 * q + self._m20 * r) + self._bgx + gn * n[3]
        gy = self._gsy * (self._m01 * p + self._m11 * q + self._m21 * r) + self._bgy + gn * n[4]
        gz = self._gsz * (self._m02 * p + self._m12 * q + self._m22 * r) + self._bgz + gn * n[5]
        an = cfg.accel_noise_m_s2
        ax = self._asx * (self._m00 * fx + self._m10 * fy + self._m20 * fz) + bax + an * n[6]
        ay = self._asy * (self._m01 * fx + self._m11 * fy + self._m21 * fz) + bay + an * n[7]
        az = self._asz * (self._m02 * fx + self._m12 * fy + self._m22 * fz) + baz + an * n[8]
        # the earth field into the sensor's axes: R_n/s^T e
        return self._sample(truth, measured_ns, emit_ns, n, (yaw, pitch, roll),
                            (qx, qy, qz, qw), (gx, gy, gz), (ax, ay, az), sw, sx, sy, sz)

    def _rotor_vibration(self, i: int, w: float,
                         angle: float) -> tuple[float, float, float, float, float, float]:
        """(p, q, r, f_x, f_y, f_z) of rotor `i`'s vibration at speed `w` (rad/s) and angle
        `angle` (rad), body axes, each the mean over the filter window before the measurement
        instant (module docstring): for a rotor at speed W and angle a, the window mean of
        exp(j a) is exp(j a) h(W T), h(x) = sin(x) / x - j (1 - cos x) / x (the rotor's speed
        held over the window)."""
        if w < 1.0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        spin = self._spin[i]
        rx = self._rx[i]
        ry = self._ry[i]
        rr = w / _TWO_PI * self._inv_mode  # the rotor frequency over the frame's first mode
        # once per revolution: the imbalance force, rotating with the rotor in the plane,
        # amplified by the frame's first mode (undamped, capped at 10 near resonance)
        d = 1.0 - rr * rr
        amp1 = 10.0 if -0.1 < d < 0.1 else 1.0 / (d if d > 0.0 else -d)
        force = self._imb[i] * w * w * amp1
        x = w * self._window_s
        hr = math.sin(x) / x
        hi = spin * (math.cos(x) - 1.0) / x
        a = spin * angle + self._imb_phase[i]
        ca = math.cos(a)
        sa = math.sin(a)
        mean_c = ca * hr - sa * hi
        mean_s = sa * hr + ca * hi
        inv_m = self._inv_m
        vx = force * inv_m * mean_c
        vy = force * inv_m * mean_s
        # the force's integral, F / (spin W) (sin a, -cos a), turned by the hub's lever and
        # the arm into body rates: M = (h F_y, -h F_x, x F_y - y F_x)
        k = force / (spin * w)
        ifx = k * mean_s
        ify = -k * mean_c
        vp = self._hub_jxx * ify
        vq = -self._hub_jyy * ifx
        vr = (rx * ify - ry * ifx) * self._inv_jzz
        vz = 0.0
        ripple = self._ripple[i]
        if ripple > 0.0:
            # twice per revolution: thrust ripple along the rotor axis at the hub
            r2 = 2.0 * rr
            d2 = 1.0 - r2 * r2
            amp2 = 10.0 if -0.1 < d2 < 0.1 else 1.0 / (d2 if d2 > 0.0 else -d2)
            dt_n = ripple * w * w * amp2
            x2 = 2.0 * x
            hr2 = math.sin(x2) / x2
            hi2 = (math.cos(x2) - 1.0) / x2
            b = 2.0 * angle + self._ripple_phase[i]
            cb = math.cos(b)
            sb = math.sin(b)
            vz = -dt_n * inv_m * (cb * hr2 - sb * hi2)
            # its moment (-y dT, x dT, 0), integrated: dT / (2 W) sin(b)
            it = dt_n / (2.0 * w) * (sb * hr2 + cb * hi2)
            vp -= ry * it * self._inv_jxx
            vq += rx * it * self._inv_jyy
        return (vp, vq, vr, vx, vy, vz)
