"""The ATtiny13A ESC firmware in C, built with avr-gcc and run on simavr's attiny13, against
the ESC model (firmware_model/esc_attiny13a.py).

Open loop: the binary (hil_bridge/simavr_esc.py on tools/avr/simavr_esc.c) and the model get
the same PWM command edge train, the flight CPU's 488 Hz fast PWM (firmware_model/timers.py)
stepping through compare values from 0 to 255 and back, with a stretch of the wire cut (the
pin held low: the firmware's timeout), on an ESC clock off 9.6 MHz as the
built vehicle's are; their gate duty (OCR0A in effect, 0 while OC0A is off) agrees. Closed
loop: `kaylion fly hover --escs simavr` lifts off.

The tolerance, and why (README, "The ESCs on simavr"): at every 50 us the binary's duty is
within one count of a duty the model had within one ESC PWM period (2048 cycles, 213 us)
either side. One period: the model's full-on and power-off take effect at the BOTTOM after
the ISR's write, the binary's power-off the moment COM0A1 is cleared, and its full-on can be
one overflow early when the edge falls on a BOTTOM. One count: the model samples TCNT0 a fixed
27 cycles after each edge; the binary's latency varies by the instruction in progress and an
overflow ISR ahead of it, so a command whose measured ratio lies on a rounding boundary
alternates between two counts.
"""

from __future__ import annotations

import bisect
from pathlib import Path

import pytest

from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.timers import PwmOutputs
from tests.conformance.avr_required import require_avr_tools

require_avr_tools()

pytestmark = pytest.mark.avr

F_FLIGHT = 8_000_000  # the flight CPU's clock and PWM prescaler (kaylion_firmware.toml)
STEP_NS = 5_000_000  # the loop's plant step
ESC_HZ = 9_720_000  # an ESC's RC oscillator 1.25 % fast (the built vehicle's spread)
CUT = -1  # the command wire cut: the pin held low (the ESC's timeout turns the motor off)
OCRS = (0, 1, 10, 50, 100, 128, 200, 254, 255, 3, 77, 0, 180, CUT, 120, 255, 0)
PERIOD_NS = 2048 * 10**9 // ESC_HZ + 1


