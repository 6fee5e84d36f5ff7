"""`kaylion firmware build [--out DIR] [--settings TOML]`: the firmware in C, built with avr-gcc.

Builds the ATmega328P flight firmware (tools/avr_firmware/, its settings header generated from
firmware_model/kaylion_firmware.toml or the --settings file) and the ATtiny13A ESC firmware,
each as ELF and Intel HEX, and prints what they take of their chips. With --out the images
(kaylion_flight.elf/.hex, kaylion_esc.elf/.hex) and the generated kl_settings.h are copied
into DIR; then the avrdude lines that flash them. Without avr-gcc it says so in one line.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from firmware_model.settings import FirmwareSettings
from tools.avr.firmware import build_esc, build_flight, default_build_dir, settings_header

__all__ = ["register", "AVRDUDE_FLIGHT", "AVRDUDE_ESC"]

# An Arduino-bootloader ATmega328P (optiboot at 8 MHz takes 57600 baud; at 16 MHz 115200);
# the ESCs through an ISP programmer (USBasp here), fuses for 9.6 MHz without CKDIV8.
AVRDUDE_FLIGHT = "avrdude -p atmega328p -c arduino -P /dev/ttyUSB0 -b 57600 -U flash:w:{hex}:i"
AVRDUDE_ESC = ("avrdude -p attiny13 -c usbasp -U lfuse:w:0x7A:m -U hfuse:w:0xFF:m "
               "-U flash:w:{hex}:i")


def run(args: argparse.Namespace) -> int:
    settings = FirmwareSettings.load(args.settings)
    where = default_build_dir()
    flight = build_flight(settings, where)
    esc = build_esc(where)
    print(f"flight firmware: {flight.elf}")
    print(f"  {flight.summary()}")
    print(f"ESC firmware: {esc.elf}")
    print(f"  {esc.summary()}")
    hexes = (flight.hex, esc.hex)
    if args.out is not None:
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        copies = []
        for image, name in ((flight, "kaylion_flight"), (esc, "kaylion_esc")):
            for src, ext in ((image.elf, ".elf"), (image.hex, ".hex")):
                dst = out / f"{name}{ext}"
                shutil.copyfile(src, dst)
                copies.append(dst)
        (out / "kl_settings.h").write_text(settings_header(settings))
        print(f"wrote {', '.join(str(c) for c in copies)}, {out / 'kl_settings.h'}")
        hexes = (out / "kaylion_flight.hex", out / "kaylion_esc.hex")
    print("flash the flight board (Arduino bootloader):")
    print(f"  {AVRDUDE_FLIGHT.format(hex=hexes[0])}")
    print("flash each ESC (ISP):")
    print(f"  {AVRDUDE_ESC.format(hex=hexes[1])}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "firmware", help="build the firmware in C with avr-gcc (ELF, Intel HEX, sizes)",
        description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="firmware_command", metavar="ACTION")
    sub.required = True
    b = sub.add_parser("build", help="build the flight and ESC firmware",
                       description=__doc__.split("\n\n")[1])
    b.add_argument("--out", type=Path, default=None, help="copy the images here")
    b.add_argument("--settings", type=Path, default=None,
                   help="firmware settings TOML (default: the packaged kaylion_firmware.toml)")
    b.set_defaults(func=run)
