"""
One servo tick as arithmetic, without ROS (MoveIt Servo's ``getNextJointState``).

The last commanded state and the command in force in, the next commanded state and why
out.

A tick is a damped Newton step from the last *commanded* state (never from a measured
one, so nothing drifts): the command becomes a tool twist (a pose target's error, scaled
and capped; a twist as given; a joint jog as joint velocities), the damped least-squares
inverse of the Jacobian turns it into joint velocities, and every limit is enforced where
the velocity is made, scaling the whole step so that its direction is kept:

1. singularities: past ``singularity_slowdown`` (the Jacobian's condition number) the
   speed falls to zero at ``singularity_halt``, but only for a step that would raise the
   condition number: moving away is at full speed;
2. the joints' velocity limits, then their position limits minus ``margin``: a joint's
   outward speed is what it can brake from before its margin (a joint at its margin stops
   moving outward, the others go on);
3. the acceleration limit, on the change of the whole velocity;
4. obstacles: the state the step would reach in ``slowdown_distance`` of tool travel at
   full speed is checked (self, obstacles, cloud: the collision model's real check); where
   it collides, the speed is cut to the free share of that look-ahead, so the arm slows to
   zero at contact and a step away from the contact is never slowed. A next state that
   collides is never commanded: the arm holds.

Each tick returns a status code; ``STATUS_WORDS`` names them.
"""

from dataclasses import dataclass

from ik_node.core.kinematics import kinematics
from ik_node.core.rotations import rotation_error
import numpy as np

__all__ = ['JointJog', 'moving_target', 'PoseTarget', 'servo_tick', 'ServoLimits', 'ServoState',
           'STATUS_WORDS', 'Twist']

OK, DECELERATING_FOR_SINGULARITY, HALTED_FOR_SINGULARITY = 0, 1, 2
DECELERATING_FOR_COLLISION, HALTED_FOR_COLLISION, JOINT_BOUND = 3, 4, 5
UNREACHABLE, STALE_COMMAND, PAUSED = 6, 7, 8
#: The status codes in words, as ``servo_status`` says them.
STATUS_WORDS = ('ok', 'decelerating_for_singularity', 'halted_for_singularity',
                'decelerating_for_collision', 'halted_for_collision', 'joint_bound',
                'unreachable', 'stale_command', 'paused')
#: How fast a pose target's error is closed, in [1/s]: the tool's commanded speed is the
#: error times this, capped. A target moving at 0.1 m/s is followed 2 mm behind.
POSE_GAIN = 50.0
#: Damping of the least-squares inverse near a singularity (Nakamura and Hanafusa): none
#: while the smallest singular value is above ``_DAMPING_ZONE``, rising to
#: ``_MAX_DAMPING`` at a singular Jacobian, so steps stay bounded there.
_DAMPING_ZONE = 0.04
_MAX_DAMPING = 0.04
#: Bisections of the collision look-ahead for its free share.
_LOOKAHEAD_STEPS = 5
#: A pose target farther than this [m, or rad] with the arm at rest below this joint
#: speed [rad/s or m/s] is approached no further: ``unreachable``.
_FAR = 1e-3
_STUCK_SPEED = 1e-3


@dataclass(frozen=True)
class ServoState:
    """A commanded state: (dof,) positions [rad or m] and velocities [rad/s or m/s]."""

    positions: np.ndarray
    velocities: np.ndarray


@dataclass(frozen=True)
class PoseTarget:
    """
    The tool's target, in the base frame.

    :param position: (3,) [m]
    :param rotation: (3, 3)
    :param velocity: (6,) how the target moves (linear [m/s], angular [rad/s]), fed forward
        so that a moving target is followed, not trailed; None: it stands still
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray = None


@dataclass(frozen=True)
class Twist:
    """The tool's velocity in the base frame: (3,) linear [m/s], (3,) angular [rad/s]."""

    linear: np.ndarray
    angular: np.ndarray


@dataclass(frozen=True)
class JointJog:
    """(dof,) joint velocities [rad/s or m/s]; 0 for joints not jogged."""

    velocities: np.ndarray


