"""The stepping plant: rigid body + four motors + battery, fixed-step RK4, with ground and wind.

Continuous model (one 18-float state, integrated together so the battery-motor coupling is
exact): chapter eqs 11.1-11.16 on a unit quaternion, rotors by eq 11.17, the loaded cell and
their coupling, all in plant/derivative.py (with plant/power.py for the supply's rare regimes).

Stepping: classic RK4 at a fixed step (default 1 ms = 1 kHz, DESIGN "Time"); duties, motor
health and wind are held over a step; the quaternion is renormalised after each step. Runs are
deterministic: no randomness, no wall clock. Time is an integer count of nanoseconds. The step
is written out on scalars, stage by stage, with plant/derivative.py's rates (no list per stage);
tests hold it bit for bit to a list-based RK4 on the public derivative. The module is
meant to be compiled with mypyc, which then checks its annotations at run time.

Additions to the chapter (the simulator's, not the reference `derivatives()`'s):
- Wind: an external force in NED axes (N) and optionally a moment in body axes (N m).
- Ground (NED, so up is -z; ground plane z = 0): the vehicle starts at rest on it ("landed":
  position, attitude and velocities frozen, rotors and battery still run). It lifts off when the
  NED vertical force (weight + thrust rotated to NED + wind) points up. In flight, crossing z = 0
  downward is an inelastic touchdown: z is clamped to 0, velocities and rates are zeroed and the
  vehicle is landed again; so it never sinks and never bounces.
- An ideal supply (`fixed_supply_v`) can replace the cell for bench-like runs and tests.
- A drawn vehicle (`build`, plant/imperfections.py): each motor's own k_T, k_Q, K_m, T_m, a CG
  offset, and ground effect near the floor (plant/derivative.py). The rotors' angles are
  integrated too (`PlantState.rotor_phase_rad`: where each rotor's imbalance points, for the
  sensor's vibration).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Final

from plant.derivative import PlantDerivative, StepInputs
from plant.dynamics import euler_from_quaternion, quaternion_from_euler
from plant.errors import StateError
from plant.imperfections import IDEAL, Imperfections
from plant.params import VehicleParams

# The truth.csv columns, in order: time s, NED position m, body velocity m/s, Euler angles rad,
# body rates rad/s, rotor speeds rad/s, battery terminal voltage V, current A, state of charge.
TRUTH_COLUMNS: Final[tuple[str, ...]] = (
    "t", "x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r",
    "omega1", "omega2", "omega3", "omega4", "vbat", "ibat", "soc",
)  # fmt: skip

DEFAULT_DT_S: Final = 1e-3
_TWO_PI: Final = 2.0 * math.pi


@dataclass(init=False)  # its own __init__: compiled, 1/20 the cost of a frozen one; a value by convention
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
    rotor_phase_rad: tuple[float, float, float, float]

    def __init__(self, time_ns: int, position_m: tuple[float, float, float],
                 velocity_body_m_s: tuple[float, float, float],
                 euler_rad: tuple[float, float, float],
                 quaternion_wxyz: tuple[float, float, float, float],
                 rates_rad_s: tuple[float, float, float],
                 omega_rad_s: tuple[float, float, float, float], vbat_v: float, ibat_a: float,
                 soc: float, specific_force_m_s2: tuple[float, float, float], landed: bool,
                 battery_empty: bool,
                 rotor_phase_rad: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
                 ) -> None:
        self.time_ns = time_ns
        self.position_m = position_m
        self.velocity_body_m_s = velocity_body_m_s
        self.euler_rad = euler_rad
        self.quaternion_wxyz = quaternion_wxyz
        self.rates_rad_s = rates_rad_s
        self.omega_rad_s = omega_rad_s
        self.vbat_v = vbat_v
        self.ibat_a = ibat_a
        self.soc = soc
        self.specific_force_m_s2 = specific_force_m_s2
        self.landed = landed
        self.battery_empty = battery_empty
        self.rotor_phase_rad = rotor_phase_rad  # each rotor's angle, rad in [0, 2 pi)

    @property
    def t_s(self) -> float:
        """Time in seconds."""
        return self.time_ns * 1e-9

    def __reduce__(self) -> tuple[type[PlantState], tuple[object, ...]]:
        # pickle and copy rebuild through __init__: compiled by mypyc, a frozen dataclass
        # cannot be restored attribute by attribute
        return (PlantState, tuple(getattr(self, f.name) for f in fields(self)))


def _wrap(angle: float) -> float:
    """`angle` (rad, >= 0) in [0, 2 pi): a rotor turns a few times per step at most (a loop
    of subtractions; compiled, math.fmod is a generic call)."""
    if angle >= 16.0 * _TWO_PI:  # more than 16 turns in a step (a huge step): divide
        angle = math.fmod(angle, _TWO_PI)
    while angle >= _TWO_PI:
        angle -= _TWO_PI
    return angle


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
    charge; fixed_supply_v replaces the cell by an ideal source of that voltage (SoC then holds);
    build is the drawn vehicle (plant/imperfections.py: its motors, CG offset and ground effect;
    None, the chapter's ideal vehicle).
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
        build: Imperfections | None = None,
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
        self._s: list[float] = [*xs[0:6], qw, qx, qy, qz, *xs[9:12], *ws, float(soc0)]
        self._steps = 0
        self._health: list[float] = [1.0, 1.0, 1.0, 1.0]
        self._duties: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._wind_f: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._landed = False
        if ground and xs[2] == 0.0:
            self._landed = True
            self._s[3:6] = [0.0, 0.0, 0.0]
            self._s[10:13] = [0.0, 0.0, 0.0]
        # outputs computed from the state at most once per step (the truth row and the
        # snapshot share them); step() and set_motor_health() clear them
        self._out_cache: tuple[float, float] | None = None
        self._euler_cache: tuple[float, float, float] | None = None
        self._state_cache: PlantState | None = None
        self.spin = spin
        self.build = build if build is not None else IDEAL
        self._model = PlantDerivative(params, fixed_supply_v, spin, self.build)
        # the thrust as k_T times the sum of squares, unless the build's motors differ or the
        # floor lifts them (then the model's per-rotor sum)
        self._plain_thrust = self.build.motors_uniform and self.build.rotor_radius_m <= 0.0
        self._phase: list[float] = [0.0, 0.0, 0.0, 0.0]
        # the constants the ground contact and the outputs need, read once
        self._k_t = params.rotor.k_t
        self._g = params.environment.gravity_m_s2
        self._inv_m = 1.0 / params.rigid_body.mass_kg
        self._weight_n = params.rigid_body.mass_kg * params.environment.gravity_m_s2
        self._cutoff_v = params.battery.cutoff_v

    # --- inputs ---

    def set_motor_health(self, index: int, factor: float) -> None:
        """Scale motor `index` (0..3)'s drive by `factor` (1 healthy, 0 failed; 0..1)."""
        if not (isinstance(index, int) and 0 <= index < 4):
            raise StateError(f"motor index: must be 0..3, got {index!r}")
        if not (0.0 <= factor <= 1.0):
            raise StateError(f"motor health: must be in 0..1, got {factor!r}")
        self._health[index] = float(factor)
        self._out_cache = None
        self._state_cache = None

    @property
    def motor_health(self) -> tuple[float, float, float, float]:
        """Per-motor health factors (0..1)."""
        h = self._health
        return (h[0], h[1], h[2], h[3])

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
        if len(wind_force_n) != 3 or len(wind_moment_nm) != 3:
            raise StateError("wind: force and moment need 3 components each")
        fx, fy, fz = wind_force_n
        mx, my, mz = wind_moment_nm
        if not math.isfinite(fx + fy + fz + mx + my + mz):
            raise StateError(
                f"wind: must be finite, got {tuple(wind_force_n)}, {tuple(wind_moment_nm)}"
            )
        # plain floats from here on (numpy scalars or ints would otherwise enter the state)
        d1, d2, d3, d4 = float(d1), float(d2), float(d3), float(d4)
        fx, fy, fz, mx, my, mz = float(fx), float(fy), float(fz), float(mx), float(my), float(mz)
        h = self._health
        inputs: StepInputs = (d1, d2, d3, d4, h[0] * d1, h[1] * d2, h[2] * d3, h[3] * d4,
                              fx, fy, fz, mx, my, mz, self._landed)  # fmt: skip
        self._duties = (d1, d2, d3, d4)
        self._wind_f = (fx, fy, fz)
        # classic RK4, one stage per line group; of the position only the height is an input of
        # the rates (ground effect)
        x, y, z, u, v, w, qw, qx, qy, qz, p, q, r, w1, w2, w3, w4, soc = self._s
        model = self._model
        dt = self.dt_s
        hf = 0.5 * dt
        k1 = model.rates(z, u, v, w, qw, qx, qy, qz, p, q, r, w1, w2, w3, w4, soc, inputs)
        k2 = model.rates(
            z + hf * k1[2], u + hf * k1[3], v + hf * k1[4], w + hf * k1[5],
            qw + hf * k1[6], qx + hf * k1[7], qy + hf * k1[8], qz + hf * k1[9],
            p + hf * k1[10], q + hf * k1[11], r + hf * k1[12],
            w1 + hf * k1[13], w2 + hf * k1[14], w3 + hf * k1[15], w4 + hf * k1[16],
            soc + hf * k1[17], inputs,
        )  # fmt: skip
        k3 = model.rates(
            z + hf * k2[2], u + hf * k2[3], v + hf * k2[4], w + hf * k2[5],
            qw + hf * k2[6], qx + hf * k2[7], qy + hf * k2[8], qz + hf * k2[9],
            p + hf * k2[10], q + hf * k2[11], r + hf * k2[12],
            w1 + hf * k2[13], w2 + hf * k2[14], w3 + hf * k2[15], w4 + hf * k2[16],
            soc + hf * k2[17], inputs,
        )  # fmt: skip
        k4 = model.rates(
            z + dt * k3[2], u + dt * k3[3], v + dt * k3[4], w + dt * k3[5],
            qw + dt * k3[6], qx + dt * k3[7], qy + dt * k3[8], qz + dt * k3[9],
            p + dt * k3[10], q + dt * k3[11], r + dt * k3[12],
            w1 + dt * k3[13], w2 + dt * k3[14], w3 + dt * k3[15], w4 + dt * k3[16],
            soc + dt * k3[17], inputs,
        )  # fmt: skip
        c = dt / 6.0
        w1_0, w2_0, w3_0, w4_0 = w1, w2, w3, w4
        qw = qw + c * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
        qx = qx + c * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7])
        qy = qy + c * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8])
        qz = qz + c * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9])
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w1 = w1 + c * (k1[13] + 2.0 * (k2[13] + k3[13]) + k4[13])
        w2 = w2 + c * (k1[14] + 2.0 * (k2[14] + k3[14]) + k4[14])
        w3 = w3 + c * (k1[15] + 2.0 * (k2[15] + k3[15]) + k4[15])
        w4 = w4 + c * (k1[16] + 2.0 * (k2[16] + k3[16]) + k4[16])
        soc = soc + c * (k1[17] + 2.0 * (k2[17] + k3[17]) + k4[17])
        # the first-order law decays to 0 and SoC stops at 0: RK4 must not overshoot them
        self._s = [
            x + c * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            y + c * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            z + c * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
            u + c * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            v + c * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]),
            w + c * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            qw * n, qx * n, qy * n, qz * n,
            p + c * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
            q + c * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]),
            r + c * (k1[12] + 2.0 * (k2[12] + k3[12]) + k4[12]),
            0.0 if w1 < 0.0 else w1, 0.0 if w2 < 0.0 else w2,
            0.0 if w3 < 0.0 else w3, 0.0 if w4 < 0.0 else w4,
            0.0 if soc < 0.0 else soc,
        ]  # fmt: skip
        # each rotor's angle: RK4 of its speed (the stages' speeds), kept in [0, 2 pi)
        ph = self._phase
        ph[0] = _wrap(ph[0] + c * (6.0 * w1_0 + dt * (k1[13] + k2[13] + k3[13])))
        ph[1] = _wrap(ph[1] + c * (6.0 * w2_0 + dt * (k1[14] + k2[14] + k3[14])))
        ph[2] = _wrap(ph[2] + c * (6.0 * w3_0 + dt * (k1[15] + k2[15] + k3[15])))
        ph[3] = _wrap(ph[3] + c * (6.0 * w4_0 + dt * (k1[16] + k2[16] + k3[16])))
        self._steps += 1
        self._out_cache = None
        self._euler_cache = None
        self._state_cache = None
        if self.ground:
            self._ground_contact()

    def _ground_contact(self) -> None:
        s = self._s
        qw, qx, qy, qz = s[6], s[7], s[8], s[9]
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if self._landed:
            thrust = self._thrust()
            if self._weight_n - r22 * thrust + self._wind_f[2] < 0.0:
                self._landed = False
            return
        if s[2] >= 0.0:
            r20 = 2.0 * (qx * qz - qw * qy)
            r21 = 2.0 * (qy * qz + qw * qx)
            w_down = r20 * s[3] + r21 * s[4] + r22 * s[5]
            s[2] = 0.0
            if w_down >= 0.0:
                self._landed = True
                s[3:6] = [0.0, 0.0, 0.0]
                s[10:13] = [0.0, 0.0, 0.0]

    # --- outputs ---

    def _thrust(self) -> float:
        """The rotors' total thrust now (N)."""
        s = self._s
        if self._plain_thrust:
            return self._k_t * (s[13] ** 2 + s[14] ** 2 + s[15] ** 2 + s[16] ** 2)
        return self._model.thrust(s[2], s[13], s[14], s[15], s[16])

    @property
    def rotor_phase_rad(self) -> tuple[float, float, float, float]:
        """Each rotor's angle now (rad, 0..2 pi), from power-on."""
        ph = self._phase
        return (ph[0], ph[1], ph[2], ph[3])

    def _outputs(self) -> tuple[float, float]:
        """(V_bat, I_bat) now: the duties last applied, with the motor health now."""
        out = self._out_cache
        if out is None:
            s = self._s
            h = self._health
            d1, d2, d3, d4 = self._duties
            v, i, _, _, _, _ = self._model.supply(
                s[17], s[13], s[14], s[15], s[16], d1, d2, d3, d4,
                h[0] * d1, h[1] * d2, h[2] * d3, h[3] * d4,
            )  # fmt: skip
            out = (v, i)
            self._out_cache = out
        return out

    def _euler(self) -> tuple[float, float, float]:
        out = self._euler_cache
        if out is None:
            s = self._s
            out = euler_from_quaternion(s[6], s[7], s[8], s[9])
            self._euler_cache = out
        return out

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
        qw, qx, qy, qz = s[6], s[7], s[8], s[9]
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if self._landed:
            # the ground's reaction cancels everything else: only -g remains
            g = self._g
            return (-g * r20, -g * r21, -g * r22)
        inv_m = self._inv_m
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        fx, fy, fz = self._wind_f
        thrust = self._thrust()
        return (
            (r00 * fx + r10 * fy + r20 * fz) * inv_m,
            (r01 * fx + r11 * fy + r21 * fz) * inv_m,
            (r02 * fx + r12 * fy + r22 * fz - thrust) * inv_m,
        )

    @property
    def state(self) -> PlantState:
        """A frozen snapshot of the truth now (the same object until the next step or health
        change)."""
        out = self._state_cache
        if out is None:
            s = self._s
            v, i = self._outputs()
            # positional, in field order: a frozen dataclass's keyword call costs a third more
            out = PlantState(
                self._steps * self.dt_ns,  # time_ns
                (s[0], s[1], s[2]),  # position_m
                (s[3], s[4], s[5]),  # velocity_body_m_s
                self._euler(),  # euler_rad
                (s[6], s[7], s[8], s[9]),  # quaternion_wxyz
                (s[10], s[11], s[12]),  # rates_rad_s
                (s[13], s[14], s[15], s[16]),  # omega_rad_s
                v,  # vbat_v
                i,  # ibat_a
                s[17],  # soc
                self.specific_force_body(),  # specific_force_m_s2
                self._landed,  # landed
                v < self._cutoff_v,  # battery_empty
                self.rotor_phase_rad,  # rotor_phase_rad
            )
            self._state_cache = out
        return out

    def truth_row(self) -> tuple[float, ...]:
        """The truth now, in TRUTH_COLUMNS order."""
        s = self._s
        v, i = self._outputs()
        phi, theta, psi = self._euler()
        return (self.t_s, s[0], s[1], s[2], s[3], s[4], s[5], phi, theta, psi,
                s[10], s[11], s[12], s[13], s[14], s[15], s[16], v, i, s[17])  # fmt: skip
