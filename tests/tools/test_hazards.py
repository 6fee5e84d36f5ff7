"""Hazards on the wires (tools/hazards.py, README "Hazards on the wires"): the OpenLog escape
that a binary log can carry, how kaylion's card avoids it, and the warnings that say so."""

import dataclasses
import subprocess
import sys

import pytest

from firmware_model.mixer import MixerConfig, mix
from firmware_model.settings import FirmwareSettings
from protocols import openlog
from protocols.logrecord import decode_card
from tools.flight import Flight, prepare_card
from tools.hazards import EscapeRuns, card_config, escape_throttle_band, openlog_escape_warnings
from tools.report import flight_report, summary_lines
from tools.scenario import ScenarioError, load_scenario, parse_scenario

OPENLOG_DEFAULT = {"escape_count": 3}  # OpenLog's own CONFIG.TXT default: three Ctrl-Z


def _fly(card: dict):
    scenario = dataclasses.replace(load_scenario("openlog_escape"), openlog=card)
    result = Flight(scenario).run()
    report = flight_report(result, scenario.duration_s)
    log = {n: d for n, d in result.card.items() if n.startswith("LOG")}
    return result, report, decode_card(sorted(log.items()))


def test_an_idle_spin_stops_the_logger_on_openlogs_default_card_and_not_on_kaylions():
    stopped, report, card = _fly(OPENLOG_DEFAULT)
    assert stopped.escape_runs > 0 and report["openlog"]["escaped"]
    assert stopped.openlog.stats.dropped_not_logging > 100_000  # everything after the idle
    last = card.records[-1].values[1]  # t_ms of the last record on the card
    assert 3_400 <= last <= 3_700  # the idle spin starts at 3.5 s
    lines = summary_lines(stopped, report, 1.0)
    assert any("left logging for its command shell" in line for line in lines)

    kept, report, card = _fly({})
    assert kept.escape_runs == stopped.escape_runs  # the same bytes went down the line
    assert not report["openlog"]["escaped"] and report["warnings"] == []
    assert report["openlog"]["escape_count"] == 0
    assert card.records[-1].values[1] > 19_000 and len(card.records) > 3_500
    assert kept.openlog.stats.recorded == kept.openlog.stats.received


