"""Point clouds in the node as a camera feeds them: PointCloud2 over real DDS."""

from conftest import EXAMPLES, set_parameters, spin_until
from diagnostic_msgs.msg import DiagnosticArray
from ik_node.conversions import status_values
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.params import build_config, read_parameter_file
import numpy as np
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray

_BELOW_THE_TABLE = ([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0])


def _table_top(spacing=0.01):
    ticks = np.arange(-1.0, 1.0, spacing) + 0.5 * spacing
    x, y = np.meshgrid(ticks, ticks)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def _cloud(points, stamp=(0, 0), frame='base_link', fields='xyz'):
    """Return a PointCloud2 of float32 x, y, z (and 4 bytes of padding) per point."""
    message = PointCloud2()
    message.header.frame_id = frame
    message.header.stamp.sec, message.header.stamp.nanosec = stamp
    message.height, message.width = 1, len(points)
    message.fields = [PointField(name=name, offset=4 * index, datatype=PointField.FLOAT32,
                                 count=1) for index, name in enumerate(fields)]
    message.point_step, message.row_step = 16, 16 * len(points)
    record = np.zeros((len(points), 4), dtype=np.float32)
    record[:, :3] = points
    message.data = record.tobytes()
    return message


def _publisher(ros_node, reliability):
    return ros_node.create_publisher(PointCloud2, 'collision_cloud',
                                     QoSProfile(depth=1, reliability=reliability))


def _free_goals(count, rng):
    """Goals the UR5 meets with answers free of its table by the exact check, and the truth."""
    truth = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'),
                         base_dir=EXAMPLES).solver
    goals = []
    while len(goals) < count:
        q = truth.chain.random_configurations(rng, 1)[0]
        if truth.exactly_free(q):
            tool = forward_kinematics(truth.chain, q)
            goals.append((tool[:3, 3], matrix_to_quaternion(tool[:3, :3])))
    return goals, truth


def _cloud_in_force(client, stamp_words):
    answer = client.solve(*_BELOW_THE_TABLE, timeout=5.0)
    return answer.values.get('collision_cloud', '').startswith(stamp_words)


def test_a_table_seen_only_as_a_best_effort_cloud_is_avoided(start_node, ros_node, rng):
    process, client = start_node('--params-file', str(EXAMPLES / 'ur5.yaml'))
    publisher = _publisher(ros_node, ReliabilityPolicy.BEST_EFFORT)
    message = _cloud(_table_top(), stamp=(7, 0))
    timer = ros_node.create_timer(0.2, lambda: publisher.publish(message))  # 5 Hz
    try:
        assert spin_until(ros_node, lambda: _cloud_in_force(client, 'stamp 7.000'), 30.0)
        below = client.solve(*_BELOW_THE_TABLE, timeout=10.0)
        assert below.values['reason'] == 'collision', below.values
        assert 'collision_cloud' in below.values['collision_pair']
        assert below.values['collision_check'] == 'self+world'
        goals, truth = _free_goals(100, rng)
        answers = [client.solve(*goal, timeout=10.0) for goal in goals]
        answered = [answer for answer in answers if answer.converged]
        assert len(answered) >= 99, [answer.values for answer in answers if not answer.converged]
        for answer in answered:
            assert answer.values['collision_cloud'].startswith('stamp 7.000, ')
            assert truth.exactly_free(np.array(answer.solution.position)), answer.values
        assert process.alive()
    finally:
        ros_node.destroy_timer(timer)
        ros_node.destroy_publisher(publisher)


