"""The OpenLog firmware model fed a byte at a time: the reference `OpenLogDevice.receive_block`
is held to. It is the library's former `receive(t, byte)`: what the firmware does with each
byte: the recording loop run up to the byte (`advance`: its reads, syncs and sleeps), the byte's
RX interrupt waking a sleeping loop, and the ISR's ring."""

from __future__ import annotations

from firmware_model.openlog_firmware import RX_RING_BYTES, OpenLogDevice


def receive_byte(dev: OpenLogDevice, t_ns: int, byte: int) -> None:
    """A byte whose stop bit reaches OpenLog's RX pin at `t_ns`."""
    dev.advance(t_ns)
    dev._arrival(t_ns)  # its RX-complete interrupt wakes a sleeping OpenLog, byte kept or not
    st = dev.stats
    st.received += 1
    ok_from = dev._baud_ok_from
    if not dev._powered or ok_from is None or t_ns < ok_from:
        st.dropped_wrong_baud += 1  # garbage to a UART not at the sender's baud
    elif len(dev._ring) >= RX_RING_BYTES - 1:  # a ring of N holds N-1 bytes
        st.dropped_ring_full += 1
    else:
        dev._ring.append(byte)
        dev._ring_times.append(t_ns)
    if len(dev._ring) > st.max_ring_fill:
        st.max_ring_fill = len(dev._ring)
    dev._last_rx = t_ns


def receive_bytes(dev: OpenLogDevice, events: list[tuple[int, int]]) -> None:
    """`receive_byte` for each (t_ns, byte), in order."""
    for t_ns, byte in events:
        receive_byte(dev, t_ns, byte)
