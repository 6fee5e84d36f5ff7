"""The firmware models fuzzed through their pins: hostile wire inputs, and the invariants each
model keeps whatever arrives.

    python -m tools.fuzz_pins --seconds 60 [--seed N] [--model flight|ppm|esc|openlog]

Four targets, each a chip model fed through the pins it has on the vehicle (hil_bridge/boards.py
drives them the same way), each run checked by `check_*`, which returns the invariants it
found broken (none is the pass):
- `flight` (firmware_model/flight_firmware.py on atmega328p.py's USART0): VN-100 byte streams
  of random segments (good packets at 200 Hz, back-to-back packets, packets with flipped,
  dropped or cut bytes, garbage heavy in 0xFA, $VNYMR sentences, gaps of up to 200 ms, bursts
  faster than the line so the 2-byte FIFO overruns), at the VN-100's baud or one the AVR
  misreads, with PPM good, absent or garbage, for simulated seconds. Kept: every byte given
  is lost in the FIFO (DOR, counted), dropped by a full ring (counted), parsed (skipped,
  held or in a good packet) or still in the ring or on the line; every tick recorded once, in
  order, its overrun and lateness counted; every TX byte queued is on the line or in the ring;
  motors off (compare 0, disarmed) while the IMU is lost; never armed while the PPM is lost.
- `ppm` (the same chip, ICP1 and Timer1's capture): random edge trains (runts, zero-width
  pulses, lost edges, missing sync gaps, too many channels, jitter, 65 ms silences across the
  16-bit wrap) after an arming that used good frames. Kept: every capture taken by the ISR or
  counted as overwritten; an accepted frame is 7 pulses inside (750, 2250) us; PPM lost means
  failsafe or disarmed.
- `esc` (firmware_model/esc_attiny13a.py): random command-pin windows (runts, zero-width
  pulses, levels already held, PWM periods, holds past the full-on and timeout limits). Kept:
  OCR0A a byte; duty changes in time order; one PCINT0 ISR charged per level change; held
  low past TIMEOUT_OVF the output is off, held high past FULL_ON_OVF it is full.
- `openlog` (firmware_model/openlog_firmware.py): byte streams of text, binary, 0x1A runs and
  noise, before and after its UART is up, in bursts and with gaps past its 500 ms sync, on
  cards with escape counts 0..3. Kept: every byte received recorded or dropped and counted;
  the file as long as what was recorded less the escape's truncation and the unsynced tail;
  after an escape, `~>` sent and nothing more recorded.

Everything random comes from the `random.Random` given; a run is reproduced by its seed.
"""

from __future__ import annotations

import argparse
import random
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from firmware_model.checks import ARMED, DISARMED
from firmware_model.esc_attiny13a import CYCLES_PER_OVF, F_CPU_HZ, TIMEOUT_OVF, Attiny13aEsc
from firmware_model.flight_firmware import FlightFirmware
from firmware_model.openlog_firmware import IDLE_SYNC_NS, OpenLogDevice, SdCard, SdTiming
from firmware_model.settings import FirmwareSettings
from firmware_model.uart_sampling import SenderBaud
from protocols import openlog
from protocols.crc import crc16_xmodem
from protocols.ppm import RX31D_FORMAT, encode_stream
from protocols.vn100 import build_ascii
from tools.fuzz_frames import F32_SPECIALS

__all__ = ["FuzzRun", "MODELS", "flight_run", "ppm_run", "esc_run", "openlog_run",
           "check_flight", "check_esc", "check_openlog", "main"]

VN100_BYTE_NS = 10 * 1_000_000_000 // 115_200  # one 8N1 byte at the VN-100's exact baud
AVR_TX = SenderBaud.of_avr(8_000_000, 8, True)  # the flight CPU's 111,111 baud
MISREAD_BAUDS = (SenderBaud(128_000), SenderBaud(100_000), SenderBaud(57_600))


@dataclass
class FuzzRun:
    """One run: what was given and what broke."""

    given: int  # bytes or edges given
    violations: list[str]
    note: str = ""


# ----------------------------------------------------------------------- the VN-100 line

