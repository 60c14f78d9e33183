"""Tests of Cartesian paths: interpolation, no jumps, stop reasons, timing, determinism."""

import math

from conftest import build_chain
from ik_node.core import GoalError, planar_chain, SettingsError, Solver, SolverSettings
from ik_node.core.kinematics import forward_kinematics
from ik_node.core.path import controller_curve, interpolate, PathSettings, solve_path
from ik_node.core.rotations import matrix_to_quaternion, quaternion_to_matrix
import numpy as np
import pytest

# Configurations away from limits and singularities, where the test paths start.
READY = {
    'panda': np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]),
    'ur5': np.array([0.0, -1.571, 1.571, -1.571, -1.571, 0.0]),
}


def _start_pose(name):
    chain = build_chain(name)
    tool = forward_kinematics(chain, READY[name])
    return chain, tool[:3, 3], matrix_to_quaternion(tool[:3, :3])


def _line(name, offset=(0.1, 0.1, -0.1)):
    chain, position, quaternion = _start_pose(name)
    return chain, (position + offset)[None], quaternion[None]


def _circle(name, radius=0.05):
    """Return a circle of 12 waypoints through the start pose, orientation held."""
    chain, position, quaternion = _start_pose(name)
    angles = np.linspace(0.0, 2.0 * math.pi, 13)[1:]
    center = position - [radius, 0.0, 0.0]
    waypoints = center + radius * np.stack([np.cos(angles), np.sin(angles),
                                            np.zeros_like(angles)], axis=1)
    return chain, waypoints, np.tile(quaternion, (len(waypoints), 1))


def _angle(first, second):
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(first, second)))))


def _check_no_jump(chain, result, settings):
    steps = np.abs(np.diff(result.positions, axis=0))
    thresholds = np.where(chain.revolute, settings.jump_threshold,
                          settings.prismatic_jump_threshold)
    assert np.all(steps <= thresholds)
    assert result.largest_step == pytest.approx(steps.max() if len(steps) else 0.0)


@pytest.mark.parametrize('name', ['panda', 'ur5'])
@pytest.mark.parametrize('shape', ['line', 'circle'])
def test_spatial_paths_follow_the_interpolated_tool_path(name, shape):
    chain, waypoints, quaternions = _line(name) if shape == 'line' else _circle(name)
    solver = Solver(chain)
    settings = PathSettings()
    result = solve_path(solver, waypoints, quaternions, READY[name], settings)
    assert result.complete and result.fraction == 1.0
    np.testing.assert_array_equal(result.positions[0], READY[name])
    # Every point's forward kinematics meets its interpolated pose ...
    tools = forward_kinematics(chain, result.positions)
    errors = np.linalg.norm(tools[:, :3, 3] - result.tool_points, axis=1)
    assert errors.max() < solver.settings.position_tolerance
    for tool, quaternion in zip(tools, result.tool_orientations):
        rotation = quaternion_to_matrix(quaternion)
        cosine = (np.trace(rotation.T @ tool[:3, :3]) - 1.0) / 2.0
        assert math.acos(min(1.0, cosine)) < solver.settings.orientation_tolerance * 1.01
    # ... the interpolation keeps its steps and passes every waypoint ...
    assert np.all(np.linalg.norm(np.diff(result.tool_points, axis=0), axis=1) <=
                  settings.max_step * (1 + 1e-9))
    for waypoint in waypoints:
        assert np.min(np.linalg.norm(result.tool_points - waypoint, axis=1)) < 1e-12
    if shape == 'line':
        # ... on the straight line from the start to the waypoint ...
        direction = (waypoints[0] - result.tool_points[0]) / np.linalg.norm(
            waypoints[0] - result.tool_points[0])
        offsets = result.tool_points - result.tool_points[0]
        across = offsets - np.outer(offsets @ direction, direction)
        assert np.abs(across).max() < 1e-12
        assert np.all(np.diff(offsets @ direction) > 0.0)
    # ... and no joint ever jumps.
    _check_no_jump(chain, result, settings)


