"""
The ROS 2 node ``ik_node``: goals and paths in, joint states and trajectories out.

Goals come on ``goal``/``goal_pose`` and are answered on ``solution``; Cartesian paths
come on ``goal_path`` and are answered on ``trajectory``.

The node is glue: parameters -> ``Config`` (``params``), message -> goal array
(``conversions``), solve (``core``), result -> messages (``conversions``). Every goal and
path, good or bad, is answered on ``status`` with its stamp, which is how a requester
matches an answer to its request.
"""

import collections
import dataclasses
import threading
import time
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import (diagnostic_status, goal_from_point, goal_from_pose,
                                 joint_state, joint_trajectory, markers, stamp_is_zero,
                                 waypoints_from_path)
from ik_node.core import GoalError, IKError
from ik_node.core.limits import shorten_text
from ik_node.core.path import solve_path
from ik_node.core.solver import warm_up
from ik_node.params import build_config, coupled_parameters, PARAMETERS
from nav_msgs.msg import Path
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

__all__ = ['DIAGNOSTICS_PERIOD', 'IKNode', 'INLINE_SECONDS', 'JOINT_STATE_MAX_AGE', 'main',
           'PATH_QUEUE_DEPTH', 'QUEUE_DEPTH', 'spin_until_shutdown', 'topic_qos']

#: Goals queued per topic while the node is busy; past it the oldest are dropped, so a
#: flood costs bounded memory and the node always works on the newest goals.
QUEUE_DEPTH = 100
#: Goals are solved on the executor's thread for at most this long plus one goal's time
#: budget, in [s], before parameter calls and new goals are served again; a goal whose
#: budget alone is longer is solved on a thread of its own.
INLINE_SECONDS = 0.2
#: Period of the /diagnostics report, in [s].
DIAGNOSTICS_PERIOD = 1.0
#: A joint state older than this is stale: the joint_states seed policy falls back, in [s].
JOINT_STATE_MAX_AGE = 1.0
#: Paths waiting for the path thread; past it the oldest is answered as dropped.
PATH_QUEUE_DEPTH = 10


