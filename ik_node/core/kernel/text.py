"""
Numbers as text, as Python's ``repr`` writes them: the rows of the offline solve command.

``repr`` of a float is the shortest decimal that reads back to it exactly (and of
those, the nearest): 0.6 us a number in Python, holding the GIL, which made writing
the answers cost more than solving them with ``prefer: first``. Ryu (Ulf Adams, "Ryu:
fast float-to-string conversion", PLDI 2018; the reference ``d2s.c``) finds the same
digits with a few 64 x 64-bit products against a table of powers of five; here it
writes whole CSV rows, compiled, on the threads that solve. A test compares every
number with ``repr`` (random bit patterns, every binade, subnormals, integers, ties).
Calls nothing of the other rooms.
"""

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

_MASK64 = (1 << 64) - 1
# The tables' entries keep this many leading bits of 5^i and of 2^k / 5^i.
_POW5_BITCOUNT = 125


def _power_tables():
    """Return Ryu's (low, high) 64-bit halves of 5^i and of its inverse, exact big ints."""
    inverse = np.empty((342, 2), dtype=np.uint64)
    for i in range(len(inverse)):
        power = 5 ** i
        value = (1 << (power.bit_length() - 1 + _POW5_BITCOUNT)) // power + 1
        inverse[i] = value & _MASK64, value >> 64
    powers = np.empty((326, 2), dtype=np.uint64)
    for i in range(len(powers)):
        power = 5 ** i
        length = power.bit_length()
        value = power >> (length - _POW5_BITCOUNT) if length > _POW5_BITCOUNT else \
            power << (_POW5_BITCOUNT - length)
        powers[i] = value & _MASK64, value >> 64
    return inverse, powers


_POW5_INV_SPLIT, _POW5_SPLIT = _power_tables()
# numba types a uint64 mixed with an int64 as a float64: every constant is a uint64.
_U0, _U1, _U2, _U4, _U5, _U10 = (np.uint64(v) for v in (0, 1, 2, 4, 5, 10))
_U32, _U52, _U63, _U64 = (np.uint64(v) for v in (32, 52, 63, 64))
_LOW32 = np.uint64(0xFFFFFFFF)
_MANTISSA_MASK = np.uint64((1 << 52) - 1)
_EXPONENT_MASK = np.uint64(0x7FF)
_HIDDEN_BIT = np.uint64(1 << 52)
_BIAS = 1023
#: The longest text of one float: sign, 17 digits, a point, ``e-308``.
FLOAT_CHARS = 25
_ZERO, _POINT, _MINUS, _PLUS, _COMMA, _NEWLINE, _E = (ord(c) for c in '0.-+,\ne')


@njit(cache=True, nogil=True, inline='always')
def high_low(a, b):
    """Return (low, high) 64-bit halves of the 128-bit product a * b."""
    a_low, a_high = a & _LOW32, a >> _U32
    b_low, b_high = b & _LOW32, b >> _U32
    low_low = a_low * b_low
    middle = a_high * b_low + (low_low >> _U32)
    middle_two = a_low * b_high + (middle & _LOW32)
    high = a_high * b_high + (middle >> _U32) + (middle_two >> _U32)
    return (middle_two << _U32) | (low_low & _LOW32), high


@njit(cache=True, nogil=True, inline='always')
def _mul_shift(m, table, index, shift):
    """Return (m * table[index]) >> (64 + shift), the entry 128 bits; 0 < shift < 64."""
    low_one, high_one = high_low(m, table[index, 1])
    _, high_zero = high_low(m, table[index, 0])
    total = high_zero + low_one
    if total < high_zero:
        high_one += _U1
    return (high_one << (_U64 - shift)) | (total >> shift)


@njit(cache=True, nogil=True, inline='always')
def _multiple_of_power_of_5(value, power):
    count = 0
    while value > _U0 and value % _U5 == _U0:
        value //= _U5
        count += 1
    return count >= power