def test_orientations_are_slerped_within_the_rotation_step():
    chain, position, quaternion = _start_pose('panda')
    turn = matrix_to_quaternion(quaternion_to_matrix(quaternion) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]))  # 90 degrees about x
    settings = PathSettings(max_rotation_step=0.05)
    result = solve_path(Solver(chain), [position], [turn], READY['panda'], settings)
    assert result.complete
    # A pure turn: ceil((pi / 2) / 0.05) = 32 equal rotation steps, no translation.
    assert len(result) == 33
    angles = [_angle(a, b) for a, b in zip(result.tool_orientations[:-1],
                                           result.tool_orientations[1:])]
    np.testing.assert_allclose(angles, math.pi / 2 / 32, rtol=1e-9)
    assert _angle(result.tool_orientations[-1], turn) < 1e-12
    _check_no_jump(chain, result, settings)


def test_interpolation_counts_steps_and_ends_segments_on_waypoints():
    points, quaternions, segment, step, steps = interpolate(
        np.zeros(2), None, np.array([[0.01, 0.0], [0.01, 0.0], [0.01, 0.035]]), None, 0.01,
        0.1)
    # 1 step, none (no length), ceil(0.035 / 0.01) = 4 steps.
    np.testing.assert_array_equal(steps, [1, 0, 4])
    np.testing.assert_array_equal(segment, [0, 2, 2, 2, 2])
    np.testing.assert_array_equal(step, [1, 1, 2, 3, 4])
    np.testing.assert_allclose(points[-1], [0.01, 0.035], atol=1e-15)
    np.testing.assert_allclose(points[1], [0.01, 0.035 / 4])
    assert quaternions is None


def test_a_path_that_leaves_the_workspace_stops_at_its_edge():
    chain = planar_chain([1.0, 1.0, 1.0])
    settings = PathSettings()
    result = solve_path(Solver(chain), [[2.0, 0.0], [4.0, 0.0]], None, [0.3, -0.3, 0.2],
                        settings)
    assert result.reason == 'unreachable' and not result.complete
    # The first segment (to x = 2) is done, the second ends at the reach of 3 m.
    tip = forward_kinematics(chain, result.positions[-1])[:2, 3]
    assert tip[0] == pytest.approx(3.0, abs=2 * settings.max_step)
    expected = (1.0 + (tip[0] - 2.0) / 2.0) / 2.0
    assert result.fraction == pytest.approx(expected, abs=settings.max_step)
    assert result.position_error > 0.0
    _check_no_jump(chain, result, settings)


def test_a_path_through_the_stretched_singularity_never_jumps():
    # Out along x to full stretch and back in: at x = 3 the Jacobian loses a rank.
    chain = planar_chain([1.0, 1.0, 1.0])
    settings = PathSettings()
    result = solve_path(Solver(chain), [[3.0, 0.0], [2.0, 0.0]], None, [0.3, -0.3, 0.2],
                        settings)
    _check_no_jump(chain, result, settings)
    tools = forward_kinematics(chain, result.positions)[:, :2, 3]
    assert np.linalg.norm(tools - result.tool_points, axis=1).max() < 1e-5
    # It gets at least as far as the singular point, and says why when it stops.
    assert result.fraction >= 0.5 - settings.max_step
    assert result.complete or result.reason in ('jump', 'unreachable')


def test_a_path_that_needs_a_branch_flip_stops_instead_of_jumping():
    # Half a circle of radius 1 around the base of a two-link arm, elbow negative. At
    # 60 + 83 degrees the shoulder meets its upper limit of 2.5 rad; the rest of the
    # circle is reachable with the elbow flipped from -2.09 to +2.09 rad.
    chain = planar_chain([1.0, 1.0], lower=[-1.0, -3.0], upper=[2.5, 3.0])
    settings = PathSettings()
    angles = np.radians(np.arange(15.0, 181.0, 15.0))
    waypoints = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    start = np.array([math.pi / 3, -2 * math.pi / 3])
    np.testing.assert_allclose(forward_kinematics(chain, start)[:2, 3], [1.0, 0.0], atol=1e-12)
    result = solve_path(Solver(chain), waypoints, None, start, settings)
    assert result.reason == 'joint_limits'
    # The shoulder is at phi + 60 degrees: it stops at phi = 2.5 - pi / 3 rad.
    assert result.fraction == pytest.approx((2.5 - math.pi / 3) / math.pi, abs=0.01)
    _check_no_jump(chain, result, settings)
    assert np.all(result.positions[:, 1] < 0.0)
    # The flip exists, and a goal-by-goal solve takes it: the next point is met with
    # the elbow positive, a jump of more than 4 rad.
    after = result.tool_points[-1] * 1.0
    phi = math.atan2(after[1], after[0]) + 0.01
    flipped = Solver(chain).solve([math.cos(phi), math.sin(phi)], seed=result.positions[-1])
    assert flipped.converged and flipped.positions[1] > 2.0