def topic_qos():
    """Return the QoS of the goal and answer topics: reliable, keep last ``QUEUE_DEPTH``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)


_TYPES = {
    'string': ParameterType.PARAMETER_STRING,
    'double': ParameterType.PARAMETER_DOUBLE,
    'integer': ParameterType.PARAMETER_INTEGER,
    'bool': ParameterType.PARAMETER_BOOL,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}
_EMPTY_ARRAY_TYPES = {'double_array': Parameter.Type.DOUBLE_ARRAY,
                      'string_array': Parameter.Type.STRING_ARRAY}


def _descriptor(spec):
    unit = f' [{spec.unit}]' if spec.unit else ''
    descriptor = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind],
                                     description=spec.description + unit)
    if spec.kind == 'double' and spec.minimum is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    if spec.kind == 'integer' and spec.minimum is not None:
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    if spec.choices:
        descriptor.additional_constraints = f'one of: {", ".join(spec.choices)}'
    return descriptor


class IKNode(Node):
    """Serve Newton IK solutions for one chain, rebuilt whole when a parameter changes."""

    def __init__(self, **kwargs):
        """
        Declare every parameter, build the chain and solver, and open the topics.

        :raises IKError: the parameters do not describe a usable chain
        :raises ParameterException: a parameter override has the wrong type or range
        """
        super().__init__('ik_node', **kwargs)
        for spec in PARAMETERS:
            default = spec.default
            if default == [] and spec.kind in _EMPTY_ARRAY_TYPES:
                # rclpy cannot infer a type from [], so declare the type itself.
                default = _EMPTY_ARRAY_TYPES[spec.kind]
            self.declare_parameter(spec.name, default, _descriptor(spec))
        # An array declared by type alone stays unset, and rclpy then reports no value for
        # it (ros2 param get says "not set", a dump leaves it out): give it a real empty one.
        unset = [Parameter(name, _EMPTY_ARRAY_TYPES[kind], [])
                 for name, kind, value in self._declared() if value is None]
        if unset:
            self.set_parameters(unset)
        self._topic_description = None
        self._report = _Report()
        self._config = self._build(self._parameter_values())
        self._pending_change = None
        self._apply_parameter_requests_whole()
        # Compile the solver's kernels, or load them from numba's cache, before the goal
        # topics open: the first goal is answered as fast as the hundredth.
        start = time.perf_counter()
        warm_up()
        self.get_logger().info(f'solver kernels ready in {time.perf_counter() - start:.2f} s')
        self._previous_solution = None
        self._reported_failures = set()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        goal_qos = topic_qos()
        self._solution_publisher = self.create_publisher(JointState, 'solution', goal_qos)
        self._status_publisher = self.create_publisher(DiagnosticStatus, 'status', goal_qos)
        self._marker_publisher = self.create_publisher(MarkerArray, 'markers', 10)
        # The executor's thread takes goals, checks them and queues them, then solves
        # them in one batch that begins no goal after INLINE_SECONDS, coming back for the
        # rest through a guard condition, so parameter calls and new goals are served in
        # between and no Python thread competes for the GIL. A goal whose
        # budget alone is longer goes to a solver thread (the kernels release the GIL),
        # and the queue waits for it, so goals are still answered in order.
        self._queue = collections.deque()
        self._next_chunk = self.create_guard_condition(self._solve_chunk)
        self._long_solve = None
        self._long_solve_ready = threading.Condition()
        self._stopping = False
        self._solver_thread = threading.Thread(target=self._solve_long, name='ik_node solver',
                                               daemon=True)
        self._solver_thread.start()
        self._point_subscription = self.create_subscription(
            PointStamped, 'goal', self._on_point_goal, goal_qos)
        self._pose_subscription = self.create_subscription(
            PoseStamped, 'goal_pose', self._on_pose_goal, goal_qos)
        # Paths are solved on a thread of their own (a path can take its whole
        # path_timeout; the kernels release the GIL), one after another, in order.
        self._trajectory_publisher = self.create_publisher(JointTrajectory, 'trajectory',
                                                           goal_qos)
        self._paths = collections.deque()
        self._paths_ready = threading.Condition()
        self._path_thread = threading.Thread(target=self._solve_paths, name='ik_node paths',
                                             daemon=True)
        self._path_thread.start()
        self.create_subscription(Path, 'goal_path', self._on_path, goal_qos)
        self._status_name = self.get_fully_qualified_name()
        # Where the robot is, for the joint_states seed policy; best effort matches both
        # reliable and best-effort publishers.
        self._joint_state = None
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 qos_profile_sensor_data)
        # The robot's URDF as robot_state_publisher shares it: latched (transient local).
        self.create_subscription(String, 'robot_description', self._on_robot_description,
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # /diagnostics, absolute, as robot monitors and rqt_robot_monitor read it.
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)
        self.get_logger().info(f'serving {self._describe(self._config)}')

    def _declared(self):
        """Yield (name, kind, value) of every parameter of the table; None when unset."""
        for spec in PARAMETERS:
            try:
                yield spec.name, spec.kind, self.get_parameter(spec.name).value
            except ParameterUninitializedException:
                yield spec.name, spec.kind, None

    def _parameter_values(self):
        return {name: value for name, _, value in self._declared()}

    @staticmethod
    def _describe(config):
        chain = config.chain
        kind = 'planar' if chain.planar else 'spatial'
        return (f'{kind} chain {shorten_text(chain.base_frame)} -> '
                f'{shorten_text(chain.tip_frame)} with {chain.dof} joints '
                f'({shorten_text(", ".join(chain.joint_names))}), method '
                f'{config.settings.method}')

    def _report_failure(self, where):
        """Log an unexpected exception: with its traceback the first time it is seen."""
        text = traceback.format_exc()
        key = (where, text.strip().splitlines()[-1][:200])
        if key in self._reported_failures:
            self.get_logger().error(f'{where} failed again: {key[1]}', throttle_duration_sec=1.0)
        else:
            self._reported_failures.add(key)
            self.get_logger().error(f'{where} failed; the node keeps serving. {text}')
        return key[1]

    def _build(self, values):
        """
        Build a configuration; the robot_description topic fills in for an absent URDF.

        Precedence: the robot_description parameter, then urdf_file, then the URDF last
        received on the robot_description topic (used once tip_link names its tool
        link), then the planar chain.
        """
        text = self._topic_description
        if text and not values['robot_description'] and not values['urdf_file'] and \
                values['tip_link']:
            config = build_config({**values, 'robot_description': text})
            return dataclasses.replace(config, source='robot_description topic')
        return build_config(values)

    def _on_robot_description(self, message):
        try:
            self._take_robot_description(message.data)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the old chain, nothing more
            self._report_failure('a robot_description message')

    def _take_robot_description(self, text):
        values = self._parameter_values()
        previous, self._topic_description = self._topic_description, text
        if values['robot_description'] or values['urdf_file']:
            self.get_logger().info('a URDF arrived on robot_description; the robot_description '
                                   'or urdf_file parameter takes precedence')
            return
        if not values['tip_link']:
            self.get_logger().warn('a URDF arrived on robot_description; set tip_link (and '
                                   'base_link) to serve a chain from it')
            return
        try:
            config = self._build(values)
        except IKError as error:
            self._topic_description = previous
            reason = f'URDF from robot_description refused, the old chain serves: {error}'
            self.get_logger().error(reason)
            self._report.chain_refused(reason)
            return
        self._swap(config)

    def _swap(self, config):
        if config.chain.joint_names != self._config.chain.joint_names or \
                config.chain.base_frame != self._config.chain.base_frame:
            self._previous_solution = None
        self._config = config
        self._report.chain_refused(None)
        self.get_logger().info(f'now serving {self._describe(config)} (from {config.source})')

    def _on_set_parameters(self, parameters):
        """Build a whole new configuration from the candidate values; swap it in or refuse."""
        try:
            return self._set_parameters(parameters)
        except Exception:  # noqa: B902 - the boundary: a bug refuses the change, nothing more
            reason = self._report_failure('a parameter change')
            return SetParametersResult(successful=False,
                                       reason=f'internal error, change refused: {reason}')

    def _apply_parameter_requests_whole(self):
        """
        Make one SetParameters request one change, whatever the order of its parameters.

        rclpy's service sets a request's parameters one by one, each through the on-set
        callback, so a file loaded with ``ros2 param load`` would be applied key by key
        and half of it refused (a urdf_file before its tip_link). Wrapped here, every
        step of the request is judged by the configuration the whole request makes.
        """
        for service in self.services:
            if service.srv_type is not SetParameters:
                continue
            original = service.callback

            def whole(request, response, original=original):
                owned = {}
                for message in request.parameters:
                    if message.name in _OWNED:
                        owned[message.name] = Parameter.from_parameter_msg(message).value
                self._pending_change = owned if len(owned) > 1 else None
                try:
                    return original(request, response)
                finally:
                    self._pending_change = None
            service.callback = whole

    def _set_parameters(self, parameters):
        owned = [parameter for parameter in parameters if parameter.name in _OWNED]
        if not owned:
            # use_sim_time and whatever else rclpy declares are rclpy's to check.
            return SetParametersResult(successful=True)
        values = self._parameter_values()
        values.update(self._pending_change or {})
        values.update({parameter.name: parameter.value for parameter in owned})
        try:
            config = self._build(values)
        except IKError as error:
            reason = str(error)
            coupled = coupled_parameters(parameter.name for parameter in owned)
            if len(owned) == 1 and not self._pending_change and coupled:
                reason += (f' (parameters that change together: {", ".join(coupled)}; set '
                           f'them in one SetParametersAtomically call or one parameter file)')
            self.get_logger().warn(f'parameter change refused: {reason}')
            self._report.chain_refused(reason)
            return SetParametersResult(successful=False, reason=reason)
        self._swap(config)
        return SetParametersResult(successful=True)

    def _on_point_goal(self, message):
        self._serve(self._point_subscription, message, _parse_point)

    def _on_pose_goal(self, message):
        self._serve(self._pose_subscription, message, goal_from_pose)

    def _serve(self, subscription, first, parse):
        """Check a goal, and every goal queued behind it, and queue them for the solver."""
        config = self._config
        goals = []
        messages = [first]
        try:
            messages = _drain(subscription, first)
            for message in messages:
                stamp = self._answer_stamp(message.header.stamp)
                try:
                    position, orientation = parse(message, config.chain)
                except GoalError as error:
                    self._refuse(config, stamp, f'invalid goal: {error}', 'invalid_goal')
                    continue
                goals.append((config, stamp, position, orientation))
        except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, the node serves on
            reason = self._report_failure('taking a goal')
            for message in messages:
                self._refuse(config, self._answer_stamp(message.header.stamp),
                             f'internal error: {reason}', 'internal_error')
            return
        self._queue.extend(goals)
        # Past QUEUE_DEPTH goals waiting, the oldest go, as the middleware's keep-last
        # queue would drop them: memory stays bounded and the newest goals are served.
        while len(self._queue) > QUEUE_DEPTH:
            self._queue.popleft()
            self._report.dropped()
        self._solve_chunk()

    def _solve_chunk(self):
        """Solve the queued goals on the executor's thread for a while, or hand them over."""
        if not self._queue or self._long_solve is not None:
            return
        config, _, _, orientation = self._queue[0]
        goals = []
        while self._queue and self._queue[0][0] is config and \
                (self._queue[0][3] is None) == (orientation is None):
            goals.append(self._queue.popleft()[1:])
        if config.settings.timeout > INLINE_SECONDS:
            with self._long_solve_ready:
                self._long_solve = (config, goals)
                self._long_solve_ready.notify()
            return
        # Goals not begun within INLINE_SECONDS wait for the next round, after whatever
        # else the executor has to do.
        later = self._solve_guarded(config, goals, INLINE_SECONDS)
        self._queue.extendleft((config, *goal) for goal in reversed(later))
        if self._queue:
            self._next_chunk.trigger()

    def _solve_long(self):
        """Solve handed-over goals until the node is destroyed: the solver thread's loop."""
        while True:
            with self._long_solve_ready:
                while self._long_solve is None and not self._stopping:
                    self._long_solve_ready.wait()
                if self._stopping:
                    return
                config, goals = self._long_solve
            try:
                self._solve_guarded(config, goals)
            finally:
                with self._long_solve_ready:
                    self._long_solve = None
                self._next_chunk.trigger()

    def _solve_guarded(self, config, goals, start_within=None):
        try:
            return self._solve(config, goals, start_within)
        except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, solving goes on
            reason = self._report_failure('solving a goal')
            for stamp, _, _ in goals:
                self._refuse(config, stamp, f'internal error: {reason}', 'internal_error')
            return []

    def destroy_node(self):
        """Stop the solver and path threads, then destroy the node."""
        with self._long_solve_ready:
            self._stopping = True
            self._long_solve_ready.notify()
        with self._paths_ready:
            self._paths_ready.notify()
        self._solver_thread.join(timeout=5.0)
        self._path_thread.join(timeout=5.0)
        return super().destroy_node()

    def _on_path(self, message):
        config = self._config
        stamp = self._answer_stamp(message.header.stamp)
        try:
            try:
                positions, orientations = waypoints_from_path(message, config.chain,
                                                              config.path_positions_only)
            except GoalError as error:
                self._refuse(config, stamp, f'invalid path: {error}', 'invalid_path', path=True)
                return
            with self._paths_ready:
                self._paths.append((config, stamp, positions, orientations))
                dropped = self._paths.popleft() if len(self._paths) > PATH_QUEUE_DEPTH else None
                self._paths_ready.notify()
            if dropped:
                self._report.dropped()
                self._refuse(dropped[0], dropped[1], f'path dropped: more than '
                             f'{PATH_QUEUE_DEPTH} paths waiting', 'dropped', path=True)
        except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, the node serves on
            reason = self._report_failure('taking a path')
            self._refuse(config, stamp, f'internal error: {reason}', 'internal_error', path=True)

    def _solve_paths(self):
        """Solve queued paths until the node is destroyed: the path thread's loop."""
        while True:
            with self._paths_ready:
                while not self._paths and not self._stopping:
                    self._paths_ready.wait()
                if self._stopping:
                    return
                config, stamp, positions, orientations = self._paths.popleft()
            try:
                self._solve_path(config, stamp, positions, orientations)
            except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, solving goes on
                reason = self._report_failure('solving a path')
                self._refuse(config, stamp, f'internal error: {reason}', 'internal_error',
                             path=True)

    def _solve_path(self, config, stamp, positions, orientations):
        seed, seed_words = self._seed(config)
        try:
            result = solve_path(config.solver, positions, orientations, seed,
                                config.path_settings)
        except GoalError as error:
            self._refuse(config, stamp, f'invalid path: {error}', 'invalid_path', path=True)
            return
        self._report.answered(result.complete, result.solve_time * 1e3)
        published = result.complete or config.publish_unconverged
        if published:
            self._trajectory_publisher.publish(joint_trajectory(config.chain, result, stamp))
        if result.complete:
            self._previous_solution = result.positions[-1]
            level = 'ok'
            words = f'path complete: {len(result)} points, {result.times[-1]:.3g} s'
        else:
            level = 'warn'
            words = (f'{result.message}; fraction {result.fraction:.3f}, closest position '
                     f'error there {result.position_error:.3g} m')
            self.get_logger().warn(f'path not achieved: {words}', throttle_duration_sec=1.0)
        self._status_publisher.publish(diagnostic_status(
            self._status_name, level, words, stamp, {
                'kind': 'path', 'converged': result.complete, 'reason': result.reason,
                'fraction': result.fraction, 'points': len(result),
                'largest_joint_step': result.largest_step,
                'duration': float(result.times[-1]), 'solution_published': published,
                'iterations': result.iterations, 'position_error': result.position_error,
                'method': config.settings.method, 'solve_time_ms': result.solve_time * 1e3,
                'chain_source': config.source, 'seed': seed_words}))

    def _answer_stamp(self, stamp):
        return self.get_clock().now().to_msg() if stamp_is_zero(stamp) else stamp

    def _on_joint_states(self, message):
        if len(message.name) == len(message.position):
            self._joint_state = (dict(zip(message.name, message.position)), time.monotonic())

    def _seed(self, config):
        """
        Return the seed of the next goals and how it was chosen, in words for the status.

        ``joint_states`` falls back to the previous answer (or ``initial_positions``) when
        no joint state has come, it is older than JOINT_STATE_MAX_AGE, or it lacks one of
        the chain's joints; the status says so.
        """
        policy = config.seed_policy
        note = ''
        if policy == 'joint_states':
            state = self._joint_state
            names = config.chain.joint_names
            missing = [] if state is None else [name for name in names if name not in state[0]]
            if state is None:
                note = 'no joint_states received'
            elif time.monotonic() - state[1] > JOINT_STATE_MAX_AGE:
                note = f'joint_states older than {JOINT_STATE_MAX_AGE:g} s'
            elif missing:
                note = f'joint_states lacks {shorten_text(", ".join(missing))}'
            else:
                seed = np.array([state[0][name] for name in names], dtype=float)
                if np.all(np.isfinite(seed)):
                    return seed, 'joint_states'
                note = 'joint_states holds NaN or inf'
            policy = 'previous'
        if policy == 'previous' and self._previous_solution is not None and \
                len(self._previous_solution) == config.chain.dof:
            return self._previous_solution, 'previous' + (f' ({note})' if note else '')
        return config.initial_positions, 'initial' + (f' ({note})' if note else '')

    def _solve(self, config, goals, start_within=None):
        """
        Solve goals and publish their answers; return the goals left for later.

        :param start_within: see ``Solver.solve_batch``: goals not begun within this many
            seconds are not solved now but returned, in order
        """
        pose = goals[0][2] is not None
        seed, seed_words = self._seed(config)
        start = time.perf_counter()
        if len(goals) == 1:
            results = [config.solver.solve(goals[0][1], goals[0][2], seed)]
        else:
            batch = config.solver.solve_batch(
                np.array([position for _, position, _ in goals]),
                np.array([orientation for _, _, orientation in goals]) if pose else None, seed,
                start_within)
            results = [batch[index] for index in range(len(goals))]
        later = [goal for goal, result in zip(goals, results) if result.reason == 'not_started']
        if later:
            goals, results = zip(*[(goal, result) for goal, result in zip(goals, results)
                                   if result.reason != 'not_started'])
        # A batch's time is shared out: each goal reports its part of it.
        solve_time_ms = (time.perf_counter() - start) * 1e3 / max(len(goals), 1)
        for (stamp, position, _), result in zip(goals, results):
            self._answer(config, stamp, position, pose, result, solve_time_ms, len(goals),
                         seed_words)
            if result.converged:
                self._previous_solution = result.positions
        if goals and self._marker_publisher.get_subscription_count() > 0:
            stamp, position, _ = goals[-1]
            self._marker_publisher.publish(markers(config.chain, results[-1].positions,
                                                   position, stamp))
        return later

    def _publish_diagnostics(self):
        config = self._config
        level, words, values = self._report.take()
        status = diagnostic_status(self._status_name, level, words, None,
                                   {'chain': self._describe(config), **values})
        status.hardware_id = config.chain.base_frame
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)

    def _answer(self, config, stamp, position, pose, result, solve_time_ms, batch_size,
                seed_words):
        self._report.answered(result.converged, solve_time_ms)
        published = result.converged or config.publish_unconverged
        if published:
            self._solution_publisher.publish(joint_state(config.chain, result.positions, stamp))
        if result.converged:
            level, words = 'ok', f'converged in {result.iterations} iterations'
        else:
            level = 'warn'
            words = (f'{result.message}; closest position error {result.position_error:.3g} m'
                     + (f', orientation error {result.orientation_error:.3g} rad'
                        if pose else ''))
            self.get_logger().warn(f'goal {position.tolist()} not met: {words}',
                                   throttle_duration_sec=1.0)
        self._status_publisher.publish(diagnostic_status(
            self._status_name, level, words, stamp, {
                'converged': result.converged, 'reason': result.reason,
                'solution_published': published,
                'iterations': result.iterations, 'restarts': result.restarts,
                'position_error': result.position_error,
                'orientation_error': result.orientation_error,
                'method': config.settings.method, 'solve_time_ms': solve_time_ms,
                'batch_size': batch_size, 'chain_source': config.source, 'seed': seed_words}))

    def _refuse(self, config, stamp, words, reason, path=False):
        self._report.refused()
        self.get_logger().warn(f'{"path" if path else "goal"} refused: {words}',
                               throttle_duration_sec=1.0)
        values = {'kind': 'path', 'fraction': 0.0, 'points': 0} if path else {}
        self._status_publisher.publish(diagnostic_status(
            self._status_name, 'error', words, stamp, {
                **values, 'converged': False, 'reason': reason, 'solution_published': False,
                'iterations': 0, 'restarts': 0,
                'position_error': float('nan'), 'orientation_error': float('nan'),
                'method': config.settings.method, 'solve_time_ms': 0.0}))


