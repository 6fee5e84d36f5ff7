"""The simulator's derivative on plain floats: eqs 11.1-11.17 + battery, quaternion attitude.

One closure computes the whole 18-float state derivative used by the RK4 stepper
(plant/simulator.py), with no numpy and no per-call allocation beyond the returned tuple:

- supply: the loaded cell voltage, battery current and rotor accelerations (eq 11.17), the
  exact linear solve of plant/power.py unrolled for the usual regime (every motor driven above
  delta* and drawing current); any other regime falls back to plant/power.py's general solve;
- rigid body: eqs 11.1-11.16 exactly as `plant.dynamics.derivatives` has them, on a quaternion
  (w, x, y, z), plus an external NED force and body moment (wind).

Tests hold the rigid-body part equal to the reference `derivatives()` to 1e-12 and the supply
part equal to plant/power.py.

State layout, FAST_STATE_NAMES: NED position (3, m), body velocity (3, m/s), quaternion w x y z
(4), body rates (3, rad/s), rotor speeds (4, rad/s), state of charge (1).
Inputs tuple, FAST_INPUT_NAMES: MOSFET duties (4, 0..1), motor drives = health * duty (4), NED
external force (3, N), body external moment (3, N m), landed flag (1: rigid body frozen).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence

from plant.battery import COULOMBS_PER_MAH
from plant.dynamics import spin_sign
from plant.params import VehicleParams
from plant.power import make_supply_solver

FAST_STATE_NAMES = (
    "x", "y", "z", "u", "v", "w", "qw", "qx", "qy", "qz", "p", "q", "r",
    "omega1", "omega2", "omega3", "omega4", "soc",
)  # fmt: skip
FAST_INPUT_NAMES = (
    "duty1", "duty2", "duty3", "duty4", "drive1", "drive2", "drive3", "drive4",
    "fx_ned", "fy_ned", "fz_ned", "mx_body", "my_body", "mz_body", "landed",
)  # fmt: skip

FastDerivative = Callable[[Sequence[float], tuple], tuple[float, ...]]


def make_fast_plant_derivative(
    params: VehicleParams, fixed_supply_v: float | None = None, spin: str = "as_printed"
) -> FastDerivative:
    """Build f(s, inputs) -> 18 derivatives, for a battery (default) or an ideal supply.

    `spin` is `plant.dynamics`'s rotor spin convention for the J_r moment terms.
    """
    rb, ro, mo, ba = params.rigid_body, params.rotor, params.motor, params.battery
    j_r_moment = ro.j_r_kg_m2 * spin_sign(spin)
    inv_m = 1.0 / rb.mass_kg
    g = params.environment.gravity_m_s2
    jxx, jyy, jzz = rb.jxx_kg_m2, rb.jyy_kg_m2, rb.jzz_kg_m2
    inv_jxx, inv_jyy, inv_jzz = 1.0 / jxx, 1.0 / jyy, 1.0 / jzz
    k_t, k_q, j_r = ro.k_t, ro.k_q, ro.j_r_kg_m2
    lever = math.sqrt(2.0) / 2.0 * rb.arm_length_m
    k_m = mo.k_m_rad_s_per_v
    inv_tm = 1.0 / mo.t_m_s
    km_tm = k_m * inv_tm
    off = mo.delta_offset_v
    km_off = k_m * off
    i0 = mo.no_load_current_a
    kt_motor = mo.k_t_nm_per_a
    j_kt = j_r / kt_motor
    kq_kt = k_q / kt_motor
    i_av = ba.avionics_current_a
    soc_gain = -1.0 / (ba.usable_capacity_fraction * ba.capacity_mah * COULOMBS_PER_MAH)
    tab_s = ba.ocv_soc
    tab_v = ba.ocv_v
    v_full = tab_v[-1]
    fixed = fixed_supply_v is not None
    r_int = 0.0 if fixed else ba.internal_resistance_ohm
    general = make_supply_solver(params)
    zero13 = (0.0,) * 13

    def f(s: Sequence[float], inputs: tuple) -> tuple[float, ...]:
        d1, d2, d3, d4, a1, a2, a3, a4, fx, fy, fz, mx, my, mz, landed = inputs
        w1, w2, w3, w4, soc = s[13], s[14], s[15], s[16], s[17]
        # --- supply (plant/power.py, unrolled) ---
        if fixed:
            ocv = fixed_supply_v
            soc_dot = 0.0
        elif soc <= 0.0:
            ocv = -1.0  # protection open: no supply at all
        elif soc >= 1.0:
            ocv = v_full
        else:
            k = bisect.bisect_right(tab_s, soc)
            s0 = tab_s[k - 1]
            v0 = tab_v[k - 1]
            ocv = v0 + (tab_v[k] - v0) * (soc - s0) / (tab_s[k] - s0)
        if ocv < 0.0:
            v_bat = i_bat = 0.0
            wd1, wd2, wd3, wd4 = -w1 * inv_tm, -w2 * inv_tm, -w3 * inv_tm, -w4 * inv_tm
            soc_dot = 0.0
        else:
            ok = d1 > 0.0 and d2 > 0.0 and d3 > 0.0 and d4 > 0.0
            if ok:
                a_sum = i_av + (
                    d1 * (i0 + kq_kt * w1 * w1 - j_kt * (km_off + w1) * inv_tm)
                    + d2 * (i0 + kq_kt * w2 * w2 - j_kt * (km_off + w2) * inv_tm)
                    + d3 * (i0 + kq_kt * w3 * w3 - j_kt * (km_off + w3) * inv_tm)
                    + d4 * (i0 + kq_kt * w4 * w4 - j_kt * (km_off + w4) * inv_tm)
                )
                b_sum = j_kt * km_tm * (d1 * a1 + d2 * a2 + d3 * a3 + d4 * a4)
                v_bat = (ocv - r_int * a_sum) / (1.0 + r_int * b_sum)
                wd1 = (k_m * (a1 * v_bat - off) - w1) * inv_tm
                wd2 = (k_m * (a2 * v_bat - off) - w2) * inv_tm
                wd3 = (k_m * (a3 * v_bat - off) - w3) * inv_tm
                wd4 = (k_m * (a4 * v_bat - off) - w4) * inv_tm
                ok = (
                    v_bat > 0.0
                    and a1 * v_bat > off
                    and a2 * v_bat > off
                    and a3 * v_bat > off
                    and a4 * v_bat > off
                    and i0 + kq_kt * w1 * w1 + j_kt * wd1 > 0.0
                    and i0 + kq_kt * w2 * w2 + j_kt * wd2 > 0.0
                    and i0 + kq_kt * w3 * w3 + j_kt * wd3 > 0.0
                    and i0 + kq_kt * w4 * w4 + j_kt * wd4 > 0.0
                )
                i_bat = a_sum + b_sum * v_bat
            if not ok:
                v_bat, i_bat, wd1, wd2, wd3, wd4 = general(
                    ocv, r_int, (w1, w2, w3, w4), (d1, d2, d3, d4), (a1, a2, a3, a4)
                )
            if not fixed:
                soc_dot = soc_gain * i_bat
        if landed:
            return (*zero13, wd1, wd2, wd3, wd4, soc_dot)
        # --- rigid body, eqs 11.1-11.16 on a quaternion ---
        u, v, w = s[3], s[4], s[5]
        qw, qx, qy, qz = s[6], s[7], s[8], s[9]
        p, q, r = s[10], s[11], s[12]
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
        t1, t2, t3, t4 = k_t * s1, k_t * s2, k_t * s3, k_t * s4
        w_sum = w1 - w2 + w3 - w4
        mxx = lever * (t2 + t3 - t1 - t4) - j_r_moment * q * w_sum + mx
        myy = lever * (t1 + t2 - t3 - t4) + j_r_moment * p * w_sum + my
        mzz = k_q * (s1 - s2 + s3 - s4) - j_r_moment * (wd1 - wd2 + wd3 - wd4) + mz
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
            (mxx - (q * jzz * r - r * jyy * q)) * inv_jxx,
            (myy - (r * jxx * p - p * jzz * r)) * inv_jyy,
            (mzz - (p * jyy * q - q * jxx * p)) * inv_jzz,
            wd1,
            wd2,
            wd3,
            wd4,
            soc_dot,
        )

    return f
