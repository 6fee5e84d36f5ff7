"""Integer arithmetic with avr-gcc (ATmega328P) C semantics, for every firmware model.

What it models: the C integer types the KayLion firmware uses (`int8_t` .. `uint32_t`; avr-gcc
`int` is 16 bit), their modular wrap on conversion (C11 6.3.1.3; avr-gcc wraps signed
conversions two's-complement, GCC manual "Integers implementation"), saturating variants, the
arithmetic right shift avr-gcc emits for signed `>>` (ASR/ROR), C99 division truncating toward
zero (C99 6.5.5), and Q-format multiplication (exact product in a wider type, then a shift).
Spec: DESIGN.md "Fixed point", STYLE.md "Firmware math" (symmetric saturation after Crazyflie
`saturateSignedInt16`), firmware contract (fixedpoint names).

Pure functions on Python ints; no floats, no cycle charging (callers charge the meter with the
op names of costs.toml).
"""

from __future__ import annotations

from typing import Final, Literal

from firmware_model.errors import FirmwareModelError

__all__ = [
    "CTYPE_RANGES",
    "CTYPE_BITS",
    "FixedPointError",
    "DivisionByZeroError",
    "to_s8",
    "to_s16",
    "to_s32",
    "to_u8",
    "to_u16",
    "to_u32",
    "wrap",
    "sat",
    "sat_sym",
    "add_sat",
    "sub_sat",
    "mul_sat",
    "asr",
    "div_trunc",
    "mod_trunc",
    "qmul",
    "Rounding",
]


class FixedPointError(FirmwareModelError):
    """A fixed-point helper was misused (unknown ctype, bad shift count, bad rounding)."""


class DivisionByZeroError(FixedPointError):
    """Integer division or remainder by zero: undefined behaviour in C, an error here."""


CTYPE_BITS: Final[dict[str, int]] = {"s8": 8, "u8": 8, "s16": 16, "u16": 16, "s32": 32, "u32": 32}

CTYPE_RANGES: Final[dict[str, tuple[int, int]]] = {
    "s8": (-0x80, 0x7F),
    "u8": (0, 0xFF),
    "s16": (-0x8000, 0x7FFF),
    "u16": (0, 0xFFFF),
    "s32": (-0x8000_0000, 0x7FFF_FFFF),
    "u32": (0, 0xFFFF_FFFF),
}

Rounding = Literal["floor", "nearest"]


def to_s8(x: int) -> int:
    """`(int8_t)x`: two's-complement wrap into -128..127."""
    return ((x + 0x80) & 0xFF) - 0x80


def to_s16(x: int) -> int:
    """`(int16_t)x`: two's-complement wrap into -32768..32767."""
    return ((x + 0x8000) & 0xFFFF) - 0x8000


