"""
The compiled arithmetic of ik_node: forward kinematics, the Jacobian, the Newton steps.

Every function here is plain loops over small arrays, compiled by numba in nopython
mode, so that one goal's whole solve -- every iteration, restart and time check -- runs
without touching the interpreter. ``solver.py`` validates input and builds the arrays;
these functions trust them. No Python objects, strings or exceptions live here: a solve
reports a status code, which the Python layer turns into a reason.

The lecture's notation (Erleben 2009) survives in the names: ``forward_kinematics``
builds the prefix products T_1 ... T_i (eq. 2-4) and ``jacobian`` reads each column
from them (eq. 17-25, O(n)); ``solve_goal`` is Newton's method
``theta <- theta + J^-1 (g - e)`` with a choice of what J^-1 means.

With ``NUMBA_DISABLE_JIT=1`` the same source runs as plain Python (slowly), for
debugging; only the clock then comes from ``time.monotonic``. The compiled cache is
keyed by a digest of this file and of what it imports (``kernel_cache``).
"""

import ctypes
import math
import time

from ik_node.core import kernel_cache
from ik_node.core.limits import MAX_GOAL_MAGNITUDE
from numba import config, njit
import numpy as np

kernel_cache.register()

__all__ = ['chain_frames', 'chain_kinematics', 'check_goal', 'cholesky_solve', 'COLLISION',
           'collision_contact', 'collision_scratch', 'configuration_contacts', 'CONTACT',
           'CONVERGED', 'first_invalid_goal', 'FIRST', 'forward_kinematics', 'GOAL_KINDS',
           'INTEGER_SETTINGS', 'ITERATION_LIMIT', 'jacobian', 'JUMP', 'log_map',
           'manipulability', 'monotonic_seconds', 'nearest_copy', 'newton_step', 'NOT_STARTED',
           'pair_contacts', 'placed_spheres', 'preference', 'preference_values', 'project',
           'quaternion_rotation', 'REAL_SETTINGS', 'release_blocked', 'restart_configuration',
           'singular_value_decomposition', 'solve_all_goal', 'solve_goal', 'solve_goals',
           'solve_path_points', 'STALLED', 'time_path', 'TIME_BUDGET']

# How a solve ended; the INVALID_* codes refuse a goal before any iteration.
CONVERGED, ITERATION_LIMIT, STALLED, TIME_BUDGET = 0, 1, 2, 3
INVALID_POSITION, INVALID_ORIENTATION, ZERO_QUATERNION, INVALID_SEED = 4, 5, 6, 7
# A batch goal left alone because the batch's start-by time had passed.
NOT_STARTED = 8
# A path point met only by answers that jump beyond the threshold.
JUMP = 9
# Every answer met collided (with the robot itself or the world), and no free one was met.
COLLISION = 10
# With ``stop_at_contact`` set: the first answer met touches by the spheres, and is in
# ``out`` for the exact check to decide (``restarts`` says which restart met it).
CONTACT = 11
# What a goal constrains: x, y (planar chains); x, y, z; or x, y, z and the orientation.
PLANAR, POSITION, POSE = 0, 1, 2
GOAL_KINDS = {'planar': PLANAR, 'position': POSITION, 'pose': POSE}
_GOAL_ROWS = (2, 3, 6)
# The methods, in the order of settings.METHODS.
LM, DLS, PINV, SVD, TRANSPOSE = 0, 1, 2, 3, 4
# Which answer a solve returns, in the order of settings.PREFERENCES.
FIRST, NEAREST, CENTERED, MANIPULABILITY = 0, 1, 2, 3

# Layout of the two settings arrays a solve takes.
REAL_SETTINGS = ('position_tolerance', 'orientation_tolerance', 'orientation_weight',
                 'damping', 'singular_value_cutoff', 'max_joint_step', 'timeout')
INTEGER_SETTINGS = ('method', 'max_iterations', 'max_restarts', 'random_seed', 'prefer',
                    'first_restart', 'stop_at_contact')

# An attempt has stalled once its cost has not fallen by this fraction for this many
# iterations: the Newton step then circles a local minimum or presses against a limit.
# 3 iterations without 1 % progress gives up early with no solve lost in the benchmark;
# the transpose method is gradient descent, whose slow, steady progress needs a longer
# and more lenient look.
_STALL_ITERATIONS = 3
_PROGRESS_FRACTION = 1e-2
_STALL_ITERATIONS_TRANSPOSE = 64
_PROGRESS_FRACTION_TRANSPOSE = 1e-3
# lm's damping is _ERROR_DAMPING * E + damping^2 (Sugihara 2011 uses E + w): a tenth of
# E damps less far from the goal, which saves about a fifth of the iterations.
_ERROR_DAMPING = 0.1
# The SVD's resolution: Jacobi sweeps end when every pair of columns is orthogonal to
# this relative precision (a bound near machine epsilon is often never met, and costs
# sweeps), so singular values below it, relative to the largest, are rounding noise and
# count as 0 for every method.
_SVD_RESOLUTION = 1e-13
_JACOBI_SWEEPS = 30
_TWO_PI = 2.0 * math.pi
# ``nearest``: restarts after a failed first attempt start within this distance of the
# seed on every joint, doubled every restart until the whole range is covered, so
# the near branches are tried before the far ones. After the first answer of a restart,
# this many more restarts look for a nearer one, within the answer's own distance.
_NEIGHBOURHOOD = 0.25
_NEAREST_CHECKS = 2
# ``centered`` and ``manipulability`` compare this many answers (the first attempt's and
# those of restarts).
_CANDIDATES = 4
# ``solve_all_goal`` ends once this many attempts in a row found no new answer.
_ALL_PATIENCE = 256
# On a redundant chain each answer is then moved along its self-motion towards the
# preference (``_polish``): at most this many rounds of a null-space step and Newton
# iterations back onto the goal. The step of ``nearest`` and ``centered`` descends the
# p-norm of the (scaled) change, p = _POLISH_EXPONENT, a smooth stand-in for its largest
# joint; that of ``manipulability`` climbs log(manipulability), at most
# _MANIPULABILITY_STEP on any joint. On the Panda's offset goals 2 rounds met 96.4 % at
# 25 us, 4 rounds 96.6 % at 31 us, 1 round 92 % at 21 us (first: 16 us).
_POLISH_ROUNDS = 2
_POLISH_HALVINGS = 1
_POLISH_ITERATIONS = 10
_POLISH_EXPONENT = 64
_MANIPULABILITY_STEP = 0.2
_GOLDEN = 0.5 * (math.sqrt(5.0) - 1.0)

# --- the clock --------------------------------------------------------------------------
# nopython mode has no time.perf_counter. CLOCK_MONOTONIC from libc's clock_gettime is
# called by name, so the call survives numba's on-disk cache (a ctypes pointer would be
# an address, stale in the next process).

if config.DISABLE_JIT:
    def monotonic_seconds():
        """Return CLOCK_MONOTONIC in [s]."""
        return time.monotonic()
else:
    from llvmlite import binding as _llvm, ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    _llvm.add_symbol('clock_gettime',
                     ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value)
    _CLOCK_MONOTONIC = 1  # Linux

    @_intrinsic
    def _monotonic_nanoseconds(typing_context):
        def codegen(context, builder, signature, arguments):
            int64, int32 = _ir.IntType(64), _ir.IntType(32)
            timespec = _ir.LiteralStructType([int64, int64])
            function = _cgutils.get_or_insert_function(
                builder.module, _ir.FunctionType(int32, [int32, timespec.as_pointer()]),
                'clock_gettime')
            spec = _cgutils.alloca_once(builder, timespec)
            builder.call(function, [_ir.Constant(int32, _CLOCK_MONOTONIC), spec])
            seconds = builder.load(_cgutils.gep_inbounds(builder, spec, 0, 0))
            nanoseconds = builder.load(_cgutils.gep_inbounds(builder, spec, 0, 1))
            return builder.add(builder.mul(seconds, _ir.Constant(int64, 1_000_000_000)),
                               nanoseconds)
        return _types.int64(), codegen

    @njit(cache=True, nogil=True)
    def monotonic_seconds():
        """Return CLOCK_MONOTONIC in [s]."""
        return _monotonic_nanoseconds() * 1e-9


# --- kinematics -------------------------------------------------------------------------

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
    cosine, sine = math.cos(q), math.sin(q)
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


