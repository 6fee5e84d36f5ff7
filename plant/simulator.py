"""The stepping plant: rigid body + four motors + battery, fixed-step RK4, with ground and wind.

Continuous model (one 18-float state, integrated together so the battery-motor coupling is
exact): chapter eqs 11.1-11.16 on a unit quaternion (plant/dynamics.py, fast path), rotors by eq
11.17 (plant/motor.py), the loaded cell (plant/battery.py) and their coupling (plant/power.py).

Stepping: classic RK4 at a fixed step (default 1 ms = 1 kHz, DESIGN "Time"); duties, motor
health and wind are held over a step; the quaternion is renormalised after each step. Runs are
deterministic: no randomness, no wall clock. Time is an integer count of nanoseconds.

Additions to the chapter (the simulator's, not the reference `derivatives()`'s):
- Wind: an external force in NED axes (N) and optionally a moment in body axes (N m).
- Ground (NED, so up is -z; ground plane z = 0): the vehicle starts at rest on it ("landed":
  position, attitude and velocities frozen, rotors and battery still run). It lifts off when the
  NED vertical force (weight + thrust rotated to NED + wind) points up. In flight, crossing z = 0
  downward is an inelastic touchdown: z is clamped to 0, velocities and rates are zeroed and the
  vehicle is landed again; so it never sinks and never bounces.
- An ideal supply (`fixed_supply_v`) can replace the cell for bench-like runs and tests.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from plant.battery import open_circuit_voltage_v
from plant.dynamics import euler_from_quaternion, quaternion_from_euler
from plant.errors import StateError
from plant.fastpath import make_fast_plant_derivative
from plant.params import VehicleParams
from plant.power import make_supply_solver

# The truth.csv columns, in order: time s, NED position m, body velocity m/s, Euler angles rad,
# body rates rad/s, rotor speeds rad/s, battery terminal voltage V, current A, state of charge.
TRUTH_COLUMNS: tuple[str, ...] = (
    "t", "x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r",
    "omega1", "omega2", "omega3", "omega4", "vbat", "ibat", "soc",
)  # fmt: skip

DEFAULT_DT_S = 1e-3


@dataclass(frozen=True)
class PlantState:
    """Truth at time_ns (ns since power-on): SI units, body axes NED (x fwd, y right, z down)."""

    time_ns: int
    position_m: tuple[float, float, float]
    velocity_body_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    rates_rad_s: tuple[float, float, float]
    omega_rad_s: tuple[float, float, float, float]
    vbat_v: float
    ibat_a: float
    soc: float
    specific_force_m_s2: tuple[float, float, float]
    landed: bool
    battery_empty: bool

    @property
    def t_s(self) -> float:
        """Time in seconds."""
        return self.time_ns * 1e-9


def _finite_tuple(name: str, value: Sequence[float], size: int) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise StateError(f"{name}: expected {size} numbers, got {value!r}") from err
    if len(out) != size or not all(math.isfinite(v) for v in out):
        raise StateError(f"{name}: expected {size} finite numbers, got {value!r}")
    return out


class Plant:
    """The KayLion plant, stepped at a fixed dt.

    Plant(params, dt_s=1e-3, ground=True, x0=None, omega0=None, soc0=1.0, fixed_supply_v=None):
    x0 is the 12-float Euler state of `plant.dynamics.derivatives` (default: at rest on the
    ground, level, yaw 0); omega0 the rotor speeds (rad/s, default 0); soc0 the initial state of
    charge; fixed_supply_v replaces the cell by an ideal source of that voltage (SoC then holds).
    """

    def __init__(
        self,
        params: VehicleParams,
        dt_s: float = DEFAULT_DT_S,
        *,
        ground: bool = True,
        x0: Sequence[float] | None = None,
        omega0: Sequence[float] | None = None,
        soc0: float = 1.0,
        fixed_supply_v: float | None = None,
        spin: str = "eq_11_13",
    ) -> None:
        dt_ns = round(dt_s * 1e9)
        if not (math.isfinite(dt_s) and dt_ns > 0 and abs(dt_ns - dt_s * 1e9) < 1e-3):
            raise StateError(f"dt_s: must be a positive whole number of nanoseconds, got {dt_s!r}")
        if not (0.0 <= soc0 <= 1.0):
            raise StateError(f"soc0: must be in 0..1, got {soc0!r}")
        if fixed_supply_v is not None and not (0.0 <= fixed_supply_v <= 10.0):
            raise StateError(f"fixed_supply_v: must be in 0..10 V, got {fixed_supply_v!r}")
        self.params = params
        self.dt_s = dt_ns * 1e-9
        self.dt_ns = dt_ns
        self.ground = ground
        self.fixed_supply_v = fixed_supply_v
        xs = _finite_tuple("x0", x0, 12) if x0 is not None else (0.0,) * 12
        ws = _finite_tuple("omega0", omega0, 4) if omega0 is not None else (0.0,) * 4
        if any(w < 0.0 for w in ws):
            raise StateError(f"omega0: rotor speeds must be >= 0, got {ws}")
        if ground and xs[2] > 0.0:
            raise StateError(f"x0: z = {xs[2]} m is below the ground (NED, up is -z)")
        qw, qx, qy, qz = quaternion_from_euler(xs[6], xs[7], xs[8])
        self._s = [*xs[0:6], qw, qx, qy, qz, *xs[9:12], *ws, float(soc0)]
        self._steps = 0
        self._health = [1.0, 1.0, 1.0, 1.0]
        self._duties = (0.0, 0.0, 0.0, 0.0)
        self._wind_f = (0.0, 0.0, 0.0)
        self._wind_m = (0.0, 0.0, 0.0)
        self._landed = False
        if ground and xs[2] == 0.0:
            self._landed = True
            self._s[3:6] = [0.0, 0.0, 0.0]
            self._s[10:13] = [0.0, 0.0, 0.0]
        self._out_cache: tuple[float, float] | None = None
        self.spin = spin
        self._f = make_fast_plant_derivative(params, fixed_supply_v, spin)
        self._supply = make_supply_solver(params)

    # --- inputs ---

    def set_motor_health(self, index: int, factor: float) -> None:
        """Scale motor `index` (0..3)'s drive by `factor` (1 healthy, 0 failed; 0..1)."""
        if not (isinstance(index, int) and 0 <= index < 4):
            raise StateError(f"motor index: must be 0..3, got {index!r}")
        if not (0.0 <= factor <= 1.0):
            raise StateError(f"motor health: must be in 0..1, got {factor!r}")
        self._health[index] = float(factor)
        self._out_cache = None

    @property
    def motor_health(self) -> tuple[float, float, float, float]:
        """Per-motor health factors (0..1)."""
        return tuple(self._health)  # type: ignore[return-value]

    # --- stepping ---

    def step(
        self,
        duties: Sequence[float],
        wind_force_n: Sequence[float] = (0.0, 0.0, 0.0),
        wind_moment_nm: Sequence[float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Advance one dt with MOSFET duties (4, 0..1), NED wind force (N), body wind moment (N m)."""
        if len(duties) != 4:
            raise StateError(f"duties: expected 4 values, got {len(duties)}")
        d1, d2, d3, d4 = duties
        if not (0.0 <= d1 <= 1.0 and 0.0 <= d2 <= 1.0 and 0.0 <= d3 <= 1.0 and 0.0 <= d4 <= 1.0):
            raise StateError(f"duties: each must be in 0..1, got {tuple(duties)}")
        wf = tuple(wind_force_n)
        wm = tuple(wind_moment_nm)
        if len(wf) != 3 or len(wm) != 3:
            raise StateError("wind: force and moment need 3 components each")
        if not math.isfinite(wf[0] + wf[1] + wf[2] + wm[0] + wm[1] + wm[2]):
            raise StateError(f"wind: must be finite, got {wf}, {wm}")
        h = self._health
        inputs = (float(d1), float(d2), float(d3), float(d4),
                  h[0] * d1, h[1] * d2, h[2] * d3, h[3] * d4,
                  float(wf[0]), float(wf[1]), float(wf[2]),
                  float(wm[0]), float(wm[1]), float(wm[2]), self._landed)  # fmt: skip
        self._duties = inputs[0:4]
        self._wind_f = inputs[8:11]
        self._wind_m = inputs[11:14]
        s = self._s
        dt = self.dt_s
        half = 0.5 * dt
        f = self._f
        k1 = f(s, inputs)
        k2 = f([a + half * b for a, b in zip(s, k1, strict=True)], inputs)
        k3 = f([a + half * b for a, b in zip(s, k2, strict=True)], inputs)
        k4 = f([a + dt * b for a, b in zip(s, k3, strict=True)], inputs)
        sixth = dt / 6.0
        s = [
            a + sixth * (b1 + 2.0 * (b2 + b3) + b4)
            for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4, strict=True)
        ]
        qw, qx, qy, qz = s[6:10]
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        s[6:10] = [qw * n, qx * n, qy * n, qz * n]
        for k in (13, 14, 15, 16):
            if s[k] < 0.0:
                s[k] = 0.0  # the first-order law decays to 0, RK4 must not overshoot it
        if s[17] < 0.0:
            s[17] = 0.0
        self._s = s
        self._steps += 1
        self._out_cache = None
        if self.ground:
            self._ground_contact()

    def _ground_contact(self) -> None:
        s = self._s
        qw, qx, qy, qz = s[6:10]
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if self._landed:
            k_t = self.params.rotor.k_t
            thrust = k_t * (s[13] ** 2 + s[14] ** 2 + s[15] ** 2 + s[16] ** 2)
            down_n = (
                self.params.rigid_body.mass_kg * self.params.environment.gravity_m_s2
                - r22 * thrust
                + self._wind_f[2]
            )
            if down_n < 0.0:
                self._landed = False
            return
        if s[2] >= 0.0:
            w_down = r20 * s[3] + r21 * s[4] + r22 * s[5]
            s[2] = 0.0
            if w_down >= 0.0:
                self._landed = True
                s[3:6] = [0.0, 0.0, 0.0]
                s[10:13] = [0.0, 0.0, 0.0]

    # --- outputs ---

    def _outputs(self) -> tuple[float, float]:
        if self._out_cache is None:
            h = self._health
            d = self._duties
            drives = (h[0] * d[0], h[1] * d[1], h[2] * d[2], h[3] * d[3])
            self._out_cache = self._supply_now(d, drives)
        return self._out_cache

    def _supply_now(self, duties, drives) -> tuple[float, float]:
        s = self._s
        omegas = s[13:17]
        if self.fixed_supply_v is not None:
            return self._supply(self.fixed_supply_v, 0.0, omegas, duties, drives)[:2]
        if s[17] <= 0.0:
            return (0.0, 0.0)
        ba = self.params.battery
        ocv = open_circuit_voltage_v(s[17], ba.ocv_soc, ba.ocv_v)
        return self._supply(ocv, ba.internal_resistance_ohm, omegas, duties, drives)[:2]

    @property
    def time_ns(self) -> int:
        """Time since power-on in integer ns."""
        return self._steps * self.dt_ns

    @property
    def t_s(self) -> float:
        """Time since power-on in s."""
        return self._steps * self.dt_ns * 1e-9

    @property
    def battery_voltage(self) -> float:
        """Loaded battery terminal voltage (V) with the duties last applied."""
        return self._outputs()[0]

    @property
    def landed(self) -> bool:
        """True while the vehicle rests on the ground."""
        return self._landed

    def specific_force_body(self) -> tuple[float, float, float]:
        """What an ideal accelerometer reads (m/s^2, body NED axes): (F - F_g) / m."""
        s = self._s
        qw, qx, qy, qz = s[6:10]
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        g = self.params.environment.gravity_m_s2
        if self._landed:
            # the ground's reaction cancels everything else: only -g remains
            return (-g * r20, -g * r21, -g * r22)
        inv_m = 1.0 / self.params.rigid_body.mass_kg
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        fx, fy, fz = self._wind_f
        thrust = self.params.rotor.k_t * (s[13] ** 2 + s[14] ** 2 + s[15] ** 2 + s[16] ** 2)
        return (
            (r00 * fx + r10 * fy + r20 * fz) * inv_m,
            (r01 * fx + r11 * fy + r21 * fz) * inv_m,
            (r02 * fx + r12 * fy + r22 * fz - thrust) * inv_m,
        )

    @property
    def state(self) -> PlantState:
        """A frozen snapshot of the truth now."""
        s = self._s
        v, i = self._outputs()
        return PlantState(
            time_ns=self.time_ns,
            position_m=(s[0], s[1], s[2]),
            velocity_body_m_s=(s[3], s[4], s[5]),
            euler_rad=euler_from_quaternion(s[6], s[7], s[8], s[9]),
            quaternion_wxyz=(s[6], s[7], s[8], s[9]),
            rates_rad_s=(s[10], s[11], s[12]),
            omega_rad_s=(s[13], s[14], s[15], s[16]),
            vbat_v=v,
            ibat_a=i,
            soc=s[17],
            specific_force_m_s2=self.specific_force_body(),
            landed=self._landed,
            battery_empty=v < self.params.battery.cutoff_v,
        )

    def truth_row(self) -> tuple[float, ...]:
        """The truth now, in TRUTH_COLUMNS order."""
        s = self._s
        v, i = self._outputs()
        phi, theta, psi = euler_from_quaternion(s[6], s[7], s[8], s[9])
        return (self.t_s, s[0], s[1], s[2], s[3], s[4], s[5], phi, theta, psi,
                s[10], s[11], s[12], s[13], s[14], s[15], s[16], v, i, s[17])  # fmt: skip
