"""Messages <-> numpy for paths: nav_msgs/Path in, trajectory_msgs/JointTrajectory out."""

from conftest import build_chain
from geometry_msgs.msg import PoseStamped
from ik_node.conversions import joint_trajectory, waypoints_from_path
from ik_node.core import GoalError, planar_chain, Solver
from ik_node.core.path import solve_path
import numpy as np
import pytest

nav_msgs = pytest.importorskip('nav_msgs.msg')


def _path(points, quaternion=(0.0, 0.0, 0.0, 1.0), frame=''):
    message = nav_msgs.Path()
    message.header.frame_id = frame
    for point in points:
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, point)
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = quaternion
        message.poses.append(pose)
    return message


def test_a_spatial_path_gives_poses_or_positions_only():
    chain = build_chain('ur5')
    message = _path([[0.4, 0.1, 0.4], [0.4, 0.2, 0.4]], (1.0, 0.0, 0.0, 0.0), 'base_link')
    positions, quaternions = waypoints_from_path(message, chain)
    np.testing.assert_array_equal(positions, [[0.4, 0.1, 0.4], [0.4, 0.2, 0.4]])
    np.testing.assert_array_equal(quaternions, [[1.0, 0.0, 0.0, 0.0]] * 2)
    positions, quaternions = waypoints_from_path(message, chain, positions_only=True)
    assert positions.shape == (2, 3) and quaternions is None


def test_a_planar_path_takes_x_and_y_and_refuses_z():
    chain = planar_chain([1.0, 1.0])
    positions, quaternions = waypoints_from_path(_path([[1.0, 0.5, 0.0]]), chain)
    np.testing.assert_array_equal(positions, [[1.0, 0.5]])
    assert quaternions is None
    with pytest.raises(GoalError, match='waypoint 1 has z = 0.3'):
        waypoints_from_path(_path([[1.0, 0.5, 0.0], [1.0, 0.5, 0.3]]), chain)


def test_frames_of_the_path_and_of_each_pose_are_checked():
    chain = planar_chain([1.0, 1.0])
    with pytest.raises(GoalError, match="path frame 'map'"):
        waypoints_from_path(_path([[1.0, 0.5, 0.0]], frame='map'), chain)
    message = _path([[1.0, 0.5, 0.0], [1.0, 0.4, 0.0]])
    message.poses[1].header.frame_id = 'odom'
    with pytest.raises(GoalError, match="waypoint 1 frame 'odom'"):
        waypoints_from_path(message, chain)


def test_a_trajectory_message_holds_the_result():
    chain = planar_chain([1.0, 1.0, 1.0])
    result = solve_path(Solver(chain), [[2.0, 1.0]], None, [0.3, 0.3, 0.3])
    stamp = nav_msgs.Path().header.stamp
    stamp.sec, stamp.nanosec = 12, 345
    message = joint_trajectory(chain, result, stamp)
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (12, 345)
    assert list(message.joint_names) == ['joint1', 'joint2', 'joint3']
    trajectory = result.trajectory
    assert len(message.points) == len(trajectory) >= len(result)
    for point, positions, velocities, accelerations, seconds in zip(
            message.points, trajectory.positions, trajectory.velocities,
            trajectory.accelerations, trajectory.times):
        assert list(point.positions) == positions.tolist()
        assert list(point.velocities) == velocities.tolist()
        assert list(point.accelerations) == accelerations.tolist()
        assert point.time_from_start.sec + point.time_from_start.nanosec * 1e-9 == \
            pytest.approx(seconds, abs=1e-9)


def test_answers_written_as_bytes_read_back_as_the_messages():
    # The node publishes its answers as CDR it writes itself; rclpy's own typesupport must
    # read each back as the message the message builders give, whatever the strings'
    # lengths (every padding of 0-3 bytes), their characters and the chain's size.
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticStatus
    from ik_node.conversions import (diagnostic_status, joint_state, joint_state_bytes,
                                     status_bytes)
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    rng = np.random.default_rng(7)
    words = ['', 'a', 'ab', 'abc', 'abcd', 'é', 'joint_ü2', 'x' * 300]
    for chain in [planar_chain([1.0] * dof) for dof in (1, 2, 3, 4, 7)] + [build_chain('ur5')]:
        stamp = Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
        positions = rng.normal(size=chain.dof)
        assert deserialize_message(joint_state_bytes(chain, positions, stamp), JointState) == \
            joint_state(chain, positions, stamp)
    for level in ('ok', 'warn', 'error'):
        for stamp in (None, Time(sec=3, nanosec=7)):
            values = {rng.choice(words) + str(k): value for k, value in enumerate(
                [True, False, 0, 17, 1.5e-7, float('nan'), *rng.choice(words, 5)])}
            message = rng.choice(words)
            assert deserialize_message(status_bytes('/arm/ik_node', level, message, stamp,
                                                    values), DiagnosticStatus) == \
                diagnostic_status('/arm/ik_node', level, message, stamp, values)
