"""
The point-cloud room: ``collision_cloud`` in, the cloud answers avoid swapped in whole.

A depth camera publishes ``sensor_msgs/PointCloud2`` at 15-30 Hz. The clouds come in
through a DDS participant of their own (node ``<name>_cloud``, spun on a thread of this
room): a participant takes its messages in on one thread per transport port, and a
cloud's 4.8 MB of fragments ahead of a goal there held the goal up (measured: p95 goal
latency under a 30 Hz stream 7.5-8.8 ms with one participant, 6.2-7.3 ms with two).
The latest message waits in one slot (a newer one replaces it); a thread of this room
reads and builds it (``clouds.cloud_points``, ``Cloud.build``: within reach, one point
per voxel, the robot's own points removed where fresh joint_states say it stands), at
a lower priority than the goals' threads, and swaps it into the robot model, so goals
are never held up by a build. A bad cloud is refused with a line saying why, once a
second at most, and the last good one stays in force; ``collision_cloud_timeout`` drops
a cloud that has grown too old. Statuses say which cloud an answer was checked against
(``words``).

The node never answers blind without saying so. DDS tells this room of every cloud it
lost (a large best-effort message whose fragments did not all arrive: the camera side's
shared-memory segment or socket buffers, ``dds/large_data.xml`` in the package) and of
every publisher matched; while a publisher is matched and no usable cloud has arrived
for ``collision_cloud_timeout`` (2 s when it is 0), the node warns once a second, every
status says so and /diagnostics is at WARN. With ``collision_cloud_required``, goals
and paths are refused (``no_cloud``) while no cloud that fresh is in force.
"""

import os
import threading
import time

from ik_node.clouds import cloud_points, serialized_cloud
from ik_node.conversions import cloud_marker
from ik_node.core import IKError
from ik_node.core.cloud import Cloud
from ik_node.core.limits import shorten_text
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

__all__ = ['BLIND_AFTER', 'CloudListener', 'fresh_within', 'MARKER_PERIOD']

#: The cloud on ``markers`` at most this often, in [s]: 40,000 points make a marker that
#: costs tens of milliseconds to build.
MARKER_PERIOD = 1.0
#: How often a cloud's age is checked against ``collision_cloud_timeout``, in [s].
_EXPIRY_PERIOD = 0.1
#: How long a matched publisher may go without a usable cloud when
#: ``collision_cloud_timeout`` is 0, in [s], before the node says it answers blind.
BLIND_AFTER = 2.0
#: Where a user reads what to set for large clouds.
LARGE_DATA_ADVICE = ('large clouds over best effort need the large-data DDS profile on both '
                     'sides (FASTRTPS_DEFAULT_PROFILES_FILE=<ik_node share>/dds/large_data.xml;'
                     ' docs/clouds.md)')
#: The build thread's niceness above the node's: on a busy machine the scheduler gives
#: goals the cores first and builds clouds in what is left (weight 110 against 1024, by
#: the kernel's table); a build that falls behind takes the newest cloud when it can.
_BUILD_NICENESS = 10


