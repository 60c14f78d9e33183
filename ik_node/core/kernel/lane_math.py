"""
The lanes' arithmetic: ``evaluate`` and lm's damped step over ``LANES`` goals at once.

Structure of arrays, the lane last: each loop runs over the lanes with unit stride,
the arithmetic of ``frames``, ``newton.evaluate`` and ``steps`` operation for operation,
so that a lane's numbers are a single solve's bit for bit. Each value of the eight
lanes is a tuple (``simd``), which LLVM makes vector instructions; only the log map and
the errors' square roots go lane by lane. Calls ``frames`` (cos_sin and the log
map's scalar arithmetic), ``simd`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import PLANAR, POSE
from ik_node.core.kernel.frames import cos_sin, REDUCED, reduced_cos_sin, rotation_vector
from ik_node.core.kernel.simd import (broadcast, difference_of_products, dot, LANES,
                                      load_lanes, load_row, load_vector, minus, minus_product,
                                      plus, plus_product, quotient, scaled, square_root,
                                      store_lanes, store_row, weighted_sum, ZEROS)
from numba import njit

kernel_cache.register()


@njit(cache=True, nogil=True, error_model='numpy', **kernel_cache.UNCOUNTED)
def evaluate_lanes(origins, axes, prismatic, tool, q, target, rotation, kind, weight, goal,
                   turn, local, frames, tip, jacobian_rows, residual, errors):
    """
    ``evaluate`` of every lane: J, g - e, and (cost, position and orientation error).

    ``local_transform``, ``compose``, ``jacobian`` and ``log_map`` written out over the
    lanes. Compiled without reference counts (``kernel_cache.UNCOUNTED``): a joint's
    frames named as a view, or an array handed to an inline helper, cost no atomic count.

    :param goal: (L,) each lane's goal, -1 for an idle lane (no log map)
    :param turn: (9, L) scratch: cos and sin where a lane is far out, then each
        lane's Rodrigues rotation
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
                    store_lanes(local, row, column, broadcast(origins[j, row, column]))
                store_lanes(local, row, 3, plus(broadcast(origins[j, row, 3]),
                                                scaled(load_row(q, j), along)))
        else:
            # Rodrigues: R = cos q I + sin q [a]x + (1 - cos q) a a^T.
            x, y, z = axes[j, 0], axes[j, 1], axes[j, 2]
            cosine, sine = _cos_sin_lanes(q, j, turn)
            versine = minus(broadcast(1.0), cosine)
            versine_x, versine_y = scaled(versine, x), scaled(versine, y)
            xy, xz, yz = scaled(versine_x, y), scaled(versine_x, z), scaled(versine_y, z)
            store_row(turn, 0, plus(cosine, scaled(versine_x, x)))
            store_row(turn, 1, minus(xy, scaled(sine, z)))
            store_row(turn, 2, plus(xz, scaled(sine, y)))
            store_row(turn, 3, plus(xy, scaled(sine, z)))
            store_row(turn, 4, plus(cosine, scaled(versine_y, y)))
            store_row(turn, 5, minus(yz, scaled(sine, x)))
            store_row(turn, 6, minus(xz, scaled(sine, y)))
            store_row(turn, 7, plus(yz, scaled(sine, x)))
            store_row(turn, 8, plus(cosine, scaled(scaled(versine, z), z)))
            for row in range(3):
                o0, o1, o2 = origins[j, row, 0], origins[j, row, 1], origins[j, row, 2]
                for column in range(3):
                    store_lanes(local, row, column,
                                weighted_sum(load_row(turn, column), o0,
                                             load_row(turn, 3 + column), o1,
                                             load_row(turn, 6 + column), o2))
                store_lanes(local, row, 3, broadcast(origins[j, row, 3]))
        if j == 0:
            for row in range(3):
                for column in range(4):
                    store_lanes(frames[0], row, column, load_lanes(local, row, column))
            continue
        parent = frames[j - 1]
        for row in range(3):
            for column in range(4):
                composed = dot(load_lanes(parent, row, 0), load_lanes(local, 0, column),
                               load_lanes(parent, row, 1), load_lanes(local, 1, column),
                               load_lanes(parent, row, 2), load_lanes(local, 2, column))
                if column == 3:
                    composed = plus(composed, load_lanes(parent, row, 3))
                store_lanes(frames[j], row, column, composed)
    last = frames[dof - 1]
    for row in range(3):
        for column in range(4):
            at = weighted_sum(load_lanes(last, row, 0), tool[0, column],
                              load_lanes(last, row, 1), tool[1, column],
                              load_lanes(last, row, 2), tool[2, column])
            if column == 3:
                at = plus(at, load_lanes(last, row, 3))
            store_lanes(tip, row, column, at)
    for index in range(dof):
        a0, a1, a2 = axes[index, 0], axes[index, 1], axes[index, 2]
        frame = frames[index]
        zx = weighted_sum(load_lanes(frame, 0, 0), a0, load_lanes(frame, 0, 1), a1,
                          load_lanes(frame, 0, 2), a2)
        zy = weighted_sum(load_lanes(frame, 1, 0), a0, load_lanes(frame, 1, 1), a1,
                          load_lanes(frame, 1, 2), a2)
        zz = weighted_sum(load_lanes(frame, 2, 0), a0, load_lanes(frame, 2, 1), a1,
                          load_lanes(frame, 2, 2), a2)
        if prismatic[index]:
            lx, ly, lz = zx, zy, zz
            wx, wy, wz = ZEROS, ZEROS, ZEROS
        else:
            dx = minus(load_lanes(tip, 0, 3), load_lanes(frame, 0, 3))
            dy = minus(load_lanes(tip, 1, 3), load_lanes(frame, 1, 3))
            dz = minus(load_lanes(tip, 2, 3), load_lanes(frame, 2, 3))
            lx, ly = difference_of_products(zy, dz, zz, dy), difference_of_products(zz, dx, zx, dz)
            lz = difference_of_products(zx, dy, zy, dx)
            wx, wy, wz = zx, zy, zz
        store_lanes(jacobian_rows, 0, index, lx)
        store_lanes(jacobian_rows, 1, index, ly)
        if kind != PLANAR:
            store_lanes(jacobian_rows, 2, index, lz)
        if kind == POSE:
            store_lanes(jacobian_rows, 3, index, scaled(wx, weight))
            store_lanes(jacobian_rows, 4, index, scaled(wy, weight))
            store_lanes(jacobian_rows, 5, index, scaled(wz, weight))
    squares = ZEROS
    for row in range(2 if kind == PLANAR else 3):
        difference = minus(load_row(target, row), load_lanes(tip, row, 3))
        store_row(residual, row, difference)
        squares = plus_product(squares, difference, difference)
    store_row(errors, 1, squares)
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