def test_the_band_is_where_the_mixer_gives_every_motor_the_escape_char():
    s = FirmwareSettings.load()
    lo, hi = escape_throttle_band(s)
    assert (lo, hi) == (1104, 1107)
    # at the band's ends, straight from the mixer: all four compare values 0x1A, and not outside
    cfg = MixerConfig(s.battery_nominal_mv)
    mv = {t: (t - 1000) * s.battery_nominal_mv // 1000 for t in (lo - 1, lo, hi, hi + 1)}
    assert mix(cfg, mv[lo], 0, 0, 0).compare == (26,) * 4
    assert mix(cfg, mv[hi + 1], 0, 0, 0).compare != (26,) * 4


def test_warnings_only_for_a_binary_log_on_a_card_that_escapes():
    s = FirmwareSettings.load()
    assert openlog_escape_warnings(s, card_config(s.baud)) == []
    warn = openlog_escape_warnings(s, openlog.OpenLogConfig(baud=s.baud))
    assert len(warn) == 1 and "1104..1107 us" in warn[0] and "escape count to 0" in warn[0]
    text_log = s.with_overrides(log_form="text")
    assert openlog_escape_warnings(text_log, openlog.OpenLogConfig(baud=s.baud)) == []


def test_kaylion_budget_warns_for_a_card_with_escape_detection(tmp_path):
    card = tmp_path / "CONFIG.TXT"
    card.write_bytes(openlog.config_file_bytes(openlog.OpenLogConfig(baud=115200)))
    out = subprocess.run([sys.executable, "-m", "tools", "budget", "--seconds", "1.5",
                          "--card", str(card)], capture_output=True, text=True, check=True)
    assert "warning: openlog: the card's CONFIG.TXT keeps escape detection" in out.stdout
    safe = subprocess.run([sys.executable, "-m", "tools", "budget", "--seconds", "1.5"],
                          capture_output=True, text=True, check=True)
    assert "warning" not in safe.stdout


def test_kaylions_new_card_turns_escape_detection_off():
    from firmware_model.openlog_firmware import SdCard

    card = prepare_card(SdCard(), 115200)
    parsed = openlog.parse_config(card.files[openlog.CONFIG_FILE_NAME].decode())
    assert parsed.escape_count == 0 and parsed.baud == 115200


def test_escape_runs_counts_a_run_split_across_blocks_once():
    tap = EscapeRuns(0x1A, 3)
    for block in (b"ab\x1a\x1a", b"\x1a\x1a\x1a", b"x\x1a\x1a", b"y", b"\x1a\x1a\x1a"):
        tap.on_bytes(None, [], block)
    assert tap.runs == 2


@pytest.mark.parametrize("table, message", [
    ("[openlog]\nescape_count = 300\n", "openlog.escape_count: 300 is outside 0..254"),
    ("[openlog]\nescape_char = 0\n", "openlog.escape_char: 0 is outside 1..127"),
    ("[openlog]\nbaud = 9600\n", "openlog.baud: unknown key"),
    ('[[faults]]\nkind = "imu_binary_output"\nrate = 1.0\n',
     'faults[0].kind: imu_binary_output needs firmware.imu_format = "ascii"'),
    ('[[faults]]\nkind = "ppm_separator_loss"\n', "faults[0].rate: missing"),
])
def test_a_bad_hazard_key_is_one_line(table, message):
    with pytest.raises(ScenarioError) as err:
        parse_scenario("duration_s = 1.0\n" + table, "s.toml")
    assert message in str(err.value) and "\n" not in str(err.value)


class _Pin:
    """A tap on the PPM pin: its waveform after the fault, as (level0, times) windows."""

    def __init__(self) -> None:
        self.windows: list[tuple[int, list[int]]] = []

    def on_edges(self, wire, level0: int, times: list[int]) -> None:
        self.windows.append((level0, list(times)))


def test_a_lost_ppm_separator_costs_frames_never_a_shifted_stick():
    from protocols.edges import Edge
    from protocols.ppm import ARDUPILOT_RULES, PpmEdgeDecoder, PpmFrame

    flight = Flight(load_scenario("ppm_separator_loss"))
    pin = _Pin()
    flight.vehicle.wires["rx31d.ppm->avr.icp1"].taps.append(pin)
    result = flight.run()
    report = flight_report(result, 30.0)
    lost = report["ppm_link"]["separators_lost"]
    assert lost >= 10 and report["ppm"]["frames_rejected"] >= lost
    # no shortened frame reached the sticks: aileron and elevator are centred throughout
    log = {n: d for n, d in result.card.items() if n.startswith("LOG")}
    records = decode_card(sorted(log.items())).records
    assert {(r.values[9], r.values[10]) for r in records} <= {(1500, 1500), (0, 0)}
    # ArduPilot's PPMSum rules on the same pin publish frames one channel short
    edges = [Edge(t, level0 ^ (i & 1)) for level0, times in pin.windows
             for i, t in enumerate(times)]
    frames = [f for f in PpmEdgeDecoder(ARDUPILOT_RULES).feed(edges) if isinstance(f, PpmFrame)]
    def as_sent(w: tuple) -> bool:  # ail, ele 1500 us; rud 1000, 1500 or 2000; aux 1000
        def near(x, v):
            return x is not None and abs(x - v) < 20_000
        return len(w) == 7 and near(w[1], 1_500_000) and near(w[2], 1_500_000) and any(
            near(w[3], v) for v in (1_000_000, 1_500_000, 2_000_000)) and all(
            near(x, 1_000_000) for x in w[4:])

    wrong = [f for f in frames if not as_sent(f.widths_ns)]
    assert len(wrong) >= lost // 2 and all(len(f.widths_ns) < 7 for f in wrong)
    # and in some the throttle position carries the aileron: the frame lost its throttle
    assert any(f.widths_ns[:2] == (1_500_000, 1_500_000) for f in wrong)


def test_a_dollar_in_a_second_binary_output_costs_the_ascii_firmware_a_sentence():
    result = Flight(load_scenario("vn100_second_output")).run()
    report = flight_report(result, 12.0)
    with_dollar = report["imu_link"]["binary_packets_with_dollar"]
    assert report["imu_link"]["binary_packets_added"] == 400 and with_dollar >= 30
    clean = Flight(dataclasses.replace(load_scenario("vn100_second_output"), faults=())).run()
    lost = clean.firmware.imu_rx.good - result.firmware.imu_rx.good
    # one sentence per packet holding a `$` (fewer: a 0x0A after the `$` ends the false line)
    assert with_dollar - 5 <= lost <= with_dollar


def test_the_binary_receiver_ignores_a_dollar_vn_inside_a_packet():
    import struct

    from firmware_model.cycles import default_costs
    from firmware_model.vn100_rx import Vn100BinaryReceiver
    from protocols.vn100 import Vn100Framer, build_ascii, build_binary

    # a yaw whose float32 bytes are `$VN` then the exponent: 51.58 deg
    yaw = struct.unpack("<f", b"$VNB")[0]
    packet = build_binary({"yaw_pitch_roll": (yaw, 1.0, 2.0), "angular_rate": (0.0,) * 3,
                           "accel": (0.0, 0.0, -9.8)})
    assert b"$VN" in packet
    sentence = build_ascii("VNYMR", [1.0] * 12)
    stream = (packet + sentence) * 20
    rx = Vn100BinaryReceiver(0x01, 0x0128, default_costs())
    assert len(rx.feed(stream)[1]) == 20
    framer = Vn100Framer()
    out = [*framer.feed(stream), *framer.flush()]
    assert framer.binary_frames == 20 and framer.ascii_frames == 20 and len(out) == 40


def test_a_text_log_record_longer_than_the_tx_ring_is_always_dropped():
    result = Flight(load_scenario("log_text_ring")).run()
    report = flight_report(result, 12.0)
    lg = result.firmware.logger
    assert lg.max_record_len > result.firmware.usart.tx_capacity
    assert lg.dropped > 0.8 * (lg.records + lg.dropped)
    assert any("can never fit the 63-byte TX ring" in p for p in report["problems"])
