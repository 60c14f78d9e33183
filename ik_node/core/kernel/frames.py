"""
Forward kinematics, the Jacobian and the log map (the lecture's eq. 2-4 and 17-25).

``forward_kinematics`` builds the prefix products T_1 ... T_i (eq. 2-4) and
``jacobian`` reads each column from them (eq. 17-25, O(n)); ``log_map`` is the rotation
error of a pose goal. Calls ``codes`` only.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import PLANAR, POSE
from numba import njit
import numpy as np

kernel_cache.register()


# fdlibm's pi / 2 in parts (Cody-Waite reduction) and the minimax polynomials of its
# __kernel_sin and __kernel_cos on [-pi/4, pi/4] (errors below an ulp).
_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1, _PIO2_1T = 1.57079632673412561417e+00, 6.07710050650619224932e-11
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
#: Beyond this angle [rad] the two-part reduction loses digits: libm's cos and sin.
REDUCED = 1e6


@njit(cache=True, nogil=True, inline='always')
def cos_sin(x):
    """
    Return (cos x, sin x), within an ulp of libm's, without a call and without a branch.

    Every joint's motion needs both at every iteration; libm's sincos was 18 % of a
    Panda batch's time, this takes about a third of its time. The single solve and the
    lanes share it, so that their answers stay equal bit for bit.
    """
    if not abs(x) < REDUCED:
        return math.cos(x), math.sin(x)
    return reduced_cos_sin(x)


@njit(cache=True, nogil=True, inline='always')
def reduced_cos_sin(x):
    """Return ``cos_sin(x)`` for abs(x) < ``REDUCED``: branch-free, so eight make vectors."""
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_1) - k * _PIO2_1T
    z = r * r
    s = r + z * r * (_SIN[0] + z * (_SIN[1] + z * (_SIN[2] + z * (_SIN[3] + z * (
        _SIN[4] + z * _SIN[5])))))
    p = z * (_COS[0] + z * (_COS[1] + z * (_COS[2] + z * (_COS[3] + z * (
        _COS[4] + z * _COS[5])))))
    half = 0.5 * z
    w = 1.0 - half
    c = w + (((1.0 - w) - half) + z * p)
    # The quadrant n: (cos, sin) is (c, s), (-s, c), (-c, -s) or (s, -c).
    n = np.int64(k)
    odd = (n & 1) != 0
    cosine, sine = (s if odd else c), (c if odd else s)
    return (-cosine if ((n + 1) & 2) != 0 else cosine), (-sine if (n & 2) != 0 else sine)


@njit(cache=True, nogil=True, inline='always')
def local_transform(origin, axis, prismatic, q, out):
    """
    Write T_i = origin @ motion(q): the joint's transform from its parent frame.

    :param origin: (4, 4) fixed transform of the joint at q = 0
    :param axis: (3,) unit axis in the joint frame
    :param prismatic: True for a sliding joint, False for a turning one
    :param q: joint position in [rad] or [m]
    :param out: (4, 4) result
    """
    if prismatic:
        for row in range(4):
            for column in range(4):
                out[row, column] = origin[row, column]
        for row in range(3):
            out[row, 3] += q * (origin[row, 0] * axis[0] + origin[row, 1] * axis[1]
                                + origin[row, 2] * axis[2])
        return
    # Rodrigues: R = cos q I + sin q [a]x + (1 - cos q) a a^T.
    cosine, sine = cos_sin(q)
    versine = 1.0 - cosine
    x, y, z = axis[0], axis[1], axis[2]
    xy, xz, yz = versine * x * y, versine * x * z, versine * y * z
    m00, m01, m02 = cosine + versine * x * x, xy - sine * z, xz + sine * y
    m10, m11, m12 = xy + sine * z, cosine + versine * y * y, yz - sine * x
    m20, m21, m22 = xz - sine * y, yz + sine * x, cosine + versine * z * z
    for row in range(3):
        o0, o1, o2 = origin[row, 0], origin[row, 1], origin[row, 2]
        out[row, 0] = o0 * m00 + o1 * m10 + o2 * m20
        out[row, 1] = o0 * m01 + o1 * m11 + o2 * m21
        out[row, 2] = o0 * m02 + o1 * m12 + o2 * m22
        out[row, 3] = origin[row, 3]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True, nogil=True, inline='always')
def compose(left, right, out):
    """Write the product of two homogeneous transforms (last rows 0 0 0 1) into ``out``."""
    for row in range(3):
        a0, a1, a2, a3 = left[row, 0], left[row, 1], left[row, 2], left[row, 3]
        for column in range(4):
            out[row, column] = (a0 * right[0, column] + a1 * right[1, column]
                                + a2 * right[2, column])
        out[row, 3] += a3
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True, nogil=True, inline='always')
def forward_kinematics(origins, axes, prismatic, tool, q, frames, tip, local):
    """
    Write the prefix products A_{i+1} = T_1 ... T_i and the tool frame (eq. 2-4).

    :param origins: (n, 4, 4) joint origins
    :param axes: (n, 3) unit joint axes
    :param prismatic: (n,) True for sliding joints
    :param tool: (4, 4) transform from the last joint frame to the tool
    :param q: (n,) joint positions in [rad] or [m]
    :param frames: (n, 4, 4) result: joint i's frame in the base frame, after its motion
    :param tip: (4, 4) result: the tool frame in the base frame
    :param local: (4, 4) scratch
    """
    local_transform(origins[0], axes[0], prismatic[0], q[0], frames[0])
    for index in range(1, len(q)):
        local_transform(origins[index], axes[index], prismatic[index], q[index], local)
        compose(frames[index - 1], local, frames[index])
    compose(frames[len(q) - 1], tool, tip)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def placed_frames(origins, axes, prismatic, tool, q, frames, tip, local):
    """
    ``forward_kinematics`` as a function of its own, for every caller off the hot loop.

    Inlined, forward kinematics costs each caller 1-2 s of compile: only the Newton
    iteration (``evaluate``) inlines it; the rest call this one copy.
    """
    forward_kinematics(origins, axes, prismatic, tool, q, frames, tip, local)


@njit(cache=True, nogil=True, inline='always')
def jacobian(axes, prismatic, frames, tip, kind, angular_weight, out):
    """
    Write the Jacobian's rows for a goal of ``kind``, one column per joint, in O(n).

    Column i of the lecture's A_i (dT_i/dtheta_i) B_i e is z_i x (e - o_i) for a turning
    joint and z_i for a sliding one, with z_i = R_i a_i and o_i read off the prefix
    product A_{i+1} (``frames[i]``); the angular rows are z_i, or 0 for a slide.

    :param axes: (n, 3) unit joint axes
    :param prismatic: (n,) True for sliding joints
    :param frames: (n, 4, 4) joint frames from ``forward_kinematics``
    :param tip: (4, 4) tool frame
    :param kind: PLANAR (rows x, y), POSITION (x, y, z) or POSE (x, y, z, rx, ry, rz)
    :param angular_weight: factor on the angular rows, in [m/rad]
    :param out: (2, n), (3, n) or (6, n) result
    """
    for index in range(len(axes)):
        frame = frames[index]
        a0, a1, a2 = axes[index, 0], axes[index, 1], axes[index, 2]
        zx = frame[0, 0] * a0 + frame[0, 1] * a1 + frame[0, 2] * a2
        zy = frame[1, 0] * a0 + frame[1, 1] * a1 + frame[1, 2] * a2
        zz = frame[2, 0] * a0 + frame[2, 1] * a1 + frame[2, 2] * a2
        if prismatic[index]:
            lx, ly, lz = zx, zy, zz
            wx, wy, wz = 0.0, 0.0, 0.0
        else:
            dx, dy, dz = tip[0, 3] - frame[0, 3], tip[1, 3] - frame[1, 3], tip[2, 3] - frame[2, 3]
            lx, ly, lz = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
            wx, wy, wz = zx, zy, zz
        out[0, index] = lx
        out[1, index] = ly
        if kind != PLANAR:
            out[2, index] = lz
        if kind == POSE:
            out[3, index] = angular_weight * wx
            out[4, index] = angular_weight * wy
            out[5, index] = angular_weight * wz


@njit(cache=True, nogil=True, inline='always')
def _row_dot(left, row, right, other):
    return (left[row, 0] * right[other, 0] + left[row, 1] * right[other, 1]
            + left[row, 2] * right[other, 2])


@njit(cache=True, nogil=True, inline='always')
def log_map(goal, tip, out):
    """
    Write log(G R^T), the rotation vector from the tool's rotation R to the goal's G.

    Its direction is the axis, its norm the angle in [0, pi]. At 180 degrees, where the
    skew part vanishes, the axis is read from G R^T + I = 2 a a^T instead.

    :param goal: (3, 3) goal rotation
    :param tip: (4, 4) tool frame (its rotation block is used)
    :param out: (3,) result in [rad]
    :return: the angle in [rad]
    """
    # delta = G R^T, written out: nine dot products of rows.
    d00, d01, d02, d10, d11, d12, d20, d21, d22 = (
        _row_dot(goal, 0, tip, 0), _row_dot(goal, 0, tip, 1), _row_dot(goal, 0, tip, 2),
        _row_dot(goal, 1, tip, 0), _row_dot(goal, 1, tip, 1), _row_dot(goal, 1, tip, 2),
        _row_dot(goal, 2, tip, 0), _row_dot(goal, 2, tip, 1), _row_dot(goal, 2, tip, 2))
    angle, x, y, z = rotation_vector(d00, d01, d02, d10, d11, d12, d20, d21, d22)
    out[0], out[1], out[2] = x, y, z
    return angle


@njit(cache=True, nogil=True, inline='always')
def rotation_vector(d00, d01, d02, d10, d11, d12, d20, d21, d22):
    """
    Return (angle, x, y, z): the rotation vector of delta = G R^T, from its nine entries.

    ``log_map``'s arithmetic on scalars, so that the lanes (``lane_math``), which hold
    their rotations lane last, compute it as a single solve does, bit for bit.
    """
    sx = 0.5 * (d21 - d12)
    sy = 0.5 * (d02 - d20)
    sz = 0.5 * (d10 - d01)
    sine = math.sqrt(sx * sx + sy * sy + sz * sz)
    cosine = 0.5 * (d00 + d11 + d22 - 1.0)
    angle = math.atan2(sine, cosine)
    if sine < 1e-6 and cosine < 0.0:
        # The largest column of delta + I = 2 a a^T is the axis (up to sign).
        c0 = (d00 + 1.0, d10, d20)
        c1 = (d01, d11 + 1.0, d21)
        c2 = (d02, d12, d22 + 1.0)
        n0 = c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2]
        n1 = c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2]
        n2 = c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2]
        column, norm = (c0, n0) if n0 >= n1 and n0 >= n2 else ((c1, n1) if n1 >= n2 else (c2, n2))
        scale = angle / math.sqrt(norm)
        return angle, column[0] * scale, column[1] * scale, column[2] * scale
    scale = angle / max(sine, 1e-300)
    return angle, sx * scale, sy * scale, sz * scale


@njit(cache=True, nogil=True)
def chain_frames(origins, axes, prismatic, tool, positions, frames, tips):
    """Write the joint and tool frames of every row of ``positions`` (count, n)."""
    local = np.empty((4, 4))
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames[row],
                      tips[row], local)


@njit(cache=True, nogil=True)
def chain_kinematics(origins, axes, prismatic, tool, positions, tips, jacobians):
    """Write the tool frame and the (6, n) geometric Jacobian of every row of ``positions``."""
    frames = np.empty((positions.shape[1], 4, 4))
    local = np.empty((4, 4))
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tips[row],
                      local)
        jacobian(axes, prismatic, frames, tips[row], POSE, 1.0, jacobians[row])
