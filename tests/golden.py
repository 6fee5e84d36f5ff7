"""Golden digests of a few emulated flights: what the emulator produced, pinned bit for bit.

Each flight's digest is a sha256 per part (the card's bytes, the truth rows, the stick frames,
the firmware's ticks and cycle meter, the ESCs, the flight's budget report) plus the flight's
counters in the clear, so that a failing comparison says which part moved. A restructure of the
code must leave every digest as it is; a change of behaviour regenerates them in a commit of its
own that says why:

    python -m tests.golden --write

The flights cover the default hover, the attitude steps, a fault-laden flight (every fault and
disturbance kind, at the default 5 ms plant step and at 1 ms), a hover at a 10 ms plant step
(VN-100 bytes due before the firmware's clock has reached them), the timer-paced firmware reading
ASCII $VNYMR at 50 Hz, and a mismatched baud (the AVR at 125,000 baud under a 115,200 VN-100,
so the receiver misreads bytes), each on the vehicle built from its seed; and the hover, the
fault-laden and the timer-paced flights once more on the chapter's ideal vehicle.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

GOLDEN_FILE = Path(__file__).resolve().parent / "data" / "golden_flights.json"

# Arm, hop to 0.4 m, land, disarm, with every fault and disturbance kind active somewhere.
FAULTY_FLIGHT = """
name = "faulty"
duration_s = 10.5
seed = 7
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 1.5
end_s = 3.0
value_us = 2000
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 6.6
end_s = 8.0
value_us = 1000
[pilot]
start_s = 3.5
end_s = 6.5
altitude_m = [[3.5, 0.0], [4.5, 0.4], [5.5, 0.4], [6.4, 0.0]]
[[disturbances]]
kind = "kick"
start_s = 4.8
duration_s = 0.05
moment_nm = [2e-4, 0.0, 0.0]
[[disturbances]]
kind = "gust"
start_s = 5.0
duration_s = 0.3
force_n = [0.01, 0.0, 0.0]
[[faults]]
kind = "imu_corruption"
start_s = 4.0
end_s = 4.3
rate = 0.02
[[faults]]
kind = "imu_byte_loss"
start_s = 4.5
end_s = 4.7
rate = 0.02
[[faults]]
kind = "ppm_loss"
start_s = 5.2
end_s = 5.25
[[faults]]
kind = "motor_failure"
start_s = 5.6
end_s = 5.65
motor = 2
health = 0.5
"""

# The timer-paced loop (TIMER1_COMPA) parsing $VNYMR sentences at 50 Hz: the other pacing, the
# ASCII receiver and the ASCII encoder.
TIMER_ASCII_FLIGHT = """
name = "timer_ascii"
duration_s = 6.0
seed = 3
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 1.5
end_s = 3.0
value_us = 2000
[[sticks]]
channel = "throttle"
kind = "step"
start_s = 3.5
end_s = 6.0
value_us = 1750
[firmware]
pacing = "timer"
imu_format = "ascii"
imu_rate_hz = 50
"""

# The AVR's USART at 125,000 baud (exact at 8 MHz) under the VN-100's 115,200: the link
# misreads, and the log goes out at 125,000 to an OpenLog configured for it.
MISREAD_FLIGHT = """
name = "misread"
duration_s = 4.0
seed = 4
[[sticks]]
channel = "rudder"
kind = "step"
start_s = 1.5
end_s = 3.0
value_us = 2000
[firmware]
baud = 125000
"""


def _scenario(name: str, text: str | None, tmp: Path):
    from tools.scenario import load_scenario

    if text is None:
        return load_scenario(name)
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return load_scenario(str(path))


# name -> (built-in scenario or None, scenario text or None, plant step in ns, duration in s
# or None for the scenario's, the ideal vehicle or not). At a 10 ms step half the VN-100
# packets are due before the firmware's clock: the late-byte rule is exercised there. Every
# flight flies the built vehicle drawn from its seed (plant/imperfections.py); the `_ideal`
# ones fly the chapter's symmetric vehicle (`kaylion fly --ideal`), whose digests are the ones
# the emulator gave before vehicles had imperfections.
FLIGHTS: dict[str, tuple[str | None, str | None, int, float | None, bool]] = {
    "hover": ("hover", None, 5_000_000, None, False),
    "attitude_steps": ("attitude_steps", None, 5_000_000, None, False),
    "faulty": (None, FAULTY_FLIGHT, 5_000_000, None, False),
    "faulty_1ms": (None, FAULTY_FLIGHT, 1_000_000, None, False),
    "hover_10ms": ("hover", None, 10_000_000, 8.0, False),
    "timer_ascii": (None, TIMER_ASCII_FLIGHT, 5_000_000, None, False),
    "misread": (None, MISREAD_FLIGHT, 5_000_000, None, False),
    "hover_ideal": ("hover", None, 5_000_000, None, True),
    "faulty_ideal": (None, FAULTY_FLIGHT, 5_000_000, None, True),
    "timer_ascii_ideal": (None, TIMER_ASCII_FLIGHT, 5_000_000, None, True),
}


def _sha(parts: list[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def _r(value: Any) -> bytes:
    return repr(value).encode()


def flight_digest(result: Any, seconds: float,
                  budget_of: Callable[[Any, float], dict[str, Any]]) -> dict[str, Any]:
    """The digest of one flown `result` (the parts named in the module docstring)."""
    fw = result.firmware
    v = result.vehicle
    card = [p for name in sorted(result.card) for p in (name.encode(), result.card[name])]
    ticks = [_r(t.values()) for t in fw.ticks]
    escs = [_r((sorted(e.esc.meter.by_task.items()), e.esc.ocr0a)) for e in v.escs]
    budget = budget_of(result, seconds)
    counters = {
        "ticks": len(fw.ticks),
        # the VN-100 link's figures, each from the part that makes it: the sensor, the
        # faults on its wire, the receiver's baud, the firmware's late inputs
        "imu_link": {"packets": v.vn100.packets, "bytes_sent": v.vn100.bytes_sent,
                     "bytes_corrupted": result.imu_faults.bytes_corrupted,
                     "bytes_dropped": result.imu_faults.bytes_dropped,
                     "bytes_misread": fw.usart.rx_misread, "late_bytes": fw.late_rx_bytes},
        "ppm_frames": v.rx31d.frames,
        "ppm_frames_suppressed": result.radio_loss.frames_lost,
        "esc_duty_events": sum(e.duty_events for e in v.escs),
        "openlog": asdict(result.openlog.stats),
        "openlog_tx": result.openlog.tx.decode("latin-1"),
        "log_name": result.log_name,
        "usart": [fw.usart.rx_bytes, fw.usart.rx_dor, fw.usart.rx_ring_drops,
                  fw.usart.tx_bytes, fw.usart.tx_queued],
        "isr": {name: [v.runs, v.cycles, v.max_latency, v.total_latency]
                for name, v in fw.interrupts.stats().items()},
        "firmware": [fw.capture_overwrites, fw.missed_ticks, fw.overruns, fw.ticks_late,
                     fw.boot_cycles, fw.checks.state],
        "imu_rx": [fw.imu_rx.good, fw.imu_rx.crc_failures, fw.imu_rx.bytes_skipped],
        "ppm": [fw.ppm.frames_ok, fw.ppm.frames_rejected],
        "logger": [fw.logger.records, fw.logger.dropped, fw.logger.bytes_written],
    }
    return {
        "card": _sha(card),
        "truth": _sha([_r(row) for row in result.truth]),
        # as floats: compiled, the widths are floats (their annotation), pure some are ints
        "sticks": _sha([_r(tuple(float(v) for v in row)) for row in result.sticks]),
        "ticks": _sha(ticks),
        "meter": _sha([_r(sorted(fw.meter.by_task.items()))]),
        "escs": _sha(escs),
        "eeprom": _sha([bytes(result.openlog.eeprom)]),
        "budget": _sha([json.dumps(budget, sort_keys=True).encode()]),
        "counters": counters,
    }


def fly_and_digest(name: str, tmp: Path, batch_isrs: bool = True) -> dict[str, Any]:
    """Fly FLIGHTS[name] and return its digest (`batch_isrs`: tools.flight.Flight's)."""
    from tools.flight import Flight
    from tools.report import flight_report

    builtin, text, dt_ns, duration_s, ideal = FLIGHTS[name]
    scenario = _scenario(builtin or name.removesuffix("_ideal"), text, tmp)
    flight = Flight(scenario, plant_dt_ns=dt_ns, duration_s=duration_s, batch_isrs=batch_isrs,
                    ideal=ideal)
    result = flight.run()
    return flight_digest(result, flight.duration_ns / 1e9, flight_report)


def load_golden() -> dict[str, Any]:
    return json.loads(GOLDEN_FILE.read_text())


def main(argv: list[str] | None = None) -> int:
    import tempfile

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--write", action="store_true", help=f"rewrite {GOLDEN_FILE.name}")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        digests = {name: fly_and_digest(name, Path(tmp)) for name in FLIGHTS}
    text = json.dumps(digests, indent=1, sort_keys=True) + "\n"
    if args.write:
        GOLDEN_FILE.write_text(text)
        sys.stdout.write(f"wrote {GOLDEN_FILE}\n")
        return 0
    old = load_golden() if GOLDEN_FILE.exists() else {}
    same = True
    for name, d in digests.items():
        for part, value in d.items():
            if old.get(name, {}).get(part) != value:
                same = False
                sys.stdout.write(f"{name}: {part} differs\n")
    sys.stdout.write("all digests equal\n" if same else "digests differ (--write to accept)\n")
    return 0 if same else 1


if __name__ == "__main__":
    from tools.native import guard

    guard()
    sys.exit(main())