def _packet(rng: random.Random) -> bytes:
    """A binary packet of the firmware's layout (yaw/pitch/roll, rates, accel), its CRC right:
    plausible values, and one field in twenty an IEEE special (NaN, infinity, subnormal,
    the values where the firmware's conversion saturates) that the sensor should never send
    and the firmware must survive."""
    payload = bytearray()
    for lo, hi in ((-180, 180), (-90, 90), (-180, 180)) + ((-5, 5),) * 3 + ((-20, 20),) * 3:
        if rng.random() < 0.05:
            payload += rng.choice(F32_SPECIALS).to_bytes(4, "little")
        else:
            payload += struct.pack("<f", rng.uniform(lo, hi))
    body = b"\x01\x28\x01" + payload  # groups Common, fields 0x0128 (little-endian)
    return b"\xfa" + body + crc16_xmodem(body).to_bytes(2, "big")


def _sentence(rng: random.Random) -> bytes:
    """A $VNYMR sentence, or (one in four) a broken one: overlong, cut, a stray `$`."""
    line = build_ascii("VNYMR", [rng.uniform(-99, 99) for _ in range(12)])
    r = rng.random()
    if r < 0.1:
        return b"$VNYMR," + b"1," * rng.randint(80, 200)  # no end within 160 bytes
    if r < 0.2:
        return line[:rng.randrange(len(line))]
    if r < 0.25:
        i = rng.randrange(len(line))
        return line[:i] + b"$" + line[i:]
    return line


