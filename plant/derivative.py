"""The plant's state derivative on plain floats: eqs 11.1-11.17 + battery, quaternion attitude.

`PlantDerivative` holds one vehicle's constants and computes the whole 18-float state
derivative used by the RK4 stepper (plant/simulator.py), with no numpy and no allocation
beyond the returned tuples:

- supply (`PlantDerivative.supply`): the loaded cell voltage, battery current and rotor
  accelerations (eq 11.17), the exact linear solve of plant/power.py unrolled for the two usual
  regimes (every motor driven above delta* and drawing current; every motor off, its duty 0);
  any other regime falls back to plant/power.py's general solve;
- rigid body (`PlantDerivative.rates`): eqs 11.1-11.16 exactly as `plant.dynamics.derivatives`
  has them, on a quaternion (w, x, y, z), plus an external NED force and body moment (wind);
- a drawn vehicle (`build`, plant/imperfections.py): each motor's own k_T, k_Q, K_m and T_m,
  the thrust's moment about an offset CG, and ground effect (Cheeseman and Bennett) from the
  height z. For the ideal build every per-motor constant is the shared one and every product
  the same, so the ideal vehicle's derivative is the chapter's, bit for bit.

Tests hold the rigid-body part equal to the reference `derivatives()` to 1e-12 and the supply
part equal to plant/power.py.

State layout, STATE_NAMES: NED position (3, m), body velocity (3, m/s), quaternion w x y z
(4), body rates (3, rad/s), rotor speeds (4, rad/s), state of charge (1).
Inputs tuple, INPUT_NAMES: MOSFET duties (4, 0..1), motor drives = health * duty (4), NED
external force (3, N), body external moment (3, N m), landed flag (1: rigid body frozen).

Typing (the module is meant to be compiled with mypyc, which checks annotations at run
time): the stepper's entry points take and return fixed-length tuples of floats (`StepInputs`,
`StateRates`, `SupplyOut`), which mypyc passes unboxed; `PlantDerivative.derivative`, the
function that `make_plant_derivative` returns, accepts any sequence of numbers and
converts.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from typing import Any, Final

from plant.battery import COULOMBS_PER_MAH
from plant.dynamics import spin_sign
from plant.imperfections import IDEAL, Imperfections
from plant.params import VehicleParams
from plant.power import make_supply_solver

STATE_NAMES: Final = (
    "x", "y", "z", "u", "v", "w", "qw", "qx", "qy", "qz", "p", "q", "r",
    "omega1", "omega2", "omega3", "omega4", "soc",
)  # fmt: skip
INPUT_NAMES: Final = (
    "duty1", "duty2", "duty3", "duty4", "drive1", "drive2", "drive3", "drive4",
    "fx_ned", "fy_ned", "fz_ned", "mx_body", "my_body", "mz_body", "landed",
)  # fmt: skip

# INPUT_NAMES: 14 floats and the landed flag
StepInputs = tuple[
    float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, bool,
]  # fmt: skip
# d/dt of the STATE_NAMES, in that order
StateRates = tuple[
    float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float,
]  # fmt: skip
# (V_bat in V, I_bat in A, Omega_dot x4 in rad/s^2)
SupplyOut = tuple[float, float, float, float, float, float]

Derivative = Callable[[Sequence[float], tuple[Any, ...]], tuple[float, ...]]


class PlantDerivative:
    """One vehicle's derivative on plain floats, for a battery or an ideal supply.

    PlantDerivative(params, fixed_supply_v=None, spin="as_printed"): `fixed_supply_v` replaces
    the cell by an ideal source of that voltage (V); `spin` is `plant.dynamics`'s rotor spin
    convention for the J_r moment terms.
    """

    def __init__(
        self, params: VehicleParams, fixed_supply_v: float | None = None, spin: str = "as_printed",
        build: Imperfections | None = None,
    ) -> None:
        rb, ro, mo, ba = params.rigid_body, params.rotor, params.motor, params.battery
        b = build if build is not None else IDEAL
        self.j_r_moment: float = ro.j_r_kg_m2 * spin_sign(spin)
        self.inv_m: float = 1.0 / rb.mass_kg
        self.g: float = params.environment.gravity_m_s2
        self.jxx: float = rb.jxx_kg_m2
        self.jyy: float = rb.jyy_kg_m2
        self.jzz: float = rb.jzz_kg_m2
        self.inv_jxx: float = 1.0 / rb.jxx_kg_m2
        self.inv_jyy: float = 1.0 / rb.jyy_kg_m2
        self.inv_jzz: float = 1.0 / rb.jzz_kg_m2
        self.k_t: float = ro.k_t
        self.k_q: float = ro.k_q
        self.lever: float = math.sqrt(2.0) / 2.0 * rb.arm_length_m
        self.k_m: float = mo.k_m_rad_s_per_v
        self.inv_tm: float = 1.0 / mo.t_m_s
        self.km_tm: float = mo.k_m_rad_s_per_v * self.inv_tm
        self.off: float = mo.delta_offset_v
        self.km_off: float = mo.k_m_rad_s_per_v * mo.delta_offset_v
        self.i0: float = mo.no_load_current_a
        self.j_kt: float = ro.j_r_kg_m2 / mo.k_t_nm_per_a
        self.kq_kt: float = ro.k_q / mo.k_t_nm_per_a
        # Each motor's own constants (the build's factors; 1 for the chapter's vehicle, where
        # every product below is then exactly the shared constant's, so the ideal vehicle's
        # flight is the one it always was). Ratios to the shared constants where a sum over
        # the motors is scaled once.
        ft, fq, fm, fl = b.k_t, b.k_q, b.k_m, b.t_m
        self.k_t1: float = ro.k_t * ft[0]
        self.k_t2: float = ro.k_t * ft[1]
        self.k_t3: float = ro.k_t * ft[2]
        self.k_t4: float = ro.k_t * ft[3]
        self.rq1: float = fq[0]
        self.rq2: float = fq[1]
        self.rq3: float = fq[2]
        self.rq4: float = fq[3]
        self.k_m1: float = mo.k_m_rad_s_per_v * fm[0]
        self.k_m2: float = mo.k_m_rad_s_per_v * fm[1]
        self.k_m3: float = mo.k_m_rad_s_per_v * fm[2]
        self.k_m4: float = mo.k_m_rad_s_per_v * fm[3]
        self.inv_tm1: float = 1.0 / (mo.t_m_s * fl[0])
        self.inv_tm2: float = 1.0 / (mo.t_m_s * fl[1])
        self.inv_tm3: float = 1.0 / (mo.t_m_s * fl[2])
        self.inv_tm4: float = 1.0 / (mo.t_m_s * fl[3])
        self.km_off1: float = self.k_m1 * mo.delta_offset_v
        self.km_off2: float = self.k_m2 * mo.delta_offset_v
        self.km_off3: float = self.k_m3 * mo.delta_offset_v
        self.km_off4: float = self.k_m4 * mo.delta_offset_v
        self.rkm1: float = self.k_m1 * self.inv_tm1 / self.km_tm
        self.rkm2: float = self.k_m2 * self.inv_tm2 / self.km_tm
        self.rkm3: float = self.k_m3 * self.inv_tm3 / self.km_tm
        self.rkm4: float = self.k_m4 * self.inv_tm4 / self.km_tm
        self.kq_kt1: float = ro.k_q * fq[0] / mo.k_t_nm_per_a
        self.kq_kt2: float = ro.k_q * fq[1] / mo.k_t_nm_per_a
        self.kq_kt3: float = ro.k_q * fq[2] / mo.k_t_nm_per_a
        self.kq_kt4: float = ro.k_q * fq[3] / mo.k_t_nm_per_a
        # CG offset in the rotor plane (m): the thrust's moment about the CG
        self.cg: bool = b.cg_offset_m != (0.0, 0.0)
        self.cg_x: float = b.cg_offset_m[0]
        self.cg_y: float = b.cg_offset_m[1]
        # ground effect (Cheeseman and Bennett): T / T_inf = 1 / (1 - (R / 4 h)^2), h the rotor
        # plane's height, rotor_height_m on the floor (z = 0), no lower than R / 2
        self.ground_effect: bool = b.rotor_radius_m > 0.0
        self.ge_r4: float = b.rotor_radius_m / 4.0
        self.ge_h0: float = b.rotor_height_m
        self.ge_hmin: float = b.rotor_radius_m / 2.0
        self.i_av: float = ba.avionics_current_a
        self.soc_gain: float = -1.0 / (
            ba.usable_capacity_fraction * ba.capacity_mah * COULOMBS_PER_MAH
        )
        self.tab_s: list[float] = list(ba.ocv_soc)
        self.tab_v: list[float] = list(ba.ocv_v)
        self._seg = 1  # the OCV segment of the last call: the state of charge moves slowly
        self.v_full: float = ba.ocv_v[-1]
        self.fixed: bool = fixed_supply_v is not None
        self.fixed_v: float = fixed_supply_v if fixed_supply_v is not None else 0.0
        self.r_int: float = 0.0 if fixed_supply_v is not None else ba.internal_resistance_ohm
        self.general = make_supply_solver(params, b)

    def supply(
        self, soc: float, w1: float, w2: float, w3: float, w4: float,
        d1: float, d2: float, d3: float, d4: float, a1: float, a2: float, a3: float, a4: float,
    ) -> SupplyOut:  # fmt: skip
        """(V_bat, I_bat, Omega_dot x4) at state of charge `soc`, rotor speeds w1..w4 (rad/s),
        duties d1..d4 and drives a1..a4 (plant/power.py's arguments; SoC unused on a fixed
        supply). At SoC <= 0 the cell's protection is open: no voltage, no current."""
        if self.fixed:
            ocv = self.fixed_v
        elif soc <= 0.0:
            return (0.0, 0.0, -w1 * self.inv_tm1, -w2 * self.inv_tm2, -w3 * self.inv_tm3,
                    -w4 * self.inv_tm4)
        elif soc >= 1.0:
            ocv = self.v_full
        else:
            tab_s = self.tab_s
            tab_v = self.tab_v
            k = self._seg
            # bisect_right's answer, from the last segment when soc is still inside it (a
            # call to bisect from compiled code is a generic call, ~15x the two compares)
            if not (k < len(tab_s) and tab_s[k - 1] <= soc < tab_s[k]):
                k = bisect.bisect_right(tab_s, soc)
                self._seg = k if 1 <= k < len(tab_s) else 1
            s0 = tab_s[k - 1]
            v0 = tab_v[k - 1]
            ocv = v0 + (tab_v[k] - v0) * (soc - s0) / (tab_s[k] - s0)
        if ocv < 0.0:  # an ideal supply set below 0 V: nothing drives the motors
            return (0.0, 0.0, -w1 * self.inv_tm1, -w2 * self.inv_tm2, -w3 * self.inv_tm3,
                    -w4 * self.inv_tm4)
        r_int = self.r_int
        inv_tm1, inv_tm2, inv_tm3, inv_tm4 = self.inv_tm1, self.inv_tm2, self.inv_tm3, self.inv_tm4
        if d1 > 0.0 and d2 > 0.0 and d3 > 0.0 and d4 > 0.0:
            # every motor conducting and driven (the flying regime), then check the guess
            off = self.off
            i0 = self.i0
            j_kt = self.j_kt
            c1 = i0 + self.kq_kt1 * w1 * w1
            c2 = i0 + self.kq_kt2 * w2 * w2
            c3 = i0 + self.kq_kt3 * w3 * w3
            c4 = i0 + self.kq_kt4 * w4 * w4
            a_sum = self.i_av + (
                d1 * (c1 - j_kt * (self.km_off1 + w1) * inv_tm1)
                + d2 * (c2 - j_kt * (self.km_off2 + w2) * inv_tm2)
                + d3 * (c3 - j_kt * (self.km_off3 + w3) * inv_tm3)
                + d4 * (c4 - j_kt * (self.km_off4 + w4) * inv_tm4)
            )
            b_sum = j_kt * self.km_tm * (d1 * a1 * self.rkm1 + d2 * a2 * self.rkm2
                                         + d3 * a3 * self.rkm3 + d4 * a4 * self.rkm4)
            v_bat = (ocv - r_int * a_sum) / (1.0 + r_int * b_sum)
            e1 = a1 * v_bat
            e2 = a2 * v_bat
            e3 = a3 * v_bat
            e4 = a4 * v_bat
            wd1 = (self.k_m1 * (e1 - off) - w1) * inv_tm1
            wd2 = (self.k_m2 * (e2 - off) - w2) * inv_tm2
            wd3 = (self.k_m3 * (e3 - off) - w3) * inv_tm3
            wd4 = (self.k_m4 * (e4 - off) - w4) * inv_tm4
            if (
                v_bat > 0.0
                and e1 > off
                and e2 > off
                and e3 > off
                and e4 > off
                and c1 + j_kt * wd1 > 0.0
                and c2 + j_kt * wd2 > 0.0
                and c3 + j_kt * wd3 > 0.0
                and c4 + j_kt * wd4 > 0.0
            ):
                return (v_bat, a_sum + b_sum * v_bat, wd1, wd2, wd3, wd4)
        elif (
            d1 == 0.0 and d2 == 0.0 and d3 == 0.0 and d4 == 0.0
            and a1 <= 0.0 and a2 <= 0.0 and a3 <= 0.0 and a4 <= 0.0
        ):  # fmt: skip
            # every motor off (disarmed): only the avionics draw; plant/power.py's solve in
            # this regime, term for term
            v_bat = ocv - r_int * self.i_av  # (OCV - R I_av) / (1 + R 0)
            if v_bat < 0.0:
                v_bat = 0.0
            return (
                v_bat,
                self.i_av,
                (0.0 - w1) * inv_tm1,
                (0.0 - w2) * inv_tm2,
                (0.0 - w3) * inv_tm3,
                (0.0 - w4) * inv_tm4,
            )
        v_bat, i_bat, wd1, wd2, wd3, wd4 = self.general(
            ocv, r_int, (w1, w2, w3, w4), (d1, d2, d3, d4), (a1, a2, a3, a4)
        )
        return (v_bat, i_bat, wd1, wd2, wd3, wd4)

    def rates(
        self, z: float, u: float, v: float, w: float, qw: float, qx: float, qy: float,
        qz: float, p: float, q: float, r: float, w1: float, w2: float, w3: float, w4: float,
        soc: float, inputs: StepInputs,
    ) -> StateRates:  # fmt: skip
        """d/dt of the STATE_NAMES at the state given by its components (of the position only
        the height z, for ground effect), with the step's `inputs` (INPUT_NAMES)."""
        d1, d2, d3, d4, a1, a2, a3, a4, fx, fy, fz, mx, my, mz, landed = inputs
        # --- supply (plant/power.py, unrolled) ---
        v_bat, i_bat, wd1, wd2, wd3, wd4 = self.supply(
            soc, w1, w2, w3, w4, d1, d2, d3, d4, a1, a2, a3, a4
        )
        soc_dot = 0.0 if self.fixed or soc <= 0.0 else self.soc_gain * i_bat
        if landed:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    wd1, wd2, wd3, wd4, soc_dot)  # fmt: skip
        # --- rigid body, eqs 11.1-11.16 on a quaternion ---
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        # row 3 of R_n/b is also the body-axis direction of gravity (eq 11.7)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        if self.ground_effect:
            h = self.ge_h0 - z
            if h < self.ge_hmin:
                h = self.ge_hmin
            k = self.ge_r4 / h
            ge = 1.0 / (1.0 - k * k)
            t1, t2 = self.k_t1 * ge * s1, self.k_t2 * ge * s2
            t3, t4 = self.k_t3 * ge * s3, self.k_t4 * ge * s4
        else:
            t1, t2, t3, t4 = self.k_t1 * s1, self.k_t2 * s2, self.k_t3 * s3, self.k_t4 * s4
        lever = self.lever
        j_r_moment = self.j_r_moment
        g = self.g
        inv_m = self.inv_m
        jxx, jyy, jzz = self.jxx, self.jyy, self.jzz
        w_sum = w1 - w2 + w3 - w4
        mxx = lever * (t2 + t3 - t1 - t4) - j_r_moment * q * w_sum + mx
        myy = lever * (t1 + t2 - t3 - t4) + j_r_moment * p * w_sum + my
        if self.cg:  # the arms measured from the CG
            t_sum = t1 + t2 + t3 + t4
            mxx += self.cg_y * t_sum
            myy -= self.cg_x * t_sum
        mzz = (self.k_q * (s1 * self.rq1 - s2 * self.rq2 + s3 * self.rq3 - s4 * self.rq4)
               - j_r_moment * (wd1 - wd2 + wd3 - wd4) + mz)
        return (
            r00 * u + r01 * v + r02 * w,
            r10 * u + r11 * v + r12 * w,
            r20 * u + r21 * v + r22 * w,
            g * r20 + (r00 * fx + r10 * fy + r20 * fz) * inv_m - (q * w - r * v),
            g * r21 + (r01 * fx + r11 * fy + r21 * fz) * inv_m - (r * u - p * w),
            g * r22 + (r02 * fx + r12 * fy + r22 * fz - (t1 + t2 + t3 + t4)) * inv_m
            - (p * v - q * u),
            0.5 * (-qx * p - qy * q - qz * r),
            0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p),
            0.5 * (qw * r + qx * q - qy * p),
            (mxx - (q * jzz * r - r * jyy * q)) * self.inv_jxx,
            (myy - (r * jxx * p - p * jzz * r)) * self.inv_jyy,
            (mzz - (p * jyy * q - q * jxx * p)) * self.inv_jzz,
            wd1,
            wd2,
            wd3,
            wd4,
            soc_dot,
        )

    def thrust(self, z: float, w1: float, w2: float, w3: float, w4: float) -> float:
        """The four rotors' total thrust (N) at height z (NED, m) and speeds w1..w4 (rad/s)."""
        t = (self.k_t1 * w1 * w1 + self.k_t2 * w2 * w2 + self.k_t3 * w3 * w3
             + self.k_t4 * w4 * w4)
        if self.ground_effect:
            h = self.ge_h0 - z
            if h < self.ge_hmin:
                h = self.ge_hmin
            k = self.ge_r4 / h
            t = t / (1.0 - k * k)
        return t

    def derivative(self, s: Sequence[float], inputs: tuple[Any, ...]) -> tuple[float, ...]:
        """f(s, inputs) -> the 18 derivatives, for a state and inputs as any numbers."""
        d1, d2, d3, d4, a1, a2, a3, a4, fx, fy, fz, mx, my, mz, landed = inputs
        held: StepInputs = (
            float(d1), float(d2), float(d3), float(d4),
            float(a1), float(a2), float(a3), float(a4),
            float(fx), float(fy), float(fz), float(mx), float(my), float(mz), bool(landed),
        )  # fmt: skip
        return self.rates(
            float(s[2]), float(s[3]), float(s[4]), float(s[5]), float(s[6]), float(s[7]),
            float(s[8]),
            float(s[9]), float(s[10]), float(s[11]), float(s[12]), float(s[13]),
            float(s[14]), float(s[15]), float(s[16]), float(s[17]), held,
        )  # fmt: skip


def make_plant_derivative(
    params: VehicleParams, fixed_supply_v: float | None = None, spin: str = "as_printed",
    build: Imperfections | None = None,
) -> Derivative:
    """Build f(s, inputs) -> 18 derivatives, for a battery (default) or an ideal supply.

    `spin` is `plant.dynamics`'s rotor spin convention for the J_r moment terms; `build` a
    drawn vehicle (plant/imperfections.py; None: the chapter's ideal one).
    """
    return PlantDerivative(params, fixed_supply_v, spin, build).derivative
