"""The OpenLog firmware model: boot, naming, CONFIG.TXT, buffering, sync and power-off loss; and
its block receive against the byte-at-a-time reference (tests/oracles/openlog.py)."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_model.openlog_firmware import (
    IDLE_SYNC_NS,
    MB_BYTES,
    OpenLogDevice,
    OpenLogInputError,
    SdCard,
    SdTiming,
    virgin_eeprom,
)
from firmware_model.uart_sampling import SenderBaud
from protocols import openlog
from tests.oracles.openlog import receive_bytes

AVR_8MHZ_115200 = SenderBaud.of_avr(8_000_000, 8, True)  # 111,111 baud
BYTE_NS = 90_000  # one 8N1 byte at 111,111 baud
FAST = SdTiming(stall_ppm=0)


def card_for(baud: int) -> SdCard:
    return SdCard.from_files({"CONFIG.TXT": openlog.config_file_bytes(
        openlog.OpenLogConfig(baud=baud))})


def stream(dev: OpenLogDevice, t0: int, data: bytes, gap_ns: int = BYTE_NS) -> int:
    times = [t0 + k * gap_ns for k in range(len(data))]
    dev.receive_block(times, data)
    return t0 + len(data) * gap_ns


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


def test_a_sync_keeps_the_data_and_what_follows_the_last_is_lost_at_power_off():
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    t = stream(dev, dev.ready_ns, b"A" * 600)
    t = stream(dev, t + IDLE_SYNC_NS + 10_000_000, b"B" * 50)  # a sync happens in the gap
    dev.power_off(t)  # no idle after the Bs: they were never synced
    assert card.snapshot()[dev.log_name] == b"A" * 600
    assert dev.stats.lost_unsynced == 50
    assert dev.stats.syncs == 1


def test_continuous_logging_is_synced_every_500_ms_at_an_empty_read():
    """OpenLog.ino (HEAD 140fe56) `appendFile`: the sync runs on `else if ((millis() -
    lastSyncTime) > MAX_IDLE_TIME_MSEC)`, the else of a read that returned bytes (line 609), and
    lastSyncTime is set on entry (line 487) and after each wake (line 632). 3 s of 100-byte
    bursts every 10 ms, then power-off: at 111,111 baud a byte takes 90 us and a read 40 us, so
    reads come back empty between bytes too, and the file is synced about every 503 ms (the
    500 ms, then the sync's two block writes before the next byte wakes it): 5 times, losing
    only what came after the last (all 30,000 bytes under the rule "after 500 ms of silence")."""
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    t0 = dev.ready_ns
    for k in range(300):
        stream(dev, t0 + k * 10_000_000, bytes([65 + k % 26]) * 100)
        dev.advance(t0 + k * 10_000_000 + 9_500_000)  # as the flight loop does, every step
    dev.power_off(t0 + 3_000_000_000)
    st = dev.stats
    assert st.syncs == 5 and st.sleeps == 5
    sent = b"".join(bytes([65 + k % 26]) * 100 for k in range(300))
    kept = card.snapshot()[dev.log_name]
    assert kept == sent[:len(kept)] and st.lost_unsynced == len(sent) - len(kept)
    last_sync_ms = 5 * (500 + 2 * FAST.block_write_ns / 1e6)  # each wake waits out its sync
    assert abs(len(kept) / 10 - last_sync_ms) < 10  # 10 bytes per ms were sent


def test_the_byte_that_wakes_openlog_is_kept_and_one_during_the_sync_waits_for_it():
    """After the sync OpenLog calls sleep_mode() in SLEEP_MODE_IDLE (OpenLog.ino HEAD 140fe56
    lines 214, 548): the USART runs in Idle mode, its RX-complete interrupt wakes the CPU and its
    ISR stores the byte (ATmega328P datasheet Atmel-8271H §10.1 table 10-1, §10.4), so the
    waking byte is recorded. A byte that arrives during the sync itself is stored by its ISR
    before the SLEEP instruction and does not wake it: it waits in the ring for the next byte
    (and is lost if the power goes first)."""
    card = card_for(115200)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    stream(dev, dev.ready_ns, b"first")
    sync_at = dev.ready_ns + IDLE_SYNC_NS + 1  # the first empty read past lastSyncTime + 500 ms
    dev.advance(sync_at)
    assert dev.stats.syncs == 1 and dev._sleep_from == sync_at + 2 * FAST.block_write_ns
    dev.receive_block([sync_at + 1_000_000], b"d")  # during the sync's two block writes
    dev.advance(sync_at + 10 * IDLE_SYNC_NS)  # asleep all the while: "d" waits, unread
    assert bytes(dev._ring) == b"d" and dev.stats.recorded == len(b"first")
    wake = sync_at + 10 * IDLE_SYNC_NS + 1000
    dev.receive_block([wake], b"w")  # wakes it; read with "d" at once
    dev.advance(wake + 2 * IDLE_SYNC_NS)  # 500 ms after the wake: synced again
    assert dev.stats.sleeps == 2 and dev._last_sync == wake
    dev.power_off(wake + 3 * IDLE_SYNC_NS)
    assert card.snapshot()[dev.log_name] == b"firstdw"
    # the same byte during a sync, but the power goes before any byte wakes OpenLog
    dev = OpenLogDevice(card_for(115200), AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    stream(dev, dev.ready_ns, b"first")
    dev.advance(sync_at)
    dev.receive_block([sync_at + 1_000_000], b"d")
    dev.power_off(sync_at + IDLE_SYNC_NS)
    assert dev.card.snapshot()[dev.log_name] == b"first"
    assert dev.stats.dropped_not_logging == 1


def test_ring_overflow_during_a_card_stall_is_counted_not_silent():
    stall = SdTiming(stall_ppm=1_000_000, stall_ns=200_000_000)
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


def _eeprom_with(number: int, cfg: openlog.OpenLogConfig) -> bytearray:
    """The EEPROM an OpenLog holding `cfg` and file number `number` has."""
    ee = virgin_eeprom()
    dev = OpenLogDevice(SdCard.from_files({"CONFIG.TXT": openlog.config_file_bytes(cfg)}),
                        AVR_8MHZ_115200, eeprom=ee, timing=FAST)
    dev.power_on(0)
    ee[0x03], ee[0x04] = number & 0xFF, number >> 8
    return ee


def test_log_numbering_is_heads_the_eeprom_number_used_as_stored():
    """OpenLog.ino HEAD 140fe56 `newLog`: the decrement `if (newFileNumber > 0)
    newFileNumber--;` is commented out (line 344, since commit 52bf9b1, the commit that added
    maxFilesize/maxFilenum): EEPROM 5 on an empty card gives LOG00005.TXT; EEPROM 2 with an empty
    LOG00001.TXT gives LOG00002.TXT (the empty file below the number is never looked at)."""
    cfg = openlog.OpenLogConfig(baud=115200)
    dev = OpenLogDevice(card_for(115200), AVR_8MHZ_115200, eeprom=_eeprom_with(5, cfg),
                        timing=FAST)
    dev.power_on(0)
    assert dev.log_name == "LOG00005.TXT" and (dev.eeprom[0x03], dev.eeprom[0x04]) == (6, 0)
    card = card_for(115200)
    card.write_file("LOG00001.TXT", b"")
    dev = OpenLogDevice(card, AVR_8MHZ_115200, eeprom=_eeprom_with(2, cfg), timing=FAST)
    dev.power_on(0)
    assert dev.log_name == "LOG00002.TXT"


def test_rotate_wraps_truncates_and_rolls_over_when_full():
    """OpenLog.ino HEAD 140fe56, MODE_ROTATE: maxFilenum 2 and EEPROM 3 open LOG00000.TXT
    (`newLog` lines 329-332, no existence search, lines 348-353), truncated (O_TRUNC, appendFile
    lines 465-471); when totalBytesWritten reaches maxFilesize MB after a write the file is
    synced and closed, `~` sent (lines 591-606), and loop() opens the next (line 277)."""
    cfg = openlog.OpenLogConfig(baud=115200, mode=openlog.MODE_ROTATE, max_filesize_mb=1,
                                max_filenum=2)
    card = SdCard.from_files({"CONFIG.TXT": openlog.config_file_bytes(cfg),
                              "LOG00000.TXT": b"old data", "LOG00002.TXT": b"x"})
    ee = _eeprom_with(3, cfg)
    dev = OpenLogDevice(card, AVR_8MHZ_115200, eeprom=ee, timing=FAST)
    dev.power_on(0)
    assert dev.log_name == "LOG00000.TXT" and card.snapshot()["LOG00000.TXT"] == b""
    assert (ee[0x03], ee[0x04]) == (1, 0)
    data = bytes(i % 251 for i in range(MB_BYTES))
    t = stream(dev, dev.ready_ns, data + b"next", gap_ns=100_000)
    dev.power_off(t + 2 * IDLE_SYNC_NS)
    snap = card.snapshot()
    assert snap["LOG00000.TXT"] == data  # full at 1 MB, synced and closed
    assert snap["LOG00001.TXT"] == b"next" and dev.log_name == "LOG00001.TXT"
    assert dev.stats.rotations == 1 and bytes(dev.tx).endswith(b"<~<")


def test_config_txt_is_rewritten_only_when_a_value_differs_from_the_eeprom():
    """OpenLog.ino HEAD 140fe56 `readConfigFile`: recordNewSettings is set only where a parsed
    value differs from the setting read from EEPROM (lines 984-1057), and the file is rewritten
    only then (lines 1059-1061): a 7-field `115200,26,3,0,1,1,0` (the ROTATE fields default to
    100,100) on an EEPROM holding ...,100,100 is left as it is."""
    seven = b"115200,26,3,0,1,1,0\r\n"
    ee = _eeprom_with(0, openlog.OpenLogConfig(baud=115200, max_filesize_mb=100, max_filenum=100))
    card = SdCard.from_files({"CONFIG.TXT": seven})
    dev = OpenLogDevice(card, AVR_8MHZ_115200, eeprom=ee, timing=FAST)
    dev.power_on(0)
    assert card.files["CONFIG.TXT"] == seven and not dev.stats.config_rewritten
    assert dev.stats.config_corrections == 2  # the two missing fields, taken as 100,100
    # on a virgin EEPROM (255,255 in the ROTATE bytes) the values differ: rewritten
    card = SdCard.from_files({"CONFIG.TXT": seven})
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=FAST)
    dev.power_on(0)
    assert dev.stats.config_rewritten
    assert card.files["CONFIG.TXT"].startswith(b"115200,26,3,0,1,1,0,100,100\r\n")


@pytest.mark.parametrize("baud", [9600, 57600, 115200])
def test_config_baud_change_is_written_to_eeprom_and_config(baud):
    card = card_for(baud)
    ee = virgin_eeprom()
    dev = OpenLogDevice(card, SenderBaud(baud), eeprom=ee, timing=FAST)
    dev.power_on(0)
    assert (ee[0x09] << 16 | ee[0x0A] << 8 | ee[0x0B]) == baud
    assert openlog.parse_config(card.files["CONFIG.TXT"].decode()).baud == baud


# ------------------------------------------------------------------ batched receive

PLUS = ord("+")


def _device(timing: SdTiming, escape_char: int, escape_count: int, seed: int,
            mode: tuple[int, int] = (openlog.MODE_NEWLOG, 100)) -> OpenLogDevice:
    """An OpenLog at 115200 with these escape settings; `mode` is (mode, maxFilenum), ROTATE
    with maxFilesize 0 MB (every write fills the file: the only size a test stream reaches)."""
    cfg = openlog.OpenLogConfig(baud=115200, escape_char=escape_char, escape_count=escape_count,
                                mode=mode[0], max_filesize_mb=0, max_filenum=mode[1])
    card = SdCard.from_files({"CONFIG.TXT": openlog.config_file_bytes(cfg)})
    dev = OpenLogDevice(card, AVR_8MHZ_115200, timing=timing, seed=seed)
    dev.power_on(0)
    return dev


def _assert_same_state(one: OpenLogDevice, many: OpenLogDevice) -> None:
    for attr in ("_ring", "_ring_times", "_busy_until", "_last_rx", "_cache_fill", "_logging",
                 "_last_sync", "_sleep_from", "_rotate_left", "log_name"):
        assert getattr(many, attr) == getattr(one, attr), attr
    assert many._escape.received == one._escape.received
    assert many.card.files == one.card.files and many.card.dir_sizes == one.card.dir_sizes
    assert many.stats == one.stats
    assert many.tx == one.tx


def _batched_equals_per_byte(timing: SdTiming, escape_char: int, escape_count: int, seed: int,
                             batches: list[list[tuple[int, int]]],
                             advances: list[int | None],
                             mode: tuple[int, int] = (openlog.MODE_NEWLOG, 100)) -> OpenLogDevice:
    """Feed `batches` to one device through `receive_block` and to another byte by byte (the
    reference), with the same `advance` after each batch (None: none); assert both are in the
    same state after each advance, after power-off, and after bytes sent to it off. Returns the
    per-byte device."""
    one, many = (_device(timing, escape_char, escape_count, seed, mode) for _ in range(2))
    for batch, t_adv in zip(batches, advances, strict=True):
        receive_bytes(one, batch)
        many.receive_block([t for t, _ in batch], bytes(b for _, b in batch))
        if t_adv is not None:  # both have read what was due (receive may leave a read pending)
            one.advance(t_adv)
            many.advance(t_adv)
            _assert_same_state(one, many)
    end = max(t for batch in batches for t, _ in batch) + IDLE_SYNC_NS // 2
    one.power_off(end)
    many.power_off(end)
    assert many.card.snapshot() == one.card.snapshot()
    _assert_same_state(one, many)
    late = [(end + 1, 65), (end + 1, escape_char)]  # to a powered-off OpenLog
    receive_bytes(one, late)
    many.receive_block([t for t, _ in late], bytes(b for _, b in late))
    assert many.stats == one.stats
    return one


# Byte gaps (ns): same instant, faster than a read, OpenLog's own rate, slower than a read.
_GAPS = st.sampled_from([0, 0, 0, 10_000, 39_999, 40_000, 90_000, 90_000, 200_000, 1_000_000])
# Pauses between bursts: none, short, and past lastSyncTime + 500 ms.
_PAUSES = st.sampled_from([0, 90_000, 5_000_000, 80_000_000, IDLE_SYNC_NS, IDLE_SYNC_NS + 40_000,
                           IDLE_SYNC_NS + 40_001, IDLE_SYNC_NS + 40_000_000])


@st.composite
def _streams(draw):
    """Bursts of bytes (some long enough to overflow the ring while the card is busy) with
    escape chars among them, then a random chunking into batches and advance times."""
    escape_char = draw(st.sampled_from([26, PLUS]))
    alphabet = st.sampled_from([escape_char, 65, 66, 10, 0, 255, 26, PLUS])
    t = draw(st.integers(0, 6_000_000))  # bytes before OpenLog's UART is ready, sometimes
    events: list[tuple[int, int]] = []
    for _ in range(draw(st.integers(1, 6))):
        t += draw(_PAUSES)
        gap = draw(_GAPS)
        if draw(st.integers(0, 4)) == 0:  # a run of escape chars, as a user would type
            body = [escape_char] * draw(st.integers(1, 4))
        else:  # up to 1,600 bytes: more than a block, and enough to overflow the ring
            pattern = draw(st.lists(alphabet, min_size=1, max_size=12))
            size = draw(st.one_of(st.integers(1, 1600),
                                  st.sampled_from([510, 511, 512, 513, 1100, 1600])))
            body = (pattern * size)[:size]
        odd_gaps = draw(st.dictionaries(st.integers(0, len(body) - 1), _GAPS, max_size=6))
        for k, byte in enumerate(body):
            events.append((t, byte))
            t += odd_gaps.get(k, gap)
    cuts = sorted(draw(st.lists(st.integers(0, len(events)), max_size=12)))
    bounds = [0, *cuts, len(events)]
    batches = [events[a:b] for a, b in zip(bounds, bounds[1:], strict=False)]
    advances: list[int | None] = []
    lo = 0
    for k, batch in enumerate(batches):
        # as the flight loop: advance to a time at or after this batch, not after the next one
        lo = batch[-1][0] if batch else lo
        nxt = next((b[0][0] for b in batches[k + 1:] if b), lo)
        advances.append(draw(st.one_of(st.none(), st.integers(lo, max(lo, nxt)))))
    return escape_char, batches, advances


_TIMINGS = st.builds(
    SdTiming, uart_begin_ns=st.just(2_000_000), sd_init_ns=st.just(1_000_000),
    config_ns=st.just(1_000_000), per_file_scan_ns=st.just(100_000),
    chunk_ns=st.sampled_from([0, 40_000, 200_000]),
    block_write_ns=st.sampled_from([0, 1_500_000, 6_000_000]),
    stall_ns=st.sampled_from([20_000_000, 150_000_000]),
    stall_ppm=st.sampled_from([0, 300_000, 1_000_000]))


_MODES = st.sampled_from([(openlog.MODE_NEWLOG, 100)] * 4 + [(openlog.MODE_SEQLOG, 100),
                          (openlog.MODE_ROTATE, 0), (openlog.MODE_ROTATE, 3)])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stream=_streams(), timing=_TIMINGS, escape_count=st.sampled_from([0, 1, 2, 3, 3]),
       seed=st.integers(0, 2**31 - 1), mode=_MODES)
def test_receive_block_equals_the_byte_at_a_time_reference(stream, timing, escape_count, seed,
                                                           mode):
    escape_char, batches, advances = stream
    _batched_equals_per_byte(timing, escape_char, escape_count, seed, batches, advances, mode)


def test_the_batched_comparison_reaches_every_path():
    # One stream that drops bytes at the wrong baud, overflows the ring in a stall, writes
    # blocks, syncs when idle and finally escapes: batched and per byte still agree.
    timing = SdTiming(sd_init_ns=1_000_000, config_ns=1_000_000, stall_ppm=1_000_000,
                      stall_ns=50_000_000)
    events = [(k * BYTE_NS, 65 + k % 26) for k in range(3000)]  # from t=0: before ready
    t = events[-1][0] + 2 * IDLE_SYNC_NS  # past the card stalls, then a sync
    events += [(t + k * BYTE_NS, b) for k, b in enumerate(b"tail+++more")]
    batches = [events[k:k + 37] for k in range(0, len(events), 37)]
    advances = [batch[-1][0] for batch in batches]
    one = _batched_equals_per_byte(timing, PLUS, 3, 1, batches, advances)
    s = one.stats
    assert s.dropped_wrong_baud and s.dropped_ring_full and s.stalls and s.block_writes
    assert s.syncs >= 2 and s.dropped_not_logging == len(b"more")
    assert bytes(one.tx).endswith(b"~>")


def test_block_receive_refuses_times_out_of_order_and_mismatched_blocks():
    dev = _device(FAST, 26, 3, 0)
    with pytest.raises(OpenLogInputError, match="2 times for 1 bytes"):
        dev.receive_block([dev.ready_ns, dev.ready_ns + 1], b"a")
    with pytest.raises(OpenLogInputError, match="must not decrease"):
        dev.receive_block([dev.ready_ns + 2000, dev.ready_ns + 1000], b"ab")
    dev.receive_block([dev.ready_ns + 5000], b"c")
    with pytest.raises(OpenLogInputError, match="before the last byte"):
        dev.receive_block([dev.ready_ns + 4000], b"d")


@settings(max_examples=200, deadline=None)
@given(draws=st.integers(1, 400), seed=st.integers(0, 2**31 - 1),
       ppm=st.sampled_from([0, 1, 2000, 2001, 333_333, 999_999, 1_000_000]))
def test_the_integer_stall_draw_is_random_random_against_the_chance(draws, seed, ppm):
    # the card-stall rule in integers (53 random bits against ppm * 2**53 / 1e6, rounded up)
    # decides as `random.random() < ppm / 1e6` did on the same generator, draw for draw
    import random

    dev = OpenLogDevice(SdCard(), AVR_8MHZ_115200, timing=SdTiming(stall_ppm=ppm), seed=seed)
    ref = random.Random(seed)
    for _ in range(draws):
        assert (dev._stall_draw() < dev._stall_below) == (ref.random() < ppm / 1e6)