def vn100_stream(rng: random.Random, t0_ns: int, t1_ns: int, good_only: bool = False,
                 garbage_only: bool = False, ascii: bool = False) -> tuple[list[int], bytes]:
    """RXD bytes with their stop-bit times from t0 to t1 (module docstring, `flight`); with
    `ascii` the good packets are $VNYMR sentences (the firmware's ASCII receiver)."""
    times: list[int] = []
    data = bytearray()
    t = t0_ns
    kinds = ("good",) if good_only else ("garbage", "ascii", "burst") if garbage_only else (
        "good", "good", "good", "back_to_back", "mutated", "garbage", "ascii", "gap", "burst")
    while t < t1_ns:
        kind = rng.choice(kinds)
        if kind == "gap":
            t += rng.randint(1, 200_000_000)
            continue
        if kind in ("good", "back_to_back", "mutated"):
            make = _sentence if ascii else _packet
            chunk = bytearray(b"".join(make(rng) for _ in range(rng.randint(1, 8))))
            if kind == "mutated":
                for _ in range(rng.randint(1, 4)):
                    i = rng.randrange(len(chunk))
                    op = rng.randrange(3)
                    if op == 0:
                        chunk[i] ^= 1 << rng.randrange(8)
                    elif op == 1:
                        del chunk[i]
                    else:
                        del chunk[i:]
                        break
        elif kind == "ascii":
            chunk = bytearray(_sentence(rng) if not ascii else _packet(rng))
        else:
            chunk = bytearray(rng.choice((0xFA, 0x01, 0x28, rng.randrange(256)))
                              for _ in range(rng.randint(1, 300)))
        spacing = rng.randint(0, VN100_BYTE_NS // 4) if kind == "burst" else VN100_BYTE_NS
        pace = 5_000_000 if kind == "good" else 0  # 200 Hz: one packet per 5 ms
        per = 122 if ascii else 41  # bytes a packet
        start = t
        for k, byte in enumerate(chunk):
            t += spacing + (rng.randint(0, 3000) if kind != "burst" else 0)
            times.append(t)
            data.append(byte)
            if pace and (k + 1) % per == 0:
                start += pace
                t = max(t, start)
    return times, bytes(data)


def ppm_edges(rng: random.Random, t0_ns: int, t1_ns: int, arm: bool) -> tuple[int, list[int]]:
    """ICP1's level at its first edge and the edge times: good frames with sticks that arm
    (throttle low, rudder right) and then hover, when `arm`."""
    n = (t1_ns - t0_ns) // RX31D_FORMAT.frame_ns
    frames = [[1000, 1500, 1500, 2000, 1000, 1000, 1000] if arm and k < n * 3 // 5 else
              [1500, 1500, 1500, 1500, 1000, 1000, 1000] for k in range(n)]
    edges = encode_stream(frames, RX31D_FORMAT, t0_ns)
    return (edges[0].level, [e.t_ns for e in edges]) if edges else (0, [])


def ppm_garbage(rng: random.Random, t0_ns: int, t1_ns: int) -> list[int]:
    """ICP1 edge times (the level toggles at each): runts, zero-width pulses (two edges at one
    instant), channel-like pulses in numbers that are not 7, no sync gap for a while, long
    silences (past the 65.536 ms Timer1 wrap), jitter."""
    times: list[int] = []
    t = t0_ns
    while t < t1_ns:
        kind = rng.randrange(6)
        if kind == 0:  # runts and zero-width pulses
            for _ in range(rng.randint(1, 20)):
                t += rng.choice((0, 0, 1, 125, rng.randint(1, 20_000)))
                times.append(t)
        elif kind == 1:  # a frame-like train of the wrong count, jittered
            for _ in range(rng.choice((3, 6, 8, 9, 12, 20)) * 2):
                t += rng.choice((300_000, rng.randint(400_000, 1_900_000))) + rng.randint(-5000, 5000)
                times.append(t)
        elif kind == 2:  # pulses without a sync gap for ~100 ms
            for _ in range(rng.randint(10, 200)):
                t += rng.randint(300_000, 1_200_000)
                times.append(t)
        elif kind == 3:
            t += rng.choice((3_000_000, 8_000_000, 70_000_000, 200_000_000))
            times.append(t)
        else:  # edges anywhere
            for _ in range(rng.randint(1, 50)):
                t += rng.randint(0, 5_000_000)
                times.append(t)
    return times


# ----------------------------------------------------------------------- the flight CPU

def check_flight(fw: FlightFirmware, rx_given: int, tx_taken: int) -> list[str]:
    """The flight CPU's invariants (module docstring, `flight` and `ppm`)."""
    bad: list[str] = []
    u = fw.usart
    line_pending = len(u._rx_t) - u._rx_i
    if rx_given != u.rx_dor + u.rx_ring_drops + u.rx_bytes + line_pending:
        bad.append(f"rx: {rx_given} given, {u.rx_dor} DOR + {u.rx_ring_drops} ring drops + "
                   f"{u.rx_bytes} into the ring + {line_pending} on the line")
    rx = fw.imu_rx
    if u.rx_bytes != rx.bytes_fed + len(u.rx_ring):
        bad.append(f"rx: {u.rx_bytes} into the ring, {rx.bytes_fed} parsed + {len(u.rx_ring)} "
                   f"in the ring")
    if hasattr(rx, "packet_len"):
        if rx.bytes_fed != rx.bytes_skipped + rx.good * rx.packet_len + len(rx.buf):
            bad.append(f"imu: {rx.bytes_fed} parsed, {rx.bytes_skipped} skipped + {rx.good} "
                       f"good packets + {len(rx.buf)} held")
    else:  # $VNYMR: a good sentence is 7 + 12 values (2 bytes or more each) + 5 .. 160 bytes
        in_good = rx.bytes_fed - rx.bytes_skipped - len(rx.buf)
        if not rx.good * 35 <= in_good <= rx.good * 160:
            bad.append(f"imu: {rx.bytes_fed} parsed, {rx.bytes_skipped} skipped, "
                       f"{len(rx.buf)} held: {in_good} bytes for {rx.good} good sentences")
    ticks = fw.ticks
    if len(ticks) != fw._ticks_done:
        bad.append(f"ticks: {fw._ticks_done} ended, {len(ticks)} recorded")
    if any(t.end_cycle < t.start_cycle for t in ticks) or any(
            b.start_cycle < a.end_cycle for a, b in zip(ticks, ticks[1:], strict=False)):
        bad.append("ticks: a tick ends before it starts, or starts before the previous ends")
    over = sum(1 for t in ticks if t.end_cycle - t.start_cycle > fw.period_cycles)
    if over != fw.overruns:
        bad.append(f"ticks: {over} ran over the period, {fw.overruns} overruns counted")
    late = sum(1 for t in ticks if t.late_cycles > 0) + (fw._in_tick and fw._cur_late > 0)
    if late != fw.ticks_late:
        bad.append(f"ticks: {late} late, {fw.ticks_late} counted")
    if u.tx_queued != u.tx_bytes + len(u.tx_ring):
        bad.append(f"tx: {u.tx_queued} queued, {u.tx_bytes} sent + {len(u.tx_ring)} in the ring")
    header = len(fw.logger.header) - len(fw._boot_pending)
    if u.tx_queued != header + fw.logger.bytes_written:
        bad.append(f"tx: {u.tx_queued} queued, {header} header + {fw.logger.bytes_written} log")
    if tx_taken + len(u._line_t) != u.tx_bytes:
        bad.append(f"tx: {u.tx_bytes} sent, {tx_taken} taken + {len(u._line_t)} on the line")
    if fw.checks.imu_lost and (fw.checks.state != DISARMED or any(fw.compare)):
        bad.append(f"imu lost but state {fw.checks.state}, compare {fw.compare}")
    ppm = fw.ppm
    if ppm.lost and fw.checks.state == ARMED:
        bad.append("ppm lost but armed")
    ch = ppm.channels_us
    if ppm.ever_received and not all(750 < c < 2250 for c in ch):
        bad.append(f"ppm: a frame accepted with channels {ch}")
    t1 = fw.timer1
    pending = len(t1._cap_t) - t1._cap_i
    if t1.captures != ppm.captures + t1.capture_overwrites + pending:
        bad.append(f"icp1: {t1.captures} captures, {ppm.captures} read + "
                   f"{t1.capture_overwrites} overwritten + {pending} pending")
    return bad


def _fly(fw: FlightFirmware, end_ns: int, step_ns: int, rx: tuple[list[int], bytes],
         icp1: tuple[int, list[int]], lag_ns: int) -> list[str]:
    """Run the chip to `end_ns` in steps, as the co-simulation does (hil_bridge/boards.py): each
    step's inputs first, then `run_until`; the inputs of a step are those up to its end plus
    `lag_ns` (negative: they come after the chip has passed them, and are seen late). Checks
    after each step; returns the first violations."""
    times, data = rx
    level, edges = icp1
    i = j = taken = 0
    t = 0
    while t < end_ns:
        t = min(t + step_ns, end_ns)
        cut = t + lag_ns
        k = i
        while k < len(times) and times[k] < cut:
            k += 1
        if k > i:
            fw.uart_rx_block(times[i:k], data[i:k])
            i = k
        k = j
        while k < len(edges) and edges[k] < cut:
            k += 1
        if k > j:
            fw.icp1_edges(level ^ (j & 1), edges[j:k])
            j = k
        taken += len(fw.run_until(t).tx_data)
        bad = check_flight(fw, i, taken)
        if bad:
            return [f"at {t / 1e9:.3f} s: {b}" for b in bad]
    return []


def flight_run(rng: random.Random, seconds: float = 3.0) -> FuzzRun:
    """A hostile VN-100 stream into the flight CPU (module docstring, `flight`)."""
    end = int(seconds * 1e9)
    overrides: dict[str, object] = {}
    if rng.random() < 0.2:
        overrides["pacing"] = "timer"
    ascii = rng.random() < 0.3
    if ascii:  # $VNYMR at 40 Hz fits the line (kaylion budget --imu-format ascii)
        overrides.update(imu_format="ascii", imu_rate_hz=40)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(**overrides))
    if rng.random() < 0.2:
        fw.listen_to(rng.choice(MISREAD_BAUDS))  # a sender whose bytes the AVR misreads
    garbage = rng.random() < 0.3
    times, data = vn100_stream(rng, 0, end, garbage_only=garbage, ascii=ascii)
    ppm = rng.randrange(3)
    edges = ppm_edges(rng, 0, end, arm=True) if ppm == 0 else (
        (0, ppm_garbage(rng, 0, end)) if ppm == 1 else (0, []))
    step = rng.choice((1_000_000, 5_000_000, 50_000_000, 500_000_000))
    bad = _fly(fw, end, step, (times, data), edges, rng.choice((0, 10**12, -2_000_000)))
    if garbage and fw.imu_rx.good == 0 and (fw.checks.arms or any(fw.compare)):
        bad.append("imu garbage throughout, yet armed or motors on")
    return FuzzRun(len(data), bad, f"imu {'ascii' if ascii else 'binary'} "
                                   f"late {fw.late_rx_bytes} "
                                   f"{'garbage' if garbage else 'mixed'}, good "
                                   f"{fw.imu_rx.good}, dor {fw.usart.rx_dor}, misread "
                                   f"{fw.usart.rx_misread}, ppm {('good', 'garbage', 'none')[ppm]}")


