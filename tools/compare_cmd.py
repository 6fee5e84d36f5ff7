"""`kaylion compare LOG_OR_DIR SIM_DIR [--span T0:T1] [--plot F.png] [--chirp STICK[:OUTPUT]]
[--json]`: how
well a simulated flight reproduces a recorded one (tools/compare.py: per-channel RMS error,
variance accounted for, correlation and delay; with a chirp, the frequency response and
bandwidth of both).

LOG_OR_DIR is the recorded flight: a card folder (a real OpenLog's) or a flight folder holding
sd/; SIM_DIR the emulated flight, usually `kaylion fly --replay-inputs LOG_OR_DIR --out SIM_DIR`.
A chirp's span is where its stick moves in the recorded flight, or `--window T0:T1`. `--plot` writes the overlay of every channel (and `--bode` the chirp's Bode plot), which need
the plot extra (matplotlib).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from tools.compare import chirp_response, compare_series, format_fits
from tools.errors import UsageError
from tools.log_series import card_series


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "compare", help="compare a recorded flight's log with a simulated one (RMS, VAF, "
        "correlation, delay; chirp response)", description=__doc__.split("\n\n")[0])
    p.add_argument("recorded", help="the recorded flight: a card folder or a flight folder")
    p.add_argument("simulated", help="the simulated flight's folder (or its card)")
    p.add_argument("--plot", type=Path, default=None, help="write the overlay plot (PNG)")
    p.add_argument("--span", default=None, metavar="T0:T1",
                   help="compare the records from T0 to T1 s only (default: all both have)")
    p.add_argument("--chirp", default=None, metavar="STICK[:OUTPUT]",
                   help="estimate the frequency response to a chirp on STICK (ail, ele, rud, "
                   "thr), of OUTPUT (default roll, pitch, r, m_mean)")
    p.add_argument("--window", default=None, metavar="T0:T1",
                   help="with --chirp: the chirp's span in s (default: where the stick moves)")
    p.add_argument("--bode", type=Path, default=None, help="with --chirp: write the Bode plot")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    recorded = card_series(args.recorded)
    simulated = card_series(args.simulated)
    t, pairs, fits = compare_series(recorded, simulated, span=_window(args.span, "--span"))
    report: dict = {"recorded": str(args.recorded), "simulated": str(args.simulated),
                    "seconds": float(t[-1] - t[0]), "samples": len(t),
                    "channels": [f.as_dict() for f in fits]}
    chirp = None
    if args.chirp:
        stick, _, output = args.chirp.partition(":")
        chirp = chirp_response(recorded, simulated, stick, output or None,
                               window=_window(args.window, "--window"))
        report["chirp"] = chirp.summary()
    if args.plot is not None:
        _overlay(args.plot, t, pairs, fits)
        report["plot"] = str(args.plot)
    if args.bode is not None and chirp is not None:
        _bode(args.bode, chirp)
        report["bode"] = str(args.bode)
    if args.json:
        print(json.dumps(report, indent=2, sort_keys=True))
        return 0
    print(f"compared {report['samples']} records over {report['seconds']:.1f} s: "
          f"{args.recorded} (recorded) against {args.simulated} (simulated)")
    for line in format_fits(fits):
        print(line)
    if chirp is not None:
        c = report["chirp"]
        bw = [("-" if b is None else f"{b:.2f} Hz")
              for b in (c["bandwidth_recorded_hz"], c["bandwidth_simulated_hz"])]
        print(f"chirp on {c['input']} ({c['window_s'][0]:.1f}-{c['window_s'][1]:.1f} s), "
              f"{c['output']} per {c['input']}: -3 dB at {bw[0]} recorded, {bw[1]} simulated")
        for r, s in zip(c["recorded"], c["simulated"], strict=True):
            print(f"  {r['f_hz']:5.2f} Hz: gain {r['gain']:.4g} recorded, {s['gain']:.4g} "
                  f"simulated; phase {r['phase_deg']:+.0f} / {s['phase_deg']:+.0f} deg")
    for key in ("plot", "bode"):
        if key in report:
            print(f"wrote {report[key]}")
    return 0


def _window(text: str | None, option: str) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        raise UsageError(f"{option}: expected T0:T1 in seconds, got {text!r}") from None
    if not t0 < t1:
        raise UsageError(f"{option}: T0 must be before T1, got {text!r}")
    return t0, t1


def _overlay(out: Path, t: np.ndarray, pairs: dict, fits: list) -> None:
    from tools import plots as pl

    units = {f.channel: f.unit for f in fits}
    panels = [pl.Panel(f"{name} ({units[name]})", (
        pl.Series("recorded", t, y), pl.Series("simulated", t, yhat, (("linestyle", "--"),))))
        for name, (y, yhat) in pairs.items()]
    pl.plot_time_series(panels, out, title="recorded against simulated",
                        height_per_panel_in=1.6)


def _bode(out: Path, chirp) -> None:
    from tools import plots as pl

    rec = chirp.recorded
    band = (rec.f_hz >= chirp.f_lo_hz) & (rec.f_hz <= 2 * chirp.f_lo_hz)
    ref = float(np.mean(rec.gain[band])) if band.any() else 1.0
    curves = []
    for label, fr in (("recorded", rec), ("simulated", chirp.simulated)):
        keep = (fr.f_hz >= chirp.f_lo_hz) & (fr.f_hz <= chirp.f_hi_hz)
        with np.errstate(divide="ignore"):
            curves.append(pl.BodeCurve(label, fr.f_hz[keep], 20 * np.log10(fr.gain[keep] / ref),
                                       fr.phase_deg[keep]))
    pl.plot_bode(curves, out, title=f"{chirp.output} per {chirp.input} (0 dB: the recorded "
                 f"gain over {chirp.f_lo_hz:g}-{2 * chirp.f_lo_hz:g} Hz, {ref:.4g})",
                 magnitude_lines_db=(-3.0,))
