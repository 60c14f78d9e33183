"""
One servo tick, compiled: ``servo_step`` (``core/servo.py`` says what a tick does and why).

The whole tick runs here without the interpreter and without the GIL, so that a node's
executor can take the next command while the tick runs, and a tick at 1 kHz costs tens
of microseconds rather than hundreds. Its collision checks are the spheres' and the
hulls' (``collision``); where those cannot decide and the model has exact geometry
(python-fcl, which only Python reaches), the step stops at that check and says which
it is: the caller decides it exactly and calls again with the verdict, and the step,
which is deterministic, runs to the same check and goes on past it.

Calls ``collision``, ``frames``, ``linalg``, ``packing`` and ``codes``.
"""

import math

from ik_node.core import kernel_cache
from ik_node.core.kernel.codes import POSE
from ik_node.core.kernel.collision import collision_contact, collision_scratch, sure_contact
from ik_node.core.kernel.frames import jacobian, log_map, placed_frames
from ik_node.core.kernel.linalg import singular_value_decomposition
from ik_node.core.kernel.packing import model_views, world_views
from numba import njit
import numpy as np

kernel_cache.register()

# The statuses of a tick (``core/servo.py``'s STATUS_WORDS in this order).
OK, DECELERATING_FOR_SINGULARITY, HALTED_FOR_SINGULARITY = 0, 1, 2
DECELERATING_FOR_COLLISION, HALTED_FOR_COLLISION, JOINT_BOUND = 3, 4, 5
UNREACHABLE, STALE_COMMAND, PAUSED = 6, 7, 8
# The commands: none (come to rest), a pose target (position 3, rotation 9 row by row,
# the target's velocity 6), a tool twist (6), joint velocities (dof).
NO_COMMAND, POSE_COMMAND, TWIST_COMMAND, JOG_COMMAND = 0, 1, 2, 3
COMMAND_SIZE = 18
# The real limits, in this order (``ServoLimits``).
SERVO_LIMITS = ('period', 'acceleration', 'linear_speed', 'angular_speed',
                'slowdown_distance', 'singularity_slowdown', 'singularity_halt',
                'position_tolerance', 'orientation_tolerance')
# What a tick checks for collisions: nothing, the spheres (and hulls) alone, or the
# spheres with the exact geometry behind them.
NO_CHECK, SPHERE_CHECK, EXACT_CHECK = 0, 1, 2
# The collision checks of one tick, in the order they run: the look-ahead, its
# bisections for the free share, the next state. A verdict per check: unknown, or
# decided exactly (free or colliding).
LOOKAHEAD_STEPS = 5
SERVO_CHECKS = LOOKAHEAD_STEPS + 2
UNKNOWN, COLLIDES, FREE = -1, 0, 1
# How fast a pose target's error is closed [1/s]: the tool's commanded speed is the
# error times this, capped. A target moving at 0.1 m/s is followed 2 mm behind.
POSE_GAIN = 50.0
# Damping of the least-squares inverse near a singularity (Nakamura and Hanafusa): none
# while the smallest singular value is above _DAMPING_ZONE, rising to _MAX_DAMPING at a
# singular Jacobian, so steps stay bounded there.
_DAMPING_ZONE = 0.04
_MAX_DAMPING = 0.04
# A pose target farther than this [m, or rad] with the arm at rest below this joint
# speed [rad/s or m/s] is approached no further: UNREACHABLE.
_FAR = 1e-3
_STUCK_SPEED = 1e-3


