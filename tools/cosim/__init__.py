"""The emulated flight: plant, sensor, receiver, flight firmware, ESCs and OpenLog meeting only at wires."""
