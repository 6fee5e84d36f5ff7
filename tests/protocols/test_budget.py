import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.budget import bits_per_byte, bytes_per_tick, link_load, max_rate_hz
from protocols.errors import BuildError

# WIRE_FORMATS §1.4: (bytes, ms at 115200, max Hz at 115200 / 230400 / 921600 or None)
ROWS = [
    (122, 10.6, (94, 189, 755)),
    (126, 10.9, (91, 183, 731)),
    (42, 3.65, (274, 549, 2194)),
    (46, 3.99, (250, 501, 2003)),
    (26, 2.26, (443, 886, None)),
]


@pytest.mark.parametrize(("size", "ms", "rates"), ROWS)
def test_table_rows(size, ms, rates):
    assert link_load(size, 1, 115200).frame_time_s * 1000 == pytest.approx(ms, rel=0.005)
    for baud, expected in zip((115200, 230400, 921600), rates, strict=True):
        if expected is not None:
            assert round(max_rate_hz(size, baud)) == expected


def test_vnymr_at_100hz_does_not_fit():
    load = link_load(122, 100, 115200)
    assert not load.fits
    assert load.utilisation == pytest.approx(12200 / 11520)


def test_seed_facts():
    assert link_load(1, 1, 115200).capacity_bytes_per_s == 11520
    assert bytes_per_tick(115200, 0.005) == pytest.approx(57.6)


def test_bits_per_byte():
    assert bits_per_byte() == 10
    assert bits_per_byte(stop_bits=2) == 11  # DelTang serial 8N2
    assert bits_per_byte(parity=True) == 11
    assert link_load(16, 1, 115200, bits_per_byte(stop_bits=2)).capacity_bytes_per_s == 115200 / 11


@pytest.mark.parametrize("bad", [0, -1, float("nan"), float("inf"), True, "9"])
def test_bad_input(bad):
    with pytest.raises(BuildError):
        link_load(bad, 1, 115200)
    with pytest.raises(BuildError):
        max_rate_hz(10, bad)


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 500), st.sampled_from([9600, 57600, 115200, 921600]))
def test_max_rate_is_exactly_full(size, baud):
    load = link_load(size, max_rate_hz(size, baud), baud)
    assert load.utilisation == pytest.approx(1.0)
    assert not link_load(size, max_rate_hz(size, baud) * 1.01, baud).fits
