"""`kaylion identify thrust BENCH.csv` and `kaylion identify motor STEP.csv`: rotor and motor
constants from bench data (tools/identify.py), with confidence intervals and residuals.

thrust: columns omega_rad_s, thrust_N, torque_Nm; prints k_T and k_Q (eqs 11.23, 11.24).
motor: columns t_s, input, omega_rad_s through one or more input steps; prints K_m, the offset
delta* and T_m of eq. 11.17. `--json` prints the figures as one JSON object; `--toml OUT`
writes them as a fragment of the vehicle file; `--plot F.png` (motor) the fit over the data.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tools.identify import (
    MOTOR_COLUMNS,
    THRUST_COLUMNS,
    MotorFit,
    ThrustFit,
    fit_motor,
    fit_thrust,
    motor_response,
    read_bench_csv,
    vehicle_fragment,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "identify", help="fit k_T, k_Q (thrust bench) or K_m, delta*, T_m (motor steps)",
        description=__doc__.split("\n\n")[0])
    kinds = p.add_subparsers(dest="kind", metavar="KIND")
    kinds.required = True
    for kind, columns, help_text in (
            ("thrust", THRUST_COLUMNS, "k_T, k_Q from thrust and torque against omega^2"),
            ("motor", MOTOR_COLUMNS, "K_m, delta*, T_m of eq. 11.17 from input steps")):
        k = kinds.add_parser(kind, help=help_text,
                             description=f"{help_text}; CSV columns: {', '.join(columns)}")
        k.add_argument("csv", type=Path, help=f"bench CSV with columns {','.join(columns)}")
        k.add_argument("--json", action="store_true", help="print the fit as JSON")
        k.add_argument("--toml", type=Path, default=None, metavar="OUT",
                       help="write a vehicle-file fragment with the fitted values")
        if kind == "motor":
            k.add_argument("--plot", type=Path, default=None, help="plot the fit (PNG)")
        k.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    how = f"kaylion identify {args.kind} {args.csv.name}"
    if args.kind == "thrust":
        data = read_bench_csv(args.csv, THRUST_COLUMNS)
        fit: ThrustFit | MotorFit = fit_thrust(data["omega_rad_s"], data["thrust_N"],
                                               data["torque_Nm"], str(args.csv))
    else:
        data = read_bench_csv(args.csv, MOTOR_COLUMNS)
        fit = fit_motor(data["t_s"], data["input"], data["omega_rad_s"], str(args.csv))
    report = fit.as_dict()
    if args.toml is not None:
        args.toml.write_text(vehicle_fragment(fit, how))
        report["toml"] = str(args.toml)
    if getattr(args, "plot", None) is not None and isinstance(fit, MotorFit):
        _plot(args.plot, data, fit)
        report["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=True))
        return 0
    if isinstance(fit, ThrustFit):
        print(f"{args.csv}: {fit.samples} points, lines through the origin against omega^2")
        for name, est, unit, rms, r2, runit in (
                ("k_T", fit.k_t, "N/(rad/s)^2", fit.thrust_residual_rms_n, fit.thrust_r2, "N"),
                ("k_Q", fit.k_q, "N m/(rad/s)^2", fit.torque_residual_rms_nm, fit.torque_r2,
                 "N m")):
            print(f"  {name} = {est.value:.5g} {unit}  (95 % CI {est.ci_low:.5g}.."
                  f"{est.ci_high:.5g}; residual RMS {rms:.3g} {runit}, R^2 {r2:.5f})")
    else:
        print(f"{args.csv}: {fit.samples} samples, eq. 11.17 by least squares")
        for name, est, unit in (("K_m", fit.k_m, "rad/s per unit of input"),
                                ("delta*", fit.offset, "(input units)"), ("T_m", fit.t_m, "s")):
            print(f"  {name} = {est.value:.5g} {unit}  (95 % CI {est.ci_low:.5g}.."
                  f"{est.ci_high:.5g})")
        print(f"  residuals: RMS {fit.residual_rms_rad_s:.3g} rad/s, max "
              f"{fit.residual_max_rad_s:.3g} rad/s")
    for key in ("toml", "plot"):
        if key in report:
            print(f"wrote {report[key]}")
    return 0


def _plot(out: Path, data: dict, fit: MotorFit) -> None:
    from tools import plots as pl

    t = data["t_s"]
    model = motor_response(t, data["input"], fit.k_m.value, fit.offset.value, fit.t_m.value,
                           fit.omega0)
    pl.plot_time_series([
        pl.Panel("input", (pl.Series("input", t, data["input"]),)),
        pl.Panel("omega (rad/s)", (pl.Series("measured", t, data["omega_rad_s"]),
                                   pl.Series("eq. 11.17 fit", t, model, (("linestyle", "--"),)))),
        pl.Panel("residual (rad/s)", (pl.Series("measured - fit", t, fit.residuals),))],
        out, title="motor step response and the eq. 11.17 fit")
