"""Battery-motor coupling: the loaded battery voltage, its current and the four rotor accelerations.

The cell's terminal voltage feeds delta = health * duty * V (plant/motor.py, eq 11.17), and the
current the motors draw (duty * I_m, I_m from torque incl. J_r Omega_dot) sags that voltage
through R_int (plant/battery.py). Both are linear in V while each motor's regime is fixed
(driven or not; conducting or clamped at zero current), so V is solved exactly for an assumed
regime, the regime re-checked at that V, and the solve repeated until it is consistent (one pass
in practice, a few when a motor crosses delta* or its current crosses zero).

Plain floats and a closure over the constants: this runs four times per RK4 step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from plant.params import VehicleParams

# (ocv_v, r_int_ohm, omegas, duties, drives) -> (v_bat, i_bat, wdot1, wdot2, wdot3, wdot4)
SupplySolver = Callable[
    [float, float, Sequence[float], Sequence[float], Sequence[float]], tuple[float, ...]
]

_MAX_REGIME_PASSES = 8


def make_supply_solver(params: VehicleParams) -> SupplySolver:
    """Build the exact supply solve for `params`.

    Arguments of the returned function: ocv_v (V, or a fixed supply's voltage), r_int_ohm (0 for
    an ideal supply), omegas (rad/s), duties (MOSFET on-fraction 0..1, what the battery sees),
    drives (health * duty, what the motor sees). Returns (V, I_bat in A, Omega_dot x4 in rad/s^2).
    """
    mo, ro = params.motor, params.rotor
    k_m = mo.k_m_rad_s_per_v
    t_m = mo.t_m_s
    off = mo.delta_offset_v
    i0 = mo.no_load_current_a
    j_over_kt = ro.j_r_kg_m2 / mo.k_t_nm_per_a
    kq_over_kt = ro.k_q / mo.k_t_nm_per_a
    i_av = params.battery.avionics_current_a
    km_tm = k_m / t_m
    inv_tm = 1.0 / t_m

    def solve(
        ocv_v: float,
        r_int_ohm: float,
        omegas: Sequence[float],
        duties: Sequence[float],
        drives: Sequence[float],
    ) -> tuple[float, ...]:
        # Regime guess: driven when its drive is non-zero, conducting when its duty is.
        driven = [a > 0.0 for a in drives]
        conducting = [d > 0.0 for d in duties]
        v = ocv_v
        for _ in range(_MAX_REGIME_PASSES):
            a_sum = i_av
            b_sum = 0.0
            for k in range(4):
                if not conducting[k]:
                    continue
                w = omegas[k]
                if driven[k]:
                    alpha = km_tm * drives[k]
                    beta = -(k_m * off + w) * inv_tm
                else:
                    alpha = 0.0
                    beta = -w * inv_tm
                d = duties[k]
                a_sum += d * (i0 + kq_over_kt * w * w + j_over_kt * beta)
                b_sum += d * j_over_kt * alpha
            v = (ocv_v - r_int_ohm * a_sum) / (1.0 + r_int_ohm * b_sum)
            if v < 0.0:
                v = 0.0
            changed = False
            for k in range(4):
                now_driven = drives[k] * v > off
                w = omegas[k]
                if now_driven:
                    wdot = (k_m * (drives[k] * v - off) - w) * inv_tm
                else:
                    wdot = -w * inv_tm
                now_conducting = duties[k] > 0.0 and (
                    i0 + kq_over_kt * w * w + j_over_kt * wdot > 0.0
                )
                if now_driven != driven[k] or now_conducting != conducting[k]:
                    driven[k] = now_driven
                    conducting[k] = now_conducting
                    changed = True
            if not changed:
                break
        i_bat = _current(
            v, omegas, duties, drives, k_m, off, inv_tm, i0, kq_over_kt, j_over_kt, i_av
        )
        wd = [
            ((k_m * (drives[k] * v - off) if drives[k] * v > off else 0.0) - omegas[k]) * inv_tm
            for k in range(4)
        ]
        return (v, i_bat, wd[0], wd[1], wd[2], wd[3])

    return solve


def _current(
    v: float,
    omegas: Sequence[float],
    duties: Sequence[float],
    drives: Sequence[float],
    k_m: float,
    off: float,
    inv_tm: float,
    i0: float,
    kq_over_kt: float,
    j_over_kt: float,
    i_av: float,
) -> float:
    """Battery current (A) at supply voltage v, summed motor by motor."""
    total = i_av
    for k in range(4):
        w = omegas[k]
        target = k_m * (drives[k] * v - off) if drives[k] * v > off else 0.0
        wdot = (target - w) * inv_tm
        total += duties[k] * max(i0 + kq_over_kt * w * w + j_over_kt * wdot, 0.0)
    return total
