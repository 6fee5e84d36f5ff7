"""The optimised flight loop gives the straightforward loop's card bytes and truth, piece by
piece and end to end; and `kaylion bench` runs (figures printed, never asserted on)."""

from __future__ import annotations

import json
import math
import re
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_model.esc_attiny13a import Attiny13aEsc
from firmware_model.timers import PwmOutputs
from firmware_model.uart_sampling import SenderBaud
from plant.sensors import Vn100Config, Vn100Model
from plant.simulator import Plant
from protocols.errors import BuildError
from protocols.vn100.binary import build_binary
from protocols.vn100.fixed import FixedBinaryEncoder
from tools import cli
from tools.cosim.flight import COMPONENTS, Flight
from tools.cosim.openlog_device import OpenLogDevice, SdCard, SdTiming
from tools.scenario import load_scenario

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

# Arm, hop to 0.4 m, land, disarm (so OpenLog idles and syncs the log before power-off), with
# every fault and disturbance kind active somewhere: the fast loop's fallbacks are exercised.
FAULTY_FLIGHT = """
name = "fastpath"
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


def _fly(scenario, fast: bool, dt_ns: int = 1_000_000):
    flight = Flight(scenario, plant_dt_ns=dt_ns, fast=fast)
    return flight, flight.run()


@pytest.mark.parametrize("dt_ns", [1_000_000, 5_000_000])
def test_fast_loop_gives_the_reference_card_and_truth(tmp_path, dt_ns):
    path = tmp_path / "fastpath.toml"
    path.write_text(FAULTY_FLIGHT)
    scenario = load_scenario(str(path))
    f_ref, ref = _fly(scenario, fast=False, dt_ns=dt_ns)
    f_fast, fast = _fly(scenario, fast=True, dt_ns=dt_ns)
    log = ref.card[ref.log_name]
    assert len(log) > 10_000  # the log was synced: a real comparison, not two empty files
    assert fast.card == ref.card
    assert fast.truth == ref.truth
    assert fast.sticks == ref.sticks
    assert fast.esc_events == ref.esc_events > 0
    assert f_fast.imu_link.counters == f_ref.imu_link.counters
    c = ref.imu_link.counters
    assert c.bytes_corrupted > 0 and c.bytes_dropped > 0 and ref.ppm_tx.frames_suppressed > 0
    assert fast.openlog.stats == ref.openlog.stats
    assert fast.firmware.ticks == ref.firmware.ticks
    assert fast.firmware.meter.by_task == ref.firmware.meter.by_task
    for a, b in zip(f_fast.escs, f_ref.escs, strict=True):
        assert a.meter.by_task == b.meter.by_task and a.ocr0a == b.ocr0a


# ------------------------------------------------------------------ the VN-100 encoder

_f32 = st.floats(min_value=-3e38, max_value=3e38, allow_nan=False, allow_infinity=False)
_vec3 = st.tuples(_f32, _f32, _f32)


@SETTINGS
@given(ypr=_vec3, rate=_vec3, accel=_vec3, t=st.integers(0, 2**64 - 1),
       with_time=st.booleans())
def test_fixed_encoder_equals_build_binary(ypr, rate, accel, t, with_time):
    sample = {"yaw_pitch_roll": ypr, "angular_rate": rate, "accel": accel}
    if with_time:
        sample["time_startup"] = t
    enc = FixedBinaryEncoder(list(sample))
    assert enc.build(sample) == build_binary(sample)


_bad = st.sampled_from([math.nan, math.inf, -math.inf, 1e39, True, "1.0", None])


@SETTINGS
@given(bad=_bad, where=st.integers(0, 8))
def test_fixed_encoder_refuses_what_build_binary_refuses(bad, where):
    values = [0.5] * 9
    values[where] = bad
    sample = {"yaw_pitch_roll": tuple(values[0:3]), "angular_rate": tuple(values[3:6]),
              "accel": tuple(values[6:9])}
    enc = FixedBinaryEncoder(list(sample))
    with pytest.raises(BuildError):
        build_binary(sample)
    with pytest.raises(BuildError):
        enc.build(sample)


@SETTINGS
@given(ypr=_vec3, rate=_vec3, accel=_vec3, bad=st.one_of(st.none(), _bad), where=st.integers(0, 8))
def test_fixed_encoder_flat_values_equal_build_binary(ypr, rate, accel, bad, where):
    values = [*ypr, *rate, *accel]
    if bad is not None:
        values[where] = bad
    sample = {"yaw_pitch_roll": tuple(values[0:3]), "angular_rate": tuple(values[3:6]),
              "accel": tuple(values[6:9])}
    enc = FixedBinaryEncoder(list(sample))
    try:
        expected = build_binary(sample)
    except BuildError as err:
        with pytest.raises(BuildError, match=re.escape(str(err))):
            enc.build_flat(tuple(values))
    else:
        assert enc.build_flat(tuple(values)) == expected


def test_fixed_encoder_flat_refuses_a_wrong_count():
    enc = FixedBinaryEncoder(["yaw_pitch_roll", "angular_rate", "accel"])
    with pytest.raises(BuildError, match="expected 9 values"):
        enc.build_flat((0.0,) * 8)


def test_fixed_encoder_refuses_other_layouts_and_counts():
    enc = FixedBinaryEncoder(["yaw_pitch_roll", "angular_rate", "accel"])
    with pytest.raises(BuildError):
        enc.build({"yaw_pitch_roll": (0.0, 0.0, 0.0)})
    with pytest.raises(BuildError):
        enc.build({"yaw_pitch_roll": (0.0, 0.0), "angular_rate": (0.0,) * 3,
                   "accel": (0.0,) * 3})
    with pytest.raises(BuildError):
        enc.build([1, 2, 3])


# ------------------------------------------------------------------ OpenLog batched receive

@SETTINGS
@given(gaps=st.lists(st.integers(0, 400_000), min_size=1, max_size=1500),
       data=st.data(), seed=st.integers(0, 2**31 - 1))
def test_openlog_batched_receive_equals_per_byte(gaps, data, seed):
    # a slow card with frequent stalls, so the ring fills, overflows and drains in chunks
    timing = SdTiming(chunk_ns=200_000, block_write_ns=3_000_000, stall_ns=20_000_000,
                      stall_per_block=0.3, sd_init_ns=1_000_000)
    payload = data.draw(st.lists(st.sampled_from([26, 65, 10, 48]), min_size=len(gaps),
                                 max_size=len(gaps)))
    t = 0
    events = []
    for gap, byte in zip(gaps, payload, strict=True):
        t += gap
        events.append((t, byte))
    split = data.draw(st.integers(0, len(events)))

    def device():
        card = SdCard()
        dev = OpenLogDevice(card, SenderBaud(9600), timing=timing, seed=seed)
        dev.power_on(0)
        return dev

    a, b = device(), device()
    for t_ns, byte in events:
        a.receive(t_ns, byte)
    b.receive_many(events[:split])
    b.receive_many(events[split:])
    end = t + 1_000_000_000
    a.power_off(end)
    b.power_off(end)
    assert a.card.snapshot() == b.card.snapshot()
    assert a.stats == b.stats
    assert a.tx == b.tx


# ------------------------------------------------------------------ ESC overflows

@SETTINGS
@given(steps=st.lists(st.tuples(st.integers(1, 3_000_000), st.integers(0, 1),
                                st.booleans()), min_size=1, max_size=200))
def test_esc_arithmetic_overflows_equal_the_stepwise_loop(steps):
    fast, ref = Attiny13aEsc(), Attiny13aEsc(arithmetic_overflows=False)
    t = 0
    for gap, level, advance_only in steps:
        t += gap
        for esc in (fast, ref):
            if advance_only:
                esc.advance(t)
            else:
                esc.feed_edge(t, level)
        assert fast.duty_events == ref.duty_events
    assert fast.meter.by_task == ref.meter.by_task
    for key in ("ocr0a", "_pending", "_pin", "_ovf_done", "_idle", "_rises", "_period"):
        assert getattr(fast, key) == getattr(ref, key), key


@SETTINGS
@given(windows=st.lists(st.lists(st.tuples(st.integers(0, 3_000_000), st.integers(0, 1)),
                                 max_size=8),
                        min_size=1, max_size=60),
       gaps=st.lists(st.integers(0, 9_000_000), min_size=60, max_size=60),
       arithmetic=st.booleans())
def test_esc_feed_edges_equals_edge_by_edge(windows, gaps, arithmetic):
    # windows of edges (PWM commands, repeats of a level, silences long enough to time out),
    # each fed in one feed_edges call or one feed_edge call per edge plus advance
    batch = Attiny13aEsc(arithmetic_overflows=arithmetic)
    single = Attiny13aEsc(arithmetic_overflows=arithmetic)
    t = 0
    for edges, gap in zip(windows, gaps, strict=False):
        timed = []
        for dt, level in edges:
            t += dt
            timed.append((t, level))
        t += gap
        batch.feed_edges(timed, t)
        for t_e, level in timed:
            single.feed_edge(t_e, level)
        single.advance(t)
        assert batch.duty_events == single.duty_events
    assert batch.meter.by_task == single.meter.by_task
    for key in ("ocr0a", "_pending", "_pin", "_ovf_done", "_idle", "_rises", "_period", "_high"):
        assert getattr(batch, key) == getattr(single, key), key


def test_esc_arithmetic_sees_pwm_commands_and_timeouts():
    # a realistic command (488 Hz, OCR 120) then silence: both outputs, both the same
    fast, ref = Attiny13aEsc(), Attiny13aEsc(arithmetic_overflows=False)
    for esc in (fast, ref):
        for k in range(20):
            esc.feed_edge(k * 2_048_000, 1)
            esc.feed_edge(k * 2_048_000 + 121 * 8_000, 0)
        esc.advance(60_000_000)
    assert fast.duty_events == ref.duty_events
    assert [v for _, v in ref.duty_events][-1] == 0 and len(ref.duty_events) >= 2


# ------------------------------------------------------------------ PWM pin edges

@SETTINGS
@given(writes=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 255),
                                 st.integers(1, 40_000)), max_size=60),
       windows=st.lists(st.tuples(st.integers(0, 3_000_000), st.integers(0, 60_000)),
                        min_size=1, max_size=20))
def test_ocr_lookup_by_bisection_equals_a_scan_of_the_history(writes, windows):
    pwm = PwmOutputs(8_000_000)
    cycle = 0
    for ch, ocr, gap in writes:
        cycle += gap
        pwm.write(ch, ocr, cycle)
    for t0, _span in windows:
        for ch in range(4):
            ref = 0
            for eff, ocr in pwm.history[ch]:
                if eff <= t0:
                    ref = ocr
            assert pwm.ocr_at(ch, t0) == ref


# ------------------------------------------------------------------ lazy sensor truth

@SETTINGS
@given(rate=st.sampled_from([40.0, 50.0, 100.0, 160.0, 200.0]),
       dt_ns=st.sampled_from([500_000, 1_000_000, 2_500_000, 4_000_000, 5_000_000, 7_000_000]),
       latency_ns=st.integers(0, 12_000_000), seed=st.integers(0, 1000))
def test_sensor_update_stepped_equals_update(rate, dt_ns, latency_ns, seed, params):
    cfg = Vn100Config(rate_hz=rate, latency_ns=latency_ns)
    a = Vn100Model(cfg, np.random.default_rng(seed))
    b = Vn100Model(cfg, np.random.default_rng(seed))
    plant = Plant(params, dt_s=dt_ns * 1e-9)
    out_a, out_b = [], []
    for k in range(60):
        out_a += a.update(plant.state)
        out_b += b.update_stepped(plant.time_ns, dt_ns, lambda: plant.state)
        plant.step((0.95, 0.9, 0.95, 0.9) if k > 5 else (0.0,) * 4)
    assert out_a == out_b and out_a


@pytest.fixture(scope="module")
def params():
    import plant as plant_pkg

    return plant_pkg.load_vehicle(None)


# ------------------------------------------------------------------ kaylion bench

def test_bench_json_runs_and_prints_the_keys(capsys):
    assert cli.main(["bench", "--seconds", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("simulated_s", "wall_s", "real_time_factor", "ms_per_simulated_s",
                "instrumentation_overhead", "plant_rate_hz"):
        assert key in report
    assert report["simulated_s"] == 2.0 and report["plant_rate_hz"] == 200
    assert set(report["ms_per_simulated_s"]) == {*COMPONENTS, "glue"}
    assert all(report["calls"][name] > 0 for name in COMPONENTS)
    sys.stdout.write(json.dumps(report, indent=1) + "\n")  # the figures, never asserted on


def test_bench_rejects_a_plant_rate_that_does_not_divide_a_second(capsys):
    assert cli.main(["bench", "--seconds", "1", "--plant-rate", "333"]) == 2
    assert "--plant-rate" in capsys.readouterr().err


def test_clock_is_refused_on_the_reference_loop():
    from tools.cosim.flight import ComponentClock

    with pytest.raises(ValueError):
        Flight(load_scenario("hover"), duration_s=0.1, fast=False, clock=ComponentClock())

