"""The `kaylion` command line and the user-facing files: scenarios, card and truth output, reports and plots."""

from tools.native import guard as _native_guard

_native_guard()  # before any compiled module loads: a stale extension must not run