def test_joint_limits_that_block_the_path_are_named():
    chain = planar_chain([1.0, 1.0, 1.0], lower=[-0.5] * 3, upper=[0.5] * 3)
    result = solve_path(Solver(chain), [[0.0, 2.5]], None, [0.0, 0.0, 0.0])
    assert result.reason == 'joint_limits' and result.fraction < 1.0
    assert chain.within_limits(result.positions).all()


def test_relative_jump_factor_cuts_before_a_long_step():
    chain = planar_chain([1.0, 1.0, 1.0])
    waypoints = [[2.0, 1.0], [1.0, 2.0]]
    seed = [0.3, 0.3, 0.3]
    whole = solve_path(Solver(chain), waypoints, None, seed)
    lengths = np.abs(np.diff(whole.positions, axis=0)).sum(axis=1)
    factor = float(np.max(lengths) / np.mean(lengths)) * 0.99
    cut = solve_path(Solver(chain), waypoints, None, seed, PathSettings(jump_factor=factor))
    assert cut.reason == 'relative_jump'
    assert len(cut) == int(np.argmax(lengths > factor * lengths.mean())) + 1
    assert cut.fraction < 1.0
    np.testing.assert_array_equal(cut.positions, whole.positions[:len(cut)])


def _controller_curve(result, samples=200):
    """
    Sample the quintic segments joint_trajectory_controller runs through the points.

    :return: (velocity, acceleration, jerk) arrays (segments, samples + 1, dof), by the
        quintic's own derivatives, and the (segments, samples, dof) velocities by finite
        differences of its positions
    """
    position, velocity, acceleration, jerk = controller_curve(result.trajectory, samples)
    h = np.diff(result.trajectory.times)[:, None, None]
    return velocity, acceleration, jerk, np.diff(position, axis=1) / (h / samples)


def _limits(chain, settings):
    velocity = np.where(np.isnan(chain.velocity_limits), settings.max_velocity,
                        chain.velocity_limits) * settings.velocity_scaling
    acceleration = (np.array(settings.max_accelerations) if settings.max_accelerations else
                    np.full(chain.dof, settings.max_acceleration))
    return velocity, acceleration * settings.acceleration_scaling


def _timed_path(name, **settings):
    if name == 'panda':
        chain, waypoints, quaternions = _circle('panda')
        seed = READY['panda']
    else:
        chain, waypoints, quaternions = planar_chain([1.0, 1.0, 1.0]), \
            np.array([[2.0, 1.0], [1.0, 2.0], [1.5, 0.5]]), None
        seed = np.array([0.3, 0.3, 0.3])
    settings = PathSettings(**settings)
    result = solve_path(Solver(chain), waypoints, quaternions, seed, settings)
    assert result.complete
    return chain, settings, result


@pytest.mark.parametrize('name', ['panda', 'planar3'])
def test_the_controllers_curve_keeps_every_limit_sampled_densely(name):
    chain, settings, result = _timed_path(name, max_velocity=0.8, max_acceleration=1.5,
                                          velocity_scaling=0.5, acceleration_scaling=0.4)
    velocity_limits, acceleration_limits = _limits(chain, settings)
    times = result.times
    assert times[0] == 0.0 and np.all(np.diff(times) > 0.0)
    # From rest to rest.
    np.testing.assert_array_equal(result.velocities[[0, -1]], 0.0)
    velocity, acceleration, _, differences = _controller_curve(result)
    # The quintic's own derivatives, and its positions by finite differences: within
    # every limit (0.5 % is the target; the curve is checked at 13 instants a segment).
    assert np.all(np.abs(velocity) <= velocity_limits * 1.005)
    assert np.all(np.abs(differences) <= velocity_limits * 1.005)
    assert np.all(np.abs(acceleration) <= acceleration_limits * 1.005)
    # The positions the curve passes are the path's points, and the limits bind: the
    # timing is near the fastest the limits allow, not slowed by a margin.
    assert max(np.max(np.abs(velocity) / velocity_limits),
               np.max(np.abs(acceleration) / acceleration_limits)) > 0.99


