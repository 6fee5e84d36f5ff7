"""Helpers of the wire-trace tests (imported, not collected): a VCD read back with pyvcd's
tokenizer, a plain UART decoder over its edges, sigrok-cli's decoders run on a file, and the
module-level check that sigrok-cli is there (skip locally, fail in CI, as the avr tests do)."""

from __future__ import annotations

import os
import shutil
import subprocess
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import pytest
from vcd.reader import TokenKind, tokenize

SIGROK_INSTALL = "apt-get install -y sigrok-cli"
DOWNSAMPLE = 100  # sigrok samples the 1 ns file at 10 MHz: 87 samples a VN-100 bit
COMPRESS = 100_000  # the idle stretch before the window's first timestamp, in samples


def require_sigrok() -> None:
    """Skip (locally) or fail (CI=true) the calling test module without sigrok-cli."""
    if shutil.which("sigrok-cli"):
        return
    msg = f"the trace tests decode with sigrok's own decoders; install them with: {SIGROK_INSTALL}"
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true and {msg}", pytrace=False)
    pytest.skip(msg, allow_module_level=True)


@dataclass
class Pin:
    initial: int
    times: list[int]
    levels: list[int]

    def level_at(self, t: int) -> int:
        i = bisect_right(self.times, t)
        return self.levels[i - 1] if i else self.initial


@dataclass
class Vcd:
    start_ns: int
    end_ns: int
    pins: dict[str, Pin]
    scopes: dict[str, str]  # signal name -> its scope path


def read_vcd(path: Path) -> Vcd:
    """Every 1-bit signal of a VCD file by name: its $dumpvars level and its changes."""
    ids: dict[str, str] = {}
    scopes: list[str] = []
    where: dict[str, str] = {}
    pins: dict[str, Pin] = {}
    t = start = None
    dumping = False
    with open(path, "rb") as fh:
        for tok in tokenize(fh):
            if tok.kind is TokenKind.SCOPE:
                scopes.append(tok.data.ident)
            elif tok.kind is TokenKind.UPSCOPE:
                scopes.pop()
            elif tok.kind is TokenKind.VAR:
                ids[tok.data.id_code] = tok.data.reference
                where[tok.data.reference] = ".".join(scopes)
            elif tok.kind is TokenKind.CHANGE_TIME:
                t = tok.data
                start = t if start is None else start
            elif tok.kind is TokenKind.DUMPVARS:
                dumping = True
            elif tok.kind is TokenKind.END:
                dumping = False
            elif tok.kind is TokenKind.CHANGE_SCALAR:
                name, value = ids[tok.data.id_code], int(tok.data.value)
                if dumping or name not in pins:
                    pins[name] = Pin(value, [], [])
                else:
                    pins[name].times.append(t)
                    pins[name].levels.append(value)
    return Vcd(start, t, pins, where)


def uart_bytes(pin: Pin, baud: float, start_ns: int, end_ns: int) -> list[tuple[int, int]]:
    """(stop-bit end ns, byte) of every whole 8N1 frame in [start_ns, end_ns), read as a UART
    does: a falling edge from idle starts a frame, each bit sampled at its middle.

    The line idles high before a pin's first change, so a first change that falls is a start
    bit. A window can begin inside a frame, and back-to-back frames have no idle between them,
    so after a first change that rises it finds its frames as a receiver joining a line would:
    once the line has been high for a frame's time (inside a frame it is high for 9 bits at
    most), the next falling edge is a start bit."""
    bit = 1e9 / baud
    out = []
    synced = False
    i = 0
    while i < len(pin.times):
        t0 = pin.times[i]
        if pin.levels[i] != 0 or (i and pin.levels[i - 1] != 1):
            i += 1
            continue
        if not synced:
            synced = i == 0 or t0 - pin.times[i - 1] >= 10 * bit
            if not synced:
                i += 1
                continue
        if t0 + 10 * bit > end_ns:
            break
        if t0 >= start_ns:  # a frame begun before the window is read through, not kept
            value = sum(pin.level_at(round(t0 + (k + 1.5) * bit)) << k for k in range(8))
            assert pin.level_at(round(t0 + 9.5 * bit)) == 1, f"no stop bit at {t0} ns"
            out.append((round(t0 + 10 * bit), value))
        while i < len(pin.times) and pin.times[i] < t0 + 9.5 * bit:
            i += 1
    return out


@dataclass
class Annotation:
    start_ns: int  # the annotation's first and last sample, as ns since power-on
    end_ns: int
    text: str


def sigrok(vcd: Path, decoder: str, annotation: str, window_start_ns: int) -> list[Annotation]:
    """sigrok-cli's `decoder` (e.g. "uart:rx=vn100_tx:baudrate=115200") on the file, its
    `annotation` class rows with their sample numbers mapped back to ns."""
    cmd = ["sigrok-cli", "-I", f"vcd:downsample={DOWNSAMPLE}:compress={COMPRESS}", "-i",
           str(vcd), "-P", decoder, "-A", f"{decoder.split(':')[0]}={annotation}",
           "--protocol-decoder-samplenum"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    offset = min(COMPRESS, window_start_ns // DOWNSAMPLE)  # the first timestamp's sample
    out = []
    for line in run.stdout.splitlines():
        span, _, text = line.partition(" ")
        ss, es = (int(v) for v in span.split("-"))
        out.append(Annotation(window_start_ns + (ss - offset) * DOWNSAMPLE,
                              window_start_ns + (es - offset) * DOWNSAMPLE,
                              text.split(": ", 1)[1]))
    return out