def to_s32(x: int) -> int:
    """`(int32_t)x`: two's-complement wrap into -2^31..2^31-1."""
    return ((x + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def to_u8(x: int) -> int:
    """`(uint8_t)x`: reduction modulo 256."""
    return x & 0xFF


def to_u16(x: int) -> int:
    """`(uint16_t)x`: reduction modulo 65536."""
    return x & 0xFFFF


def to_u32(x: int) -> int:
    """`(uint32_t)x`: reduction modulo 2^32."""
    return x & 0xFFFF_FFFF


_WRAPPERS: Final = {"s8": to_s8, "u8": to_u8, "s16": to_s16, "u16": to_u16, "s32": to_s32, "u32": to_u32}


def _range(ctype: str) -> tuple[int, int]:
    try:
        return CTYPE_RANGES[ctype]
    except KeyError:
        raise FixedPointError(
            f"unknown ctype {ctype!r}; expected one of {', '.join(CTYPE_RANGES)}"
        ) from None


def wrap(x: int, ctype: str) -> int:
    """C conversion of the integer `x` to `ctype` (modular wrap)."""
    try:
        fn = _WRAPPERS[ctype]
    except KeyError:
        raise FixedPointError(
            f"unknown ctype {ctype!r}; expected one of {', '.join(CTYPE_RANGES)}"
        ) from None
    return fn(x)


def sat(x: int, ctype: str) -> int:
    """Clamp `x` into the full range of `ctype` (signed: MIN..MAX, e.g. -32768..32767)."""
    lo, hi = _range(ctype)
    return lo if x < lo else hi if x > hi else x


def sat_sym(x: int, ctype: str) -> int:
    """Clamp `x` symmetrically: signed ctypes to -MAX..+MAX (never MIN, so negation is safe).

    Unsigned ctypes clamp to 0..MAX as `sat` does.
    """
    lo, hi = _range(ctype)
    if lo < 0:
        lo = -hi
    return lo if x < lo else hi if x > hi else x


def _clamp(x: int, ctype: str, symmetric: bool) -> int:
    return sat_sym(x, ctype) if symmetric else sat(x, ctype)


def add_sat(a: int, b: int, ctype: str, symmetric: bool = False) -> int:
    """Saturating `a + b` in `ctype` (exact sum, then `sat`, or `sat_sym` if symmetric)."""
    return _clamp(a + b, ctype, symmetric)


def sub_sat(a: int, b: int, ctype: str, symmetric: bool = False) -> int:
    """Saturating `a - b` in `ctype` (exact difference, then `sat`, or `sat_sym` if symmetric)."""
    return _clamp(a - b, ctype, symmetric)


def mul_sat(a: int, b: int, ctype: str, symmetric: bool = False) -> int:
    """Saturating `a * b` in `ctype` (exact product, then `sat`, or `sat_sym` if symmetric)."""
    return _clamp(a * b, ctype, symmetric)


def asr(x: int, n: int, ctype: str) -> int:
    """`x >> n` for a value of `ctype`: `x` is first converted to `ctype` (wrap).

    Signed ctypes shift arithmetically (avr-gcc emits ASR/ROR: rounds toward minus infinity);
    unsigned ones logically. `n` must be 0 <= n < width (a larger shift is undefined in C).
    """
    bits = CTYPE_BITS.get(ctype)
    if bits is None:
        raise FixedPointError(f"unknown ctype {ctype!r}; expected one of {', '.join(CTYPE_RANGES)}")
    if not 0 <= n < bits:
        raise FixedPointError(f"shift count {n} out of range 0..{bits - 1} for {ctype}")
    return _WRAPPERS[ctype](x) >> n


def div_trunc(a: int, b: int) -> int:
    """C99 `a / b`: the quotient truncated toward zero (-7 / 2 == -3).

    Operands are exact integers; wrap the result to the C type the expression has (e.g.
    INT16_MIN / -1 does not fit in int16_t: C leaves it undefined, here it returns 32768).
    Raises DivisionByZeroError when b == 0.
    """
    if b == 0:
        raise DivisionByZeroError(f"division by zero: {a} / 0")
    q = abs(a) // abs(b)
    return q if (a < 0) == (b < 0) else -q


def mod_trunc(a: int, b: int) -> int:
    """C99 `a % b`: remainder with the sign of the dividend, a == div_trunc(a, b) * b + a % b."""
    if b == 0:
        raise DivisionByZeroError(f"remainder by zero: {a} % 0")
    return a - div_trunc(a, b) * b


def qmul(a: int, b: int, frac_bits: int, ctype: str, rounding: Rounding = "floor") -> int:
    """Q-format multiply: `(a * b) >> frac_bits` computed exactly, then saturated to `ctype`.

    With `a` in Qm.f1 and `b` in Qn.f2 the result is in Q(f1 + f2 - frac_bits). The C
    equivalent forms the product in a type wide enough to hold it (int32_t for s16 x s16) and
    shifts; the firmware then saturates (`sat`) into `ctype`.

    rounding="floor": arithmetic right shift (rounds toward minus infinity, as avr-gcc's `>>`
    on a signed value). Error bound against the exact quotient x = a*b / 2^frac_bits, when not
    saturated: 0 <= x - result < 1 LSB.
    rounding="nearest": add 2^(frac_bits-1) before the shift (round half up). Error bound:
    -1/2 LSB <= x - result < 1/2 LSB.
    When the exact result is outside `ctype` the result is the nearer bound of `ctype`.
    """
    if frac_bits < 0 or frac_bits > 62:
        raise FixedPointError(f"frac_bits {frac_bits} out of range 0..62")
    p = a * b
    if rounding == "floor":
        r = p >> frac_bits
    elif rounding == "nearest":
        r = (p + (1 << frac_bits >> 1)) >> frac_bits
    else:
        raise FixedPointError(f"unknown rounding {rounding!r}; expected 'floor' or 'nearest'")
    return sat(r, ctype)
