"""Battery-motor coupling: the loaded battery voltage, its current and the four rotor accelerations.

The cell's terminal voltage feeds delta = health * duty * V (plant/motor.py, eq 11.17), and the
current the motors draw (duty * I_m, I_m from torque incl. J_r Omega_dot) sags that voltage
through R_int (plant/battery.py). Both are linear in V while each motor's regime is fixed
(driven or not; conducting or clamped at zero current), so V is solved exactly for an assumed
regime, the regime re-checked at that V, and the solve repeated until it is consistent (one pass
in practice, a few when a motor crosses delta* or its current crosses zero).

Plain floats and one object holding the constants. The plant's derivative (plant/derivative.py)
solves the two usual regimes in closed form (every motor driven and drawing current: flying;
every motor off: on the ground) and hands every other regime to this iteration, which is also
the reference those closed forms are tested against (tests/plant/test_fast_step.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final

from plant.imperfections import IDEAL, Imperfections
from plant.params import VehicleParams

# (ocv_v, r_int_ohm, omegas, duties, drives) -> (v_bat, i_bat, wdot1, wdot2, wdot3, wdot4)
SupplySolver = Callable[
    [float, float, Sequence[float], Sequence[float], Sequence[float]], tuple[float, ...]
]

_MAX_REGIME_PASSES: Final = 8


class SupplyModel:
    """The exact supply solve for one vehicle's motors and battery (constants precomputed),
    each motor with its own K_m, T_m and k_Q (the build's factors, plant/imperfections.py)."""

    def __init__(self, params: VehicleParams, build: Imperfections | None = None) -> None:
        mo, ro = params.motor, params.rotor
        b = build if build is not None else IDEAL
        self.off: float = mo.delta_offset_v
        self.i0: float = mo.no_load_current_a
        self.j_over_kt: float = ro.j_r_kg_m2 / mo.k_t_nm_per_a
        self.i_av: float = params.battery.avionics_current_a
        self.k_ms: list[float] = [mo.k_m_rad_s_per_v * f for f in b.k_m]
        self.inv_tms: list[float] = [1.0 / (mo.t_m_s * f) for f in b.t_m]
        self.km_tms: list[float] = [k / (mo.t_m_s * f)
                                    for k, f in zip(self.k_ms, b.t_m, strict=True)]
        self.kq_over_kts: list[float] = [ro.k_q * f / mo.k_t_nm_per_a for f in b.k_q]

    def solve(
        self,
        ocv_v: float,
        r_int_ohm: float,
        omegas: Sequence[float],
        duties: Sequence[float],
        drives: Sequence[float],
    ) -> tuple[float, ...]:
        """(V, I_bat in A, Omega_dot x4 in rad/s^2): see `make_supply_solver`."""
        k_ms = self.k_ms
        off = self.off
        i0 = self.i0
        j_over_kt = self.j_over_kt
        kq_over_kts = self.kq_over_kts
        km_tms = self.km_tms
        inv_tms = self.inv_tms
        ws = [float(omegas[0]), float(omegas[1]), float(omegas[2]), float(omegas[3])]
        ds = [float(duties[0]), float(duties[1]), float(duties[2]), float(duties[3])]
        als = [float(drives[0]), float(drives[1]), float(drives[2]), float(drives[3])]
        # Regime guess: driven when its drive is non-zero, conducting when its duty is.
        driven = [als[0] > 0.0, als[1] > 0.0, als[2] > 0.0, als[3] > 0.0]
        conducting = [ds[0] > 0.0, ds[1] > 0.0, ds[2] > 0.0, ds[3] > 0.0]
        v = ocv_v
        for _ in range(_MAX_REGIME_PASSES):
            a_sum = self.i_av
            b_sum = 0.0
            for k in range(4):
                if not conducting[k]:
                    continue
                w = ws[k]
                if driven[k]:
                    alpha = km_tms[k] * als[k]
                    beta = -(k_ms[k] * off + w) * inv_tms[k]
                else:
                    alpha = 0.0
                    beta = -w * inv_tms[k]
                d = ds[k]
                a_sum += d * (i0 + kq_over_kts[k] * w * w + j_over_kt * beta)
                b_sum += d * j_over_kt * alpha
            v = (ocv_v - r_int_ohm * a_sum) / (1.0 + r_int_ohm * b_sum)
            if v < 0.0:
                v = 0.0
            changed = False
            for k in range(4):
                now_driven = als[k] * v > off
                w = ws[k]
                if now_driven:
                    wdot = (k_ms[k] * (als[k] * v - off) - w) * inv_tms[k]
                else:
                    wdot = -w * inv_tms[k]
                now_conducting = ds[k] > 0.0 and (
                    i0 + kq_over_kts[k] * w * w + j_over_kt * wdot > 0.0)
                if now_driven != driven[k] or now_conducting != conducting[k]:
                    driven[k] = now_driven
                    conducting[k] = now_conducting
                    changed = True
            if not changed:
                break
        # battery current summed motor by motor, and the rotor accelerations, at that V
        i_bat = self.i_av
        wd = [0.0, 0.0, 0.0, 0.0]
        for k in range(4):
            w = ws[k]
            target = k_ms[k] * (als[k] * v - off) if als[k] * v > off else 0.0
            wdot = (target - w) * inv_tms[k]
            wd[k] = wdot
            i_bat += ds[k] * max(i0 + kq_over_kts[k] * w * w + j_over_kt * wdot, 0.0)
        return (v, i_bat, wd[0], wd[1], wd[2], wd[3])


def make_supply_solver(params: VehicleParams, build: Imperfections | None = None) -> SupplySolver:
    """Build the exact supply solve for `params` (and a drawn `build`'s motors; None: ideal).

    Arguments of the returned function: ocv_v (V, or a fixed supply's voltage), r_int_ohm (0 for
    an ideal supply), omegas (rad/s), duties (MOSFET on-fraction 0..1, what the battery sees),
    drives (health * duty, what the motor sees). Returns (V, I_bat in A, Omega_dot x4 in rad/s^2).
    """
    return SupplyModel(params, build).solve