def test_bad_clouds_are_refused_the_last_good_stays_and_an_old_one_expires(
        start_node, ros_node):
    process, client = start_node('--params-file', str(EXAMPLES / 'ur5.yaml'),
                                 '-p', 'publish_collision_cloud:=true')
    markers, refusals = [], []

    def on_markers(array):
        markers.extend(marker for marker in array.markers if marker.ns == 'collision_cloud')

    def on_diagnostics(array):
        refusals.extend(status_values(status).get('last_cloud_refusal', '')
                        for status in array.status if status.name == '/ik_node')
    subscriptions = [ros_node.create_subscription(MarkerArray, 'markers', on_markers, 10),
                     ros_node.create_subscription(DiagnosticArray, '/diagnostics',
                                                  on_diagnostics, 10)]
    publisher = _publisher(ros_node, ReliabilityPolicy.RELIABLE)  # a reliable one matches too
    try:
        good = _cloud(_table_top(), stamp=(3, 0))

        def taken():  # published until taken: a first message may precede discovery
            publisher.publish(good)
            return spin_until(ros_node, lambda: _cloud_in_force(client, 'stamp 3.000'), 1.0)
        assert spin_until(ros_node, taken, 30.0)
        assert spin_until(ros_node, lambda: markers, 10.0)
        words = client.solve(*_BELOW_THE_TABLE, timeout=5.0).values['collision_cloud']
        kept = int(words.split(', ')[1].split(' points kept of 40000')[0])
        # What RViz shows is what answers avoid: every kept point, one per 1 cm voxel.
        assert markers[0].type == Marker.CUBE_LIST and len(markers[0].points) == kept
        assert 10_000 < kept <= 40_000 and markers[0].scale.x == 0.01
        short = _cloud(_table_top(), stamp=(8, 0))
        short.data = short.data[:100]
        for message, words in (
                (_cloud(_table_top(), stamp=(4, 0), frame='camera_link'),
                 'collision_cloud in frame camera_link refused'),
                (_cloud(_table_top(), stamp=(5, 0), fields='xy'), 'no z field'),
                (_cloud(np.full((1000, 3), np.nan), stamp=(6, 0)), 'no finite point'),
                (short, 'data holds 100 bytes')):
            # Published until /diagnostics names it: a best-effort world drops nothing here,
            # but the node builds only the newest of clouds that come faster than it builds.
            def named():
                publisher.publish(message)
                return spin_until(ros_node, lambda: any(words in text for text in refusals),
                                  1.5)
            assert spin_until(ros_node, named, 20.0), refusals[-3:]
            assert _cloud_in_force(client, 'stamp 3.000')  # the last good cloud serves on
        # A parameter change keeps the cloud; then none newer within the timeout drops it.
        assert all(result.successful for result in set_parameters(
            ros_node, [Parameter('collision_cloud_timeout', value=1.0)]))
        # (the publisher is still matched: the status says the node answers without its cloud)
        assert spin_until(ros_node, lambda: client.solve(*_BELOW_THE_TABLE, timeout=5.0)
                          .values.get('collision_cloud', '').startswith(
                              'none (publisher matched, no cloud for'), 20.0)
        assert client.solve(*_BELOW_THE_TABLE, timeout=5.0).values['reason'] != 'collision'
        assert process.alive()
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(publisher)
    code, output = process.stop()
    assert 'collision_cloud dropped' in output


def _point_cloud2(points, frame, fields, datatype, height, row_padding, stamp):
    """Return a PointCloud2 of x, y, z (in ``fields`` order) and an intensity, rows padded."""
    size = 4 if datatype == PointField.FLOAT32 else 8
    names = list(fields) + ['intensity']
    message = PointCloud2()
    message.header.frame_id = frame
    message.header.stamp.sec, message.header.stamp.nanosec = stamp
    message.height, message.width = height, len(points) // height
    message.fields = [PointField(name=name, offset=size * index, datatype=datatype, count=1)
                      for index, name in enumerate(names)]
    message.point_step = size * len(names)
    message.row_step = message.width * message.point_step + row_padding
    dtype = np.float32 if size == 4 else np.float64
    rows = []
    for row in range(height):
        block = np.zeros((message.width, len(names)), dtype=dtype)
        for column, name in enumerate(fields):
            block[:, column] = points[row * message.width:(row + 1) * message.width,
                                      'xyz'.index(name)]
        rows.append(block.tobytes() + b'\0' * row_padding)
    message.data = b''.join(rows)
    return message


