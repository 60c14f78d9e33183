"""
Messages <-> numpy: the only module that knows ROS message types.

Goals arrive as ``PointStamped``, ``PoseStamped`` or ``nav_msgs/Path`` and leave as
arrays the core takes; results leave as ``JointState``, ``JointTrajectory``,
``DiagnosticStatus`` and ``MarkerArray``. Every check a goal must pass before it reaches
the solver is here or in the solver, each raising ``GoalError`` with words a person can
act on.
"""

import functools
import math
import struct

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from ik_node.core import GoalError, joint_frames
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, MAX_PATH_POINTS, shorten
import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

__all__ = ['diagnostic_status', 'goal_from_point', 'goal_from_pose', 'joint_state',
           'joint_state_bytes', 'joint_trajectory', 'marker_fields', 'markers', 'obstacle_markers',
           'sphere_markers', 'stamp_is_zero', 'stamp_key', 'status_bytes', 'status_values',
           'time_from_nanoseconds', 'waypoints_from_path']


def stamp_key(stamp):
    """
    Return a stamp as ``sec.nanosec`` with nine digits of nanoseconds: the request key.

    :param stamp: ``builtin_interfaces/Time``
    :return: str
    """
    return f'{stamp.sec}.{stamp.nanosec:09d}'


def stamp_is_zero(stamp):
    """Tell whether a stamp was left unset."""
    return stamp.sec == 0 and stamp.nanosec == 0


def _check_frame(header, chain, what='goal'):
    if header.frame_id not in ('', chain.base_frame):
        raise GoalError(f"{what} frame {shorten(header.frame_id)} is not the chain's base frame "
                        f'{shorten(chain.base_frame)} (ik_node does no TF lookup); send goals '
                        f'in {shorten(chain.base_frame)} or with an empty frame_id')


def _finite(values, what, magnitude=math.inf):
    if not all(math.isfinite(v) for v in values):
        raise GoalError(f'{what} has a NaN or inf: {list(values)}')
    if any(abs(v) > magnitude for v in values):
        raise GoalError(f'{what} {list(values)} is out of range: coordinates are limited to '
                        f'+-{magnitude:g} m')


def goal_from_point(message, chain):
    """
    Return the goal position of a ``PointStamped`` for ``chain``.

    :param message: ``geometry_msgs/PointStamped``
    :param chain: ``Chain``
    :return: (2,) array for a planar chain, else (3,), in [m]
    :raises GoalError: wrong frame, NaN or inf, or a nonzero z for a planar chain
    """
    _check_frame(message.header, chain)
    point = message.point
    values = (point.x, point.y, point.z)
    _finite(values, 'goal point', MAX_GOAL_MAGNITUDE)
    if chain.planar:
        if point.z != 0.0:
            raise GoalError(f'the chain is planar (x-y plane): goal z must be 0, got {point.z}')
        return np.array(values[:2])
    return np.array(values)


def goal_from_pose(message, chain):
    """
    Return the goal position and quaternion of a ``PoseStamped``.

    :param message: ``geometry_msgs/PoseStamped``
    :param chain: ``Chain``
    :return: ((3,) position in [m], (4,) quaternion x, y, z, w, not normalized)
    :raises GoalError: wrong frame, NaN or inf, zero quaternion, or a planar chain
    """
    _check_frame(message.header, chain)
    if chain.planar:
        raise GoalError('the chain is planar: send position goals on "goal" '
                        '(PointStamped), not poses')
    position, orientation = message.pose.position, message.pose.orientation
    xyz = (position.x, position.y, position.z)
    quaternion = (orientation.x, orientation.y, orientation.z, orientation.w)
    _finite(xyz, 'goal position', MAX_GOAL_MAGNITUDE)
    _finite(quaternion, 'goal orientation')
    if not any(quaternion):
        raise GoalError('goal orientation is a zero quaternion; the identity is '
                        '(x, y, z, w) = (0, 0, 0, 1)')
    # Any finite, nonzero quaternion: the solver normalizes it, whatever its size.
    return np.array(xyz), np.array(quaternion)


