"""Fuzz every protocol decoder and framer for a bounded time: only ProtocolError may escape.

    python -m tools.fuzz_codecs --seconds 60 [--seed N] [--target NAME ...]
    python -m tools.fuzz_codecs --engine atheris --target vn100.framer -- -max_total_time=60

The default engine is a seeded mutational fuzzer: each round picks a target, takes an input from
its corpus (valid frames made by the encoders, plus whatever earlier rounds produced), mutates it
(bit flips, byte inserts and deletes, splices with another input, truncation, pure random
garbage, stray sync bytes) and calls the target. A ProtocolError is the declared outcome for bad
input; anything else is a bug, printed with the input that caused it. The run ends after the
given seconds and prints, per target, the inputs tried and the declared errors seen; the exit
code is 1 if any target failed.

`--engine atheris` hands one target to atheris (the coverage-guided libFuzzer engine for Python;
`pip install atheris`), passing the arguments after `--` to libFuzzer.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import protocols.logrecord as logrecord
import protocols.openlog as openlog
import protocols.pctx as pctx
import protocols.ppm as ppm
import protocols.vn100 as vn100
from protocols import ProtocolError

Target = Callable[[bytes], object]


def all_targets() -> dict[str, Target]:
    """Every decoder entry point the codec modules declare, by name."""
    targets: dict[str, Target] = {}
    for name, fn in vn100.fuzz_targets().items():
        targets[f"vn100.{name}"] = fn
    for module in (ppm, openlog, logrecord, pctx):
        targets.update(module.fuzz_targets())
    return targets


def seed_corpus() -> list[bytes]:
    """Valid frames of every format, for mutation to start from."""
    sample = {"time_startup": 43_000_006_000, "yaw_pitch_roll": (43.0, -11.5, -69.6),
              "angular_rate": (0.01, -0.02, 0.03), "accel": (0.1, -0.2, -9.78)}
    binary = vn100.build_binary(sample)
    full = vn100.build_binary({**sample, "quaternion": (0.0, 0.0, 0.0, 1.0),
                               "imu": (0.0,) * 6, "mag_pres": (0.2, 0.0, 0.4, 25.0, 101.3)})
    ymr = vn100.build_ascii("VNYMR", [100.949, -7.33, 0.715, -0.0049, -0.2449, 0.5397,
                                      -1.258, -0.1, -9.701, -0.000018, 0.001122, -0.000551])
    qmr = vn100.build_ascii("VNQMR", [0.0, 0.0, 0.0, 1.0] + [0.0] * 9, checksum="crc16")
    values = [7, 1234] + [0] * (len(logrecord.DEFAULT_LAYOUT) - 2)
    log_bin = (logrecord.format_header(logrecord.DEFAULT_LAYOUT, "bin")
               + logrecord.encode_binary(logrecord.DEFAULT_LAYOUT, values) * 3)
    log_text = (logrecord.format_header(logrecord.DEFAULT_LAYOUT, "text")
                + logrecord.encode_text(logrecord.DEFAULT_LAYOUT, values) * 3)
    config = openlog.config_file_bytes(openlog.OpenLogConfig(baud=115200))
    report = pctx.encode_report([1500] * 9)
    return [binary, full, ymr, qmr, binary + ymr + binary, log_bin, log_text, config, report,
            bytes(range(256))]


@dataclass
class TargetStats:
    tried: int = 0
    declared_errors: int = 0
    failures: list[tuple[bytes, str]] = field(default_factory=list)


def mutate(rng: random.Random, data: bytes, corpus: list[bytes]) -> bytes:
    """One random mutation of `data` (several may stack)."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(8)
        if op == 0 and buf:  # flip a bit
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
        elif op == 1:  # insert random bytes
            i = rng.randint(0, len(buf))
            buf[i:i] = rng.randbytes(rng.randint(1, 8))
        elif op == 2 and buf:  # delete a run
            i = rng.randrange(len(buf))
            del buf[i:i + rng.randint(1, 8)]
        elif op == 3:  # splice with another corpus entry
            other = rng.choice(corpus)
            i, j = rng.randint(0, len(buf)), rng.randint(0, len(other))
            buf = buf[:i] + bytearray(other[j:])
        elif op == 4 and buf:  # truncate
            del buf[rng.randrange(len(buf)):]
        elif op == 5:  # stray sync and delimiter bytes
            i = rng.randint(0, len(buf))
            buf[i:i] = bytes([rng.choice((0xFA, 0x24, 0x2A, 0x0D, 0x0A, 0xA5, 0x5A, 0x2C))])
        elif op == 6:  # pure garbage
            buf = bytearray(rng.randbytes(rng.randint(0, 300)))
        elif buf:  # overwrite with an interesting value
            i = rng.randrange(len(buf))
            buf[i] = rng.choice((0x00, 0xFF, 0x7F, 0x80, 0x01))
    return bytes(buf[:4096])