@njit(cache=True, nogil=True)
def placed_frames(origins, axes, prismatic, tool, q, frames, tip, local):
    """
    ``forward_kinematics`` as a function of its own, for every caller off the hot loop.

    Inlined, forward kinematics costs each caller 1-2 s of compile: only the Newton
    iteration (``_evaluate``) inlines it; the rest call this one copy.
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
        out[0], out[1], out[2] = column[0] * scale, column[1] * scale, column[2] * scale
        return angle
    scale = angle / max(sine, 1e-300)
    out[0], out[1], out[2] = sx * scale, sy * scale, sz * scale
    return angle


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


# --- collision ----------------------------------------------------------------------------
# Packed, a model is three arrays and a world one, so that a call's dispatch unboxes four
# arrays rather than thirteen: spheres (S, 4) (centre in its carrying frame, radius),
# boxes (L + G, 4) (the links' bounding spheres, then the groups'), and one int64 index
# [L, G, P, first sphere of each link (L + 1), carrying frame of each link (L), the pairs
# (2 P), first group of each link (L + 1), first sphere of each group (G + 1)]; a world
# is (O, 5, 4): rows 0-2 the obstacle's rotation and centre, row 3 (kind, half sizes),
# row 4 (bounding radius, 0, 0, 0). ``_views`` and ``_world_views`` unpack them into the
# tuples below.
# A model is (centres (S, 3) in their carrying frame, radii (S,), each link's first
# sphere (L + 1,), each link's carrying frame (L,) (a joint index, or -1: the base),
# each link's bounding sphere (L, 4) in that frame, link pairs (P, 2), each link's
# first group (L + 1,), the groups' bounding spheres (G, 4), each group's first sphere
# (G + 1,)): links, then groups of a few neighbouring spheres, then spheres, each level
# tested only where the one above it touches. A world is
# (kinds (O,): 0 box, 1 sphere, 2 cylinder; frames (O, 3, 4): rotation and centre;
# half sizes (O, 3): box half extents, sphere radius, cylinder radius and half height;
# bounding radii (O,)). See collision.py.

@njit(cache=True, nogil=True)
def _views(collision):
    """Return the unpacked model: (centres, radii, link starts, frames, bounds, pairs, ...)."""
    spheres, boxes, index = collision
    links, groups, pairs = index[0], index[1], index[2]
    offset = 3
    start = index[offset:offset + links + 1]
    offset += links + 1
    link_frames = index[offset:offset + links]
    offset += links
    pair_links = index[offset:offset + 2 * pairs]
    offset += 2 * pairs
    group_start = index[offset:offset + links + 1]
    offset += links + 1
    group_spheres = index[offset:offset + groups + 1]
    return (spheres[:, :3], spheres[:, 3], start, link_frames, boxes[:links], pair_links,
            group_start, boxes[links:], group_spheres)


@njit(cache=True, nogil=True)
def _world_views(world):
    """Return the unpacked world: (kinds, frames (O, 3, 4), half sizes, bounding radii)."""
    return world[:, 3, 0], world[:, :3, :], world[:, 3, 1:], world[:, 4, 0]


@njit(cache=True, nogil=True, inline='always')
def _place(frames, frame, point, out):
    """Write ``point`` of the carrying ``frame`` (a joint index, -1: the base) in the base."""
    if frame < 0:
        out[0], out[1], out[2] = point[0], point[1], point[2]
        return
    f = frames[frame]
    for row in range(3):
        out[row] = f[row, 0] * point[0] + f[row, 1] * point[1] + f[row, 2] * point[2] + \
            f[row, 3]


@njit(cache=True, nogil=True)
def collision_scratch(collision):
    """Return the working arrays of ``collision_contact`` for a model."""
    spheres, links, groups = len(collision[1]), len(collision[3]), len(collision[7])
    # Two allocations, not five: a solve allocates this once.
    points = np.empty((spheres + links + groups, 3))
    flags = np.zeros(links + groups, np.bool_)
    return (points[:spheres], points[spheres:spheres + links], flags[:links],
            points[spheres + links:], flags[links:])


@njit(cache=True, nogil=True, inline='always')
def _ensure_placed(collision, frames, link, scratch):
    """Place a link's group bounds in the base frame, once per configuration."""
    ready, placed_groups, group_ready = scratch[2], scratch[3], scratch[4]
    if ready[link]:
        return
    link_frames, group_start, groups = collision[3], collision[6], collision[7]
    for group in range(group_start[link], group_start[link + 1]):
        _place(frames, link_frames[link], groups[group], placed_groups[group])
        group_ready[group] = False
    ready[link] = True


@njit(cache=True, nogil=True, inline='always')
def _ensure_group_placed(collision, frames, link, group, scratch):
    """Place a group's spheres in the base frame, once per configuration."""
    placed, group_ready = scratch[0], scratch[4]
    if group_ready[group]:
        return
    centers, link_frames, group_spheres = collision[0], collision[3], collision[8]
    for sphere in range(group_spheres[group], group_spheres[group + 1]):
        _place(frames, link_frames[link], centers[sphere], placed[sphere])
    group_ready[group] = True


@njit(cache=True, nogil=True, inline='always')
def _apart(p, q, reach):
    """Tell whether two points are at least ``reach`` apart."""
    dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]
    return dx * dx + dy * dy + dz * dz >= reach * reach


@njit(cache=True, nogil=True, inline='always')
def _obstacle_gap_squared(world, index, point):
    """Return the squared distance from ``point`` to obstacle ``index`` (0 inside it)."""
    kind, frame, half = world[0][index], world[1][index], world[2][index]
    dx, dy, dz = point[0] - frame[0, 3], point[1] - frame[1, 3], point[2] - frame[2, 3]
    if kind == 1:
        return max(math.sqrt(dx * dx + dy * dy + dz * dz) - half[0], 0.0) ** 2
    # The point in the obstacle's frame: R^T (p - c).
    x = frame[0, 0] * dx + frame[1, 0] * dy + frame[2, 0] * dz
    y = frame[0, 1] * dx + frame[1, 1] * dy + frame[2, 1] * dz
    z = frame[0, 2] * dx + frame[1, 2] * dy + frame[2, 2] * dz
    if kind == 0:
        gx = max(abs(x) - half[0], 0.0)
        gy = max(abs(y) - half[1], 0.0)
        gz = max(abs(z) - half[2], 0.0)
        return gx * gx + gy * gy + gz * gz
    radial = max(math.sqrt(x * x + y * y) - half[0], 0.0)
    axial = max(abs(z) - half[1], 0.0)
    return radial * radial + axial * axial


@njit(cache=True, nogil=True)
def _links_touch(collision, frames, a, b, scratch):
    """
    Tell whether any sphere of link a overlaps any sphere of link b.

    A group of a that misses b's bounding sphere misses all of b; a pair of groups that
    miss each other have no sphere pair that meets; only the rest are compared sphere
    by sphere.
    """
    radii, bounds = collision[1], collision[4]
    group_start, groups, group_spheres = collision[6], collision[7], collision[8]
    placed, placed_bounds, placed_groups = scratch[0], scratch[1], scratch[3]
    _ensure_placed(collision, frames, a, scratch)
    placed_b = False
    for ga in range(group_start[a], group_start[a + 1]):
        if _apart(placed_groups[ga], placed_bounds[b], groups[ga, 3] + bounds[b, 3]):
            continue
        if not placed_b:
            _ensure_placed(collision, frames, b, scratch)
            placed_b = True
        for gb in range(group_start[b], group_start[b + 1]):
            if _apart(placed_groups[ga], placed_groups[gb], groups[ga, 3] + groups[gb, 3]):
                continue
            _ensure_group_placed(collision, frames, a, ga, scratch)
            _ensure_group_placed(collision, frames, b, gb, scratch)
            for i in range(group_spheres[ga], group_spheres[ga + 1]):
                if _apart(placed[i], placed_groups[gb], radii[i] + groups[gb, 3]):
                    continue
                for j in range(group_spheres[gb], group_spheres[gb + 1]):
                    if not _apart(placed[i], placed[j], radii[i] + radii[j]):
                        return True
    return False


@njit(cache=True, nogil=True)
def collision_contact(collision, world, frames, scratch, contact):
    """
    Tell whether the robot, with joint frames ``frames``, collides with itself or the world.

    Each link's bounding sphere is placed first; only pairs whose bounding spheres
    overlap go down to groups and spheres (``_links_touch``), so a configuration far
    from any contact costs one distance per pair.

    :param collision: the model's arrays (see above)
    :param world: the world's arrays
    :param frames: (n, 4, 4) joint frames from ``forward_kinematics``
    :param scratch: ``collision_scratch(collision)``
    :param contact: (2,) result on a collision: the two links, or the link and
        -1 - the obstacle's index
    :return: True on a collision
    """
    radii, link_frames, bounds, pairs = collision[1], collision[3], collision[4], collision[5]
    group_start, groups, group_spheres = collision[6], collision[7], collision[8]
    placed, placed_bounds, ready, placed_groups = scratch[0], scratch[1], scratch[2], scratch[3]
    links = len(link_frames)
    for link in range(links):
        _place(frames, link_frames[link], bounds[link], placed_bounds[link])
        ready[link] = False
    for pair in range(len(pairs) // 2):
        a, b = pairs[2 * pair], pairs[2 * pair + 1]
        if _apart(placed_bounds[a], placed_bounds[b], bounds[a, 3] + bounds[b, 3]):
            continue
        if _links_touch(collision, frames, a, b, scratch):
            contact[0], contact[1] = a, b
            return True
    for link in range(links):
        if link_frames[link] < 0:
            continue
        for index in range(len(world[0])):
            if _apart(placed_bounds[link], world[1][index][:, 3],
                      bounds[link, 3] + world[3][index]) or \
                    _obstacle_gap_squared(world, index, placed_bounds[link]) >= \
                    bounds[link, 3] ** 2:
                continue
            _ensure_placed(collision, frames, link, scratch)
            for group in range(group_start[link], group_start[link + 1]):
                if _obstacle_gap_squared(world, index, placed_groups[group]) >= \
                        groups[group, 3] ** 2:
                    continue
                _ensure_group_placed(collision, frames, link, group, scratch)
                for sphere in range(group_spheres[group], group_spheres[group + 1]):
                    if _obstacle_gap_squared(world, index, placed[sphere]) < radii[sphere] ** 2:
                        contact[0], contact[1] = link, -1 - index
                        return True
    return False


@njit(cache=True, nogil=True)
def pair_contacts(chain, packed, positions, touching):
    """Set ``touching[row, p]`` where pair p's spheres touch at row ``row`` of ``positions``."""
    collision = _views(packed)
    origins, axes, prismatic, tool = chain
    dof = positions.shape[1]
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    scratch = collision_scratch(collision)
    placed_bounds, ready = scratch[1], scratch[2]
    link_frames, bounds, pairs = collision[3], collision[4], collision[5]
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tip, local)
        for link in range(len(link_frames)):
            _place(frames, link_frames[link], bounds[link], placed_bounds[link])
            ready[link] = False
        for pair in range(len(pairs) // 2):
            touching[row, pair] = _links_touch(collision, frames, pairs[2 * pair],
                                               pairs[2 * pair + 1], scratch)


@njit(cache=True, nogil=True)
def configuration_contacts(chain, packed, packed_world, positions, contacts):
    """
    Check every row of ``positions``; write (link, link or -1 - obstacle, 1) or (0, 0, 0).

    :param contacts: (count, 3) result; column 2 is 1 where the row collides
    """
    collision, world = _views(packed), _world_views(packed_world)
    origins, axes, prismatic, tool = chain
    dof = positions.shape[1]
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    scratch = collision_scratch(collision)
    contact = np.zeros(2, dtype=np.int64)
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], frames, tip, local)
        hit = collision_contact(collision, world, frames, scratch, contact)
        contacts[row, 0] = contact[0] if hit else 0
        contacts[row, 1] = contact[1] if hit else 0
        contacts[row, 2] = 1 if hit else 0


