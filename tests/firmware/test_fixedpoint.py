"""Fixed-point helpers against ctypes (C casts) and exact integer / Fraction reasoning."""

import ctypes
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model import fixedpoint as fp

CT = {"s8": ctypes.c_int8, "u8": ctypes.c_uint8, "s16": ctypes.c_int16,
      "u16": ctypes.c_uint16, "s32": ctypes.c_int32, "u32": ctypes.c_uint32}
CASTS = {"s8": fp.to_s8, "u8": fp.to_u8, "s16": fp.to_s16, "u16": fp.to_u16,
         "s32": fp.to_s32, "u32": fp.to_u32}
big = st.integers(min_value=-(1 << 40), max_value=1 << 40)
ctypes_st = st.sampled_from(sorted(CT))
S = settings(max_examples=300, deadline=None)


@S
@given(big, ctypes_st)
def test_wrap_matches_ctypes(x, ct):
    assert fp.wrap(x, ct) == CT[ct](x).value == CASTS[ct](x)


@S
@given(big, ctypes_st)
def test_sat_and_sat_sym(x, ct):
    lo, hi = fp.CTYPE_RANGES[ct]
    s = fp.sat(x, ct)
    assert lo <= s <= hi
    assert s == x if lo <= x <= hi else s in (lo, hi)
    assert CT[ct](s).value == s  # representable
    y = fp.sat_sym(x, ct)
    if lo < 0:
        assert -hi <= y <= hi and fp.sat_sym(-x, ct) == -y
    else:
        assert y == s


@S
@given(big, big, ctypes_st)
def test_add_sub_mul_sat(a, b, ct):
    assert fp.add_sat(a, b, ct) == fp.sat(a + b, ct)
    assert fp.sub_sat(a, b, ct) == fp.sat(a - b, ct)
    assert fp.mul_sat(a, b, ct) == fp.sat(a * b, ct)
    assert fp.add_sat(a, b, ct, symmetric=True) == fp.sat_sym(a + b, ct)


@S
@given(big, st.integers(0, 31), ctypes_st)
def test_asr_matches_floor_division(x, n, ct):
    bits = fp.CTYPE_BITS[ct]
    if n >= bits:
        with pytest.raises(fp.FixedPointError):
            fp.asr(x, n, ct)
        return
    v = CT[ct](x).value
    r = fp.asr(x, n, ct)
    assert r == Fraction(v, 1 << n).__floor__()
    assert CT[ct](r).value == r


def _c_div(a, b):
    # C99: truncation toward zero, via the independent float-free identity on magnitudes
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


@S
@given(st.integers(-(1 << 31), (1 << 31) - 1), st.integers(-(1 << 31), (1 << 31) - 1))
def test_div_mod_trunc(a, b):
    if b == 0:
        with pytest.raises(fp.DivisionByZeroError):
            fp.div_trunc(a, b)
        with pytest.raises(fp.FirmwareModelError):
            fp.mod_trunc(a, b)
        return
    q, r = fp.div_trunc(a, b), fp.mod_trunc(a, b)
    assert q == _c_div(a, b)
    assert a == q * b + r and abs(r) < abs(b)
    assert r == 0 or (r > 0) == (a > 0)


def test_div_trunc_negative_examples():
    assert fp.div_trunc(-7, 2) == -3 and fp.mod_trunc(-7, 2) == -1
    assert fp.div_trunc(7, -2) == -3 and fp.mod_trunc(7, -2) == 1
    assert fp.div_trunc(-7, -2) == 3 and fp.mod_trunc(-7, -2) == -1


@S
@given(st.integers(-32768, 32767), st.integers(-32768, 32767), st.integers(0, 24),
       st.sampled_from(["s16", "s32"]), st.sampled_from(["floor", "nearest"]))
def test_qmul_error_bound(a, b, f, ct, rounding):
    exact = Fraction(a * b, 1 << f)
    r = fp.qmul(a, b, f, ct, rounding)
    lo, hi = fp.CTYPE_RANGES[ct]
    err = exact - r
    if not lo < exact < hi:
        assert r == (lo if exact <= lo else hi) or abs(err) <= 1
        return
    if rounding == "floor":
        assert 0 <= err < 1
    else:
        assert Fraction(-1, 2) <= err < Fraction(1, 2)


def test_bad_ctype_and_rounding():
    with pytest.raises(fp.FixedPointError):
        fp.wrap(1, "s64")
    with pytest.raises(fp.FixedPointError):
        fp.sat(1, "int")
    with pytest.raises(fp.FixedPointError):
        fp.qmul(1, 1, 4, "s16", "up")  # type: ignore[arg-type]
