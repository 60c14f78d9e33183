"""
Service-style IK requests over the node's topics, and the ``ik_request`` command.

common_interfaces has no IK service type and this package cannot hold a custom one, so a
request is a goal (or a path) with a fresh, unique stamp, and its answer is the ``status``
(and, when solved, the ``solution`` or ``trajectory``) that carries the same stamp.
``IKClient`` hides that: its ``solve`` and ``solve_path`` return the matched answer or
raise ``IKRequestTimeout``, with any number of requests in flight.
"""

import argparse
import csv
from dataclasses import dataclass
import secrets
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import stamp_key, status_values, time_from_nanoseconds
from ik_node.node import topic_qos
from nav_msgs.msg import Path
import rclpy
from rclpy.task import Future
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

__all__ = ['IKAnswer', 'IKClient', 'IKRequestTimeout', 'main', 'MAX_RESENDS', 'PathAnswer']

_LEVEL_NAMES = {DiagnosticStatus.OK: 'OK', DiagnosticStatus.WARN: 'WARN',
                DiagnosticStatus.ERROR: 'ERROR', DiagnosticStatus.STALE: 'STALE'}


class IKRequestTimeout(TimeoutError):
    """No answer carrying the request's stamp arrived in time."""


@dataclass(frozen=True)
class _Answer:
    """What the answers to goals and to paths share: the status carrying their stamp."""

    status: DiagnosticStatus

    @property
    def values(self):
        """Return the status key/value pairs as a dict."""
        return status_values(self.status)


@dataclass(frozen=True)
class IKAnswer(_Answer):
    """
    The node's answer to one request.

    :param status: the ``DiagnosticStatus`` carrying the request's stamp
    :param solution: the matching ``JointState``, or None when none was published
    """

    solution: JointState = None

    @property
    def converged(self):
        """Tell whether the goal was met."""
        return self.values.get('converged') == 'true'

    @property
    def positions(self):
        """Return the solution as {joint name: position}, empty without a solution."""
        if self.solution is None:
            return {}
        return dict(zip(self.solution.name, self.solution.position))


@dataclass(frozen=True)
class PathAnswer(_Answer):
    """
    The node's answer to one path request.

    :param status: the ``DiagnosticStatus`` carrying the request's stamp
    :param trajectory: the matching ``JointTrajectory``, or None when none was published
    """

    trajectory: JointTrajectory = None

    @property
    def fraction(self):
        """Return the share of the path achieved, 0 .. 1 (0 for a refused path)."""
        return float(self.values.get('fraction', 0.0))

    @property
    def complete(self):
        """Tell whether the whole path was achieved."""
        return self.values.get('converged') == 'true'


# Stamps are unique to a client modulo this many nanoseconds (1 ms).
_TAG_SPACE = 1_000_000
#: Most copies of a request sent again while its answer is awaited.
MAX_RESENDS = 3


class _Pending:
    def __init__(self, answer_type=IKAnswer):
        self.future = Future()
        self.answer_type = answer_type
        self.status = None
        self.solution = None