@njit(cache=True, nogil=True)
def placed_spheres(chain, packed, q, out):
    """Write every sphere of the model at configuration q: (S, 4) centre and radius."""
    collision = _views(packed)
    origins, axes, prismatic, tool = chain
    dof = len(q)
    frames, tip, local = np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4))
    placed_frames(origins, axes, prismatic, tool, q, frames, tip, local)
    centers, radii, start, link_frames = collision[0], collision[1], collision[2], collision[3]
    for link in range(len(link_frames)):
        for sphere in range(start[link], start[link + 1]):
            _place(frames, link_frames[link], centers[sphere], out[sphere])
            out[sphere, 3] = radii[sphere]


# --- factorizations ---------------------------------------------------------------------

@njit(cache=True, nogil=True, inline='always')
def cholesky_solve(matrix, right, factor, out):
    """
    Solve ``matrix @ out = right`` for a symmetric positive definite (m, m) ``matrix``.

    :param matrix: (m, m) symmetric matrix
    :param right: (m,) right-hand side
    :param factor: (m, m) scratch for the lower Cholesky factor
    :param out: (m,) result
    :return: False when ``matrix`` is not numerically positive definite (out undefined)
    """
    size = len(right)
    for row in range(size):
        for column in range(row + 1):
            total = matrix[row, column]
            for k in range(column):
                total -= factor[row, k] * factor[column, k]
            if row == column:
                if not total > 1e-300:
                    return False
                factor[row, row] = math.sqrt(total)
            else:
                factor[row, column] = total / factor[column, column]
    for row in range(size):
        total = right[row]
        for k in range(row):
            total -= factor[row, k] * out[k]
        out[row] = total / factor[row, row]
    for row in range(size - 1, -1, -1):
        total = out[row]
        for k in range(row + 1, size):
            total -= factor[k, row] * out[k]
        out[row] = total / factor[row, row]
    return True


@njit(cache=True, nogil=True)
def singular_value_decomposition(matrix, columns, rotations, singular):
    """
    Factor a short, wide (m, n) ``matrix`` as V diag(s) (W / s)^T by one-sided Jacobi.

    Plane rotations V make the m columns of W = matrix^T V orthogonal (Hestenes 1958);
    then matrix = V W^T, the column norms of W are the singular values and W / s the
    right singular vectors. It works on the n-long columns of J^T, so its cost is
    O(m^2 n) per sweep, and it is accurate for singular matrices too.

    :param matrix: (m, n) matrix, m small (the goal rows)
    :param columns: (n, m) result W
    :param rotations: (m, m) result V, orthogonal: the left singular vectors
    :param singular: (m,) result s: the singular values, unsorted
    """
    rows, length = matrix.shape
    for i in range(length):
        for j in range(rows):
            columns[i, j] = matrix[j, i]
    for i in range(rows):
        for j in range(rows):
            rotations[i, j] = 1.0 if i == j else 0.0
    # A column whose norm is rounding noise beside the largest is a zero singular value:
    # rotating it against the others would never converge.
    negligible = 0.0
    for i in range(length):
        for j in range(rows):
            negligible = max(negligible, columns[i, j] * columns[i, j])
    negligible *= length * _SVD_RESOLUTION * _SVD_RESOLUTION
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for p in range(rows - 1):
            for r in range(p + 1, rows):
                alpha = beta = gamma = 0.0
                for i in range(length):
                    alpha += columns[i, p] * columns[i, p]
                    beta += columns[i, r] * columns[i, r]
                    gamma += columns[i, p] * columns[i, r]
                if alpha <= negligible or beta <= negligible or \
                        abs(gamma) <= _SVD_RESOLUTION * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                tangent = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cosine = 1.0 / math.sqrt(1.0 + tangent * tangent)
                sine = cosine * tangent
                for i in range(length):
                    wp, wr = columns[i, p], columns[i, r]
                    columns[i, p] = cosine * wp - sine * wr
                    columns[i, r] = sine * wp + cosine * wr
                for i in range(rows):
                    vp, vr = rotations[i, p], rotations[i, r]
                    rotations[i, p] = cosine * vp - sine * vr
                    rotations[i, r] = sine * vp + cosine * vr
        if not rotated:
            break
    for j in range(rows):
        total = 0.0
        for i in range(length):
            total += columns[i, j] * columns[i, j]
        singular[j] = math.sqrt(total)


# --- the steps of the five inverses -----------------------------------------------------

@njit(cache=True, nogil=True, inline='always')
def _svd_step(jacobian_rows, residual, cutoff, damping_squared, columns, rotations, singular,
              delta):
    """
    Write delta = W diag(f(s)) V^T r from the SVD, with f(s) = 1/(s^2 + lambda^2).

    Singular values at or below ``cutoff`` (a fraction of the largest), or below the
    SVD's resolution, count as 0: their direction is dropped.
    """
    singular_value_decomposition(jacobian_rows, columns, rotations, singular)
    largest = 0.0
    for j in range(len(singular)):
        largest = max(largest, singular[j])
    floor = max(cutoff, _SVD_RESOLUTION) * largest
    delta[:] = 0.0
    for j in range(len(singular)):
        if not singular[j] > floor:
            continue
        projection = 0.0
        for i in range(len(residual)):
            projection += rotations[i, j] * residual[i]
        factor = projection / (singular[j] * singular[j] + damping_squared)
        for i in range(len(delta)):
            delta[i] += columns[i, j] * factor


@njit(cache=True, nogil=True, inline='always')
def _damped_step(jacobian_rows, residual, damping_squared, scratch, delta):
    """Write delta = J^T (J J^T + lambda^2 I)^-1 r, solved in the small task space."""
    columns, rotations, singular, gram, factor, solution = scratch
    rows, length = jacobian_rows.shape
    for i in range(rows):
        for j in range(i + 1):
            total = 0.0
            for k in range(length):
                total += jacobian_rows[i, k] * jacobian_rows[j, k]
            gram[i, j] = gram[j, i] = total
        gram[i, i] += damping_squared
    if not cholesky_solve(gram, residual, factor, solution):
        # Too close to singular for Cholesky in floating point: the SVD is exact there.
        _svd_step(jacobian_rows, residual, 0.0, damping_squared, columns, rotations, singular,
                  delta)
        return
    for k in range(length):
        total = 0.0
        for i in range(rows):
            total += jacobian_rows[i, k] * solution[i]
        delta[k] = total


@njit(cache=True, nogil=True, inline='always')
def _transpose_step(jacobian_rows, residual, delta):
    """Write Buss' delta = alpha J^T r, alpha = <r, J J^T r> / |J J^T r|^2."""
    rows, length = jacobian_rows.shape
    for k in range(length):
        total = 0.0
        for i in range(rows):
            total += jacobian_rows[i, k] * residual[i]
        delta[k] = total
    numerator = denominator = 0.0
    for i in range(rows):
        image = 0.0
        for k in range(length):
            image += jacobian_rows[i, k] * delta[k]
        numerator += residual[i] * image
        denominator += image * image
    alpha = numerator / denominator if denominator > 0.0 else 0.0
    for k in range(length):
        delta[k] *= alpha


@njit(cache=True, nogil=True)
def newton_step(method, jacobian_rows, residual, cost, damping, cutoff, scratch, delta):
    """
    Write the step delta = J^-1 r of ``method`` (LM, DLS, PINV, SVD or TRANSPOSE).

    :param method: method code
    :param jacobian_rows: (m, n) Jacobian
    :param residual: (m,) g - e
    :param cost: |g - e|^2 / 2, for lm's damping
    :param damping: the damping setting in [m]
    :param cutoff: svd's singular value cutoff, a fraction of the largest
    :param scratch: (columns, rotations, singular, gram, factor, solution) scratch arrays,
        shaped (n, m), (m, m), (m,), (m, m), (m, m), (m,)
    :param delta: (n,) result in [rad] or [m]
    """
    if method == LM:
        # Sugihara (2011): damping that shrinks with the error keeps Newton's quadratic
        # convergence near a solution and stays bounded at singularities.
        _damped_step(jacobian_rows, residual, _ERROR_DAMPING * cost + damping * damping,
                     scratch, delta)
    elif method == DLS:
        _damped_step(jacobian_rows, residual, damping * damping, scratch, delta)
    elif method == PINV:
        # No cutoff of its own: only the SVD's resolution drops singular values.
        _svd_step(jacobian_rows, residual, 0.0, 0.0, scratch[0], scratch[1], scratch[2],
                  delta)
    elif method == SVD:
        _svd_step(jacobian_rows, residual, cutoff, 0.0, scratch[0], scratch[1], scratch[2],
                  delta)
    else:
        _transpose_step(jacobian_rows, residual, delta)


# --- limits and restarts ----------------------------------------------------------------

@njit(cache=True, nogil=True)
def project(q, lower, upper, wrapped, wrap_lower, wrap_upper):
    """
    Bring q within limits: clipped, or turned by 2 pi for full-turn joints.

    A revolute joint whose range spans a full turn reaches every angle within it: past
    a limit it is turned back by 2 pi (the same pose) instead of pinned there.
    """
    for j in range(len(q)):
        value = min(max(q[j], lower[j]), upper[j])
        if wrapped[j] and (value < wrap_lower[j] or value > wrap_upper[j]):
            value = wrap_lower[j] + (value - wrap_lower[j]) % _TWO_PI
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


@njit(cache=True, nogil=True)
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
        if (q[j] <= lower[j] and delta[j] < 0.0) or (q[j] >= upper[j] and delta[j] > 0.0):
            blocked = True
            for i in range(jacobian_rows.shape[0]):
                jacobian_rows[i, j] = 0.0
    return blocked


# --- goals ------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def _within(values, count, magnitude):
    """Tell whether the first ``count`` values are finite and at most ``magnitude``."""
    for index in range(count):
        if not abs(values[index]) <= magnitude:  # False for NaN too
            return False
    return True


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


# --- preferences among answers ----------------------------------------------------------

