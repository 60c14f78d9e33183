"""
The checks of a goal before any iteration, and the rotation of its quaternion.

Finite, bounded positions (``MAX_GOAL_MAGNITUDE`` from ``ik_node.core.limits``), a unit
quaternion, a finite seed. Calls ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import (INVALID_ORIENTATION, INVALID_POSITION, INVALID_SEED, PLANAR,
                                       POSE, ZERO_QUATERNION)
from ik_node.core.limits import MAX_GOAL_MAGNITUDE
from numba import njit
import numpy as np

kernel_cache.register()


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _within(values, count, magnitude):
    """Tell whether the first ``count`` values are finite and at most ``magnitude``."""
    for index in range(count):
        if not abs(values[index]) <= magnitude:  # False for NaN too
            return False
    return True


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def quaternion_rotation(quaternion, out):
    """
    Write the rotation matrix of a quaternion (x, y, z, w) of any finite size.

    Dividing by the largest component first keeps the norm from overflowing (a component
    of 1e200) or underflowing (1e-200): such a quaternion means its direction.

    :param quaternion: (4,) quaternion
    :param out: (3, 3) result
    :return: 0, INVALID_ORIENTATION (NaN or inf) or ZERO_QUATERNION
    """
    largest = 0.0
    for index in range(4):
        if not math.isfinite(quaternion[index]):
            return INVALID_ORIENTATION
        largest = max(largest, abs(quaternion[index]))
    if largest == 0.0:
        return ZERO_QUATERNION
    x, y, z, w = (quaternion[0] / largest, quaternion[1] / largest, quaternion[2] / largest,
                  quaternion[3] / largest)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), \
        2.0 * (x * z + y * w)
    out[1, 0], out[1, 1], out[1, 2] = 2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), \
        2.0 * (y * z - x * w)
    out[2, 0], out[2, 1], out[2, 2] = 2.0 * (x * z - y * w), 2.0 * (y * z + x * w), \
        1.0 - 2.0 * (x * x + y * y)
    return 0


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def check_goal(goal_position, goal_quaternion, kind, seed, rotation):
    """
    Check one goal and seed, and write the goal's rotation (POSE goals).

    :return: 0, or the INVALID_* code of the first problem
    """
    if not _within(goal_position, 2 if kind == PLANAR else 3, MAX_GOAL_MAGNITUDE):
        return INVALID_POSITION
    if kind == POSE:
        code = quaternion_rotation(goal_quaternion, rotation)
        if code:
            return code
    if not _within(seed, len(seed), MAX_GOAL_MAGNITUDE):
        return INVALID_SEED
    return 0


@njit(cache=True, nogil=True)
def first_invalid_goal(goal_positions, goal_quaternions, kind, seeds):
    """Return (row, INVALID_* code) of the first goal ``check_goal`` refuses, or (-1, 0)."""
    rotation = np.empty((3, 3))
    for goal in range(len(seeds)):
        code = check_goal(goal_positions[goal], goal_quaternions[goal], kind, seeds[goal],
                          rotation)
        if code:
            return goal, code
    return -1, 0
