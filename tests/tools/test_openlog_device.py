"""The OpenLog device model: boot, naming, CONFIG.TXT, buffering, sync and power-off loss."""

import pytest

from firmware_model.uart_sampling import SenderBaud
from protocols import openlog
from tools.cosim.openlog_device import (
    IDLE_SYNC_NS,
    OpenLogDevice,
    SdCard,
    SdTiming,
    virgin_eeprom,
)

AVR_8MHZ_115200 = SenderBaud.of_avr(8_000_000, 8, True)  # 111,111 baud
BYTE_NS = 90_000  # one 8N1 byte at 111,111 baud
FAST = SdTiming(stall_per_block=0.0)


def card_for(baud: int) -> SdCard:
    return SdCard.from_files({"CONFIG.TXT": openlog.config_file_bytes(
        openlog.OpenLogConfig(baud=baud))})


def stream(dev: OpenLogDevice, t0: int, data: bytes, gap_ns: int = BYTE_NS) -> int:
    t = t0
    for b in data:
        dev.receive(t, b)
        t += gap_ns
    return t


def test_virgin_openlog_creates_config_and_log00000():
    card = SdCard()
    dev = OpenLogDevice(card, SenderBaud(9600), timing=FAST)
    dev.power_on(0)
    assert dev.log_name == "LOG00000.TXT"
    assert card.files["CONFIG.TXT"] == openlog.config_file_bytes(
        openlog.OpenLogConfig(baud=9600, max_filesize_mb=255, max_filenum=255))
    assert bytes(dev.tx) == b"12<"


def test_second_power_up_takes_the_next_number():
    card, ee = card_for(115200), virgin_eeprom()
    for expected in ("LOG00000.TXT", "LOG00001.TXT", "LOG00002.TXT"):
        dev = OpenLogDevice(card, AVR_8MHZ_115200, eeprom=ee, timing=FAST)
        dev.power_on(0)
        assert dev.log_name == expected
        t = stream(dev, dev.ready_ns, b"hello\r\n")
        dev.power_off(t + 2 * IDLE_SYNC_NS)
    assert card.snapshot()["LOG00002.TXT"] == b"hello\r\n"


def test_bytes_before_the_config_baud_applies_are_dropped_and_counted():
    card = card_for(115200)  # virgin EEPROM boots at 9600 until CONFIG.TXT is read
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    t = stream(dev, 0, b"x" * 100, gap_ns=1_000_000)  # the first 100 ms
    assert dev.stats.dropped_wrong_baud == 100
    t = stream(dev, dev.ready_ns, b"kept")
    dev.power_off(t + 2 * IDLE_SYNC_NS)
    assert card.snapshot()[dev.log_name] == b"kept"


def test_idle_sync_keeps_data_and_no_idle_loses_it_at_power_off():
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    t = stream(dev, dev.ready_ns, b"A" * 600)
    t = stream(dev, t + IDLE_SYNC_NS + 10_000_000, b"B" * 50)  # a sync happens in the gap
    dev.power_off(t)  # no idle after the Bs: they were never synced
    assert card.snapshot()[dev.log_name] == b"A" * 600
    assert dev.stats.lost_unsynced == 50
    assert dev.stats.syncs == 1


def test_ring_overflow_during_a_card_stall_is_counted_not_silent():
    stall = SdTiming(stall_per_block=1.0, stall_ns=200_000_000)
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=stall)
    dev.power_on(0)
    data = bytes(i % 251 for i in range(4000))
    t = stream(dev, dev.ready_ns, data)
    dev.power_off(t + 2 * IDLE_SYNC_NS)
    kept = card.snapshot()[dev.log_name]
    st = dev.stats
    assert st.dropped_ring_full > 0
    assert len(kept) + st.dropped_ring_full == len(data)
    assert st.max_ring_fill == 511


def test_escape_sequence_ends_logging_and_truncates_the_escape_chars():
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    t = stream(dev, dev.ready_ns, b"data")
    t = stream(dev, t + 10_000_000, bytes([26, 26, 26]))
    t = stream(dev, t + 10_000_000, b"after")
    dev.power_off(t + 2 * IDLE_SYNC_NS)
    assert card.snapshot()[dev.log_name] == b"data"
    assert bytes(dev.tx).endswith(b"~>")
    assert dev.stats.dropped_not_logging == 5


@pytest.mark.parametrize("baud", [9600, 57600, 115200])
def test_config_baud_change_is_written_to_eeprom_and_config(baud):
    card = card_for(baud)
    ee = virgin_eeprom()
    dev = OpenLogDevice(card, SenderBaud(baud), eeprom=ee, timing=FAST)
    dev.power_on(0)
    assert (ee[0x09] << 16 | ee[0x0A] << 8 | ee[0x0B]) == baud
    assert openlog.parse_config(card.files["CONFIG.TXT"].decode()).baud == baud
