"""The wires of the emulated flight that carry more than a level: the VN-100's UART into the
flight CPU, and the pilot's sticks through transmitter and receiver into the PPM line.

`ImuLink`: each VN-100 sample becomes a binary packet (`protocols.vn100.build_binary`, or an
ASCII `$VNYMR` sentence) sent back to back at the VN-100's exact baud from its emission time;
each byte reaches the AVR when its stop bit ends. The AVR's receiver samples at its own baud
(`firmware_model.uart_sampling`): where that link does not read cleanly, each byte is replaced
by what the receiver would read. Scenario faults corrupt bytes (one random bit flipped) or drop
them at a per-byte rate, drawn from the flight's seeded generator, and every one is counted.

`PpmTransmitter`: the DelTang Rx31d's SumPPM, one frame every 22.5 ms (`protocols.ppm`), the
channel widths latched at the frame's start from the stick positions (whole microseconds, as a
transmitter's encoder quantises). During a PPM-loss fault no frame starts and the line idles.

`AltitudePilot`: the chapter's indoor autonomous mode, a ground station closing the height
loop from VICON-like position truth through the PCTx cable, so the throttle channel carries a
PID's output (floats are fine here: this is the ground, not the AVR).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np

from firmware_model.uart_sampling import (
    ReceiverTiming,
    SenderBaud,
    analyse_link,
    received_byte,
)
from plant.sensors import Vn100Sample
from protocols import ppm, vn100
from protocols.vn100.fixed import FixedBinaryEncoder
from tools.scenario import CHANNELS, REST_US, Pilot, Scenario

BITS_PER_BYTE: Final = 10  # 8N1
# The VN-100 binary output the firmware is configured for (yaw/pitch/roll, rates, accel).
_BINARY_KEYS: Final = ("yaw_pitch_roll", "angular_rate", "accel")
NS_PER_S: Final = 1_000_000_000


@dataclass
class LinkCounters:
    packets: int = 0
    bytes_sent: int = 0
    bytes_corrupted: int = 0  # by a scenario fault
    bytes_dropped: int = 0  # by a scenario fault
    bytes_misread: int = 0  # by the receiver's baud mismatch
    late_bytes: int = 0  # delivered later than sent because the plant step is coarse


class ImuLink:
    """VN-100 samples to timestamped bytes at the flight CPU's RX pin."""

    def __init__(self, scenario: Scenario, fmt: str, vn_baud: int, rx: ReceiverTiming,
                 rng: np.random.Generator, *, fast: bool = True) -> None:
        """`fast` selects the precompiled packet encoder and `packet_for`'s batched byte
        schedule for packets no fault touches (same bytes and times as `fast=False`, the
        reference, which sends every byte through `bytes_for`)."""
        self.scenario = scenario
        self.fmt = fmt
        self.sender = SenderBaud(vn_baud)
        self.rx = rx
        self.verdict = analyse_link(self.sender, rx)
        self._clean = self.verdict.data_ok and self.verdict.stop_ok
        self._misread = None if self._clean else [
            received_byte(self.sender, rx, b, next_start=True)[0] for b in range(256)]
        self._rng = rng
        self._corruption = scenario.faults_of("imu_corruption")
        self._loss = scenario.faults_of("imu_byte_loss")
        self.counters = LinkCounters()
        self._byte_ns = [((i + 1) * BITS_PER_BYTE * NS_PER_S) // vn_baud for i in range(512)]
        self._busy_until = 0
        self.fast = fast
        self._encoder = FixedBinaryEncoder(_BINARY_KEYS)
        # an attribute, so that a profiler can wrap the codec call (`Flight(clock=...)`)
        self.encode = self.encode_fast if fast and fmt != "ascii" else self.encode_reference

    def encode_fast(self, sample: Vn100Sample) -> bytes:
        """The binary packet of `sample` through the precompiled encoder."""
        return self._encoder.build_flat(sample.yaw_pitch_roll_deg + sample.angular_rate_rad_s
                                        + sample.accel_m_s2)

    def encode_reference(self, sample: Vn100Sample) -> bytes:
        """The packet (binary or ASCII) of `sample` through `protocols.vn100`'s builders."""
        values = sample.as_vn100_sample()
        if self.fmt == "ascii":
            ypr = values["yaw_pitch_roll"]
            mag = values["mag_pres"][:3]
            return vn100.build_ascii("VNYMR", [*ypr, *mag, *values["accel"],
                                               *values["angular_rate"]])
        return vn100.build_binary({k: values[k] for k in _BINARY_KEYS})

    def packet_for(self, sample: Vn100Sample, floor_ns: int) -> tuple[list[int], bytes]:
        """`bytes_for` as two parallel sequences (stop-bit times, bytes): the wire's bulk form
        for `FlightFirmware.uart_rx_block`, with no tuple per byte when no fault or misread
        touches the packet."""
        if not self.fast or self._misread is not None or self._fault_active(sample.time_ns):
            events = self.bytes_for(sample, floor_ns)
            return [t for t, _ in events], bytes([b for _, b in events])
        frame = self.encode(sample)
        c = self.counters
        c.packets += 1
        start = sample.time_ns if sample.time_ns > self._busy_until else self._busy_until
        n = len(frame)
        offsets = self._offsets(n)
        c.bytes_sent += n
        self._busy_until = start + offsets[n - 1]
        times = [start + offsets[i] for i in range(n)]
        if times[0] < floor_ns:  # the plant step is coarser than the wire: clamp, counted
            for i in range(n):
                if times[i] >= floor_ns:
                    break
                times[i] = floor_ns
                c.late_bytes += 1
        return times, frame

    def _fault_active(self, time_ns: int) -> bool:
        if not self._corruption and not self._loss:
            return False
        t_s = time_ns * 1e-9
        return (any(f.active(t_s) for f in self._corruption)
                or any(f.active(t_s) for f in self._loss))

    def _offsets(self, n: int) -> list[int]:
        """Stop-bit ends of bytes 0..n-1 of a back-to-back packet, from its first start bit."""
        if n <= len(self._byte_ns):
            return self._byte_ns
        return [((i + 1) * BITS_PER_BYTE * NS_PER_S) // self.sender.num for i in range(n)]

    def bytes_for(self, sample: Vn100Sample, floor_ns: int) -> list[tuple[int, int]]:
        """(stop-bit time, byte) events for one sample, none before `floor_ns`."""
        frame = self.encode(sample)
        c = self.counters
        c.packets += 1
        # A UART sends one byte at a time: a packet waits for the previous one to finish.
        start = max(sample.time_ns, self._busy_until)
        t_s = sample.time_ns * 1e-9
        corrupt = [f.rate for f in self._corruption if f.active(t_s)]
        lose = [f.rate for f in self._loss if f.active(t_s)]
        offsets = self._offsets(len(frame))
        out = []
        for i, byte in enumerate(frame):
            t = start + offsets[i]
            c.bytes_sent += 1
            if lose and self._rng.random() < lose[0]:
                c.bytes_dropped += 1
                continue
            if corrupt and self._rng.random() < corrupt[0]:
                byte ^= 1 << int(self._rng.integers(8))
                c.bytes_corrupted += 1
            if self._misread is not None:
                read = self._misread[byte]
                if read != byte:
                    c.bytes_misread += 1
                byte = read
            if t < floor_ns:
                c.late_bytes += 1
                t = floor_ns
            out.append((t, byte))
        self._busy_until = start + offsets[len(frame) - 1]
        return out


@dataclass
class AltitudePilot:
    """Height hold on the throttle channel, updated at the pilot's rate."""

    pilot: Pilot
    hover_us: float
    _integral: float = 0.0
    _next_ns: int = 0
    _value_us: float = 1000.0
    _last_t: float | None = field(default=None)

    def needs_truth(self, t_ns: int) -> bool:
        """Whether `throttle_us(t_ns, ...)` will read its altitude and climb arguments (it
        does only at its update instants inside its window)."""
        t_s = t_ns * 1e-9
        p = self.pilot
        return p.start_s <= t_s < p.end_s and t_ns >= self._next_ns

    def throttle_us(self, t_ns: int, altitude_m: float, climb_m_s: float) -> float | None:
        """The pilot's throttle at `t_ns`, or None outside its active window."""
        t_s = t_ns * 1e-9
        p = self.pilot
        if not p.start_s <= t_s < p.end_s:
            self._last_t = None
            return None
        if t_ns >= self._next_ns:
            dt = 0.0 if self._last_t is None else t_s - self._last_t
            self._last_t = t_s
            self._next_ns = t_ns + int(NS_PER_S / p.rate_hz)
            error = p.target_m(t_s) - altitude_m
            self._integral = min(max(self._integral + error * dt, -5.0), 5.0)
            u = (self.hover_us + p.kp_us_per_m * error + p.ki_us_per_m_s * self._integral
                 - p.kd_us_per_m_s * climb_m_s)
            self._value_us = min(max(u, 1000.0), 2000.0)
        return self._value_us


class PpmTransmitter:
    """Stick positions to the receiver's SumPPM edges, frame by frame."""

    def __init__(self, scenario: Scenario, fmt: ppm.PpmFormat, first_frame_ns: int) -> None:
        self.scenario = scenario
        self.fmt = fmt
        self._next_frame_ns = first_frame_ns
        self._loss = scenario.faults_of("ppm_loss")
        self.frames = 0
        self.frames_suppressed = 0
        self.last_widths_us: tuple[int, ...] = ()
        self.encode_frame = ppm.frame_edge_times  # an attribute, so a profiler can wrap it

    def edges_until(self, t_end_ns: int, sticks_us) -> list[tuple[int, int]]:
        """Edges of every frame starting before `t_end_ns`; `sticks_us(t_ns)` gives widths."""
        out: list[tuple[int, int]] = []
        fmt = self.fmt
        while self._next_frame_ns < t_end_ns:
            t0 = self._next_frame_ns
            self._next_frame_ns += fmt.frame_ns
            if any(f.active(t0 * 1e-9) for f in self._loss):
                self.frames_suppressed += 1
                continue
            widths = tuple(int(round(w)) for w in sticks_us(t0))
            self.last_widths_us = widths
            self.frames += 1
            out.extend(self.encode_frame(list(widths[: fmt.channels]), fmt, t0))
        return out


def stick_widths(scenario: Scenario, pilot: AltitudePilot | None, throttle_override: float | None,
                 t_ns: int) -> list[float]:
    """All seven channel widths at `t_ns`, the pilot's throttle taking precedence."""
    t_s = t_ns * 1e-9
    widths = [scenario.stick_us(ch, t_s) for ch in CHANNELS]
    if throttle_override is not None:
        if pilot is not None and pilot.pilot.add_sticks:
            throttle_override += widths[0] - REST_US["throttle"]
        widths[0] = min(max(throttle_override, 1000.0), 2000.0)
    return widths
