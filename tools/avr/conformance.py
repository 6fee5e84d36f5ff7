"""Conformance of the Python firmware model against avr-gcc + simavr, kernel by kernel.

What it checks (issue 6): each firmware kernel of `firmware_model/` has a C twin in
`tools/avr/kl_<kernel>.c`, the same algorithm integer for integer. This module generates input
vectors (a seeded numpy Generator with edge cases mixed in, plus the vectors of a recorded
flight when `tests/data/avr_flight_vectors.jsonl` exists), runs the C kernel over all of them
in one simavr run (tools/avr/bench.py), and compares per vector:

- outputs: the bytes the C kernel wrote against the Python model's outputs in the same
  layout, bit-exact;
- cycles: what the model charges for that call (the Python kernel run with a CycleMeter, read
  back from the meter: never derived from the measurement) against the simavr count between
  the bench markers less the bench's own empty bracket. Limit: 10 % of the measured cycles.

Interrupt handlers: the bench calls the compiled ISR (its real prologue, body, epilogue and
RETI, as avr-gcc emits them for the vector) with a plain CALL, never through simavr's interrupt
machinery, because simavr counts interrupt entry about 4 cycles short (WIRE_FORMATS §4
[BENCH]). The hardware's entry differs from a CALL (4 cycles) by response 4 + vector JMP 3,
so ISR_ENTRY_EXTRA_CYCLES = 3 is added to each measurement from the datasheet (p.35). The same
method on the minimal counter++ ISR gives the 35-cycle total counted from its disassembly
(tools/avr/calibrate.py, isr_entry_exit = 30 + the 5-cycle body).

`python3 -m tools.avr.conformance --table` prints the README table in Markdown, then per row
the per-path breakdown; `--profile` adds where the cycles go (function, instruction class),
`--costs PATH` charges the model from a candidate cost table. Exit status 0 when every row is
bit-exact and within 10 %, 1 otherwise, 2 when a tool is missing or fails.

Recorded-flight vector file (JSON lines, one vector per line):
    {"kernel": "pid", "kp_q16": .., "ki_q20": .., "kd_q16": .., "i_limit_mv": .., "out_limit_mv": ..,
     "wrap_angle": false, "i_acc": .., "setpoint_cdeg": .., "angle_cdeg": .., "rate_mrad_s": ..}
    {"kernel": "mixer", "vbat_mv": .., "throttle_mv": .., "roll_mv": .., "pitch_mv": ..,
     "yaw_mv": .., "armed": true}
    {"kernel": "ppm", "event": "capture", "icr1": ..}  /  {"kernel": "ppm", "event": "poll", "now_ticks": ..}
    {"kernel": "vn100", "hex": "fa0128..."}   (1..41 UART bytes seen by one IMU task run)
    {"kernel": "logger", "form": "text", "seq": .., "values": [t_ms, roll, ..., flags]}
(PPM events and VN-100 chunks are streams: they run in recorded order after the generated
stream, so their state carries on from it.)
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import tempfile
from binascii import crc_hqx
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.cycles import CostTable, CycleMeter
from firmware_model.errors import CostTableError, FirmwareModelError
from firmware_model.fixedpoint import CTYPE_RANGES
from firmware_model.logger import FlightLogger
from firmware_model.mixer import Mixer, MixerConfig
from firmware_model.pid import PidAxis, PidGains, PidLimits, PidState, gains_from_decimal
from firmware_model.ppm_decoder import PpmDecoder
from firmware_model.settings import load_settings
from firmware_model.vn100_rx import Vn100BinaryReceiver
from protocols.logrecord import DEFAULT_LAYOUT
from tools.avr.bench import (
    AvrBenchError,
    ProfileLine,
    missing_tools,
    profile_kernel,
    run_bench,
    source_path,
)

REPO_ROOT = Path(__file__).resolve().parents[2]
FLIGHT_VECTORS = REPO_ROOT / "tests" / "data" / "avr_flight_vectors.jsonl"
CYCLE_TOLERANCE = 0.10
DEFAULT_VECTORS = 3000
DEFAULT_SEED = 20240611

_S32_MAX = 0x7FFF_FFFF


class ConformanceError(Exception):
    """The harness was misused: no vectors, too many, or a vector its bench cannot carry."""


# The largest gains pid.gains_from_decimal accepts (its s32 overflow checks), in Q units.
KP_Q16_MAX = _S32_MAX // 18000
KD_Q16_MAX = _S32_MAX // 32767
KI_Q20_MAX = (_S32_MAX - (1023 << 20)) // 18000


# --------------------------------------------------------------------------------------------
# Vectors


@dataclass(frozen=True)
class PidVector:
    """One pid_step call: gains, limits, incoming integral (Q20 mV) and the three inputs."""

    gains: PidGains
    limits: PidLimits
    i_acc: int
    setpoint_cdeg: int
    angle_cdeg: int
    rate_mrad_s: int


@dataclass(frozen=True)
class MixVector:
    """One mix call: nominal battery (mV) and the four commands (mV)."""

    vbat_mv: int
    throttle_mv: int
    roll_mv: int
    pitch_mv: int
    yaw_mv: int
    armed: bool = True


def _edge_or_uniform(rng: np.random.Generator, lo: int, hi: int, edges: Sequence[int],
                     p_edge: float = 0.15) -> int:
    """A uniform integer in lo..hi, or (with probability p_edge) one of the edge cases."""
    if edges and rng.random() < p_edge:
        return int(edges[int(rng.integers(len(edges)))])
    return int(rng.integers(lo, hi, endpoint=True))


_S16_EDGES = (-32768, -32767, -18001, -18000, -17999, -1, 0, 1, 17999, 18000, 18001, 32767)
_TABLE_11_6 = (("1.60", "2.45", "0.51"), ("4.00", "0.75", "0.10"))


def flight_pid_configs() -> list[tuple[PidGains, PidLimits]]:
    """(gains, limits) of the roll, pitch and yaw PIDs exactly as flight_firmware.py builds them from
    the packaged kaylion_firmware.toml."""
    st = load_settings()
    return [
        (gains_from_decimal(*st.gains(axis), loop_hz=st.loop_hz, scale=st.output_scale(axis)),
         PidLimits(st.pid_i_limit_mv, st.pid_out_limit_mv, axis == "yaw"))
        for axis in ("roll", "pitch", "yaw")
    ]


def pid_vectors(rng: np.random.Generator, n: int) -> list[PidVector]:
    """`n` pid_step vectors: the flight's configured axes, Table 11.6 and random legal gains,
    saturation, integral clamp, wrap."""
    flight = flight_pid_configs()
    out: list[PidVector] = []
    for _ in range(n):
        kind = rng.random()
        if kind < 0.3:
            # the flight's own configuration: kaylion_firmware.toml gains, scales and limits
            gains, limits = flight[int(rng.integers(len(flight)))]
        elif kind < 0.5:
            kp, ki, kd = _TABLE_11_6[int(rng.integers(2))]
            gains = gains_from_decimal(kp, ki, kd, loop_hz=int(rng.choice([50, 100, 200])))
        else:
            gains = PidGains(
                _edge_or_uniform(rng, 0, KP_Q16_MAX, (0, KP_Q16_MAX)),
                _edge_or_uniform(rng, 0, KI_Q20_MAX, (0, KI_Q20_MAX)),
                _edge_or_uniform(rng, 0, KD_Q16_MAX, (0, KD_Q16_MAX)),
            )
        if kind >= 0.3:
            limits = PidLimits(
                i_limit_mv=_edge_or_uniform(rng, 1, 1023, (1, 1023)),
                out_limit_mv=_edge_or_uniform(rng, 1, 32767, (1, 32767)),
                wrap_angle=bool(rng.random() < 0.3),
            )
        i_lim = limits.i_limit_mv << 20
        i_acc = _edge_or_uniform(rng, -i_lim, i_lim, (-i_lim, 0, i_lim))
        if rng.random() < 0.5:
            # near level: small errors and rates, the flight's usual operating point
            sp = int(rng.integers(-3000, 3001))
            ang = int(np.clip(sp + rng.integers(-500, 501), -32768, 32767))
            rate = int(rng.integers(-2000, 2001))
        else:
            sp = _edge_or_uniform(rng, -32768, 32767, _S16_EDGES)
            ang = _edge_or_uniform(rng, -32768, 32767, _S16_EDGES)
            rate = _edge_or_uniform(rng, -32768, 32767, _S16_EDGES)
        out.append(PidVector(gains, limits, i_acc, sp, ang, rate))
    return out


def mix_vectors(rng: np.random.Generator, n: int) -> list[MixVector]:
    """`n` mixer vectors: both clamps, throttle reduction, disarmed, and commands up to the
    int16_t limits (sums far outside int16_t: the C sums are int32_t, kl_mixer.c)."""
    out: list[MixVector] = []
    for _ in range(n):
        vbat = _edge_or_uniform(rng, 1000, 5000, (1000, 3700, 5000))
        span = int(rng.choice([200, 2000, 6000, 32767]))
        out.append(MixVector(
            vbat_mv=vbat,
            throttle_mv=_edge_or_uniform(rng, -2000, 7000, (-32768, -1, 0, vbat, vbat + 1, 32767)),
            roll_mv=_edge_or_uniform(rng, -span, span, (-32768, 32767)),
            pitch_mv=_edge_or_uniform(rng, -span, span, (-32768, 32767)),
            yaw_mv=_edge_or_uniform(rng, -span, span, (-32768, 32767)),
            armed=bool(rng.random() > 0.03),
        ))
    return out


# --------------------------------------------------------------------------------------------
# Kernels: byte layout of each bench (tools/avr/bench_<name>.c) and the model's side


def _pid_encode(v: PidVector) -> bytes:
    g, lim = v.gains, v.limits
    return struct.pack("<iiiihBihhh", g.kp_q16, g.ki_q20, g.kd_q16, lim.i_limit_mv << 20,
                       lim.out_limit_mv, int(lim.wrap_angle), v.i_acc, v.setpoint_cdeg,
                       v.angle_cdeg, v.rate_mrad_s)


def _pid_model(v: PidVector, costs: CostTable) -> tuple[bytes, int, str]:
    meter = CycleMeter(costs)
    axis = PidAxis(v.gains, v.limits, meter)
    axis.state = PidState(i_acc=v.i_acc)
    axis.step(v.setpoint_cdeg, v.angle_cdeg, v.rate_mrad_s)
    s = axis.state
    path = "wrap" if v.limits.wrap_angle else "clamp"
    return (struct.pack("<ihhhh", s.i_acc, s.p_mv, s.i_mv, s.d_mv, s.u_mv), meter.total,
            f"pid:{path}")


def _mix_k_q16(vbat_mv: int) -> int:
    return MixerConfig(vbat_mv).compare_k_q16


def _mix_encode(v: MixVector) -> bytes:
    return struct.pack("<hhhhhhB", v.vbat_mv, _mix_k_q16(v.vbat_mv), v.throttle_mv, v.roll_mv,
                       v.pitch_mv, v.yaw_mv, int(v.armed))


def _mix_model(v: MixVector, costs: CostTable) -> tuple[bytes, int, str]:
    meter = CycleMeter(costs)
    mixer = Mixer(MixerConfig(v.vbat_mv), meter)
    o = mixer(v.throttle_mv, v.roll_mv, v.pitch_mv, v.yaw_mv, v.armed)
    return (struct.pack("<4h4BiB", *o.motor_mv, *o.compare, o.throttle_mv, int(o.saturated)),
            meter.total, "mixer" if v.armed else "mixer_disarmed")


@dataclass(frozen=True)
class PpmEvent:
    """One PPM decoder event: a capture (ICR1 value, Timer1 ticks) or a poll (u32 ticks)."""

    kind: str  # "capture" or "poll"
    value: int


# Hardware interrupt entry the bench cannot run as a call: the bench enters the ISR with CALL
# (4 cycles, counted by simavr) where the chip spends response 4 + vector JMP 3 (ATmega328P
# datasheet p.35, WIRE_FORMATS §4). The ISR's own prologue, epilogue and RETI run in the bench.
ISR_ENTRY_EXTRA_CYCLES = 4 + 3 - 4

# Edge cases of the generated stream, in Timer1 ticks (= us): the kaylion_firmware.toml
# [ppm] limits. ppm_events() does not read the settings so the stream stays fixed if they
# change; the model and kl_ppm.c both take the settings (flight_ppm_decoder, ppm_defines).
PPM_SYNC_TICKS, PPM_MIN_TICKS, PPM_MAX_TICKS = 2700, 750, 2250


def ppm_events(rng: np.random.Generator, n: int, channels: int = 7) -> list[PpmEvent]:
    """A PPM edge stream with polls every 5 ms: good frames of `channels` pulses, limit
    pulses, bad counts, noise, dropouts (some longer than the 65.536 ms Timer1 wrap) and a
    u32 clock wrap."""
    out: list[PpmEvent] = []
    t = int(rng.choice([0, int(rng.integers(0, 1 << 32)), (1 << 32) - 3_000_000]))
    next_poll = t + 5000

    def edge(period: int) -> None:
        nonlocal t, next_poll
        t += period
        while t >= next_poll:
            out.append(PpmEvent("poll", next_poll & 0xFFFF_FFFF))
            next_poll += 5000
        out.append(PpmEvent("capture", t & 0xFFFF))

    limits = (PPM_MIN_TICKS, PPM_MIN_TICKS + 1, PPM_MAX_TICKS - 1, PPM_MAX_TICKS)
    while len(out) < n:
        kind = rng.random()
        if kind < 0.55:
            widths = [int(w) for w in rng.integers(1000, 2001, channels)]
        elif kind < 0.7:
            widths = [int(rng.choice(limits)) if rng.random() < 0.5 else int(rng.integers(760, 2240))
                      for _ in range(channels)]
        elif kind < 0.8:
            bad = channels + int(rng.choice([-2, -1, 1, 2]))
            widths = [int(w) for w in rng.integers(1000, 2001, max(bad, 1))]
        elif kind < 0.9:
            widths = [int(w) for w in rng.integers(1, 3000, int(rng.integers(1, 12)))]
        else:
            widths = []
        for w in widths:
            edge(w)
        gap = int(rng.choice([2700, 2701, int(rng.integers(2701, 12000))]))
        if rng.random() < 0.04:
            gap = int(rng.integers(60_000, 300_000))  # dropout, may alias over the wrap
        edge(gap)
    return out[:n]


def _ppm_encode(e: PpmEvent) -> bytes:
    if e.kind == "capture":
        return struct.pack("<BH", 0, e.value)
    return struct.pack("<BI", 1, e.value)


def flight_ppm_decoder(costs: CostTable, channels: int | None = None) -> PpmDecoder:
    """The PPM decoder exactly as flight_firmware.py builds it from the packaged kaylion_firmware.toml
    (with `channels` instead of its channel count when given: the calibration's builds)."""
    st = load_settings()
    return PpmDecoder(
        f_cpu_hz=st.f_cpu_hz, timer1_prescaler=st.timer1_prescaler,
        channels=st.ppm_channels if channels is None else channels,
        sync_gap_us=st.ppm_sync_gap_us, min_pulse_us=st.ppm_min_pulse_us,
        max_pulse_us=st.ppm_max_pulse_us, loss_timeout_ms=st.ppm_loss_timeout_ms, costs=costs)


def ppm_defines(channels: int | None = None) -> tuple[tuple[str, str], ...]:
    """kl_ppm.c's compile-time constants from the same settings (one source of truth)."""
    dec = flight_ppm_decoder(CostTable.load(), channels)
    if dec.ticks_to_us(1000) != 1000:
        raise ConformanceError(
            "kl_ppm.c is written for 1 Timer1 tick = 1 us (8 MHz, /8); "
            f"the settings give {dec.ticks_to_us(1000)} us per 1000 ticks")
    return (("KL_BENCH", "1"), ("KL_PPM_CHANNELS", str(dec.n_channels)),
            ("SYNC_TICKS", f"{dec.sync_ticks}u"), ("MIN_TICKS", f"{dec.min_ticks}u"),
            ("MAX_TICKS", f"{dec.max_ticks}u"), ("LOSS_TICKS", f"{dec.loss_ticks}UL"))


def _ppm_model_for(channels: int | None
                   ) -> Callable[[CostTable], Callable[[PpmEvent], tuple[bytes, int, str]]]:
    def factory(costs: CostTable) -> Callable[[PpmEvent], tuple[bytes, int, str]]:
        return _ppm_model(costs, channels)
    return factory


def _ppm_model(costs: CostTable, channels: int | None = None
               ) -> Callable[[PpmEvent], tuple[bytes, int, str]]:
    dec = flight_ppm_decoder(costs, channels)
    n = dec.n_channels
    state_fmt = f"<BBBH{n}H{n}HBB{n}HIB"

    def step(e: PpmEvent) -> tuple[bytes, int, str]:
        if e.kind == "capture":
            had_last, was_synced, ok = dec.have_last, dec.synced, dec.frames_ok
            period = (e.value - dec.last_icr) & 0xFFFF
            cycles = dec.capture(e.value)
            if not had_last:
                path = "first"
            elif period > dec.sync_ticks:
                path = ("sync_accept" if dec.frames_ok > ok
                        else "sync_reject" if was_synced else "sync_unsynced")
            elif not was_synced:
                path = "unsynced"
            else:
                path = "store" if dec.synced else "reject"
            row = f"ppm_isr:{path}"
        else:
            new_frame, was_lost = dec.frame_counter != dec.seen_counter, dec.lost
            cycles = dec.poll(e.value)
            path = ("new_frame" if new_frame else "loss" if dec.lost and not was_lost
                    else "idle_lost" if was_lost else "idle")
            row = f"ppm_poll:{path}"
        state = struct.pack(
            state_fmt, int(dec.have_last), int(dec.synced), dec.index, dec.last_icr,
            *dec.work, *dec.frame_ticks, dec.frame_counter, dec.seen_counter,
            *dec.channels_us, dec.last_frame_ticks, int(dec.lost))
        return state, cycles, row

    return step


# The DEFAULT_LAYOUT ctypes after seq (protocols/logrecord.py), as kl_log_rec_t packs them.
LOG_CTYPES: tuple[str, ...] = tuple(f.ctype for f in DEFAULT_LAYOUT[1:])
_LOG_STRUCT = {"u8": "B", "s8": "b", "u16": "H", "s16": "h", "u32": "I", "s32": "i"}
_LOG_FMT = "<H" + "".join(_LOG_STRUCT[t] for t in LOG_CTYPES)


@dataclass(frozen=True)
class LogVector:
    """One log record: form ("text" or "bin"), the logger's seq, the layout's other values."""

    form: str
    seq: int
    values: tuple[int, ...]


def log_vectors(rng: np.random.Generator, n: int) -> list[LogVector]:
    """`n` records, text and binary, every field uniform over its ctype or an edge value."""
    out = []
    for _ in range(n):
        vals = []
        for t in ("u16", *LOG_CTYPES):
            lo, hi = CTYPE_RANGES[t]
            vals.append(_edge_or_uniform(rng, lo, hi, (lo, hi, 0, 1, -1 if lo < 0 else 9, 10),
                                         p_edge=0.3))
        out.append(LogVector("bin" if rng.random() < 0.5 else "text", vals[0], tuple(vals[1:])))
    return out


def _log_encode(v: LogVector) -> bytes:
    return bytes([1 if v.form == "bin" else 0]) + struct.pack(_LOG_FMT, v.seq, *v.values)


def _log_model(costs: CostTable) -> Callable[[LogVector], tuple[bytes, int, str]]:
    loggers = {form: FlightLogger("default", form, 1, costs) for form in ("text", "bin")}

    def step(v: LogVector) -> tuple[bytes, int, str]:
        lg = loggers[v.form]
        lg.seq = v.seq
        record, cycles = lg.format(v.values)
        return record, cycles, f"log_{v.form}"

    return step


VN_HEADER = bytes((0xFA, 0x01, 0x28, 0x01))  # sync, Common group, fields 0x0128 LE
VN_MAX_CHUNK = 41  # < one packet: at most one packet completes per chunk (bench_vn100.c)


@dataclass(frozen=True)
class VnChunk:
    """UART bytes arriving between two runs of the IMU task (1..41 bytes)."""

    data: bytes


def _vn_float_bits(rng: np.random.Generator, scale: int) -> int:
    """A float32 field: in range, saturating s16, |f * S| >= 2^31, edges, specials."""
    r = rng.random()
    if r < 0.6:  # in range after scaling: angles, rates, accelerations
        x = np.float32(rng.uniform(-400.0, 400.0) if rng.random() < 0.5 else rng.normal(0, 3))
        return int(np.array(x, dtype=np.float32).view(np.uint32))
    if r < 0.75:  # saturating s16, inside int32 and beyond it (__fixsfsi's INT32_MIN)
        x = np.float32(rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(2.5, 12.0))
        return int(np.array(x, dtype=np.float32).view(np.uint32))
    if r < 0.85:  # near a rounding or truncation edge: k / scale, k +- 2 ulp
        x = np.float32(int(rng.integers(-40000, 40000)) / float(scale))
        return (int(np.array(x, dtype=np.float32).view(np.uint32))
                + int(rng.integers(-2, 3))) & 0xFFFF_FFFF
    # +-0, subnormals, +-2^31 / S, NaN, +-inf, a product overflowing to inf, any bit pattern
    return int(rng.choice([0, 0x8000_0000, 0x0000_0001, 0x807F_FFFF, 0x7FC0_0000, 0xFFC0_0001,
                           0x7F80_0000, 0xFF80_0000, 0x7F7F_FFFF,
                           int(np.array(np.float32(2.0**31 / scale)).view(np.uint32)),
                           int(rng.integers(0, 1 << 32)), int(rng.integers(0, 1 << 32))]))


VN_SCALES = (100, 100, 100, 1000, 1000, 1000, 100, 100, 100)  # yaw pitch roll p q r ax ay az


def vn_packet(payload: bytes) -> bytes:
    """A 0x0128 packet around a 36-byte payload, CRC-16/XMODEM MSB first (WIRE_FORMATS §1.1)."""
    body = VN_HEADER[1:] + payload
    return VN_HEADER[:1] + body + crc_hqx(body, 0).to_bytes(2, "big")


def vn_chunks(rng: np.random.Generator, n: int) -> list[VnChunk]:
    """A byte stream of good packets, CRC and header corruption, false syncs and garbage,
    cut into `n` chunks of 1..41 bytes."""
    stream = bytearray()
    out: list[VnChunk] = []
    pos = 0
    while len(out) < n:
        if pos + VN_MAX_CHUNK <= len(stream):
            k = int(rng.integers(1, VN_MAX_CHUNK + 1))
            out.append(VnChunk(bytes(stream[pos:pos + k])))
            pos += k
            continue
        payload = b"".join(_vn_float_bits(rng, sc).to_bytes(4, "little") for sc in VN_SCALES)
        pkt = bytearray(vn_packet(payload))
        r = rng.random()
        if r < 0.1:
            pkt[int(rng.integers(4, len(pkt)))] ^= 1 << int(rng.integers(8))  # CRC failure
        elif r < 0.15:
            pkt[int(rng.integers(1, 4))] ^= 0x10  # header mismatch
        elif r < 0.2:
            pkt[int(rng.integers(4, 40))] = 0xFA  # a false sync inside (and a CRC failure)
        elif r < 0.25:
            pkt = pkt[: int(rng.integers(1, len(pkt)))]  # truncated
        if rng.random() < 0.15:
            garbage = rng.integers(0, 256, int(rng.integers(1, 30))).astype(np.uint8).tobytes()
            stream += garbage if rng.random() < 0.7 else VN_HEADER + garbage
        stream += pkt
    return out


def _vn_encode(c: VnChunk) -> bytes:
    if not 1 <= len(c.data) <= VN_MAX_CHUNK:
        raise ConformanceError(
            f"vn100 chunk of {len(c.data)} bytes; the bench takes 1..{VN_MAX_CHUNK}")
    return bytes([len(c.data)]) + c.data


def _vn_model(costs: CostTable) -> Callable[[VnChunk], tuple[bytes, int, str]]:
    rx = Vn100BinaryReceiver(0x01, 0x0128, costs)

    def step(c: VnChunk) -> tuple[bytes, int, str]:
        before = (rx.crc_failures, rx.header_failures)
        cycles, samples, _ = rx.feed(c.data)
        out = struct.pack("<4H", rx.good & 0xFFFF, rx.crc_failures & 0xFFFF,
                          rx.header_failures & 0xFFFF, rx.bytes_skipped & 0xFFFF)
        if samples:
            if len(samples) != 1:
                raise ConformanceError("a vn100 chunk completed more than one packet")
            sm = samples[0]
            out += b"\x01" + struct.pack("<9h", sm.yaw, sm.pitch, sm.roll, sm.p, sm.q, sm.r,
                                         sm.ax, sm.ay, sm.az)
        else:
            out += b"\x00"
        failed = (rx.crc_failures, rx.header_failures) != before
        path = "packet" if samples else "resync" if failed else "bytes"
        return out, cycles, f"vn100_rx:{path}"

    return step


def _stateless(fn: Callable[[Any, CostTable], tuple[bytes, int, str]]
               ) -> Callable[[CostTable], Callable[[Any], tuple[bytes, int, str]]]:
    def factory(costs: CostTable) -> Callable[[Any], tuple[bytes, int, str]]:
        return lambda v: fn(v, costs)
    return factory


@dataclass(frozen=True)
class Kernel:
    """A C kernel, its bench, and the model it is compared with.

    `model(costs)` returns a function called on the vectors in order (kernels with state keep
    it between calls) giving (expected output bytes, cycles the model charged, "row:path"):
    the table row, and the code path taken (for the per-path breakdown and calibration).
    """

    name: str
    sources: tuple[str, ...]  # file names: the bench's (tools/avr/), the kernel's (tools/avr_firmware/)
    encode: Callable[[Any], bytes]
    model: Callable[[CostTable], Callable[[Any], tuple[bytes, int, str]]]
    generate: Callable[[np.random.Generator, int], list[Any]]
    what: str
    defines: tuple[tuple[str, str], ...] = ()
    # per row: cycles added to the measurement for hardware the bench cannot run as a call
    added_cycles: tuple[tuple[str, int], ...] = ()
    added_note: str = ""


def ppm_kernel(channels: int | None = None) -> Kernel:
    """The PPM kernel: the settings' channel count, or `channels` (calibration builds)."""
    dec = flight_ppm_decoder(CostTable.load(), channels)
    return Kernel(
        "ppm", ("bench_ppm.c", "kl_ppm.c"), _ppm_encode, _ppm_model_for(channels),
        partial(ppm_events, channels=dec.n_channels),
        "PPM TIMER1_CAPT ISR + main-loop poll (ppm_decoder.PpmDecoder)",
        defines=ppm_defines(channels),
        added_cycles=(("ppm_isr", ISR_ENTRY_EXTRA_CYCLES),),
        added_note=(f"ppm_isr: measured = simavr cycles of CALL + ISR (prologue, body, epilogue, "
                    f"RETI) + {ISR_ENTRY_EXTRA_CYCLES} (response 4 + JMP 3 - CALL 4, datasheet); "
                    "simavr's own interrupt entry (about 4 cycles short) is never used"),
    )


KERNELS: dict[str, Kernel] = {
    "pid": Kernel("pid", ("bench_pid.c", "kl_pid.c"), _pid_encode, _stateless(_pid_model),
                  pid_vectors, "fixed-point PID step (pid.pid_step)"),
    "mixer": Kernel("mixer", ("bench_mixer.c", "kl_mixer.c"), _mix_encode,
                    _stateless(_mix_model), mix_vectors, "X mixer + compare values (mixer.mix)"),
    "logger": Kernel("logger", ("bench_logger.c", "kl_logger.c"), _log_encode, _log_model,
                     log_vectors, "log record formatter, text and binary (logger.FlightLogger)"),
    "vn100": Kernel("vn100", ("bench_vn100.c", "kl_vn100.c"), _vn_encode, _vn_model, vn_chunks,
                    "VN-100 binary receiver + CRC-16 + float->fixed (vn100_rx.Vn100BinaryReceiver)"),
    "ppm": ppm_kernel(),
}


# --------------------------------------------------------------------------------------------
# Recorded-flight vectors


def _pid_from_json(d: dict[str, Any]) -> PidVector:
    return PidVector(
        PidGains(int(d["kp_q16"]), int(d["ki_q20"]), int(d["kd_q16"])),
        PidLimits(int(d["i_limit_mv"]), int(d["out_limit_mv"]), bool(d.get("wrap_angle", False))),
        int(d["i_acc"]), int(d["setpoint_cdeg"]), int(d["angle_cdeg"]), int(d["rate_mrad_s"]),
    )


def _mix_from_json(d: dict[str, Any]) -> MixVector:
    return MixVector(int(d["vbat_mv"]), int(d["throttle_mv"]), int(d["roll_mv"]),
                     int(d["pitch_mv"]), int(d["yaw_mv"]), bool(d.get("armed", True)))


def _vn_from_json(d: dict[str, Any]) -> VnChunk:
    data = bytes.fromhex(d["hex"])
    if not 1 <= len(data) <= VN_MAX_CHUNK:
        raise ValueError(f"vn100 chunk of {len(data)} bytes; 1..{VN_MAX_CHUNK} allowed")
    return VnChunk(data)


def _log_from_json(d: dict[str, Any]) -> LogVector:
    if d["form"] not in ("text", "bin"):
        raise ValueError(f"log form must be 'text' or 'bin', got {d['form']!r}")
    values = tuple(int(x) for x in d["values"])
    if len(values) != len(LOG_CTYPES):
        raise ValueError(f"log record needs {len(LOG_CTYPES)} values after seq")
    return LogVector(d["form"], int(d["seq"]) & 0xFFFF, values)


def _ppm_from_json(d: dict[str, Any]) -> PpmEvent:
    if d["event"] == "capture":
        return PpmEvent("capture", int(d["icr1"]) & 0xFFFF)
    if d["event"] == "poll":
        return PpmEvent("poll", int(d["now_ticks"]) & 0xFFFF_FFFF)
    raise ValueError(f"ppm event must be 'capture' or 'poll', got {d['event']!r}")


class VectorFileError(ConformanceError):
    """The recorded-flight vector file is malformed (names the line and the reason)."""


def flight_vectors(path: Path = FLIGHT_VECTORS) -> dict[str, list[Any]]:
    """Vectors per kernel from a recorded-flight JSON-lines file ({} when the file is absent)."""
    if not path.exists():
        return {}
    parsers: dict[str, Callable[[dict[str, Any]], Any]] = {
        "pid": _pid_from_json, "mixer": _mix_from_json, "ppm": _ppm_from_json,
        "vn100": _vn_from_json, "logger": _log_from_json}
    found: dict[str, list[Any]] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
            kernel = d["kernel"]
            if kernel not in parsers:
                continue  # a kernel this harness does not cover yet
            found.setdefault(kernel, []).append(parsers[kernel](d))
        except (ValueError, KeyError, TypeError, FirmwareModelError) as err:
            raise VectorFileError(f"{path}:{lineno}: bad vector: {err}") from err
    return found


# --------------------------------------------------------------------------------------------
# Running and comparing


@dataclass(frozen=True)
class Mismatch:
    """A vector whose C output differs from the model's."""

    index: int
    vector: Any
    c_output: bytes
    model_output: bytes


@dataclass(frozen=True)
class KernelReport:
    """Per-kernel comparison over all its vectors (cycles net of the bench's empty bracket)."""

    name: str
    vectors: int
    measured: tuple[int, ...]
    model: tuple[int, ...]
    mismatches: tuple[Mismatch, ...]
    empty_bracket_cycles: int
    added_cycles: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    paths: tuple[str, ...] = field(default_factory=tuple)  # code path of each vector

    def by_path(self) -> dict[str, tuple[tuple[int, ...], tuple[int, ...]]]:
        """{path: (measured cycles, model cycles)} over the vectors that took it."""
        out: dict[str, tuple[list[int], list[int]]] = {}
        for i, p in enumerate(self.paths):
            m, c = out.setdefault(p, ([], []))
            m.append(self.measured[i])
            c.append(self.model[i])
        return {p: (tuple(m), tuple(c)) for p, (m, c) in out.items()}

    @property
    def bit_exact(self) -> bool:
        """True when every vector's C output equals the model's."""
        return not self.mismatches

    def rel_diff(self, i: int) -> float:
        """|model - measured| / measured for vector i."""
        m = self.measured[i]
        return abs(self.model[i] - m) / m if m else float("inf")

    @property
    def max_rel_diff(self) -> float:
        """The worst per-vector |model - measured| / measured."""
        return max((self.rel_diff(i) for i in range(self.vectors)), default=0.0)

    @property
    def worst_vector(self) -> int:
        """Index of the vector with the largest relative cycle difference."""
        return max(range(self.vectors), key=self.rel_diff)

    @property
    def cycles_within_tolerance(self) -> bool:
        """Every vector's model charge within CYCLE_TOLERANCE of the measurement."""
        return self.max_rel_diff <= CYCLE_TOLERANCE

    def over_tolerance(self) -> list[int]:
        """Indices of vectors whose charge is off by more than CYCLE_TOLERANCE."""
        return [i for i in range(self.vectors) if self.rel_diff(i) > CYCLE_TOLERANCE]


def run_conformance(kernel: Kernel, vectors: Sequence[Any], build_dir: Path,
                    costs: CostTable | None = None) -> list[KernelReport]:
    """Run `kernel`'s C twin over `vectors` on simavr and compare with the model, per vector.

    One report per table row the model names (e.g. ppm_isr and ppm_poll from one PPM run).
    """
    if not vectors:
        raise ConformanceError(f"{kernel.name}: no vectors")
    if len(vectors) > 0xFFFF:
        raise ConformanceError(f"{kernel.name}: at most 65535 vectors per run (u16 count)")
    table = costs if costs is not None else CostTable.load()
    payload = struct.pack("<H", len(vectors)) + b"".join(kernel.encode(v) for v in vectors)
    run = run_bench([source_path(s) for s in kernel.sources], build_dir, f"kl_{kernel.name}",
                    payload, expect=len(vectors), defines=dict(kernel.defines))
    added = dict(kernel.added_cycles)
    model = kernel.model(table)
    rows: dict[str, dict[str, list[Any]]] = {}
    for i, v in enumerate(vectors):
        want, charged, label = model(v)
        row, _, path = label.partition(":")
        r = rows.setdefault(row, {"measured": [], "model": [], "mismatches": [], "paths": []})
        r["paths"].append(path or row)
        got = run.records[i].output
        if got != want:
            r["mismatches"].append(Mismatch(i, v, got, want))
        r["measured"].append(run.net_cycles(i) + added.get(row, 0))
        r["model"].append(charged)
    return [
        KernelReport(row, len(r["measured"]), tuple(r["measured"]), tuple(r["model"]),
                     tuple(r["mismatches"]), run.empty_bracket_cycles, added.get(row, 0),
                     (kernel.added_note,) if row in added else (), tuple(r["paths"]))
        for row, r in rows.items()
    ]


def all_vectors(kernel: Kernel, n: int, seed: int, flight_path: Path | None = None) -> list[Any]:
    """Generated vectors (seeded) plus the recorded flight's (FLIGHT_VECTORS unless
    `flight_path` names another file), for one kernel."""
    rng = np.random.default_rng([seed, sum(kernel.name.encode())])
    recorded = flight_vectors(flight_path if flight_path is not None else FLIGHT_VECTORS)
    return kernel.generate(rng, n) + recorded.get(kernel.name, [])


def markdown_table(reports: Sequence[KernelReport]) -> str:
    """The README table: one row per kernel."""
    lines = [
        "| kernel | vectors | measured mean / max cycles | model mean / max cycles "
        "| max difference | bit-exact |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for r in reports:
        lines.append(
            f"| {r.name} | {r.vectors} | {np.mean(r.measured):.1f} / {max(r.measured)} "
            f"| {np.mean(r.model):.1f} / {max(r.model)} | {100 * r.max_rel_diff:.1f} % "
            f"| {'yes' if r.bit_exact else 'no'} |"
        )
    return "\n".join(lines)


def describe(report: KernelReport) -> str:
    """A few lines on a report: worst vector, mismatches, vectors over tolerance."""
    w = report.worst_vector
    out = [f"{report.name}: {report.vectors} vectors, empty bracket "
           f"{report.empty_bracket_cycles} cycles subtracted; worst cycles at vector {w}: "
           f"measured {report.measured[w]}, model {report.model[w]}"]
    over = report.over_tolerance()
    if over:
        out.append(f"  {len(over)} vectors over {CYCLE_TOLERANCE:.0%}; measured range "
                   f"{min(report.measured[i] for i in over)}..{max(report.measured[i] for i in over)}")
    for path, (meas, mod) in report.by_path().items():
        out.append(f"  path {path:<14} n={len(meas):<5} measured {min(meas)}..{max(meas)} "
                   f"(mean {np.mean(meas):.1f}), model {min(mod)}..{max(mod)}")
    for m in report.mismatches[:5]:
        out.append(f"  mismatch at {m.index}: {m.vector}: C {m.c_output.hex()} "
                   f"model {m.model_output.hex()}")
    out.extend(f"  note: {n}" for n in report.notes)
    return "\n".join(out)


def _instruction_class(mnemonic: str) -> str:
    m = mnemonic.lower()
    if m in ("push", "pop"):
        return "push/pop"
    if m in ("call", "rcall", "icall", "ret", "reti"):
        return "call/ret"
    if m.startswith("mul") or m.startswith("fmul"):
        return "mul"
    if m in ("ld", "ldd", "lds", "st", "std", "sts", "lpm", "in", "out"):
        return "load/store/io"
    if m.startswith("br") or m in ("rjmp", "jmp", "sbrc", "sbrs", "cpse", "sbic", "sbis"):
        return "branch/skip"
    return "alu"


def profile_totals(kernel: Kernel, vectors: Sequence[Any], build_dir: Path
                   ) -> dict[str, dict[str, int]]:
    """Cycles inside the brackets over all `vectors`: {function: {instruction class: cycles}}.

    The bracket as the profiler sees it runs from after the start marker's OUT to the end of
    the stop marker's OUT, so the grand total is the measured cycles plus one empty bracket
    per vector and one for the bench's leading empty-bracket record.
    """
    payload = struct.pack("<H", len(vectors)) + b"".join(kernel.encode(v) for v in vectors)
    lines: list[ProfileLine] = profile_kernel(
        [source_path(s) for s in kernel.sources], build_dir, f"kl_{kernel.name}_prof", payload,
        defines=dict(kernel.defines))
    by_fn: dict[str, dict[str, int]] = {}
    for ln in lines:
        cls = by_fn.setdefault(ln.function, {})
        key = _instruction_class(ln.mnemonic)
        cls[key] = cls.get(key, 0) + ln.cycles
    return by_fn


def profile(kernel: Kernel, vectors: Sequence[Any], build_dir: Path) -> str:
    """Where the kernel's cycles go, per vector on average: by function and instruction class."""
    by_fn = profile_totals(kernel, vectors, build_dir)
    n = len(vectors)
    out = [f"{kernel.name}: cycles per vector inside the bracket, mean over {n} vectors "
           "(includes one empty bracket)"]
    for fn, cls in sorted(by_fn.items(), key=lambda kv: -sum(kv[1].values())):
        total = sum(cls.values()) / n
        parts = ", ".join(f"{k} {v / n:.1f}" for k, v in sorted(cls.items(), key=lambda kv: -kv[1]))
        out.append(f"  {fn:<24} {total:7.1f}  ({parts})")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the conformance of every (or the named) kernel."""
    ap = argparse.ArgumentParser(prog="python3 -m tools.avr.conformance", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--table", action="store_true", help="print the README table (Markdown)")
    ap.add_argument("--kernel", action="append", choices=sorted(KERNELS),
                    help="only this kernel (repeatable)")
    ap.add_argument("--vectors", type=int, default=DEFAULT_VECTORS,
                    help=f"generated vectors per kernel (default {DEFAULT_VECTORS})")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--costs", type=Path, metavar="PATH",
                    help="charge the model from this cost table (default: the packaged one)")
    ap.add_argument("--profile", action="store_true",
                    help="also print where each kernel's cycles go (function, instruction class)")
    ap.add_argument("--build-dir", type=Path, help="keep build artifacts here (default: a temp dir)")
    args = ap.parse_args(argv)
    missing = missing_tools()
    if missing:
        print(f"missing: {', '.join(missing)}; install with: "
              "apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev",
              file=sys.stderr)
        return 2
    names = args.kernel or list(KERNELS)
    try:
        costs = CostTable.load(args.costs) if args.costs else CostTable.load()
    except CostTableError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="kaylion-avr-") as tmp:
        build = args.build_dir or Path(tmp)
        reports = []
        profiles: list[str] = []
        try:
            for name in names:
                k = KERNELS[name]
                vecs = all_vectors(k, args.vectors, args.seed)
                reports.extend(run_conformance(k, vecs, build, costs))
                if args.profile:
                    profiles.append(profile(k, vecs, build))
        except (AvrBenchError, ConformanceError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    if args.table:
        print(markdown_table(reports))
        print()
    for r in reports:
        print(describe(r))
    for text in profiles:
        print(text)
    ok = all(r.bit_exact and r.cycles_within_tolerance for r in reports)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