def ppm_run(rng: random.Random, seconds: float = 4.0) -> FuzzRun:
    """Good IMU; good PPM that arms for 2 s, then a hostile ICP1 train (module docstring)."""
    end = int(seconds * 1e9)
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(log_start_delay_ms=0))
    rx = vn100_stream(rng, 0, end, good_only=True)
    level, good = ppm_edges(rng, 0, 2_000_000_000, arm=True)
    bad_edges = ppm_garbage(rng, 2_000_000_000, end)
    # the garbage's edges go on toggling the pin
    bad = _fly(fw, end, 5_000_000, rx, (level, good + bad_edges), rng.choice((0, -100_000)))
    return FuzzRun(len(good) + len(bad_edges), bad,
                   f"frames ok {fw.ppm.frames_ok} rejected {fw.ppm.frames_rejected}, state "
                   f"{fw.checks.state}, overwrites {fw.capture_overwrites}")


# ----------------------------------------------------------------------- the ESC

def check_esc(esc: Attiny13aEsc, changes: int, hold_ns: int, hold_level: int) -> list[str]:
    bad = []
    if not 0 <= esc.ocr0a <= 255:
        bad.append(f"ocr0a {esc.ocr0a}")
    events = esc.duty_events
    if any(b[0] < a[0] for a, b in zip(events, events[1:], strict=False)):
        bad.append("duty events out of time order")
    if any(not 0 <= v <= 255 for _, v in events):
        bad.append("a duty event outside 0..255")
    runs = esc.meter.by_task.get("pcint", 0) // esc._isr_cycles
    if runs != changes:
        bad.append(f"{changes} level changes, {runs} PCINT0 ISRs charged")
    limit_ns = (TIMEOUT_OVF + 2) * CYCLES_PER_OVF * 1_000_000_000 // F_CPU_HZ
    if hold_ns > limit_ns and esc.ocr0a != (255 if hold_level else 0):
        bad.append(f"held {hold_level} for {hold_ns} ns, ocr0a {esc.ocr0a}")
    return bad


