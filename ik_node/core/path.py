"""
Cartesian paths: waypoints in, a timed joint path without joint-space jumps out.

``solve_path`` runs the road MoveIt's GetCartesianPath runs, and holds where it slips:

1. The tool path starts at the seed's tool pose and visits every waypoint: positions
   are interpolated linearly, orientations by slerp, so that no step is longer than
   ``max_step`` or turns more than ``max_rotation_step``; each waypoint is a point.
2. Each point is solved from the previous point's answer, holding its posture in the
   null space of redundant chains (``kernel.solve_path_points``). An answer that moves
   any joint further than its jump threshold is never taken, restarts included: the
   path ends before such a point, or before a point that cannot be met, and says why.
3. Optionally, MoveIt's relative check cuts the path before the first step longer
   than ``jump_factor`` times the mean step.
4. The joint path is timed time-optimally within every joint's velocity and
   acceleration limits (and a jerk limit, if set), all scaled, from rest to rest, on
   the natural cubic spline through its points; each point gets a position, velocity
   and acceleration, and the quintic curve a controller runs between two such points
   keeps the limits too (``kernel.time_path``). Where the fastest timing's acceleration
   switches between two points, no quintic follows it: the trajectory gets points of
   the spline there (``Trajectory``; the path's own points are among them).

The trajectory's first point is the seed itself, at t = 0. ``fraction`` is MoveIt's:
each waypoint's segment counts 1 / (number of waypoints), a partly solved segment its
solved share.
"""

from dataclasses import dataclass
import math
import time

from ik_node.core import kernel
from ik_node.core.errors import GoalError
from ik_node.core.kinematics import forward_kinematics
from ik_node.core.limits import MAX_PATH_POINTS
from ik_node.core.rotations import matrix_to_quaternion
from ik_node.core.settings import PathSettings
import numpy as np

__all__ = ['controller_curve', 'interpolate', 'PATH_REASONS', 'PathResult', 'PathSettings',
           'solve_path', 'timing_limits', 'Trajectory']

#: Why a path ended, with words for people.
PATH_REASONS = {
    'complete': 'every point of the path solved',
    'jump': 'stopped before a point that only a joint-space jump beyond the threshold meets '
            '(a branch flip, or a turn near a singularity too fast for the threshold)',
    'relative_jump': 'stopped before a joint-space step longer than jump_factor times the '
                     'mean step',
    'unreachable': 'stopped before a point out of reach',
    'joint_limits': 'stopped before a point the joint limits block',
    'time_budget': 'stopped: the time budget of the path ran out',
    'collision': 'stopped before a point that only answers in collision meet',
}
# MoveIt's relative jump check needs this many steps for a meaningful mean.
_MIN_STEPS_FOR_RELATIVE_CHECK = 10
# A point met only beyond the jump threshold is approached in halved steps, at most
# this many times (down to max_step / 64).
_HALVINGS = 6


