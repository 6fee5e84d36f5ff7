"""Fuzz every protocol decoder and framer for a bounded time: only ProtocolError may escape.

    python -m tools.fuzz_codecs --seconds 60 [--seed N] [--target NAME ...] [--mode M]
    python -m tools.fuzz_codecs --seconds 60 --coverage      # branch coverage per module
    python -m tools.fuzz_codecs --inputs 10000000 --jobs 2 --state FILE --progress 600
    python -m tools.fuzz_codecs --engine atheris --target vn100.framer -- -max_total_time=60

The default engine is a seeded mutational fuzzer. It makes each input of a target in one of
two ways (`--mode mixed`, the default, takes the first for two inputs in three):
- structure-aware (tools/fuzz_frames.py): a valid frame of the target's format with its fields
  mutated (masks, lengths, NaN, infinities, subnormals, edge integers, every register number,
  empty and overlong ASCII fields) and its CRC-16 or XOR recomputed, so the decoder's body
  behind the checksum runs;
- garbage: an input from the corpus (valid frames made by the encoders, plus whatever earlier
  rounds produced), mutated (bit flips, byte inserts and deletes, splices with another input,
  truncation, pure random garbage, stray sync bytes).
`--mode structure` or `--mode garbage` uses one way only (garbage is the fuzzer before the
structure-aware inputs, for comparison). A ProtocolError is the declared outcome for bad input;
anything else is a bug, printed with the input that caused it. The run ends after the given
seconds (or `--inputs N` per target) and prints, per target, the inputs tried, the share
that got past the format's checksum ("-" for a format without one), the share that decoded
to something, the declared errors, and the undeclared ones; the exit code is 1 if any target
failed.

Each target has its own random stream and corpus (tools/fuzz_state.py), and the target with
the fewest inputs so far goes next (64 inputs at a time in one process; with `--jobs N`, N
worker processes, a slice of up to 10 s each), so the targets' counts stay level and reach
`--inputs` together, and a target's inputs are the same whatever `--jobs` and wherever a
run was stopped.
`--state FILE` is for a long run: the run is saved to FILE every minute, on Ctrl-C or SIGTERM
(exit 130, after the slices in flight, at most 10 s, are done) and at the end, and a run
given an existing FILE resumes from it, its inputs and figures continuing where they stopped.

`--coverage` measures branch coverage of each decoder module with coverage.py
(tools/fuzz_coverage.py). coverage.py traces Python only, so the run must use the pure sources:
the tool re-runs itself with KAYLION_NATIVE=0 (tools/native.py), whatever the build.

`--engine atheris` hands one target to atheris (the coverage-guided libFuzzer engine for Python;
`pip install atheris`), passing the arguments after `--` to libFuzzer.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path

import protocols.logrecord as logrecord
import protocols.openlog as openlog
import protocols.pctx as pctx
import protocols.ppm as ppm
import protocols.vn100 as vn100
from protocols import ProtocolError
from tools.fuzz_frames import SHAPES
from tools.fuzz_state import (
    StateFileError,
    TargetRun,
    TargetStats,
    hold_state,
    load_runs,
    save_runs,
)

MODES = ("mixed", "structure", "garbage")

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


def fuzz_inputs(run: TargetRun, target: Target, mode: str, *, count: int | None = None,
                until: float = math.inf) -> None:
    """Give `target` its next inputs: `count` of them, or until time.monotonic() passes `until`
    (checked every 64 inputs). The inputs depend on the run's random state alone (tools/
    fuzz_state.py), not on how a run is cut into these calls."""
    rng, corpus, st = run.rng, run.corpus, run.stats
    shape = SHAPES.get(run.name)
    done = 0
    while True:
        for _ in range(64):
            if count is not None and done >= count:
                return
            done += 1
            structured = shape is not None and (
                mode == "structure" or mode == "mixed" and rng.random() < 2 / 3)
            if structured:
                data = shape.make(rng)
                st.structured += 1
            else:
                data = mutate(rng, rng.choice(corpus), corpus)
            st.tried += 1
            result = None
            try:
                result = target(data)
            except ProtocolError:
                st.declared_errors += 1
            except Exception as err:  # noqa: BLE001 - anything undeclared is the finding
                if st.first_failure is None:
                    st.first_failure = st.tried
                if len(st.failures) < 5:
                    st.failures.append((data, f"{type(err).__name__}: {err}"))
            else:
                if shape is not None and shape.decoded(result):
                    st.decoded += 1
            if shape is not None and shape.checksum_ok is not None:
                st.checked += 1
                if shape.checksum_ok(data, result):
                    st.past_checksum += 1
            if rng.random() < 0.01 and len(corpus) < 2000:
                corpus.append(data)
        if time.monotonic() >= until:
            return


def start_runs(names: list[str], seed: int, mode: str,
               state: Path | None = None) -> dict[str, TargetRun]:
    """Each target's run: resumed from `state` where it holds one, else from the start
    (StateFileError if `state` exists and cannot be resumed)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    saved = load_runs(state, seed, mode) if state is not None and state.exists() else {}
    corpus = seed_corpus()
    return {name: saved.get(name) or TargetRun.start(name, seed, corpus) for name in names}