def edge_train(n_steps: int, hold_steps: int) -> list[tuple[int, list[int], int]]:
    """The flight CPU's OC0A pin, window by window: (level0, times, window end)."""
    pwm = PwmOutputs(F_FLIGHT, 64)
    per = F_FLIGHT * STEP_NS // 10**9
    out = []
    for k in range(n_steps):
        ocr = OCRS[k // hold_steps % len(OCRS)]
        if k % hold_steps == 0 and ocr != CUT:
            pwm.write(0, ocr, k * per)
        levels, times = pwm.edge_times_all(k * per, (k + 1) * per)
        if ocr == CUT:
            out.append((0, [], (k + 1) * STEP_NS))
        else:
            out.append((levels[0], list(times[0]), (k + 1) * STEP_NS))
    return out


def run(esc, train) -> list[tuple[int, int]]:
    events: list[tuple[int, int]] = []
    for level0, times, end in train:
        if times:
            esc.feed_pin(level0, times, end)
        else:
            esc.advance(end)
        events += esc.take_duty_events()
    return events


def duty_at(events: list[tuple[int, int]], t: int) -> int:
    i = bisect.bisect_right([e[0] for e in events], t) - 1
    return events[i][1] if i >= 0 else 0


def disagreements(model: list[tuple[int, int]], binary: list[tuple[int, int]], end: int,
                  every_ns: int = 50_000) -> list[tuple[int, int, list[int]]]:
    """The samples where the binary's duty is more than a count from every duty the model
    had within one ESC PWM period of it (the module docstring's tolerance)."""
    bad = []
    times = [e[0] for e in model]
    for t in range(0, end, every_ns):
        b = duty_at(binary, t)
        lo = bisect.bisect_right(times, t - PERIOD_NS) - 1
        hi = bisect.bisect_right(times, t + PERIOD_NS)
        near = [model[i][1] for i in range(max(lo, 0), hi)] + [duty_at(model, t)]
        if lo < 0:
            near.append(0)
        if min(abs(b - m) for m in near) > 1:
            bad.append((t, b, near))
    return bad


@pytest.fixture(scope="module")
def both(avr_build_dir: Path):
    from tools.avr.board import simavr_escs

    train = edge_train(n_steps=len(OCRS) * 24, hold_steps=24)  # 0.12 s a command
    (binary_esc,) = simavr_escs([ESC_HZ], avr_build_dir)
    try:
        binary = run(binary_esc, train)
    finally:
        binary_esc.close()
    model = run(Attiny13aEsc(f_cpu_hz=ESC_HZ), train)
    return model, binary, train[-1][2]


def test_the_binary_gives_the_models_duty_sequence(both) -> None:
    model, binary, end = both
    assert disagreements(model, binary, end) == []
    # the binary reached every commanded duty (each held 0.12 s) and ends off
    seen = {v for _, v in binary}
    assert {1, 10, 50, 128, 200, 254, 255, 3, 77, 180, 120} <= seen
    assert binary[-1][1] == 0


def test_the_changes_are_at_the_models_instants(both) -> None:
    """Beyond the tolerance: the duty changes to a value are at the model's BOTTOM to the ns
    (all but one, an edge on a BOTTOM), and each change to 0 (a zero command, the wire cut's
    timeout, the final zero) comes the moment the firmware clears COM0A1, up to one PWM
    period before the model's BOTTOM, never after it."""
    model, binary, _ = both
    on = [e for e in model if e[1] != 0]
    assert len([e for e in on if e not in set(binary)]) <= 1, (model, binary)
    off = [t for t, v in binary if v == 0]
    for t, v in model:
        if v == 0:
            assert any(0 <= t - t_b < PERIOD_NS for t_b in off), (t, off)


def test_the_escs_on_simavr_fly_hover(tmp_path: Path) -> None:
    """Closed loop: `kaylion fly hover --escs simavr` lifts off with the four ESC binaries (each
    on its built clock), and flies as the same flight with the ESC models does within the
    whole-flight comparison's tolerances (tools/avr/flight_conformance.py)."""
    import numpy as np

    from tools.avr.flight_conformance import CLOSED_LOOP_TOLERANCE, truth_difference
    from tools.cli import main

    def truth(path: Path) -> dict:
        raw = np.genfromtxt(path, delimiter=",", names=True)
        return {k: raw[k] for k in raw.dtype.names}

    for escs in ("simavr", "model"):
        assert main(["fly", "hover", "--escs", escs, "--duration", "6", "--out",
                     str(tmp_path / escs), "--no-progress"]) == 0
    binary, model = truth(tmp_path / "simavr" / "truth.csv"), truth(tmp_path / "model" / "truth.csv")
    assert (-binary["z"]).max() > 0.5  # lifted off, climbing toward its 1 m
    diff = truth_difference(model, binary)
    for k, tol in CLOSED_LOOP_TOLERANCE.items():
        assert diff[k] < tol, (k, diff)


def test_ctrl_c_in_a_window_waits_for_the_reply(avr_build_dir: Path) -> None:
    """A Ctrl-C while an ESC's round trip is under way is raised once the reply is read, and
    the ESC goes on in step (hil_bridge/simavr_pipe.py `round_trip`)."""
    import signal

    from tools.avr.board import simavr_escs

    (esc,) = simavr_escs([ESC_HZ], avr_build_dir)
    try:
        pipe = esc._pipe
        real_read = pipe.read
        pressed = []

        def read_with_ctrl_c(n: int) -> bytes:
            if not pressed:
                pressed.append(True)
                signal.raise_signal(signal.SIGINT)  # between the command and its reply
            return real_read(n)

        pipe.read = read_with_ctrl_c
        with pytest.raises(KeyboardInterrupt):
            esc.advance(STEP_NS)
        assert esc.windows == 1  # the window's reply was read whole
        pipe.read = real_read
        esc.advance(2 * STEP_NS)
        assert esc.windows == 2 and esc.now >= 2 * STEP_NS * ESC_HZ // 10**9 - 1
    finally:
        esc.close()


def test_the_four_runners_at_once_fly_as_in_turn(monkeypatch, avr_build_dir: Path) -> None:
    """The loop posts each ESC binary's window and reads its reply when the gate is read
    (hil_bridge/boards.py `Esc`), so the four runners run at once: the same flight, byte for
    byte, as when each ESC's window is a round trip in turn."""
    import dataclasses

    import tools.avr.board as board
    from tools.avr.esc_overlap_bench import InTurn
    from tools.flight import Flight
    from tools.scenario import load_scenario

    scenario = dataclasses.replace(load_scenario("hover"), duration_s=5.0)
    at_once = Flight(scenario, escs="simavr").run()
    real = board.simavr_escs
    monkeypatch.setattr(board, "simavr_escs",
                        lambda clocks, build_dir=None: [InTurn(e) for e in real(clocks, build_dir)])
    in_turn = Flight(scenario, escs="simavr").run()
    assert at_once.card == in_turn.card
    assert at_once.truth == in_turn.truth
    assert min(row[at_once.truth_columns.index("z")] for row in at_once.truth) < -0.05  # flew