def test_per_joint_accelerations_and_a_jerk_limit_are_kept():
    accelerations = (1.0, 0.5, 2.0, 1.5, 3.0, 3.0, 3.0)
    chain, settings, result = _timed_path('panda', max_accelerations=accelerations,
                                          max_jerk=4.0)
    velocity_limits, acceleration_limits = _limits(chain, settings)
    np.testing.assert_array_equal(acceleration_limits, accelerations)
    velocity, acceleration, jerk, _ = _controller_curve(result)
    assert np.all(np.abs(velocity) <= velocity_limits * 1.005)
    assert np.all(np.abs(acceleration) <= acceleration_limits * 1.005)
    assert np.abs(jerk).max() <= 4.0 * 1.005
    # With a jerk limit no point is added: a switch bracketed by points a few grid steps
    # apart would take a jerk far beyond it.
    assert len(result.trajectory) == len(result)
    free = _timed_path('panda', max_accelerations=accelerations)[2]
    # The jerk limit costs time; without it the jerk is higher.
    assert result.times[-1] > free.times[-1]
    assert np.abs(_controller_curve(free)[2]).max() > 4.0


def test_timing_of_a_straight_joint_ramp_is_the_optimum():
    from ik_node.core import kernel
    positions = np.linspace(0.0, 1.0, 201)[:, None]
    durations, trajectory, velocities, accelerations, rows = kernel.time_path(
        positions, np.ones(1), np.full(1, 2.0), np.zeros(1))
    # Bang-coast-bang at 1 rad/s and 2 rad/s^2 takes 1.5 s for 1 rad (an overshoot of
    # the controller's curve below 0.5 % is met by slowing all of it, 0.25 % at most).
    assert 1.5 <= durations.sum() <= 1.5 * 1.0025
    assert 1.0 / 1.0025 <= velocities.max() <= 1.0
    assert 2.0 / 1.0025 ** 2 <= np.abs(accelerations).max() <= 2.0
    np.testing.assert_array_equal(trajectory[rows], positions)


def _natural_spline(positions, parameters):
    """Return the natural cubic spline through (k, positions[k]) at the parameters."""
    count = len(positions)
    system = np.zeros((count, count))
    right = np.zeros((count,) + positions.shape[1:])
    system[0, 0] = system[-1, -1] = 1.0
    for k in range(1, count - 1):
        system[k, k - 1:k + 2] = 1.0, 4.0, 1.0
        right[k] = 6.0 * (positions[k + 1] - 2.0 * positions[k] + positions[k - 1])
    moments = np.linalg.solve(system, right)
    segment = np.minimum(parameters.astype(int), count - 2)
    t = (parameters - segment)[:, None]
    u = 1.0 - t
    return (u * positions[segment] + t * positions[segment + 1] +
            ((u ** 3 - u) * moments[segment] + (t ** 3 - t) * moments[segment + 1]) / 6.0)


def test_a_short_ramp_gets_points_where_its_acceleration_switches():
    from ik_node.core import kernel
    from ik_node.core.path import Trajectory
    # Three points of one joint, from rest to rest: bang-bang at 2 rad/s^2 takes
    # 2 sqrt(1 / 2) s. Two quintics cannot follow the switch in the middle (1.15x at
    # best); points added around it bring the trajectory within 5 %.
    positions = np.array([[0.0], [0.5], [1.0]])
    durations, joints, velocities, accelerations, rows = kernel.time_path(
        positions, np.full(1, 10.0), np.full(1, 2.0), np.zeros(1))
    assert len(joints) > 3
    np.testing.assert_array_equal(rows[[0, -1]], [0, len(joints) - 1])
    np.testing.assert_array_equal(joints[rows], positions)
    # The added points lie on the path's spline (here the straight line).
    np.testing.assert_allclose(joints, _natural_spline(positions, joints[:, 0] * 2.0),
                               atol=1e-12)
    assert 2.0 * np.sqrt(0.5) < durations.sum() <= 1.05 * 2.0 * np.sqrt(0.5)
    curve = Trajectory(np.concatenate([[0.0], np.cumsum(durations)]), joints, velocities,
                       accelerations, rows)
    _, velocity, acceleration, _ = controller_curve(curve, 400)
    assert np.abs(acceleration).max() <= 2.0 * 1.005
    assert velocity.min() >= -1e-9


