"""The codec fuzz run under coverage.py: branch coverage of each decoder module.

    python -m tools.fuzz_codecs --coverage [--seconds S] [...]     (which runs this module)

coverage.py traces Python bytecode, so a module compiled by mypyc (protocols/ppm.py and
protocols/vn100/fixed.py are, in setup.py's NATIVE_MODULES) would count as never run. This
module refuses to measure unless KAYLION_NATIVE=0 made tools/native.py load every compiled
module from its source; `tools.fuzz_codecs --coverage` sets it. Coverage starts before the first
decoder module is imported (this module imports none at the top), so definitions count as run,
as they are.

Prints the fuzz run's table, then per module of protocols/: statements and branches, how many
ran, and the branch coverage (coverage.py's "percent covered", statements and branches
together, and branches alone).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

__all__ = ["main", "module_coverage", "DECODER_MODULES"]

# The modules whose decoders the fuzz targets are (encoders share some of them: their lines
# count too, and are mostly not run by a decoder fuzz).
DECODER_MODULES = ("protocols/crc.py", "protocols/logrecord.py", "protocols/openlog.py",
                   "protocols/pctx.py", "protocols/ppm.py", "protocols/vn100/ascii.py",
                   "protocols/vn100/binary.py", "protocols/vn100/framer.py",
                   "protocols/vn100/registers.py")


def module_coverage(report_json: dict) -> list[tuple[str, int, int, int, int]]:
    """(module file, statements, statements run, branches, branches taken) per file of a
    coverage.py JSON report, in file order."""
    rows = []
    for name, entry in sorted(report_json["files"].items()):
        s = entry["summary"]
        rows.append((name, s["num_statements"], s["covered_lines"], s["num_branches"],
                     s["covered_branches"]))
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if os.environ.get("KAYLION_NATIVE") != "0":
        print("kaylion fuzz: coverage needs the pure sources: run `python -m tools.fuzz_codecs "
              "--coverage` (or set KAYLION_NATIVE=0)", file=sys.stderr)
        return 2
    try:
        import coverage
    except ImportError:
        print("kaylion fuzz: coverage.py is not installed (pip install -e '.[test]')",
              file=sys.stderr)
        return 2
    root = Path(__file__).resolve().parent.parent
    cov = coverage.Coverage(branch=True, source=[str(root / "protocols")], data_file=None)
    cov.start()
    from tools import fuzz_codecs  # the decoders are imported from here on, traced

    code = fuzz_codecs.main(argv)
    cov.stop()
    from tools.native import status

    compiled = [m for m in status().compiled if m.startswith("protocols")]
    if compiled:  # the guard found them loaded before it could swap them: nothing measured
        print(f"kaylion fuzz: compiled modules ran ({', '.join(compiled)}): no coverage",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "coverage.json"
        cov.json_report(outfile=str(out))
        rows = module_coverage(json.loads(out.read_text()))
    print(f"\nbranch coverage, pure Python (coverage.py {coverage.__version__}):")
    print(f"{'module':34} {'stmts':>6} {'run':>6} {'branches':>9} {'taken':>6} {'branch %':>9}")
    for name, stmts, run, branches, taken in rows:
        rel = Path(name).resolve()
        shown = rel.relative_to(root) if rel.is_relative_to(root) else rel
        if str(shown) not in DECODER_MODULES:
            continue
        pct = 100 * taken / branches if branches else 100.0
        print(f"{str(shown):34} {stmts:6d} {run:6d} {branches:9d} {taken:6d} {pct:8.1f} %")
    return code


if __name__ == "__main__":
    sys.exit(main())
