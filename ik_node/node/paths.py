"""
The path server room: Cartesian paths on ``goal_path`` in, ``trajectory`` and ``status`` out.

Paths are solved on a thread of their own (a path can take its whole ``path_timeout``;
the kernels release the GIL), one after another, in order.
"""

import collections
import threading

from ik_node.conversions import joint_trajectory, waypoints_from_path
from ik_node.core import GoalError
from ik_node.core.path import solve_path
from ik_node.node.answers import AnswerMemory, IN_FLIGHT, REPEAT, Request
from ik_node.node.topics import PATH_QUEUE_DEPTH, topic_qos
from nav_msgs.msg import Path
from trajectory_msgs.msg import JointTrajectory

__all__ = ['PathServer']


class PathServer:
    """Queue and answer Cartesian paths on a thread of their own."""

    def __init__(self, node, robot, diagnostics, clouds):
        """
        Open the path topics on ``node`` and start the path thread.

        :param node: the rclpy node
        :param robot: the ``RobotModel`` whose configuration solves each path
        :param diagnostics: the ``Diagnostics`` that answers statuses
        :param clouds: the ``CloudListener``: what statuses say of the cloud, and whether
            goals wait for one (``collision_cloud_required``)
        """
        self._node = node
        self._robot = robot
        self._diagnostics = diagnostics
        self._clouds = clouds
        goal_qos = topic_qos()
        self._trajectory_publisher = node.create_publisher(JointTrajectory, 'trajectory',
                                                           goal_qos)
        self._paths = collections.deque()
        self._paths_ready = threading.Condition()
        self._answers = AnswerMemory()
        self._stopping = False
        self._path_thread = threading.Thread(target=self._solve_paths, name='ik_node paths',
                                             daemon=True)
        self._path_thread.start()
        node.create_subscription(Path, 'goal_path', self._on_path, goal_qos)

    def stop(self):
        """Stop the path thread."""
        with self._paths_ready:
            self._stopping = True
            self._paths_ready.notify()
        self._path_thread.join(timeout=5.0)

    def _on_path(self, message):
        config = self._robot.config
        diagnostics = self._diagnostics
        request = None
        clock = self._node.get_clock()
        try:
            request, answer = Request.arrived(self._answers, message, clock)
            if request.kind == REPEAT:
                diagnostics.repeat(request, answer)
                return
            if request.kind == IN_FLIGHT:
                diagnostics.report.in_flight()
                return
            try:
                positions, orientations = waypoints_from_path(message, config.chain,
                                                              config.path_positions_only)
            except GoalError as error:
                diagnostics.refuse(config, request, f'invalid path: {error}', 'invalid_path',
                                   path=True)
                return
            blind = self._clouds.refusal(config)
            if blind is not None:
                diagnostics.refuse(config, request, blind, 'no_cloud', path=True, remember=False,
                                   extra={'collision_cloud': self._clouds.words(config)})
                return
            with self._paths_ready:
                self._paths.append((config, request, positions, orientations))
                dropped = self._paths.popleft() if len(self._paths) > PATH_QUEUE_DEPTH else None
                self._paths_ready.notify()
            if dropped:
                diagnostics.report.dropped()
                diagnostics.refuse(dropped[0], dropped[1], f'path dropped: more than '
                                   f'{PATH_QUEUE_DEPTH} paths waiting', 'dropped', path=True,
                                   remember=False)
        except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, the node serves on
            reason = diagnostics.report_failure('taking a path')
            if request is not None:
                request.forget()
            diagnostics.refuse(config, Request.unremembered(message, clock),
                               f'internal error: {reason}', 'internal_error', path=True)

    def _solve_paths(self):
        """Solve queued paths until the node is destroyed: the path thread's loop."""
        while True:
            with self._paths_ready:
                while not self._paths and not self._stopping:
                    self._paths_ready.wait()
                if self._stopping:
                    return
                config, request, positions, orientations = self._paths.popleft()
            try:
                self._solve_path(config, request, positions, orientations)
            except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, solving goes on
                reason = self._diagnostics.report_failure('solving a path')
                self._diagnostics.refuse(config, request, f'internal error: {reason}',
                                         'internal_error', path=True, remember=False)

    def _solve_path(self, config, request, positions, orientations):
        seed, seed_words = self._robot.seed(config)
        try:
            result = solve_path(config.solver, positions, orientations, seed,
                                config.path_settings)
        except GoalError as error:
            self._diagnostics.refuse(config, request, f'invalid path: {error}', 'invalid_path',
                                     path=True)
            return
        self._diagnostics.report.answered(result.complete, result.solve_time * 1e3)
        published = result.complete or config.publish_unconverged
        messages = []
        if published:
            messages.append((self._trajectory_publisher,
                             joint_trajectory(config.chain, result, request.stamp)))
        if result.complete:
            self._robot.previous_solution = result.positions[-1]
            level = 'ok'
            words = (f'path complete: {len(result)} path points, {len(result.trajectory)} '
                     f'trajectory points, {result.times[-1]:.3g} s')
        else:
            level = 'warn'
            words = (f'{result.message}; fraction {result.fraction:.3f}, closest position '
                     f'error there {result.position_error:.3g} m')
            self._node.get_logger().warn(f'path not achieved: {words}',
                                         throttle_duration_sec=1.0)
        self._diagnostics.answer(request, level, words, {
            'kind': 'path', 'converged': result.complete, 'reason': result.reason,
            'fraction': result.fraction, 'points': len(result.trajectory),
            'path_points': len(result),
            'largest_joint_step': result.largest_step,
            'duration': float(result.times[-1]), 'solution_published': published,
            'iterations': result.iterations, 'position_error': result.position_error,
            'method': config.settings.method, 'solve_time_ms': result.solve_time * 1e3,
            'chain_source': config.source, 'seed': seed_words,
            'collision_check': config.collision_check,
            'collision_cloud': self._clouds.words(config),
            **({'collision_pair': ' / '.join(result.contact)} if result.contact else {})},
            messages)