@njit(cache=True, nogil=True)
def shortest_decimal(ieee_mantissa, ieee_exponent):
    """
    Return (digits, exponent): the shortest decimal of a double, digits * 10^exponent.

    Ryu's ``d2d``, for a finite nonzero double given by its mantissa and biased
    exponent fields.
    """
    if ieee_exponent == 0:
        e2 = 1 - _BIAS - 52 - 2
        m2 = ieee_mantissa
    else:
        e2 = ieee_exponent - _BIAS - 52 - 2
        m2 = _HIDDEN_BIT | ieee_mantissa
    accept_bounds = (m2 & _U1) == _U0
    mv = _U4 * m2
    mm_shift = _U1 if ieee_mantissa != _U0 or ieee_exponent <= 1 else _U0
    vm_trailing_zeros = vr_trailing_zeros = False
    if e2 >= 0:
        q = ((e2 * 78913) >> 18) - (1 if e2 > 3 else 0)
        e10 = q
        k = _POW5_BITCOUNT + (((q * 1217359) >> 19) + 1) - 1
        shift = np.uint64(-e2 + q + k - 64)
        vr = _mul_shift(mv, _POW5_INV_SPLIT, q, shift)
        vp = _mul_shift(mv + _U2, _POW5_INV_SPLIT, q, shift)
        vm = _mul_shift(mv - _U1 - mm_shift, _POW5_INV_SPLIT, q, shift)
        if q <= 21:
            # Only one of mp, mv and mm can be a multiple of 5, if any.
            if mv % _U5 == _U0:
                vr_trailing_zeros = _multiple_of_power_of_5(mv, q)
            elif accept_bounds:
                vm_trailing_zeros = _multiple_of_power_of_5(mv - _U1 - mm_shift, q)
            elif _multiple_of_power_of_5(mv + _U2, q):
                vp -= _U1
    else:
        q = ((-e2 * 732923) >> 20) - (1 if -e2 > 1 else 0)
        e10 = q + e2
        i = -e2 - q
        k = (((i * 1217359) >> 19) + 1) - _POW5_BITCOUNT
        shift = np.uint64(q - k - 64)
        vr = _mul_shift(mv, _POW5_SPLIT, i, shift)
        vp = _mul_shift(mv + _U2, _POW5_SPLIT, i, shift)
        vm = _mul_shift(mv - _U1 - mm_shift, _POW5_SPLIT, i, shift)
        if q <= 1:
            # mv = 4 m2 has at least two trailing zero bits, mm one exactly when mm_shift.
            vr_trailing_zeros = True
            if accept_bounds:
                vm_trailing_zeros = mm_shift == _U1
            else:
                vp -= _U1
        elif q < 63:
            vr_trailing_zeros = (mv & ((_U1 << np.uint64(q)) - _U1)) == _U0
    removed = 0
    last_removed = _U0
    if vm_trailing_zeros or vr_trailing_zeros:
        # The rare general case (about 0.7 % of doubles): ties and exact bounds.
        while vp // _U10 > vm // _U10:
            vm_trailing_zeros &= vm % _U10 == _U0
            vr_trailing_zeros &= last_removed == _U0
            last_removed = vr % _U10
            vr //= _U10
            vp //= _U10
            vm //= _U10
            removed += 1
        if vm_trailing_zeros:
            while vm % _U10 == _U0:
                vr_trailing_zeros &= last_removed == _U0
                last_removed = vr % _U10
                vr //= _U10
                vp //= _U10
                vm //= _U10
                removed += 1
        if vr_trailing_zeros and last_removed == _U5 and vr % _U2 == _U0:
            last_removed = _U4  # round half to even: the exact value ends in 50...0
        round_up = (vr == vm and (not accept_bounds or not vm_trailing_zeros)) or \
            last_removed >= _U5
    else:
        round_up = False
        while vp // _U10 > vm // _U10:
            round_up = vr % _U10 >= _U5
            vr //= _U10
            vp //= _U10
            vm //= _U10
            removed += 1
        round_up = round_up or vr == vm
    return vr + (_U1 if round_up else _U0), e10 + removed


@njit(cache=True, nogil=True, inline='always')
def _write_text(out, at, text):
    for index in range(len(text)):
        out[at + index] = ord(text[index])
    return at + len(text)


