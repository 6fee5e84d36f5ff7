"""The SparkFun OpenLog's firmware on its ATmega328 (16 MHz), on the flight CPU's TX line, writing
an emulated SD card.

The revision modelled is HEAD 140fe56 of sparkfun/OpenLog
(firmware/OpenLog_Firmware/OpenLog/OpenLog.ino; WIRE_FORMATS §2 [OL]); line numbers below are
that file's. What it models:
- Boot: `readSystemSettings` from its EEPROM (an erased EEPROM reads as 9600 baud, NEWLOG),
  the UART begun at that baud, `1`, SD init, `2`, `readConfigFile` (CONFIG.TXT is created from
  the EEPROM settings when missing; when a value it holds differs from the EEPROM's, the EEPROM
  takes the file's values, the file is rewritten and the UART is begun again at the new baud;
  a file whose values all match is left alone, missing fields and all, lines 984-1061), then
  `newLog` (`protocols.openlog.next_log_file`: HEAD's numbering, and ROTATE's wrap) and
  `appendFile`'s open (O_APPEND, or O_TRUNC in ROTATE, lines 458-471), `<`. The boot
  characters go out on OpenLog's TX, which is not wired to anything on KayLion: they are kept
  in `tx` for inspection.
- Receive: a 512-byte ring buffer (`SerialPort<0, 512, 0>`) filled by the RX interrupt; a byte
  arriving when it is full is dropped and counted. Bytes sent while OpenLog's UART is not yet at
  the sender's baud are garbage to it; the model drops them and counts them (it does not try to
  reproduce the garbage).
- Record: `appendFile` takes up to 255 bytes at a time from the ring into the file. SdFat
  writes the card a 512-byte block at a time; each block write keeps the loop busy for
  `SdTiming.block_write_ns`, and now and then (a seeded draw per block, `stall_ppm` in a
  million) for a long `stall_ns`, the card-internal erase/wear-levelling pauses behind
  OpenLog's known losses at 115200 baud (WIRE_FORMATS §2: "SD write latency spikes of ~150 ms
  are normal"). The draw is an integer one: 53 random bits, as `random.random()` takes them,
  against the chance's share of 2**53.
- Sync, as the code has it, not as its comment says: `appendFile` syncs on
  `else if ((millis() - lastSyncTime) > MAX_IDLE_TIME_MSEC)`, the `else` of "the read returned
  bytes" (lines 531 and 609), and `lastSyncTime` is set only on entry (line 487) and after each
  wake from sleep (lines 554 and 632). So the file is synced whenever a read comes back empty
  more than 500 ms after the last sync or wake: during continuous logging with any gap between
  records, about every 500 ms, not only after 500 ms of silence. A sync writes the file's
  cached data block and its directory entry (`SYNC_BLOCK_WRITES` block writes, each with its
  stall draw, when the file grew since the last sync). Bytes written after the last sync are
  lost at power-off (the directory entry still holds the old size); `power_off` truncates them
  and counts them. `millis()` ticks every 1.024 ms at 16 MHz; the model compares exact ns.
- Sleep and wake: after the sync the firmware powers Timer0 and SPI down and calls
  `sleep_mode()` in SLEEP_MODE_IDLE (set in `setup`, line 214). In Idle mode the CPU clock
  stops but clkIO runs, so the USART keeps receiving (ATmega328P datasheet, Atmel-8271H
  §10.1 table 10-1 and §10.4 "Idle Mode"): the byte that wakes it is received whole, its
  RX-complete interrupt is the wake-up source (the MCU is held 4 cycles more, runs the ISR,
  which stores the byte in the ring, and resumes after SLEEP; §10.1), so it is kept, and
  read with whatever the ring holds. Any byte wakes it, one the full ring then drops too.
  A byte that arrives during the sync, before the SLEEP instruction, has its interrupt served
  at once and does not wake it: it waits in the ring until the next byte arrives. On the wake
  the escape count is cleared and `lastSyncTime` set (lines 553-554, 631-632); the few microseconds of
  the wake are not modelled.
- ROTATE (mode 3): the file is opened with O_TRUNC; when `totalBytesWritten` reaches
  maxFilesize MB after a write (lines 513-528, 591-606), the file is synced and closed, `~`
  sent, and `loop()` calls `newLog` again for the next file (line 277).
- Escape: `EscapeDetector` on each chunk; on escape the file is synced, truncated by the escape
  count, `~` is sent, and OpenLog sits in its command shell (further bytes are counted, not
  recorded).

`receive_block(times, data)` takes the line's bytes as the wire carries them, a block at a
time, and does per read what the firmware does per byte (tests/oracles/openlog.py feeds the
same streams a byte at a time; the tests hold the two equal on random streams).

Timing figures the source does not give are marked [UNCONFIRMED] where they are defined.
Time is integer nanoseconds; the device never reads a wall clock. Integers only.
"""

