"""PPM (CPPM / SumPPM) pulse trains: channel widths <-> edge trains, and a receiver-side decoder.

Spec: WIRE_FORMATS §3 [PPMGEN] generator conventions (22.5 ms frame, 300 us separator,
configurable polarity), [PCTX] (idles high, 0.3 ms low separators), [DT] (DelTang SumPPM is
always 7 channels; one output idles high, the other idles low), and the flight-controller decoding
table [MW RX.cpp], [BF rx_pwm.c], [AP AP_RCProtocol_PPMSum.cpp].

Encoding. A channel "width" is the edge-to-edge period between two same-direction edges
(separator + gap), which is what every receiver in §3 measures. A frame of n channels is n+1
separator pulses; separator k starts at t0 + sum(widths[:k]); the line then stays at its idle
level until the next frame starts at t0 + frame_ns. The sync gap (edge-to-edge) is therefore
frame_ns - sum(widths).

Decoding (`PpmEdgeDecoder`) works on edge times alone and does not know the encoder's frame
length: it measures periods between successive edges of one direction (rising by default, as
MultiWii INT0 RISING and Betaflight's rising-edge input capture do; either direction gives the
same widths). A period above the sync threshold ends a frame. The three presets are the
decoders as their sources have them, each pulse judged as it arrives:

- `ARDUPILOT_RULES` (the default), `AP_RCProtocol_PPMSum::process_pulse` at ArduPilot 083c2710
  (libraries/AP_RCProtocol/AP_RCProtocol_PPMSum.cpp): a width >= 2700 us ends the frame, which
  is published if it holds at least 5 channels (MIN_RCIN_CHANNELS, lines 33-40); a width in
  700..2300 us exclusive is stored and advances the channel counter, any other width is skipped
  and the counter stays (lines 52-59): a frame with one bad pulse is published with the later
  channels shifted down one place, not dropped ("drop"); the 18th stored channel
  (MAX_RCIN_CHANNELS) publishes the frame at once and waits for the next sync (lines 63-66).
- `BETAFLIGHT_RULES`, `ppmEdgeCallback` at Betaflight 0094ad7e (src/main/drivers/rx/rx_pwm.c): a
  delta > 2700 us ends the frame; 750 < delta < 2250 us is stored while fewer than 12 are
  (PPM_IN_MAX_NUM_CHANNELS); any other pulse stops tracking until the next sync ("reject"). At
  each sync the pulse count is compared with the previous frame's: equal and 4..12, the
  stable-frame counter counts up to PPM_STABLE_FRAMES_REQUIRED_COUNT (25) and only on the sync
  after that sets `numChannels`; different, the counter goes back to 0 but `numChannels` is
  kept (`else { stableFramesSeenCount = 0; }`). A frame is published when its count equals
  `numChannels` and it was tracked throughout (`if (pulseIndex == numChannels && tracking)`).
  So the first frame is published at the 27th complete frame of one count, and once the count
  is locked a glitch frame costs only itself.
- `MULTIWII_RULES`, `rxInt` at MultiWii e957a70 (RX.cpp lines 274-299, def.h lines 1860-1866):
  diff > 3000 us sets the channel to 0; 900 < diff < 2200 us is stored if the channel is below
  RC_CHANS (12 in a SERIAL_SUM_PPM build), any other pulse is not stored but the channel still
  advances ("skip"; its value is None here, MultiWii keeps the previous one). MultiWii has no
  minimum count, and its counter starts at 0 at boot: it stores pulses before it has seen a
  gap, where this decoder waits for the first gap (a frame is what lies between two gaps).

Additions of ours, stated here: two consecutive edges of the same level (a lost edge) or edge
times going backwards drop the frame being assembled and wait for the next sync gap; this is
what an input-capture ISR that toggles its edge selection would see as a wrong-direction edge.
Such a lost frame counts, for Betaflight's stable-frame rule, as a frame of another count.
"""

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Final

from protocols.edges import Edge
from protocols.errors import BuildError

NS_PER_US: Final = 1000