def test_added_trajectory_points_lie_on_the_spline_through_the_path():
    chain, settings, result = _timed_path('panda')
    trajectory = result.trajectory
    assert len(trajectory) > len(result)
    np.testing.assert_array_equal(trajectory.positions[trajectory.path_rows], result.positions)
    # Each added point's spline parameter is found from the joint that moves most in its
    # segment, then all joints are checked against the independent spline.
    segment = np.searchsorted(trajectory.path_rows, np.arange(len(trajectory)),
                              side='right') - 1
    segment = np.minimum(segment, len(result) - 2)
    moving = np.argmax(np.abs(np.diff(result.positions, axis=0)), axis=1)[segment]
    dense = np.linspace(0.0, len(result) - 1, 200 * (len(result) - 1) + 1)
    spline = _natural_spline(result.positions, dense)
    for row in range(len(trajectory)):
        k, joint = segment[row], moving[row]
        near = (dense >= k) & (dense <= k + 1)
        closest = np.argmin(np.abs(spline[near, joint] - trajectory.positions[row, joint]))
        assert np.abs(spline[near][closest] - trajectory.positions[row]).max() < 1e-4


def test_paths_are_deterministic_bit_for_bit():
    chain, waypoints, quaternions = _circle('ur5')
    first = solve_path(Solver(chain), waypoints, quaternions, READY['ur5'])
    second = solve_path(Solver(chain), waypoints, quaternions, READY['ur5'])
    for field in ('positions', 'velocities', 'accelerations', 'times', 'tool_points',
                  'tool_orientations'):
        np.testing.assert_array_equal(getattr(first, field), getattr(second, field))
    assert (first.fraction, first.reason, first.iterations) == \
        (second.fraction, second.reason, second.iterations)


def test_a_path_of_one_waypoint():
    chain = planar_chain([1.0, 1.0, 1.0])
    seed = np.array([0.3, 0.3, 0.3])
    here = forward_kinematics(chain, seed)[:2, 3]
    result = solve_path(Solver(chain), [here + [0.0, 0.012]], None, seed)
    assert result.complete and len(result) == 4  # the seed and ceil(12 / 5) points
    # A waypoint where the tool already is: the trajectory is the seed alone.
    still = solve_path(Solver(chain), [here], None, seed)
    assert still.complete and len(still) == 1 and still.times.tolist() == [0.0]


@pytest.mark.parametrize('waypoints, orientations, words', [
    ([[1.0, float('nan')]], None, 'waypoint position 0 is not finite'),
    ([[1.0, 0.0], [1e300, 0.0]], None, 'waypoint position 1 is out of range'),
    (np.zeros((0, 2)), None, 'at least one waypoint'),
    ([[1.0, 0.0, 0.0]], None, 'takes 2-D position goals'),
])
def test_an_invalid_waypoint_is_refused_with_its_number(waypoints, orientations, words):
    with pytest.raises(GoalError, match=words):
        solve_path(Solver(planar_chain([1.0, 1.0, 1.0])), waypoints, orientations)


def test_a_zero_quaternion_waypoint_is_refused():
    chain, waypoints, quaternions = _circle('panda')
    quaternions[3] = 0.0
    with pytest.raises(GoalError, match='waypoint 3 has a zero quaternion'):
        solve_path(Solver(chain), waypoints, quaternions, READY['panda'])


@pytest.mark.parametrize('values', [{'max_step': 0.0}, {'jump_threshold': -1.0},
                                    {'velocity_scaling': 1.5}, {'jump_factor': -0.1},
                                    {'timeout': float('nan')}, {'max_step': True}])
def test_bad_path_settings_are_refused(values):
    with pytest.raises(SettingsError, match=next(iter(values))):
        PathSettings(**values)


def test_velocity_limits_come_from_the_urdf():
    chain = build_chain('panda')
    # The Panda's URDF: 2.175 rad/s for the first four joints, 2.61 for the rest.
    np.testing.assert_allclose(chain.velocity_limits, [2.175] * 4 + [2.61] * 3)
    assert np.isnan(planar_chain([1.0]).velocity_limits).all()


