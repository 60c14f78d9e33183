"""
Node benchmark: goal-to-solution latency and answered share at rising offered rates.

ik_node (planar 3-link, and the Panda on pose goals) is measured beside the echo node
of ``bench.echo_node`` in the same run, with the same client, topics and QoS. Goals
follow a smooth path, as a stream from a teleoperation or planning front end would.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.client import IKClient, IKRequestTimeout
from ik_node.conversions import stamp_key, time_from_nanoseconds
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


TARGETS = (
    ('echo (no IK)', [sys.executable, '-m', 'bench.echo_node'], _planar_goals),
    ('ik_node planar 3-link', ['ik_node'], _planar_goals),
    ('echo (no IK), pose goals', [sys.executable, '-m', 'bench.echo_node'], _panda_goals),
    ('ik_node Panda', ['ik_node', '--ros-args', '--params-file',
                       str(EXAMPLES / 'panda.yaml')], _panda_goals),
)


class _Client:
    def __init__(self, node):
        self.node = node
        self.point = node.create_publisher(PointStamped, 'goal', topic_qos())
        self.pose = node.create_publisher(PoseStamped, 'goal_pose', topic_qos())
        self.received = {}
        node.create_subscription(JointState, 'solution', self._on_solution, topic_qos())
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(node)
        self.next_stamp = time.time_ns()

    def _on_solution(self, message):
        self.received.setdefault(stamp_key(message.header.stamp), time.perf_counter())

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


def _measure(node, name, command, make_goals, seconds):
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
            sent = _offer(client, goals, rate, seconds)
            latencies = np.array([client.received[key] - t for key, t in sent.items()
                                  if key in client.received]) * 1e3
            share = len(latencies) / len(sent)
            p50, p99 = (np.percentile(latencies, 50), np.percentile(latencies, 99)) \
                if len(latencies) else (float('nan'), float('nan'))
            rows.append((name, rate, len(sent), share, p50, p99))
            print(f'  {name} at {rate}/s: {100 * share:.1f} % answered, p50 {p50:.2f} ms, '
                  f'p99 {p99:.2f} ms', flush=True)
        client.executor.remove_node(node)
        return rows
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


def run(seconds=2.0):
    """Run the node benchmark; return its Markdown section."""
    rclpy.init()
    node = rclpy.create_node('ik_node_bench')
    rows = []
    try:
        for name, command, make_goals in TARGETS:
            print(f'{name}:', flush=True)
            rows += _measure(node, name, command, make_goals, seconds)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    lines = [f'Goals offered for {seconds:g} s at each rate by one Python client on loopback '
             f'(reliable, keep last 100), answers awaited {DRAIN_SECONDS:g} s more. Latency: '
             'publishing a goal to receiving its `solution`, over answered goals.', '',
             '| node | offered [goals/s] | sent | answered | p50 [ms] | p99 [ms] |',
             '| --- | ---: | ---: | ---: | ---: | ---: |']
    lines += [f'| {name} | {rate} | {sent} | {100 * share:.1f} % | {p50:.2f} | {p99:.2f} |'
              for name, rate, sent, share, p50, p99 in rows]
    return '\n'.join(lines)
