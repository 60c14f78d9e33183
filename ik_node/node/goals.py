"""
The goal server room: goals on ``goal`` / ``goal_pose`` in, ``solution`` and ``status`` out.

The executor's thread takes goals, checks them and queues them, then solves them in one
batch that begins no goal after ``INLINE_SECONDS``, coming back for the rest through a
guard condition, so parameter calls and new goals are served in between and no Python
thread competes for the GIL. A goal whose budget alone is longer goes to a solver
thread (the kernels release the GIL), and the queue waits for it, so goals are still
answered in order.
"""

import collections
import threading
import time

from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import (goal_from_point, goal_from_pose, joint_state_bytes, markers,
                                 obstacle_markers, sphere_markers)
from ik_node.core import GoalError
from ik_node.node.answers import AnswerMemory, IN_FLIGHT, REPEAT, Request
from ik_node.node.topics import INLINE_SECONDS, QUEUE_DEPTH, topic_qos
import numpy as np
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

__all__ = ['GoalServer']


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


class GoalServer:
    """Queue, batch and answer single goals."""

    def __init__(self, node, robot, diagnostics, clouds):
        """
        Open the goal and answer topics on ``node``.

        :param node: the rclpy node
        :param robot: the ``RobotModel`` whose configuration solves each goal
        :param diagnostics: the ``Diagnostics`` that answers statuses
        :param clouds: the ``CloudListener``: what statuses say of the cloud, and whether
            goals wait for one (``collision_cloud_required``)
        """
        self._node = node
        self._robot = robot
        self._diagnostics = diagnostics
        self._clouds = clouds
        goal_qos = topic_qos()
        self._solution_publisher = node.create_publisher(JointState, 'solution', goal_qos)
        self._marker_publisher = node.create_publisher(MarkerArray, 'markers', 10)
        self._queue = collections.deque()
        self._next_chunk = node.create_guard_condition(self._solve_chunk)
        self._long_solve = None
        self._long_solve_ready = threading.Condition()
        self._stopping = False
        self._solver_thread = threading.Thread(target=self._solve_long, name='ik_node solver',
                                               daemon=True)
        self._solver_thread.start()
        self._point_answers, self._pose_answers = AnswerMemory(), AnswerMemory()
        self._point_subscription = node.create_subscription(
            PointStamped, 'goal', self._on_point_goal, goal_qos)
        self._pose_subscription = node.create_subscription(
            PoseStamped, 'goal_pose', self._on_pose_goal, goal_qos)

    def stop(self):
        """Stop the solver thread."""
        with self._long_solve_ready:
            self._stopping = True
            self._long_solve_ready.notify()
        self._solver_thread.join(timeout=5.0)

    def _on_point_goal(self, message):
        self._serve(self._point_subscription, self._point_answers, message, _parse_point)

    def _on_pose_goal(self, message):
        self._serve(self._pose_subscription, self._pose_answers, message, goal_from_pose)

    def _serve(self, subscription, memory, first, parse):
        """Check a goal, and every goal queued behind it, and queue them for the solver."""
        config = self._robot.config
        goals, taken = [], []
        messages = [first]
        clock = self._node.get_clock()
        try:
            messages = _drain(subscription, first)
            for message in messages:
                request, answer = Request.arrived(memory, message, clock)
                taken.append(request)
                if request.kind == REPEAT:
                    self._diagnostics.repeat(request, answer)
                    continue
                if request.kind == IN_FLIGHT:
                    self._diagnostics.report.in_flight()
                    continue
                try:
                    position, orientation = parse(message, config.chain)
                except GoalError as error:
                    self._diagnostics.refuse(config, request, f'invalid goal: {error}',
                                             'invalid_goal')
                    continue
                blind = self._clouds.refusal(config)
                if blind is not None:
                    # Not remembered: a resend once the cloud is back is solved.
                    self._diagnostics.refuse(
                        config, request, blind, 'no_cloud', remember=False,
                        extra={'collision_cloud': self._clouds.words(config)})
                    continue
                goals.append((config, request, position, orientation))
        except Exception:  # noqa: B902 - the boundary: a bug answers ERROR, the node serves on
            reason = self._diagnostics.report_failure('taking a goal')
            for request in taken:
                request.forget()  # none is queued: a resend of any is solved
            for message in messages:
                self._diagnostics.refuse(config, Request.unremembered(message, clock),
                                         f'internal error: {reason}', 'internal_error')
            return
        self._queue.extend(goals)
        # Past QUEUE_DEPTH goals waiting, the oldest go, as the middleware's keep-last
        # queue would drop them: memory stays bounded and the newest goals are served.
        while len(self._queue) > QUEUE_DEPTH:
            self._queue.popleft()[1].forget()
            self._diagnostics.report.dropped()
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
            reason = self._diagnostics.report_failure('solving a goal')
            for request, _, _ in goals:
                self._diagnostics.refuse(config, request, f'internal error: {reason}',
                                         'internal_error', remember=False)
            return []

    def _solve(self, config, goals, start_within=None):
        """
        Solve goals and publish their answers; return the goals left for later.

        :param start_within: see ``Solver.solve_batch``: goals not begun within this many
            seconds are not solved now but returned, in order
        """
        pose = goals[0][2] is not None
        seed, seed_words = self._robot.seed(config)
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
        for (request, position, _), result in zip(goals, results):
            self._answer(config, request, position, pose, result, solve_time_ms, len(goals),
                         seed_words)
            if result.converged:
                self._robot.previous_solution = result.positions
        if goals and self._marker_publisher.get_subscription_count() > 0:
            request, position, _ = goals[-1]
            self._marker_publisher.publish(self._markers(config, results[-1].positions,
                                                         position, request.stamp))
        return later

    def _markers(self, config, positions, goal_position, stamp):
        """Return the answer, the goal, the obstacles and (if asked) the robot's spheres."""
        array = markers(config.chain, positions, goal_position, stamp)
        frame = config.chain.base_frame
        array.markers += obstacle_markers(config.solver.world, frame, stamp)
        if config.values['publish_collision_spheres'] and config.collision is not None:
            array.markers += sphere_markers(config.solver.placed_spheres(positions), frame,
                                            stamp)
        return array

    def show_world(self, config):
        """Publish the obstacles (and spheres at the last answer) on markers."""
        stamp = self._node.get_clock().now().to_msg()
        positions = self._robot.previous_solution
        if positions is None or len(positions) != config.chain.dof:
            positions = config.initial_positions
        from ik_node.core import forward_kinematics
        here = forward_kinematics(config.chain, positions)[:config.chain.goal_size, 3]
        self._marker_publisher.publish(self._markers(config, positions, here, stamp))

    def _answer(self, config, request, position, pose, result, solve_time_ms, batch_size,
                seed_words):
        self._diagnostics.report.answered(result.converged, solve_time_ms)
        # An unconverged answer is published only when it is known free: never a
        # configuration in collision.
        published = result.converged or (config.publish_unconverged and result.free)
        messages = []
        if published:
            messages.append((self._solution_publisher,
                             joint_state_bytes(config.chain, result.positions,
                                               request.stamp)))
        if result.converged:
            level, words = 'ok', f'converged in {result.iterations} iterations'
        else:
            level = 'warn'
            words = (f'{result.message}; closest position error {result.position_error:.3g} m'
                     + (f', orientation error {result.orientation_error:.3g} rad'
                        if pose else ''))
            self._node.get_logger().warn(f'goal {position.tolist()} not met: {words}',
                                         throttle_duration_sec=1.0)
        self._diagnostics.answer(request, level, words, {
            'converged': result.converged, 'reason': result.reason,
            'solution_published': published,
            'iterations': result.iterations, 'restarts': result.restarts,
            'position_error': result.position_error,
            'orientation_error': result.orientation_error,
            'method': config.settings.method, 'prefer': result.preference,
            result.preference_measure: result.preference_value, 'solve_time_ms': solve_time_ms,
            'batch_size': batch_size, 'chain_source': config.source, 'seed': seed_words,
            'collision_check': config.collision_check,
            'collision_cloud': self._clouds.words(config),
            **({'collision_pair': ' / '.join(result.contact)} if result.contact else {})},
            messages)
