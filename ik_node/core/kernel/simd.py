"""
Eight lanes as one value: loads, stores and element-wise arithmetic on 8-tuples.

``lane_math``'s loops over the lanes stayed scalar code: each reads one array and writes
another, and since numba cannot say that two arrays never overlap, LLVM must keep every
lane's store before the next lane's loads, so its SLP vectorizer (on while the kernels
compile, ``kernel_cache.VECTORIZE``) finds nothing to pack. A lane value held as a tuple
lives in registers: its eight loads come together, its arithmetic is eight isomorphic
operations on registers, its eight stores come together, and each becomes one vector
instruction. Each operation is the scalar one, lane by lane, rounded as it is (no fused
multiply-add), so the lanes' numbers stay a single solve's bit for bit. Calls nothing.
"""

import math

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()

#: Goals iterated at once: the length of every tuple here.
LANES = 8
#: Eight zeros: the start of a sum.
ZEROS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, nogil=True, inline='always')
def load_lanes(array, i, j):
    """Return ``array[i, j, :]`` of a (., ., LANES) array as a tuple."""
    return (array[i, j, 0], array[i, j, 1], array[i, j, 2], array[i, j, 3], array[i, j, 4],
            array[i, j, 5], array[i, j, 6], array[i, j, 7])


@njit(cache=True, nogil=True, inline='always')
def load_row(array, i):
    """Return ``array[i, :]`` of a (., LANES) array as a tuple."""
    return (array[i, 0], array[i, 1], array[i, 2], array[i, 3], array[i, 4], array[i, 5],
            array[i, 6], array[i, 7])


@njit(cache=True, nogil=True, inline='always')
def load_vector(array):
    """Return a (LANES,) array as a tuple."""
    return (array[0], array[1], array[2], array[3], array[4], array[5], array[6], array[7])


@njit(cache=True, nogil=True, inline='always')
def store_lanes(array, i, j, value):
    """Write the tuple ``value`` into ``array[i, j, :]``."""
    array[i, j, 0], array[i, j, 1], array[i, j, 2], array[i, j, 3] = \
        value[0], value[1], value[2], value[3]
    array[i, j, 4], array[i, j, 5], array[i, j, 6], array[i, j, 7] = \
        value[4], value[5], value[6], value[7]


@njit(cache=True, nogil=True, inline='always')
def store_row(array, i, value):
    """Write the tuple ``value`` into ``array[i, :]``."""
    array[i, 0], array[i, 1], array[i, 2], array[i, 3] = value[0], value[1], value[2], value[3]
    array[i, 4], array[i, 5], array[i, 6], array[i, 7] = value[4], value[5], value[6], value[7]


@njit(cache=True, nogil=True, inline='always')
def plus(a, b):
    """Return a + b, lane by lane."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3], a[4] + b[4], a[5] + b[5],
            a[6] + b[6], a[7] + b[7])


@njit(cache=True, nogil=True, inline='always')
def plus_product(total, a, b):
    """Return total + a * b, lane by lane (two roundings, as the scalar code has them)."""
    return (total[0] + a[0] * b[0], total[1] + a[1] * b[1], total[2] + a[2] * b[2],
            total[3] + a[3] * b[3], total[4] + a[4] * b[4], total[5] + a[5] * b[5],
            total[6] + a[6] * b[6], total[7] + a[7] * b[7])


@njit(cache=True, nogil=True, inline='always')
def minus_product(total, a, b):
    """Return total - a * b, lane by lane (two roundings)."""
    return (total[0] - a[0] * b[0], total[1] - a[1] * b[1], total[2] - a[2] * b[2],
            total[3] - a[3] * b[3], total[4] - a[4] * b[4], total[5] - a[5] * b[5],
            total[6] - a[6] * b[6], total[7] - a[7] * b[7])


@njit(cache=True, nogil=True, inline='always')
def quotient(a, b):
    """Return a / b, lane by lane."""
    return (a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3], a[4] / b[4], a[5] / b[5],
            a[6] / b[6], a[7] / b[7])


@njit(cache=True, nogil=True, inline='always')
def square_root(a):
    """Return sqrt(a), lane by lane."""
    return (math.sqrt(a[0]), math.sqrt(a[1]), math.sqrt(a[2]), math.sqrt(a[3]),
            math.sqrt(a[4]), math.sqrt(a[5]), math.sqrt(a[6]), math.sqrt(a[7]))


@njit(cache=True, nogil=True, inline='always')
def broadcast(value):
    """Return the scalar ``value`` in every lane."""
    return (value, value, value, value, value, value, value, value)


@njit(cache=True, nogil=True, inline='always')
def minus(a, b):
    """Return a - b, lane by lane."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3], a[4] - b[4], a[5] - b[5],
            a[6] - b[6], a[7] - b[7])


@njit(cache=True, nogil=True, inline='always')
def scaled(a, factor):
    """Return a * factor for a scalar ``factor``, lane by lane."""
    return (a[0] * factor, a[1] * factor, a[2] * factor, a[3] * factor, a[4] * factor,
            a[5] * factor, a[6] * factor, a[7] * factor)


@njit(cache=True, nogil=True, inline='always')
def difference_of_products(a, b, c, d):
    """Return a * b - c * d, lane by lane: a cross product's component."""
    return (a[0] * b[0] - c[0] * d[0], a[1] * b[1] - c[1] * d[1], a[2] * b[2] - c[2] * d[2],
            a[3] * b[3] - c[3] * d[3], a[4] * b[4] - c[4] * d[4], a[5] * b[5] - c[5] * d[5],
            a[6] * b[6] - c[6] * d[6], a[7] * b[7] - c[7] * d[7])


@njit(cache=True, nogil=True, inline='always')
def weighted_sum(x, a, y, b, z, c):
    """Return (x a + y b) + z c for scalars a, b, c, lane by lane: a row times a column."""
    return (x[0] * a + y[0] * b + z[0] * c, x[1] * a + y[1] * b + z[1] * c,
            x[2] * a + y[2] * b + z[2] * c, x[3] * a + y[3] * b + z[3] * c,
            x[4] * a + y[4] * b + z[4] * c, x[5] * a + y[5] * b + z[5] * c,
            x[6] * a + y[6] * b + z[6] * c, x[7] * a + y[7] * b + z[7] * c)


@njit(cache=True, nogil=True, inline='always')
def dot(a0, b0, a1, b1, a2, b2):
    """Return (a0 b0 + a1 b1) + a2 b2, lane by lane: a 3-vector dot product."""
    return (a0[0] * b0[0] + a1[0] * b1[0] + a2[0] * b2[0],
            a0[1] * b0[1] + a1[1] * b1[1] + a2[1] * b2[1],
            a0[2] * b0[2] + a1[2] * b1[2] + a2[2] * b2[2],
            a0[3] * b0[3] + a1[3] * b1[3] + a2[3] * b2[3],
            a0[4] * b0[4] + a1[4] * b1[4] + a2[4] * b2[4],
            a0[5] * b0[5] + a1[5] * b1[5] + a2[5] * b2[5],
            a0[6] * b0[6] + a1[6] * b1[6] + a2[6] * b2[6],
            a0[7] * b0[7] + a1[7] * b1[7] + a2[7] * b2[7])