@dataclass(frozen=True)
class ServoLimits:
    """
    What every tick keeps to.

    :param period: the nominal tick [s] (the controller's view of a step)
    :param velocity: (dof,) joint velocity limits [rad/s or m/s], scaling included
    :param acceleration: joint acceleration limit [rad/s^2 or m/s^2]
    :param linear_speed: the tool's largest speed [m/s]
    :param angular_speed: the tool's largest angular speed [rad/s]
    :param lower: (dof,) lower position limits, the margin included [rad or m]
    :param upper: (dof,) upper position limits, the margin included
    :param slowdown_distance: tool travel over which an obstacle ahead slows the arm [m]
    :param singularity_slowdown: condition number where the slowdown begins
    :param singularity_halt: condition number where motion towards a singularity stops
    :param position_tolerance: a pose target this near is met [m]
    :param orientation_tolerance: [rad]
    """

    period: float
    velocity: np.ndarray
    acceleration: float
    linear_speed: float
    angular_speed: float
    lower: np.ndarray
    upper: np.ndarray
    slowdown_distance: float
    singularity_slowdown: float
    singularity_halt: float
    position_tolerance: float
    orientation_tolerance: float

    @classmethod
    def for_chain(cls, chain, rate=250.0, velocity_scaling=1.0, default_velocity=1.0,
                  acceleration=5.0, linear_speed=0.5, angular_speed=1.0, margin=0.05,
                  slowdown_distance=0.1, singularity_slowdown=40.0, singularity_halt=80.0,
                  position_tolerance=1e-4, orientation_tolerance=1e-3):
        """
        Return a chain's limits for ticks at ``rate`` [Hz].

        Its URDF velocities (``default_velocity`` where it has none) times
        ``velocity_scaling``; its position limits less ``margin``.
        """
        velocity = np.where(np.isnan(chain.velocity_limits), default_velocity,
                            chain.velocity_limits) * velocity_scaling
        lower, upper = chain.lower + margin, chain.upper - margin
        middle = np.where(chain.limited, 0.5 * (chain.lower + chain.upper), 0.0)
        # A range narrower than twice the margin keeps its middle.
        lower, upper = np.minimum(lower, middle), np.maximum(upper, middle)
        return cls(1.0 / rate, velocity, acceleration, linear_speed, angular_speed, lower,
                   upper, slowdown_distance, singularity_slowdown, singularity_halt,
                   position_tolerance, orientation_tolerance)


def moving_target(previous, target, seconds, limits):
    """
    Return ``target`` with the velocity its change from ``previous`` shows (fed forward).

    A change faster than twice the tool's speed limits is a jump, not a motion: the target
    is taken as standing still (approached, not chased).

    :param previous: the ``PoseTarget`` before, or None
    :param seconds: the time between the two [s]
    """
    if previous is None or not seconds > 0.0:
        return target
    linear = (target.position - previous.position) / seconds
    angular = rotation_error(previous.rotation, target.rotation) / seconds
    if np.linalg.norm(linear) > 2.0 * limits.linear_speed or \
            np.linalg.norm(angular) > 2.0 * limits.angular_speed:
        return target
    return PoseTarget(target.position, target.rotation, np.concatenate([linear, angular]))


