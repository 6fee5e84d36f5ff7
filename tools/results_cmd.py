"""`kaylion results [a b c d e] [--plots DIR] [--json] [--full-endurance]`: the chapter's
results reproduced on emulated flights (tools/results.py: what is flown and computed)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from tools.errors import UsageError
from tools.results import ALL, result_a, result_b, result_c, result_d, result_e


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("results", help="reproduce the chapter's results (a)-(e)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("which", nargs="*", metavar="{a,b,c,d,e}", help="which results (default all)")
    p.add_argument("--plots", type=Path, default=None, help="write PNG figures into this folder")
    p.add_argument("--full-endurance", action="store_true",
                   help="(d): also fly the 10-minute battery_endurance scenario")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    which = args.which or list(ALL)
    unknown = [w for w in which if w not in ALL]
    if unknown:
        raise UsageError(f"results: {unknown[0]!r} is not one of {', '.join(ALL)}")
    if args.plots is not None:
        if args.plots.exists() and not args.plots.is_dir():
            raise UsageError(f"--plots {args.plots}: exists and is not a folder")
        try:
            args.plots.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise UsageError(f"--plots {args.plots}: cannot make the folder: "
                             f"{err.strerror or err}") from err
    out: dict[str, Any] = {}
    for w in which:
        if w == "a":
            out["a"] = result_a(args.plots)
        elif w == "b":
            out["b"] = result_b(args.plots)
        elif w == "c":
            out["c"] = result_c(args.plots)
        elif w == "d":
            out["d"] = result_d(args.full_endurance)
        elif w == "e":
            out["e"] = result_e()
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for key, r in out.items():
        print(f"({key}) " + ", ".join(f"{k}={_fmt(v)}" for k, v in r.items() if k != "result"))
    return 0


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, list) and all(isinstance(d, dict) for d in v):
        return "[" + "; ".join(", ".join(f"{k} {_fmt(x)}" for k, x in d.items()) for d in v) + "]"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)
