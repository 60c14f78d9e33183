"""
The node's voice: the status of every answer, /diagnostics once a second, failure logs.

Every goal and path, good or bad, is answered on ``status`` with its stamp (how a
requester matches an answer to its request), and the answer is remembered for a resend
of the same request (``answers``); ``Report`` keeps the counts and times that the
/diagnostics report says.
"""

import threading
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ik_node.conversions import diagnostic_status, status_bytes
from ik_node.core.limits import shorten_text
from ik_node.node.topics import DIAGNOSTICS_PERIOD, topic_qos
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

__all__ = ['Diagnostics', 'Report']


class Report:
    """What /diagnostics says: counts and solve times since the last report."""

    def __init__(self):
        """Start with nothing counted."""
        self._lock = threading.Lock()
        self._times = []
        self._converged = 0
        self._refused = 0
        self._total = 0
        self._dropped = 0
        self._dropped_total = 0
        self._repeated = 0
        self._in_flight = 0
        self._chain_refusal = None
        self._clouds_taken, self._clouds_refused, self._cloud_refusal = 0, 0, None
        self._cloud_blind = None
        self._clouds_received, self._clouds_lost = 0, 0

    def answered(self, converged, solve_time_ms):
        """Count one goal or path answered."""
        with self._lock:
            self._times.append(solve_time_ms)
            self._converged += bool(converged)
            self._total += 1

    def refused(self):
        """Count one goal or path refused."""
        with self._lock:
            self._refused += 1

    def dropped(self):
        """Count one goal or path dropped from a full queue."""
        with self._lock:
            self._dropped += 1
            self._dropped_total += 1

    def repeated(self):
        """Count one resent request answered from memory."""
        with self._lock:
            self._repeated += 1

    def in_flight(self):
        """Count one resent request dropped because its first copy is still being solved."""
        with self._lock:
            self._in_flight += 1

    def cloud(self, refusal=None):
        """Count a collision_cloud taken, or refused for ``refusal`` (words)."""
        with self._lock:
            if refusal is None:
                self._clouds_taken += 1
            else:
                self._clouds_refused += 1
                self._cloud_refusal = refusal

    def cloud_watch(self, received, lost, blind):
        """
        Keep what DDS delivered of collision_cloud, and whether the node answers blind.

        :param received: clouds DDS delivered since the start
        :param lost: clouds DDS lost since the start (a best-effort cloud missing fragments)
        :param blind: words: a publisher is matched and no usable cloud arrived; or None
        """
        with self._lock:
            self._clouds_received, self._clouds_lost, self._cloud_blind = received, lost, blind

    def chain_refused(self, reason):
        """Remember the last refused chain change (None: the last change was taken)."""
        with self._lock:
            self._chain_refusal = reason

    def take(self):
        """Return (level, words, values) and start a new period."""
        with self._lock:
            times, converged, refused = self._times, self._converged, self._refused
            dropped, repeated, in_flight = self._dropped, self._repeated, self._in_flight
            self._times, self._converged, self._refused = [], 0, 0
            self._dropped, self._repeated, self._in_flight = 0, 0, 0
            total, dropped_total = self._total, self._dropped_total
            chain_refusal = self._chain_refusal
            clouds = {'clouds_received_total': self._clouds_received,
                      'clouds_lost_total': self._clouds_lost,
                      'clouds_taken_total': self._clouds_taken,
                      'clouds_refused_total': self._clouds_refused}
            if self._cloud_refusal:
                clouds['last_cloud_refusal'] = shorten_text(self._cloud_refusal, 300)
            blind = self._cloud_blind
        served = len(times)
        share = converged / served if served else 1.0
        values = {'goals_served': served, 'goals_converged_share': share,
                  'goals_refused': refused, 'goals_dropped': dropped,
                  'goals_dropped_total': dropped_total, 'goals_served_total': total,
                  'requests_repeated': repeated, 'resends_in_flight': in_flight,
                  'mean_solve_time_ms': float(np.mean(times)) if times else 0.0,
                  'p99_solve_time_ms': float(np.percentile(times, 99)) if times else 0.0,
                  **clouds}
        if chain_refusal:
            values['last_refusal'] = shorten_text(chain_refusal, 300)
            return 'error', 'last chain change refused; the previous chain serves', values
        if blind:
            values['collision_cloud'] = shorten_text(blind, 300)
            return 'warn', 'answering without collision_cloud: ' + shorten_text(blind, 200), \
                values
        if served and share < 0.5:
            return 'warn', f'{served - converged} of {served} recent goals not met', values
        return 'ok', f'{served} goals served, {converged} met', values