from __future__ import annotations

import random
from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field

from firmware_model.errors import FirmwareModelError
from firmware_model.uart_sampling import ReceiverTiming, SenderBaud, analyse_link
from firmware_model.usart import usart_setting_for
from protocols import openlog
from protocols.openlog import OpenLogConfig

__all__ = ["OpenLogDevice", "SdCard", "SdTiming", "OpenLogStats", "OpenLogInputError",
           "virgin_eeprom", "EEPROM_BYTES"]

RX_RING_BYTES = 512  # SerialPort<0, 512, 0>
LOCAL_BUFFER_BYTES = 255  # LOCAL_BUFF_SIZE
SD_BLOCK_BYTES = 512
IDLE_SYNC_NS = 500_000_000  # MAX_IDLE_TIME_MSEC: an empty read more than this after lastSyncTime syncs
# A sync writes the file's cached data block and the block of its directory entry (SdFat's
# sync: the cache flushed, the entry read, updated and written back) [UNCONFIRMED: SdFat's
# cache and FAT details are not modelled; two block writes is the estimate].
SYNC_BLOCK_WRITES = 2
MB_BYTES = 1_048_576  # maxFilesizeBytes = setting_max_filesize_MB * 1048576
OPENLOG_F_CPU_HZ = 16_000_000

EEPROM_BYTES = 1024
_EE_MODE, _EE_FILE_LSB, _EE_FILE_MSB = 0x02, 0x03, 0x04
_EE_ESCAPE, _EE_ESCAPE_COUNT, _EE_VERBOSE, _EE_ECHO = 0x05, 0x06, 0x07, 0x08
_EE_BAUD_HIGH, _EE_BAUD_MID, _EE_BAUD_LOW, _EE_IGNORE_RX = 0x09, 0x0A, 0x0B, 0x0C
_EE_MAX_FILESIZE, _EE_MAX_FILENUM = 0x0D, 0x0E


@dataclass(frozen=True, slots=True)
class SdTiming:
    """How long OpenLog's boot steps and card writes take. All [UNCONFIRMED] estimates."""

    uart_begin_ns: int = 2_000_000  # reset to NewSerial.begin
    sd_init_ns: int = 250_000_000  # sd.begin on a freshly formatted card
    config_ns: int = 10_000_000  # read (and possibly rewrite) CONFIG.TXT
    per_file_scan_ns: int = 2_000_000  # newLog probes one existing name
    chunk_ns: int = 40_000  # one NewSerial.read + workingFile.write into the cache
    block_write_ns: int = 1_500_000  # one 512-byte block over SPI plus card busy
    stall_ns: int = 150_000_000  # occasional card-internal pause
    stall_ppm: int = 2000  # chance of a stall on any block write, per million (0.2 %)


