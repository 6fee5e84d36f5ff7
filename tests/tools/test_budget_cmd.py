"""`kaylion budget`: the report, its verdicts and its CLI."""

import json

import pytest

from firmware_model.flight_firmware import FlightFirmware
from firmware_model.settings import FirmwareSettings
from tools.budget import budget_report, feed_synthetic_flight
from tools.cli import main


def report_for(seconds=4.0, **overrides):
    fw = FlightFirmware(FirmwareSettings.load().with_overrides(**overrides))
    feed_synthetic_flight(fw, seconds)
    return budget_report(fw, seconds)


def test_default_configuration_fits():
    r = report_for()
    assert r["fits"] is True and r["problems"] == []
    loop = r["loop"]
    assert loop["cycles_budget"] == 40_000
    assert 0 < loop["cycles_mean"] <= loop["cycles_max"] < 40_000
    assert loop["overruns"] == 0
    assert r["uart"]["baud_error_pct"] == pytest.approx(-3.5494)
    assert r["uart"]["rx_bytes_per_s"] == 42 * 200
    assert r["uart"]["capacity_bytes_per_s"] == pytest.approx(11111.1, abs=0.1)
    assert 0 < r["sram_bytes"] < 2048
    assert r["imu"]["good"] > 300


def test_vnymr_ascii_at_200hz_does_not_fit_the_rx_line():
    r = report_for(imu_format="ascii")
    assert r["fits"] is False
    assert r["uart"]["rx_bytes_per_s"] == 122 * 200
    assert any(p.startswith("uart rx") and "24400 B/s" in p and "+119.6 %" in p
               for p in r["problems"])


def test_text_log_does_not_fit_the_tx_line():
    r = report_for(log_form="text")
    assert r["fits"] is False
    assert r["uart"]["tx_bytes_per_s"] > r["uart"]["capacity_bytes_per_s"]
    assert any(p.startswith("uart tx: the log needs") for p in r["problems"])
    assert r["uart"]["log_records_dropped"] > 0


def test_slow_cpu_does_not_fit_the_loop():
    r = report_for(seconds=3.0, f_cpu_hz=1_000_000)
    assert r["fits"] is False
    assert r["loop"]["cycles_budget"] == 5000
    assert any(p.startswith("loop:") for p in r["problems"])


def test_a_timer_paced_tick_stuck_in_its_imu_task_is_named():
    """At 1 MHz the VN-100's bytes come faster than the timer-paced IMU task parses them, so it
    never finds the RX ring empty and its tick never ends: no overrun is ever counted, and the
    report must say why the loop fails all the same."""
    r = report_for(seconds=3.0, f_cpu_hz=1_000_000, pacing="timer")
    assert r["fits"] is False and r["loop"]["ticks"] == 0 and r["loop"]["overruns"] == 0
    stuck = [p for p in r["problems"] if p.startswith("loop: the tick begun at")]
    assert len(stuck) == 1 and "the bytes come faster than it parses them" in stuck[0]
    assert r["loop"]["missed_ticks"] > 300


def test_cli_json(capsys):
    assert main(["budget", "--seconds", "1", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    for key in ("cycles_budget", "cycles_mean", "cycles_max", "overruns"):
        assert key in obj["loop"]
    for key in ("baud_actual", "baud_error_pct", "rx_bytes_per_s", "tx_bytes_per_s",
                "capacity_bytes_per_s"):
        assert key in obj["uart"]
    assert isinstance(obj["sram_bytes"], int) and obj["fits"] is True


def test_cli_text_names_the_failure(capsys):
    assert main(["budget", "--seconds", "1", "--imu-format", "ascii"]) == 0
    out = capsys.readouterr().out
    assert "fits: NO" in out and "uart rx" in out


@pytest.mark.parametrize("argv", [["--fcpu", "abc"], ["--baud", "3000000"], ["--seconds", "-1"],
                                  ["--imu-rate", "0"]])
def test_bad_flags_one_line_exit_2(argv, capsys):
    assert main(["budget", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("kaylion: error:")


def test_a_tick_after_a_lost_packet_has_two_periods_of_cycles():
    from types import SimpleNamespace

    from tools.budget import tick_periods

    ticks = [SimpleNamespace(start_cycle=c) for c in (1000, 41000, 121500, 161000, 161500)]
    assert tick_periods(ticks, 40_000, "imu", 0) == [1, 1, 2, 1, 1]
    assert tick_periods(ticks, 40_000, "timer", 0) == [1] * 5  # a timer tick has its period


def test_imu_corruption_is_not_an_uncounted_overrun():
    """At 1 % of IMU bytes bit-flipped, a tick after a packet the CRC rejected is charged the
    parse of two packets' bytes: more than one period's cycles, spent over two. The firmware
    counts no overrun; the budget holds that tick to its two periods and agrees."""
    import dataclasses

    from tools.flight import Flight
    from tools.report import flight_report
    from tools.scenario import load_scenario

    sc = load_scenario("imu_corruption")
    sc = dataclasses.replace(sc, duration_s=12.0, faults=tuple(
        dataclasses.replace(f, rate=0.01) if f.kind == "imu_corruption" else f
        for f in sc.faults))
    result = Flight(sc).run()
    report = flight_report(result, 12.0)
    loop = report["loop"]
    assert loop["cycles_max"] > loop["cycles_budget"]  # one tick's work is over one period
    assert loop["overruns"] == 0 and loop["late_ticks"] <= 1  # the boot's backlog tick
    assert 10 < loop["margin_pct"] < 20 and report["fits"], report["problems"]