def test_the_serialized_reader_reads_what_rclpy_deserializes(rng):
    from ik_node.clouds import cloud_points, serialized_cloud
    from rclpy.serialization import serialize_message
    for frame, fields, datatype, height, padding in (
            ('base_link', 'xyz', PointField.FLOAT32, 1, 0),
            ('b', 'zxy', PointField.FLOAT64, 4, 6),
            ('', 'yzx', PointField.FLOAT32, 3, 0),
            ('camera_depth_optical_frame', 'xyz', PointField.FLOAT64, 2, 3)):
        points = rng.uniform(-1.0, 1.0, (24, 3))
        message = _point_cloud2(points, frame, fields, datatype, height, padding, (12, 345))
        read_frame, stamp, fields_read = serialized_cloud(serialize_message(message))
        assert (read_frame, stamp) == (frame, (12, 345))
        assert np.array_equal(cloud_points(fields_read), cloud_points(message))
        assert np.allclose(cloud_points(fields_read), points, rtol=1e-6)


# A camera in a process of its own: ``count`` clouds of ``points`` points (16 bytes each,
# as a depth camera's x, y, z and padding), stamps 100, 101, ... at 5 Hz, once the node's
# cloud reader is matched.
_CAMERA = """
import sys, time
import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField
points, count, reliability = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
rclpy.init()
node = rclpy.create_node('camera')
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                 else ReliabilityPolicy.BEST_EFFORT)
publisher = node.create_publisher(PointCloud2, 'collision_cloud', qos)
side = int(np.ceil(np.sqrt(points)))
x, y = np.meshgrid(np.linspace(-1.0, 1.0, side), np.linspace(-1.0, 1.0, side))
record = np.zeros((side * side, 4), dtype=np.float32)
record[:, 0], record[:, 1] = x.ravel(), y.ravel()
message = PointCloud2(height=1, width=points, point_step=16, row_step=16 * points)
message.header.frame_id = 'base_link'
message.fields = [PointField(name=n, offset=4 * i, datatype=7, count=1)
                  for i, n in enumerate('xyz')]
message.data = record[:points].tobytes()
deadline = time.monotonic() + 30.0
while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(0.5)  # the matched reader's side of discovery settles
for index in range(count):
    message.header.stamp.sec = 100 + index
    publisher.publish(message)
    time.sleep(0.2)
print('sent', count, flush=True)
time.sleep(1.0)  # the last cloud's fragments leave before the participant does
"""


def _node_diagnostics(ros_node, seen, predicate, timeout):
    """Spin until a /diagnostics report of the node holds ``predicate``; return it or None."""
    found = []

    def on_diagnostics(array):
        found.extend(status_values(status) for status in array.status
                     if status.name == '/ik_node')
    subscription = ros_node.create_subscription(DiagnosticArray, '/diagnostics',
                                                on_diagnostics, 10)
    try:
        spin_until(ros_node, lambda: any(predicate(values) for values in found), timeout)
    finally:
        ros_node.destroy_subscription(subscription)
    return next((values for values in found if predicate(values)), None)


def test_large_clouds_from_another_process_are_all_delivered_and_used(start_node, ros_node):
    import subprocess
    import sys
    process, client = start_node('--params-file', str(EXAMPLES / 'ur5.yaml'))
    received = 0
    for points, reliability in ((300_000, 'best_effort'), (300_000, 'reliable'),
                                (1_000_000, 'best_effort'), (1_000_000, 'reliable')):
        camera = subprocess.run([sys.executable, '-c', _CAMERA, str(points), '8', reliability],
                                capture_output=True, text=True, timeout=120)
        assert 'sent 8' in camera.stdout, camera.stderr
        received += 8
        report = _node_diagnostics(
            ros_node, [], lambda values: int(values['clouds_received_total']) >= received,
            10.0)
        assert report is not None, (points, reliability)
        # Every cloud DDS was given arrived whole: none lost, none left over.
        assert int(report['clouds_received_total']) == received, report
        assert report['clouds_lost_total'] == '0', report
        # And was built into the world goals are checked against: the last one received
        # may still be building (a busy machine's build thread runs at a lower priority).
        words = []

        def in_force():
            words.append(client.solve(*_BELOW_THE_TABLE, timeout=10.0)
                         .values['collision_cloud'])
            return words[-1].startswith('stamp 107.000, ') and f' kept of {points} ' in words[-1]
        assert spin_until(ros_node, in_force, 30.0), words[-1]
    assert process.alive()


