"""Build C kernels with avr-gcc and run them cycle-exactly on simavr.

The bench is `tools/avr/simavr_runner.c`, a small C program linked against libsimavr that
feeds a firmware input bytes through GPIOR2, collects its output bytes from GPIOR0 and counts
the simulated CPU cycles between two writes to GPIOR1 (see `tools/avr/kaylion_bench.h`). The
harness builds the runner with the host C compiler once per build folder and each kernel with
`avr-gcc -Os -mmcu=atmega328p`, then runs one firmware over a whole file of input vectors.

`run_bench` is the kl_* bench convention (record 0 an empty bracket, then one record per
vector, see `BenchRun`); `profile_kernel` runs the same bench under
`tools/avr/simavr_profile.c`, which attributes every simulated cycle inside the brackets to
its flash address, mapped to functions and mnemonics with avr-objdump. Builds are cached in
the build folder by a digest of the command line, sources and headers.

Needs the Debian packages gcc-avr, avr-libc, binutils-avr, simavr and libsimavr-dev, and a host
C compiler; `missing_tools()` says which are absent, `toolchain_versions()` what is installed.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
# The firmware's own C (the kernels the benches measure, and the whole flight firmware built
# from them): a folder of its own, apart from this bench scaffolding.
FIRMWARE_DIR = BENCH_DIR.parent / "avr_firmware"
RUNNER_SOURCE = BENCH_DIR / "simavr_runner.c"
PROFILE_SOURCE = BENCH_DIR / "simavr_profile.c"
RUNNER_SETUP = BENCH_DIR / "simavr_bench_setup.h"  # shared by both runners
LOCKSTEP_SETUP = BENCH_DIR / "simavr_lockstep.h"  # shared by the board and ESC runners
BOARD_SOURCE = BENCH_DIR / "simavr_board.c"  # the whole flight binary as a board (lockstep)
ESC_SOURCE = BENCH_DIR / "simavr_esc.c"  # the ESC binary as an ESC (lockstep)
SIMAVR_INCLUDE = Path("/usr/include/simavr")
AVR_LIBC_IO_H = Path("/usr/lib/avr/include/avr/io.h")
INSTALL_HINT = "apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev gcc"
DEBIAN_PACKAGES = ("gcc-avr", "avr-libc", "binutils-avr", "simavr", "libsimavr-dev")


class AvrBenchError(Exception):
    """The toolchain or the simulator failed: a build error, a crash, unreadable output."""


@dataclass(frozen=True, slots=True)
class BenchRun:
    """A kernel bench's records with its leading empty bracket split off.

    Convention of the kl_* benches (tools/avr/bench_*.c): record 0 brackets nothing, so its
    count is the cost of the markers themselves in that build; `net_cycles` subtracts it.
    """

    empty_bracket_cycles: int
    records: tuple[BenchRecord, ...]

    def net_cycles(self, index: int) -> int:
        """Cycles of record `index` less the empty bracket."""
        return self.records[index].cycles - self.empty_bracket_cycles


@dataclass(frozen=True, slots=True)
class BenchRecord:
    """One record a kernel bench emitted: cycles between its markers and its output bytes."""

    cycles: int
    output: bytes


def missing_tools() -> list[str]:
    """Names of the tools this bench needs that are not installed (empty when all are)."""
    missing = [tool for tool in ("avr-gcc", "cc") if shutil.which(tool) is None]
    if not (SIMAVR_INCLUDE / "sim_avr.h").exists():
        missing.append("libsimavr-dev (simavr headers)")
    if shutil.which("avr-gcc") is not None and not AVR_LIBC_IO_H.exists():
        missing.append("avr-libc (avr/io.h)")
    return missing


def toolchain_versions() -> dict[str, str]:
    """Versions of the toolchain and simulator, for provenance in reports and the cost table.

    avr-gcc from `avr-gcc -dumpversion`; the Debian package versions from dpkg-query where
    available ("unknown" otherwise: libsimavr has no version call).
    """
    versions: dict[str, str] = {}
    try:
        proc = subprocess.run(["avr-gcc", "-dumpversion"], capture_output=True, check=False)
        versions["avr-gcc"] = proc.stdout.decode().strip() or "unknown"
    except OSError:
        versions["avr-gcc"] = "unknown"
    for pkg in DEBIAN_PACKAGES:
        try:
            proc = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", pkg],
                                  capture_output=True, check=False)
            versions[pkg] = proc.stdout.decode().strip() if proc.returncode == 0 else "unknown"
        except OSError:
            versions[pkg] = "unknown"
    return versions


def _run(cmd: list[str], what: str) -> subprocess.CompletedProcess[bytes]:
    proc = subprocess.run(cmd, capture_output=True, check=False)
    if proc.returncode != 0:
        raise AvrBenchError(
            f"{what} failed (exit {proc.returncode}): {' '.join(cmd)}\n"
            f"{proc.stderr.decode(errors='replace')}"
        )
    return proc


def build_runner(build_dir: Path, source: Path = RUNNER_SOURCE) -> Path:
    """Compile the simavr bench runner into `build_dir` (reused while its source is unchanged).

    `source` may name the profiling variant, PROFILE_SOURCE.
    """
    build_dir.mkdir(parents=True, exist_ok=True)
    headers = RUNNER_SETUP.read_bytes() + LOCKSTEP_SETUP.read_bytes()  # a header change rebuilds
    digest = hashlib.sha256(source.read_bytes() + headers).hexdigest()[:12]
    runner = build_dir / f"{source.stem}-{digest}"
    if not runner.exists():
        _run(
            ["cc", "-O2", "-Wall", f"-I{SIMAVR_INCLUDE}", f"-I{BENCH_DIR}", "-o", str(runner), str(source),
             "-lsimavr"],
            f"building {source.name}",
        )
    return runner


def source_path(name: str) -> Path:
    """A bench source by file name: the bench's own (tools/avr/) or the firmware's
    (tools/avr_firmware/, the kl_* kernels)."""
    own = BENCH_DIR / name
    return own if own.exists() else FIRMWARE_DIR / name


def build_kernel(
    sources: list[Path],
    build_dir: Path,
    name: str,
    *,
    mcu: str = "atmega328p",
    f_cpu_hz: int = 8_000_000,
    defines: dict[str, str] | None = None,
) -> Path:
    """Compile and link `sources` with avr-gcc -Os into `build_dir/name-<digest>.elf`.

    The digest covers the command line, the sources and the bench headers, so a build is
    reused while nothing it depends on changed.
    """
    build_dir.mkdir(parents=True, exist_ok=True)
    flags = [f"-D{k}={v}" for k, v in (defines or {}).items()]
    cmd = ["avr-gcc", "-Os", f"-mmcu={mcu}", f"-DF_CPU={f_cpu_hz}UL", "-std=gnu99", "-Wall",
           f"-I{BENCH_DIR}", f"-I{FIRMWARE_DIR}", *flags]
    h = hashlib.sha256("\0".join(cmd + [str(s) for s in sources]).encode())
    for dep in [*sources, *sorted(BENCH_DIR.glob("*.h")), *sorted(FIRMWARE_DIR.glob("*.h"))]:
        h.update(Path(dep).read_bytes())
    elf = build_dir / f"{name}-{h.hexdigest()[:12]}.elf"
    if not elf.exists():
        tmp = elf.with_suffix(".tmp.elf")
        _run([*cmd, "-o", str(tmp), *map(str, sources)], f"avr-gcc for {name}")
        tmp.replace(elf)
    return elf


def run_kernel(
    runner: Path, elf: Path, input_bytes: bytes, *, mcu: str = "atmega328p",
    f_cpu_hz: int = 8_000_000, timeout_s: float = 120.0,
) -> list[BenchRecord]:
    """Run `elf` on simavr over `input_bytes`; return the records it emitted, in order."""
    input_path = elf.with_suffix(".in")
    input_path.write_bytes(input_bytes)
    try:
        proc = subprocess.run(
            [str(runner), str(elf), str(input_path), mcu, str(f_cpu_hz)],
            capture_output=True, check=False, timeout=timeout_s,
        )
    except subprocess.TimeoutExpired as err:
        raise AvrBenchError(f"simavr run of {elf.name} exceeded {timeout_s} s") from err
    if proc.returncode != 0:
        raise AvrBenchError(
            f"simavr run of {elf.name} failed (exit {proc.returncode}): "
            f"{proc.stderr.decode(errors='replace').strip()}"
        )
    records = []
    for line in proc.stdout.decode().splitlines():
        if not line or line.startswith("Loaded "):
            continue
        cycles, _, hexdata = line.partition(" ")
        try:
            records.append(BenchRecord(int(cycles), bytes.fromhex(hexdata)))
        except ValueError as err:
            raise AvrBenchError(f"unreadable bench output line {line!r}") from err
    return records


def run_bench(
    sources: list[Path], build_dir: Path, name: str, input_bytes: bytes, *, expect: int,
    mcu: str = "atmega328p", f_cpu_hz: int = 8_000_000, timeout_s: float = 120.0,
    defines: dict[str, str] | None = None,
) -> BenchRun:
    """Build `sources` and run them over `input_bytes`; expect one empty bracket + `expect` records.

    Raises AvrBenchError when the bench emitted a different number of records (a crash or a
    vector file the bench read differently from how it was written).
    """
    runner = build_runner(build_dir)
    elf = build_kernel(sources, build_dir, name, mcu=mcu, f_cpu_hz=f_cpu_hz, defines=defines)
    records = run_kernel(runner, elf, input_bytes, mcu=mcu, f_cpu_hz=f_cpu_hz,
                         timeout_s=timeout_s)
    if len(records) != expect + 1:
        raise AvrBenchError(
            f"{name}: expected 1 empty bracket + {expect} records, got {len(records)}")
    if records[0].output:
        raise AvrBenchError(f"{name}: the empty-bracket record carries output {records[0].output!r}")
    return BenchRun(records[0].cycles, tuple(records[1:]))


@dataclass(frozen=True, slots=True)
class ProfileLine:
    """Cycles spent at one flash address inside the bench brackets, with its disassembly."""

    address: int
    function: str
    mnemonic: str
    executions: int
    cycles: int


def disassemble(elf: Path) -> dict[int, tuple[str, str]]:
    """Flash byte address -> (function symbol, mnemonic) from `avr-objdump -d`."""
    proc = _run(["avr-objdump", "-d", str(elf)], f"avr-objdump of {elf.name}")
    table: dict[int, tuple[str, str]] = {}
    function = "?"
    for line in proc.stdout.decode(errors="replace").splitlines():
        head = line.split()
        if len(head) == 2 and head[1].startswith("<") and head[1].endswith(">:"):
            function = head[1][1:-2]
            continue
        addr, sep, rest = line.partition(":\t")
        if not sep:
            continue
        fields = rest.split("\t")
        try:
            a = int(addr.strip(), 16)
        except ValueError:
            continue
        table[a] = (function, fields[1].strip() if len(fields) > 1 else "?")
    return table


def profile_kernel(
    sources: list[Path], build_dir: Path, name: str, input_bytes: bytes, *,
    mcu: str = "atmega328p", f_cpu_hz: int = 8_000_000, timeout_s: float = 300.0,
    defines: dict[str, str] | None = None,
) -> list[ProfileLine]:
    """Run a kernel bench under simavr_profile.c: cycles per instruction inside the brackets."""
    runner = build_runner(build_dir, PROFILE_SOURCE)
    elf = build_kernel(sources, build_dir, name, mcu=mcu, f_cpu_hz=f_cpu_hz, defines=defines)
    input_path = elf.with_suffix(".in")
    input_path.write_bytes(input_bytes)
    try:
        proc = subprocess.run([str(runner), str(elf), str(input_path), mcu, str(f_cpu_hz)],
                              capture_output=True, check=False, timeout=timeout_s)
    except subprocess.TimeoutExpired as err:
        raise AvrBenchError(f"simavr profile of {elf.name} exceeded {timeout_s} s") from err
    if proc.returncode != 0:
        raise AvrBenchError(f"simavr profile of {elf.name} failed (exit {proc.returncode})")
    dis = disassemble(elf)
    lines = []
    for text in proc.stdout.decode().splitlines():
        parts = text.split()
        if len(parts) != 3 or text.startswith("Loaded "):
            continue
        try:
            a, n, c = int(parts[0], 16), int(parts[1]), int(parts[2])
        except ValueError as err:
            raise AvrBenchError(f"unreadable profile line {text!r}") from err
        fn, mnem = dis.get(a, ("?", "?"))
        lines.append(ProfileLine(a, fn, mnem, n, c))
    return lines
