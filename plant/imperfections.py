"""A vehicle as imperfect as a real one: the spreads of a batch of parts and one build drawn from them.

The chapter's vehicle is perfectly symmetric: four identical motors and props, the CG on the
rotor centre, the VN-100 square to the frame. A built KayLion is not. `ImperfectionSpec` holds
the spreads (the `[imperfections]` section of the vehicle TOML, each value with its unit and
source; a scenario's `[imperfections]` table may override them); `Imperfections` is one vehicle
drawn from them, from a `numpy.random.Generator` (the flight's seed through `build_rng`, so a
flight stays reproducible bit for bit); `IDEAL` is the chapter's symmetric vehicle.

What each drawn value does, and where:
- per-motor factors on k_T, k_Q (eqs 11.10-11.11), K_m and T_m (eq 11.17): the plant
  (plant/derivative.py), each rotor with its own constants;
- a CG offset in the rotor plane (x, y): the plant; the thrust then has a moment about the CG,
  Mx = +y_cg * sum(T), My = -x_cg * sum(T) (NED body axes: eq 11.13's arms measured from the CG);
- ground effect near the floor (Cheeseman and Bennett 1955, T / T_inf = 1 / (1 - (R / 4 z)^2)
  with z the rotor plane's height above the ground): the plant;
- the VN-100's mounting misalignment (roll, pitch, yaw of the sensor axes in the body), bias and
  scale factor of its gyro and accelerometer: the sensor model (plant/sensors.py), through
  `Vn100Errors`;
- frame vibration at the rotor frequencies: a rotating imbalance force once per revolution and
  a thrust ripple twice per revolution (two-blade props) at each rotor, amplified by the frame's
  first mode (chapter 11.2, 971.92 Hz), reaching the accelerometer (force / m) and the gyro
  (moment / J, integrated); the VN-100 averages its samples over its IMU filter window
  (`Vn100Config.imu_filter_window`), so only part of it, aliased to low frequency, reaches the
  firmware (`vibration_report`);
- each ESC's ATtiny13A clock: 9.6 MHz x (1 + e), e uniform within the tolerance, which changes
  its PWM period and how it times the command pulse (firmware_model/esc_attiny13a.py's
  `f_cpu_hz`; tools/flight.py rounds it to whole hertz).

Normal draws are clipped at 3 sigma (a part beyond that is rejected at incoming inspection, and
no factor can reach 0). The order of the draws is fixed (`draw`): a build depends on the spec and
the generator only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Final

import numpy as np

from plant.errors import ParameterError

__all__ = ["ImperfectionSpec", "Imperfections", "IDEAL", "IDEAL_SPEC", "SPEC_SCHEMA",
           "build_rng", "draw", "Vn100Errors", "vibration_report", "IMPERFECTION_STREAM",
           "ESC_F_CPU_HZ"]

# The imperfection draws come from their own stream of the flight's seed, so a flight's noise
# (sensor, faults, OpenLog) is the same with or without them, and `--ideal` flies the bytes an
# ideal vehicle always flew.
IMPERFECTION_STREAM: Final = 15
ESC_F_CPU_HZ: Final = 9_600_000  # the ATtiny13A's nominal internal RC (WIRE_FORMATS s5)
_CLIP_SIGMA: Final = 3.0

# key -> (unit, low, high): the [imperfections] schema, in the TOML's order. Ranges are
# plausibility bounds wide enough for other micro quads and narrow enough to catch unit slips.
SPEC_SCHEMA: Final[dict[str, tuple[str, float, float]]] = {
    "k_t_spread": ("1", 0.0, 0.2),
    "k_q_spread": ("1", 0.0, 0.2),
    "k_m_spread": ("1", 0.0, 0.2),
    "t_m_spread": ("1", 0.0, 0.3),
    "cg_offset": ("m", 0.0, 0.01),
    "imu_misalignment": ("deg", 0.0, 10.0),
    "imu_gyro_bias": ("rad/s", 0.0, 0.1),
    "imu_accel_bias": ("m/s^2", 0.0, 1.0),
    "imu_gyro_scale": ("1", 0.0, 0.1),
    "imu_accel_scale": ("1", 0.0, 0.1),
    "rotor_imbalance": ("g mm", 0.0, 10.0),
    "blade_pass_ripple": ("1", 0.0, 0.5),
    "rotor_hub_height": ("m", 0.0, 0.1),
    "frame_first_mode": ("Hz", 10.0, 1e5),
    "esc_clock_tolerance": ("1", 0.0, 0.2),
    "rotor_radius": ("m", 0.0, 0.5),
    "rotor_height": ("m", 0.0, 0.5),
}


@dataclass(frozen=True)
class ImperfectionSpec:
    """The spreads of a batch of KayLion parts (the [imperfections] section; units in
    SPEC_SCHEMA): 1-sigma fractions of k_T, k_Q, K_m, T_m per motor; 1-sigma CG offset per
    horizontal axis (m); 1-sigma VN-100 misalignment per axis (deg), gyro and accel bias (rad/s,
    m/s^2) and scale-factor error (fraction); the RMS rotor imbalance (g mm) and the 2/rev thrust
    ripple (fraction of thrust) with the hub height above the CG (m) and the frame's first mode
    (Hz); the ESC clock tolerance (fraction, uniform); the rotor radius and the rotor plane's
    height above the floor when landed (m) for ground effect (radius 0: none)."""

    k_t_spread: float = 0.0
    k_q_spread: float = 0.0
    k_m_spread: float = 0.0
    t_m_spread: float = 0.0
    cg_offset: float = 0.0
    imu_misalignment: float = 0.0
    imu_gyro_bias: float = 0.0
    imu_accel_bias: float = 0.0
    imu_gyro_scale: float = 0.0
    imu_accel_scale: float = 0.0
    rotor_imbalance: float = 0.0
    blade_pass_ripple: float = 0.0
    rotor_hub_height: float = 0.0
    frame_first_mode: float = 971.92
    esc_clock_tolerance: float = 0.0
    rotor_radius: float = 0.0
    rotor_height: float = 0.0

    def with_overrides(self, source: str, overrides: dict[str, float]) -> ImperfectionSpec:
        """A copy with some values replaced, each checked against SPEC_SCHEMA (errors name
        `source` and `imperfections.KEY`)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for key, value in overrides.items():
            values[key] = check_value(source, f"imperfections.{key}", key, value)
        return ImperfectionSpec(**values)

    @property
    def is_ideal(self) -> bool:
        """True when nothing is drawn off nominal and there is no ground effect."""
        return all(getattr(self, k) == 0.0 for k in SPEC_SCHEMA if k != "frame_first_mode")