@njit(cache=True, nogil=True, inline='always')
def _gram(matrix, rows, out):
    """Write the (rows, rows) matrix M M^T of the first ``rows`` rows of ``matrix``."""
    for a in range(rows):
        for b in range(a + 1):
            total = 0.0
            for c in range(matrix.shape[1]):
                total += matrix[a, c] * matrix[b, c]
            out[a, b], out[b, a] = total, total


@njit(cache=True, nogil=True)
def manipulability(axes, prismatic, frames, tip, kind, pulling):
    """
    Return Yoshikawa's manipulability sqrt(det(J J^T)) over a goal's rows, at ``frames``.

    J is the geometric Jacobian, unweighted: the position rows for POSITION and PLANAR
    goals, all six for POSE. Leaves J in ``pulling[0]``, J J^T in ``pulling[1]`` and its
    Cholesky factor in ``pulling[2]`` for ``_manipulability_gradient``.

    :return: the manipulability, 0 at a singularity
    """
    geometric, gram, factor, column, solved = (pulling[0], pulling[1], pulling[2],
                                               pulling[3], pulling[4][0])
    jacobian(axes, prismatic, frames, tip, POSE, 1.0, geometric)
    rows = len(column)
    _gram(geometric, rows, gram)
    column[:] = 0.0
    if not cholesky_solve(gram, column, factor, solved):
        return 0.0
    value = 1.0
    for a in range(rows):
        value *= factor[a, a]
    return value


@njit(cache=True, nogil=True, inline='always')
def _cross_dot(weight, a, b, ak, bk):
    """Return weight . (a[:, ak] x b[:, bk]) over the first three rows of a and b."""
    return (weight[0] * (a[1, ak] * b[2, bk] - a[2, ak] * b[1, bk])
            + weight[1] * (a[2, ak] * b[0, bk] - a[0, ak] * b[2, bk])
            + weight[2] * (a[0, ak] * b[1, bk] - a[1, ak] * b[0, bk]))


@njit(cache=True, nogil=True)
def _manipulability_gradient(axes, prismatic, frames, tip, kind, pulling):
    """
    Write the gradient of log(manipulability) into ``pulling[5]`` (zeros at a singularity).

    d log m / dq_k = trace((J J^T)^-1 (dJ/dq_k) J^T) = sum over a, c of B[a, c] H[a, c, k]
    with B = (J J^T)^-1 J and H the kinematic Hessian, whose columns follow from J alone
    (Haviland and Corke 2020): for k <= c, dJ_c/dq_k = (w_k x v_c, w_k x w_c); for k > c,
    (w_c x v_k, 0), where v and w are a column's linear and angular rows (w = 0 for a
    slide). O(n^2) cross products, no finite differences.
    """
    geometric, gram, factor, column, inverse_rows, gradient = pulling
    gradient[:] = 0.0
    if manipulability(axes, prismatic, frames, tip, kind, pulling) == 0.0:
        return
    rows, dof = len(column), len(axes)
    for c in range(dof):
        for a in range(rows):
            column[a] = geometric[a, c]
        cholesky_solve(gram, column, factor, inverse_rows[c])
    # Row views: linear rows 0-2 and angular rows 3-5 of J; B's rows likewise.
    linear, angular = geometric[:3], geometric[3:]
    weight = np.zeros(3)
    for k in range(dof):
        total = 0.0
        for c in range(dof):
            weight[:] = 0.0
            for a in range(min(rows, 3)):
                weight[a] = inverse_rows[c, a]
            if k <= c:
                total += _cross_dot(weight, angular, linear, k, c)
                if rows == 6:
                    for a in range(3):
                        weight[a] = inverse_rows[c, 3 + a]
                    total += _cross_dot(weight, angular, angular, k, c)
            else:
                total += _cross_dot(weight, angular, linear, c, k)
        gradient[k] = total


@njit(cache=True, nogil=True)
def nearest_copy(q, seed, wrapped, wrap_lower, wrap_upper):
    """Turn each full-turn joint of q by whole turns to its copy nearest the seed, in range."""
    for j in range(len(q)):
        if not wrapped[j]:
            continue
        value = q[j] + _TWO_PI * round((seed[j] - q[j]) / _TWO_PI)
        while value > wrap_upper[j]:
            value -= _TWO_PI
        while value < wrap_lower[j]:
            value += _TWO_PI
        if abs(value - seed[j]) < abs(q[j] - seed[j]):
            q[j] = value


@njit(cache=True, nogil=True)
def preference(prefer, q, seed, lower, upper, axes, prismatic, frames, tip, kind, pulling):
    """
    Return (value, score) of an answer q under a preference; a higher score is preferred.

    The value is what a status reports: ``joint_change``, the largest change of any joint
    from the seed (``first`` and ``nearest``, whose ties the sum of the changes breaks);
    ``limit_margin``, the smallest distance of a joint from its nearer limit relative to
    its range (``centered``: 0.5 in the middle of every range, 0 on a limit); or
    ``manipulability`` (its value at ``frames``, the frames of q).
    """
    if prefer == CENTERED:
        margin = 0.5
        for j in range(len(q)):
            span = upper[j] - lower[j]
            if math.isfinite(span) and span > 0.0:
                margin = min(margin, min(q[j] - lower[j], upper[j] - q[j]) / span)
        return margin, margin
    if prefer == MANIPULABILITY:
        value = manipulability(axes, prismatic, frames, tip, kind, pulling)
        return value, value
    largest, total = 0.0, 0.0
    for j in range(len(q)):
        change = abs(q[j] - seed[j])
        largest, total = max(largest, change), total + change
    return largest, -(largest + total * 1e-6 / len(q))


@njit(cache=True, nogil=True)
def _largest_scaled(q, anchor, scale):
    """Return max_j scale_j |q_j - anchor_j|: ``nearest``'s and ``centered``'s objective."""
    largest = 0.0
    for j in range(len(q)):
        largest = max(largest, scale[j] * abs(q[j] - anchor[j]))
    return largest


@njit(cache=True, nogil=True)
def _null_projection(jacobian_rows, direction, pulling, out):
    """
    Write (I - J^T (J J^T)^-1 J) direction: its part in J's null space.

    Exact, whatever the solve's method (``transpose`` has no pseudo-inverse to project
    with). :return: False at a singularity (J J^T not positive definite)
    """
    gram, factor, column, solved = pulling[1], pulling[2], pulling[3], pulling[4][0]
    rows, dof = jacobian_rows.shape
    _gram(jacobian_rows, rows, gram)
    for a in range(rows):
        total = 0.0
        for c in range(dof):
            total += jacobian_rows[a, c] * direction[c]
        column[a] = total
    if not cholesky_solve(gram, column, factor, solved):
        return False
    for c in range(dof):
        total = direction[c]
        for a in range(rows):
            total -= jacobian_rows[a, c] * solved[a]
        out[c] = total
    return True


@njit(cache=True, nogil=True)
def _line_minimum(q, anchor, scale, direction, longest):
    """
    Return the t in [0, longest] that minimizes max_j scale_j |q_j + t d_j - anchor_j|.

    The function is convex in t (a maximum of absolute values of lines), so a golden-
    section search finds its minimum; 30 sections narrow it to 1e-6 of ``longest``.
    """
    low, high = 0.0, longest
    for _ in range(30):
        left = high - _GOLDEN * (high - low)
        right = low + _GOLDEN * (high - low)
        value_left, value_right = 0.0, 0.0
        for j in range(len(q)):
            value_left = max(value_left, scale[j] * abs(q[j] + left * direction[j] - anchor[j]))
            value_right = max(value_right,
                              scale[j] * abs(q[j] + right * direction[j] - anchor[j]))
        if value_left <= value_right:
            high = right
        else:
            low = left
    return 0.5 * (low + high)


@njit(cache=True, nogil=True)
def _polish(chain, bounds, goal_position, goal_rotation, kind, real, method, deadline,
            prefer, anchor, scale, q, work, q_errors):
    """
    Move a converged answer q along its self-motion towards the preference, in place.

    A redundant chain meets a goal with a whole family of configurations. Each round
    takes a step z in J's null space -- the Newton step dq = z + J^-1 (r - J z) with the
    residual r already met -- towards the preference: down the largest scaled change
    from ``anchor`` (``nearest``: from the seed; ``centered``: from the middle of each
    range, relative to it), or up log(manipulability); then Newton iterations bring the
    tool back onto the goal, which the step's curvature left. A round that does not
    improve the preference's measure, or does not return to the goal, is undone and
    ends the polish. Starting from an answer rather than from the seed keeps the pull
    from fighting the attempt's convergence (it cost the Panda 12 % of first attempts).

    :param anchor, scale: (n,) of ``_largest_scaled`` (unused for ``manipulability``)
    :param q: (n,) converged answer; ``work``'s frames and J are those of q on entry
        and on return
    :param q_errors: (3,) cost, position and orientation errors of q, on entry and on
        return
    """
    frames, tip, local, jacobian_rows, pulling = work[0], work[1], work[2], work[4], work[8]
    axes, prismatic = chain[1], chain[2]
    dof = len(q)
    saved, direction, projected = np.empty(dof), np.empty(dof), np.empty(dof)
    best, errors = np.empty(dof), np.empty(3)
    upward = prefer == MANIPULABILITY
    if upward:
        current = -manipulability(axes, prismatic, frames, tip, kind, pulling)
    else:
        current = _largest_scaled(q, anchor, scale)
    for _ in range(_POLISH_ROUNDS):
        if upward:
            _manipulability_gradient(axes, prismatic, frames, tip, kind, pulling)
            direction[:] = pulling[5]
        elif current <= 0.0:
            return
        else:
            for j in range(dof):
                change = scale[j] * (q[j] - anchor[j])
                direction[j] = -scale[j] * math.copysign(
                    (abs(change) / current) ** (_POLISH_EXPONENT - 1), change)
        if not _null_projection(jacobian_rows, direction, pulling, projected):
            return
        largest = 0.0
        for j in range(dof):
            largest = max(largest, abs(projected[j]))
        if largest < 1e-12:
            return
        if upward:
            step = _MANIPULABILITY_STEP / largest
        else:
            step = _line_minimum(q, anchor, scale, projected, real[5] / largest)
        saved[:] = q
        improved = False
        # The step was chosen on the tangent; where the self-motion curves away from it,
        # a shorter one may still gain.
        for _ in range(_POLISH_HALVINGS + 1):
            for j in range(dof):
                q[j] = saved[j] + step * projected[j]
            errors[0] = np.inf
            status, _ = _attempt(chain, bounds, goal_position, goal_rotation, kind, real,
                                 method, np.int64(_POLISH_ITERATIONS), deadline, q, dof < 0, q,
                                 work, best, errors)
            if status == CONVERGED:
                if upward:
                    value = -manipulability(axes, prismatic, frames, tip, kind, pulling)
                else:
                    value = _largest_scaled(q, anchor, scale)
                if value < current - 1e-9 * max(1.0, abs(current)):
                    current, improved = value, True
                    q_errors[:] = errors
                    break
            step *= 0.5
        if not improved:
            q[:] = saved
            _evaluate(chain, q, goal_position, goal_rotation, kind, real[2], frames, tip,
                      local, jacobian_rows, work[5])
            return