def run_mutational(targets: dict[str, Target], seconds: float, seed: int, *,
                   mode: str = "mixed", max_inputs: int | None = None,
                   progress: Callable[[dict[str, TargetStats]], None] | None = None,
                   progress_every_s: float = 600.0, jobs: int = 1) -> dict[str, TargetStats]:
    """Fuzz `targets` for `seconds` (or until each has had `max_inputs`); stats per target.
    `progress(stats)` is called every `progress_every_s` of the run (a long run's figures so
    far, should it be stopped). `jobs` > 1 fuzzes in that many processes (the named targets of
    `all_targets` only: a worker finds its target by name)."""
    runs = start_runs(sorted(targets), seed, mode)
    fuzz_runs(runs, targets, seconds, mode, max_inputs=max_inputs, progress=progress,
              progress_every_s=progress_every_s, jobs=jobs)
    return {name: run.stats for name, run in runs.items()}


def fuzz_runs(runs: dict[str, TargetRun], targets: dict[str, Target], seconds: float,
              mode: str, *, max_inputs: int | None = None,
              progress: Callable[[dict[str, TargetStats]], None] | None = None,
              progress_every_s: float = 600.0, jobs: int = 1,
              save: Callable[[dict[str, TargetRun]], None] | None = None,
              save_every_s: float = 60.0, slice_s: float = 10.0) -> bool:
    """Advance `runs` in place, the target furthest behind first, until `seconds` pass or every
    target has `max_inputs`; `save(runs)` every `save_every_s` and at the end. With `jobs` > 1
    each slice (at most `slice_s`) runs in a worker process. Returns True if stopped by Ctrl-C
    (KeyboardInterrupt): the slices in flight are finished and kept, then `save` runs."""
    if jobs > 1 and set(targets) - set(all_targets()):
        raise ValueError("jobs > 1 fuzzes only the named targets of all_targets()")
    now = time.monotonic()
    deadline = now + seconds
    next_progress, next_save = now + progress_every_s, now + save_every_s

    def wanted(name: str) -> int | None:
        return None if max_inputs is None else max_inputs - runs[name].stats.tried

    def behind(busy: set[str]) -> str | None:
        open_ = [n for n in runs if n not in busy and ((w := wanted(n)) is None or w > 0)]
        return min(open_, key=lambda n: runs[n].stats.tried, default=None)

    def chores(now: float) -> None:
        nonlocal next_progress, next_save
        if progress is not None and now >= next_progress:
            progress({name: run.stats for name, run in runs.items()})
            next_progress = now + progress_every_s
        if save is not None and now >= next_save:
            save(runs)
            next_save = now + save_every_s

    interrupted = False
    try:
        if jobs <= 1:
            while (name := behind(set())) is not None and (now := time.monotonic()) < deadline:
                chores(now)
                left = wanted(name)
                fuzz_inputs(runs[name], targets[name], mode,
                            count=64 if left is None else min(64, left), until=deadline)
        else:
            interrupted = _fuzz_in_workers(runs, mode, jobs, deadline, slice_s, wanted, behind,
                                           chores)
    except KeyboardInterrupt:
        interrupted = True
    if save is not None:
        save(runs)
    return interrupted


def _fuzz_in_workers(runs: dict[str, TargetRun], mode: str, jobs: int, deadline: float,
                     slice_s: float, wanted: Callable[[str], int | None],
                     behind: Callable[[set[str]], str | None],
                     chores: Callable[[float], None]) -> bool:
    interrupted = False
    with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_init) as pool:
        flying: dict[Future[TargetRun], str] = {}
        while True:
            now = time.monotonic()
            while not interrupted and now < deadline and len(flying) < jobs:
                name = behind(set(flying.values()))
                if name is None:
                    break
                flying[pool.submit(_fuzz_slice, runs[name], mode, wanted(name),
                                   min(deadline, now + slice_s) - now)] = name
            if not flying:
                return interrupted
            try:
                done, _ = wait(flying, timeout=1.0, return_when=FIRST_COMPLETED)
            except KeyboardInterrupt:  # the workers ignore it: let them finish their slices
                print(f"kaylion fuzz: stopping; the slices in flight end within {slice_s:.0f} s",
                      file=sys.stderr, flush=True)
                interrupted = True
                continue
            for future in done:
                runs[flying.pop(future)] = future.result()
            chores(time.monotonic())


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the run (fuzz_runs)


def _fuzz_slice(run: TargetRun, mode: str, count: int | None, seconds: float) -> TargetRun:
    fuzz_inputs(run, _worker_targets()[run.name], mode, count=count,
                until=time.monotonic() + seconds)
    return run