IDEAL_SPEC: Final = ImperfectionSpec()


def check_value(source: str, where: str, key: str, value: object) -> float:
    """`value` as a float for [imperfections] `key`, or a ParameterError naming `source` and
    `where` (the key as the file spells it)."""
    spec = SPEC_SCHEMA.get(key)
    if spec is None:
        raise ParameterError(f"{source}: {where}: unknown key (known: {', '.join(SPEC_SCHEMA)})")
    unit, low, high = spec
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{source}: {where}: expected a number, got {value!r}")
    if not math.isfinite(value) or not low <= value <= high:
        raise ParameterError(f"{source}: {where}: {value!r} {unit} is out of range "
                             f"[{low:g}, {high:g}]")
    return float(value)


Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True)
class Imperfections:
    """One vehicle's build: what `draw` took from an ImperfectionSpec.

    Factors multiply the chapter's constants per motor (1..4); `cg_offset_m` is (x, y) of the
    CG from the rotor centre in body axes; `imu_mount_rad` the sensor's roll, pitch, yaw in the
    body; the IMU errors are per sensor axis (scale as factors); `imbalance_kg_m` and
    `imbalance_phase_rad` each rotor's imbalance and its angle on the rotor at the rotor's zero
    angle, `ripple_phase_rad` the 2/rev ripple's; `esc_clock` each ESC's clock factor."""

    k_t: Vec4 = (1.0, 1.0, 1.0, 1.0)
    k_q: Vec4 = (1.0, 1.0, 1.0, 1.0)
    k_m: Vec4 = (1.0, 1.0, 1.0, 1.0)
    t_m: Vec4 = (1.0, 1.0, 1.0, 1.0)
    cg_offset_m: tuple[float, float] = (0.0, 0.0)
    imu_mount_rad: Vec3 = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: Vec3 = (0.0, 0.0, 0.0)
    accel_bias_m_s2: Vec3 = (0.0, 0.0, 0.0)
    gyro_scale: Vec3 = (1.0, 1.0, 1.0)
    accel_scale: Vec3 = (1.0, 1.0, 1.0)
    imbalance_kg_m: Vec4 = (0.0, 0.0, 0.0, 0.0)
    imbalance_phase_rad: Vec4 = (0.0, 0.0, 0.0, 0.0)
    ripple_phase_rad: Vec4 = (0.0, 0.0, 0.0, 0.0)
    blade_pass_ripple: float = 0.0
    rotor_hub_height_m: float = 0.0
    frame_first_mode_hz: float = 971.92
    esc_clock: Vec4 = (1.0, 1.0, 1.0, 1.0)
    rotor_radius_m: float = 0.0
    rotor_height_m: float = 0.0

    @property
    def is_ideal(self) -> bool:
        return self == IDEAL

    @property
    def motors_uniform(self) -> bool:
        """All four motors and props alike (the chapter's)."""
        return all(v == (1.0, 1.0, 1.0, 1.0) for v in (self.k_t, self.k_q, self.k_m, self.t_m))

    @property
    def imu_ideal(self) -> bool:
        """The VN-100 square to the frame, no bias or scale error, no vibration."""
        return (self.imu_mount_rad == (0.0, 0.0, 0.0) and self.gyro_bias_rad_s == (0.0, 0.0, 0.0)
                and self.accel_bias_m_s2 == (0.0, 0.0, 0.0)
                and self.gyro_scale == (1.0, 1.0, 1.0) and self.accel_scale == (1.0, 1.0, 1.0)
                and not self.vibrates)

    @property
    def vibrates(self) -> bool:
        return any(u > 0.0 for u in self.imbalance_kg_m) or self.blade_pass_ripple > 0.0

    def esc_f_cpu_hz(self, index: int) -> int:
        """ESC `index` (0..3)'s clock in whole hertz (the firmware model's integer F_CPU)."""
        return int(round(ESC_F_CPU_HZ * self.esc_clock[index]))

    def summary(self) -> dict[str, object]:
        """The build as plain numbers (budget.json "vehicle")."""
        return {
            "k_t_factor": list(self.k_t), "k_q_factor": list(self.k_q),
            "k_m_factor": list(self.k_m), "t_m_factor": list(self.t_m),
            "cg_offset_mm": [1e3 * v for v in self.cg_offset_m],
            "imu_mount_deg": [math.degrees(v) for v in self.imu_mount_rad],
            "gyro_bias_rad_s": list(self.gyro_bias_rad_s),
            "accel_bias_m_s2": list(self.accel_bias_m_s2),
            "gyro_scale": list(self.gyro_scale), "accel_scale": list(self.accel_scale),
            "rotor_imbalance_g_mm": [1e6 * v for v in self.imbalance_kg_m],
            "blade_pass_ripple": self.blade_pass_ripple,
            "esc_f_cpu_hz": [self.esc_f_cpu_hz(i) for i in range(4)],
            "ground_effect": self.rotor_radius_m > 0.0,
        }