def servo_tick(solver, state, command, limits, stop_status=STALE_COMMAND):
    """
    Return the next commanded state and its status code.

    :param solver: the ``Solver`` of the robot model (chain, collision model, world)
    :param state: the last commanded ``ServoState``
    :param command: ``PoseTarget``, ``Twist`` or ``JointJog``; None to come to rest
    :param limits: ``ServoLimits``
    :param stop_status: the status while coming to rest without a command
    :return: (``ServoState``, status code)
    """
    chain = solver.chain
    q, v = state.positions, state.velocities
    rows = _task_rows(chain)
    tool, jacobian = kinematics(chain, q)
    jacobian = jacobian[rows]
    status = OK
    reached_for = None
    if command is None:
        desired, status = np.zeros(chain.dof), stop_status
    elif isinstance(command, JointJog):
        desired = np.nan_to_num(np.asarray(command.velocities, dtype=float))
    else:
        inverse, condition = _damped_inverse(jacobian)
        if isinstance(command, PoseTarget):
            closing = _pose_twist(tool, command, limits)
            reached_for = closing
            moving = np.zeros(6) if command.velocity is None else command.velocity
            desired = inverse @ _capped_twist(moving + closing, limits)[rows]
            # No faster than each joint can brake from before the Newton step's end (plus
            # what the target's own motion asks): a far target is approached at full
            # speed and reached without overshoot, a moving one followed.
            to_go = np.abs(inverse @ (closing[rows] / POSE_GAIN))
            desired = _capped(desired, np.maximum(_braking_speed(to_go, limits) +
                                                  np.abs(inverse @ moving[rows]), 1e-12))
        else:
            desired = inverse @ _capped_twist(np.concatenate([command.linear,
                                                              command.angular]), limits)[rows]
        scale, singular = _singularity_scale(chain, rows, q, condition, desired, limits)
        desired *= scale
        status = singular or status
    desired = _capped(desired, limits.velocity)
    # How fast each joint may move towards each bound and still stop before it.
    up = _braking_speed(np.maximum(limits.upper - q, 0.0), limits)
    down = _braking_speed(np.maximum(q - limits.lower, 0.0), limits)
    cut = np.clip(desired, -down, up)
    if np.any(np.abs(cut - desired) > 1e-12) and status == OK:
        status = JOINT_BOUND
    change = limits.acceleration * limits.period
    velocity = _accelerated(v, cut, change)
    velocity, blocked = _collision_scale(solver, q, velocity, limits)
    velocity = _braked(v, _accelerated(v, velocity, change), up, down, change)
    if blocked is not None:
        status = blocked
    # A state that starts beyond a bound (a measured seed) moves back, never jumps in.
    positions = np.clip(q + velocity * limits.period, np.minimum(limits.lower, q),
                        np.maximum(limits.upper, q))
    if not _free(solver, positions):
        return ServoState(q.copy(), np.zeros(chain.dof)), HALTED_FOR_COLLISION
    velocity = (positions - q) / limits.period
    # Stopped short of a pose target it is still far from: as near as it can be.
    if reached_for is not None and status == OK and \
            np.linalg.norm(reached_for[rows]) > POSE_GAIN * _FAR and \
            np.linalg.norm(velocity) < _STUCK_SPEED:
        status = UNREACHABLE
    return ServoState(positions, velocity), status


def _task_rows(chain):
    """Return the twist rows a chain can follow: all six for a spatial arm of six joints."""
    if chain.planar:
        return np.array([0, 1])
    return np.arange(6) if chain.dof >= 6 else np.arange(3)


def _pose_twist(tool, target, limits):
    """Return the twist that closes a pose target's error (zero within the tolerances)."""
    linear = target.position - tool[:3, 3]
    angular = rotation_error(tool[:3, :3], target.rotation)
    if np.linalg.norm(linear) <= limits.position_tolerance and \
            np.linalg.norm(angular) <= limits.orientation_tolerance:
        return np.zeros(6)
    return POSE_GAIN * np.concatenate([linear, angular])


def _capped_twist(twist, limits):
    """Scale a whole twist down (its direction kept) to the tool's linear and angular speeds."""
    linear, angular = np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:])
    scale = min(1.0, limits.linear_speed / linear if linear > 0.0 else 1.0,
                limits.angular_speed / angular if angular > 0.0 else 1.0)
    return twist * scale


def _damped_inverse(jacobian):
    """
    Return J^T (J J^T + lambda^2 I)^-1 and J's condition number.

    lambda rises from zero as the smallest singular value falls below ``_DAMPING_ZONE``.
    """
    values = np.linalg.svd(jacobian, compute_uv=False)
    smallest = values[-1]
    damping = 0.0 if smallest >= _DAMPING_ZONE else \
        (1.0 - (smallest / _DAMPING_ZONE) ** 2) * _MAX_DAMPING ** 2
    gram = jacobian @ jacobian.T + damping * np.eye(len(jacobian))
    condition = np.inf if smallest <= 0.0 else values[0] / smallest
    return jacobian.T @ np.linalg.inv(gram), condition


def _condition(jacobian):
    values = np.linalg.svd(jacobian, compute_uv=False)
    return np.inf if values[-1] <= 0.0 else values[0] / values[-1]


