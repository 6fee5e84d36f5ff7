"""The CLI's start: what every `kaylion` command imports before it runs (its error types and
parsers) leaves out the heavy scipy subpackages, which took 2 s of each command's start."""

import subprocess
import sys


def test_the_cli_starts_without_scipy_stats_signal_or_optimize():
    code = ("import sys, tools.cli as c; c.user_errors(); c.build_parser(); "
            "print(sorted(m for m in ('scipy.stats', 'scipy.signal', 'scipy.optimize') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout
