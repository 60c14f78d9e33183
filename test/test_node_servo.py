"""The servo over real DDS: a stream of targets to the node, its commands judged as they come."""

from conftest import EXAMPLES, spin_until
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from ik_node.client import IKClient
from ik_node.conversions import status_values
from ik_node.core import forward_kinematics, kinematics, matrix_to_quaternion
from ik_node.params import build_config, read_parameter_file
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool
from visualization_msgs.msg import Marker, MarkerArray

RATE = 250.0
#: servo_command_timeout of the example files, in [s].
_COMMAND_TIMEOUT = 0.1


class _Servo:
    """The test's side of the servo: commands out, states, commands and statuses in."""

    def __init__(self, ros_node, namespace):
        """
        Talk to the node started in ``namespace`` (``_start``), and to no other.

        Any ik_node in the domain takes servo commands: one an earlier test of this worker
        left shutting down took a test's commands and said its own states and statuses
        beside this node's (two CI runs: 42 cm between two "consecutive" states).
        """
        # Deep: a backlog the test's executor works through later is not lost.
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node = ros_node
        self.states, self.commands, self.statuses = [], [], []
        #: Per state: its writer's sequence number, which says exactly which states are
        #: consecutive ticks (no gap) and that one writer said them all, in order.
        self.sequence = []
        self.topic = f'{namespace}/servo_state'
        self.pose = ros_node.create_publisher(PoseStamped, f'{namespace}/servo_pose', 10)
        self.twist = ros_node.create_publisher(TwistStamped, f'{namespace}/servo_twist', 10)
        self.jog = ros_node.create_publisher(JointState, f'{namespace}/servo_joint_jog', 10)
        ros_node.create_subscription(JointState, self.topic, self._on_state, qos)
        ros_node.create_subscription(Float64MultiArray, f'{namespace}/servo_command',
                                     self.commands.append, qos)
        ros_node.create_subscription(DiagnosticStatus, f'{namespace}/servo_status',
                                     lambda status: self.statuses.append(status_values(status)),
                                     qos)
        self.pause = ros_node.create_client(SetBool, f'{namespace}/servo_pause')
        assert spin_until(ros_node, lambda: self.pose.get_subscription_count() > 0 and
                          self.pause.service_is_ready(), 20.0)

    def _on_state(self, message, info):
        self.states.append(message)
        self.sequence.append(info['publication_sequence_number'])

    def writers(self):
        """Say who publishes the states: node and endpoint of each writer."""
        return [f'{info.node_namespace}/{info.node_name} {bytes(info.endpoint_gid).hex()}'
                for info in self.node.get_publishers_info_by_topic(self.topic)]

    def jogger(self, names, velocities):
        """Return ``stream``'s ``send`` for this joint jog: each one stamped as it goes."""
        message = JointState(name=list(names), velocity=list(velocities))

        def send():
            message.header.stamp = self.node.get_clock().now().to_msg()
            self.jog.publish(message)
        return send

    def send_pose(self, position, quaternion, frame='base_link'):
        message = PoseStamped()
        message.header.frame_id = frame
        message.header.stamp = self.node.get_clock().now().to_msg()
        message.pose.position.x, message.pose.position.y, message.pose.position.z = position
        (message.pose.orientation.x, message.pose.orientation.y, message.pose.orientation.z,
         message.pose.orientation.w) = quaternion
        self.pose.publish(message)

    def stream(self, send, until, timeout=30.0):
        """Call ``send`` at about 100 Hz while spinning, until ``until()``; return it."""
        import time
        end = time.monotonic() + timeout
        while not until() and time.monotonic() < end:
            send()
            self.last_sent = self.node.get_clock().now().nanoseconds * 1e-9
            spin_until(self.node, lambda: False, 0.01)
        return until()

    def at_rest(self, after=None):
        """
        Tell whether the last state received is at rest (and stamped after ``after`` [s]).

        The states received can lag the node's ticks by seconds (the test's executor works
        through a backlog on a busy machine): "at rest now" is of a state stamped after
        what it must follow, never merely the last one received (a CI run: a pause, a
        resume and a stream judged from states the arm had left long before).
        """
        return bool(self.states) and np.linalg.norm(self.states[-1].velocity) < 1e-6 and \
            (after is None or _stamp(self.states[-1]) > after)

    def rested_after(self, *words, since=0):
        """Tell whether a state at rest came after servo_status said one of ``words``."""
        said = [float(status['goal_stamp']) for status in self.statuses[since:]
                if status['status'] in words]
        return bool(said) and self.at_rest(after=min(said))

    def said(self, *words, since=0, after=None):
        """
        Tell whether servo_status said any of ``words`` since status number ``since``.

        :param after: only of ticks stamped after this ``JointState``, or this stamp [s]
            (a status is said again once a second: one of a tick before may come after
            later states)
        """
        stamp = after if after is None or isinstance(after, float) else _stamp(after)
        return any(status['status'] in words and
                   (stamp is None or float(status['goal_stamp']) > stamp)
                   for status in self.statuses[since:])

    def stale_since(self, stopped):
        """
        Wait until stale_command is said of a tick after ``stopped``; return that tick's stamp.

        The mark for what comes next: the states received may lag the node's ticks (a
        backlog the test's executor works through), its statuses of that tick do not.
        And a tick after the last command streamed could go stale: the last command can
        still be in the node's queue, and be taken, fresh by its stamp (a CI run: the
        stream into a singularity said so after the mark). Past its stamp plus
        ``servo_command_timeout`` (with some margin), the node refuses it.
        """
        after = stopped.header.stamp.sec + stopped.header.stamp.nanosec * 1e-9
        after = max(after, getattr(self, 'last_sent', 0.0) + _COMMAND_TIMEOUT + 0.05)
        assert spin_until(self.node, lambda: self.said('stale_command', after=after), 10.0)
        return max(float(status['goal_stamp']) for status in self.statuses
                   if status['status'] == 'stale_command')

    def set_paused(self, paused):
        future = self.pause.call_async(SetBool.Request(data=paused))
        assert spin_until(self.node, future.done, 10.0)
        return future.result()


def _stamp(message):
    """Return a message's header stamp in [s]."""
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def _start(start_node, tmp_path, example, namespace, *ros_args):
    """
    Start ik_node on an example's parameters in a namespace of the test's own.

    A parameter file keyed ``ik_node:`` names the node ``/ik_node`` only: the copy is
    keyed ``/**:``, which names it in any namespace.
    """
    text = (EXAMPLES / example).read_text()
    params = tmp_path / example
    params.write_text(text.replace('\nik_node:\n', '\n/**:\n', 1))
    assert '/**:' in params.read_text()
    process, _ = start_node('--params-file', str(params), *ros_args, namespace=namespace)
    return process


def _around(servo, index, config, count=4):
    """
    Say the states received around state ``index`` and the statuses of their time.

    A busy machine's CI run read the state a turn starts from 42 cm from where the turn
    then went on, another a velocity change of 1 rad/s in one tick: this says which states
    came, from which writer's sequence, in what order, when.
    """
    near = servo.states[max(0, index - count):index + count + 1]
    lines = [f'state {index} of {len(servo.states)}; around it (number, sequence number, '
             f'stamp, tool, v):']
    for number, state in enumerate(near, max(0, index - count)):
        tool = forward_kinematics(config.chain, np.array(state.position))[:3, 3]
        lines.append(f'  {number} {servo.sequence[number]} {_stamp(state):.4f} '
                     f'{np.round(tool, 4).tolist()} {np.round(state.velocity, 3).tolist()}')
    begin, end = _stamp(near[0]) - 1.0, _stamp(near[-1]) + 1.0
    lines += [f'  status {status["status"]} of {status["goal_stamp"]}'
              for status in servo.statuses if begin <= float(status['goal_stamp']) <= end]
    return '\n'.join(lines)


def _within_limits(servo, config, first=0):
    """
    Assert the commanded stream from state ``first`` on keeps every limit, tick by tick.

    The writer's sequence numbers count its ticks (one state each), so every pair of
    states received is judged, however many the test's executor missed between them (a
    loaded machine's test process misses most of 250 a second): k ticks apart, no joint's
    velocity may differ by more than k ticks of the acceleration limit, nor its position
    by more than k ticks at the velocity limit. They must only rise: one writer, in
    order. A state one tick after the one before is that one plus its velocity times the
    nominal tick (the servo integrates what it commands).
    """
    states, sequence = servo.states[first:], np.array(servo.sequence[first:])
    chain = config.chain
    # A joint the URDF gives no velocity limit moves at path_max_velocity at most.
    velocity_limits = np.where(np.isnan(chain.velocity_limits), config.values['path_max_velocity'],
                               chain.velocity_limits) * config.values['servo_velocity_scaling']
    step = config.values['servo_max_acceleration'] / RATE
    velocities = np.array([state.velocity for state in states])
    positions = np.array([state.position for state in states])
    assert len(states) >= 20, f'only {len(states)} states received'
    ticks = np.diff(sequence)

    def said(index, what):
        return f'{what}; writers: {servo.writers()}\n' + \
            _around(servo, first + int(index), config)
    assert np.all(ticks > 0), said(np.argmax(ticks <= 0), 'states out of their writer order')
    assert np.all(np.abs(velocities) <= velocity_limits * (1 + 1e-9))
    changes = np.abs(np.diff(velocities, axis=0))
    over = np.any(changes > step * ticks[:, None] + 1e-9, axis=1)
    assert not over.any(), said(np.argmax(over), f'joint velocities changed by '
                                f'{changes[np.argmax(over)].round(3).tolist()} in '
                                f'{ticks[np.argmax(over)]} ticks (limit {step:g} a tick)')
    moves = np.abs(np.diff(positions, axis=0))
    far = np.any(moves > velocity_limits / RATE * ticks[:, None] + 1e-9, axis=1)
    assert not far.any(), said(np.argmax(far), f'joints moved by '
                               f'{moves[np.argmax(far)].round(4).tolist()} in '
                               f'{ticks[np.argmax(far)]} ticks')
    integrated = np.all(np.abs(positions[1:] - positions[:-1] - velocities[1:] / RATE) < 1e-9,
                        axis=1)
    astray = (ticks == 1) & ~integrated
    assert not astray.any(), said(np.argmax(astray), 'a tick not its velocity times the period')


def test_a_jump_a_target_below_the_table_silence_pause_and_garbage(
        start_node, ros_node, tmp_path):
    config = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    process = _start(start_node, tmp_path, 'ur5_table.yaml', '/servo_jump')
    servo = _Servo(ros_node, '/servo_jump')
    start = np.array(config.initial_positions)
    tool = forward_kinematics(config.chain, start)
    here, turn = tool[:3, 3], matrix_to_quaternion(tool[:3, :3])
    # A 30 cm jump: approached within every limit, never jumped to, and reached.
    jump = here + [0.0, 0.3, 0.0]

    def at_the_jump():
        if len(servo.states) < 2:
            return False
        tool_now = forward_kinematics(config.chain, np.array(servo.states[-1].position))
        return np.linalg.norm(tool_now[:3, 3] - jump) < 2e-3
    assert servo.stream(lambda: servo.send_pose(jump, turn), at_the_jump)
    assert len(servo.states) > 100 and len(servo.commands) > 100  # approached, tick by tick
    _within_limits(servo, config)
    assert spin_until(ros_node, lambda: servo.commands[-1].data.tolist() ==
                      list(servo.states[-1].position), 5.0)
    # Silence: stale_command said, and at rest within the acceleration limit.
    mark = servo.stale_since(servo.states[-1])
    assert spin_until(ros_node, lambda: servo.at_rest(after=mark), 30.0)
    rested = _stamp(servo.states[-1])
    # A command that waited in a queue past servo_command_timeout moves nothing: stamped
    # after every command taken (so not dropped as out of order), but half a second
    # before it is sent, as a busy executor's backlog comes after a stream stopped.
    sent = ros_node.get_clock().now().nanoseconds
    assert spin_until(ros_node, lambda: ros_node.get_clock().now().nanoseconds - sent > 1e9,
                      5.0)
    queued = PoseStamped()
    queued.header.frame_id = 'base_link'
    queued.header.stamp.sec, queued.header.stamp.nanosec = divmod(
        ros_node.get_clock().now().nanoseconds - 500_000_000, 10**9)
    queued.pose.position.x, queued.pose.position.y, queued.pose.position.z = here
    (queued.pose.orientation.x, queued.pose.orientation.y, queued.pose.orientation.z,
     queued.pose.orientation.w) = turn
    servo.pose.publish(queued)
    queued_at = _stamp(queued) + 0.5
    later = len(servo.states)
    assert spin_until(ros_node, lambda: len(servo.states) > later + 50 and
                      _stamp(servo.states[-1]) > queued_at + 0.2, 10.0)
    assert all(np.abs(state.velocity).max() < 1e-9 for state in servo.states
               if _stamp(state) > rested)
    assert not any(status['status'] == 'ok' and float(status['goal_stamp']) > mark
                   for status in servo.statuses)
    # Goals are served alongside the ticks: a pose goal on goal_pose is answered.
    solutions = []
    ros_node.create_subscription(JointState, '/servo_jump/solution', solutions.append, 10)
    goal = ros_node.create_publisher(PoseStamped, '/servo_jump/goal_pose', 10)
    assert spin_until(ros_node, lambda: goal.get_subscription_count() > 0, 10.0)
    request = PoseStamped()
    request.header.frame_id = 'base_link'
    request.header.stamp = ros_node.get_clock().now().to_msg()
    (request.pose.position.x, request.pose.position.y, request.pose.position.z) = here
    (request.pose.orientation.x, request.pose.orientation.y, request.pose.orientation.z,
     request.pose.orientation.w) = turn
    goal.publish(request)
    assert spin_until(ros_node, lambda: bool(solutions), 10.0)
    answered = forward_kinematics(config.chain, np.array(solutions[-1].position))
    assert np.linalg.norm(answered[:3, 3] - here) < 1e-3
    ticks = len(servo.states)
    assert spin_until(ros_node, lambda: len(servo.states) > ticks + 10, 5.0)  # ticking on
    # Garbage is refused with a warning; the last good command stays in force.
    for frame, position, quaternion in (('camera', jump, turn), ('base_link', [np.nan] * 3, turn),
                                        ('base_link', jump, [0.0, 0.0, 0.0, 0.0])):
        servo.send_pose(position, quaternion, frame)
    bad_jog = JointState(name=['no_such_joint'], velocity=[1.0])
    servo.jog.publish(bad_jog)
    # A target below the table top: approached as far as it is free, never into it.
    below = here.copy()
    below[2] = -0.05
    first, statuses = len(servo.states), len(servo.statuses)
    assert servo.stream(lambda: servo.send_pose(below, turn), lambda: servo.rested_after(
        'decelerating_for_collision', 'halted_for_collision', since=statuses) and
        len(servo.states) > first + 50)
    streamed = servo.states[first:]
    _within_limits(servo, config, first - 1)
    truth = config.solver
    assert all(truth.exactly_free(np.array(state.position)) for state in streamed[::5])
    assert all(truth.exactly_free(np.array(state.position)) for state in streamed[-20:])
    # Pause: at rest and paused; resume, and a new target moves again.
    assert servo.set_paused(True).success
    statuses = len(servo.statuses)
    assert servo.stream(lambda: servo.send_pose(jump, turn),
                        lambda: servo.rested_after('paused', since=statuses))
    assert servo.set_paused(False).success
    resumed = ros_node.get_clock().now().nanoseconds * 1e-9
    moved = len(servo.states)
    assert servo.stream(lambda: servo.send_pose(jump, turn), lambda: any(
        _stamp(state) > resumed and np.abs(state.velocity).max() > 0.01
        for state in servo.states[moved:]))
    # On to the jump itself, so that the twist below starts from the same posture however
    # long this machine took to see the arm move (from some postures between the table
    # and the jump a turn about the tool cannot be followed exactly).
    assert servo.stream(lambda: servo.send_pose(jump, turn),
                        lambda: at_the_jump() and _stamp(servo.states[-1]) > resumed)
    # A twist about the tool, in the tip's frame, turns about the tool.
    twist = TwistStamped()
    twist.header.frame_id = 'tool0'
    twist.twist.angular.z = 0.5
    # First at rest: the stream before has stopped (stale), the arm halted.
    stopped = servo.stale_since(servo.states[-1])
    assert spin_until(ros_node, lambda: servo.at_rest(after=stopped), 30.0)
    _within_limits(servo, config)
    start_at = len(servo.states)
    start = forward_kinematics(config.chain, np.array(servo.states[-1].position))

    def turned():
        now = forward_kinematics(config.chain, np.array(servo.states[-1].position))
        return np.arccos(np.clip((np.trace(start[:3, :3].T @ now[:3, :3]) - 1) / 2, -1, 1)) \
            > 0.2

    def send_twist():
        twist.header.stamp = ros_node.get_clock().now().to_msg()
        servo.twist.publish(twist)
    assert servo.stream(send_twist, turned)
    after = forward_kinematics(config.chain, np.array(servo.states[-1].position))[:3, 3]
    assert np.linalg.norm(after - start[:3, 3]) < 5e-3, _around(servo, start_at - 1, config)
    _within_limits(servo, config)
    code, output = process.stop()
    for words in ('frame camera', 'not finite', 'zero quaternion', 'no_such_joint',
                  'waited in a queue'):
        assert words in output, output[-2000:]


def test_a_resume_while_braking_from_a_pause_goes_on_within_the_limits(
        start_node, ros_node, tmp_path):
    # A low acceleration limit: braking from the jog's speed takes a second, so the resume
    # comes while the arm still brakes from the pause, however slow this machine is.
    values = read_parameter_file(EXAMPLES / 'ur5.yaml')
    config = build_config({**values, 'servo_max_acceleration': 1.0}, base_dir=EXAMPLES)
    process = _start(start_node, tmp_path, 'ur5.yaml', '/servo_resume', '-p',
                     'servo_max_acceleration:=1.0')
    servo = _Servo(ros_node, '/servo_resume')
    send = servo.jogger(['wrist_3_joint'], [1.0])
    assert servo.stream(send, lambda: bool(servo.states) and servo.states[-1].velocity[5] > 0.5)
    statuses = len(servo.statuses)
    assert servo.set_paused(True).success
    assert spin_until(ros_node, lambda: servo.said('paused', since=statuses), 10.0)
    assert servo.set_paused(False).success
    resumed = ros_node.get_clock().now().nanoseconds * 1e-9
    assert servo.stream(send, lambda: any(_stamp(state) > resumed and state.velocity[5] > 0.9
                                          for state in servo.states))
    # The case this test is for: paused and resumed, and the arm never came to rest.
    assert min(state.velocity[5] for state in servo.states
               if _stamp(state) > _stamp(servo.states[0]) + 0.1) > 0.0
    _within_limits(servo, config)
    assert process.alive()


def test_the_default_chain_servos_its_unbounded_joints_within_every_limit(
        start_node, ros_node):
    # ros2 run's chain: three continuous joints, no bound and no URDF velocity limit (a
    # bound of inf once made every commanded speed NaN).
    config = build_config({})
    process, _ = start_node(namespace='/servo_default')
    servo = _Servo(ros_node, '/servo_default')
    assert servo.stream(servo.jogger(['joint1', 'joint3'], [0.5, -0.5]),
                        lambda: bool(servo.states) and
                        np.allclose(servo.states[-1].velocity, [0.5, 0.0, -0.5]))
    assert all(np.all(np.isfinite(state.position)) for state in servo.states)
    _within_limits(servo, config)
    assert process.alive()


def test_new_obstacles_are_checked_and_never_stop_the_stream(
        start_node, ros_node, tmp_path):
    # A world change (here obstacles; a camera's every cloud alike) is not a new robot
    # model: the command in force goes on, checked against the new world. A command
    # timeout of 1 s: on a busy machine a jog that came late (the node's executor
    # building a world for each box) is not the stop this test looks for (a CI run).
    config = build_config(read_parameter_file(EXAMPLES / 'ur5.yaml'), base_dir=EXAMPLES)
    process = _start(start_node, tmp_path, 'ur5.yaml', '/servo_world', '-p',
                     'servo_command_timeout:=1.0')
    servo = _Servo(ros_node, '/servo_world')
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    obstacles = ros_node.create_publisher(MarkerArray, '/servo_world/collision_objects',
                                          latched)
    jog = servo.jogger(['wrist_3_joint'], [0.5])
    sent = []

    def send():
        jog()
        if servo.states and servo.states[-1].velocity[5] >= 0.5 - 1e-9 and len(sent) < 40:
            # Far from the arm, a new box every tick of this loop once at full speed.
            box = Marker(ns='far', id=len(sent), type=Marker.CUBE, action=Marker.ADD)
            box.header.frame_id = 'base_link'
            box.pose.position.x, box.pose.orientation.w = 3.0 + 0.1 * len(sent), 1.0
            box.scale.x = box.scale.y = box.scale.z = 0.05
            obstacles.publish(MarkerArray(markers=[box]))
            sent.append(ros_node.get_clock().now().nanoseconds * 1e-9)
    assert servo.stream(send, lambda: len(sent) >= 40 and bool(servo.states) and
                        _stamp(servo.states[-1]) > sent[-1] + 0.5)
    full = [state for state in servo.states if _stamp(state) > sent[0]]
    assert len(full) > 50
    assert min(state.velocity[5] for state in full) >= 0.5 - 1e-9
    _within_limits(servo, config)
    # The boxes were taken: the node checks goals against a world now.
    client = IKClient(ros_node, '/servo_world')
    tool = forward_kinematics(config.chain, np.array(config.initial_positions))
    answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=10.0)
    assert answer.values['collision_check'] == 'self+world', answer.values
    ros_node.destroy_publisher(obstacles)
    assert process.alive()


