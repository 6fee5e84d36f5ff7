"""Phase margins of KayLion's attitude loops, for choosing the gain-unit scale of Table 11.6.

    python -m tools.loop_margins [--delay-ms 0 5 8 10] [--scales 1 1/2 1/4 1/8 1/16 1/32]

Linearised about hover from the vehicle file: each axis is a double integrator driven through
the motor's first-order lag (eq 11.17, 11.26) by the firmware's PID (Table 11.6 gains, read as
V of motor input per rad, times the scale), with a pure delay standing for the time from the
VN-100's sample to the new motor command (packet on the wire, the loop's work, the PWM and ESC
update). Roll/pitch: the moment arm of eq 11.13; yaw: the drag torque of 11.13 plus the rotors'
spin-up reaction (11.16), with the spin convention the simulator uses (plant.dynamics). Prints
the crossover frequency and phase margin per scale and delay.
"""

from __future__ import annotations

import argparse
import math
import sys
from fractions import Fraction

import numpy as np

import plant
from firmware_model.settings import FirmwareSettings
from plant.dynamics import spin_sign


def margins(open_loop, w: np.ndarray) -> tuple[float, float] | None:
    """(crossover rad/s, phase margin deg) of the first unity-gain crossing, or None."""
    g = open_loop(1j * w)
    mag = np.abs(g)
    below = np.nonzero(mag < 1.0)[0]
    if below.size == 0 or below[0] == 0:
        return None
    i = below[0]
    pm = (180.0 + math.degrees(float(np.angle(g[i])))) % 360.0
    return float(w[i]), pm if pm <= 180.0 else pm - 360.0


def axis_models(params, spin: str = "eq_11_13"):
    rb, ro, mo = params.rigid_body, params.rotor, params.motor
    w0 = params.hover_omega_rad_s
    km, tm = mo.k_m_rad_s_per_v, mo.t_m_s
    lever = math.sqrt(2.0) / 2.0 * rb.arm_length_m
    jr = ro.j_r_kg_m2 * spin_sign(spin)
    # rad/s^2 per volt of +-u on every motor, as the mixer applies an axis command
    roll = 4 * lever * 2 * ro.k_t * w0 * km / rb.jxx_kg_m2
    pitch = 4 * lever * 2 * ro.k_t * w0 * km / rb.jyy_kg_m2

    def act(s):
        return 1.0 / (tm * s + 1.0)

    return {
        "roll": lambda s: roll * act(s),
        "pitch": lambda s: pitch * act(s),
        # drag torque 2 k_Q W dW plus the reaction J_r dW/dt (its sign set by the spin)
        "yaw": lambda s: 4 * (2 * ro.k_q * w0 - jr * s) * km * act(s) / rb.jzz_kg_m2,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.loop_margins", description=__doc__)
    parser.add_argument("--delay-ms", type=float, nargs="+", default=[0.0, 5.0, 8.0, 10.0])
    parser.add_argument("--scales", nargs="+", default=["1", "1/2", "1/4", "1/8", "1/16", "1/32"])
    parser.add_argument("--spin", choices=("eq_11_13", "as_printed"), default="eq_11_13")
    args = parser.parse_args(argv)
    try:
        scales = [Fraction(s) for s in args.scales]
    except (ValueError, ZeroDivisionError):
        print("loop_margins: --scales takes ratios such as 1/16", file=sys.stderr)
        return 2
    params = plant.load_vehicle()
    settings = FirmwareSettings.load()
    models = axis_models(params, args.spin)
    w = np.logspace(-2, 3, 50_000)
    print(f"spin convention {args.spin}; firmware scales: roll/pitch "
          f"{settings.roll_pitch_output_scale}, yaw {settings.yaw_output_scale}")
    print(f"{'axis':6} {'scale':>6} " + " ".join(f"{'delay ' + format(d, 'g') + ' ms':>22}"
                                                for d in args.delay_ms))
    for axis, plant_tf in models.items():
        kp, ki, kd = (float(Fraction(g)) for g in settings.gains(axis))
        for k in scales:
            cells = []
            for d in args.delay_ms:
                delay = d * 1e-3

                def loop(s, kk=float(k), delay=delay, plant_tf=plant_tf, kp=kp, ki=ki, kd=kd):
                    return kk * (kp + ki / s + kd * s) * plant_tf(s) / s**2 * np.exp(-s * delay)

                m = margins(loop, w)
                cells.append("no crossover".rjust(22) if m is None
                             else f"wc {m[0]:6.1f} PM {m[1]:+6.1f}".rjust(22))
            print(f"{axis:6} {str(k):>6} " + " ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
