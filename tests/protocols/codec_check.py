"""One helper that checks parse, build and size of a codec together (STYLE.md Tests)."""

from collections.abc import Callable


def check_codec(
    build: Callable[[object], bytes],
    parse: Callable[[bytes], object],
    value: object,
    wire: bytes | None = None,
    size: int | None = None,
) -> bytes:
    """build(value) == wire (if given), len == size (if given), parse(build(value)) == value."""
    data = build(value)
    if wire is not None:
        assert data == wire, f"built {data!r}, expected {wire!r}"
    if size is not None:
        assert len(data) == size, f"built {len(data)} bytes, expected {size}"
    assert parse(data) == value, f"parse(build(v)) = {parse(data)!r}, expected {value!r}"
    return data