@njit(cache=True, nogil=True)
def servo_step(chain, packed, packed_world, checking, rows, q, v, kind, command, limits,
               velocity_limit, lower, upper, stop_status, verdicts, out_q, out_v):
    """
    Write the next commanded state after (q, v); return (status, pending check).

    :param chain: the chain's kernel arrays (origins, axes, prismatic, tool)
    :param packed: the packed collision model; ``packed_world`` the packed world
    :param checking: NO_CHECK, SPHERE_CHECK or EXACT_CHECK
    :param rows: the twist rows the chain follows: 2 (planar), 3 (position) or 6
    :param q: (n,) the last commanded positions; ``v`` (n,) its velocities
    :param kind: NO_COMMAND, POSE_COMMAND, TWIST_COMMAND or JOG_COMMAND
    :param command: (max(COMMAND_SIZE, n),) the command's values
    :param limits: (SERVO_LIMITS,) reals; ``velocity_limit``, ``lower``, ``upper`` (n,)
    :param stop_status: the status while coming to rest without a command
    :param verdicts: (SERVO_CHECKS,) int8: the exact verdicts known so far, UNKNOWN elsewhere
    :param out_q: (n,) result positions; ``out_v`` (n,) result velocities
    :return: (status, -1) when done; (-1, k) when check k needs the exact verdict of
        the configuration in ``out_q``
    """
    dof = len(q)
    period, acceleration = limits[0], limits[1]
    work = _workspace(dof)
    frames, tip, local, jacobian_rows = work[0], work[1], work[2], work[3]
    desired, twist, moving, scratch = work[4], work[5], work[6], work[7]
    up, down, velocity, reach = work[8], work[9], work[10], work[11]
    origins, axes, prismatic, tool = chain
    placed_frames(origins, axes, prismatic, tool, q, frames, tip, local)
    jacobian(axes, prismatic, frames, tip, POSE, 1.0, jacobian_rows)
    status = OK
    closing_norm = -1.0  # of a pose target's closing twist: -1 for other commands
    if kind == NO_COMMAND:
        desired[:] = 0.0
        status = stop_status
    elif kind == JOG_COMMAND:
        for joint in range(dof):
            desired[joint] = command[joint] if math.isfinite(command[joint]) else 0.0
    else:
        factors = _factor(jacobian_rows, rows, work)
        condition = factors[0]
        if kind == POSE_COMMAND:
            closing_norm = _pose_twist(tip, command, rows, limits, twist, scratch)
            for row in range(6):
                moving[row] = command[12 + row]
                scratch[row] = moving[row] + twist[row]
            _capped_twist(scratch, rows, limits)
            _apply_inverse(work, factors, rows, scratch, desired)
            # No faster than each joint can brake from before the Newton step's end (plus
            # what the target's own motion asks): a far target is approached at full
            # speed and reached without overshoot, a moving one followed.
            for row in range(6):
                scratch[row] = twist[row] / POSE_GAIN
            _apply_inverse(work, factors, rows, scratch, up)
            _apply_inverse(work, factors, rows, moving, down)
            for joint in range(dof):
                reach[joint] = max(_braking_speed(abs(up[joint]), period, acceleration) +
                                   abs(down[joint]), 1e-12)
            _capped(desired, reach)
        else:
            for row in range(6):
                scratch[row] = command[row]
            _capped_twist(scratch, rows, limits)
            _apply_inverse(work, factors, rows, scratch, desired)
        scale, singular = _singularity_scale(chain, rows, q, condition, desired, limits, work)
        for joint in range(dof):
            desired[joint] *= scale
        if singular >= 0:
            status = singular
    _capped(desired, velocity_limit)
    # How fast each joint may move towards each bound and still stop before it.
    bound = False
    for joint in range(dof):
        up[joint] = _braking_speed(max(upper[joint] - q[joint], 0.0), period, acceleration)
        down[joint] = _braking_speed(max(q[joint] - lower[joint], 0.0), period, acceleration)
        cut = min(max(desired[joint], -down[joint]), up[joint])
        bound = bound or abs(cut - desired[joint]) > 1e-12
        desired[joint] = cut
    if bound and status == OK:
        status = JOINT_BOUND
    change = acceleration * period
    _accelerated(v, desired, change, velocity)
    blocked, pending = _collision_scale(chain, packed, packed_world, checking, q, velocity,
                                        limits, verdicts, work, out_q)
    if pending >= 0:
        return -1, pending
    _accelerated(v, velocity, change, desired)
    # The whole change's limit can leave one joint decelerating less than its bound
    # asks: that joint alone then brakes as hard as the limit allows, which always
    # suffices from a state on its braking curve.
    for joint in range(dof):
        fastest_up = max(up[joint], v[joint] - change)
        fastest_down = max(down[joint], -v[joint] - change)
        velocity[joint] = min(max(desired[joint], -fastest_down), fastest_up)
    if blocked >= 0:
        status = blocked
    # A state that starts beyond a bound (a measured seed) moves back, never jumps in.
    for joint in range(dof):
        out_q[joint] = min(max(q[joint] + velocity[joint] * period,
                               min(lower[joint], q[joint])), max(upper[joint], q[joint]))
    verdict = _verdict(chain, packed, packed_world, checking, out_q, SERVO_CHECKS - 1,
                       verdicts, work)
    if verdict == UNKNOWN:
        return -1, SERVO_CHECKS - 1
    if verdict == COLLIDES:
        for joint in range(dof):
            out_q[joint], out_v[joint] = q[joint], 0.0
        return HALTED_FOR_COLLISION, -1
    speed = 0.0
    for joint in range(dof):
        out_v[joint] = (out_q[joint] - q[joint]) / period
        speed += out_v[joint] * out_v[joint]
    # Stopped short of a pose target it is still far from: as near as it can be.
    if status == OK and closing_norm > POSE_GAIN * _FAR and math.sqrt(speed) < _STUCK_SPEED:
        status = UNREACHABLE
    return status, -1


