"""Hazards a real KayLion build would meet on its wires, found with the emulator: what makes
each one happen, as a warning `kaylion budget` and the flight summary print.

The OpenLog escape (README "Fuzzing", hazards). OpenLog leaves logging for its command shell
when it reads `escape_count` escape chars (26, Ctrl-Z) in a row, checking each read chunk as
`appendFile` does (protocols.openlog.EscapeDetector; OpenLog.ino lines 559-585 at HEAD
140fe56), and then records nothing more. The firmware's binary log records are raw integers,
so any record can carry 0x1A bytes. The emulator found where three (four) in a row come from:
the motor fields m1..m4 are adjacent u8 compare values, and on the ground, with the
attitude loop idle (its PIDs restart while the throttle is low and the vehicle is level), the
mixer gives all four motors the same compare; at the throttle that makes that compare 26 (the
band `escape_throttle_band` computes from the firmware's own stick mapping and mixer, 1104..1107
us with the packaged settings) every record carries 1A 1A 1A 1A. A pilot who lets the motors
idle there, or raises the throttle through it in a second or more, stops the logger for the
rest of the flight. Escape count 0 is the setting OpenLog offers for this: `appendFile` then
records in a loop that never looks at the data (lines 497-500: "If we are ignoring escape
characters the recording loop is infinite"; CHANGELOG: "If escape characters is set to zero,
it ignores all escape characters"). kaylion's card has it (`card_config`, used by tools/flight.py `prepare_card`).

`EscapeRuns` is a tap on the log line counting the runs of the card's escape char long enough to
escape, for the flight report.
"""

from __future__ import annotations

from firmware_model.mixer import MixerConfig, mix
from firmware_model.setpoints import SetpointConfig, StickMapper
from firmware_model.settings import FirmwareSettings
from protocols import openlog

__all__ = ["card_config", "escape_throttle_band", "openlog_escape_warnings", "EscapeRuns"]


def card_config(baud: int, overrides: dict[str, int] | None = None) -> openlog.OpenLogConfig:
    """The CONFIG.TXT kaylion puts on a new card: the firmware's baud, and escape count 0, so
    that no byte sequence of the binary log stops the logger (tools/hazards.py: with OpenLog's
    default of three 0x1A it stops when the four motors idle at compare 26); `overrides` (a
    scenario's [openlog] table) change any field."""
    return openlog.OpenLogConfig(**{"baud": baud, "escape_count": 0, **(overrides or {})})


def escape_throttle_band(settings: FirmwareSettings, escape_char: int = 26) -> tuple[int, int] | None:
    """The throttle widths (us, first and last) at which the mixer, with no attitude command,
    gives every motor the compare value `escape_char`: m1..m4 then are four escape chars in a
    row in each binary record. None when no width does."""
    s = settings
    mapper = StickMapper(SetpointConfig(
        max_angle_cdeg=s.max_angle_cdeg, deadband_us=s.deadband_us,
        max_yaw_rate_cdeg_s=s.max_yaw_rate_cdeg_s, loop_hz=s.loop_hz,
        throttle_max_mv=s.battery_nominal_mv))
    cfg = MixerConfig(s.battery_nominal_mv)
    hits = []
    for thr in range(900, 2101):
        throttle_mv = mapper.update_values(thr, 1500, 1500, 1500)[3]
        if mix(cfg, throttle_mv, 0, 0, 0, armed=True).compare == (escape_char,) * 4:
            hits.append(thr)
    return (hits[0], hits[-1]) if hits else None


def openlog_escape_warnings(settings: FirmwareSettings, card: openlog.OpenLogConfig, *,
                            runs: int | None = None, escaped: bool = False) -> list[str]:
    """Warnings for a binary log on a card with escape detection on (module docstring); `runs`
    and `escaped`, from a flight, say whether this one hit it."""
    if settings.log_form != "bin" or card.escape_count == 0:
        return []
    esc, count = card.escape_char, card.escape_count
    band = escape_throttle_band(settings, esc)
    where = (f"m1..m4 all hold {esc} at throttle {band[0]}..{band[1]} us with the attitude "
             f"loop idle (motors idling on the ground)" if band else "any field can hold it")
    out = [f"openlog: the card's CONFIG.TXT keeps escape detection ({count} x 0x{esc:02X} in a "
           f"row stops the log), and binary log records can carry it: {where}; set the escape "
           f"count to 0 (`{card.baud},{esc},0,...` in CONFIG.TXT) for a binary log"]
    if escaped:
        out.append(f"openlog: this flight's log carried {count} x 0x{esc:02X} in a row "
                   f"({runs} times): OpenLog left logging for its command shell and recorded "
                   f"nothing after it")
    elif runs:
        out.append(f"openlog: this flight's log carried {count} x 0x{esc:02X} in a row {runs} "
                   f"times (OpenLog read them in one chunk, so it did not escape)")
    return out


class EscapeRuns:
    """A tap on a byte line (hil_bridge/wires.py): the runs of `count` or more `char` bytes in
    a row it carried (a run split across blocks counts once)."""

    def __init__(self, char: int, count: int) -> None:
        self.char = char
        self.count = count
        self.runs = 0
        self._run = 0  # escape chars at the end of what has been seen

    def on_bytes(self, wire: object, times: list[int], data: bytes) -> None:
        if self.count == 0:
            return
        if self.char not in data:
            self._run = 0
            return
        run, need, char = self._run, self.count, self.char
        for byte in data:
            if byte == char:
                run += 1
                if run == need:
                    self.runs += 1
            else:
                run = 0
        self._run = run
