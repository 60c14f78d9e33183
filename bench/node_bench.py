"""
Node benchmark: goal-to-solution latency and answered share at rising offered rates.

ik_node (planar 3-link, and the Panda on pose goals) is measured beside the echo node
of ``bench.echo_node`` in the same run, with the same client, topics and QoS, in
alternating rounds (echo, ik_node, echo, ik_node), so that a machine busier in one part
of the run shows in both. Goals follow a smooth path, as a stream from a teleoperation
or planning front end would. What ik_node drops under overload is read from its own
/diagnostics (``goals_dropped``, each second).
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.client import IKClient, IKRequestTimeout
from ik_node.conversions import stamp_key, status_values, time_from_nanoseconds
from ik_node.node import topic_qos
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / 'msg_examples'
RATES = (500, 1000, 2000, 4000)
DRAIN_SECONDS = 1.5


def _planar_goals(count):
    angle = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [('point', (1.5 + 0.5 * np.cos(a), 0.5 + 0.5 * np.sin(a), 0.0)) for a in angle]


def _panda_goals(count):
    angle = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [('pose', (0.45 + 0.1 * np.cos(a), 0.1 * np.sin(a), 0.45), (1.0, 0.0, 0.0, 0.0))
            for a in angle]


ECHO, PLANAR, ECHO_POSE, PANDA = ('echo (no IK)', 'ik_node planar 3-link',
                                  'echo (no IK), pose goals', 'ik_node Panda')
TARGETS = {
    ECHO: ([sys.executable, '-m', 'bench.echo_node'], _planar_goals),
    PLANAR: (['ik_node'], _planar_goals),
    ECHO_POSE: ([sys.executable, '-m', 'bench.echo_node'], _panda_goals),
    PANDA: (['ik_node', '--ros-args', '--params-file', str(EXAMPLES / 'panda.yaml')],
            _panda_goals),
}
# Each node is measured twice, in this order; its rows are the mean of its two rounds.
ROUNDS = (ECHO, PLANAR, ECHO_POSE, PANDA) * 2
#: Issue 43's target: ik_node, on its default chain and on the Panda, answers the share the
#: echo node answers at 1000 and 2000 goals/s.
SHARE_TARGET = 1.0


class _Client:
    def __init__(self, node):
        self.node = node
        self.point = node.create_publisher(PointStamped, 'goal', topic_qos())
        self.pose = node.create_publisher(PoseStamped, 'goal_pose', topic_qos())
        self.received = {}
        self.dropped = 0
        node.create_subscription(JointState, 'solution', self._on_solution, topic_qos())
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.next_stamp = time.time_ns()

    def _on_solution(self, message):
        self.received.setdefault(stamp_key(message.header.stamp), time.perf_counter())

    def _on_diagnostics(self, message):
        for status in message.status:
            self.dropped += int(status_values(status).get('goals_dropped', 0))

    def send(self, goal):
        self.next_stamp += 1
        stamp = time_from_nanoseconds(self.next_stamp)
        if goal[0] == 'point':
            message = PointStamped()
            message.point.x, message.point.y, message.point.z = goal[1]
            publisher = self.point
        else:
            message = PoseStamped()
            p, q = message.pose.position, message.pose.orientation
            p.x, p.y, p.z = goal[1]
            q.x, q.y, q.z, q.w = goal[2]
            publisher = self.pose
        message.header.stamp = stamp
        publisher.publish(message)
        return stamp_key(stamp)

    def spin(self, seconds):
        deadline = time.perf_counter() + seconds
        while time.perf_counter() < deadline:
            remaining = deadline - time.perf_counter()
            self.executor.spin_once(timeout_sec=max(0.0, min(0.01, remaining)))


def _offer(client, goals, rate, seconds):
    """Publish goals at ``rate`` per second for ``seconds``; return sent keys and times."""
    sent = {}
    count = int(rate * seconds)
    start = time.perf_counter()
    for index in range(count):
        due = start + index / rate
        while time.perf_counter() < due:
            client.executor.spin_once(timeout_sec=0.0)
        sent[client.send(goals[index % len(goals)])] = time.perf_counter()
    client.spin(DRAIN_SECONDS)
    return sent


def _measure(name, command, make_goals, seconds):
    # A client node of its own each time: subscriptions left from earlier rounds would
    # take every answer too, and make each round's client slower than the one before.
    node = rclpy.create_node(f'ik_node_bench_{os.getpid()}_{time.monotonic_ns()}')
    env = dict(os.environ, PYTHONPATH=str(HERE.parent))
    if command[0] == 'ik_node':
        command = [str(Path(sys.executable).with_name('ik_node'))] + command[1:]
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    try:
        probe = IKClient(node)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                probe.solve([1.0, 0.5, 0.0] if make_goals is _planar_goals else
                            [0.45, 0.0, 0.45], None if make_goals is _planar_goals else
                            [1.0, 0.0, 0.0, 0.0], timeout=1.0)
                break
            except IKRequestTimeout:
                continue
        client = _Client(node)
        client.spin(1.0)
        goals = make_goals(400)
        rows = []
        for rate in RATES:
            client.received.clear()
            client.dropped = 0
            sent = _offer(client, goals, rate, seconds)
            client.spin(1.1)  # the last /diagnostics of the round
            latencies = np.array([client.received[key] - t for key, t in sent.items()
                                  if key in client.received]) * 1e3
            share = len(latencies) / len(sent)
            p50, p99 = (np.percentile(latencies, 50), np.percentile(latencies, 99)) \
                if len(latencies) else (float('nan'), float('nan'))
            rows.append((name, rate, len(sent), share, p50, p99, client.dropped))
            print(f'  {name} at {rate}/s: {100 * share:.1f} % answered, p50 {p50:.2f} ms, '
                  f'p99 {p99:.2f} ms, {client.dropped} dropped', flush=True)
        client.executor.remove_node(node)
        return rows
    finally:
        node.destroy_node()
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


def run(seconds=2.0):
    """Run the node benchmark; return its Markdown section."""
    rclpy.init()
    rounds = {name: [] for name in TARGETS}
    try:
        for name in ROUNDS:
            print(f'{name}:', flush=True)
            command, make_goals = TARGETS[name]
            rounds[name].append(_measure(name, command, make_goals, seconds))
    finally:
        rclpy.try_shutdown()
    # Per node and rate: the sum of what was sent and answered, latencies as the mean of
    # the rounds' percentiles, drops as the sum.
    table = {}
    for name, measured in rounds.items():
        for rows in zip(*measured):
            rate = rows[0][1]
            sent = sum(row[2] for row in rows)
            answered = sum(row[2] * row[3] for row in rows)
            table[name, rate] = (sent, answered / sent, np.mean([row[4] for row in rows]),
                                 np.mean([row[5] for row in rows]),
                                 sum(row[6] for row in rows))
    lines = [f'Goals offered for {seconds:g} s at each rate by one Python client on loopback '
             f'(reliable, keep last 100), answers awaited {DRAIN_SECONDS:g} s more; each node '
             f'measured in {len(ROUNDS) // len(TARGETS)} rounds alternating with the others '
             '(the rows add them up). Latency: publishing a goal to receiving its `solution`, '
             'over answered goals. Dropped: the oldest goals dropped from the full queue, as '
             "ik_node's /diagnostics counts them (`goals_dropped`, each second).", '',
             '| node | offered [goals/s] | sent | answered | p50 [ms] | p99 [ms] | dropped |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: |']
    for name in TARGETS:
        for rate in RATES:
            sent, share, p50, p99, dropped = table[name, rate]
            dropped = '-' if name in (ECHO, ECHO_POSE) else dropped
            lines.append(f'| {name} | {rate} | {sent} | {100 * share:.1f} % | {p50:.2f} | '
                         f'{p99:.2f} | {dropped} |')
    lines.append('')
    for node_name, echo_name in ((PANDA, ECHO_POSE), (PLANAR, ECHO)):
        ratios = [table[node_name, rate][1] / max(table[echo_name, rate][1], 1e-9)
                  for rate in (1000, 2000)]
        verdict = 'MET' if all(ratio >= SHARE_TARGET for ratio in ratios) else 'NOT MET'
        lines.append(f'- {node_name}: answered share against the echo node at 1000 and 2000 '
                     f'goals/s: {ratios[0]:.3f}x and {ratios[1]:.3f}x (target >= '
                     f'{SHARE_TARGET}x: {verdict})')
    return '\n'.join(lines)
