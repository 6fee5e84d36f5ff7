"""SparkFun OpenLog: CONFIG.TXT, log file naming, boot bytes and escape-to-command detection.

Spec: WIRE_FORMATS §2 [OL OpenLog.ino `readConfigFile`, `recordConfigFile`, `newLog`, `seqLog`,
`appendFile`, `setup`; CHANGELOG; issue #56]. Everything here is pure; the card itself (files,
buffers, SD latency) is modelled elsewhere.

The revision modelled is HEAD 140fe56 of sparkfun/OpenLog
(firmware/OpenLog_Firmware/OpenLog/OpenLog.ino), throughout.

CONFIG.TXT bytes. `recordConfigFile` writes the settings line with `write()`, then `println()`
(Arduino Print::println emits "\\r\\n"), then the field-name line with `write()` and no line
ending (OpenLog.ino lines 1122-1143 at HEAD). So the file is
`9600,26,3,0,1,1,0,100,60\\r\\nbaud,escape,esc#,mode,verb,echo,ignoreRX,maxFilesize,maxFilenum`.

Parsing follows `readConfigFile`: at most len("115200,255,255,1,1,1,1,255,255")+1 = 31 chars
are read, stopping at the first char that is not a digit or comma; each field is at most 7
chars (a longer field loses its 8th char and the rest becomes the next field, as the C loop
does); every field but the baud goes through atoi into a `byte` (so it wraps mod 256, C
semantics); then the validation rules of §2 apply. Missing fields keep their defaults.
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields

from protocols.errors import BuildError

BAUD_MIN = 300
BAUD_MAX = 1_000_000
MODE_NEWLOG, MODE_SEQLOG, MODE_COMMAND, MODE_ROTATE = 0, 1, 2, 3

CONFIG_FILE_NAME = "CONFIG.TXT"  # `config.txt`, upper-cased by the FAT 8.3 name
SEQLOG_FILE_NAME = "SEQLOG00.TXT"
FIELD_NAME_LINE = "baud,escape,esc#,mode,verb,echo,ignoreRX,maxFilesize,maxFilenum"
CONFIG_LINE_END = "\r\n"  # Print::println
MAX_CONFIG_CHARS = len("115200,255,255,1,1,1,1,255,255") + 1
MAX_FIELD_CHARS = 7  # newSettingString[8]: '1000000' + NUL

# Boot and prompt bytes OpenLog sends on its TX (never to the card) [OL `setup`, `appendFile`].
BOOT_UART_READY = b"1"
BOOT_SD_READY = b"2"
BOOT_LOG_READY = b"<"
BOOT_SEQUENCE = BOOT_UART_READY + BOOT_SD_READY + BOOT_LOG_READY
ESCAPE_ACK = b"~"
COMMAND_PROMPT = b">"

MAX_LOG_NUMBER = 65533  # newLog gives up above this ("!Too many logs:2!")


@dataclass(frozen=True, slots=True)
class OpenLogConfig:
    """CONFIG.TXT settings, in OpenLog's field order. Defaults are `setDefaultSettings`'s."""

    baud: int = 9600
    escape_char: int = 26  # decimal ASCII, Ctrl-Z
    escape_count: int = 3  # 0 disables escape checking [CHANGELOG]
    mode: int = MODE_NEWLOG
    verbose: int = 1
    echo: int = 1
    ignore_rx: int = 0
    max_filesize_mb: int = 100  # ROTATE only
    max_filenum: int = 60  # ROTATE only; 60 after the emergency reset


RESET_DEFAULTS = OpenLogConfig()
"""`9600,26,3,0,1,1,0,100,60`: after the emergency reset (RX held low at power-up)."""
VIRGIN_EEPROM = OpenLogConfig(max_filesize_mb=255, max_filenum=255)
"""First boot on an erased EEPROM: the ROTATE fields are copied unvalidated (0xFF)."""
MISSING_ROTATE_DEFAULTS = (100, 100)
"""What the parser uses when a file omits maxFilesize and maxFilenum."""

_FIELD_NAMES = tuple(f.name for f in fields(OpenLogConfig))


@dataclass(frozen=True, slots=True)
class ConfigCorrection:
    """One field OpenLog would not take as written: the text found and the value used."""

    field: str
    raw: str | None  # None: the field was missing
    value: int
    reason: str


@dataclass(frozen=True, slots=True)
class ConfigParse:
    config: OpenLogConfig
    corrections: tuple[ConfigCorrection, ...]


def _atoi(text: str) -> int:
    digits = ""
    for ch in text:
        if not ch.isdigit():
            break
        digits += ch
    return int(digits) if digits else 0


def parse_config_report(text: str) -> ConfigParse:
    """Parse CONFIG.TXT as OpenLog does, returning the settings and every correction made."""
    if not isinstance(text, str):
        raise BuildError(f"CONFIG.TXT text must be str, got {type(text).__name__}")
    chars: list[str] = []
    for ch in text[:MAX_CONFIG_CHARS]:
        if not (ch == "," or "0" <= ch <= "9"):
            break
        chars.append(ch)
    raw_fields: list[str] = []
    i, n = 0, len(chars)
    while i < n and len(raw_fields) < len(_FIELD_NAMES):
        j_start = i
        while i < n and chars[i] != "," and i - j_start < MAX_FIELD_CHARS:
            i += 1
        raw_fields.append("".join(chars[j_start:i]))
        i += 1  # the outer for-loop's i++: skips the comma (or the 8th char of a long field)

    values = {
        "baud": 9600,
        "escape_char": 26,
        "escape_count": 3,
        "mode": MODE_NEWLOG,
        "verbose": 1,
        "echo": 1,
        "ignore_rx": 0,
        "max_filesize_mb": MISSING_ROTATE_DEFAULTS[0],
        "max_filenum": MISSING_ROTATE_DEFAULTS[1],
    }
    corrections: list[ConfigCorrection] = []

    def fix(name: str, raw: str, value: int, reason: str) -> None:
        values[name] = value
        corrections.append(ConfigCorrection(name, raw, value, reason))

    for name, raw in zip(_FIELD_NAMES, raw_fields, strict=False):
        number = _atoi(raw)
        if name == "baud":
            if not BAUD_MIN <= number <= BAUD_MAX:
                fix(name, raw, 9600, f"baud outside {BAUD_MIN}..{BAUD_MAX}")
            else:
                values[name] = number
            continue
        byte = number & 0xFF  # atoi() assigned to a byte
        if name == "escape_char" and (byte == 0 or byte > 127):
            fix(name, raw, 26, "escape char 0 or > 127")
        elif name == "escape_count" and byte > 254:
            fix(name, raw, 3, "escape count > 254")
        elif name == "mode" and byte > MODE_ROTATE:
            fix(name, raw, MODE_NEWLOG, "unknown mode")
        elif name in ("verbose", "echo") and byte not in (0, 1):
            fix(name, raw, 1, "not 0 or 1")
        elif name == "ignore_rx" and byte not in (0, 1):
            fix(name, raw, 0, "not 0 or 1")
        elif byte != number:
            fix(name, raw, byte, "wrapped to a byte")
        else:
            values[name] = byte
    for name in _FIELD_NAMES[len(raw_fields) :]:
        corrections.append(ConfigCorrection(name, None, values[name], "missing"))
    return ConfigParse(OpenLogConfig(**values), tuple(corrections))


def parse_config(text: str) -> OpenLogConfig:
    """Settings OpenLog takes from CONFIG.TXT text (see `parse_config_report` for corrections)."""
    return parse_config_report(text).config


def _check_config(cfg: OpenLogConfig) -> None:
    def bad(name: str, why: str) -> BuildError:
        return BuildError(f"OpenLogConfig.{name}={getattr(cfg, name)!r}: {why}")

    for name in _FIELD_NAMES:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad(name, "must be an int")
    if not BAUD_MIN <= cfg.baud <= BAUD_MAX:
        raise bad("baud", f"outside {BAUD_MIN}..{BAUD_MAX}")
    if not 1 <= cfg.escape_char <= 127:
        raise bad("escape_char", "must be 1..127")
    if not 0 <= cfg.escape_count <= 254:
        raise bad("escape_count", "must be 0..254")
    if not 0 <= cfg.mode <= MODE_ROTATE:
        raise bad("mode", "must be 0..3")
    for name in ("verbose", "echo", "ignore_rx"):
        if getattr(cfg, name) not in (0, 1):
            raise bad(name, "must be 0 or 1")
    for name in ("max_filesize_mb", "max_filenum"):
        if not 0 <= getattr(cfg, name) <= 255:
            raise bad(name, "must be 0..255 (one EEPROM byte)")


def format_config(cfg: OpenLogConfig) -> str:
    """CONFIG.TXT exactly as `recordConfigFile` writes it (no line ending after line 2)."""
    _check_config(cfg)
    line = ",".join(str(getattr(cfg, name)) for name in _FIELD_NAMES)
    return line + CONFIG_LINE_END + FIELD_NAME_LINE


def config_file_bytes(cfg: OpenLogConfig) -> bytes:
    """`format_config` as the bytes on the card (ASCII)."""
    return format_config(cfg).encode("ascii")


def log_file_name(n: int) -> str:
    """NEWLOG/ROTATE file name `LOG%05u.TXT` for log number n (0..65535)."""
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= 0xFFFF:
        raise BuildError(f"log number must be 0..65535, got {n!r}")
    return f"LOG{n:05d}.TXT"


@dataclass(frozen=True, slots=True)
class NewLogChoice:
    """Outcome of `newLog`: the file to append to, and the EEPROM counter left behind.

    `name` is None when OpenLog gives up; `error` is then the text it prints. `truncate`: the
    file is opened with O_TRUNC (ROTATE), so whatever it held is gone.
    """

    name: str | None
    number: int | None
    eeprom_after: int
    reused_empty: bool
    error: str | None = None
    truncate: bool = False


def next_log_file(eeprom_number: int, existing: Mapping[str, int], *, mode: int = MODE_NEWLOG,
                  max_filenum: int = 255) -> NewLogChoice:
    """Which LOGnnnnn.TXT `newLog` opens, given EEPROM 0x03/0x04 and the card's files.

    The rules of OpenLog.ino `newLog` at HEAD 140fe56 (lines 294-412), the revision modelled:
    `existing` maps upper-case file names to sizes in bytes. 0xFFFF (erased EEPROM) means 0 (and
    0 is written back, lines 310-316); 65534 gives up ("!Too many logs:1!", lines 321-326).
    The number is used as stored: the decrement for an "EEPROM power-up glitch" of earlier
    revisions (`if (newFileNumber > 0) newFileNumber--;`) has been commented out since commit
    52bf9b1 (2021-10-10), the commit that added maxFilesize/maxFilenum (line 344).
    - NEWLOG (and SEQLOG's callers never ask): the first number from there whose file does not
      exist is created and number+1 is stored (lines 391-400); an existing empty file is
      reused, and then the EEPROM is left as it was (newLog returns before the store, lines
      370-378). Past 65533: "!Too many logs:2!" (lines 382-386).
    - ROTATE (`mode` 3): a number above `max_filenum` wraps to 0 (lines 329-332); the file is
      taken without looking whether it exists (lines 348-353) and number+1 is stored; the caller
      opens it with O_TRUNC (appendFile, lines 465-471): `truncate` is True.
    """
    if isinstance(eeprom_number, bool) or not isinstance(eeprom_number, int):
        raise BuildError(f"EEPROM file number must be an int, got {eeprom_number!r}")
    if not 0 <= eeprom_number <= 0xFFFF:
        raise BuildError(f"EEPROM file number must be 0..65535, got {eeprom_number}")
    if isinstance(max_filenum, bool) or not isinstance(max_filenum, int) \
            or not 0 <= max_filenum <= 255:
        raise BuildError(f"max_filenum must be one EEPROM byte (0..255), got {max_filenum!r}")
    eeprom = 0 if eeprom_number == 0xFFFF else eeprom_number
    if eeprom == 65534:
        return NewLogChoice(None, None, eeprom, False, "!Too many logs:1!")
    number = eeprom
    if mode == MODE_ROTATE:
        if number > max_filenum:
            number = 0
        return NewLogChoice(log_file_name(number), number, number + 1, False, truncate=True)
    while True:
        name = log_file_name(number)
        if name not in existing:
            return NewLogChoice(name, number, number + 1, False)
        if existing[name] == 0:
            return NewLogChoice(name, number, eeprom, True)
        number += 1
        if number > MAX_LOG_NUMBER:
            return NewLogChoice(None, None, eeprom, False, "!Too many logs:2!")


class EscapeDetector:
    """OpenLog's escape-to-command-mode counter, fed the chunks `appendFile` reads [OL].

    A chunk is what one `NewSerial.read(localBuffer, 255)` returned (1..255 bytes). Rules, as in
    the source: a chunk whose first byte is not the escape char resets the count and is not
    scanned further; otherwise the first byte counts, and each later escape char counts while
    any other byte resets to 0, stopping the scan when the count reaches `count`. OpenLog
    escapes when the count is >= `count` after a chunk; it has already written the whole chunk
    and then truncates the file by `count` bytes (which are not the escape chars when they were
    not last in the chunk: the source's noted `26 26 26 A T +` quirk). `count` 0 disables.
    """

    def __init__(self, escape_char: int = 26, count: int = 3) -> None:
        if not 0 <= escape_char <= 255 or not 0 <= count <= 255:
            raise BuildError("escape_char and count must be bytes (0..255)")
        self.escape_char = escape_char
        self.count = count
        self.received = 0

    def reset(self) -> None:
        """The wake from the sleep after a sync clears the count."""
        self.received = 0

    def feed(self, chunk: bytes) -> bool:
        """Process one chunk; True when OpenLog leaves logging for the command shell."""
        if self.count == 0 or not chunk:
            return False
        esc = self.escape_char
        if chunk[0] != esc:
            self.received = 0
            return False
        self.received = (self.received + 1) & 0xFF
        for byte in chunk[1:]:
            if byte == esc:
                self.received = (self.received + 1) & 0xFF
                if self.received == self.count:
                    break
            else:
                self.received = 0
        return self.received >= self.count


def _fuzz_config(data: bytes) -> object:
    text = data.decode("latin-1")
    parsed = parse_config_report(text)
    # A parsed config is always writable and reads back to itself.
    if parse_config(format_config(parsed.config)) != parsed.config:
        raise AssertionError("CONFIG.TXT round trip failed")
    return parsed


def _fuzz_escape(data: bytes) -> object:
    detector = EscapeDetector(26, data[0] if data else 3)
    return [detector.feed(data[i : i + 7]) for i in range(1, len(data), 7)]


def fuzz_targets() -> dict[str, Callable[[bytes], object]]:
    """Parsers that must only raise ProtocolError subclasses on any input bytes."""
    return {"openlog.config": _fuzz_config, "openlog.escape": _fuzz_escape}