def run_mutational(targets: dict[str, Target], seconds: float, seed: int) -> dict[str, TargetStats]:
    rng = random.Random(seed)
    corpus = seed_corpus()
    stats = {name: TargetStats() for name in targets}
    names = sorted(targets)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for _ in range(64):  # check the clock every 64 inputs
            name = rng.choice(names)
            data = mutate(rng, rng.choice(corpus), corpus)
            st = stats[name]
            st.tried += 1
            try:
                targets[name](data)
            except ProtocolError:
                st.declared_errors += 1
            except Exception as err:  # noqa: BLE001 - anything undeclared is the finding
                if len(st.failures) < 5:
                    st.failures.append((data, f"{type(err).__name__}: {err}"))
            if rng.random() < 0.01 and len(corpus) < 2000:
                corpus.append(data)
    return stats


def run_atheris(target: Target, argv: list[str]) -> int:
    try:
        import atheris
    except ImportError:
        print("kaylion fuzz: atheris is not installed (pip install atheris)", file=sys.stderr)
        return 2

    def one_input(data: bytes) -> None:
        try:
            target(data)
        except ProtocolError:
            pass

    atheris.instrument_all()  # coverage feedback from every loaded module, the codecs included
    atheris.Setup([sys.argv[0], *argv], one_input)
    atheris.Fuzz()
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    parser = argparse.ArgumentParser(prog="python -m tools.fuzz_codecs",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="run time (default 60)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--target", action="append", help="only this target (repeatable)")
    parser.add_argument("--engine", choices=("mutational", "atheris"), default="mutational")
    parser.add_argument("--list", action="store_true", help="list the targets and exit")
    args = parser.parse_args(argv)
    targets = all_targets()
    if args.list:
        print("\n".join(sorted(targets)))
        return 0
    if args.target:
        unknown = [t for t in args.target if t not in targets]
        if unknown:
            print(f"kaylion fuzz: unknown target {unknown[0]!r} (see --list)", file=sys.stderr)
            return 2
        targets = {t: targets[t] for t in args.target}
    if args.seconds <= 0:
        print("kaylion fuzz: --seconds must be positive", file=sys.stderr)
        return 2
    if args.engine == "atheris":
        if len(targets) != 1:
            print("kaylion fuzz: atheris fuzzes one --target at a time", file=sys.stderr)
            return 2
        return run_atheris(next(iter(targets.values())), extra)

    start = time.monotonic()
    stats = run_mutational(targets, args.seconds, args.seed)
    elapsed = time.monotonic() - start
    total = sum(s.tried for s in stats.values())
    failed = {name: s for name, s in stats.items() if s.failures}
    print(f"fuzzed {len(stats)} targets for {elapsed:.1f} s: {total} inputs, seed {args.seed}")
    print(f"{'target':28} {'inputs':>9} {'ProtocolError':>14} {'undeclared':>11}")
    for name in sorted(stats):
        s = stats[name]
        print(f"{name:28} {s.tried:9d} {s.declared_errors:14d} {len(s.failures):11d}")
    for name, s in failed.items():
        for data, what in s.failures:
            print(f"FAIL {name}: {what}\n  input: {data.hex()}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