@dataclass
class SdCard:
    """An SD card's root folder: file name (upper-case 8.3) -> contents.

    `dir_sizes` is what the FAT directory records for each file; it lags `files` until a sync,
    and only the recorded size survives a power cut.
    """

    files: dict[str, bytearray] = field(default_factory=dict)
    dir_sizes: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_files(cls, files: dict[str, bytes]) -> SdCard:
        card = cls()
        for name, data in files.items():
            card.files[name.upper()] = bytearray(data)
            card.dir_sizes[name.upper()] = len(data)
        return card

    def snapshot(self) -> dict[str, bytes]:
        """What a card reader sees: each file cut at its directory size."""
        return {name: bytes(data[: self.dir_sizes.get(name, 0)])
                for name, data in sorted(self.files.items())}

    def write_file(self, name: str, data: bytes) -> None:
        self.files[name] = bytearray(data)
        self.dir_sizes[name] = len(data)


@dataclass
class OpenLogStats:
    received: int = 0  # bytes whose stop bit reached OpenLog's RX pin
    recorded: int = 0  # bytes written into the log file
    dropped_ring_full: int = 0
    dropped_wrong_baud: int = 0  # before OpenLog's UART matched the sender
    dropped_not_logging: int = 0  # after an escape, or when newLog failed
    lost_unsynced: int = 0  # recorded but never synced before power-off
    syncs: int = 0
    sleeps: int = 0  # idle-mode sleeps after a sync (each ended by the next byte, if any)
    rotations: int = 0  # ROTATE: files closed full and the next one opened
    block_writes: int = 0
    stalls: int = 0
    max_ring_fill: int = 0
    config_rewritten: bool = False
    config_corrections: int = 0


_RANDOM_BITS = 53  # random.random()'s resolution: (27 bits << 26 | 26 bits) / 2**53


class OpenLogInputError(FirmwareModelError):
    """Bytes handed to the OpenLog out of time order, or with times and bytes mismatched."""


def _run_cuts(times: list[int], min_gap: int) -> list[int] | None:
    """The indices j whose gap from byte j-1 is below `min_gap` (byte j arrives while byte
    j-1 is read): a run of one-byte reads cannot go on into them. None when the times are not
    in order."""
    cuts = []
    prev = times[0]
    for j in range(1, len(times)):
        t = times[j]
        gap = t - prev
        if gap < 0:
            return None
        if gap < min_gap:
            cuts.append(j)
        prev = t
    return cuts


def virgin_eeprom() -> bytearray:
    return bytearray([0xFF] * EEPROM_BYTES)


