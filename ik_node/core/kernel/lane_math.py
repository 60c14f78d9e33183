"""
The lanes' arithmetic: ``evaluate`` and lm's damped step over ``LANES`` goals at once.

Structure of arrays, the lane last: each loop runs over the lanes with unit stride,
the arithmetic of ``frames``, ``newton.evaluate`` and ``steps`` operation for operation,
so that a lane's numbers are a single solve's bit for bit. numba's LLVM unrolls these
8-long loops rather than emit vector instructions (its SLP vectorizer is off, and a
loop of unknown length pays alias checks that cost more than 8 lanes save): the gain
is in amortized overhead and independent work in flight, not SIMD. Calls ``frames``
(cos_sin and the log map's scalar arithmetic) and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import PLANAR, POSE
from ik_node.core.kernel.frames import cos_sin, rotation_vector
from numba import njit

kernel_cache.register()

#: Goals iterated at once.
LANES = 8


@njit(cache=True, nogil=True, error_model='numpy', **kernel_cache.UNCOUNTED)
def evaluate_lanes(origins, axes, prismatic, tool, q, target, rotation, kind, weight, goal,
                   turn, local, frames, tip, jacobian_rows, residual, errors):
    """
    ``evaluate`` of every lane: J, g - e, and (cost, position and orientation error).

    ``local_transform``, ``compose``, ``jacobian`` and ``log_map`` written out over the
    lanes, on the arguments themselves: an array handed to a helper or named anew costs
    an atomic reference count in and out, which cost more than these loops' arithmetic.

    :param goal: (L,) each lane's goal, -1 for an idle lane (no log map)
    :param turn: (9, L) scratch: each lane's Rodrigues rotation, then (cosine, sine)
    :param local: (3, 4, L) scratch: each lane's T_j
    :param errors: (3, L) result: cost, position error and orientation error
    """
    dof = q.shape[0]
    for j in range(dof):
        if prismatic[j]:
            for row in range(3):
                along = (origins[j, row, 0] * axes[j, 0] + origins[j, row, 1] * axes[j, 1]
                         + origins[j, row, 2] * axes[j, 2])
                for column in range(3):
                    for lane in range(LANES):
                        local[row, column, lane] = origins[j, row, column]
                for lane in range(LANES):
                    local[row, 3, lane] = origins[j, row, 3] + q[j, lane] * along
        else:
            # Rodrigues: R = cos q I + sin q [a]x + (1 - cos q) a a^T.
            x, y, z = axes[j, 0], axes[j, 1], axes[j, 2]
            for lane in range(LANES):
                cosine, sine = cos_sin(q[j, lane])
                versine = 1.0 - cosine
                xy, xz, yz = versine * x * y, versine * x * z, versine * y * z
                turn[0, lane] = cosine + versine * x * x
                turn[1, lane] = xy - sine * z
                turn[2, lane] = xz + sine * y
                turn[3, lane] = xy + sine * z
                turn[4, lane] = cosine + versine * y * y
                turn[5, lane] = yz - sine * x
                turn[6, lane] = xz - sine * y
                turn[7, lane] = yz + sine * x
                turn[8, lane] = cosine + versine * z * z
            for row in range(3):
                o0, o1, o2 = origins[j, row, 0], origins[j, row, 1], origins[j, row, 2]
                for column in range(3):
                    for lane in range(LANES):
                        local[row, column, lane] = (o0 * turn[column, lane]
                                                    + o1 * turn[3 + column, lane]
                                                    + o2 * turn[6 + column, lane])
                for lane in range(LANES):
                    local[row, 3, lane] = origins[j, row, 3]
        if j == 0:
            for row in range(3):
                for column in range(4):
                    for lane in range(LANES):
                        frames[0, row, column, lane] = local[row, column, lane]
            continue
        for row in range(3):
            for column in range(4):
                for lane in range(LANES):
                    frames[j, row, column, lane] = (
                        frames[j - 1, row, 0, lane] * local[0, column, lane]
                        + frames[j - 1, row, 1, lane] * local[1, column, lane]
                        + frames[j - 1, row, 2, lane] * local[2, column, lane])
            for lane in range(LANES):
                frames[j, row, 3, lane] += frames[j - 1, row, 3, lane]
    last = dof - 1
    for row in range(3):
        for column in range(4):
            r0, r1, r2 = tool[0, column], tool[1, column], tool[2, column]
            for lane in range(LANES):
                tip[row, column, lane] = (frames[last, row, 0, lane] * r0
                                          + frames[last, row, 1, lane] * r1
                                          + frames[last, row, 2, lane] * r2)
        for lane in range(LANES):
            tip[row, 3, lane] += frames[last, row, 3, lane]
    for index in range(dof):
        a0, a1, a2 = axes[index, 0], axes[index, 1], axes[index, 2]
        for lane in range(LANES):
            zx = (frames[index, 0, 0, lane] * a0 + frames[index, 0, 1, lane] * a1
                  + frames[index, 0, 2, lane] * a2)
            zy = (frames[index, 1, 0, lane] * a0 + frames[index, 1, 1, lane] * a1
                  + frames[index, 1, 2, lane] * a2)
            zz = (frames[index, 2, 0, lane] * a0 + frames[index, 2, 1, lane] * a1
                  + frames[index, 2, 2, lane] * a2)
            if prismatic[index]:
                lx, ly, lz = zx, zy, zz
                wx, wy, wz = 0.0, 0.0, 0.0
            else:
                dx = tip[0, 3, lane] - frames[index, 0, 3, lane]
                dy = tip[1, 3, lane] - frames[index, 1, 3, lane]
                dz = tip[2, 3, lane] - frames[index, 2, 3, lane]
                lx, ly, lz = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
                wx, wy, wz = zx, zy, zz
            jacobian_rows[0, index, lane] = lx
            jacobian_rows[1, index, lane] = ly
            if kind != PLANAR:
                jacobian_rows[2, index, lane] = lz
            if kind == POSE:
                jacobian_rows[3, index, lane] = weight * wx
                jacobian_rows[4, index, lane] = weight * wy
                jacobian_rows[5, index, lane] = weight * wz
    for lane in range(LANES):
        errors[1, lane] = 0.0
    for row in range(2 if kind == PLANAR else 3):
        for lane in range(LANES):
            difference = target[row, lane] - tip[row, 3, lane]
            residual[row, lane] = difference
            errors[1, lane] += difference * difference
    for lane in range(LANES):
        squared = errors[1, lane]
        errors[1, lane] = math.sqrt(squared)
        if kind != POSE or goal[lane] < 0:
            errors[0, lane], errors[2, lane] = 0.5 * squared, 0.0
            continue
        # log(G R^T), G the goal's rotation and R the tool's: ``log_map``.
        d00 = (rotation[0, 0, lane] * tip[0, 0, lane] + rotation[0, 1, lane] * tip[0, 1, lane]
               + rotation[0, 2, lane] * tip[0, 2, lane])
        d01 = (rotation[0, 0, lane] * tip[1, 0, lane] + rotation[0, 1, lane] * tip[1, 1, lane]
               + rotation[0, 2, lane] * tip[1, 2, lane])
        d02 = (rotation[0, 0, lane] * tip[2, 0, lane] + rotation[0, 1, lane] * tip[2, 1, lane]
               + rotation[0, 2, lane] * tip[2, 2, lane])
        d10 = (rotation[1, 0, lane] * tip[0, 0, lane] + rotation[1, 1, lane] * tip[0, 1, lane]
               + rotation[1, 2, lane] * tip[0, 2, lane])
        d11 = (rotation[1, 0, lane] * tip[1, 0, lane] + rotation[1, 1, lane] * tip[1, 1, lane]
               + rotation[1, 2, lane] * tip[1, 2, lane])
        d12 = (rotation[1, 0, lane] * tip[2, 0, lane] + rotation[1, 1, lane] * tip[2, 1, lane]
               + rotation[1, 2, lane] * tip[2, 2, lane])
        d20 = (rotation[2, 0, lane] * tip[0, 0, lane] + rotation[2, 1, lane] * tip[0, 1, lane]
               + rotation[2, 2, lane] * tip[0, 2, lane])
        d21 = (rotation[2, 0, lane] * tip[1, 0, lane] + rotation[2, 1, lane] * tip[1, 1, lane]
               + rotation[2, 2, lane] * tip[1, 2, lane])
        d22 = (rotation[2, 0, lane] * tip[2, 0, lane] + rotation[2, 1, lane] * tip[2, 1, lane]
               + rotation[2, 2, lane] * tip[2, 2, lane])
        angle, x, y, z = rotation_vector(d00, d01, d02, d10, d11, d12, d20, d21, d22)
        residual[3, lane] = x * weight
        residual[4, lane] = y * weight
        residual[5, lane] = z * weight
        errors[0, lane] = 0.5 * (squared + (weight * angle) ** 2)
        errors[2, lane] = angle


@njit(cache=True, nogil=True, error_model='numpy', **kernel_cache.UNCOUNTED)
def damped_steps(jacobian_rows, residual, damping_squared, gram, factor, solution, total,
                 refused, delta):
    """
    Write every lane's delta = J^T (J J^T + lambda^2 I)^-1 r (``_damped_step``'s Cholesky).

    ``refused[lane]`` says where Cholesky found the Gram matrix not positive definite:
    that lane's step is the single-goal one's (its SVD).
    """
    rows, length = jacobian_rows.shape[0], jacobian_rows.shape[1]
    for i in range(rows):
        for j in range(i + 1):
            for lane in range(LANES):
                gram[i, j, lane] = 0.0
            for k in range(length):
                for lane in range(LANES):
                    gram[i, j, lane] += jacobian_rows[i, k, lane] * jacobian_rows[j, k, lane]
        for lane in range(LANES):
            gram[i, i, lane] += damping_squared[lane]
    for lane in range(LANES):
        refused[lane] = False
    for row in range(rows):
        for column in range(row + 1):
            for lane in range(LANES):
                total[lane] = gram[row, column, lane]
            for k in range(column):
                for lane in range(LANES):
                    total[lane] -= factor[row, k, lane] * factor[column, k, lane]
            if row == column:
                for lane in range(LANES):
                    refused[lane] |= not total[lane] > 1e-300
                    factor[row, row, lane] = math.sqrt(total[lane])
            else:
                for lane in range(LANES):
                    factor[row, column, lane] = total[lane] / factor[column, column, lane]
    for row in range(rows):
        for lane in range(LANES):
            total[lane] = residual[row, lane]
        for k in range(row):
            for lane in range(LANES):
                total[lane] -= factor[row, k, lane] * solution[k, lane]
        for lane in range(LANES):
            solution[row, lane] = total[lane] / factor[row, row, lane]
    for row in range(rows - 1, -1, -1):
        for lane in range(LANES):
            total[lane] = solution[row, lane]
        for k in range(row + 1, rows):
            for lane in range(LANES):
                total[lane] -= factor[k, row, lane] * solution[k, lane]
        for lane in range(LANES):
            solution[row, lane] = total[lane] / factor[row, row, lane]
    for k in range(length):
        for lane in range(LANES):
            delta[k, lane] = 0.0
        for i in range(rows):
            for lane in range(LANES):
                delta[k, lane] += jacobian_rows[i, k, lane] * solution[i, lane]