@dataclass(frozen=True, slots=True)
class PpmFormat:
    """How a PPM generator lays out a frame (all times integer ns)."""

    frame_ns: int = 22_500_000  # [PPMGEN] PPM_FrLen 22500 us
    separator_ns: int = 300_000  # [PPMGEN] PPM_PulseLen 300 us; [PCTX] 0.3 ms
    idle_high: bool = True  # True: idles high, low separators (PCTx, one DelTang output)
    channels: int = 7  # [DT] SumPPM is always 7 channels (Rx31d)

    def __post_init__(self) -> None:
        for name in ("frame_ns", "separator_ns", "channels"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise BuildError(f"PpmFormat.{name} must be a positive int, got {value!r}")

    @property
    def idle_level(self) -> int:
        return 1 if self.idle_high else 0


RX31D_FORMAT: Final = PpmFormat()
"""DelTang Rx31d as assumed: 7 channels, 22.5 ms frame [UNCONFIRMED: Rx31d frame period and
separator length were not found; [PPMGEN]'s common values are used], idles high."""


def _width_ns(width_us: object) -> int:
    # `object`, not int | Fraction: a float or str must reach the BuildError below, also when
    # compiled (mypyc would refuse it at the call with a TypeError)
    if type(width_us) is int:  # the common case, without building a Fraction
        return width_us * NS_PER_US
    if isinstance(width_us, bool) or not isinstance(width_us, int | Fraction):
        raise BuildError(f"channel width must be an int or Fraction of us, got {width_us!r}")
    ns = Fraction(width_us) * NS_PER_US
    if ns.denominator != 1:
        raise BuildError(f"channel width {width_us} us is not a whole number of ns")
    return int(ns)


def encode_frame(widths_us: Sequence[int | Fraction], fmt: PpmFormat, t0_ns: int) -> list[Edge]:
    """Edges of one frame starting at `t0_ns` (the leading edge of the first separator).

    `widths_us` must have exactly `fmt.channels` entries, each longer than the separator; the
    frame must leave a sync gap longer than the separator (sum(widths) + separator < frame).
    """
    active = 1 - fmt.idle_level
    return [Edge(t, active ^ (j & 1)) for j, t in enumerate(frame_edge_times(widths_us, fmt, t0_ns))]


def frame_edge_times(widths_us: Sequence[int | Fraction], fmt: PpmFormat,
                     t0_ns: int) -> list[int]:
    """`encode_frame` as a pin's bulk form: the times (ns) of its edges, the first to the
    active level (1 - `fmt.idle_level`) and each later one a change of level."""
    if len(widths_us) != fmt.channels:
        raise BuildError(f"expected {fmt.channels} channel widths, got {len(widths_us)}")
    widths = [_width_ns(w) for w in widths_us]
    for i, w in enumerate(widths):
        if w <= 0:
            raise BuildError(f"channel {i + 1} width must be positive, got {w} ns")
        if w <= fmt.separator_ns:
            raise BuildError(
                f"channel {i + 1} width {w} ns is not longer than the {fmt.separator_ns} ns separator"
            )
    if sum(widths) + fmt.separator_ns >= fmt.frame_ns:
        raise BuildError(
            f"channels take {sum(widths)} ns + {fmt.separator_ns} ns separator, "
            f"no sync gap left in a {fmt.frame_ns} ns frame"
        )
    sep = fmt.separator_ns
    times: list[int] = []
    t = t0_ns
    for width in widths:
        times.append(t)
        times.append(t + sep)
        t += width
    times.append(t)
    times.append(t + sep)
    return times


def encode_stream(
    frames: Iterable[Sequence[int | Fraction]], fmt: PpmFormat, t0_ns: int
) -> list[Edge]:
    """Edges of consecutive frames, frame k starting at t0_ns + k * fmt.frame_ns."""
    edges: list[Edge] = []
    for k, widths in enumerate(frames):
        edges.extend(encode_frame(widths, fmt, t0_ns + k * fmt.frame_ns))
    return edges


@dataclass(frozen=True, slots=True)
class PpmDecodeRules:
    """A receiver's decoding rules (us). Width bounds are exclusive, as in all three FCs."""

    sync_gap_us: int = 2700  # [AP] width >= 2700 us ends the frame
    sync_inclusive: bool = True  # [AP] >=; [MW] and [BF] use >
    min_width_us: int = 700  # [AP] 700 < w
    max_width_us: int = 2300  # [AP] w < 2300
    min_channels: int = 5  # [AP] MIN_RCIN_CHANNELS
    max_channels: int = 18  # [AP] MAX_RCIN_CHANNELS (32 in some versions)
    # What an out-of-range pulse does: "drop" skips it without advancing the channel ([AP]);
    # "skip" stores no value for that channel but advances ([MW]); "reject" stops taking
    # pulses until the next sync and the frame is not published ([BF] tracking = false).
    invalid_pulse: str = "drop"
    # A pulse past max_channels: "publish" publishes the frame when the last channel is stored
    # and waits for sync ([AP]); "reject" as an invalid pulse ([BF]); "truncate" keeps the
    # first max_channels ([MW] stores only chan < RC_CHANS).
    overflow: str = "publish"
    # Betaflight's PPM_STABLE_FRAMES_REQUIRED_COUNT: with n > 0, a frame is published only once
    # its channel count is locked, n + 2 frames of one count in a row, and a glitch frame does
    # not unlock it (module docstring); 0 publishes any frame that passes the other rules.
    stable_frames: int = 0
    expected_channels: int | None = None  # if set, any other count is rejected

    def __post_init__(self) -> None:
        if self.invalid_pulse not in ("drop", "reject", "skip"):
            raise BuildError(
                f"invalid_pulse must be 'drop', 'reject' or 'skip', got {self.invalid_pulse!r}"
            )
        if self.overflow not in ("publish", "reject", "truncate"):
            raise BuildError(f"overflow must be publish/reject/truncate, got {self.overflow!r}")
        if not 0 <= self.min_width_us < self.max_width_us <= self.sync_gap_us:
            raise BuildError("need 0 <= min_width_us < max_width_us <= sync_gap_us")
        if not 1 <= self.min_channels <= self.max_channels:
            raise BuildError("need 1 <= min_channels <= max_channels")
        if self.stable_frames < 0:
            raise BuildError("need stable_frames >= 0")


ARDUPILOT_RULES: Final = PpmDecodeRules()
"""[AP AP_RCProtocol_PPMSum.cpp @083c2710]: >= 2700 us sync, 700 < w < 2300 stored (any other
width skipped, the channel not advanced), published with 5..18 channels."""

BETAFLIGHT_RULES: Final = PpmDecodeRules(
    sync_gap_us=2700,
    sync_inclusive=False,
    min_width_us=750,
    max_width_us=2250,
    min_channels=4,
    max_channels=12,
    invalid_pulse="reject",
    overflow="reject",
    stable_frames=25,
)
"""[BF rx_pwm.c @0094ad7e `ppmEdgeCallback`]: > 2700 us sync, 750 < w < 2250
(PPM_IN_MIN/MAX_CHANNEL_PULSE_US), at most 12 pulses (PPM_IN_MAX_NUM_CHANNELS), any other pulse
discards the frame; the channel count (4..12) locked after 25 stable frames
(PPM_STABLE_FRAMES_REQUIRED_COUNT) and kept through glitches."""

MULTIWII_RULES: Final = PpmDecodeRules(
    sync_gap_us=3000,
    sync_inclusive=False,
    min_width_us=900,
    max_width_us=2200,
    min_channels=1,
    max_channels=12,
    invalid_pulse="skip",
    overflow="truncate",
)
"""[MW RX.cpp `rxInt` @e957a70]: > 3000 us sync, 900 < diff < 2200 stored, others skipped with
the channel still advancing, the first RC_CHANS = 12 channels kept (def.h: 12 when
SERIAL_SUM_PPM is defined, 8 only for parallel PWM receivers). No minimum count."""

DEFAULT_RULES: Final = ARDUPILOT_RULES


@dataclass(frozen=True, slots=True)
class PpmFrame:
    """A decoded frame: `t_ns` is the first measured edge of the frame (end of the sync gap).

    `widths_ns[i]` is channel i+1's edge-to-edge period in ns, or None where the rules skip an
    invalid pulse (MultiWii keeps the previous value there).
    """

    t_ns: int
    widths_ns: tuple[int | None, ...]

    @property
    def widths_us(self) -> tuple[Fraction | None, ...]:
        return tuple(None if w is None else Fraction(w, NS_PER_US) for w in self.widths_ns)


@dataclass(frozen=True, slots=True)
class PpmRejected:
    """A frame the rules dropped (the BadData of an edge stream): when, why, what was measured."""

    t_ns: int
    reason: str
    widths_ns: tuple[int, ...]


class PpmEdgeDecoder:
    """Sans-IO PPM decoder over edges; `feed(edges)` yields PpmFrame or PpmRejected.

    A frame is complete when the period after its last channel exceeds the sync threshold, so it
    is published when the next frame's first measured edge arrives, or earlier via `idle(t_ns)`
    (the line has had no edge up to t_ns; a receiver's timeout knows this).
    """

    def __init__(self, rules: PpmDecodeRules = DEFAULT_RULES, measure_level: int = 1) -> None:
        if measure_level not in (0, 1):
            raise BuildError(
                f"measure_level must be 0 (falling) or 1 (rising), got {measure_level!r}"
            )
        self.rules = rules
        self.measure_level = measure_level
        self.reset()

    def reset(self) -> None:
        self.frames = 0
        self.rejected = 0
        self.edges_seen = 0
        self.reject_reasons: dict[str, int] = {}
        self._last_level: int | None = None
        self._last_t: int | None = None
        self._last_measured: int | None = None
        self._synced = False
        self._frame_t: int | None = None
        self._widths: list[int] = []  # every period measured in the frame (for a rejection)
        self._values: list[int | None] = []  # the channels the rules keep
        self._bad: str | None = None
        # Betaflight's numChannelsPrevFrame, stableFramesSeenCount and numChannels (-1: none)
        self._prev_count = -1
        self._stable_seen = 0
        self._locked_count = -1

    def _is_sync(self, period_ns: int) -> bool:
        limit = self.rules.sync_gap_us * NS_PER_US
        return period_ns >= limit if self.rules.sync_inclusive else period_ns > limit

    def _reject(self, t_ns: int, reason: str, widths: Sequence[int]) -> PpmRejected:
        self.rejected += 1
        self.reject_reasons[reason] = self.reject_reasons.get(reason, 0) + 1
        return PpmRejected(t_ns, reason, tuple(widths))

    def _new_frame(self, t_ns: int | None) -> None:
        self._frame_t, self._widths, self._values, self._bad = t_ns, [], [], None

    def _pulse(self, period: int) -> PpmFrame | PpmRejected | None:
        """One channel period of the frame being assembled, judged as it arrives; returns a
        frame when the rules publish it at once ([AP] at max_channels)."""
        rules = self.rules
        self._widths.append(period)
        if self._bad is not None:  # [BF] not tracking until the next sync
            return None
        valid = rules.min_width_us * NS_PER_US < period < rules.max_width_us * NS_PER_US
        if not valid and rules.invalid_pulse != "skip":
            if rules.invalid_pulse == "reject":
                self._bad = "pulse out of range"
            return None  # "drop": not stored, the channel not advanced
        values = self._values
        if len(values) >= rules.max_channels:
            if rules.overflow == "reject":
                self._bad = "too many channels"
            return None  # "truncate" keeps the first max_channels ("publish" published them)
        values.append(period if valid else None)
        if rules.overflow == "publish" and len(values) == rules.max_channels:
            out = self._close_frame()
            self._synced = False  # wait for a sync gap
            return out
        return None

    def _close_frame(self) -> PpmFrame | PpmRejected | None:
        """The frame being assembled ends (its sync gap was seen); judge and publish it."""
        rules = self.rules
        t, widths, values, bad = self._frame_t, self._widths, self._values, self._bad
        self._new_frame(None)
        if t is None:
            return None
        count = len(values)
        if rules.stable_frames > 0:
            # [BF] ppmEdgeCallback's sync branch, in its order
            if count == self._prev_count and rules.min_channels <= count <= rules.max_channels:
                if self._stable_seen < rules.stable_frames:
                    self._stable_seen += 1
                else:
                    self._locked_count = count
            else:
                self._stable_seen = 0
            self._prev_count = count
            if bad is not None:
                return self._reject(t, bad, widths)
            if count != self._locked_count:
                return self._reject(t, "channel count not locked" if self._locked_count < 0
                                    else "channel count is not the locked one", widths)
        else:
            if bad is not None:
                return self._reject(t, bad, widths)
            if count < rules.min_channels:
                return self._reject(t, "too few channels", widths)
        if rules.expected_channels is not None and count != rules.expected_channels:
            return self._reject(t, "unexpected channel count", widths)
        self.frames += 1
        return PpmFrame(t, tuple(values))

    def _lose_sync(self, t_ns: int, reason: str) -> Iterator[PpmFrame | PpmRejected]:
        if self._frame_t is not None:
            yield self._reject(self._frame_t, reason, self._widths)
            # a lost frame is, to the stable-frame rule, a frame of another count
            self._stable_seen, self._prev_count = 0, -1
        elif self._synced:
            self.reject_reasons[reason] = self.reject_reasons.get(reason, 0) + 1
        self._synced = False
        self._new_frame(None)

    def feed(self, edges: Iterable[Edge]) -> Iterator[PpmFrame | PpmRejected]:
        """Consume edges in time order; yield every frame completed or rejected."""
        for edge in edges:
            self.edges_seen += 1
            if not isinstance(edge, Edge) or edge.level not in (0, 1):
                yield from self._lose_sync(self._last_t or 0, "malformed edge")
                continue
            if self._last_t is not None and edge.t_ns < self._last_t:
                yield from self._lose_sync(edge.t_ns, "edge time went backwards")
                self._last_measured = None
            elif self._last_level is not None and edge.level == self._last_level:
                yield from self._lose_sync(edge.t_ns, "missing edge")
                # Periods spanning the lost edge are meaningless; measure afresh.
                self._last_measured = None
            self._last_t, self._last_level = edge.t_ns, edge.level
            if edge.level != self.measure_level:
                continue
            if self._last_measured is None:
                self._last_measured = edge.t_ns
                continue
            period = edge.t_ns - self._last_measured
            self._last_measured = edge.t_ns
            if self._is_sync(period):
                if self._synced:
                    out = self._close_frame()
                    if out is not None:
                        yield out
                self._synced = True
                self._new_frame(edge.t_ns)
                continue
            if not self._synced:
                continue
            out = self._pulse(period)
            if out is not None:
                yield out
            elif len(self._widths) > 4 * self.rules.max_channels + 64:
                yield from self._lose_sync(edge.t_ns, "no sync gap")

    def idle(self, t_ns: int) -> Iterator[PpmFrame | PpmRejected]:
        """No edge arrived up to `t_ns`: complete the pending frame if that is a sync gap."""
        if self._synced and self._last_measured is not None and self._frame_t is not None:
            if self._is_sync(t_ns - self._last_measured):
                out = self._close_frame()
                if out is not None:
                    yield out
                # Stay synced: the next measured edge ends this gap and starts a frame.


def edges_from_bytes(data: bytes) -> list[Edge]:
    """Deterministic edge train from arbitrary bytes, for fuzzing decoders.

    Each pair of bytes is a 16-bit interval in units of 100 ns (0..6.5 ms, so both channel-like
    and sync-like periods occur); the level alternates, except that a set top bit of the first
    byte repeats the previous level (a lost edge) or, for 0xFFFF, steps time backwards.
    """
    edges: list[Edge] = []
    t, level = 0, 1
    for i in range(0, len(data) - 1, 2):
        raw = (data[i] << 8) | data[i + 1]
        if raw == 0xFFFF:
            t -= 1000
        else:
            t += (raw & 0x7FFF) * 100 if raw & 0x8000 else raw * 100
        if not raw & 0x8000:
            level = 1 - level
        edges.append(Edge(t, level))
    return edges


def _fuzz_decode(rules: PpmDecodeRules) -> Callable[[bytes], object]:
    def run(data: bytes) -> object:
        decoder = PpmEdgeDecoder(rules)
        out = list(decoder.feed(edges_from_bytes(data)))
        out.extend(decoder.idle(10**12))
        return out

    return run


def fuzz_targets() -> dict[str, Callable[[bytes], object]]:
    """Decoders that must only raise ProtocolError subclasses on any input bytes."""
    return {
        "ppm.ardupilot": _fuzz_decode(ARDUPILOT_RULES),
        "ppm.betaflight": _fuzz_decode(BETAFLIGHT_RULES),
        "ppm.multiwii": _fuzz_decode(MULTIWII_RULES),
    }