@njit(cache=True, nogil=True)
def write_float(bits, out, at):
    """
    Write the double of these IEEE bits as ``repr`` writes it; return the next index.

    ``repr``'s layout (``float_repr_style`` short): the digits with a point and at
    least one digit after it while the point falls within -4 < position <= 16, else
    one digit, the rest after a point, and an exponent of at least two digits.
    """
    if bits >> _U63:
        out[at] = _MINUS
        at += 1
    ieee_mantissa = bits & _MANTISSA_MASK
    ieee_exponent = np.int64((bits >> _U52) & _EXPONENT_MASK)
    if ieee_exponent == 0x7FF:
        if ieee_mantissa != _U0:
            return _write_text(out, at - 1 if bits >> _U63 else at, 'nan')
        return _write_text(out, at, 'inf')
    if ieee_exponent == 0 and ieee_mantissa == _U0:
        return _write_text(out, at, '0.0')
    digits, exponent = shortest_decimal(ieee_mantissa, ieee_exponent)
    length, scale = 1, _U10
    while length < 17 and digits >= scale:
        length += 1
        scale *= _U10
    point = length + exponent  # the decimal point falls after this many digits
    fixed = -4 < point <= 16
    # Digit i goes to start + i, one further from ``split`` on (the point before it).
    start, split = at, length
    if not fixed:
        split = 1
    elif point <= 0:
        start = at + 2 - point
    elif point < length:
        split = point
    value = digits
    for index in range(length - 1, -1, -1):
        out[start + index + (1 if index >= split else 0)] = _ZERO + np.int64(value % _U10)
        value //= _U10
    if fixed:
        if point <= 0:  # 0.000ddd
            out[at], out[at + 1] = _ZERO, _POINT
            for index in range(-point):
                out[at + 2 + index] = _ZERO
            return start + length
        if point < length:  # dd.ddd
            out[at + point] = _POINT
            return at + length + 1
        end = at + length  # ddd000.0
        for _ in range(point - length):
            out[end] = _ZERO
            end += 1
        out[end], out[end + 1] = _POINT, _ZERO
        return end + 2
    end = at + length
    if length > 1:  # d.ddde+XX
        out[at + 1] = _POINT
        end += 1
    power = point - 1
    out[end], out[end + 1] = _E, _MINUS if power < 0 else _PLUS
    power = abs(power)
    end += 2
    if power >= 100:
        out[end] = _ZERO + power // 100
        end += 1
    out[end], out[end + 1] = _ZERO + power // 10 % 10, _ZERO + power % 10
    return end + 2


@njit(cache=True, nogil=True)
def _write_integer(value, out, at):
    """Write a non-negative integer in decimal; return the next index."""
    length, scale = 1, 10
    while value >= scale and length < 19:
        length += 1
        scale *= 10
    for index in range(length - 1, -1, -1):
        out[at + index] = _ZERO + value % 10
        value //= 10
    return at + length


def row_bytes(columns):
    """Return the most bytes ``write_answer_rows`` writes a row of this many floats."""
    return len('false,') + 20 + (FLOAT_CHARS + 1) * columns + 1


@njit(cache=True, nogil=True)
def write_answer_rows(converged, iterations, bits, out):
    """
    Write CSV rows ``true|false,iterations,f0,f1,...``, floats as ``repr``; return bytes.

    :param converged: (n,) bool
    :param iterations: (n,) non-negative int64
    :param bits: (n, k) the IEEE bits of the floats (a float64 array viewed as uint64)
    :param out: uint8 buffer of at least n * ``row_bytes(k)``
    :return: the bytes written
    """
    at = 0
    for row in range(len(converged)):
        at = _write_text(out, at, 'true' if converged[row] else 'false')
        out[at] = _COMMA
        at = _write_integer(iterations[row], out, at + 1)
        for column in range(bits.shape[1]):
            out[at] = _COMMA
            at = write_float(bits[row, column], out, at + 1)
        out[at] = _NEWLINE
        at += 1
    return at