class _Report:
    """What /diagnostics says: counts and solve times since the last report."""

    def __init__(self):
        self._lock = threading.Lock()
        self._times = []
        self._converged = 0
        self._refused = 0
        self._total = 0
        self._dropped = 0
        self._chain_refusal = None

    def answered(self, converged, solve_time_ms):
        with self._lock:
            self._times.append(solve_time_ms)
            self._converged += bool(converged)
            self._total += 1

    def refused(self):
        with self._lock:
            self._refused += 1

    def dropped(self):
        with self._lock:
            self._dropped += 1

    def chain_refused(self, reason):
        with self._lock:
            self._chain_refusal = reason

    def take(self):
        """Return (level, words, values) and start a new period."""
        with self._lock:
            times, converged, refused = self._times, self._converged, self._refused
            self._times, self._converged, self._refused = [], 0, 0
            total, dropped, chain_refusal = self._total, self._dropped, self._chain_refusal
        served = len(times)
        share = converged / served if served else 1.0
        values = {'goals_served': served, 'goals_converged_share': share,
                  'goals_refused': refused, 'goals_dropped_total': dropped,
                  'goals_served_total': total,
                  'mean_solve_time_ms': float(np.mean(times)) if times else 0.0,
                  'p99_solve_time_ms': float(np.percentile(times, 99)) if times else 0.0}
        if chain_refusal:
            values['last_refusal'] = shorten_text(chain_refusal, 300)
            return 'error', 'last chain change refused; the previous chain serves', values
        if served and share < 0.5:
            return 'warn', f'{served - converged} of {served} recent goals not met', values
        return 'ok', f'{served} goals served, {converged} met', values


