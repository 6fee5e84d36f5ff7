"""The KayLion firmware in C: the ATmega328P flight firmware and the ATtiny13A ESC firmware.

This folder holds C sources only (a package so that an install carries them, pyproject
package-data); tools/avr/firmware.py builds them with avr-gcc, and the settings header they
include (`kl_settings.h`) is generated at build time from firmware_model/kaylion_firmware.toml.

- `kl_*.c`, `kl_kernels.h`: the kernels the conformance check (tools/avr/conformance.py)
  proves against the Python model one call at a time: PID, mixer, PPM decoder, VN-100
  receiver, log formatter.
- `flight.h`, `flight_*.c`: the rest of the flight firmware the model describes
  (firmware_model/flight_firmware.py): USART0 rings and ISRs, the firmware clock, the
  arming/failsafe checks, the stick mapping, the main loop and its six tasks.
- `esc_attiny13a.c`: the ESC (firmware_model/esc_attiny13a.py).
"""
