"""The AVR side of KayLion in integers only: the ATmega328P flight firmware and the ATtiny13A ESC firmware, with their peripherals and cycle budgets."""

from firmware_model.errors import FirmwareModelError

__all__ = ["FirmwareModelError"]