@njit(cache=True, nogil=True)
def _enough_answers(prefer, answers, restart, first_answer_restart):
    """Tell whether a solve has compared enough answers to stop, given its preference."""
    if prefer == FIRST:
        return True
    if prefer == NEAREST:
        # An answer of the seed's own attempt is the seed's nearest in practice (from the
        # seed, Newton heads for the nearest branch; on redundant chains the pull holds
        # the seed's posture); one found by a restart may be a far branch's.
        return first_answer_restart == 0 or restart - first_answer_restart >= _NEAREST_CHECKS
    return answers >= _CANDIDATES


# --- one goal's solve -------------------------------------------------------------------

@njit(cache=True, nogil=True)
def _evaluate(chain, q, goal_position, goal_rotation, kind, weight, frames, tip, local,
              jacobian_rows, residual):
    """
    Write J and the residual g - e at q; return (cost, position error, orientation error).

    Pose goals add the rotation vector to the residual, weighted like J's angular rows;
    the cost is |g - e|^2 / 2 over the weighted residual.
    """
    origins, axes, prismatic, tool = chain
    forward_kinematics(origins, axes, prismatic, tool, q, frames, tip, local)
    jacobian(axes, prismatic, frames, tip, kind, weight, jacobian_rows)
    squared = 0.0
    for row in range(2 if kind == PLANAR else 3):
        residual[row] = goal_position[row] - tip[row, 3]
        squared += residual[row] * residual[row]
    if kind != POSE:
        return 0.5 * squared, math.sqrt(squared), 0.0
    angle = log_map(goal_rotation, tip, residual[3:])
    for row in range(3, 6):
        residual[row] *= weight
    return 0.5 * (squared + (weight * angle) ** 2), math.sqrt(squared), angle


@njit(cache=True, nogil=True)
def _attempt(chain, bounds, goal_position, goal_rotation, kind, real, method, max_iterations,
             deadline, anchor, hold, q, work, best, best_errors):
    """
    Run one Newton attempt from q, in place; keep the lowest-cost configuration in ``best``.

    Each iteration is q <- project(q + s J^-1 (g - e)), s scaling the step to
    ``max_joint_step``; joints on a limit that the step pushes outward are taken out of J
    and the step solved again (an active-set step). With ``hold`` the step also moves
    the joints towards ``anchor`` in J's null space, delta = z + J^-1 (r - J z) with
    z = anchor - q: of all the configurations that meet the goal, the attempt heads for
    the one nearest the anchor (redundant chains on a path keep their posture), and for
    a chain without redundancy the step is the plain one.

    :param bounds: (lower, upper, wrapped, wrap_lower, wrap_upper), see ``project``
    :param work: working arrays, see ``_workspace``
    :param best_errors: (3,) cost, position error [m] and orientation error [rad] of
        ``best``; a cost of inf before any
    :return: (status, iterations); on CONVERGED, q (and ``best``) is the answer
    """
    lower, upper, wrapped, wrap_lower, wrap_upper = bounds
    frames, tip, local, scratch, jacobian_rows, residual, delta, shifted = work[:8]
    position_tolerance, orientation_tolerance, weight = real[0], real[1], real[2]
    damping, cutoff, max_joint_step = real[3], real[4], real[5]
    if method == TRANSPOSE:
        window, fraction = _STALL_ITERATIONS_TRANSPOSE, _PROGRESS_FRACTION_TRANSPOSE
    else:
        window, fraction = _STALL_ITERATIONS, _PROGRESS_FRACTION
    dof = len(q)
    rows = len(residual)
    project(q, lower, upper, wrapped, wrap_lower, wrap_upper)
    attempt_best = np.inf
    since_progress = 0
    iterations = 0
    while True:
        cost, position_error, orientation_error = _evaluate(
            chain, q, goal_position, goal_rotation, kind, weight, frames, tip, local,
            jacobian_rows, residual)
        if cost < best_errors[0]:
            best_errors[0], best_errors[1], best_errors[2] = cost, position_error, \
                orientation_error
            best[:] = q
        if position_error < position_tolerance and (
                kind != POSE or orientation_error < orientation_tolerance):
            best[:] = q
            best_errors[0], best_errors[1], best_errors[2] = cost, position_error, \
                orientation_error
            return CONVERGED, iterations
        if cost < attempt_best * (1.0 - fraction):
            since_progress = 0
        else:
            since_progress += 1
        attempt_best = min(attempt_best, cost)
        if iterations >= max_iterations:
            return ITERATION_LIMIT, iterations
        if since_progress >= window or not math.isfinite(cost):
            return STALLED, iterations
        if monotonic_seconds() > deadline:
            return TIME_BUDGET, iterations
        for _ in range(2):
            if hold:
                for i in range(rows):
                    total = residual[i]
                    for j in range(dof):
                        total -= jacobian_rows[i, j] * (anchor[j] - q[j])
                    shifted[i] = total
                newton_step(method, jacobian_rows, shifted, cost, damping, cutoff, scratch,
                            delta)
                for j in range(dof):
                    delta[j] += anchor[j] - q[j]
            else:
                newton_step(method, jacobian_rows, residual, cost, damping, cutoff, scratch,
                            delta)
            if not release_blocked(q, lower, upper, delta, jacobian_rows):
                break
        largest = 0.0
        for j in range(dof):
            largest = max(largest, abs(delta[j]))
        scale = max_joint_step / largest if largest > max_joint_step else 1.0
        for j in range(dof):
            q[j] += scale * delta[j]
        project(q, lower, upper, wrapped, wrap_lower, wrap_upper)
        iterations += 1


@njit(cache=True, nogil=True)
def _workspace(dof, kind):
    """
    Return the working arrays of ``_attempt`` for a chain of ``dof`` joints.

    (frames, tip, local, scratch (newton_step's), jacobian_rows, residual, delta,
    shifted, pulling (``_manipulability_gradient``'s, whose last array is the pull z))
    """
    rows = _GOAL_ROWS[kind]
    scratch = (np.empty((dof, rows)), np.empty((rows, rows)), np.empty(rows),
               np.empty((rows, rows)), np.empty((rows, rows)), np.empty(rows))
    pulling = (np.empty((6, dof)), np.empty((rows, rows)), np.empty((rows, rows)),
               np.empty(rows), np.empty((dof, rows)), np.empty(dof))
    return (np.empty((dof, 4, 4)), np.empty((4, 4)), np.empty((4, 4)), scratch,
            np.empty((rows, dof)), np.empty(rows), np.empty(dof), np.empty(rows), pulling)


@njit(cache=True, nogil=True)
def _chain_frames(chain, q, work):
    """Write the frames of q into ``_workspace`` arrays (``placed_frames``)."""
    origins, axes, prismatic, tool = chain
    placed_frames(origins, axes, prismatic, tool, q, work[0], work[1], work[2])


@njit(cache=True, nogil=True)
def _restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, answers,
                   chosen_value, low, high, q):
    """Write restart ``restart``'s start into q: near the seed first for ``nearest``."""
    if prefer == NEAREST:
        radius = _NEIGHBOURHOOD * 2.0 ** (restart - 1)
        if answers:
            radius = min(radius, chosen_value)  # nearest's value: the joint change
        for j in range(len(seed)):
            low[j] = max(sample_low[j], seed[j] - radius)
            high[j] = min(sample_high[j], seed[j] + radius)
        restart_configuration(random_seed, restart, low, high, q)
    else:
        restart_configuration(random_seed, restart, sample_low, sample_high, q)