def waypoints_from_path(message, chain, positions_only=False):
    """
    Return the waypoints of a ``nav_msgs/Path`` for ``chain``.

    The path's frame, and each pose's, follow the rule of single goals: empty or the
    chain's base frame. Planar chains take each pose's x and y (z must be 0) and ignore
    orientations; spatial chains take full poses, or positions only when asked.

    :param message: ``nav_msgs/Path``
    :param chain: ``Chain``
    :param positions_only: True: ignore the orientations of a spatial chain's path
    :return: ((count, 2 or 3) positions in [m], (count, 4) quaternions x, y, z, w or None);
        values are checked by the solver, which names the waypoint
    :raises GoalError: no pose, more than ``MAX_PATH_POINTS``, a wrong frame, or a
        nonzero z for a planar chain
    """
    _check_frame(message.header, chain, 'path')
    poses = message.poses
    if not poses:
        raise GoalError('the path has no poses; a path needs at least one waypoint')
    if len(poses) > MAX_PATH_POINTS:
        raise GoalError(f'the path has {len(poses)} poses; the limit is {MAX_PATH_POINTS}')
    positions = np.empty((len(poses), 3))
    quaternions = np.empty((len(poses), 4))
    for index, stamped in enumerate(poses):
        _check_frame(stamped.header, chain, f'waypoint {index}')
        position, orientation = stamped.pose.position, stamped.pose.orientation
        positions[index] = position.x, position.y, position.z
        quaternions[index] = orientation.x, orientation.y, orientation.z, orientation.w
    if chain.planar:
        lifted = np.flatnonzero(positions[:, 2] != 0.0)
        if len(lifted):
            raise GoalError(f'the chain is planar (x-y plane): waypoint {lifted[0]} has z = '
                            f'{positions[lifted[0], 2]}, it must be 0')
        return positions[:, :2].copy(), None
    return positions, None if positions_only else quaternions


def _duration(seconds):
    nanoseconds = int(round(seconds * 1e9))
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def joint_trajectory(chain, result, stamp):
    """
    Return a ``JointTrajectory`` of a path result: positions, velocities, accelerations.

    :param chain: ``Chain``
    :param result: ``PathResult``; the points of its trajectory, the first (the seed) at
        ``time_from_start`` 0
    :param stamp: ``builtin_interfaces/Time`` of the path answered
    :return: ``trajectory_msgs/JointTrajectory``
    """
    message = JointTrajectory()
    message.header.stamp = stamp
    message.header.frame_id = chain.base_frame
    message.joint_names = list(chain.joint_names)
    trajectory = result.trajectory
    message.points = [
        JointTrajectoryPoint(positions=positions.tolist(), velocities=velocities.tolist(),
                             accelerations=accelerations.tolist(),
                             time_from_start=_duration(seconds))
        for positions, velocities, accelerations, seconds in zip(
            trajectory.positions, trajectory.velocities, trajectory.accelerations,
            trajectory.times.tolist())]
    return message


def joint_state(chain, positions, stamp):
    """
    Return a ``JointState`` of the chain's joints.

    :param chain: ``Chain``
    :param positions: (dof,) joint positions in [rad] or [m]
    :param stamp: ``builtin_interfaces/Time`` of the goal answered
    :return: ``sensor_msgs/JointState``
    """
    message = JointState()
    message.header.stamp = stamp
    message.header.frame_id = chain.base_frame
    message.name = list(chain.joint_names)
    message.position = [float(v) for v in positions]
    return message


_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
           'error': DiagnosticStatus.ERROR}


def diagnostic_status(name, level, message, stamp, values):
    """
    Return a ``DiagnosticStatus`` for one goal.

    :param name: the node's fully qualified name
    :param level: 'ok', 'warn' or 'error'
    :param message: the outcome in words
    :param stamp: the goal's stamp, reported as ``goal_stamp``; None for none
    :param values: further key -> value pairs; values are turned into strings
    :return: ``diagnostic_msgs/DiagnosticStatus``
    """
    status = DiagnosticStatus(level=_LEVELS[level], name=name, message=message)
    status.values = [KeyValue(key=key, value=text) for key, text in _status_pairs(stamp, values)]
    return status


def _status_pairs(stamp, values):
    """Return a status's (key, text) pairs: the goal's stamp first, if any, then the values."""
    pairs = [] if stamp is None else [('goal_stamp', stamp_key(stamp))]
    return pairs + [(key, _text(value)) for key, value in values.items()]


# The node's messages of every goal, written as the serialized CDR that publishers take and
# rclpy's serialize_message writes (XCDR1, little endian) without message objects between:
# a DiagnosticStatus of twenty values built and serialized cost 30 us, more than a batch's
# solve of the goal, and these writers 6-8 us. Every string begins on a 4-byte boundary,
# so each one's bytes, padding included, do not depend on where it stands (and are cached).
_CDR_HEADER = b'\x00\x01\x00\x00'
_PACK_COUNT = struct.Struct('<I').pack
_PACK_STAMP = struct.Struct('<iI').pack
_PADDING = (b'', b'\0\0\0', b'\0\0', b'\0')


@functools.lru_cache(maxsize=4096)
def _cdr_string(text):
    data = text.encode()
    return _PACK_COUNT(len(data) + 1) + data + b'\0' + _PADDING[(len(data) + 1) % 4]


