"""
Point clouds over DDS: what a camera in another process gets to the node, and what then.

Scenes: the UR5 on its table and the Panda before its shelf (``msg_examples``), the
obstacles known to the node only as clouds of their box faces (20,000 to 1,000,000
points, 16 bytes each as a depth camera's x, y, z and padding). A camera process sends
ten clouds at 5 Hz, best effort and reliable; the node's /diagnostics counts what DDS
delivered and lost. The node runs with Fast DDS as installed and with the package's
large-data profile (``dds/large_data.xml``) on both sides. Then goals near the
obstacles, free of the boxes by pinocchio + coal, go to the node: answered share, and
answers in collision with the boxes by that same exact check.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from bench.chains import BenchChain, path_only_urdf
from bench.cloud_bench import box_surface
from bench.collision_bench import _COMPARTMENT, _goals, _judge, ExactCheck, EXAMPLES, ROOT
from ik_node.params import build_config, read_parameter_file
import numpy as np
import yaml

SCENES = (('UR5 on a table', 'ur5_table.yaml'), ('Panda before a shelf', 'panda_shelf.yaml'))
SIZES = (20_000, 100_000, 300_000, 1_000_000)
CLOUDS = 10
PROFILE = ROOT / 'dds' / 'large_data.xml'

_CAMERA = """
import sys, time
import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
points = np.load(sys.argv[1])
count, reliability, first = int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
rclpy.init()
node = rclpy.create_node('camera')
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                 else ReliabilityPolicy.BEST_EFFORT)
publisher = node.create_publisher(PointCloud2, 'collision_cloud', qos)
record = np.zeros((len(points), 4), dtype=np.float32)
record[:, :3] = points
message = PointCloud2(height=1, width=len(points), point_step=16, row_step=16 * len(points))
message.header.frame_id = sys.argv[5]
message.fields = [PointField(name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate('xyz')]
message.data = record.tobytes()
deadline = time.monotonic() + 30.0
while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.5)
for index in range(count):
    message.header.stamp.sec = first + index
    publisher.publish(message)
    time.sleep(0.2)
time.sleep(1.0)
"""


def _surface(obstacles, size):
    """Return about ``size`` points on the boxes' faces, evenly spaced."""
    area = sum(2.0 * (a * b + b * c + a * c) for a, b, c in
               (np.asarray(item.size, dtype=float) for item in obstacles))
    spacing = np.sqrt(area / size)
    points = np.vstack([box_surface(item, spacing) for item in obstacles])
    return points, spacing