_OWNED = frozenset(spec.name for spec in PARAMETERS)


def _parse_point(message, chain):
    return goal_from_point(message, chain), None


def _drain(subscription, first):
    """
    Return ``first`` and every goal already queued behind it, up to ``QUEUE_DEPTH``.

    The executor hands over one message per callback, and its per-message cost, not the
    solver, is what limits a Python node's rate; taking the backlog here, in one go,
    lets a busy node answer it with one batch solve. This reads the subscription the way
    rclpy's executor itself does; should that internal call ever go, goals are simply
    answered one per callback again.
    """
    messages = [first]
    handle = subscription.handle
    take = getattr(handle, 'take_message', None)
    while take is not None and len(messages) < QUEUE_DEPTH:
        try:
            with handle:
                taken = take(subscription.msg_type, subscription.raw)
        except Exception:  # noqa: B902 - an internal API: never let it stop the node
            break
        if taken is None:
            break
        messages.append(taken[0])
    return messages


def main(args=None):
    """
    Run the node until shut down; return the exit status.

    :param args: command-line arguments for rclpy; default ``sys.argv``
    :return: 0 after a clean shutdown, 1 when the parameters describe no usable chain
    """
    rclpy.init(args=args)
    try:
        node = IKNode()
    except (IKError, ParameterException) as error:
        rclpy.logging.get_logger('ik_node').error(f'cannot start: {error}')
        rclpy.try_shutdown()
        return 1
    spin_until_shutdown(node)
    return 0


def spin_until_shutdown(node):
    """Spin ``node`` until Ctrl-C or an external shutdown, then destroy it and shut down."""
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