@functools.lru_cache(maxsize=64)
def _joint_state_middle(frame, names):
    # The frame, the names and the position count; the positions begin 8-aligned after it.
    middle = _cdr_string(frame) + _PACK_COUNT(len(names)) + \
        b''.join(_cdr_string(name) for name in names) + _PACK_COUNT(len(names))
    return middle + bytes(-(8 + len(middle)) % 8)


def joint_state_bytes(chain, positions, stamp):
    """Return ``joint_state(chain, positions, stamp)`` serialized, as a publisher takes it."""
    return b''.join((_CDR_HEADER, _PACK_STAMP(stamp.sec, stamp.nanosec),
                     _joint_state_middle(chain.base_frame, tuple(chain.joint_names)),
                     np.asarray(positions, dtype='<f8').tobytes(), bytes(8)))


def status_bytes(name, level, message, stamp, values):
    """Return ``diagnostic_status(...)`` of the same arguments serialized."""
    pairs = _status_pairs(stamp, values)
    parts = [_CDR_HEADER, _LEVELS[level], b'\0\0\0', _cdr_string(name), _cdr_string(message),
             _cdr_string(''), _PACK_COUNT(len(pairs))]
    for key, text in pairs:
        parts += (_cdr_string(key), _cdr_string(text))
    return b''.join(parts)