@njit(cache=True, nogil=True)
def _workspace(dof):
    """Return a tick's working arrays, from one allocation of each kind."""
    matrices = np.empty((dof + 2, 4, 4))
    vectors = np.empty((9, max(dof, 6)))
    return (matrices[:dof], matrices[dof], matrices[dof + 1], np.empty((6, dof)),
            vectors[0, :dof], vectors[1, :6], vectors[2, :6], vectors[3, :6],
            vectors[4, :dof], vectors[5, :dof], vectors[6, :dof], vectors[7, :dof],
            np.empty((dof, 6)), np.empty((6, 6)), np.empty(6), vectors[8, :dof],
            np.empty((6, dof)), np.empty((dof, 4, 4)))


@njit(cache=True, nogil=True)
def _factor(jacobian_rows, rows, work):
    """
    Return (condition number, lambda^2 of the damped inverse) of J's first ``rows`` rows.

    Its factors go to work[12:15] (``singular_value_decomposition``); lambda rises from
    zero as the smallest singular value falls below _DAMPING_ZONE.
    """
    columns, rotations, singular = work[12][:, :rows], work[13][:rows, :rows], work[14][:rows]
    singular_value_decomposition(jacobian_rows[:rows], columns, rotations, singular)
    largest, smallest = np.max(singular), np.min(singular)
    damping = 0.0 if smallest >= _DAMPING_ZONE else \
        (1.0 - (smallest / _DAMPING_ZONE) ** 2) * _MAX_DAMPING ** 2
    return (np.inf if smallest <= 0.0 else largest / smallest), damping


@njit(cache=True, nogil=True)
def _apply_inverse(work, factors, rows, twist, out):
    """
    Write J^T (J J^T + lambda^2 I)^-1 twist, from the factors of ``_factor``.

    With J = V diag(s) U^T and W = U diag(s): W diag(1 / (s^2 + lambda^2)) V^T twist.
    """
    columns, rotations, singular = work[12], work[13], work[14]
    damping = factors[1]
    out[:] = 0.0
    for j in range(rows):
        denominator = singular[j] * singular[j] + damping
        if denominator <= 0.0:
            continue  # a zero singular value, undamped: no motion along it
        along = 0.0
        for row in range(rows):
            along += rotations[row, j] * twist[row]
        along /= denominator
        for joint in range(len(out)):
            out[joint] += columns[joint, j] * along


@njit(cache=True, nogil=True)
def _singularity_scale(chain, rows, q, now, desired, limits, work):
    """
    Return (speed scale, status or -1) for a step towards or away from a singularity.

    Only a step that raises the condition number (``now``: the present one) is slowed:
    from ``singularity_slowdown`` down to zero at ``singularity_halt``. (It refactors J
    at the step's end: call it after the last ``_apply_inverse`` of a tick.)
    """
    slowdown, halt = limits[5], limits[6]
    if now <= slowdown or not np.any(desired):
        return 1.0, -1
    ahead = work[15]
    for joint in range(len(q)):
        ahead[joint] = q[joint] + desired[joint] * limits[0]
    origins, axes, prismatic, tool = chain
    frames, jacobian_rows = work[17], work[16]
    placed_frames(origins, axes, prismatic, tool, ahead, frames, work[1], work[2])
    jacobian(axes, prismatic, frames, work[1], POSE, 1.0, jacobian_rows)
    if _factor(jacobian_rows, rows, work)[0] <= now:
        return 1.0, -1
    scale = (halt - now) / (halt - slowdown)
    if scale <= 0.0:
        return 0.0, HALTED_FOR_SINGULARITY
    return min(scale, 1.0), DECELERATING_FOR_SINGULARITY


@njit(cache=True, nogil=True)
def _pose_twist(tip, command, rows, limits, out, rotation):
    """
    Write the twist that closes a pose target's error (zero within the tolerances).

    :return: the norm of its first ``rows`` rows
    """
    goal = np.empty((3, 3))
    for row in range(3):
        out[row] = command[row] - tip[row, 3]
        for column in range(3):
            goal[row, column] = command[3 + 3 * row + column]
    angle = log_map(goal, tip, rotation)
    out[3], out[4], out[5] = rotation[0], rotation[1], rotation[2]
    distance = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2)
    if distance <= limits[7] and angle <= limits[8]:
        out[:] = 0.0
        return 0.0
    total = 0.0
    for row in range(6):
        out[row] *= POSE_GAIN
        if row < rows:
            total += out[row] * out[row]
    return math.sqrt(total)


@njit(cache=True, nogil=True)
def _capped_twist(twist, rows, limits):
    """Scale a whole twist down (its direction kept) to the tool's speeds in the rows followed."""
    # An unfollowed row (2 rows: planar, 3: position) must not slow the rest (it did 50-fold).
    linear = math.sqrt(twist[0] ** 2 + twist[1] ** 2 + (twist[2] ** 2 if rows > 2 else 0.0))
    angular = math.sqrt(twist[3] ** 2 + twist[4] ** 2 + twist[5] ** 2) if rows > 3 else 0.0
    scale = 1.0
    if linear > 0.0:
        scale = min(scale, limits[2] / linear)
    if angular > 0.0:
        scale = min(scale, limits[3] / angular)
    for row in range(6):
        twist[row] *= scale