@njit(cache=True, nogil=True)
def solve_goal(chain, limits, collision, world, goal_position, goal_quaternion, kind, seed,
               real, integer, out, contact):
    """
    Solve one goal by Newton's method with restarts; write the preferred configuration.

    Attempts (``_attempt``) run from the seed, then from seeded random configurations,
    until the preference has its answer, ``max_restarts`` are used or the time budget
    ends. ``first`` takes the first answer met. ``nearest`` restarts near the seed
    before far from it (``_NEIGHBOURHOOD``) and, when the seed's own attempt fails,
    compares a restart's answer with a few more (``_enough_answers``); ``centered`` and
    ``manipulability`` compare ``_CANDIDATES`` answers. On a redundant chain every
    answer but ``first``'s is first moved along its self-motion towards the preference
    (``_polish``). Unconverged, the answer is the lowest-cost configuration seen.

    With a collision model, an attempt that converges into a collision is no answer: the
    solve goes on with the next restart. Unconverged, the answer is then the lowest-cost
    end of an attempt that is free, and ``contact[2]`` says whether there was one.

    :param chain: (origins, axes, prismatic, tool) arrays of the chain
    :param limits: (lower, upper, wrapped, wrap_lower, wrap_upper, sample_low,
        sample_high): the clipping bounds, the full-turn joints and the chain's limits,
        and the range restarts are drawn from
    :param goal_position: (3,) goal in [m], or (2,) for PLANAR goals
    :param goal_quaternion: (4,) goal orientation (x, y, z, w), any finite size; used
        for POSE goals only
    :param collision: the collision model's packed arrays (see the collision section); a
        model with no sphere checks nothing
    :param world: the world's packed array
    :param kind: PLANAR, POSITION or POSE
    :param seed: (n,) start configuration
    :param real: float settings in the order of ``REAL_SETTINGS``
    :param integer: integer settings in the order of ``INTEGER_SETTINGS``
    :param out: (n,) result: the answer
    :param contact: (3,) result: the pair of the last collision met (link, link or -1 -
        obstacle), and 1 when ``out`` is free (converged, checked, or nothing to check)
    :return: (status, iterations, restarts, position error [m], orientation error [rad],
        preference value of the answer, see ``preference``); status is an INVALID_*
        code, and nothing else is set, for a goal ``check_goal`` refuses; COLLISION when
        every converged attempt collided; unconverged, the errors are those of the
        lowest-cost configuration seen
    """
    goal_rotation = np.empty((3, 3))
    code = check_goal(goal_position, goal_quaternion, kind, seed, goal_rotation)
    if code:
        return code, 0, 0, 0.0, 0.0, 0.0
    bounds = (limits[0], limits[1], limits[2], limits[3], limits[4])
    wrapped, chain_lower, chain_upper = limits[2], limits[3], limits[4]
    sample_low, sample_high = limits[5], limits[6]
    method, max_iterations, max_restarts, random_seed, prefer = (
        integer[0], integer[1], integer[2], integer[3], integer[4])
    first_restart = integer[5] if len(integer) > 5 else 0
    stop_at_contact = len(integer) > 6 and integer[6] != 0
    deadline = monotonic_seconds() + real[6]
    dof = len(seed)
    axes, prismatic = chain[1], chain[2]
    # Working memory, allocated once per goal, never per iteration.
    work = _workspace(dof, kind)
    frames, tip, pulling = work[0], work[1], work[8]
    checking = len(collision[0]) > 0
    collision, world = _views(collision), _world_views(world)
    scratch = collision_scratch(collision)
    found = np.zeros(2, dtype=np.int64)
    best_errors = np.array([np.inf, 0.0, 0.0])
    attempt_best, attempt_errors, answer_errors = np.empty(dof), np.empty(3), np.empty(3)
    low, high = np.empty(dof), np.empty(dof)
    # What _polish moves answers towards: the seed, or the middle of each range relative
    # to the range (a joint without limits has no middle and counts for nothing).
    polishing = prefer != FIRST and dof > _GOAL_ROWS[kind]
    anchor, scale = seed.copy(), np.ones(dof)
    unpolished, unpolished_errors = np.empty(dof), np.empty(3)
    if prefer == CENTERED:
        for j in range(dof):
            span = chain_upper[j] - chain_lower[j]
            finite = math.isfinite(span) and span > 0.0
            anchor[j] = 0.5 * (chain_lower[j] + chain_upper[j]) if finite else 0.0
            scale[j] = 1.0 / span if finite else 0.0
    q = seed.copy()
    out[:] = seed
    contact[0], contact[1], contact[2] = 0, 0, 0 if checking else 1
    iterations, restart = 0, first_restart
    answers, first_answer_restart = 0, -1
    chosen, chosen_value, fallback_cost = -np.inf, 0.0, np.inf
    collided = False
    if restart > 0:  # a solve taken up again where the exact check turned an answer down
        _restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, 0, 0.0,
                       low, high, q)
    while True:
        attempt_errors[0] = np.inf
        status, attempt_iterations = _attempt(
            chain, bounds, goal_position, goal_rotation, kind, real, method, max_iterations,
            deadline, seed, dof < 0, q, work, attempt_best, attempt_errors)
        iterations += attempt_iterations
        if attempt_errors[0] < best_errors[0]:
            best_errors[:] = attempt_errors
        if status == CONVERGED:
            if prefer != FIRST:
                nearest_copy(q, seed, wrapped, chain_lower, chain_upper)
            if polishing:
                unpolished[:], unpolished_errors[:] = q, attempt_errors
                _polish(chain, bounds, goal_position, goal_rotation, kind, real, method,
                        deadline, prefer, anchor, scale, q, work, attempt_errors)
            # frames hold the joint frames of q, the converged (or polished) configuration.
            hit = checking and collision_contact(collision, world, frames, scratch, found)
            if hit and polishing:
                # The polish moved into a collision: take the answer as it converged.
                q[:], attempt_errors[:] = unpolished, unpolished_errors
                _chain_frames(chain, q, work)
                hit = collision_contact(collision, world, frames, scratch, found)
            if hit and stop_at_contact and answers == 0:
                # Spheres hold their links with some excess: the real geometry decides.
                out[:] = q
                contact[0], contact[1] = found[0], found[1]
                return CONTACT, iterations, restart, attempt_errors[1], attempt_errors[2], 0.0
            if hit:
                collided = True
                contact[0], contact[1] = found[0], found[1]
            else:
                value, score = preference(prefer, q, seed, chain_lower, chain_upper, axes,
                                          prismatic, frames, tip, kind, pulling)
                if score > chosen:
                    chosen, chosen_value = score, value
                    out[:] = q
                    answer_errors[:] = attempt_errors
                if answers == 0:
                    first_answer_restart = restart
                answers += 1
                if _enough_answers(prefer, answers, restart, first_answer_restart):
                    break
        elif answers == 0 and attempt_errors[0] < fallback_cost:
            # No answer yet: keep the closest configuration of this attempt, if free.
            _chain_frames(chain, attempt_best, work)
            if not checking or not collision_contact(collision, world, frames, scratch,
                                                     found):
                fallback_cost = attempt_errors[0]
                out[:] = attempt_best
                contact[2] = 1
        if status == TIME_BUDGET or restart >= max_restarts:
            break
        restart += 1
        _restart_start(prefer, random_seed, restart, seed, sample_low, sample_high, answers,
                       chosen_value, low, high, q)
    if answers:
        contact[2] = 1
        return CONVERGED, iterations, restart, answer_errors[1], answer_errors[2], chosen_value
    if collided:
        status = COLLISION
    _chain_frames(chain, out, work)
    value, _ = preference(prefer, out, seed, chain_lower, chain_upper, axes, prismatic, frames,
                          tip, kind, pulling)
    return status, iterations, restart, best_errors[1], best_errors[2], value


@njit(cache=True, nogil=True)
def _same_answer(a, b, wrapped, distinct):
    """Tell whether two answers differ by less than ``distinct`` on every joint (turns aside)."""
    for j in range(len(a)):
        difference = a[j] - b[j]
        if wrapped[j]:
            difference = (difference + math.pi) % _TWO_PI - math.pi
        if abs(difference) >= distinct:
            return False
    return True


@njit(cache=True, nogil=True)
def solve_all_goal(chain, limits, collision, world, goal_position, goal_quaternion, kind, seed,
                   real, integer, budget, distinct, answers, errors):
    """
    Find the distinct answers of one goal by many attempts, within a time budget.

    Attempts run from the seed, then from the seeded random restarts of ``solve_goal``,
    until ``budget`` seconds have passed, ``answers`` is full, or _ALL_PATIENCE attempts
    in a row found nothing new. Each converged, collision-free answer is turned to the
    copy of its full-turn joints nearest the seed, and kept unless an answer already
    kept is the same (``_same_answer``), in which case the nearer of the two to the seed
    stays. Answers are not polished: on a redundant chain they are samples of the
    self-motion, as many as fit.

    :param budget: time in [s]; ``timeout`` and ``max_restarts`` do not apply
    :param distinct: two answers are one when every joint differs by less than this
        (full-turn joints modulo 2 pi), in [rad] or [m]
    :param answers: (capacity, n) result: the answers, in the order found
    :param errors: (capacity, 2) result: their position [m] and orientation [rad] errors
    :return: (code, count, attempts): code 0, or the INVALID_* code of ``check_goal``
    """
    goal_rotation = np.empty((3, 3))
    code = check_goal(goal_position, goal_quaternion, kind, seed, goal_rotation)
    if code:
        return code, 0, 0
    bounds = (limits[0], limits[1], limits[2], limits[3], limits[4])
    wrapped, chain_lower, chain_upper = limits[2], limits[3], limits[4]
    method, max_iterations, random_seed = integer[0], integer[1], integer[3]
    deadline = monotonic_seconds() + budget
    dof = len(seed)
    work = _workspace(dof, kind)
    checking = len(collision[0]) > 0
    collision, world = _views(collision), _world_views(world)
    scratch = collision_scratch(collision)
    found = np.zeros(2, dtype=np.int64)
    best, attempt_errors = np.empty(dof), np.empty(3)
    q = seed.copy()
    count, attempts, stale = 0, 0, 0
    while count < len(answers) and stale < _ALL_PATIENCE:
        attempt_errors[0] = np.inf
        status, _ = _attempt(chain, bounds, goal_position, goal_rotation, kind, real, method,
                             max_iterations, deadline, seed, dof < 0, q, work, best,
                             attempt_errors)
        attempts += 1
        stale += 1
        if status == CONVERGED and not (checking and collision_contact(
                collision, world, work[0], scratch, found)):
            nearest_copy(q, seed, wrapped, chain_lower, chain_upper)
            same = -1
            for other in range(count):
                if _same_answer(q, answers[other], wrapped, distinct):
                    same = other
                    break
            if same < 0:
                same, count, stale = count, count + 1, 0
            elif _change(q, seed) >= _change(answers[same], seed):
                same = -1
            if same >= 0:
                answers[same] = q
                errors[same, 0], errors[same, 1] = attempt_errors[1], attempt_errors[2]
        if status == TIME_BUDGET or monotonic_seconds() > deadline:
            break
        restart_configuration(random_seed, attempts, limits[5], limits[6], q)
    return 0, count, attempts


@njit(cache=True, nogil=True)
def _change(q, seed):
    """Return the largest change of any joint from the seed."""
    largest = 0.0
    for j in range(len(q)):
        largest = max(largest, abs(q[j] - seed[j]))
    return largest


@njit(cache=True, nogil=True)
def preference_values(chain, limits, prefer, kind, seed, positions, values, scores):
    """Write ``preference``'s (value, score) of each configuration, at its own frames."""
    origins, axes, prismatic, tool = chain
    work = _workspace(len(seed), kind)
    for row in range(len(positions)):
        placed_frames(origins, axes, prismatic, tool, positions[row], work[0], work[1],
                      work[2])
        values[row], scores[row] = preference(prefer, positions[row], seed, limits[3],
                                              limits[4], axes, prismatic, work[0], work[1],
                                              kind, work[8])


