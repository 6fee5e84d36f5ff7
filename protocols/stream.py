"""What a sans-IO stream framer yields besides good frames: garbage, as data."""

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BadData:
    """Bytes a framer could not turn into a frame, with the reason.

    `raw` is exactly the bytes skipped, so that good frames plus bad data account for every
    byte fed (nothing is lost silently).
    """

    raw: bytes
    reason: str
