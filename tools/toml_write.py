"""A small TOML writer for the files kaylion generates (a sweep's per-flight scenarios and
vehicle files, `kaylion tune`'s firmware settings): tables, arrays of tables, strings, integers,
floats (repr, so they read back bit for bit), booleans and arrays. What `tomllib` reads from
the written text equals the mapping written (tests/tools/test_sweep.py)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps", "value_text"]


def value_text(value: Any) -> str:
    """One TOML value: inline tables for mappings inside arrays or values."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string is JSON's
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {value_text(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def _key(key: str) -> str:
    bare = key and all(c.isalnum() or c in "_-" for c in key)
    return key if bare else json.dumps(key)


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _table(lines: list[str], prefix: str, table: Mapping[str, Any]) -> None:
    subtables = []
    for key, value in table.items():
        if isinstance(value, Mapping):
            subtables.append((key, value, False))
        elif _is_table_array(value):
            subtables.append((key, value, True))
        else:
            lines.append(f"{_key(key)} = {value_text(value)}")
    for key, value, is_array in subtables:
        name = f"{prefix}{_key(key)}"
        if is_array:
            for item in value:
                lines.append("")
                lines.append(f"[[{name}]]")
                _table(lines, name + ".", item)
        else:
            lines.append("")
            lines.append(f"[{name}]")
            _table(lines, name + ".", value)


def dumps(doc: Mapping[str, Any], header: str = "") -> str:
    """The TOML text of `doc`, after `header` (comment lines, each without its '#')."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    _table(lines, "", doc)
    return "\n".join(lines).lstrip("\n") + "\n"