class _Node:
    """The node in a process of its own, its /diagnostics and a client."""

    def __init__(self, ros_node, file, profile, folder):
        from ik_node.client import IKClient
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from ik_node.conversions import status_values
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        if profile:
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(PROFILE)
        self.env = env
        # The scene without its boxes: the node knows them only as the camera's clouds.
        values = {key: value for key, value in read_parameter_file(EXAMPLES / file).items()
                  if key != 'collision_objects_file'}
        params = Path(folder) / 'scene.yaml'
        params.write_text(yaml.safe_dump({'ik_node': {'ros__parameters': {
            **values, 'prefer': 'first'}}}))
        self.process = subprocess.Popen(
            [str(Path(sys.executable).with_name('ik_node')), '--ros-args', '--params-file',
             str(params)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self._ros_node, self.reports = ros_node, []
        self._subscription = ros_node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda array: self.reports.extend(
                status_values(status) for status in array.status if status.name == '/ik_node'),
            10)
        self.client = IKClient(ros_node)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not self.client.connected():
            rclpy.spin_once(ros_node, timeout_sec=0.1)
        if not self.client.connected():
            self.stop()
            raise RuntimeError(f'ik_node did not come up on {file}')

    def counts(self, settle=2.5):
        """Return (received, lost, taken) from the newest report after ``settle`` seconds."""
        import rclpy
        deadline = time.monotonic() + settle
        self.reports.clear()
        while time.monotonic() < deadline or not self.reports:
            if time.monotonic() > deadline + 10.0:
                raise RuntimeError('no /diagnostics report from the node for 10 s')
            rclpy.spin_once(self._ros_node, timeout_sec=0.1)
        last = self.reports[-1]
        return (int(last['clouds_received_total']), int(last['clouds_lost_total']),
                int(last['clouds_taken_total']))

    def stop(self):
        self._ros_node.destroy_subscription(self._subscription)
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()


def _scene(ros_node, title, file, goal_count, log):
    values = read_parameter_file(EXAMPLES / file)
    boxed = build_config(values, base_dir=EXAMPLES)
    chain = boxed.chain
    exact = ExactCheck(boxed, ROOT / values['srdf_file'].replace('package://ik_node/', ''))
    rng = np.random.default_rng(2026)
    goals = _goals(boxed, exact, goal_count, rng,
                   _COMPARTMENT if file == 'panda_shelf.yaml' else None)
    bench_chain = BenchChain(title, chain, path_only_urdf(boxed.urdf_text, chain.base_frame,
                                                          chain.tip_frame),
                             chain.base_frame, chain.tip_frame)
    rows = []
    stamp = 100
    with tempfile.TemporaryDirectory() as folder:
        for profile in (False, True):
            node = _Node(ros_node, file, profile, folder)
            try:
                for size in SIZES:
                    points, spacing = _surface(boxed.solver.world.obstacles, size)
                    path = Path(folder) / f'{size}.npy'
                    np.save(path, points.astype(np.float32))
                    delivered = {}
                    for reliability in ('best_effort', 'reliable'):
                        before = node.counts(0.0)
                        subprocess.run([sys.executable, '-c', _CAMERA, str(path), str(CLOUDS),
                                        reliability, str(stamp), chain.base_frame],
                                       env=node.env, timeout=120, stderr=subprocess.DEVNULL)
                        stamp += CLOUDS
                        after = node.counts()
                        delivered[reliability] = (after[0] - before[0], after[1] - before[1])
                    answered = colliding = None
                    if profile:
                        answers = [node.client.solve(goals.positions[index],
                                                     goals.quaternions[index], timeout=10.0)
                                   for index in range(goal_count)]
                        positions = [np.array(answer.solution.position) if answer.converged
                                     else None for answer in answers]
                        met, collide = _judge(bench_chain, goals, exact, positions)
                        answered, colliding = met.mean(), collide.mean()
                    log(f'{title}, {size} points, profile {profile}: {delivered}')
                    rows.append((profile, len(points), spacing, delivered, answered, colliding))
            finally:
                node.stop()
    lines = [f'### {title}', '',
             f'{CLOUDS} clouds per row and reliability, at 5 Hz from another process; '
             f'{goal_count} goals free of the boxes by pinocchio + coal'
             + (', the hand inside the shelf' if file == 'panda_shelf.yaml' else '')
             + ', sent to the node after the clouds (the last one in force).', '',
             '| DDS profile | points (spacing) | MB | best effort: delivered / lost | '
             'reliable: delivered / lost | goals answered | answers in collision |',
             '| --- | ---: | ---: | ---: | ---: | ---: | ---: |']
    for profile, count, spacing, delivered, answered, colliding in rows:
        lines.append(
            f'| {"large_data.xml" if profile else "as installed"} | {count:,} '
            f'({spacing * 100:.1f} cm) | {count * 16 / 1e6:.1f} | '
            f'{delivered["best_effort"][0]} of {CLOUDS} / {delivered["best_effort"][1]} | '
            f'{delivered["reliable"][0]} of {CLOUDS} / {delivered["reliable"][1]} | '
            + ('- | - |' if answered is None else
               f'{100 * answered:.1f} % | {100 * colliding:.1f} % |'))
    return '\n'.join(lines)


def run(goal_count=100, log=print):
    """Run the benchmark; return its Markdown section."""
    import rclpy
    rclpy.init()
    ros_node = rclpy.create_node(f'cloud_dds_bench_{os.getpid()}')
    try:
        return '\n\n'.join(_scene(ros_node, title, file, goal_count, log)
                           for title, file in SCENES)
    finally:
        ros_node.destroy_node()
        rclpy.try_shutdown()
