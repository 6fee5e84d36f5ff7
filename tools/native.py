"""Which of the emulator's modules run compiled (mypyc), and the guard that never runs a stale one.

setup.py compiles the hot modules and writes tools/native_build.json: the sha256 of each source
it compiled (or why it compiled nothing). `guard()` runs when the `tools` package is first
imported (so before every kaylion command and tools script imports a compiled module) and from
the test suite's conftest; firmware_model/, plant/ and protocols/ stay free of it (no I/O there). It compares the
manifest with the sources on disk; if any differ (a source edited after `pip install -e .`), or
KAYLION_NATIVE=0 is set, it puts a finder first on sys.meta_path that loads every listed module
from its .py, all of them together (mypyc's compiled modules call each other directly, so mixing
a stale compiled module with a fresh source one is not safe). It warns once, on stderr, when
sources are stale. `status()` says what is running, for `kaylion bench` and the tests.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

MANIFEST = Path(__file__).with_name("native_build.json")
ROOT = Path(__file__).resolve().parent.parent
_PACKAGES = ("firmware_model", "plant", "protocols", "tools", "hil_bridge")


@dataclass(frozen=True)
class NativeStatus:
    """What runs: `compiled` modules from their extensions, or pure Python and why."""

    compiled: tuple[str, ...]
    built: tuple[str, ...]  # modules the manifest says were compiled
    pure_reason: str | None

    @property
    def label(self) -> str:
        """One line for reports: 'mypyc: 14 modules compiled' or 'pure Python (reason)'."""
        if self.compiled:
            return f"mypyc: {len(self.compiled)} modules compiled"
        return f"pure Python ({self.pure_reason})"


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Loads the named modules from their .py even where an extension module shadows them."""

    def __init__(self, names: frozenset[str]) -> None:
        self.names = names

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in self.names:
            return None
        source = _source_path(fullname)
        return importlib.util.spec_from_file_location(fullname, source)


_STATUS: list[NativeStatus] = []


def _source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def _extension_present(module: str) -> bool:
    base = ROOT.joinpath(*module.split("."))
    return any(base.with_name(base.name + suffix).exists()
               for suffix in importlib.machinery.EXTENSION_SUFFIXES)


def _read_manifest() -> tuple[dict[str, str], str | None]:
    try:
        data = json.loads(MANIFEST.read_text())
        modules = data["modules"]
        reason = data.get("pure_reason")
    except FileNotFoundError:
        return {}, "no native build recorded (tools/native_build.json is missing)"
    except (OSError, ValueError, KeyError, TypeError) as err:
        return {}, f"tools/native_build.json unreadable: {err}"
    if not isinstance(modules, dict):
        return {}, "tools/native_build.json: 'modules' is not a table"
    return {str(k): str(v) for k, v in modules.items()}, reason


def _stale(modules: dict[str, str]) -> list[str]:
    out = []
    for name, digest in sorted(modules.items()):
        try:
            actual = hashlib.sha256(_source_path(name).read_bytes()).hexdigest()
        except OSError:
            actual = ""
        if actual != digest or not _extension_present(name):
            out.append(name)
    return out


def guard() -> NativeStatus:
    """Decide once per process whether the compiled modules may run (module docstring)."""
    if _STATUS:
        return _STATUS[0]
    modules, reason = _read_manifest()
    built = tuple(sorted(modules))
    status = NativeStatus(built, built, None)
    if not modules:
        status = NativeStatus((), (), reason or "nothing compiled")
    elif os.environ.get("KAYLION_NATIVE", "1") == "0":
        status = NativeStatus((), built, "KAYLION_NATIVE=0")
    else:
        stale = _stale(modules)
        if stale:
            status = NativeStatus((), built, f"sources changed since the native build: "
                                             f"{', '.join(stale[:3])}"
                                             f"{' ...' if len(stale) > 3 else ''}")
            print(f"kaylion: {status.pure_reason}; running them as pure Python (slower). "
                  "Rebuild with `pip install -e .`.", file=sys.stderr)
    if not status.compiled and built:
        loaded = [m for m in built if m in sys.modules]
        if loaded:  # imported before the guard ran: cannot be swapped any more
            status = NativeStatus(tuple(loaded), built, status.pure_reason)
        sys.meta_path.insert(0, _SourceFinder(frozenset(built)))
    _STATUS.append(status)
    return status


def status() -> NativeStatus:
    """What `guard` decided, with `compiled` narrowed to the modules actually loaded compiled."""
    st = guard()
    compiled = tuple(sorted(
        name for name, mod in list(sys.modules.items())
        if name.split(".")[0] in _PACKAGES
        and str(getattr(mod, "__file__", "")).endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))))
    return NativeStatus(compiled, st.built, st.pure_reason if not compiled else None)
