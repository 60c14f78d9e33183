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

Each tick returns a status code; ``STATUS_WORDS`` names them. The tick's arithmetic is
compiled (``kernel/servo.py``) and runs without the GIL; this module packs its inputs
once per command and decides exactly, with python-fcl, the few checks the spheres cannot.
"""

from dataclasses import dataclass
from functools import cached_property

from ik_node.core import kernel
from ik_node.core.kernel.servo import (COLLIDES, COMMAND_SIZE, DECELERATING_FOR_COLLISION,
                                       DECELERATING_FOR_SINGULARITY, EXACT_CHECK, FREE,
                                       HALTED_FOR_COLLISION, HALTED_FOR_SINGULARITY,
                                       JOG_COMMAND, JOINT_BOUND, NO_CHECK, NO_COMMAND, OK,
                                       PAUSED, POSE_COMMAND, POSE_GAIN, SERVO_CHECKS,
                                       SPHERE_CHECK, STALE_COMMAND, TWIST_COMMAND, UNKNOWN,
                                       UNREACHABLE)
from ik_node.core.rotations import rotation_error
import numpy as np

__all__ = ['DECELERATING_FOR_COLLISION', 'DECELERATING_FOR_SINGULARITY', 'HALTED_FOR_COLLISION',
           'HALTED_FOR_SINGULARITY', 'JointJog', 'JOINT_BOUND', 'moving_target', 'OK', 'PAUSED',
           'PoseTarget', 'POSE_GAIN', 'servo_tick', 'ServoLimits', 'ServoState',
           'STALE_COMMAND', 'STATUS_WORDS', 'Twist', 'UNREACHABLE']

#: The status codes in words, as ``servo_status`` says them (the kernel's codes, in order).
STATUS_WORDS = ('ok', 'decelerating_for_singularity', 'halted_for_singularity',
                'decelerating_for_collision', 'halted_for_collision', 'joint_bound',
                'unreachable', 'stale_command', 'paused')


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

    @cached_property
    def packed(self):
        """Return the kernel's (kind, values): packed once, however many ticks it is in force."""
        values = np.zeros(COMMAND_SIZE)
        values[:3], values[3:12] = self.position, np.asarray(self.rotation).ravel()
        if self.velocity is not None:
            values[12:18] = self.velocity
        return POSE_COMMAND, values


@dataclass(frozen=True)
class Twist:
    """The tool's velocity in the base frame: (3,) linear [m/s], (3,) angular [rad/s]."""

    linear: np.ndarray
    angular: np.ndarray

    @cached_property
    def packed(self):
        """Return the kernel's (kind, values)."""
        values = np.zeros(COMMAND_SIZE)
        values[:3], values[3:6] = self.linear, self.angular
        return TWIST_COMMAND, values


@dataclass(frozen=True)
class JointJog:
    """(dof,) joint velocities [rad/s or m/s]; 0 for joints not jogged."""

    velocities: np.ndarray

    @cached_property
    def packed(self):
        """Return the kernel's (kind, values)."""
        velocities = np.asarray(self.velocities, dtype=float)
        values = np.zeros(max(COMMAND_SIZE, len(velocities)))
        values[:len(velocities)] = velocities
        return JOG_COMMAND, values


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
        middle = 0.5 * (np.where(chain.limited, chain.lower, 0.0) +
                        np.where(chain.limited, chain.upper, 0.0))
        # A range narrower than twice the margin keeps its middle.
        lower, upper = np.minimum(lower, middle), np.maximum(upper, middle)
        return cls(1.0 / rate, velocity, acceleration, linear_speed, angular_speed, lower,
                   upper, slowdown_distance, singularity_slowdown, singularity_halt,
                   position_tolerance, orientation_tolerance)

    @cached_property
    def kernel_arrays(self):
        """Return the kernel's (reals in ``kernel.SERVO_LIMITS`` order, velocity, lower, upper)."""
        reals = np.array([float(getattr(self, name)) for name in kernel.SERVO_LIMITS])
        return tuple([reals] + [np.ascontiguousarray(values, dtype=float)
                                for values in (self.velocity, self.lower, self.upper)])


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


_NO_COMMAND = (NO_COMMAND, np.zeros(COMMAND_SIZE))


def servo_tick(solver, state, command, limits, stop_status=STALE_COMMAND):
    """
    Return the next commanded state and its status code.

    One call of the compiled tick (``kernel.servo_step``); where its spheres touch and
    only the exact geometry can tell, that check is decided here (``exactly_free``) and
    the tick is run again with the verdict, at most once per check.

    :param solver: the ``Solver`` of the robot model (chain, collision model, world)
    :param state: the last commanded ``ServoState``
    :param command: ``PoseTarget``, ``Twist`` or ``JointJog``; None to come to rest
    :param limits: ``ServoLimits``
    :param stop_status: the status while coming to rest without a command
    :return: (``ServoState``, status code)
    :raises FloatingPointError: the tick's state came out not finite (a state or limits
        that are not numbers): nothing is commanded
    """
    chain = solver.chain
    kind, values = _NO_COMMAND if command is None else command.packed
    # The packed jog is padded to the command's size: the jog itself must fit the chain.
    if kind == JOG_COMMAND and len(command.velocities) != chain.dof:
        raise ValueError(f'a joint jog of {len(command.velocities)} joints for a chain of '
                         f'{chain.dof}')
    checking = NO_CHECK if not solver.checking else (
        EXACT_CHECK if solver.collision.exact is not None else SPHERE_CHECK)
    q = np.ascontiguousarray(state.positions, dtype=float)
    v = np.ascontiguousarray(state.velocities, dtype=float)
    positions, velocities = np.empty(chain.dof), np.empty(chain.dof)
    verdicts = np.full(SERVO_CHECKS, UNKNOWN, dtype=np.int8)
    reals, velocity, lower, upper = limits.kernel_arrays
    while True:
        status, pending = kernel.servo_step(
            chain.kernel_arrays, *solver.kernel_model, checking, _task_rows(chain), q, v,
            kind, values, reals, velocity, lower, upper, stop_status, verdicts, positions,
            velocities)
        if pending < 0:
            if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))):
                # Never a command that is not a number: the node's tick holds the arm.
                raise FloatingPointError(f'a servo tick came out not finite: positions '
                                         f'{positions.tolist()}, velocities '
                                         f'{velocities.tolist()}')
            return ServoState(positions, velocities), status
        verdicts[pending] = FREE if solver.exactly_free(positions) else COLLIDES


def _task_rows(chain):
    """Return how many twist rows a chain can follow: six for a spatial arm of six joints."""
    if chain.planar:
        return 2
    return 6 if chain.dof >= 6 else 3