def _singularity_scale(chain, rows, q, now, desired, limits):
    """
    Return (speed scale, status or None) for a step towards or away from a singularity.

    Only a step that raises the condition number (``now``: the present one) is slowed:
    from ``singularity_slowdown`` down to zero at ``singularity_halt``.
    """
    if now <= limits.singularity_slowdown or not np.any(desired):
        return 1.0, None
    ahead = _condition(kinematics(chain, q + desired * limits.period)[1][rows])
    if ahead <= now:
        return 1.0, None
    scale = (limits.singularity_halt - now) / (limits.singularity_halt -
                                               limits.singularity_slowdown)
    if scale <= 0.0:
        return 0.0, HALTED_FOR_SINGULARITY
    return min(scale, 1.0), DECELERATING_FOR_SINGULARITY


def _capped(velocity, limits):
    """Scale a whole joint velocity down (its direction kept) to the joints' limits."""
    ratio = np.max(np.abs(velocity) / limits, initial=0.0)
    return velocity / ratio if ratio > 1.0 else velocity


def _braked(previous, velocity, up, down, change):
    """
    Keep each joint on its braking curve after the whole velocity's acceleration limit.

    A joint may move towards a bound no faster than it can stop from before it, at the
    acceleration limit (``up``, ``down``: ``_braking_speed``). Scaling the whole change
    keeps its direction, and so can leave one joint decelerating less than its bound asks;
    that joint alone then brakes as hard as the limit allows (``change`` a tick), which
    always suffices from a state on the curve (each tick's curve speed is at least the
    last one's less a tick's deceleration).
    """
    return np.clip(velocity, -np.maximum(down, -previous - change),
                   np.maximum(up, previous - change))


def _braking_speed(room, limits):
    """
    Return the largest speed from which a joint stops within ``room``, tick by tick.

    Moving at v and slowing by c = a dt a tick, a joint covers dt (v + (v - c) + ...)
    before it rests: dt c m (m + 1) / 2 from v = m c, and between two such speeds the
    distance grows linearly. Inverting that exactly keeps each tick's speed on the curve
    one tick's deceleration below the last (``_braked``).
    """
    dt = limits.period
    step = limits.acceleration * dt
    whole = np.floor(0.5 * (np.sqrt(1.0 + 8.0 * room / (dt * step)) - 1.0))
    return room / (dt * (whole + 1.0)) + 0.5 * step * whole


def _accelerated(previous, desired, largest_change):
    """Move from ``previous`` towards ``desired``, at most ``largest_change`` a joint, in line."""
    change = desired - previous
    ratio = np.max(np.abs(change), initial=0.0) / largest_change
    return previous + (change / ratio if ratio > 1.0 else change)


def _free(solver, positions):
    """Tell whether a configuration is free: the real geometry where the spheres touch."""
    if not solver.checking:
        return True
    collision = solver.collision
    if collision is not None and collision.exact is not None:
        return solver.exactly_free(positions)
    return solver.collisions(positions[None])[0] is None


def _collision_scale(solver, q, velocity, limits):
    """
    Return (velocity, status or None): the speed cut to the free share of the look-ahead.

    The look-ahead is the state the velocity reaches in ``slowdown_distance`` of tool
    travel at the tool's full speed; its free share is found by bisection.
    """
    if not solver.checking or not np.any(velocity) or limits.slowdown_distance <= 0.0:
        return velocity, None
    # At least as far ahead as the arm needs to stop at the acceleration limit, so that
    # the slowdown it asks can be kept.
    horizon = max(limits.slowdown_distance / limits.linear_speed,
                  np.max(np.abs(velocity)) / limits.acceleration + limits.period)
    if _free(solver, q + velocity * horizon):
        return velocity, None
    free, blocked = 0.0, 1.0
    for _ in range(_LOOKAHEAD_STEPS):
        middle = 0.5 * (free + blocked)
        if _free(solver, q + velocity * horizon * middle):
            free = middle
        else:
            blocked = middle
    if free <= 0.0:
        return np.zeros_like(velocity), HALTED_FOR_COLLISION
    return velocity * free, DECELERATING_FOR_COLLISION