def esc_run(rng: random.Random, windows: int = 200) -> FuzzRun:
    """Random command-pin windows into one ESC (module docstring, `esc`)."""
    esc = Attiny13aEsc()
    t = 0
    pin = 0
    changes = 0
    for _ in range(windows):
        level0 = rng.randrange(2)
        times = [t]
        for _e in range(rng.randint(0, 12)):
            t += rng.choice((0, 1, 100, 8_000, 16_000, 2_048_000, rng.randint(0, 3_000_000)))
            times.append(t)
        for j in range(len(times)):
            level = level0 ^ (j & 1)
            if level != pin:
                changes += 1
                pin = level
        t += rng.choice((0, 1000, 2_048_000, rng.randint(0, 10_000_000)))
        esc.feed_pin(level0, times, t)
    hold = rng.choice((0, 1_000_000, 8_000_000))
    esc.advance(t + hold)
    bad = check_esc(esc, changes, hold, pin)
    return FuzzRun(changes, bad, f"ocr0a {esc.ocr0a}, {len(esc.duty_events)} duty changes")


# ----------------------------------------------------------------------- the OpenLog

def check_openlog(dev: OpenLogDevice, given: int, escape_count: int) -> list[str]:
    st = dev.stats
    bad = []
    if st.received != given:
        bad.append(f"{given} bytes given, {st.received} received")
    accounted = st.recorded + st.dropped_ring_full + st.dropped_wrong_baud + st.dropped_not_logging
    if st.received != accounted:
        bad.append(f"{st.received} received, {accounted} recorded or dropped")
    escaped = openlog.ESCAPE_ACK + openlog.COMMAND_PROMPT in dev.tx
    name = dev.log_name
    size = len(dev.card.files.get(name, b"")) if name else 0
    expected = st.recorded - st.lost_unsynced - (escape_count if escaped else 0)
    if name and size != max(expected, 0) and not (escaped and expected < 0):
        bad.append(f"file {size} bytes, recorded {st.recorded} - unsynced {st.lost_unsynced}"
                   f"{f' - escape {escape_count}' if escaped else ''}")
    if escaped and dev._logging:
        bad.append("escaped, yet still logging")
    return bad