def test_backing_away_from_the_table_is_never_slowed(start_node, ros_node, tmp_path):
    config = build_config(read_parameter_file(EXAMPLES / 'ur5_table.yaml'), base_dir=EXAMPLES)
    process = _start(start_node, tmp_path, 'ur5_table.yaml', '/servo_away')
    servo = _Servo(ros_node, '/servo_away')

    def jog(speed):
        # The shoulder lift: positive lowers the whole arm towards the table, negative
        # raises every link beyond the shoulder away from it.
        return servo.jogger(['shoulder_lift_joint'], [speed])
    # Down towards the table: slowed to rest before it, never into it.
    assert servo.stream(jog(0.3), lambda: len(servo.states) > 50 and servo.rested_after(
        'decelerating_for_collision', 'halted_for_collision'))
    down = list(servo.states)
    truth = config.solver
    assert all(truth.exactly_free(np.array(state.position)) for state in down[::5] + down[-5:])
    # Up and away: from rest at the acceleration limit to the jog's full speed, no
    # collision slowdown on the way, though the arm starts at the table.
    # The jog down stops: its last command goes stale (the arm stays at rest there).
    mark = servo.stale_since(servo.states[-1])
    first = len(servo.states)
    assert servo.stream(jog(-0.3), lambda: any(abs(state.velocity[1]) > 0.3 - 1e-9
                                               for state in servo.states[first:]))
    assert not servo.said('decelerating_for_collision', 'halted_for_collision', after=mark), \
        [(status['status'], status['goal_stamp']) for status in servo.statuses[-30:]] + [mark]
    _within_limits(servo, config)
    assert process.alive()


def test_into_a_wrist_singularity_slows_and_out_of_it_is_never_slowed(
        start_node, ros_node, tmp_path):
    values = read_parameter_file(EXAMPLES / 'ur5.yaml')
    start = np.array(values['initial_positions'], dtype=float)
    start[4] = 0.14  # wrist 2 near 0 (condition number about 55): wrists 1 and 3 near aligned
    config = build_config({**values, 'initial_positions': start.tolist()}, base_dir=EXAMPLES)
    process = _start(start_node, tmp_path, 'ur5.yaml', '/servo_wrist', '-p',
                     f'initial_positions:={start.tolist()}')
    servo = _Servo(ros_node, '/servo_wrist')
    chain, limits = config.chain, config.values

    def condition_at(positions):
        return np.linalg.cond(kinematics(chain, np.asarray(positions))[1])
    assert limits['servo_singularity_slowdown'] < condition_at(start) < \
        limits['servo_singularity_halt']
    # Wrist 2's own motion as a twist in the tip link's axes, where it stays the same
    # whatever wrist 2's angle (everything beyond wrist 2 turns with it): positive turns
    # wrist 2 away from 0, out of the singularity, negative into it.
    tool, jacobian = kinematics(chain, start)
    own = np.concatenate([tool[:3, :3].T @ jacobian[:3, 4], tool[:3, :3].T @ jacobian[3:, 4]])

    def twist(speed):
        message = TwistStamped()
        message.header.frame_id = chain.tip_frame
        (message.twist.linear.x, message.twist.linear.y,
         message.twist.linear.z) = speed * own[:3]
        (message.twist.angular.x, message.twist.angular.y,
         message.twist.angular.z) = speed * own[3:]

        def send():
            message.header.stamp = ros_node.get_clock().now().to_msg()
            servo.twist.publish(message)
        return send
    # Into it: slowed, and stopped short of the halt.
    assert servo.stream(twist(-0.3), lambda: len(servo.states) > 50 and servo.rested_after(
        'decelerating_for_singularity', 'halted_for_singularity'))
    _within_limits(servo, config)
    assert max(condition_at(state.position) for state in servo.states) < \
        limits['servo_singularity_halt']
    mark = servo.stale_since(servo.states[-1])
    # Out of it: never slowed for the singularity, at the jog's full speed, and out.
    first = len(servo.states)
    assert servo.stream(twist(0.3), lambda: len(servo.states) > first + 50 and
                        condition_at(servo.states[-1].position) <
                        limits['servo_singularity_slowdown'])
    assert not servo.said('decelerating_for_singularity', 'halted_for_singularity', after=mark)
    assert max(state.velocity[4] for state in servo.states[first:]) > 0.3 * (1 - 1e-6)
    _within_limits(servo, config, first - 1)
    assert process.alive()