@njit(cache=True, nogil=True)
def solve_goals(chain, limits, collision, world, goal_positions, goal_quaternions, kind,
                seeds, real, integer, start_by, first_begins, positions, status, counts,
                errors, contacts, values):
    """
    Solve goals one after another, each by the same ``solve_goal`` call.

    Without the GIL: the solver runs slices of a batch on several threads at once, and
    since each goal's answer depends on nothing but the goal, answers never depend on
    the number of threads or on which goals share a batch.

    :param goal_positions: (count, 3) goals in [m], or (count, 2) for PLANAR goals
    :param goal_quaternions: (count, 4) goal orientations (POSE goals only)
    :param seeds: (count, n) start configurations
    :param start_by: ``monotonic_seconds()`` after which no goal is begun (status
        NOT_STARTED), so a caller can bound a batch's time and still make progress;
        ``inf`` for none
    :param first_begins: whether the first goal begins even after ``start_by``
    :param positions: (count, n) result: answers
    :param status: (count,) result: status codes
    :param counts: (count, 2) result: iterations and restarts
    :param errors: (count, 2) result: position [m] and orientation [rad] errors
    :param contacts: (count, 3) result: ``solve_goal``'s contact of each goal
    :param values: (count,) result: the preference value of each answer
    """
    for goal in range(len(seeds)):
        if (goal > 0 or not first_begins) and start_by < math.inf and \
                monotonic_seconds() > start_by:
            status[goal], counts[goal, 0], counts[goal, 1] = NOT_STARTED, 0, 0
            errors[goal, 0], errors[goal, 1] = 0.0, 0.0
            positions[goal, :] = seeds[goal]
            contacts[goal, 0], contacts[goal, 1], contacts[goal, 2] = 0, 0, 0
            values[goal] = 0.0
            continue
        outcome = solve_goal(chain, limits, collision, world, goal_positions[goal],
                             goal_quaternions[goal], kind, seeds[goal], real, integer,
                             positions[goal], contacts[goal])
        status[goal], counts[goal, 0], counts[goal, 1] = outcome[0], outcome[1], outcome[2]
        errors[goal, 0], errors[goal, 1] = outcome[3], outcome[4]
        values[goal] = outcome[5]


# --- paths ------------------------------------------------------------------------------

# Restarts of a path point, near the previous answer. In the benchmark 3 of them lift
# the Panda's mean fraction from 0.58 to 0.66 and more gain nothing, while each costs a
# failing point a whole attempt.
_PATH_RESTARTS = 5


@njit(cache=True, nogil=True)
def solve_path_points(chain, limits, collision, world, goal_positions, goal_quaternions, kind,
                      seed, reach, real, integer, deadline, positions, contact):
    """
    Solve path points in order, each from the previous point's answer, never jumping.

    Point k starts from the answer of point k - 1 (the seed for k = 0); on a redundant
    chain its first attempt holds that answer's posture (``_attempt``'s hold; restarts
    go without it, since near a singularity the damped inverse lets the hold pull
    against the step). Its answer must lie within ``reach`` of the previous one on
    every joint: a converged attempt beyond it is a jump and does not count. A failed
    attempt restarts from a seeded random configuration within half of ``reach`` around
    the previous answer, never from far away, whose answer would jump; at most
    ``_PATH_RESTARTS`` times. An answer in collision does not count either.
    The first point no attempt meets within reach, free, ends the path.

    :param limits: (lower, upper, wrapped, wrap_lower, wrap_upper, sample_low, sample_high)
        as ``solve_goal`` takes them; for paths nothing should wrap (a turn by 2 pi is a
        jump to a controller)
    :param goal_positions: (count, 3) points in [m], or (count, 2) for PLANAR points
    :param goal_quaternions: (count, 4) orientations, checked by the caller (POSE only)
    :param seed: (n,) configuration the path starts from
    :param reach: (n,) largest change of each joint between consecutive points, in [rad]
        or [m]
    :param deadline: ``monotonic_seconds()`` by which the path must be solved
    :param positions: (count, n) result: the answers of the points solved
    :param contact: (2,) result: the pair of the last collision met
    :return: (status, solved, iterations, position error [m], orientation error [rad]):
        status CONVERGED when every point was solved, else the status of point
        ``solved``, the first unsolved one -- COLLISION when an attempt met it within
        reach but in collision, JUMP when one met it only beyond reach, otherwise its
        last attempt's status; the errors are those of that point's closest
        configuration
    """
    dof = len(seed)
    lower, upper = limits[0], limits[1]
    bounds = (lower, upper, limits[2], limits[3], limits[4])
    method, max_iterations, max_restarts, random_seed = (integer[0], integer[1], integer[2],
                                                         integer[3])
    work = _workspace(dof, kind)
    goal_rotation = np.empty((3, 3))
    previous, q, best = seed.copy(), np.empty(dof), np.empty(dof)
    low, high = np.empty(dof), np.empty(dof)
    best_errors = np.empty(3)
    hold = dof > _GOAL_ROWS[kind]
    max_restarts = min(max_restarts, _PATH_RESTARTS)
    checking = len(collision[0]) > 0
    collision, world = _views(collision), _world_views(world)
    scratch = collision_scratch(collision)
    iterations = 0
    for point in range(len(goal_positions)):
        if kind == POSE:
            quaternion_rotation(goal_quaternions[point], goal_rotation)
        point_deadline = min(deadline, monotonic_seconds() + real[6])
        for j in range(dof):
            low[j] = max(previous[j] - 0.5 * reach[j], lower[j])
            high[j] = min(previous[j] + 0.5 * reach[j], upper[j])
        best_errors[0] = np.inf
        jumped, met, collided = False, False, False
        q[:] = previous
        restart = 0
        while True:
            status, count = _attempt(
                chain, bounds, goal_positions[point], goal_rotation, kind, real, method,
                max_iterations, point_deadline, previous, hold and restart == 0, q, work, best,
                best_errors)
            iterations += count
            if status == CONVERGED:
                met = True
                for j in range(dof):
                    if abs(q[j] - previous[j]) > reach[j]:
                        met = False
                if met and checking and collision_contact(collision, world, work[0], scratch,
                                                          contact):
                    met, collided = False, True
                elif met:
                    break
                else:
                    jumped = True
            if status == TIME_BUDGET or restart >= max_restarts:
                break
            restart += 1
            # Numbered by point too, so every point draws its own configurations.
            restart_configuration(random_seed, point * (max_restarts + 1) + restart, low, high,
                                  q)
        if not met:
            if collided and status != TIME_BUDGET:
                status = COLLISION
            elif jumped and status != TIME_BUDGET:
                status = JUMP
            return status, point, iterations, best_errors[1], best_errors[2]
        positions[point, :] = q
        previous[:] = q
    return CONVERGED, len(goal_positions), iterations, 0.0, 0.0


# --- path timing ------------------------------------------------------------------------
# Time-optimal path parameterization by reachability analysis (TOPP-RA, Pham and Pham
# 2018) on the natural cubic spline through the path points, then the curve the
# controller builds from positions, velocities and accelerations (quintic segments,
# joint_trajectory_controller) checked and, where it overshoots, re-timed.

# The squared path rate x = (ds/dt)^2 (s counts grid steps) stays below this, so a path
# whose points do not move still takes a finite, tiny time.
_HIGHEST_RATE_SQUARED = 1e12
# Grid steps: _GRID_STEPS a path segment, and at least _SHORTEST_GRID in all, so that a
# path of few points can speed up and slow down (TOPP-RA's rate is constant over a step
# from rest). In the benchmark 8 steps a segment against 4 brought the median duration
# from 1.025x to 1.010x TOPP-RA's on a 10x finer grid (Panda), at 14 against 8 us a point.
_SHORTEST_GRID = 16
_GRID_STEPS = 8
# Samples of each quintic segment in the check of the controller's curve; and the rounds
# of lowering the acceleration bound of a segment that overshoots, before the whole
# trajectory is slowed by what remains.
_CURVE_SAMPLES = 12
_REPAIR_ROUNDS = 8


@njit(cache=True, nogil=True)
def _spline(positions, steps, first, second):
    """
    Write q' and q'' on a grid of ``steps`` points a segment, of the natural spline.

    The natural cubic spline through the points in s = point index (unit spacing): per
    joint the knots' second derivatives M solve M[k-1] + 4 M[k] + M[k+1] =
    6 (q[k+1] - 2 q[k] + q[k-1]) with M = 0 at both ends (the Thomas algorithm). The
    derivatives are per grid step (s / steps).
    """
    count, dof = positions.shape
    segments = count - 1
    moments = np.zeros(count)
    factor = np.empty(count)
    for j in range(dof):
        moments[:] = 0.0
        if segments >= 2:
            # Forward elimination over the interior knots 1 .. count - 2.
            factor[1] = 0.25
            moments[1] = 6.0 * (positions[2, j] - 2.0 * positions[1, j] + positions[0, j]) / 4.0
            for k in range(2, segments):
                pivot = 4.0 - factor[k - 1]
                factor[k] = 1.0 / pivot
                right = 6.0 * (positions[k + 1, j] - 2.0 * positions[k, j] + positions[k - 1, j])
                moments[k] = (right - moments[k - 1]) / pivot
            for k in range(segments - 2, 0, -1):
                moments[k] -= factor[k] * moments[k + 1]
        for k in range(segments):
            q0, q1, m0, m1 = positions[k, j], positions[k + 1, j], moments[k], moments[k + 1]
            for i in range(steps):
                t = i / steps
                node = k * steps + i
                first[node, j] = (q1 - q0 - (3.0 * (1.0 - t) ** 2 - 1.0) * m0 / 6.0
                                  + (3.0 * t * t - 1.0) * m1 / 6.0) / steps
                second[node, j] = ((1.0 - t) * m0 + t * m1) / (steps * steps)
        last = segments * steps
        first[last, j] = (positions[segments, j] - positions[segments - 1, j]
                          + (moments[segments - 1] + 2.0 * moments[segments]) / 6.0) / steps
        second[last, j] = moments[segments] / (steps * steps)