class Diagnostics:
    """Publish statuses and the /diagnostics report of a node; log unexpected failures."""

    def __init__(self, node, robot):
        """
        Open ``status`` and /diagnostics on ``node``.

        :param node: the rclpy node
        :param robot: the ``RobotModel`` whose configuration the report describes
        """
        self._node = node
        self._robot = robot
        self.report = robot.report
        self._reported_failures = set()
        self.name = node.get_fully_qualified_name()
        self._status_publisher = node.create_publisher(DiagnosticStatus, 'status', topic_qos())
        # /diagnostics, absolute, as robot monitors and rqt_robot_monitor read it.
        self._diagnostics_publisher = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        node.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)

    def answer(self, request, level, words, values, messages=(), remember=True):
        """
        Publish one request's answer: its messages, then its status; remember them.

        :param request: the ``answers.Request`` answered
        :param level: ``'ok'``, ``'warn'`` or ``'error'``
        :param words: the status message
        :param values: the status values (``request`` is added: new or stamp_reused)
        :param messages: (publisher, message) pairs to publish before the status; a
            message may be serialized already (bytes)
        :param remember: False for an answer a resend must not get (a dropped request)
        """
        status = status_bytes(self.name, level, words, request.stamp,
                              {**values, 'request': request.kind})
        answer = [(publisher, message if isinstance(message, bytes)
                   else serialize_message(message)) for publisher, message in messages]
        answer.append((self._status_publisher, status))
        for publisher, data in answer:
            publisher.publish(data)
        if remember:
            request.answered(answer)
        else:
            request.forget()

    def repeat(self, request, answer):
        """Publish a remembered answer again, its status saying ``request: repeat``."""
        self.report.repeated()
        *published, (status_publisher, data) = answer
        status = deserialize_message(data, DiagnosticStatus)
        for pair in status.values:
            if pair.key == 'request':
                pair.value = 'repeat'
        for publisher, message in published:
            publisher.publish(message)
        status_publisher.publish(status)

    def refuse(self, config, request, words, reason, path=False, remember=True, extra=None):
        """
        Answer a goal or path that is not solved: an ERROR status, nothing published.

        :param extra: more status values ({key: value}), or None
        """
        self.report.refused()
        self._node.get_logger().warn(f'{"path" if path else "goal"} refused: {words}',
                                     throttle_duration_sec=1.0)
        values = {'kind': 'path', 'fraction': 0.0, 'points': 0} if path else {}
        self.answer(request, 'error', words, {
            **values, 'converged': False, 'reason': reason, 'solution_published': False,
            'iterations': 0, 'restarts': 0,
            'position_error': float('nan'), 'orientation_error': float('nan'),
            'method': config.settings.method, 'prefer': config.settings.prefer,
            'solve_time_ms': 0.0, 'collision_check': config.collision_check, **(extra or {})},
            remember=remember)

    def report_failure(self, where):
        """Log an unexpected exception: with its traceback the first time it is seen."""
        text = traceback.format_exc()
        key = (where, text.strip().splitlines()[-1][:200])
        logger = self._node.get_logger()
        if key in self._reported_failures:
            logger.error(f'{where} failed again: {key[1]}', throttle_duration_sec=1.0)
        else:
            self._reported_failures.add(key)
            logger.error(f'{where} failed; the node keeps serving. {text}')
        return key[1]

    def _publish_diagnostics(self):
        config = self._robot.config
        level, words, values = self.report.take()
        status = diagnostic_status(self.name, level, words, None,
                                   {'chain': self._robot.describe(config), **values})
        status.hardware_id = config.chain.base_frame
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)