class OpenLogDevice:
    """One OpenLog, its EEPROM and the card in it, fed timestamped bytes from a sender."""

    def __init__(self, card: SdCard, sender: SenderBaud, *, eeprom: bytearray | None = None,
                 timing: SdTiming | None = None, seed: int = 0) -> None:
        self.card = card
        self.sender = sender
        self.eeprom = eeprom if eeprom is not None else virgin_eeprom()
        self.timing = timing or SdTiming()
        if not 0 <= self.timing.stall_ppm <= 1_000_000:
            raise ValueError(f"SdTiming.stall_ppm: must be 0..1000000, got {self.timing.stall_ppm}")
        # a draw d of 53 random bits stalls when d / 2**53 < stall_ppm / 1e6
        self._stall_below = -(-(self.timing.stall_ppm << _RANDOM_BITS) // 1_000_000)
        self._rng = random.Random(seed)
        self.stats = OpenLogStats()
        self.tx = bytearray()  # what OpenLog sends on its TX pin
        self.log_name: str | None = None
        self.config: OpenLogConfig | None = None
        self._powered = False
        self._baud_ok_from: int | None = None
        self._ring = bytearray()
        self._ring_times: list[int] = []
        self._last_rx = 0
        self._last_given = 0  # the time of the last byte handed over
        self._last_sync = 0  # appendFile's lastSyncTime (ns)
        self._sleep_from = -1  # >= 0: asleep since then (its sync's end); the next byte wakes it
        self._rotate_left = -1  # ROTATE: bytes to write before this file is full; -1 otherwise
        self._logging = False

    # --- boot ---------------------------------------------------------------------------
    def power_on(self, t_ns: int) -> None:
        """Run OpenLog's `setup()` and `newLog()`, scheduling when each step completes."""
        tm = self.timing
        settings = self._read_system_settings()
        self._baud_ok_from = None
        self._set_baud(settings.baud, t_ns + tm.uart_begin_ns)
        self.tx += openlog.BOOT_UART_READY
        t = t_ns + tm.uart_begin_ns + tm.sd_init_ns
        self.tx += openlog.BOOT_SD_READY
        cfg = self._read_config_file(settings)
        t += tm.config_ns
        if cfg.baud != settings.baud:
            # NewSerial.begin again: the ring is reset with it, and the new baud applies.
            self._set_baud(cfg.baud, t)
        self.config = cfg
        self._ring = bytearray()
        self._ring_times = []
        self._cache_fill = 0
        self._busy_until = t
        self._last_rx = t
        self._sleep_from = -1
        self._escape = openlog.EscapeDetector(cfg.escape_char, cfg.escape_count)
        self._logging = False
        self._powered = True
        if cfg.mode == openlog.MODE_SEQLOG:
            name = openlog.SEQLOG_FILE_NAME
            self.card.files.setdefault(name, bytearray())
            self.card.dir_sizes.setdefault(name, len(self.card.files[name]))
            t = self._append_file(name, t, truncate=False)
        elif cfg.mode in (openlog.MODE_NEWLOG, openlog.MODE_ROTATE):
            t = self._new_log(t)
        if not self._logging:
            self.tx += openlog.COMMAND_PROMPT
        self._busy_until = t
        self.ready_ns = t

    def _new_log(self, t: int) -> int:
        """`newLog` then `appendFile` on the name it returns, from `t`; returns when the loop
        is ready to record (ns)."""
        cfg = self.config
        assert cfg is not None
        existing = {name: self.card.dir_sizes.get(name, 0) for name in self.card.files}
        number = self.eeprom[_EE_FILE_LSB] | self.eeprom[_EE_FILE_MSB] << 8
        choice = openlog.next_log_file(number, existing, mode=cfg.mode,
                                       max_filenum=cfg.max_filenum)
        probes = 1 if choice.truncate else 1 + sum(1 for n in existing if n.startswith("LOG"))
        t += self.timing.per_file_scan_ns * probes
        if choice.name is None:
            # [UNCONFIRMED] what appendFile(0) then does (SdFat opening a NULL name): the model
            # stops logging
            self.tx += (choice.error or "!").encode("ascii")
            self.log_name = None
            self._logging = False
            return t
        self.eeprom[_EE_FILE_LSB] = choice.eeprom_after & 0xFF
        self.eeprom[_EE_FILE_MSB] = choice.eeprom_after >> 8
        return self._append_file(choice.name, t, truncate=choice.truncate)

    def _append_file(self, name: str, t: int, *, truncate: bool) -> int:
        """`appendFile`'s entry: open `name` (O_APPEND, or O_TRUNC in ROTATE), clear the escape
        count, lastSyncTime = now, `<`. Returns `t`."""
        cfg = self.config
        assert cfg is not None
        card = self.card
        if truncate or name not in card.files:
            card.files[name] = bytearray()
            card.dir_sizes[name] = 0
        self.log_name = name
        self._logging = True
        self._cache_fill = len(card.files[name]) % SD_BLOCK_BYTES
        self._rotate_left = (cfg.max_filesize_mb * MB_BYTES if cfg.mode == openlog.MODE_ROTATE
                             else -1)
        self._escape = openlog.EscapeDetector(cfg.escape_char, cfg.escape_count)
        self._last_sync = t
        self.tx += openlog.BOOT_LOG_READY
        return t

    def _set_baud(self, baud: int, from_ns: int) -> None:
        setting = usart_setting_for(OPENLOG_F_CPU_HZ, baud)
        rx = ReceiverTiming(OPENLOG_F_CPU_HZ, setting.ubrr, setting.u2x)
        verdict = analyse_link(self.sender, rx)
        self._baud_ok_from = from_ns if verdict.data_ok else None
        self.link = verdict
        self.baud = baud

    def _read_system_settings(self) -> OpenLogConfig:
        ee = self.eeprom
        baud = ee[_EE_BAUD_HIGH] << 16 | ee[_EE_BAUD_MID] << 8 | ee[_EE_BAUD_LOW]
        if not openlog.BAUD_MIN <= baud <= openlog.BAUD_MAX:
            baud = 9600
            self._write_baud(baud)
        mode = ee[_EE_MODE] if ee[_EE_MODE] <= openlog.MODE_ROTATE else openlog.MODE_NEWLOG
        escape = ee[_EE_ESCAPE] if ee[_EE_ESCAPE] not in (0, 255) else 26
        count = ee[_EE_ESCAPE_COUNT] if ee[_EE_ESCAPE_COUNT] != 255 else 3
        verbose = ee[_EE_VERBOSE] if ee[_EE_VERBOSE] in (0, 1) else 1
        echo = ee[_EE_ECHO] if ee[_EE_ECHO] in (0, 1) else 1
        ignore_rx = ee[_EE_IGNORE_RX] if ee[_EE_IGNORE_RX] <= 1 else 0
        cfg = OpenLogConfig(baud=baud, escape_char=escape, escape_count=count, mode=mode,
                            verbose=verbose, echo=echo, ignore_rx=ignore_rx,
                            max_filesize_mb=ee[_EE_MAX_FILESIZE],
                            max_filenum=ee[_EE_MAX_FILENUM])
        self._store(cfg)
        return cfg

    def _write_baud(self, baud: int) -> None:
        self.eeprom[_EE_BAUD_HIGH] = (baud >> 16) & 0xFF
        self.eeprom[_EE_BAUD_MID] = (baud >> 8) & 0xFF
        self.eeprom[_EE_BAUD_LOW] = baud & 0xFF

    def _store(self, cfg: OpenLogConfig) -> None:
        self._write_baud(cfg.baud)
        ee = self.eeprom
        ee[_EE_MODE], ee[_EE_ESCAPE], ee[_EE_ESCAPE_COUNT] = cfg.mode, cfg.escape_char, \
            cfg.escape_count
        ee[_EE_VERBOSE], ee[_EE_ECHO], ee[_EE_IGNORE_RX] = cfg.verbose, cfg.echo, cfg.ignore_rx
        ee[_EE_MAX_FILESIZE], ee[_EE_MAX_FILENUM] = cfg.max_filesize_mb, cfg.max_filenum

    def _read_config_file(self, settings: OpenLogConfig) -> OpenLogConfig:
        name = openlog.CONFIG_FILE_NAME
        if name not in self.card.files:
            self.card.write_file(name, openlog.config_file_bytes(settings))
            self.stats.config_rewritten = True
            return settings
        text = bytes(self.card.files[name][: self.card.dir_sizes.get(name, 0)])
        parsed = openlog.parse_config_report(text.decode("latin-1"))
        self.stats.config_corrections = len(parsed.corrections)
        cfg = parsed.config
        # `recordNewSettings` is set only by a value that differs from the EEPROM's (lines
        # 984-1057); a correction or a missing field that lands on the EEPROM's value does not
        # rewrite the file (lines 1059-1060: "Only record when there is a change.")
        if cfg != settings:
            self._store(cfg)
            self.card.write_file(name, openlog.config_file_bytes(cfg))
            self.stats.config_rewritten = True
        return cfg

    # --- running ---
    def receive_block(self, times: list[int], data: bytes) -> None:
        """Bytes whose stop bits reach OpenLog's RX pin: each byte of `data` and its time (ns),
        in time order (the TX wire's bulk form, FirmwareOutputs.tx_times / tx_data).

        What the firmware does with them, done per read rather than per byte:
        - `advance(t)` runs the reads due by t and the sync; it is run where the loop is free
          at a byte (a read due, or a sync that may have come due).
        - Bytes arriving while the loop is busy (a read, a block write, a sync) only go into the
          ring, or are dropped once it holds 511: all of them up to the loop's next read are
          taken in one slice.
        - A byte arriving while OpenLog sleeps wakes it (`_wake`), and goes into the ring to be
          read with what the ring holds.
        - A byte reaching an idle, awake loop with an empty ring is read alone at its arrival;
          so is each next byte that arrives after that read ends (gap >= `chunk_ns`) and before
          the sync could come due (lastSyncTime + 500 ms), up to the byte that completes an SD
          block (its write makes the loop busy) or fills a ROTATE file. Such a run of one-byte
          reads is written in one slice. The escape char is not in a run: it is read alone
          through `_consume`, which feeds it to the detector (a one-byte chunk of anything else
          just clears the count).
        - Bytes before OpenLog's UART matches the sender (or with it off) are garbage to it:
          dropped and counted, each after the loop has run up to it.
        """
        n = len(times)
        if len(data) != n:
            raise OpenLogInputError(f"receive_block: {n} times for {len(data)} bytes")
        if n == 0:
            return
        if times[0] < self._last_given:
            raise OpenLogInputError("receive_block: times must not go back before the last "
                                    "byte given")
        self._last_given = times[n - 1]
        ok_from = self._baud_ok_from if self._powered else None
        if ok_from is None:  # off, or never at the sender's baud: every byte is dropped
            self._drop_wrong_baud(times, 0, n)
            return
        chunk_ns = self.timing.chunk_ns
        min_gap = chunk_ns if chunk_ns > 0 else 0  # a smaller gap ends a run of one-byte reads
        # One pass over the gaps: are they all at least min_gap (no cuts)?
        regular = True
        prev = times[0] - min_gap
        for t in times:
            if t - prev < min_gap:
                regular = False
                break
            prev = t
        cuts: list[int] = []  # the indices that cannot extend the run of the byte before
        if not regular:
            found = _run_cuts(times, min_gap)
            if found is None:
                raise OpenLogInputError("receive_block: times must not decrease")
            cuts = found
        i = 0
        if times[0] < ok_from:  # OpenLog's UART not yet at the sender's baud
            i = bisect_left(times, ok_from)
            self._drop_wrong_baud(times, 0, i)
        st = self.stats
        ring, ring_times = self._ring, self._ring_times
        detector = self._escape
        esc = detector.escape_char
        next_esc = data.find(esc, i) if detector.count != 0 else -1
        if next_esc < 0:
            next_esc = n
        cut_at = 0
        next_cut = cuts[0] if cuts else n
        while i < n:
            t = times[i]
            sleep_from = self._sleep_from
            if sleep_from >= 0 and t >= sleep_from:
                # The byte wakes the sleeping loop and waits in the ring for its next read.
                self._wake(t)
                st.received += 1
                if len(ring) < RX_RING_BYTES - 1:  # a ring of N holds N-1 bytes
                    ring.append(data[i])
                    ring_times.append(t)
                    if len(ring) > st.max_ring_fill:
                        st.max_ring_fill = len(ring)
                else:
                    st.dropped_ring_full += 1
                self._last_rx = t
                i += 1
                continue
            busy = self._busy_until
            if busy <= t and (ring or self._logging and t - self._last_sync > IDLE_SYNC_NS):
                self.advance(t)  # the reads due by t, the sync (which may leave it asleep)
                if self._sleep_from >= 0 and t >= self._sleep_from:
                    continue  # asleep already: this byte wakes it
                busy = self._busy_until
            if busy > t:
                # The loop is busy: every byte before it is free goes into the ring or is lost.
                k = bisect_left(times, busy, i + 1, n)
                count = k - i
                room = RX_RING_BYTES - 1 - len(ring)  # a ring of N holds N-1 bytes
                take = count if count < room else room
                if take > 0:
                    ring.extend(data[i:i + take])
                    ring_times.extend(times[i:i + take])
                st.received += count
                st.dropped_ring_full += count - take
                if len(ring) > st.max_ring_fill:
                    st.max_ring_fill = len(ring)
                self._last_rx = times[k - 1]
                i = k
                continue
            # The ring is empty (advance left no read due), the loop awake and idle at t, and
            # no sync due by t.
            if st.max_ring_fill < 1:
                st.max_ring_fill = 1
            detector = self._escape  # a new file (ROTATE) has a new one
            if next_esc < i:  # passed while the loop was busy
                next_esc = data.find(esc, i) if detector.count != 0 else -1
                if next_esc < 0:
                    next_esc = n
            if next_esc == i:
                st.received += 1
                self._last_rx = t
                self._busy_until = self._consume(t, data[i:i + 1])
                i += 1
                continue
            if next_cut <= i:
                cut_at = bisect_right(cuts, i, cut_at)
                next_cut = cuts[cut_at] if cut_at < len(cuts) else n
            end = next_esc if next_esc < next_cut else next_cut
            name = self.log_name
            if self._logging and name is not None:
                # the run stops before the byte at which the sync may come due
                sync_at = bisect_left(times, self._last_sync + IDLE_SYNC_NS + 1, i + 1, end)
                if sync_at < end:
                    end = sync_at
                block_end = i + SD_BLOCK_BYTES - self._cache_fill  # the byte before fills a block
                if block_end < end:
                    end = block_end
                left = self._rotate_left
                if left >= 0 and i + (left if left > 0 else 1) < end:
                    end = i + (left if left > 0 else 1)  # the byte that fills the ROTATE file
                t = times[end - 1]
                self._busy_until = self._written(self._append(name, data[i:end], t + chunk_ns))
                if detector.received:
                    detector.reset()  # each of these one-byte chunks is not the escape char
            else:
                t = times[end - 1]
                self._busy_until = t + chunk_ns
                st.dropped_not_logging += end - i
            st.received += end - i
            self._last_rx = t
            i = end

    def _drop_wrong_baud(self, times: list[int], start: int, stop: int) -> None:
        """Bytes start..stop-1 arrive while OpenLog's UART is not at the sender's baud (or it
        is off): the loop runs up to each, each wakes it if it sleeps (the USART still
        completes a frame), and each is counted and dropped."""
        st = self.stats
        prev = times[start] if start < stop else 0
        for i in range(start, stop):
            t = times[i]
            if t < prev:
                raise OpenLogInputError("receive_block: times must not decrease")
            prev = t
            self.advance(t)
            self._arrival(t)
            st.received += 1
            st.dropped_wrong_baud += 1
            self._last_rx = t

    def _arrival(self, t_ns: int) -> None:
        """A byte's stop bit reaches the RX pin at `t_ns`: its RX-complete interrupt wakes a
        sleeping OpenLog, whether the ISR then keeps the byte or not (module docstring)."""
        if self._sleep_from >= 0 and t_ns >= self._sleep_from:
            self._wake(t_ns)

    def _wake(self, t_ns: int) -> None:
        """Back from `sleep_mode()` at `t_ns`: escapeCharsReceived = 0, lastSyncTime = now."""
        self._sleep_from = -1
        self._busy_until = t_ns
        self._last_sync = t_ns
        self._escape.reset()

    def advance(self, t_ns: int) -> None:
        """Run OpenLog's recording loop up to `t_ns`: its reads of the ring (each returns the
        bytes that arrived by the time it starts), and, at an empty read more than 500 ms after
        lastSyncTime, the sync and the sleep (module docstring). A sync due at the instant a
        byte arrives comes first."""
        if not self._powered:
            return
        ring, times = self._ring, self._ring_times
        while self._sleep_from < 0:
            busy = self._busy_until
            if busy > t_ns:
                return
            if ring and times[0] <= busy:
                # Only bytes that had arrived by `busy` are in the ring for this read (the
                # ring's times never decrease, so the count is a bisection).
                n = bisect_right(times, busy, 0, min(len(times), LOCAL_BUFFER_BYTES))
                chunk = bytes(ring[:n])
                del ring[:n]
                del times[:n]
                self._busy_until = self._consume(busy, chunk)
                continue
            # An empty read at `busy`; the loop polls until a byte arrives or the sync is due.
            if self._logging:
                due = self._last_sync + IDLE_SYNC_NS + 1
                if due < busy:
                    due = busy
                if due <= t_ns and (not ring or due <= times[0]):
                    end = self._sync(due)
                    self._busy_until = end
                    self._sleep_from = end  # sleep_mode() once the sync is done
                    self.stats.sleeps += 1
                    continue
            if ring and times[0] <= t_ns:
                self._busy_until = times[0]  # the byte is read as it arrives
                continue
            return

    def _consume(self, now: int, chunk: bytes) -> int:
        """One `appendFile` read of `chunk` starting at `now`; returns when the loop is free."""
        busy = now + self.timing.chunk_ns
        name = self.log_name
        if not self._logging or name is None:  # a log file is open whenever logging
            self.stats.dropped_not_logging += len(chunk)
            return busy
        escaped = self._escape.feed(chunk)  # the scan comes before the write (lines 565-585)
        busy = self._append(name, chunk, busy)
        if self._rotate_left == 0:  # ROTATE's check comes first (lines 593-605)
            return self._written(busy)
        if escaped:
            busy = self._sync(busy)
            log = self.card.files[name]
            keep = max(0, len(log) - self._escape.count)
            del log[keep:]
            self.card.dir_sizes[name] = keep
            self.tx += openlog.ESCAPE_ACK + openlog.COMMAND_PROMPT
            self._logging = False
        return busy

    def _append(self, name: str, data: bytes, busy: int) -> int:
        """Write `data` to the log file `name` through the 512-byte cache; returns `busy` (ns)
        plus the block writes (and their stalls) that filling the cache makes."""
        st = self.stats
        self.card.files[name] += data
        st.recorded += len(data)
        fill = self._cache_fill + len(data)
        while fill >= SD_BLOCK_BYTES:
            fill -= SD_BLOCK_BYTES
            busy = self._block_write(busy)
        self._cache_fill = fill
        if self._rotate_left >= 0:
            left = self._rotate_left - len(data)
            self._rotate_left = left if left > 0 else 0
        return busy

    def _written(self, busy: int) -> int:
        """After a write: in ROTATE, a full file (totalBytesWritten >= maxFilesizeBytes) is
        synced and closed, `~` sent, and `newLog` opens the next (module docstring)."""
        if self._rotate_left != 0:
            return busy
        busy = self._sync(busy)
        self.stats.rotations += 1
        self.tx += openlog.ESCAPE_ACK
        return self._new_log(busy)

    def _block_write(self, busy: int) -> int:
        """One 512-byte block written to the card from `busy`; returns its end (ns)."""
        tm, st = self.timing, self.stats
        st.block_writes += 1
        busy += tm.block_write_ns
        if self._stall_draw() < self._stall_below:
            st.stalls += 1
            busy += tm.stall_ns
        return busy

    def _stall_draw(self) -> int:
        """53 random bits, exactly the ones `random.random()` would scale to [0, 1)."""
        rng = self._rng
        return (rng.getrandbits(32) >> 5) << 26 | rng.getrandbits(32) >> 6

    def _sync(self, now: int) -> int:
        """`workingFile.sync()` at `now`: the directory entry takes the file's size; returns
        when it is done (ns): `SYNC_BLOCK_WRITES` block writes if the file grew since the last
        sync, none otherwise."""
        name = self.log_name
        if name is None or self.card.dir_sizes.get(name) == len(self.card.files[name]):
            return now
        self.card.dir_sizes[name] = len(self.card.files[name])
        self.stats.syncs += 1
        for _ in range(SYNC_BLOCK_WRITES):
            now = self._block_write(now)
        return now

    def power_off(self, t_ns: int) -> None:
        """Cut power at `t_ns`: whatever was not synced is gone from the card."""
        self.advance(t_ns)
        st = self.stats
        st.dropped_not_logging += len(self._ring)  # still in RAM
        self._ring.clear()
        self._ring_times.clear()
        for name, data in self.card.files.items():
            size = self.card.dir_sizes.get(name, 0)
            if len(data) > size:
                if name == self.log_name:
                    st.lost_unsynced += len(data) - size
                del data[size:]
        self._powered = False
        self._sleep_from = -1