def _text(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def status_values(status):
    """Return a ``DiagnosticStatus``'s values as a dict."""
    return {pair.key: pair.value for pair in status.values}


def markers(chain, positions, goal_position, stamp, namespace='ik_node'):
    """
    Return the solved chain as a line strip through the joint origins, and the goal.

    :param chain: ``Chain``
    :param positions: (dof,) solution
    :param goal_position: (2,) or (3,) goal in [m]
    :param stamp: stamp of the markers
    :param namespace: marker namespace
    :return: ``visualization_msgs/MarkerArray`` with the chain (id 0) and goal (id 1)
    """
    frames, tool = joint_frames(chain, np.asarray(positions, dtype=float))
    points = np.vstack([np.zeros(3), frames[:, :3, 3], tool[:3, 3]])
    strip = Marker(ns=namespace, id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
    strip.header.frame_id = chain.base_frame
    strip.header.stamp = stamp
    strip.pose.orientation.w = 1.0
    strip.scale.x = 0.02
    strip.color.r, strip.color.g, strip.color.b, strip.color.a = 0.1, 0.6, 1.0, 1.0
    strip.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    goal = Marker(ns=namespace, id=1, type=Marker.SPHERE, action=Marker.ADD)
    goal.header = strip.header
    goal_xyz = list(goal_position) + [0.0] * (3 - len(goal_position))
    goal.pose.position = Point(x=float(goal_xyz[0]), y=float(goal_xyz[1]), z=float(goal_xyz[2]))
    goal.pose.orientation.w = 1.0
    goal.scale.x = goal.scale.y = goal.scale.z = 0.05
    goal.color.r, goal.color.g, goal.color.b, goal.color.a = 1.0, 0.3, 0.1, 1.0
    return MarkerArray(markers=[strip, goal])


def marker_fields(message):
    """
    Return the fields of a ``visualization_msgs/MarkerArray``'s markers that obstacles read.

    :param message: ``visualization_msgs/MarkerArray``
    :return: list of dicts, as ``obstacles.apply_markers`` takes them
    """
    return [{'ns': marker.ns, 'id': marker.id, 'type': marker.type, 'action': marker.action,
             'frame_id': marker.header.frame_id,
             'position': [marker.pose.position.x, marker.pose.position.y,
                          marker.pose.position.z],
             'orientation': [marker.pose.orientation.x, marker.pose.orientation.y,
                             marker.pose.orientation.z, marker.pose.orientation.w],
             'scale': [marker.scale.x, marker.scale.y, marker.scale.z]}
            for marker in message.markers]


_OBSTACLE_TYPES = {'box': Marker.CUBE, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER}


def obstacle_markers(world, frame, stamp, namespace='obstacles'):
    """
    Return the obstacles of a world as markers, each named by its own ``ns/id``.

    :param world: ``collision.World`` or None
    :param frame: the chain's base frame
    :param stamp: stamp of the markers
    :param namespace: namespace of a DELETEALL marker that clears the old ones first
    :return: list of ``visualization_msgs/Marker``
    """
    clear = Marker(ns=namespace, action=Marker.DELETEALL)
    clear.header.frame_id = frame
    result = [clear]
    for index, item in enumerate(() if world is None else world.obstacles):
        marker = Marker(ns=namespace, id=index, type=_OBSTACLE_TYPES[item.kind],
                        action=Marker.ADD, text=item.name)
        marker.header.frame_id = frame
        marker.header.stamp = stamp
        _set_pose(marker, item.pose)
        marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in item.size)
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.8, 0.5, 0.2, 0.6
        result.append(marker)
    return result


def sphere_markers(spheres, frame, stamp, namespace='collision_spheres'):
    """
    Return the robot's collision spheres as markers.

    RViz's SPHERE_LIST has one scale for all its spheres, so each sphere is a marker of
    its own.

    :param spheres: (S, 4) centres and radii in the base frame
    :param frame: the chain's base frame
    :param stamp: stamp of the markers
    :return: list of ``visualization_msgs/Marker``
    """
    result = []
    for index, (x, y, z, radius) in enumerate(np.asarray(spheres, dtype=float)):
        marker = Marker(ns=namespace, id=index, type=Marker.SPHERE, action=Marker.ADD)
        marker.header.frame_id = frame
        marker.header.stamp = stamp
        marker.pose.position = Point(x=float(x), y=float(y), z=float(z))
        marker.pose.orientation.w = 1.0
        marker.scale.x = marker.scale.y = marker.scale.z = 2.0 * float(radius)
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.2, 0.9, 0.3, 0.3
        result.append(marker)
    return result


# Viridis at five stops, so that the markers match the map's picture without matplotlib.
_VIRIDIS = np.array([[0.267, 0.005, 0.329], [0.230, 0.322, 0.546], [0.128, 0.567, 0.551],
                     [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]])


def reachability_markers(centres, index, resolution, frame, stamp, namespace='reachability'):
    """
    Return a reachability map as markers: one cube per voxel, coloured by its index.

    One ``CUBE_LIST`` marker holds every voxel (RViz draws it as one object, so a map
    of 10^5 voxels stays fluid), each cube coloured by the index on viridis.

    :param centres: (V, 3) voxel centres in [m] in ``frame``
    :param index: (V,) reachability index, 0 .. 100
    :param resolution: voxel edge in [m]
    :param frame: the map's base frame
    :param stamp: stamp of the markers
    :return: ``visualization_msgs/MarkerArray``: a DELETEALL, then the cubes (id 0)
    """
    clear = Marker(ns=namespace, action=Marker.DELETEALL)
    clear.header.frame_id = frame
    cubes = Marker(ns=namespace, id=0, type=Marker.CUBE_LIST, action=Marker.ADD)
    cubes.header.frame_id = frame
    cubes.header.stamp = stamp
    cubes.pose.orientation.w = 1.0
    cubes.scale.x = cubes.scale.y = cubes.scale.z = 0.9 * float(resolution)
    fraction = np.clip(np.asarray(index, dtype=float) / 100.0, 0.0, 1.0)
    stops = np.linspace(0.0, 1.0, len(_VIRIDIS))
    colours = np.stack([np.interp(fraction, stops, _VIRIDIS[:, k]) for k in range(3)], axis=1)
    cubes.points = [Point(x=x, y=y, z=z) for x, y, z in np.asarray(centres, dtype=float).tolist()]
    cubes.colors = [ColorRGBA(r=r, g=g, b=b, a=0.8) for r, g, b in colours.tolist()]
    return MarkerArray(markers=[clear, cubes])


def cloud_marker(cloud, frame, stamp, namespace='collision_cloud'):
    """
    Return the cloud answers avoid as one ``CUBE_LIST`` marker of its voxels (id 0).

    :param cloud: ``cloud.Cloud`` (downsampled, the robot's own points removed)
    :param frame: the chain's base frame
    :param stamp: stamp of the marker
    """
    cubes = Marker(ns=namespace, id=0, type=Marker.CUBE_LIST, action=Marker.ADD)
    cubes.header.frame_id = frame
    cubes.header.stamp = stamp
    cubes.pose.orientation.w = 1.0
    cubes.scale.x = cubes.scale.y = cubes.scale.z = float(cloud.resolution)
    cubes.color.r, cubes.color.g, cubes.color.b, cubes.color.a = 0.9, 0.3, 0.3, 0.8
    cubes.points = [Point(x=x, y=y, z=z) for x, y, z in cloud.points.tolist()]
    return cubes


def _set_pose(marker, pose):
    from ik_node.core import matrix_to_quaternion
    x, y, z, w = matrix_to_quaternion(pose[:3, :3])
    marker.pose.position = Point(x=float(pose[0, 3]), y=float(pose[1, 3]), z=float(pose[2, 3]))
    marker.pose.orientation.x, marker.pose.orientation.y = float(x), float(y)
    marker.pose.orientation.z, marker.pose.orientation.w = float(z), float(w)


def time_from_nanoseconds(nanoseconds):
    """Return a ``builtin_interfaces/Time`` from integer nanoseconds."""
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)
