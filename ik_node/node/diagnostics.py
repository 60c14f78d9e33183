"""
The node's voice: the status of every answer, /diagnostics once a second, failure logs.

Every goal and path, good or bad, is answered on ``status`` with its stamp (how a
requester matches an answer to its request); ``Report`` keeps the counts and times that
the /diagnostics report says.
"""

import threading
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ik_node.conversions import diagnostic_status
from ik_node.core.limits import shorten_text
from ik_node.node.topics import DIAGNOSTICS_PERIOD, topic_qos
import numpy as np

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
        self._chain_refusal = None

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

    def chain_refused(self, reason):
        """Remember the last refused chain change (None: the last change was taken)."""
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

    def publish_status(self, level, words, stamp, values):
        """Publish one answer's status."""
        self._status_publisher.publish(diagnostic_status(self.name, level, words, stamp, values))

    def refuse(self, config, stamp, words, reason, path=False):
        """Answer a goal or path that is not solved: an ERROR status, nothing published."""
        self.report.refused()
        self._node.get_logger().warn(f'{"path" if path else "goal"} refused: {words}',
                                     throttle_duration_sec=1.0)
        values = {'kind': 'path', 'fraction': 0.0, 'points': 0} if path else {}
        self.publish_status('error', words, stamp, {
            **values, 'converged': False, 'reason': reason, 'solution_published': False,
            'iterations': 0, 'restarts': 0,
            'position_error': float('nan'), 'orientation_error': float('nan'),
            'method': config.settings.method, 'prefer': config.settings.prefer,
            'solve_time_ms': 0.0, 'collision_check': config.collision_check})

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