def test_limits_off_still_follow_the_path():
    chain = planar_chain([1.0, 1.0, 1.0], lower=[-0.5] * 3, upper=[0.5] * 3)
    solver = Solver(chain, SolverSettings(respect_limits=False))
    result = solve_path(solver, [[0.0, 2.5]], None, [0.0, 0.0, 0.0])
    assert result.complete


def test_a_path_of_too_many_points_is_refused_before_any_is_made():
    with pytest.raises(GoalError, match=r'the path would have \d{9} points'):
        solve_path(Solver(planar_chain([1.0, 1.0, 1.0])), [[1e6, 0.0]], None, [0.3, 0.3, 0.3])


def test_an_answer_beyond_the_threshold_is_a_jump_and_never_taken():
    from ik_node.core import kernel
    solver = Solver(planar_chain([1.0, 1.0, 1.0]))
    seed = np.array([0.3, 0.3, 0.3])
    here = forward_kinematics(solver.chain, seed)[:2, 3]
    points = np.array([here + [0.0, 0.005], here + [0.0, 0.01]])
    answers, status, _, _, _, _ = solver.follow(points, np.zeros((2, 4)),
                                                kernel.GOAL_KINDS['planar'], seed,
                                                np.full(3, 1e-4), math.inf)
    assert status == kernel.JUMP and len(answers) == 0
    answers, status, _, _, _, _ = solver.follow(points, np.zeros((2, 4)),
                                                kernel.GOAL_KINDS['planar'], seed,
                                                np.full(3, 0.2), math.inf)
    assert status == kernel.CONVERGED and len(answers) == 2


def test_fast_but_continuous_motion_passes_in_halved_steps():
    # A threshold of 1 mrad at 5 mm steps: every step is too long for it, but the motion
    # is continuous, so halving the steps (to 5 mm / 16 here) gets through.
    chain = planar_chain([1.0, 1.0, 1.0])
    settings = PathSettings(jump_threshold=0.001)
    seed = np.array([0.3, 0.3, 0.3])
    here = forward_kinematics(chain, seed)[:2, 3]
    result = solve_path(Solver(chain), [here + [0.0, 0.02]], None, seed, settings)
    assert result.complete
    assert len(result) > 1 + 4  # more points than the 4 steps of 5 mm
    _check_no_jump(chain, result, settings)
    tools = forward_kinematics(chain, result.positions)[:, :2, 3]
    assert np.linalg.norm(tools - result.tool_points, axis=1).max() < 1e-5
    np.testing.assert_allclose(result.tool_points[:, 0], here[0], atol=1e-12)
    assert np.all(np.diff(result.tool_points[:, 1]) > 0.0)


def test_the_time_budget_ends_a_long_path_without_a_jump():
    # A square of 1.6 m sides, 1280 points: far more than a millisecond of solving.
    chain = planar_chain([1.0, 1.0, 1.0])
    square = [[1.8, 0.8], [0.2, 0.8], [0.2, 2.4], [1.8, 2.4], [1.8, 0.8]]
    settings = PathSettings(timeout=1e-3)
    result = solve_path(Solver(chain), square * 2, None, [0.3, 0.3, 0.3], settings)
    assert result.reason == 'time_budget' and result.fraction < 1.0
    _check_no_jump(chain, result, settings)


def test_a_seed_outside_the_limits_starts_the_path_at_the_limit():
    chain = planar_chain([1.0, 1.0, 1.0], lower=[-1.0] * 3, upper=[1.0] * 3)
    result = solve_path(Solver(chain), [[2.0, 1.0]], None, [1.5, 0.3, 0.3])
    np.testing.assert_array_equal(result.positions[0], [1.0, 0.3, 0.3])
    assert chain.within_limits(result.positions).all()


def test_the_first_path_of_a_process_is_not_cut_by_loading_the_kernels():
    # Loading (or compiling) the kernels inside the timed solve once spent the whole
    # time budget of the first path: it must happen before the clock starts.
    import subprocess
    import sys
    code = ('from ik_node.core import planar_chain, Solver\n'
            'from ik_node.core.path import PathSettings, solve_path\n'
            'result = solve_path(Solver(planar_chain([1.0, 1.0, 1.0])), [[2.0, 1.0]], None,\n'
            '                    [0.3, 0.3, 0.3], PathSettings(timeout=0.05))\n'
            'print(result.reason)\n')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=300)
    assert done.stdout.strip() == 'complete', done.stderr