def test_a_camera_that_sends_nothing_is_said_and_a_required_cloud_fails_closed(
        start_node, ros_node):
    process, client = start_node('--params-file', str(EXAMPLES / 'ur5.yaml'),
                                 '-p', 'collision_cloud_required:=true',
                                 '-p', 'collision_cloud_timeout:=1.0')
    # No camera: nothing to wait for, and goals are refused all the same.
    refused = client.solve(*_BELOW_THE_TABLE, timeout=5.0)
    assert refused.values['reason'] == 'no_cloud' and refused.solution is None
    assert 'no publisher on collision_cloud' in refused.status.message
    publisher = _publisher(ros_node, ReliabilityPolicy.BEST_EFFORT)
    assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 10.0)
    blind = 'none (publisher matched, no cloud arrived: none received'
    assert spin_until(ros_node, lambda: client.solve(*_BELOW_THE_TABLE, timeout=5.0)
                      .values['collision_cloud'].startswith(blind), 10.0)
    answer = client.solve(*_BELOW_THE_TABLE, timeout=5.0)
    assert answer.values['reason'] == 'no_cloud' and answer.solution is None
    assert answer.status.level == answer.status.ERROR
    path = client.solve_path([_BELOW_THE_TABLE[0], [0.4, 0.2, 0.3]], timeout=10.0)
    assert path.values['reason'] == 'no_cloud' and path.values['solution_published'] == 'false'
    report = _node_diagnostics(ros_node, [], lambda values: 'collision_cloud' in values, 5.0)
    assert report is not None and report['collision_cloud'].startswith('publisher matched')
    # The camera speaks: goals are solved against its cloud.
    message = _cloud(_table_top(), stamp=(9, 0))
    timer = ros_node.create_timer(0.2, lambda: publisher.publish(message))
    assert spin_until(ros_node, lambda: _cloud_in_force(client, 'stamp 9.000'), 20.0)
    below = client.solve(*_BELOW_THE_TABLE, timeout=5.0)
    assert below.values['reason'] == 'collision', below.values
    # The camera stops: within the timeout (and a watch period), goals are refused again.
    ros_node.destroy_timer(timer)
    assert spin_until(ros_node, lambda: client.solve(*_BELOW_THE_TABLE, timeout=5.0)
                      .values['reason'] == 'no_cloud', 5.0)
    # Not required: answered, and every status and /diagnostics say without what.
    assert all(result.successful for result in set_parameters(
        ros_node, [Parameter('collision_cloud_required', value=False)]))
    # Refused by the cloud's age at once, the cloud is dropped by the next expiry tick
    # (every 0.1 s on the node's executor): until then an answer may still name it.
    answers = []
    assert spin_until(ros_node, lambda: answers.append(client.solve([0.4, 0.2, 0.3],
                                                                    timeout=5.0)) or
                      answers[-1].values['collision_cloud'].startswith(
                          'none (publisher matched, no cloud for'), 5.0), answers[-1].values
    assert all(answer.values['reason'] != 'no_cloud' for answer in answers)
    report = _node_diagnostics(ros_node, [], lambda values: 'collision_cloud' in values, 5.0)
    assert report is not None
    ros_node.destroy_publisher(publisher)
    assert process.alive()
    code, output = process.stop()
    assert 'answering without collision_cloud: publisher matched' in output