@njit(cache=True, nogil=True)
def _push_bounds(first, second, acceleration, next_rate, lows, highs):
    """
    Write the bounds on u = d(x)/ds / 2 at a grid point, each linear in the rate x.

    Joint j's acceleration q' u + q'' x must lie within +-acceleration[j]; the next
    point's rate x + 2 u within [0, next_rate]. Row i of ``lows`` is (alpha, beta) of
    u >= alpha + beta x, of ``highs`` (gamma, delta) of u <= gamma + delta x.

    :return: the number of rows written (a joint with q' = 0 bounds x alone, not u)
    """
    lows[0, 0], lows[0, 1] = 0.0, -0.5
    highs[0, 0], highs[0, 1] = 0.5 * next_rate, -0.5
    count = 1
    for j in range(len(first)):
        slope, curve, limit = first[j], second[j], acceleration[j]
        if slope == 0.0:
            continue
        lower_limit, upper_limit = (-limit, limit) if slope > 0.0 else (limit, -limit)
        lows[count, 0], lows[count, 1] = lower_limit / slope, -curve / slope
        highs[count, 0], highs[count, 1] = upper_limit / slope, -curve / slope
        count += 1
    return count


@njit(cache=True, nogil=True)
def _highest_controllable(first, second, max_velocity, acceleration, next_rate, lows, highs):
    """
    Return the largest rate x at a grid point from which the next point's set is reached.

    The one-step set of TOPP-RA: the largest x with some u meeting every bound of
    ``_push_bounds`` and the velocity limits |q' sqrt(x)| <= v. Every lower bound on u
    and every upper bound is linear in x, so each pair bounds x linearly: exact, no LP.

    :param lows, highs: (n + 1, 2) scratch for ``_push_bounds``
    """
    best = _HIGHEST_RATE_SQUARED
    for j in range(len(first)):
        slope, curve = abs(first[j]), second[j]
        if slope > 0.0:
            best = min(best, (max_velocity[j] / slope) ** 2)
        elif curve != 0.0:
            best = min(best, acceleration[j] / abs(curve))
    count = _push_bounds(first, second, acceleration, next_rate, lows, highs)
    for a in range(count):
        for b in range(count):
            # alpha_a + beta_a x <= gamma_b + delta_b x
            grow = lows[a, 1] - highs[b, 1]
            if grow > 0.0:
                best = min(best, (highs[b, 0] - lows[a, 0]) / grow)
    return max(best, 0.0)


@njit(cache=True, nogil=True)
def _quintic_excess(q0, v0, a0, q1, v1, a1, h, max_velocity, max_acceleration, max_jerk):
    """
    Return (velocity, acceleration, jerk) peaks of a quintic segment over their limits.

    The quintic through positions, velocities and accelerations at both ends is the
    curve joint_trajectory_controller runs between two points that carry accelerations.
    Its jerk is a parabola and its acceleration a cubic: their peaks are exact, at the
    ends or where their derivative vanishes; the velocity (a quartic) is sampled at
    _CURVE_SAMPLES + 1 instants and at the acceleration's zeros. A jerk limit of 0 is
    none (ratio 0).
    """
    distance = q1 - q0
    c2 = 0.5 * a0
    c3 = (20.0 * distance - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h * h) / (2.0 * h ** 3)
    c4 = (-30.0 * distance + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h * h) / \
        (2.0 * h ** 4)
    c5 = (12.0 * distance - 6.0 * (v1 + v0) * h + (a1 - a0) * h * h) / (2.0 * h ** 5)
    speed = max(abs(v0), abs(v1))
    for i in range(1, _CURVE_SAMPLES):
        t = h * i / _CURVE_SAMPLES
        velocity = v0 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
        speed = max(speed, abs(velocity))
    push = max(abs(a0), abs(a1))
    # jerk = 6 c3 + 24 c4 t + 60 c5 t^2: its zeros are the acceleration's extremes.
    a, b, c = 60.0 * c5, 24.0 * c4, 6.0 * c3
    jerk = max(abs(c), abs(c + h * (b + h * a)))
    if a != 0.0:
        vertex = -b / (2.0 * a)
        if 0.0 < vertex < h:
            jerk = max(jerk, abs(c + vertex * (b + vertex * a)))
        discriminant = b * b - 4.0 * a * c
        if discriminant >= 0.0:
            root = math.sqrt(discriminant)
            for t in ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a)):
                if 0.0 < t < h:
                    value = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
                    push = max(push, abs(value))
    elif b != 0.0:
        t = -c / b
        if 0.0 < t < h:
            push = max(push, abs(2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))))
    return (speed / max_velocity, push / max_acceleration,
            jerk / max_jerk if max_jerk > 0.0 else 0.0)


@njit(cache=True, nogil=True)
def _parameterize(first, second, max_velocity, acceleration, scale, rates, pushes):
    """
    Write TOPP-RA's time-optimal squared rates x and path accelerations u on the grid.

    A backward pass finds, from the end at rest, the largest controllable rate at every
    point (``_highest_controllable``); a forward pass from rest takes at every point the
    largest u that keeps the next rate controllable. ``scale`` lowers the acceleration
    bounds of each step (the repair of ``time_path``).
    """
    nodes, dof = first.shape
    limits = np.empty(dof)
    lows, highs = np.empty((dof + 1, 2)), np.empty((dof + 1, 2))
    controllable = np.empty(nodes)
    controllable[nodes - 1] = 0.0
    for k in range(nodes - 2, -1, -1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        controllable[k] = _highest_controllable(first[k], second[k], max_velocity, limits,
                                                controllable[k + 1], lows, highs)
    rates[0] = 0.0
    for k in range(nodes - 1):
        for j in range(dof):
            limits[j] = acceleration[j] * scale[k]
        # The largest u of the upper bounds; the next rate stays controllable.
        count = _push_bounds(first[k], second[k], limits, controllable[k + 1], lows, highs)
        high = np.inf
        for i in range(count):
            high = min(high, highs[i, 0] + highs[i, 1] * rates[k])
        push = max(high, -0.5 * rates[k])
        pushes[k] = push
        rates[k + 1] = min(max(rates[k] + 2.0 * push, 0.0), controllable[k + 1])
    pushes[nodes - 1] = pushes[nodes - 2]


@njit(cache=True, nogil=True)
def time_path(positions, max_velocity, max_acceleration, max_jerk, durations, velocities,
              accelerations):
    """
    Time a joint path within velocity, acceleration (and jerk) limits, rest to rest.

    The path is the natural cubic spline through the points; TOPP-RA
    (``_parameterize``) times it on a grid of the points (subdivided for short paths),
    and each point gets the velocity q' ds/dt and the acceleration q' d2s/dt2 + q''
    (ds/dt)^2 of that timing. The controller's quintic between two points
    (``_quintic_excess``) may still overshoot where the optimal acceleration switches;
    the acceleration bound of such a segment is lowered by its overshoot and the path
    timed again, up to _REPAIR_ROUNDS times; what overshoot remains (and any jerk above
    ``max_jerk``) slows the whole trajectory by one factor: scaling time by c divides
    velocities by c, accelerations by c^2 and jerks by c^3, and keeps the shape.

    :param positions: (count, n) joint positions in [rad] or [m], count >= 2
    :param max_velocity: (n,) velocity limits in [rad/s] or [m/s], > 0
    :param max_acceleration: (n,) acceleration limits in [rad/s^2] or [m/s^2], > 0
    :param max_jerk: (n,) jerk limits in [rad/s^3] or [m/s^3]; 0 for none
    :param durations: (count - 1,) result: the time of each segment in [s]
    :param velocities: (count, n) result: the joint velocities at the points
    :param accelerations: (count, n) result: the joint accelerations at the points
    """
    count, dof = positions.shape
    segments = count - 1
    steps = max(_GRID_STEPS, -(-_SHORTEST_GRID // segments))
    nodes = segments * steps + 1
    first, second = np.empty((nodes, dof)), np.empty((nodes, dof))
    _spline(positions, steps, first, second)
    rates, pushes = np.empty(nodes), np.empty(nodes)
    scale = np.ones(nodes)
    worst = 1.0
    for round_ in range(_REPAIR_ROUNDS + 1):
        _parameterize(first, second, max_velocity, max_acceleration, scale, rates, pushes)
        for k in range(segments):
            time = 0.0
            for i in range(steps):
                node = k * steps + i
                time += 2.0 / max(math.sqrt(rates[node]) + math.sqrt(rates[node + 1]),
                                  2.0 / _HIGHEST_RATE_SQUARED)
            durations[k] = time
        for k in range(count):
            node = k * steps
            rate = math.sqrt(rates[node])
            # The path acceleration at a point: the mean of the steps' on either side.
            push = pushes[node] if k == 0 else (pushes[node - 1] if k == segments else
                                                0.5 * (pushes[node - 1] + pushes[node]))
            for j in range(dof):
                velocities[k, j] = first[node, j] * rate
                accelerations[k, j] = first[node, j] * push + second[node, j] * rates[node]
        worst, repaired = 1.0, False
        for k in range(segments):
            segment_worst = 1.0
            for j in range(dof):
                speed, push, jerk = _quintic_excess(
                    positions[k, j], velocities[k, j], accelerations[k, j], positions[k + 1, j],
                    velocities[k + 1, j], accelerations[k + 1, j], durations[k],
                    max_velocity[j], max_acceleration[j], max_jerk[j])
                segment_worst = max(segment_worst, speed, push)
                worst = max(worst, speed, math.sqrt(push), jerk ** (1.0 / 3.0))
            if segment_worst > 1.0 + 1e-9 and round_ < _REPAIR_ROUNDS:
                repaired = True
                for node in range(k * steps, (k + 1) * steps + 1):
                    scale[node] = min(scale[node], scale[node] / segment_worst)
        if not repaired:
            break
    if worst > 1.0:
        for k in range(segments):
            durations[k] *= worst * (1.0 + 1e-12)
        for k in range(count):
            for j in range(dof):
                velocities[k, j] /= worst
                accelerations[k, j] /= worst * worst
