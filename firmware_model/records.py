"""Value records built on every loop tick: equality, hash and repr from their field names.

The tick path builds several small values per tick (PID states, setpoints, mixer output, IMU
sample, tick record). As frozen dataclasses each costs about 3 us to build even compiled (the
generated __init__ runs as Python and sets every field through object.__setattr__); as plain
classes with their own __init__, compiled by mypyc (setup.py), about 0.07 us. Subclasses
write that __init__ and name their fields in `_fields`; they are values by convention (nothing
assigns to a field after __init__).
"""

from __future__ import annotations

from typing import ClassVar


class Record:
    """Base of the tick-path values: ==, hash and repr over `_fields`, in order."""

    _fields: ClassVar[tuple[str, ...]] = ()

    def values(self) -> tuple[object, ...]:
        """The field values, in `_fields` order."""
        return tuple(getattr(self, name) for name in self._fields)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        assert isinstance(other, Record)
        return self.values() == other.values()

    def __hash__(self) -> int:
        return hash(self.values())

    def __repr__(self) -> str:
        inner = ", ".join(f"{name}={getattr(self, name)!r}" for name in self._fields)
        return f"{type(self).__name__}({inner})"