class IKClient:
    """Send goals to an ``ik_node`` and match its answers to them by stamp."""

    def __init__(self, node, namespace='', spin=True):
        """
        Create the goal publishers and answer subscriptions on ``node``.

        :param node: an rclpy ``Node``
        :param namespace: namespace of the ik_node to talk to, e.g. ``/arm``; default the
            node's own namespace (relative topic names)
        :param spin: True: ``solve`` spins ``node`` while it waits, as
            ``rclpy.spin_until_future_complete`` does; False: another thread spins it
            (a ``MultiThreadedExecutor``, say) and ``solve`` only waits
        """
        self._node = node
        self._spin = spin
        prefix = namespace.rstrip('/') + '/' if namespace else ''
        qos = topic_qos()
        self._point_publisher = node.create_publisher(PointStamped, prefix + 'goal', qos)
        self._pose_publisher = node.create_publisher(PoseStamped, prefix + 'goal_pose', qos)
        self._path_publisher = node.create_publisher(Path, prefix + 'goal_path', qos)
        self._subscriptions = (
            node.create_subscription(DiagnosticStatus, prefix + 'status', self._on_status, qos),
            node.create_subscription(JointState, prefix + 'solution', self._on_solution, qos))
        self._trajectory_subscription = node.create_subscription(
            JointTrajectory, prefix + 'trajectory', self._on_solution, qos)
        self._pending = {}
        self._lock = threading.Lock()
        self._last_stamp = 0
        # The stamp is the request id. Its sub-millisecond digits carry this client's
        # random tag, so two clients that read the same clock (or simulated time still at
        # 0) send the same stamp with a chance of one in a million per millisecond, not
        # always, and do not take each other's answers.
        self._tag = secrets.randbelow(_TAG_SPACE)

    def _fresh_stamp(self):
        with self._lock:
            now = self._node.get_clock().now().nanoseconds
            stamp = max(now, self._last_stamp + 1)
            stamp += (self._tag - stamp) % _TAG_SPACE
            self._last_stamp = stamp
            return time_from_nanoseconds(stamp)

    def connected(self, pose=False, path=False):
        """Tell whether a node is subscribed to the goal topic and answering on ours."""
        if path:
            return self._path_publisher.get_subscription_count() > 0 and \
                self._subscriptions[0].get_publisher_count() > 0 and \
                self._trajectory_subscription.get_publisher_count() > 0
        publisher = self._pose_publisher if pose else self._point_publisher
        return publisher.get_subscription_count() > 0 and all(
            subscription.get_publisher_count() > 0 for subscription in self._subscriptions)

    def solve_async(self, position, orientation=None, frame_id=''):
        """
        Send one goal and return a ``Future`` completed with its ``IKAnswer``.

        :param position: (x, y) or (x, y, z) in [m]; z = 0 for planar chains
        :param orientation: optional quaternion (x, y, z, w): makes it a pose goal
        :param frame_id: frame of the goal; empty means the chain's base frame
        :return: ``rclpy.task.Future``
        """
        xyz = [float(v) for v in position] + [0.0] * (3 - len(position))
        stamp = self._fresh_stamp()
        pending = _Pending()
        with self._lock:
            self._pending[stamp_key(stamp)] = pending
        if orientation is None:
            message = PointStamped()
            message.point.x, message.point.y, message.point.z = xyz
            publisher = self._point_publisher
        else:
            message = PoseStamped()
            message.pose.position.x, message.pose.position.y, message.pose.position.z = xyz
            q = message.pose.orientation
            q.x, q.y, q.z, q.w = (float(v) for v in orientation)
            publisher = self._pose_publisher
        message.header.stamp = stamp
        message.header.frame_id = frame_id
        pending.future.key = stamp_key(stamp)
        pending.future.resend = lambda: publisher.publish(message)
        publisher.publish(message)
        return pending.future

    def solve_path_async(self, positions, orientations=None, frame_id=''):
        """
        Send one path and return a ``Future`` completed with its ``PathAnswer``.

        :param positions: waypoints, each (x, y) or (x, y, z) in [m]
        :param orientations: optional quaternions (x, y, z, w), one per waypoint
        :param frame_id: frame of the path; empty means the chain's base frame
        :return: ``rclpy.task.Future``
        """
        stamp = self._fresh_stamp()
        pending = _Pending(PathAnswer)
        with self._lock:
            self._pending[stamp_key(stamp)] = pending
        message = Path()
        message.header.stamp = stamp
        message.header.frame_id = frame_id
        for index, position in enumerate(positions):
            pose = PoseStamped()
            pose.header = message.header
            xyz = [float(v) for v in position] + [0.0] * (3 - len(position))
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = xyz
            q = pose.pose.orientation
            if orientations is not None:
                q.x, q.y, q.z, q.w = (float(v) for v in orientations[index])
            message.poses.append(pose)
        pending.future.key = stamp_key(stamp)
        pending.future.resend = lambda: self._path_publisher.publish(message)
        self._path_publisher.publish(message)
        return pending.future

    def solve(self, position, orientation=None, timeout=5.0, frame_id=''):
        """
        Send one goal and wait for its answer.

        :param position: (x, y) or (x, y, z) in [m]
        :param orientation: optional quaternion (x, y, z, w)
        :param timeout: seconds to wait, discovery included
        :param frame_id: frame of the goal; empty means the chain's base frame
        :return: ``IKAnswer``
        :raises IKRequestTimeout: no node answered in time
        """
        deadline = time.monotonic() + timeout
        self._wait_connected(deadline, timeout, pose=orientation is not None)
        future = self.solve_async(position, orientation, frame_id)
        return self._await(future, deadline, timeout, f'goal {list(position)}')

    def solve_path(self, positions, orientations=None, timeout=10.0, frame_id=''):
        """
        Send one Cartesian path and wait for its answer.

        :param positions: waypoints, each (x, y) or (x, y, z) in [m]
        :param orientations: optional quaternions (x, y, z, w), one per waypoint; planar
            chains and ``path_positions_only`` ignore them
        :param timeout: seconds to wait, discovery included
        :param frame_id: frame of the path; empty means the chain's base frame
        :return: ``PathAnswer``
        :raises IKRequestTimeout: no node answered in time
        """
        deadline = time.monotonic() + timeout
        self._wait_connected(deadline, timeout, path=True)
        future = self.solve_path_async(positions, orientations, frame_id)
        return self._await(future, deadline, timeout, f'path of {len(positions)} waypoints')

    def _wait_connected(self, deadline, timeout, pose=False, path=False):
        while not self.connected(pose, path):
            if time.monotonic() >= deadline:
                raise IKRequestTimeout(f'no ik_node found on {self._point_publisher.topic_name} '
                                       f'within {timeout} s')
            self._wait(None, min(0.05, deadline - time.monotonic()))

    def _await(self, future, deadline, timeout, what):
        # Discovery is not symmetric: we may see the node's answer topics before its
        # publishers see us, and an answer sent then is lost. So the same request (same
        # stamp, same content: the node answers a copy from its memory and never solves it
        # twice) is sent again, at most MAX_RESENDS times, spread evenly over what is
        # left of the timeout, so a slow node is not buried in copies.
        interval = max(deadline - time.monotonic(), 0.0) / (MAX_RESENDS + 1)
        for resends in range(MAX_RESENDS + 1):
            until = min(time.monotonic() + interval, deadline)
            while not future.done() and time.monotonic() < until:
                self._wait(future, until - time.monotonic())
            if future.done() or resends == MAX_RESENDS:
                break
            future.resend()
        if not future.done():
            with self._lock:
                self._pending.pop(future.key, None)
            future.cancel()
            raise IKRequestTimeout(f'no answer to {what} (stamp {future.key}) within {timeout} s')
        return future.result()

    def _wait(self, future, seconds):
        if self._spin:
            if future is None:
                rclpy.spin_once(self._node, timeout_sec=seconds)
            else:
                rclpy.spin_until_future_complete(self._node, future, timeout_sec=seconds)
            return
        # Another thread spins the node: just wait for the callbacks to complete it.
        if future is None:
            time.sleep(seconds)
            return
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        done.wait(seconds)

    def _on_status(self, status):
        self._record(status_values(status).get('goal_stamp'), 'status', status)

    def _on_solution(self, solution):
        self._record(stamp_key(solution.header.stamp), 'solution', solution)

    def _record(self, key, field, message):
        """File one half of an answer; complete the request's future once it is whole."""
        with self._lock:
            pending = self._pending.get(key)
            if pending is None:
                return  # another client's request, or one that timed out
            # The first copy of each half is kept: when a resend is answered from the
            # node's memory, its status ('request: repeat') can arrive before the first
            # answer's solution, and must not stand in for the first answer's status.
            if getattr(pending, field) is None:
                setattr(pending, field, message)
            finished = self._finished(pending)
            if finished:
                del self._pending[key]
        if finished:
            pending.future.set_result(pending.answer_type(pending.status, pending.solution))

    @staticmethod
    def _finished(pending):
        # The status says whether a solution was published too; wait for it however
        # the two topics interleave.
        if pending.status is None:
            return False
        published = status_values(pending.status).get('solution_published') == 'true'
        return pending.solution is not None or not published