class CloudListener:
    """Take clouds from ``collision_cloud``, build them off the executor, swap them in."""

    def __init__(self, node, robot, diagnostics):
        """Subscribe, start the build thread and the expiry timer."""
        self._node, self._robot, self._diagnostics = node, robot, diagnostics
        self._pending = None
        self._wake = threading.Condition()
        self._stopped = False
        self.builds = 0
        self._taken = None  # the last cloud this room swapped in, which may expire
        self._marker_sent = -float('inf')
        # What DDS delivered and lost, and since when a publisher has been matched: the
        # counts are DDS's (its threads), read by the watch on the executor.
        self.received, self.lost, self._refusal = 0, 0, None
        self._matched_since = None
        self._usable_at = None  # time.monotonic() of the last cloud taken from the topic
        self._blind = None
        # Best effort matches a camera driver's sensor-data publisher and a reliable one;
        # only the newest cloud matters.
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        # The node's own name resolution (namespace, remappings) picks the topic; the
        # participant joins the node's domain and leaves signals to the node's context.
        self._context = rclpy.Context()
        rclpy.init(args=[], context=self._context, domain_id=node.context.get_domain_id(),
                   signal_handler_options=SignalHandlerOptions.NO)
        self._receiver = rclpy.create_node(f'{node.get_name()}_cloud',
                                           namespace=node.get_namespace(),
                                           context=self._context,
                                           start_parameter_services=False)
        # Raw: a 300,000-point cloud is 4.8 MB, and its conversion to Python would hold the
        # interpreter for milliseconds; the build thread deserializes the newest only.
        topic = node.resolve_topic_name('collision_cloud')
        events = SubscriptionEventCallbacks(message_lost=self._on_lost)
        self._subscription = self._receiver.create_subscription(
            PointCloud2, topic, self._on_cloud, qos, raw=True, event_callbacks=events)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._receiver)
        self._receiving = threading.Thread(target=self._receive, name='ik_node cloud in',
                                           daemon=True)
        self._receiving.start()
        self._markers = node.create_publisher(MarkerArray, 'markers', 10)
        node.create_timer(_EXPIRY_PERIOD, self._expire)
        self._thread = threading.Thread(target=self._build_loop, name='ik_node cloud',
                                        daemon=True)
        self._thread.start()

    def stop(self):
        """Stop the build thread."""
        with self._wake:
            self._stopped = True
            self._wake.notify()
        self._thread.join(timeout=5.0)
        self._executor.shutdown(timeout_sec=5.0)
        self._receiver.destroy_node()
        self._context.try_shutdown()
        self._receiving.join(timeout=5.0)

    def _receive(self):
        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:  # noqa: B902 - the boundary: say so; goals are served on
            self._diagnostics.report_failure('receiving collision_cloud')

    def _on_lost(self, status):
        self.lost = status.total_count

    def _on_cloud(self, serialized):
        self.received += 1
        with self._wake:
            self._pending = serialized
            self._wake.notify()

    def _build_loop(self):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(),
                           os.getpriority(os.PRIO_PROCESS, 0) + _BUILD_NICENESS)
        except (AttributeError, OSError):  # not Linux: the build keeps the node's priority
            pass
        began = -float('inf')
        while True:
            with self._wake:
                while not self._stopped:
                    rate = self._robot.config.values['collision_cloud_max_rate']
                    wait = began + 1.0 / rate - time.monotonic() if rate > 0.0 else 0.0
                    if self._pending is not None and wait <= 0.0:
                        break
                    # Past the rate, newer clouds replace the pending one while this waits.
                    self._wake.wait(wait if self._pending is not None else None)
                if self._stopped:
                    return
                message, self._pending = self._pending, None
            began = time.monotonic()
            try:
                self._take(message)
            except Exception:  # noqa: B902 - the boundary: a bug keeps the last good cloud
                self._diagnostics.report_failure('building a collision_cloud')

    def _take(self, serialized):
        frame, stamp, message = serialized_cloud(serialized)
        config = self._robot.config
        values = config.values
        base = config.chain.base_frame
        if frame not in ('', base):
            self._refuse(f'collision_cloud in frame {shorten_text(frame)} refused: clouds must '
                         f'be in the base frame {shorten_text(base)} of the chain (no TF here)')
            return
        if config.collision is None:
            self._node.get_logger().warn(
                f'collision_cloud ignored: collision_check is {config.collision_check}',
                throttle_duration_sec=10.0)
            return
        standing = self._robot.standing(config)
        if standing is None:
            self._node.get_logger().warn(
                'collision_cloud taken without removing the robot from it: no fresh '
                'joint_states say where the robot stands', throttle_duration_sec=10.0)
        try:
            points = cloud_points(message)
            cloud = Cloud.build(points, config.solver, standing,
                                values['cloud_resolution'], values['cloud_self_padding'],
                                stamp[0] + stamp[1] * 1e-9)
        except IKError as error:
            self._refuse(f'collision_cloud refused, the last good one stays: '
                         f'{shorten_text(str(error), 500)}')
            return
        config = self._robot.take_cloud(cloud)
        self._robot.report.cloud()
        self._taken = cloud
        self._usable_at, self._refusal = time.monotonic(), None
        self.builds += 1
        if self.builds == 1:
            self._node.get_logger().info(f'first collision_cloud: {cloud.describe()}, built '
                                         f'in {cloud.build_seconds * 1e3:.1f} ms')
        self._show(config, cloud)

    def _refuse(self, words):
        """Say why a cloud was refused: in the log, once a second at most, and on /diagnostics."""
        self._node.get_logger().warn(words, throttle_duration_sec=1.0)
        self._robot.report.cloud(words)
        self._refusal = words

    def _show(self, config, cloud):
        if not config.values['publish_collision_cloud'] or \
                time.monotonic() - self._marker_sent < MARKER_PERIOD:
            return
        self._marker_sent = time.monotonic()
        stamp = self._node.get_clock().now().to_msg()
        self._markers.publish(MarkerArray(markers=[
            cloud_marker(cloud, config.chain.base_frame, stamp)]))

    def words(self, config):
        """Return what a status says of the cloud an answer was checked against."""
        blind = self._blind
        if config.cloud is None:
            return 'none' if blind is None else f'none ({blind})'
        return config.cloud.describe() if blind is None else \
            f'{config.cloud.describe()} (stale: {blind})'

    def refusal(self, config):
        """
        Return why a goal or path must be refused for want of a cloud, or None.

        Only with ``collision_cloud_required``: no cloud in force, or none received
        within ``collision_cloud_timeout`` (``BLIND_AFTER`` when it is 0).
        """
        values = config.values
        if not values['collision_cloud_required']:
            return None
        limit = fresh_within(values)
        cloud = config.cloud
        if cloud is not None and cloud.age() <= limit:
            return None
        said = self._blind or ('no publisher on collision_cloud' if
                               self._subscription.get_publisher_count() == 0 else
                               'no cloud arrived')
        age = '' if cloud is None else f', the last is {cloud.age():.1f} s old'
        return (f'no fresh collision_cloud (collision_cloud_required; fresh: within '
                f'{limit:g} s{age}): {said}')

    def _watch(self):
        """Tell whether the node answers blind: a publisher matched, no usable cloud."""
        now = time.monotonic()
        if self._subscription.get_publisher_count() == 0:
            self._matched_since = None
            self._blind = None
            self._robot.report.cloud_watch(self.received, self.lost, None)
            return
        if self._matched_since is None:
            self._matched_since = now
        limit = fresh_within(self._robot.config.values)
        last = max(self._matched_since, self._usable_at or -float('inf'))
        if now - last <= limit:
            self._blind = None
            self._robot.report.cloud_watch(self.received, self.lost, None)
            return
        if self._usable_at is None:
            why = 'publisher matched, no cloud arrived'
        else:
            why = f'publisher matched, no cloud for {now - self._usable_at:.1f} s'
        if self.lost:
            why += (f': DDS reported {self.lost} samples lost, {self.received} clouds '
                    f'delivered; {LARGE_DATA_ADVICE}')
        elif self._refusal:
            why += f': the last refused ({shorten_text(self._refusal, 200)})'
        elif self.received:
            why += f': {self.received} received, none usable since'
        else:
            why += f': none received in {now - self._matched_since:.1f} s'
        self._blind = why
        self._robot.report.cloud_watch(self.received, self.lost, why)
        self._node.get_logger().warn(f'answering without collision_cloud: {why}',
                                     throttle_duration_sec=1.0)

    def _expire(self):
        try:
            self._watch()
            config = self._robot.config
            timeout = config.values['collision_cloud_timeout']
            cloud = config.cloud
            if timeout <= 0.0 or cloud is None or cloud is not self._taken or \
                    cloud.age() <= timeout:
                return
            self._robot.take_cloud(None)
            self._node.get_logger().warn(f'collision_cloud dropped: none newer than '
                                         f'{timeout:g} s (collision_cloud_timeout)',
                                         throttle_duration_sec=1.0)
        except Exception:  # noqa: B902 - the boundary: a bug keeps the cloud
            self._diagnostics.report_failure('expiring a collision_cloud')


def fresh_within(values):
    """Return how old a cloud may be and still count as fresh, in [s]."""
    timeout = values['collision_cloud_timeout']
    return timeout if timeout > 0.0 else BLIND_AFTER
