"""`kaylion tune zn --axis roll|pitch|yaw [--out DIR]`: Ziegler-Nichols tuning of one attitude
loop on the emulated vehicle (tools/zn.py: a proportional-gain sweep to sustained oscillation,
the classic, Tyreus-Luyben and no-overshoot rules, and each rule's step response beside that
of the settings' own gains, Table 11.6 by default).

Writes DIR/zn_AXIS_RULE.toml for each rule: the firmware settings (the packaged ones, or
`--firmware FILE`) with the axis's gains replaced, in the settings file's format, its header
giving the fixed-point constants the firmware compiles them to; `kaylion fly --firmware FILE`
flies it. DIR/tune.json has every trial and figure; DIR/steps.png the step responses (with the
plot extra).
"""

from __future__ import annotations

import argparse
import json
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

from tools.errors import UsageError
from tools.flight import firmware_settings
from tools.scenario import SEED_MAX, load_scenario
from tools.zn import (
    AXES,
    RULES,
    TuneError,
    gain_text,
    rule_gains,
    settings_text,
    step_response,
    ultimate_gain,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="tune the attitude gains on the emulated vehicle "
                              "(Ziegler-Nichols)", description=__doc__.split("\n\n")[0])
    methods = p.add_subparsers(dest="method", metavar="METHOD")
    methods.required = True
    z = methods.add_parser("zn", help="Ziegler-Nichols: ultimate gain and period by a Kp sweep",
                           description=__doc__.split("\n\n")[0])
    z.add_argument("--axis", required=True, choices=AXES)
    z.add_argument("--out", type=Path, default=None,
                   help="output folder (default tune_AXIS)")
    z.add_argument("--firmware", default=None, metavar="FILE",
                   help="firmware settings to start from (default: the packaged ones)")
    z.add_argument("--seed", type=int, default=None, help="flight seed (default: the scenario's)")
    z.add_argument("--ideal", action="store_true", help="tune on the chapter's ideal vehicle")
    z.add_argument("--kd-hold", default=None, metavar="KD",
                   help="the derivative held during the sweep (default: the settings')")
    z.add_argument("--kp-start", type=float, default=None,
                   help="the sweep's first Kp (default: half the settings')")
    z.add_argument("--json", action="store_true", help="print the report as JSON")
    z.set_defaults(func=run)


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def run(args: argparse.Namespace) -> int:
    if args.seed is not None and not 0 <= args.seed <= SEED_MAX:
        raise UsageError(f"--seed: must be 0..{SEED_MAX}, got {args.seed}")
    if args.kd_hold is not None:
        try:
            if Fraction(args.kd_hold) < 0:
                raise ValueError
        except (ValueError, ZeroDivisionError):
            raise UsageError(f"--kd-hold: a decimal >= 0 such as 0.51, got {args.kd_hold!r}"
                             ) from None
    if args.kp_start is not None and not 0 < args.kp_start < 1e4:
        raise UsageError(f"--kp-start: must be in 0..1e4, got {args.kp_start}")
    out: Path = args.out or Path(f"tune_{args.axis}")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    base = firmware_settings(load_scenario("zn_step"), args.firmware)
    axis = args.axis
    quiet = args.json or not sys.stderr.isatty()

    def progress(trial) -> None:
        if not quiet:
            print(f"  Kp {trial.kp:8.4g}: growth {trial.growth:6.3f} per cycle"
                  + (" (lost)" if trial.crashed else ""), file=sys.stderr)

    try:
        ug = ultimate_gain(axis, args.firmware, args.seed, args.ideal, args.kp_start,
                           args.kd_hold, progress)
    except TuneError as err:
        raise UsageError(str(err)) from None
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    traces = {}
    own = base.gains(axis)
    for name, gains, path in [("settings", own, None)] + [
            (rule, tuple(gain_text(g) for g in rule_gains(ug, rule)),
             out / f"zn_{axis}_{rule}.toml") for rule in RULES]:
        figures, result = step_response(axis, None if path is None else gains, args.firmware,
                                        args.seed, args.ideal)
        if path is not None:
            settings = base.with_overrides(**{f"gains_{axis}": gains})
            header = (f"kaylion tune zn --axis {axis}: the {name} rule from Ku {ug.ku:.4g}, "
                      f"Tu {ug.tu_s:.3f} s\n(Kp sweep with Ki 0 and Kd held at "
                      f"{ug.kd_hold:g}; tools/zn.py). Fly it: kaylion fly --firmware {path}")
            path.write_text(settings_text(settings, header))
        rows.append({"gains": name, "kp": gains[0], "ki": gains[1], "kd": gains[2],
                     "file": None if path is None else str(path),
                     "setpoint_deg": figures.setpoint_deg, "rise_s": figures.rise_s,
                     "overshoot_pct": figures.overshoot_pct, "settling_s": figures.settling_s,
                     "crashed": figures.crashed})
        traces[name] = result
    report = {"axis": axis, "ku": ug.ku, "tu_s": ug.tu_s, "kd_hold": ug.kd_hold,
              "trials": [t.__dict__ for t in ug.trials], "gains": rows}
    (out / "tune.json").write_text(json.dumps(report, indent=2) + "\n")
    plot = _plot(out / "steps.png", axis, traces)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{axis}: ultimate gain Ku {ug.ku:.4g} (sustained oscillation with Ki 0 and Kd held "
          f"at {ug.kd_hold:g}), period Tu {ug.tu_s:.3f} s, from {len(ug.trials)} flights")
    print(f"step of {rows[0]['setpoint_deg']:.2f} deg at 8 s ({'zn_step'}):")
    print(f"  {'gains':14} {'Kp':>7} {'Ki':>7} {'Kd':>7} {'rise s':>7} {'overshoot %':>12} "
          f"{'settling s':>11}  file")
    for r in rows:
        label = "Table 11.6" if r["gains"] == "settings" and args.firmware is None else r["gains"]
        print(f"  {label:14} {r['kp']:>7} {r['ki']:>7} {r['kd']:>7} {_fmt(r['rise_s'], '7.2f')} "
              f"{_fmt(r['overshoot_pct'], '12.1f')} {_fmt(r['settling_s'], '11.2f')}  "
              f"{r['file'] or '(' + (args.firmware or 'the packaged settings') + ')'}"
              + ("  LOST" if r["crashed"] else ""))
    print(f"wrote {out / 'tune.json'}" + (f", {plot}" if plot else ""))
    return 0


def _plot(out: Path, axis: str, traces: dict) -> Path | None:
    from tools import plots as pl
    from tools.outcome import truth_array

    try:
        pl.require_matplotlib()
    except pl.PlotUnavailable:
        return None
    column = {"roll": "phi", "pitch": "theta", "yaw": "psi"}[axis]
    series = []
    for name, result in traces.items():
        tr = truth_array(result.truth, result.truth_columns)
        keep = tr["t"] >= 6.0
        angle = np.degrees(np.unwrap(tr[column]) if axis == "yaw" else tr[column])
        series.append(pl.Series("Table 11.6" if name == "settings" else name, tr["t"][keep],
                                angle[keep]))
    pl.plot_time_series([pl.Panel(f"{axis} (deg)", tuple(series))], out,
                        title=f"{axis} step responses: the settings' gains and the ZN rules")
    return out