def _answer_document(answer):
    values = answer.values
    document = {
        'converged': answer.converged,
        'level': _LEVEL_NAMES.get(answer.status.level, str(answer.status.level)),
        'message': answer.status.message,
    }
    if answer.solution is not None:
        document['frame_id'] = answer.solution.header.frame_id
        document['joints'] = {name: float(value) for name, value in answer.positions.items()}
    document['status'] = dict(values)
    return document


def _path_document(answer):
    values = answer.values
    document = {
        'complete': answer.complete,
        'fraction': answer.fraction,
        'level': _LEVEL_NAMES.get(answer.status.level, str(answer.status.level)),
        'message': answer.status.message,
    }
    trajectory = answer.trajectory
    if trajectory is not None and trajectory.points:
        last = trajectory.points[-1]
        document['joint_names'] = list(trajectory.joint_names)
        document['points'] = len(trajectory.points)
        document['duration'] = last.time_from_start.sec + last.time_from_start.nanosec * 1e-9
        document['final_positions'] = [float(v) for v in last.positions]
    document['status'] = dict(values)
    return document


def main(args=None):
    """
    Run ``ik_request X Y [Z [QX QY QZ QW]]`` or ``ik_request --path FILE``: print YAML.

    :param args: command line; default ``sys.argv``
    :return: 0 when the goal was met (the whole path achieved), 1 when not (or invalid),
        2 for a bad path file, 3 on timeout
    """
    import yaml
    from ik_node.files import CommandError, read_waypoints
    argv = remove_ros_args(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(
        prog='ik_request',
        description='Ask a running ik_node for one solution: 2 numbers (planar x y), 3 '
                    '(x y z) or 7 (x y z qx qy qz qw, a pose goal); or, with --path, for '
                    'the joint trajectory of a Cartesian path.')
    parser.add_argument('numbers', nargs='*', type=float, metavar='N')
    parser.add_argument('--path', help='waypoints file: CSV (x,y / x,y,z / x,y,z,qx,qy,qz,qw) '
                                       'or nav_msgs/Path YAML as in msg_examples')
    parser.add_argument('--timeout', type=float, default=None,
                        help='seconds (default 5 for a goal, 10 for a path)')
    parser.add_argument('--frame', default='', help='goal frame (default: the base frame)')
    parser.add_argument('--namespace', default='', help='namespace of the ik_node')
    arguments = parser.parse_args(argv[1:])
    if arguments.path is not None:
        if arguments.numbers:
            parser.error('give numbers or --path, not both')
        try:
            waypoints = read_waypoints(arguments.path)
        except (CommandError, OSError, UnicodeDecodeError, csv.Error) as error:
            print(f'ik_request: error: {error}', file=sys.stderr)
            return 2
    elif len(arguments.numbers) not in (2, 3, 7):
        parser.error(f'give 2, 3 or 7 numbers, got {len(arguments.numbers)}')
    rclpy.init(args=args)
    node = rclpy.create_node('ik_request')
    try:
        client = IKClient(node, arguments.namespace)
        if arguments.path is not None:
            answer = client.solve_path(*waypoints, arguments.timeout or 10.0, arguments.frame)
        else:
            position, orientation = arguments.numbers[:3], (
                arguments.numbers[3:] if len(arguments.numbers) == 7 else None)
            answer = client.solve(position, orientation, arguments.timeout or 5.0,
                                  arguments.frame)
    except IKRequestTimeout as error:
        print(f'ik_request: error: {error}', file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if arguments.path is not None:
        sys.stdout.write(yaml.safe_dump(_path_document(answer), sort_keys=False))
        return 0 if answer.complete else 1
    sys.stdout.write(yaml.safe_dump(_answer_document(answer), sort_keys=False))
    return 0 if answer.converged else 1