IDEAL: Final = Imperfections()


def build_rng(seed: int) -> np.random.Generator:
    """The generator a flight of `seed` draws its vehicle from (IMPERFECTION_STREAM)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(IMPERFECTION_STREAM,)))


def _clipped(rng: np.random.Generator, n: int) -> list[float]:
    z = rng.standard_normal(n)
    return [float(v) for v in np.clip(z, -_CLIP_SIGMA, _CLIP_SIGMA)]


def _factors(z: list[float], sigma: float) -> Vec4:
    return (1.0 + sigma * z[0], 1.0 + sigma * z[1], 1.0 + sigma * z[2], 1.0 + sigma * z[3])


def draw(spec: ImperfectionSpec, rng: np.random.Generator) -> Imperfections:
    """One build from `spec`, drawing from `rng` in this order: 16 clipped normals for the motor
    factors (k_T x4, k_Q x4, K_m x4, T_m x4), 2 for the CG, 3 misalignment, 3 gyro bias,
    3 accel bias, 3 gyro scale, 3 accel scale, 8 normals for the rotors' imbalance vectors
    (x, y per rotor: a Rayleigh magnitude with the spec's RMS, and its angle), 4 uniform
    ripple phases, 4 uniform ESC clock errors. Every draw is made whatever the spreads, so a
    spread of 0 leaves the other draws where they were."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("draw: rng must be a numpy.random.Generator")
    motors = _clipped(rng, 16)
    cg = _clipped(rng, 2)
    imu = _clipped(rng, 15)
    imb = rng.standard_normal(8).tolist()
    ripple_phase = rng.uniform(0.0, 2.0 * math.pi, 4).tolist()
    clock = rng.uniform(-1.0, 1.0, 4).tolist()
    s = spec
    mis = math.radians(s.imu_misalignment)
    u_rms = s.rotor_imbalance * 1e-6  # g mm -> kg m
    imbalance = []
    phases = []
    for i in range(4):
        x, y = imb[2 * i], imb[2 * i + 1]
        # (x, y) / sqrt(2): each rotor's imbalance has RMS u_rms over the batch
        imbalance.append(u_rms * math.hypot(x, y) / math.sqrt(2.0))
        phases.append(math.atan2(y, x))
    return Imperfections(
        k_t=_factors(motors[0:4], s.k_t_spread),
        k_q=_factors(motors[4:8], s.k_q_spread),
        k_m=_factors(motors[8:12], s.k_m_spread),
        t_m=_factors(motors[12:16], s.t_m_spread),
        cg_offset_m=(s.cg_offset * cg[0], s.cg_offset * cg[1]),
        imu_mount_rad=(mis * imu[0], mis * imu[1], mis * imu[2]),
        gyro_bias_rad_s=(s.imu_gyro_bias * imu[3], s.imu_gyro_bias * imu[4],
                         s.imu_gyro_bias * imu[5]),
        accel_bias_m_s2=(s.imu_accel_bias * imu[6], s.imu_accel_bias * imu[7],
                         s.imu_accel_bias * imu[8]),
        gyro_scale=(1.0 + s.imu_gyro_scale * imu[9], 1.0 + s.imu_gyro_scale * imu[10],
                    1.0 + s.imu_gyro_scale * imu[11]),
        accel_scale=(1.0 + s.imu_accel_scale * imu[12], 1.0 + s.imu_accel_scale * imu[13],
                     1.0 + s.imu_accel_scale * imu[14]),
        imbalance_kg_m=(imbalance[0], imbalance[1], imbalance[2], imbalance[3]),
        imbalance_phase_rad=(phases[0], phases[1], phases[2], phases[3]),
        ripple_phase_rad=(ripple_phase[0], ripple_phase[1], ripple_phase[2], ripple_phase[3]),
        blade_pass_ripple=s.blade_pass_ripple,
        rotor_hub_height_m=s.rotor_hub_height,
        frame_first_mode_hz=s.frame_first_mode,
        esc_clock=(1.0 + s.esc_clock_tolerance * clock[0], 1.0 + s.esc_clock_tolerance * clock[1],
                   1.0 + s.esc_clock_tolerance * clock[2], 1.0 + s.esc_clock_tolerance * clock[3]),
        rotor_radius_m=s.rotor_radius,
        rotor_height_m=s.rotor_height,
    )


def ground_effect_factor(radius_m: float, height_m: float) -> float:
    """T / T_inf at a rotor plane `height_m` above the floor (Cheeseman and Bennett 1955);
    the formula's pole at height R/4 is kept away by evaluating no lower than R/2 (4/3 there,
    about what multirotor measurements show right at the floor)."""
    if radius_m <= 0.0:
        return 1.0
    h = height_m if height_m > 0.5 * radius_m else 0.5 * radius_m
    k = radius_m / (4.0 * h)
    return 1.0 / (1.0 - k * k)


# --- what the VN-100 sees: the sensor model's share of the build ----------------------------


def frame_amplification(f_hz: float, mode_hz: float) -> float:
    """The frame's quasi-static amplification of a force at `f_hz` below its first mode
    (undamped single mode: 1 / |1 - (f / f_n)^2|, capped at 10 near resonance)."""
    r = f_hz / mode_hz
    d = abs(1.0 - r * r)
    return 10.0 if d < 0.1 else 1.0 / d


@dataclass(frozen=True)
class Vn100Errors:
    """The VN-100's share of a build, with the vehicle constants the vibration needs.

    `mount` is R_body<-sensor (row-major 3x3) and `mount_q` its quaternion (w, x, y, z);
    per rotor: `rotor_xy` its hub position (m, body x, y), `spin` +1 or -1, `imbalance_kg_m`,
    `imbalance_phase_rad`, `ripple_phase_rad`, and the vehicle's mass, inertia, k_T and hub
    height for the forces and moments."""

    mount: tuple[float, ...]
    mount_q: Vec4
    gyro_bias: Vec3
    accel_bias: Vec3
    gyro_scale: Vec3
    accel_scale: Vec3
    imbalance_kg_m: Vec4
    imbalance_phase_rad: Vec4
    ripple_phase_rad: Vec4
    blade_pass_ripple: float
    k_t: Vec4
    hub_height_m: float
    frame_mode_hz: float
    mass_kg: float
    inertia_kg_m2: Vec3
    rotor_xy: tuple[tuple[float, float], ...]
    spin: Vec4
    gravity_m_s2: float

    @property
    def vibrates(self) -> bool:
        return any(u > 0.0 for u in self.imbalance_kg_m) or self.blade_pass_ripple > 0.0


def _rotation(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy,
            cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy,
            -sp, sr * cp, cr * cp)


def vn100_errors(build: Imperfections, params: object) -> Vn100Errors | None:
    """The sensor model's errors of `build` on the vehicle `params` (plant.params
    VehicleParams), or None when the VN-100 sees the ideal vehicle."""
    if build.imu_ideal:
        return None
    from plant.dynamics import quaternion_from_euler
    from plant.params import VehicleParams

    assert isinstance(params, VehicleParams)
    rb = params.rigid_body
    a = math.sqrt(2.0) / 2.0 * rb.arm_length_m
    roll, pitch, yaw = build.imu_mount_rad
    k_t = params.rotor.k_t
    return Vn100Errors(
        mount=_rotation(roll, pitch, yaw),
        mount_q=quaternion_from_euler(roll, pitch, yaw),
        gyro_bias=build.gyro_bias_rad_s, accel_bias=build.accel_bias_m_s2,
        gyro_scale=build.gyro_scale, accel_scale=build.accel_scale,
        imbalance_kg_m=build.imbalance_kg_m, imbalance_phase_rad=build.imbalance_phase_rad,
        ripple_phase_rad=build.ripple_phase_rad, blade_pass_ripple=build.blade_pass_ripple,
        k_t=(k_t * build.k_t[0], k_t * build.k_t[1], k_t * build.k_t[2], k_t * build.k_t[3]),
        hub_height_m=build.rotor_hub_height_m, frame_mode_hz=build.frame_first_mode_hz,
        mass_kg=rb.mass_kg, inertia_kg_m2=(rb.jxx_kg_m2, rb.jyy_kg_m2, rb.jzz_kg_m2),
        # plant.dynamics: 1 front-right, 2 front-left, 3 rear-left, 4 rear-right
        rotor_xy=((a, a), (a, -a), (-a, -a), (-a, a)),
        # rotors 1, 3 one way and 2, 4 the other (which way is immaterial to the vibration)
        spin=(1.0, -1.0, 1.0, -1.0),
        gravity_m_s2=params.environment.gravity_m_s2,
    )


def window_gain(f_hz: float, window_s: float) -> float:
    """|mean of a sinusoid at `f_hz` over a `window_s` boxcar|: |sinc(pi f T)|."""
    x = math.pi * f_hz * window_s
    return 1.0 if x == 0.0 else abs(math.sin(x) / x)


def alias_hz(f_hz: float, sample_hz: float) -> float:
    """The frequency a sinusoid at `f_hz` shows at when sampled at `sample_hz`."""
    r = math.fmod(f_hz, sample_hz)
    return min(r, sample_hz - r)


def vibration_report(errors: Vn100Errors | None, omega_rad_s: float, window_s: float,
                     sample_hz: float) -> dict[str, float]:
    """At rotor speed `omega_rad_s` (all four): the largest rotor's raw vibration at the
    VN-100 (accel in-plane at 1/rev and axial at 2/rev, m/s^2; gyro, rad/s), the fraction the
    VN-100's `window_s` average passes at 1/rev and 2/rev, and where they alias to in its
    output at `sample_hz`."""
    f1 = omega_rad_s / (2.0 * math.pi)
    out = {"rotor_hz": f1, "blade_pass_hz": 2.0 * f1,
           "pass_1rev": window_gain(f1, window_s), "pass_2rev": window_gain(2.0 * f1, window_s),
           "alias_1rev_hz": alias_hz(f1, sample_hz), "alias_2rev_hz": alias_hz(2.0 * f1, sample_hz),
           "accel_1rev_m_s2": 0.0, "accel_2rev_m_s2": 0.0, "gyro_1rev_rad_s": 0.0}
    if errors is None:
        return out
    amp1 = frame_amplification(f1, errors.frame_mode_hz)
    amp2 = frame_amplification(2.0 * f1, errors.frame_mode_hz)
    u = max(errors.imbalance_kg_m)
    force = u * omega_rad_s * omega_rad_s * amp1
    jxx, _, jzz = errors.inertia_kg_m2
    arm = math.hypot(*errors.rotor_xy[0])
    out["accel_1rev_m_s2"] = force / errors.mass_kg
    out["gyro_1rev_rad_s"] = force / omega_rad_s * max(arm / jzz, errors.hub_height_m / jxx)
    out["accel_2rev_m_s2"] = (errors.blade_pass_ripple * max(errors.k_t) * omega_rad_s
                              * omega_rad_s * amp2 / errors.mass_kg)
    return out
