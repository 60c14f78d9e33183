"""
Text as numbers, as ``float`` reads it: the goal files of the offline solve command.

``float`` of each cell was 2.2 us a Panda goal's row, holding the GIL. Eisel-Lemire
(Lemire, "Number parsing at a gigabyte per second", 2021) rounds a decimal of up to 19
digits with one or two 64 x 64-bit products against a table of powers of ten, and says
where it cannot be sure: the caller then reads the block with ``float``. A test holds
it to ``float`` on every kind of number. Calls ``text``.
"""

from ik_node.core import kernel_cache
from ik_node.core.kernel.text import high_low
from numba import njit
import numpy as np

kernel_cache.register()

_MASK64 = (1 << 64) - 1
_LEAST_POWER_OF_TEN = -342
_LEAST_POWER_OF_TEN_SPAN = 309 - _LEAST_POWER_OF_TEN
# numba types a uint64 mixed with an int64 as a float64: every constant is a uint64.
_U0, _U1, _U10, _U52, _U63 = (np.uint64(v) for v in (0, 1, 10, 52, 63))
_MANTISSA_MASK = np.uint64((1 << 52) - 1)
_BIAS = 1023
_ZERO, _POINT, _MINUS, _PLUS, _COMMA, _NEWLINE, _E = (ord(c) for c in '0.-+,\ne')


def _ten_powers():
    """
    Return the Eisel-Lemire table: 10^q's 128 leading bits, (low, high), q = -342 .. 308.

    5^q truncated for q >= 0; for q < 0 floor(2^b / 5^-q) + 1, truncated to 128 bits
    (fast_float's table generation, exact big ints).
    """
    table = np.empty((_LEAST_POWER_OF_TEN_SPAN, 2), dtype=np.uint64)
    for q in range(_LEAST_POWER_OF_TEN, 309):
        if q >= 0:
            value = 5 ** q
            while value < 1 << 127:
                value <<= 1
            while value >= 1 << 128:
                value >>= 1
        else:
            power = 5 ** -q
            z = power.bit_length() if power & (power - 1) else power.bit_length() - 1
            value = (1 << ((z + 127) if q >= -27 else (2 * z + 128))) // power + 1
            while value >= 1 << 128:
                value >>= 1
        table[q - _LEAST_POWER_OF_TEN] = value & _MASK64, value >> 64
    return table


_TEN_POWERS = _ten_powers()

_U9, _U53, _U0x1FF = np.uint64(9), np.uint64(53), np.uint64(0x1FF)
_MAX_UINT64 = np.uint64(_MASK64)
_SIGN_BIT = np.uint64(1 << 63)


@njit(cache=True, nogil=True)
def decimal_bits(mantissa, exponent, negative):
    """
    Return (ok, IEEE bits) of the double nearest mantissa * 10^exponent (Eisel-Lemire).

    ``mantissa`` exact (at most 19 digits). Not ok where the 128-bit product cannot
    decide the rounding, or the value would be subnormal, infinite or out of the
    table's range: the caller reads those numbers the slow, exact way.
    """
    if mantissa == _U0:
        return True, _SIGN_BIT if negative else _U0
    if exponent < _LEAST_POWER_OF_TEN or exponent > 308:
        return False, _U0
    leading = 0
    while (mantissa << np.uint64(leading)) >> _U63 == _U0:
        leading += 1
    mantissa <<= np.uint64(leading)
    exponent_two = ((217706 * exponent) >> 16) + 64 + _BIAS - leading
    index = exponent - _LEAST_POWER_OF_TEN
    low, high = high_low(mantissa, _TEN_POWERS[index, 1])
    if high & _U0x1FF == _U0x1FF and low + mantissa < mantissa:
        low_two, high_two = high_low(mantissa, _TEN_POWERS[index, 0])
        merged_high, merged_low = high, low + high_two
        if merged_low < low:
            merged_high += _U1
        if merged_high & _U0x1FF == _U0x1FF and merged_low == _MAX_UINT64 and \
                low_two + mantissa < mantissa:
            return False, _U0
        high, low = merged_high, merged_low
    top = high >> _U63
    result = high >> (top + _U9)
    exponent_two -= 1 - np.int64(top)
    if low == _U0 and high & _U0x1FF == _U0 and result & np.uint64(3) == _U1:
        return False, _U0  # half-way: the digits beyond 19 would decide
    result = (result + (result & _U1)) >> _U1
    if result >> _U53 > _U0:
        result >>= _U1
        exponent_two += 1
    if exponent_two <= 0 or exponent_two >= 0x7FF:
        return False, _U0
    bits = (np.uint64(exponent_two) << _U52) | (result & _MANTISSA_MASK)
    return True, bits | _SIGN_BIT if negative else bits


_SPACES = (ord(' '), ord('\t'), ord('\r'))


@njit(cache=True, nogil=True, inline='always')
def _past_blanks(text, at):
    """Return the index of the first byte from ``at`` on that is not a blank."""
    while at < len(text) and (text[at] == _SPACES[0] or text[at] == _SPACES[1] or
                              text[at] == _SPACES[2]):
        at += 1
    return at


@njit(cache=True, nogil=True)
def read_decimal_rows(text, out):
    """
    Read CSV rows of plain decimals into ``out`` (rows, width) as IEEE bits; tell if all.

    A cell: blanks, a sign, digits with at most one point (a digit at least), an
    exponent, blanks; rows end at newlines, and each has ``width`` cells. False at the
    first byte of anything else, a count of rows or cells not ``out``'s, more than 19
    significant digits, or a number ``decimal_bits`` leaves to the exact reading.
    """
    rows, width = out.shape
    at, end = 0, len(text)
    for row in range(rows):
        for column in range(width):
            at = _past_blanks(text, at)
            negative = False
            if at < end and (text[at] == _MINUS or text[at] == _PLUS):
                negative = text[at] == _MINUS
                at += 1
            mantissa, digits, significant, after_point, point = _U0, 0, 0, 0, False
            while at < end:
                byte = text[at]
                if byte == _POINT and not point:
                    point = True
                elif _ZERO <= byte <= _ZERO + 9:
                    digits += 1
                    if significant or byte != _ZERO:
                        significant += 1
                        if significant > 19:
                            return False
                        mantissa = mantissa * _U10 + np.uint64(byte - _ZERO)
                    if point:
                        after_point += 1
                else:
                    break
                at += 1
            if digits == 0:
                return False
            exponent = 0
            if at < end and (text[at] == _E or text[at] == _E - 32):
                at += 1
                sign = 1
                if at < end and (text[at] == _MINUS or text[at] == _PLUS):
                    sign = -1 if text[at] == _MINUS else 1
                    at += 1
                exponent_digits = 0
                while at < end and _ZERO <= text[at] <= _ZERO + 9:
                    if exponent < 100000:
                        exponent = exponent * 10 + (text[at] - _ZERO)
                    exponent_digits += 1
                    at += 1
                if exponent_digits == 0:
                    return False
                exponent *= sign
            at = _past_blanks(text, at)
            ok, bits = decimal_bits(mantissa, exponent - after_point, negative)
            if not ok:
                return False
            out[row, column] = bits
            last = column == width - 1
            if at < end and text[at] == (_NEWLINE if last else _COMMA):
                at += 1
            elif not (at == end and last and row == rows - 1):
                return False
    return at == end