@functools.cache
def _worker_targets() -> dict[str, Target]:
    return all_targets()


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
    parser.add_argument("--seconds", type=float,
                        help="run time (default 60, or no limit with --inputs)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--target", action="append", help="only this target (repeatable)")
    parser.add_argument("--engine", choices=("mutational", "atheris"), default="mutational")
    parser.add_argument("--mode", choices=MODES, default="mixed",
                        help="how inputs are made (default mixed: structure-aware and garbage)")
    parser.add_argument("--inputs", type=int, metavar="N",
                        help="stop each target after N inputs (default: run for --seconds)")
    parser.add_argument("--progress", type=float, metavar="S",
                        help="print the table so far every S seconds (a long run)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="fuzz in N processes (default 1); the inputs are the same")
    parser.add_argument("--state", type=Path, metavar="FILE",
                        help="save the run to FILE every minute and at the end, and resume "
                             "from it if it exists (a long run)")
    parser.add_argument("--coverage", action="store_true",
                        help="branch coverage of each decoder module (coverage.py, pure Python)")
    parser.add_argument("--list", action="store_true", help="list the targets and exit")
    args = parser.parse_args(argv)
    start = time.monotonic()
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
    if args.seconds is None:
        args.seconds = float("inf") if args.inputs is not None else 60.0
    if args.seconds <= 0:
        print("kaylion fuzz: --seconds must be positive", file=sys.stderr)
        return 2
    if args.inputs is not None and args.inputs <= 0:
        print("kaylion fuzz: --inputs must be positive", file=sys.stderr)
        return 2
    if args.jobs <= 0:
        print("kaylion fuzz: --jobs must be positive", file=sys.stderr)
        return 2
    if args.engine == "atheris":
        if len(targets) != 1:
            print("kaylion fuzz: atheris fuzzes one --target at a time", file=sys.stderr)
            return 2
        return run_atheris(next(iter(targets.values())), extra)

    if args.coverage:
        return run_coverage(argv)

    def show(so_far: dict[str, TargetStats]) -> None:
        for line in format_stats(so_far, time.monotonic() - start, args.seed, args.mode):
            print(line)
        print(flush=True)

    try:
        if args.state is not None:
            hold_state(args.state)
        runs = start_runs(sorted(targets), args.seed, args.mode, args.state)
        # the targets not fuzzed this time keep their saved runs (a --target run on a long
        # run's state must not drop the others)
        others = {name: run for name, run in load_runs(args.state, args.seed, args.mode).items()
                  if name not in runs} if args.state is not None and args.state.exists() else {}
    except StateFileError as err:
        print(f"kaylion fuzz: {err}", file=sys.stderr)
        return 2
    state = args.state
    save = None if state is None else (
        lambda runs: save_runs(state, args.seed, args.mode, {**others, **runs}))
    if save is not None:
        try:
            save(runs)  # an unwritable --state fails now, not after an hour
        except OSError as err:
            print(f"kaylion fuzz: cannot write --state {state}: {err}", file=sys.stderr)
            return 2
    signal.signal(signal.SIGTERM, _stop)  # a shutdown saves the state as Ctrl-C does
    already = sum(run.stats.tried for run in runs.values())
    interrupted = fuzz_runs(runs, targets, args.seconds, args.mode, max_inputs=args.inputs,
                            progress=show if args.progress else None,
                            progress_every_s=args.progress or 600.0, jobs=args.jobs, save=save)
    stats = {name: run.stats for name, run in runs.items()}
    if already:
        print(f"resumed from {state} at {already} inputs")
    for line in format_stats(stats, time.monotonic() - start, args.seed, args.mode):
        print(line)
    if interrupted:
        print("kaylion fuzz: stopped" + ("" if state is None else f"; resume with --state {state}"),
              file=sys.stderr)
        return 130
    return 1 if any(s.failures for s in stats.values()) else 0


def _stop(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _share(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f} %"


def format_stats(stats: dict[str, TargetStats], elapsed: float, seed: int,
                 mode: str) -> list[str]:
    """The run's table and every failure, as printed."""
    total = sum(s.tried for s in stats.values())
    lines = [f"fuzzed {len(stats)} targets for {elapsed:.1f} s: {total} inputs, seed {seed}, "
             f"mode {mode}",
             f"{'target':26} {'inputs':>10} {'past check':>10} {'decoded':>8} "
             f"{'ProtocolError':>13} {'undeclared':>10}"]
    for name in sorted(stats):
        s = stats[name]
        lines.append(f"{name:26} {s.tried:10d} {_share(s.past_share):>10} "
                     f"{_share(s.decoded / s.tried if s.tried else None):>8} "
                     f"{s.declared_errors:13d} {len(s.failures):10d}")
    for name, s in stats.items():
        for data, what in s.failures:
            lines.append(f"FAIL {name} (first at input {s.first_failure}): {what}\n"
                         f"  input: {data.hex()}")
    return lines


def run_coverage(argv: list[str]) -> int:
    """The same run under coverage.py on the pure sources, in a child process (module
    docstring): KAYLION_NATIVE=0 whatever this process runs, and coverage started before any
    decoder module is imported, so their definitions count too."""
    env = dict(os.environ, KAYLION_NATIVE="0")
    cmd = [sys.executable, "-m", "tools.fuzz_coverage", *[a for a in argv if a != "--coverage"]]
    return subprocess.run(cmd, env=env, check=False).returncode


if __name__ == "__main__":
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:  # `... --list | head -1`
        from tools.cli import stdout_reader_left

        if not stdout_reader_left():
            raise
        code = 0
    sys.exit(code)
