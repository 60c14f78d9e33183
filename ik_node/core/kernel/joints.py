"""
Joint limits, full turns and restarts.

Projection into the limits (a full-turn joint turned back by 2 pi), the copy of an
answer nearest a seed, counter-based random restart configurations, and the active set
of joints blocked on a limit. Calls nothing in the kernels.
"""

import math

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()

TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def project(q, lower, upper, wrapped, wrap_lower, wrap_upper):
    """
    Bring q within limits: clipped, or turned by 2 pi for full-turn joints.

    A revolute joint whose range spans a full turn reaches every angle within it: past
    a limit it is turned back by 2 pi (the same pose) instead of pinned there.
    """
    for j in range(len(q)):
        q[j] = projected(q[j], lower[j], upper[j], wrapped[j], wrap_lower[j], wrap_upper[j])


@njit(cache=True, nogil=True, inline='always')
def projected(value, lower, upper, wrapped, wrap_lower, wrap_upper):
    """Return one joint's value brought within its limits, as ``project`` does."""
    value = min(max(value, lower), upper)
    if wrapped and (value < wrap_lower or value > wrap_upper):
        value = wrap_lower + (value - wrap_lower) % TWO_PI
    return value


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def nearest_copy(q, seed, wrapped, wrap_lower, wrap_upper):
    """Turn each full-turn joint of q by whole turns to its copy nearest the seed, in range."""
    for j in range(len(q)):
        if not wrapped[j]:
            continue
        value = q[j] + TWO_PI * round((seed[j] - q[j]) / TWO_PI)
        while value > wrap_upper[j]:
            value -= TWO_PI
        while value < wrap_lower[j]:
            value += TWO_PI
        if abs(value - seed[j]) < abs(q[j] - seed[j]):
            q[j] = value


@njit(cache=True, nogil=True, inline='always')
def _mix32(value):
    """Return a 32-bit hash of ``value`` (Wellons' lowbias32): counter-based randomness."""
    value &= 0xFFFFFFFF
    value ^= value >> 16
    value = (value * 0x7FEB352D) & 0xFFFFFFFF
    value ^= value >> 15
    value = (value * 0x846CA68B) & 0xFFFFFFFF
    value ^= value >> 16
    return value


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def restart_configuration(random_seed, restart, low, high, q):
    """
    Write restart number ``restart``'s configuration, uniform in [low, high) per joint.

    A hash of (seed, restart, joint) rather than a stored table: the same numbers for a
    goal whichever thread or batch solves it, and no memory for 10^5 restarts.
    """
    base = _mix32(_mix32(random_seed + 0x9E3779B9) ^ restart)
    for j in range(len(q)):
        uniform = _mix32(base + (j + 1) * 0x9E3779B9) / 4294967296.0
        q[j] = low[j] + uniform * (high[j] - low[j])


@njit(cache=True, nogil=True, inline='always')
def within(q, other, wrapped, radius):
    """Tell whether q is within ``radius`` of ``other`` on every joint, full turns aside."""
    for j in range(len(q)):
        change = q[j] - other[j]
        if wrapped[j]:
            change = (change + math.pi) % (2.0 * math.pi) - math.pi
        if abs(change) > radius:
            return False
    return True


@njit(cache=True, nogil=True, inline='always')
def copy_vector(source, target):
    """Copy a vector into the start of another (``a[:] = b`` would need reference counts)."""
    for i in range(len(source)):
        target[i] = source[i]


@njit(cache=True, nogil=True, inline='always')
def release_blocked(q, lower, upper, delta, jacobian_rows):
    """
    Zero the Jacobian columns of joints on a limit that ``delta`` pushes past it.

    Solving the step again without them gives the best step of the free joints (an
    active-set step); clipping alone would leave the step pointing where the arm cannot
    go, and first attempts die pressed against limits.

    :return: True when a column was zeroed, so the step must be solved again
    """
    blocked = False
    for j in range(len(q)):
        if pushed_past(q[j], lower[j], upper[j], delta[j]):
            blocked = True
            for i in range(jacobian_rows.shape[0]):
                jacobian_rows[i, j] = 0.0
    return blocked


@njit(cache=True, nogil=True, inline='always')
def pushed_past(value, lower, upper, step):
    """Tell whether a joint on a limit is stepped past it: ``release_blocked``'s test."""
    return (value <= lower and step < 0.0) or (value >= upper and step > 0.0)
