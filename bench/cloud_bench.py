"""
Point-cloud obstacles, judged by an exact check against the boxes the clouds are sampled from.

Scenes: the UR5 on its table and the Panda before its shelf (``msg_examples``), each
obstacle box's faces sampled every centimetre as a cloud, the boxes themselves left
out. Goals are tool poses of random configurations that pinocchio + coal find free of
the boxes (``collision_bench``); each answer is judged by our FK and limits and by that
exact check. Then the cost of a query, the build per cloud size, and the node's goal
latency while a camera streams 300,000-point clouds at 30 Hz.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from bench.chains import BenchChain, path_only_urdf
from bench.collision_bench import _COMPARTMENT, _goals, _judge, _row, ExactCheck, EXAMPLES, ROOT
from ik_node.core.cloud import Cloud
from ik_node.core.kernel import clouds
from ik_node.core.warm import warm_up
from ik_node.params import build_config, read_parameter_file
from numba import njit
import numpy as np

SCENES = (('UR5 on a table', 'ur5_table.yaml'), ('Panda before a shelf', 'panda_shelf.yaml'))
SPACING = 0.01
BUILD_SIZES = (10_000, 100_000, 300_000, 1_000_000)
STREAM_POINTS = 300_000
STREAM_RATE = 30.0
CAPPED_RATE = 10.0


def box_surface(obstacle, spacing=SPACING):
    """Return points on every face of a box obstacle, ``spacing`` apart, in the base frame."""
    half = 0.5 * np.asarray(obstacle.size, dtype=float)
    points = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        ticks = [np.arange(-half[k], half[k] + 1e-9, spacing) for k in others]
        u, v = np.meshgrid(*ticks)
        for side in (-1.0, 1.0):
            face = np.zeros((u.size, 3))
            face[:, others[0]], face[:, others[1]] = u.ravel(), v.ravel()
            face[:, axis] = side * half[axis]
            points.append(face)
    local = np.vstack(points)
    return local @ obstacle.pose[:3, :3].T + obstacle.pose[:3, 3]


@njit(cache=False, nogil=True)
def _queries(centres, starts, header, points, radius):
    hits = 0
    for row in range(points.shape[0]):
        hits += clouds.cloud_touches(centres, starts, header, points, row, radius)
    return hits


def _scenes(count, log):
    sections = []
    for title, file in SCENES:
        values = {**read_parameter_file(EXAMPLES / file), 'prefer': 'first'}
        boxed = build_config(values, base_dir=EXAMPLES)
        obstacles = boxed.solver.world.obstacles
        points = np.vstack([box_surface(item) for item in obstacles])
        plain = boxed.with_world({})
        cloud = Cloud.build(points, plain.solver)
        clouded = plain.with_cloud(cloud)
        srdf = ROOT / values['srdf_file'].replace('package://ik_node/', '')
        exact = ExactCheck(boxed, srdf)
        rng = np.random.default_rng(2025)
        goals = _goals(boxed, exact, count, rng,
                       _COMPARTMENT if file == 'panda_shelf.yaml' else None)
        chain = boxed.chain
        bench_chain = BenchChain(title, chain, path_only_urdf(boxed.urdf_text, chain.base_frame,
                                                              chain.tip_frame),
                                 chain.base_frame, chain.tip_frame)
        seeds = goals.seeds['random']
        log(f'{title}: {count} goals, a cloud of {len(points)} points')
        lines = [f'### {title}', '',
                 f'{count} goals (free of the boxes by pinocchio + coal'
                 + (', the hand inside the shelf' if file == 'panda_shelf.yaml' else '')
                 + f'); the cloud: {len(points)} points on the faces of '
                 f'{len(obstacles)} boxes, {cloud.describe()}, built in '
                 f'{cloud.build_seconds * 1e3:.1f} ms.', '',
                 '| obstacles as | answers the exact check finds in collision | goals answered '
                 'collision-free | mean [us] | p95 [us] |', '| --- | ---: | ---: | ---: | ---: |']
        for name, config in (('boxes (exact narrow phase)', boxed), ('the cloud only', clouded)):
            solver = config.solver
            solver.solve(goals.positions[0], goals.quaternions[0], seeds[0])  # untimed
            answers, times = [], []
            for index in range(count):
                start = time.perf_counter()
                result = solver.solve(goals.positions[index], goals.quaternions[index],
                                      seeds[index])
                times.append(time.perf_counter() - start)
                answers.append(result.positions if result.converged else None)
            met, colliding = _judge(bench_chain, goals, exact, answers)
            lines.append(_row(name, met, colliding, times))
        sections.append('\n'.join(lines))
        if file == 'ur5_table.yaml':
            sections.append(_query_cost(cloud, rng))
            sections.append(_build_times(plain))
    return sections


def _query_cost(cloud, rng):
    centres, starts, header = cloud.kernel_arrays
    count = 200_000
    lines = ['### The query (UR5 table cloud)', '',
             '| spheres of radius 4 cm | ns per query | share touching |',
             '| --- | ---: | ---: |']
    low, high = header[8:11], header[11:14]
    for name, spread in (('anywhere in reach', None), ('within 5 cm of the table', 0.05)):
        if spread is None:
            points = rng.uniform(-1.0, 1.0, (count, 3))
        else:
            points = rng.uniform(low, high, (count, 3)) + rng.uniform(-spread, spread,
                                                                      (count, 3)) * [0, 0, 1]
        _queries(centres, starts, header, points[:10], 0.04)
        best = np.inf
        for _ in range(5):
            start = time.perf_counter()
            hits = _queries(centres, starts, header, points, 0.04)
            best = min(best, time.perf_counter() - start)
        lines.append(f'| {name} | {best / count * 1e9:.0f} | {100 * hits / count:.1f} % |')
    return '\n'.join(lines)


def _table_cloud(count):
    """Return a table top of ``count`` points in rows, as a camera above it orders them."""
    side = int(np.ceil(np.sqrt(count)))
    ticks = np.linspace(-1.0, 1.0, side)
    x, y = np.meshgrid(ticks, ticks)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])[:count]


def _build_times(plain):
    lines = ['### Building a cloud (UR5, 1 cm voxels, the robot filtered out)', '',
             '| points | build [ms], best of 5 | points kept |', '| --- | ---: | ---: |']
    standing = plain.initial_positions
    for size in BUILD_SIZES:
        points = _table_cloud(size)
        Cloud.build(points[:10], plain.solver, standing)
        best, cloud = np.inf, None
        for _ in range(5):
            start = time.perf_counter()
            cloud = Cloud.build(points, plain.solver, standing)
            best = min(best, time.perf_counter() - start)
        lines.append(f'| {size:,} | {best * 1e3:.1f} | {len(cloud.points):,} |')
    return '\n'.join(lines)


_STREAMER = """
import sys, time
import numpy as np
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2, PointField
rclpy.init()
node = rclpy.create_node('cloud_streamer')
publisher = node.create_publisher(PointCloud2, sys.argv[3], qos_profile_sensor_data)
count, rate = int(sys.argv[1]), float(sys.argv[2])
side = int(np.ceil(np.sqrt(count)))
x, y = np.meshgrid(np.linspace(-1.0, 1.0, side), np.linspace(-1.0, 1.0, side))
record = np.zeros((side * side, 4), dtype=np.float32)
record[:, 0], record[:, 1] = x.ravel(), y.ravel()
message = PointCloud2(height=1, width=count, point_step=16, row_step=16 * count)
message.header.frame_id = 'base_link'
message.fields = [PointField(name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate('xyz')]
message.data = record[:count].tobytes()
period, sent = 1.0 / rate, 0
start = time.monotonic()
while rclpy.ok():
    message.header.stamp = node.get_clock().now().to_msg()
    publisher.publish(message)
    sent += 1
    time.sleep(max(0.0, start + sent * period - time.monotonic()))
"""


# A process that takes the stream and drops each cloud: what the transport of the clouds
# alone costs the machine, the node's own work on them aside.
_SINK = """
import sys
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
rclpy.init()
node = rclpy.create_node('cloud_sink')
node.create_subscription(PointCloud2, sys.argv[1], lambda message: None,
                         qos_profile_sensor_data, raw=True)
rclpy.spin(node)
"""


def _latencies(client, goals):
    from ik_node.client import IKRequestTimeout
    times = []
    for position, quaternion in goals:
        start = time.perf_counter()
        try:
            client.solve(position, quaternion, timeout=5.0)
        except IKRequestTimeout:
            continue
        times.append(time.perf_counter() - start)
    return np.array(times) * 1e3


def _set_parameter(node, name, value):
    """Set one parameter of the running ik_node, as ros2 param set does."""
    import rclpy
    from rclpy.parameter import Parameter
    from rcl_interfaces.srv import SetParameters
    client = node.create_client(SetParameters, '/ik_node/set_parameters')
    try:
        client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=float(value)).to_parameter_msg()]))
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    finally:
        node.destroy_client(client)


def _stream(rounds=2, goals_per_round=200):
    """Return the node's goal latency with and without a 30 Hz stream of big clouds."""
    import rclpy
    from ik_node.client import IKClient
    # Every process of the stream takes the large-data DDS profile, as docs/clouds.md
    # tells a robot to: without it, few 4.8 MB clouds arrive at all.
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(ROOT / 'dds' / 'large_data.xml')
    rclpy.init()
    node = rclpy.create_node(f'cloud_bench_{os.getpid()}')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    ik = subprocess.Popen([str(Path(sys.executable).with_name('ik_node')), '--ros-args',
                           '--params-file', str(EXAMPLES / 'ur5.yaml')], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rng = np.random.default_rng(4)
    config = build_config(read_parameter_file(EXAMPLES / 'ur5.yaml'), base_dir=EXAMPLES)
    table = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    from ik_node.core import forward_kinematics, matrix_to_quaternion
    goals = []
    while len(goals) < goals_per_round:
        q = config.chain.random_configurations(rng, 1)[0]
        if table.solver.exactly_free(q):
            tool = forward_kinematics(config.chain, q)
            goals.append((tool[:3, 3], matrix_to_quaternion(tool[:3, :3])))
    streamed = f'{STREAM_RATE:g} Hz of {STREAM_POINTS:,}-point clouds'
    # The same cloud sent once and kept: the table in force, no stream. Against it the
    # stream's own cost; against no cloud at all, also the cost of avoiding the table.
    once = f'the same {STREAM_POINTS:,}-point cloud, sent once'
    # The same stream on a topic no one takes: what the camera alone costs the machine.
    elsewhere = f'{streamed} on another topic (the camera process alone)'
    sunk = f'{streamed} on another topic, taken by a process that drops them'
    capped = f'{streamed}, collision_cloud_max_rate {CAPPED_RATE:g} Hz'
    results = {'without a cloud': [], once: [], elsewhere: [], sunk: [], streamed: [],
               capped: []}
    # (row, topic, collision_cloud_max_rate, a sink process, the stream stops before goals)
    modes = (('without a cloud', None, 0.0, False, False),
             (once, 'collision_cloud', 0.0, False, True),
             (elsewhere, 'camera/points', 0.0, False, False),
             (sunk, 'camera/points', 0.0, True, False),
             (streamed, 'collision_cloud', 0.0, False, False),
             (capped, 'collision_cloud', CAPPED_RATE, False, False))
    try:
        client = IKClient(node)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not client.connected():
            rclpy.spin_once(node, timeout_sec=0.1)
        _latencies(client, goals[:20])
        for _ in range(rounds):
            for key, topic, rate, sink, stops in modes:
                # The cloud of the mode before goes: collision_cloud_timeout drops it.
                _set_parameter(node, 'collision_cloud_timeout', 0.05)
                time.sleep(0.5)
                _set_parameter(node, 'collision_cloud_timeout', 0.0)
                _set_parameter(node, 'collision_cloud_max_rate', rate)
                if topic is None:
                    results[key].append(_latencies(client, goals))
                    continue
                processes = [subprocess.Popen([sys.executable, '-c', _SINK, topic], env=env,
                                              stderr=subprocess.DEVNULL)] if sink else []
                processes.append(subprocess.Popen([sys.executable, '-c', _STREAMER,
                                                   str(STREAM_POINTS), str(STREAM_RATE),
                                                   topic], env=env, stderr=subprocess.DEVNULL))
                try:
                    time.sleep(3.0)
                    if stops:
                        _stop(processes)
                        time.sleep(1.0)
                    results[key].append(_latencies(client, goals))
                finally:
                    _stop(processes)
                time.sleep(1.0)
    finally:
        ik.send_signal(signal.SIGINT)
        try:
            ik.wait(timeout=10)
        except subprocess.TimeoutExpired:
            ik.kill()
        node.destroy_node()
        rclpy.try_shutdown()
    lines = ['### The node while a camera streams (UR5, goal by goal over DDS)', '',
             f'{goals_per_round} goals a round (free of the table the clouds show), '
             f'{rounds} rounds of each, alternated; latency from request to answer at the '
             'client. The clouds are the table top (2 m x 2 m at z = 0).', '',
             '| clouds | p50 [ms] | p95 [ms] | answered |', '| --- | ---: | ---: | ---: |']
    for name, runs in results.items():
        times = np.concatenate(runs)
        p50 = np.percentile(times, 50)
        lines.append(f'| {name} | {p50:.2f} | {np.percentile(times, 95):.2f} | '
                     f'{len(times)} of {goals_per_round * rounds} |')
    medians = {name: np.percentile(np.concatenate(runs), 50) for name, runs in results.items()}
    lines.append('')
    lines.append(f'Median latency with the stream / without a cloud: '
                 f'{medians[streamed] / medians["without a cloud"]:.2f}x; with the stream / '
                 "the same cloud sent once (the stream's own cost): "
                 f'{medians[streamed] / medians[once]:.2f}x; with the same stream on a topic '
                 f'the node does not take: '
                 f'{medians[elsewhere] / medians["without a cloud"]:.2f}x, and taken there by '
                 f'another process: {medians[sunk] / medians["without a cloud"]:.2f}x.')
    return '\n'.join(lines)


def _stop(processes):
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            process.wait(timeout=10)


def run(count=300, log=print):
    """Run the cloud benchmark; return its Markdown section."""
    warm_up()
    sections = _scenes(count, log)
    log('the node under a 30 Hz stream')
    sections.append(_stream())
    return '\n\n'.join(sections)