@njit(cache=True, nogil=True, inline='always')
def _cos_sin_lanes(q, j, turn):
    """
    Return (cos, sin) of every lane's joint j, as ``cos_sin`` gives them, as tuples.

    The branch-free reduction for all lanes; where a lane is beyond its range (a joint
    turned a million radians), ``cos_sin`` of each lane, through ``turn``'s first rows.
    """
    a, b = reduced_cos_sin(q[j, 0]), reduced_cos_sin(q[j, 1])
    c, d = reduced_cos_sin(q[j, 2]), reduced_cos_sin(q[j, 3])
    e, f = reduced_cos_sin(q[j, 4]), reduced_cos_sin(q[j, 5])
    g, h = reduced_cos_sin(q[j, 6]), reduced_cos_sin(q[j, 7])
    cosine = (a[0], b[0], c[0], d[0], e[0], f[0], g[0], h[0])
    sine = (a[1], b[1], c[1], d[1], e[1], f[1], g[1], h[1])
    far = False
    for lane in range(LANES):
        far = far or not abs(q[j, lane]) < REDUCED
    if not far:
        return cosine, sine
    for lane in range(LANES):
        turn[0, lane], turn[1, lane] = cos_sin(q[j, lane])
    return load_row(turn, 0), load_row(turn, 1)


@njit(cache=True, nogil=True, error_model='numpy', **kernel_cache.UNCOUNTED)
def damped_steps(jacobian_rows, residual, damping_squared, gram, factor, solution, refused,
                 delta):
    """
    Write every lane's delta = J^T (J J^T + lambda^2 I)^-1 r (``_damped_step``'s Cholesky).

    Each value of the eight lanes is a tuple (``simd``): vector instructions.
    ``refused[lane]`` says where Cholesky found the Gram matrix not positive definite:
    that lane's step is the single-goal one's (its SVD).
    """
    rows, length = jacobian_rows.shape[0], jacobian_rows.shape[1]
    for i in range(rows):
        for j in range(i + 1):
            total = ZEROS
            for k in range(length):
                total = plus_product(total, load_lanes(jacobian_rows, i, k),
                                     load_lanes(jacobian_rows, j, k))
            if i == j:
                total = plus(total, load_vector(damping_squared))
            store_lanes(gram, i, j, total)
    for lane in range(LANES):
        refused[lane] = False
    for row in range(rows):
        for column in range(row + 1):
            total = load_lanes(gram, row, column)
            for k in range(column):
                total = minus_product(total, load_lanes(factor, row, k),
                                      load_lanes(factor, column, k))
            if row == column:
                for lane in range(LANES):
                    refused[lane] |= not total[lane] > 1e-300
                store_lanes(factor, row, row, square_root(total))
            else:
                store_lanes(factor, row, column,
                            quotient(total, load_lanes(factor, column, column)))
    for row in range(rows):
        total = load_row(residual, row)
        for k in range(row):
            total = minus_product(total, load_lanes(factor, row, k), load_row(solution, k))
        store_row(solution, row, quotient(total, load_lanes(factor, row, row)))
    for row in range(rows - 1, -1, -1):
        total = load_row(solution, row)
        for k in range(row + 1, rows):
            total = minus_product(total, load_lanes(factor, k, row), load_row(solution, k))
        store_row(solution, row, quotient(total, load_lanes(factor, row, row)))
    for k in range(length):
        total = ZEROS
        for i in range(rows):
            total = plus_product(total, load_lanes(jacobian_rows, i, k), load_row(solution, i))
        store_row(delta, k, total)
