"""Synthetic bench data from a vehicle file, for trying `kaylion identify` and for its tests:

    python -m tools.bench_synth --out DIR [--seed N] [--vehicle F.toml]

writes DIR/bench_thrust.csv (omega_rad_s, thrust_N, torque_Nm: 12 speeds from 500 to 2,200
rad/s, eqs 11.10, 11.11 with the file's k_T, k_Q, plus 1 % and 2 mN / 5 uN m of noise) and
DIR/bench_motor_step.csv (t_s, input, omega_rad_s at 1 kHz: input steps 2.4 -> 3.2 -> 2.0 ->
4.0 V, eq. 11.17 with the file's K_m, T_m and the fitted delta*, integrated finely by
plant/motor.py's `omega_dot_rad_s2`, plus 10 rad/s of speed-sensor noise). The noise levels
are ESTIMATES of a hobby bench (a load cell of a few mN, an optical tachometer).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import plant
from plant.motor import omega_dot_rad_s2

THRUST_NOISE_FRACTION = 0.01
THRUST_NOISE_N = 0.002
TORQUE_NOISE_NM = 5e-6
SPEED_NOISE_RAD_S = 10.0
STEPS_V = ((0.0, 2.4), (0.6, 3.2), (1.2, 2.0), (1.8, 4.0))
STEP_RECORD_S = 2.4
SAMPLE_HZ = 1000
SUBSTEPS = 10


def thrust_table(params, rng: np.random.Generator) -> np.ndarray:
    omega = np.linspace(500.0, 2200.0, 12)
    ro = params.rotor
    thrust = ro.k_t * omega ** 2
    torque = ro.k_q * omega ** 2
    thrust = thrust * (1 + THRUST_NOISE_FRACTION * rng.standard_normal(12)) \
        + THRUST_NOISE_N * rng.standard_normal(12)
    torque = torque * (1 + THRUST_NOISE_FRACTION * rng.standard_normal(12)) \
        + TORQUE_NOISE_NM * rng.standard_normal(12)
    return np.column_stack([omega, thrust, torque])


def motor_steps(params, rng: np.random.Generator) -> np.ndarray:
    mo = params.motor
    n = int(STEP_RECORD_S * SAMPLE_HZ)
    t = np.arange(n) / SAMPLE_HZ
    u = np.array([next(v for t0, v in reversed(STEPS_V) if ti >= t0) for ti in t])
    w = mo.k_m_rad_s_per_v * max(u[0] - mo.delta_offset_v, 0.0)  # settled at the first input
    h = 1.0 / SAMPLE_HZ / SUBSTEPS
    omega = np.empty(n)
    for i in range(n):
        omega[i] = w
        for _ in range(SUBSTEPS):  # RK4 of eq. 11.17 with the input held over the sample
            k1 = omega_dot_rad_s2(w, u[i], mo.k_m_rad_s_per_v, mo.delta_offset_v, mo.t_m_s)
            k2 = omega_dot_rad_s2(w + h / 2 * k1, u[i], mo.k_m_rad_s_per_v, mo.delta_offset_v,
                                  mo.t_m_s)
            k3 = omega_dot_rad_s2(w + h / 2 * k2, u[i], mo.k_m_rad_s_per_v, mo.delta_offset_v,
                                  mo.t_m_s)
            k4 = omega_dot_rad_s2(w + h * k3, u[i], mo.k_m_rad_s_per_v, mo.delta_offset_v,
                                  mo.t_m_s)
            w += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.column_stack([t, u, omega + SPEED_NOISE_RAD_S * rng.standard_normal(n)])


def write(out: Path, seed: int = 1, vehicle: str | None = None) -> tuple[Path, Path]:
    params = plant.load_vehicle(vehicle)
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    thrust_path, motor_path = out / "bench_thrust.csv", out / "bench_motor_step.csv"
    np.savetxt(thrust_path, thrust_table(params, rng), delimiter=",", fmt="%.6g",
               header="omega_rad_s,thrust_N,torque_Nm", comments="")
    np.savetxt(motor_path, motor_steps(params, rng), delimiter=",", fmt="%.6g",
               header="t_s,input,omega_rad_s", comments="")
    return thrust_path, motor_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench_synth", description=__doc__)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--vehicle", default=None)
    args = parser.parse_args(argv)
    for path in write(args.out, args.seed, args.vehicle):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