@dataclass(frozen=True, eq=False)
class Trajectory:
    """
    The timed trajectory a controller runs: the path's points and those the timing adds.

    :param times: (m,) time from start of each point in [s]; 0 for the first
    :param positions: (m, dof) joint positions; the rows ``path_rows`` are the path's
        points, the others lie on the natural spline through them
    :param velocities: (m, dof) joint velocities in [rad/s] or [m/s]
    :param accelerations: (m, dof) joint accelerations in [rad/s^2] or [m/s^2]
    :param path_rows: (points,) the row of each path point
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    path_rows: np.ndarray

    def __len__(self):
        """Return the number of trajectory points."""
        return len(self.times)


@dataclass(frozen=True, eq=False)
class PathResult:
    """
    The outcome of a path solve: a value, never an exception.

    :param positions: (points, dof) joint positions; row 0 is the seed
    :param trajectory: ``Trajectory`` through the points, what a controller runs
    :param fraction: share of the path achieved, 0 .. 1, as MoveIt defines it
    :param reason: a key of ``PATH_REASONS``
    :param tool_points: (points, 2 or 3) the tool positions the rows meet (the seed's
        tool position first)
    :param tool_orientations: (points, 4) the tool quaternions (x, y, z, w) the rows
        meet, for pose paths; None for position paths
    :param largest_step: largest change of any joint between consecutive points, in [rad]
        or [m]
    :param iterations: Newton iterations over all points
    :param solve_time: wall time of the solve, timing included, in [s]
    :param position_error: position error of the closest configuration of the point that
        ended the path, in [m]; 0 for a complete path
    :param contact: the two things of the collision that ended the path (reason
        ``collision``), else empty
    """

    positions: np.ndarray
    trajectory: Trajectory
    fraction: float
    reason: str
    tool_points: np.ndarray
    tool_orientations: object
    largest_step: float
    iterations: int
    solve_time: float
    position_error: float = 0.0
    contact: tuple = ()

    @property
    def complete(self):
        """Tell whether the whole path was achieved."""
        return self.reason == 'complete'

    @property
    def message(self):
        """Return the reason in words."""
        if self.contact:
            return f'{PATH_REASONS[self.reason]} ({" / ".join(self.contact)})'
        return PATH_REASONS[self.reason]

    @property
    def times(self):
        """Return the (points,) time from start of each path point in [s]."""
        return self.trajectory.times[self.trajectory.path_rows]

    @property
    def velocities(self):
        """Return the (points, dof) joint velocities at the path points."""
        return self.trajectory.velocities[self.trajectory.path_rows]

    @property
    def accelerations(self):
        """Return the (points, dof) joint accelerations at the path points."""
        return self.trajectory.accelerations[self.trajectory.path_rows]

    def __len__(self):
        """Return the number of path points, the seed included."""
        return len(self.positions)


def interpolate(start_position, start_quaternion, positions, quaternions, max_step,
                max_rotation_step):
    """
    Return the points of a tool path from a start through waypoints, no step too long.

    Segment i runs from waypoint i - 1 (the start for i = 0) to waypoint i in
    n_i = max(ceil(distance / max_step), ceil(angle / max_rotation_step)) equal steps;
    its points are at k / n_i, k = 1 .. n_i, so the waypoint itself is the last. A
    segment of no length has no points.

    :param start_position: (2,) or (3,) start in [m]
    :param start_quaternion: (4,) start orientation (x, y, z, w), or None for position paths
    :param positions: (count, 2 or 3) waypoints in [m]
    :param quaternions: (count, 4) waypoint orientations, or None
    :param max_step: in [m]
    :param max_rotation_step: in [rad]
    :return: (points (m, 2 or 3), point quaternions (m, 4) or None, segment of each point
        (m,), step of each point within its segment, 1-based (m,), steps per segment
        (count,))
    :raises GoalError: more than ``MAX_PATH_POINTS`` points
    """
    corners = np.vstack([start_position, positions])
    distances = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    steps = np.ceil(distances / max_step)
    if quaternions is not None:
        turns = np.vstack([start_quaternion, quaternions])
        turns = turns / np.linalg.norm(turns, axis=1, keepdims=True)
        # Shortest way round: each quaternion on the side of the one before it.
        for index in range(1, len(turns)):
            if np.dot(turns[index - 1], turns[index]) < 0.0:
                turns[index] = -turns[index]
        cosines = np.clip(np.sum(turns[:-1] * turns[1:], axis=1), -1.0, 1.0)
        angles = 2.0 * np.arccos(cosines)
        steps = np.maximum(steps, np.ceil(angles / max_rotation_step))
    total = float(steps.sum())
    if total > MAX_PATH_POINTS:
        raise GoalError(f'the path would have {total:.0f} points at max_step {max_step:g} m and '
                        f'max_rotation_step {max_rotation_step:g} rad; the limit is '
                        f'{MAX_PATH_POINTS}')
    steps = steps.astype(np.int64)
    segment = np.repeat(np.arange(len(steps)), steps)
    step = np.concatenate([np.arange(1, count + 1) for count in steps]) if steps.sum() else \
        np.zeros(0, dtype=np.int64)
    share = (step / np.maximum(steps[segment], 1))[:, None]
    points = corners[segment] + share * (corners[segment + 1] - corners[segment])
    point_quaternions = None
    if quaternions is not None:
        point_quaternions = _slerp(turns[segment], turns[segment + 1], share[:, 0],
                                   angles[segment] / 2.0)
    return (np.ascontiguousarray(points), point_quaternions, segment, step, steps)


def _slerp(start, end, share, half_angles):
    """Return unit quaternions a ``share`` of the way from ``start`` to ``end``, per row."""
    sines = np.sin(half_angles)
    small = sines < 1e-9
    safe = np.where(small, 1.0, sines)
    start_weight = np.where(small, 1.0 - share, np.sin((1.0 - share) * half_angles) / safe)
    end_weight = np.where(small, share, np.sin(share * half_angles) / safe)
    result = start_weight[:, None] * start + end_weight[:, None] * end
    return np.ascontiguousarray(result / np.linalg.norm(result, axis=1, keepdims=True))


def solve_path(solver, positions, orientations=None, seed=None, settings=None):
    """
    Solve a Cartesian path into a timed joint trajectory that never jumps.

    :param solver: ``Solver`` of the chain, whose settings (method, tolerances, restarts,
        per-point ``timeout``) solve every point
    :param positions: (count, 2) waypoints for planar chains, else (count, 3), in [m]
    :param orientations: optional (count, 4) waypoint quaternions (x, y, z, w): a pose
        path; without them only positions are followed
    :param seed: (dof,) where the path starts; default the middle of the joint ranges
    :param settings: ``PathSettings``; default ``PathSettings()``
    :return: ``PathResult``; the same path and seed give the same result, bit for bit,
        unless a time budget runs out
    :raises GoalError: no waypoint, a waypoint or seed ``Solver.solve`` would refuse
        (the message names it), or more than ``MAX_PATH_POINTS`` points; nothing is
        solved then
    """
    started = time.perf_counter()
    settings = PathSettings() if settings is None else settings
    chain = solver.chain
    waypoints, quaternions, kind, start = solver.path_arrays(positions, orientations, seed)
    reach = np.where(chain.revolute, settings.jump_threshold, settings.prismatic_jump_threshold)
    # A path of no points first: it loads (or compiles) the kernel before the time
    # budget starts, which a compile would spend whole.
    solver.follow(waypoints[:0], quaternions[:0], kind, start, reach, math.inf)
    deadline = kernel.monotonic_seconds() + settings.timeout
    tool = forward_kinematics(chain, start)
    start_position = tool[:chain.goal_size, 3]
    pose = kind == kernel.GOAL_KINDS['pose']
    start_quaternion = matrix_to_quaternion(tool[:3, :3]) if pose else np.zeros(4)
    points, point_quaternions, segment, step, steps = interpolate(
        start_position, start_quaternion if pose else None, waypoints,
        quaternions if pose else None, settings.max_step, settings.max_rotation_step)
    if point_quaternions is None:
        point_quaternions = np.zeros((len(points), 4))
    # The share of the path done at each point, MoveIt's way.
    progress = (segment + step / np.maximum(steps[segment], 1)) / len(waypoints)
    halvings = np.zeros(len(points), dtype=np.int64)
    done = [(start, start_position, start_quaternion, 0.0)]
    iterations, index = 0, 0
    while True:
        previous = done[-1]
        answers, status, count, position_error, _, contact = solver.follow(
            points[index:], point_quaternions[index:], kind, previous[0], reach, deadline)
        iterations += count
        done += [(answer, points[index + k], point_quaternions[index + k], progress[index + k])
                 for k, answer in enumerate(answers)]
        index += len(answers)
        if status != kernel.JUMP or halvings[index] >= _HALVINGS:
            break
        # Met only beyond the threshold: approach the point in half the step. Motion
        # that is fast but continuous (near a singularity) passes after a few halvings;
        # a real jump (a branch flip) does not shrink, and ends the path.
        previous = done[-1]
        middle_quaternion = previous[2] + np.copysign(1.0, np.dot(
            previous[2], point_quaternions[index])) * point_quaternions[index]
        middle_quaternion /= max(np.linalg.norm(middle_quaternion), 1e-300)
        points = np.insert(points, index, 0.5 * (previous[1] + points[index]), axis=0)
        point_quaternions = np.insert(point_quaternions, index,
                                      middle_quaternion if pose else 0.0, axis=0)
        progress = np.insert(progress, index, 0.5 * (previous[3] + progress[index]))
        halvings[index] += 1
        halvings = np.insert(halvings, index, halvings[index])
    answers = np.array([entry[0] for entry in done[1:]]).reshape(-1, chain.dof)
    reason = _reason(solver, status, points[index:], point_quaternions[index:], kind, answers,
                     start, reach, deadline)
    joint_path = np.vstack([start, answers])
    tool_points = np.array([entry[1] for entry in done])
    tool_orientations = np.array([entry[2] for entry in done]) if pose else None
    steps_taken = np.abs(np.diff(joint_path, axis=0))
    cut = len(joint_path)
    if settings.jump_factor > 0.0 and len(steps_taken) >= _MIN_STEPS_FOR_RELATIVE_CHECK:
        lengths = steps_taken.sum(axis=1)
        too_long = np.flatnonzero(lengths > settings.jump_factor * lengths.mean())
        if len(too_long):
            cut = too_long[0] + 1
            joint_path, steps_taken = joint_path[:cut], steps_taken[:cut - 1]
            tool_points = tool_points[:cut]
            tool_orientations = None if tool_orientations is None else tool_orientations[:cut]
            reason, position_error = 'relative_jump', 0.0
    fraction = 1.0 if reason == 'complete' else float(done[cut - 1][3])
    return PathResult(joint_path, _timing(chain, joint_path, settings), fraction, reason,
                      tool_points, tool_orientations,
                      float(steps_taken.max()) if len(steps_taken) else 0.0, int(iterations),
                      time.perf_counter() - started,
                      0.0 if reason == 'complete' else float(position_error),
                      contact if reason == 'collision' else ())


def _reason(solver, status, points, quaternions, kind, answers, start, reach, deadline):
    """
    Return the ``PATH_REASONS`` key of a path that ended with kernel ``status``.

    ``points`` and ``quaternions`` begin at the first point not solved; ``answers`` are
    the answers before it.

    A point no attempt met near the previous answer is examined once more: met without
    the joint limits, the limits block it; met by a solve with restarts from anywhere
    (``Solver.reachable``), it needs a jump; else it is out of reach.
    """
    if status == kernel.CONVERGED:
        return 'complete'
    if status == kernel.JUMP:
        return 'jump'
    if status == kernel.COLLISION:
        return 'collision'
    if status == kernel.TIME_BUDGET:
        return 'time_budget'
    previous = np.ascontiguousarray(answers[-1] if len(answers) else start)
    if solver.settings.respect_limits:
        _, free_status, _, _, _, _ = solver.follow(
            points[:1], quaternions[:1], kind, previous, reach, deadline, respect_limits=False)
        if free_status == kernel.CONVERGED:
            return 'joint_limits'
    met, _ = solver.reachable(points[0], quaternions[0], kind, previous)
    return 'jump' if met else 'unreachable'


def timing_limits(chain, settings):
    """
    Return the limits a path's timing keeps, scaled as the settings say.

    :param chain: ``Chain``
    :param settings: ``PathSettings``
    :return: ((dof,) velocity limits: the URDF's, else ``max_velocity``; (dof,)
        acceleration limits: ``max_accelerations``, else ``max_acceleration``), in
        [rad/s] or [m/s] and [rad/s^2] or [m/s^2]
    """
    velocity = np.where(np.isnan(chain.velocity_limits), settings.max_velocity,
                        chain.velocity_limits) * settings.velocity_scaling
    acceleration = np.array(settings.max_accelerations, dtype=float) \
        if settings.max_accelerations else np.full(chain.dof, settings.max_acceleration)
    return velocity, acceleration * settings.acceleration_scaling


def controller_curve(trajectory, samples=200):
    """
    Sample the quintic segments joint_trajectory_controller runs through a trajectory.

    Each segment is the quintic that meets both points' positions, velocities and
    accelerations, as the controller builds it when accelerations are given.

    :param trajectory: ``Trajectory``
    :param samples: intervals per segment
    :return: (position, velocity, acceleration, jerk), each (segments, samples + 1, dof)
    """
    h = np.diff(trajectory.times)[:, None, None]
    q0, q1 = trajectory.positions[:-1, None], trajectory.positions[1:, None]
    v0, v1 = trajectory.velocities[:-1, None], trajectory.velocities[1:, None]
    a0, a1 = trajectory.accelerations[:-1, None], trajectory.accelerations[1:, None]
    d = q1 - q0
    c3 = (20 * d - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h ** 2) / (2 * h ** 3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h ** 2) / (2 * h ** 4)
    c5 = (12 * d - 6 * (v1 + v0) * h + (a1 - a0) * h ** 2) / (2 * h ** 5)
    t = np.linspace(0.0, 1.0, samples + 1)[None, :, None] * h
    position = q0 + v0 * t + a0 / 2 * t ** 2 + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5
    velocity = v0 + a0 * t + 3 * c3 * t ** 2 + 4 * c4 * t ** 3 + 5 * c5 * t ** 4
    acceleration = a0 + 6 * c3 * t + 12 * c4 * t ** 2 + 20 * c5 * t ** 3
    jerk = 6 * c3 + 24 * c4 * t + 60 * c5 * t ** 2
    return position, velocity, acceleration, jerk


def _timing(chain, joint_path, settings):
    """Return the ``Trajectory`` of a joint path within the scaled limits."""
    count = len(joint_path)
    if count < 2:
        return Trajectory(np.zeros(count), joint_path.copy(), np.zeros_like(joint_path),
                          np.zeros_like(joint_path), np.arange(count))
    velocity_limits, acceleration_limits = timing_limits(chain, settings)
    durations, positions, velocities, accelerations, path_rows = kernel.time_path(
        np.ascontiguousarray(joint_path), velocity_limits, acceleration_limits,
        np.full(chain.dof, settings.max_jerk))
    return Trajectory(np.concatenate([[0.0], np.cumsum(durations)]), positions, velocities,
                      accelerations, path_rows)