def openlog_run(rng: random.Random, segments: int = 40) -> FuzzRun:
    """Hostile byte streams into an OpenLog (module docstring, `openlog`)."""
    count = rng.choice((0, 1, 2, 3, 3))
    cfg = openlog.OpenLogConfig(baud=115200, escape_count=count)
    card = SdCard.from_files({openlog.CONFIG_FILE_NAME: openlog.config_file_bytes(cfg)})
    dev = OpenLogDevice(card, AVR_TX, timing=SdTiming(stall_ppm=rng.choice((0, 2000, 200_000))),
                        seed=rng.randrange(2**31))
    dev.power_on(0)
    t = rng.choice((0, dev.ready_ns - 1_000_000, dev.ready_ns))
    times: list[int] = []
    data = bytearray()
    for _ in range(segments):
        kind = rng.randrange(5)
        if kind == 0:
            chunk = b"\x1a" * rng.randint(1, 5)
        elif kind == 1:
            chunk = rng.randbytes(rng.randint(1, 700))
        elif kind == 2:
            chunk = b"%d,%d\r\n" % (rng.randrange(10**6), rng.randrange(10**6))
        elif kind == 3:
            t += rng.choice((IDLE_SYNC_NS + 1, 2 * IDLE_SYNC_NS, rng.randint(0, 100_000_000)))
            continue
        else:
            chunk = bytes([0x1A if rng.random() < 0.5 else rng.randrange(256)
                           for _ in range(rng.randint(1, 40))])
        spacing = rng.choice((90_000, 90_000, 40_000, 200_000, 0))
        for byte in chunk:
            t += spacing
            times.append(t)
            data.append(byte)
    dev.receive_block(times, bytes(data))
    dev.power_off(t + rng.choice((0, 2 * IDLE_SYNC_NS)))
    bad = check_openlog(dev, len(data), count)
    return FuzzRun(len(data), bad, f"escape count {count}, recorded {dev.stats.recorded}, "
                                   f"escaped {openlog.ESCAPE_ACK + b'>' in dev.tx}")


MODELS: dict[str, Callable[[random.Random], FuzzRun]] = {
    "flight": flight_run, "ppm": ppm_run, "esc": esc_run, "openlog": openlog_run}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.fuzz_pins",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="run time (default 60)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--model", action="append", choices=sorted(MODELS),
                        help="only this model (repeatable)")
    args = parser.parse_args(argv)
    names = args.model or sorted(MODELS)
    rng = random.Random(args.seed)
    runs = {n: 0 for n in names}
    given = {n: 0 for n in names}
    failures: list[str] = []
    start = time.monotonic()
    while time.monotonic() - start < args.seconds:
        name = rng.choice(names)
        seed = rng.randrange(2**32)
        run = MODELS[name](random.Random(seed))
        runs[name] += 1
        given[name] += run.given
        failures += [f"FAIL {name} seed {seed}: {v}" for v in run.violations]
    print(f"fuzzed {len(names)} models through their pins for {time.monotonic() - start:.1f} s, "
          f"seed {args.seed}")
    for n in names:
        unit = "edges" if n in ("ppm", "esc") else "bytes"
        print(f"{n:8} {runs[n]:6d} runs {given[n]:12d} {unit}")
    print("\n".join(failures[:20]) if failures else "invariants held in every run")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