@njit(cache=True, nogil=True)
def _capped(velocity, limit):
    """Scale a whole joint velocity down (its direction kept) to per-joint limits."""
    ratio = 0.0
    for joint in range(len(velocity)):
        ratio = max(ratio, abs(velocity[joint]) / limit[joint])
    if ratio > 1.0:
        for joint in range(len(velocity)):
            velocity[joint] /= ratio


@njit(cache=True, nogil=True)
def _braking_speed(room, period, acceleration):
    """
    Return the largest speed from which a joint stops within ``room``, tick by tick.

    Moving at v and slowing by c = a dt a tick, a joint covers dt (v + (v - c) + ...)
    before it rests: dt c m (m + 1) / 2 from v = m c, and between two such speeds the
    distance grows linearly. Inverting that exactly keeps each tick's speed on the curve
    one tick's deceleration below the last.
    """
    if room == math.inf:
        return math.inf  # an unbounded joint (continuous): inf / inf made every speed NaN
    step = acceleration * period
    whole = math.floor(0.5 * (math.sqrt(1.0 + 8.0 * room / (period * step)) - 1.0))
    return room / (period * (whole + 1.0)) + 0.5 * step * whole


@njit(cache=True, nogil=True)
def _accelerated(previous, desired, largest_change, out):
    """Write a move from ``previous`` towards ``desired``: at most ``largest_change`` a joint."""
    ratio = 0.0
    for joint in range(len(previous)):
        ratio = max(ratio, abs(desired[joint] - previous[joint]) / largest_change)
    share = 1.0 / ratio if ratio > 1.0 else 1.0
    for joint in range(len(previous)):
        out[joint] = previous[joint] + (desired[joint] - previous[joint]) * share


@njit(cache=True, nogil=True)
def _verdict(chain, packed, packed_world, checking, q, check, verdicts, work):
    """
    Return FREE, COLLIDES, or UNKNOWN where only the exact geometry can tell (check ``check``).

    Spheres apart: the links are. Spheres touching: a sure contact (``sure_contact``),
    or a model without exact geometry, collides; otherwise the verdict given, if any.
    """
    if checking == NO_CHECK:
        return FREE
    collision, world = model_views(packed), world_views(packed_world)
    origins, axes, prismatic, tool = chain
    frames, tip, local = work[17], work[1], work[2]
    placed_frames(origins, axes, prismatic, tool, q, frames, tip, local)
    scratch = collision_scratch(collision)
    contact = np.zeros(2, dtype=np.int64)
    if not collision_contact(collision, world, frames, scratch, contact):
        return FREE
    if checking == SPHERE_CHECK or sure_contact(collision, world, frames, scratch, contact):
        return COLLIDES
    return verdicts[check]


@njit(cache=True, nogil=True)
def _collision_scale(chain, packed, packed_world, checking, q, velocity, limits, verdicts,
                     work, out_q):
    """
    Cut ``velocity`` to the free share of its look-ahead; return (status or -1, pending check).

    The look-ahead is the state the velocity reaches in ``slowdown_distance`` of tool
    travel at the tool's full speed, and at least as far as the arm needs to stop at the
    acceleration limit, so that the slowdown it asks can be kept; its free share is
    found by bisection. A check that needs the exact verdict leaves its configuration
    in ``out_q`` and its number as the pending check.
    """
    period, acceleration, linear_speed, distance = limits[0], limits[1], limits[2], limits[4]
    if checking == NO_CHECK or not np.any(velocity) or distance <= 0.0:
        return -1, -1
    fastest = 0.0
    for joint in range(len(q)):
        fastest = max(fastest, abs(velocity[joint]))
    horizon = max(distance / linear_speed, fastest / acceleration + period)
    free, blocked = 0.0, 1.0
    for check in range(LOOKAHEAD_STEPS + 1):
        share = 1.0 if check == 0 else 0.5 * (free + blocked)
        for joint in range(len(q)):
            out_q[joint] = q[joint] + velocity[joint] * horizon * share
        verdict = _verdict(chain, packed, packed_world, checking, out_q, check, verdicts, work)
        if verdict == UNKNOWN:
            return -1, check
        if check == 0 and verdict == FREE:
            return -1, -1
        if check > 0:
            if verdict == FREE:
                free = share
            else:
                blocked = share
    if free <= 0.0:
        velocity[:] = 0.0
        return HALTED_FOR_COLLISION, -1
    for joint in range(len(q)):
        velocity[joint] *= free
    return DECELERATING_FOR_COLLISION, -1
