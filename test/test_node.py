"""The node as a user runs it: its console script in a process of its own, over real DDS."""

import math
import os
from pathlib import Path
import subprocess
import time

from conftest import EXAMPLES, ik_node_executable, PANDA_URDF, set_parameters, spin_until
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from ik_node.conversions import stamp_key, status_values
from ik_node.core import (chain_from_urdf_file, forward_kinematics, matrix_to_quaternion,
                          METHODS, planar_chain, quaternion_to_matrix, rotation_error)
from ik_node.params import PARAMETERS
import numpy as np
import pytest
from rcl_interfaces.srv import DescribeParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray
import yaml

pytestmark = pytest.mark.ros

DEFAULT_CHAIN = planar_chain([1.0, 1.0, 1.0])
# A 1000-link arm 1 m long: a goal 5 m away with restarts without end is a 10 s solve.
LONG_SOLVE = [Parameter('link_lengths', value=[0.001] * 1000), Parameter('timeout', value=10.0),
              Parameter('max_restarts', value=100000), Parameter('max_iterations', value=100000)]


def _reached(chain, answer):
    assert answer.solution is not None, answer.status
    assert list(answer.solution.name) == list(chain.joint_names)
    return forward_kinematics(chain, np.array(answer.solution.position))


def test_default_chain_answers_reachable_goals(start_node, ros_node):
    _, client = start_node()
    for goal in ([1.2, 0.8], [2.0, 1.0], [-1.5, 0.5], [0.0, 2.9]):
        answer = client.solve(goal, timeout=10.0)
        assert answer.converged, answer.status
        assert answer.status.level == DiagnosticStatus.OK
        assert answer.solution.header.frame_id == 'base_link'
        tool = _reached(DEFAULT_CHAIN, answer)
        assert np.linalg.norm(tool[:2, 3] - goal) < 1e-5
        values = answer.values
        for key in ('goal_stamp', 'converged', 'iterations', 'position_error',
                    'orientation_error', 'method', 'solve_time_ms'):
            assert key in values
        assert values['method'] == 'lm'
        assert answer.status.name == '/ik_node'
        assert float(values['position_error']) < 1e-5


def _message_from_example(message, name):
    """Fill ``message`` from a msg_examples YAML file, as ``ros2 topic pub`` would."""
    def fill(target, values):
        for key, value in values.items():
            if isinstance(value, dict):
                fill(getattr(target, key), value)
            elif isinstance(value, list) and value and isinstance(value[0], dict):
                # A sequence of messages (a Path's poses): 'sequence<package/Type>'.
                package, name = type(target).get_fields_and_field_types()[key][9:-1].split('/')
                element_type = getattr(__import__(f'{package}.msg').msg, name)
                items = []
                for item in value:
                    element = element_type()
                    fill(element, item)
                    items.append(element)
                setattr(target, key, items)
            else:
                setattr(target, key, type(getattr(target, key))(value))
    fill(message, yaml.safe_load((EXAMPLES / name).read_text()))
    return message


@pytest.mark.parametrize('params, topic, example, level', [
    (None, 'goal', 'goal_planar3.yaml', DiagnosticStatus.OK),
    (None, 'goal', 'goal_unreachable.yaml', DiagnosticStatus.WARN),
    ('panda.yaml', 'goal_pose', 'goal_pose_panda.yaml', DiagnosticStatus.OK),
    ('ur5.yaml', 'goal_pose', 'goal_pose_ur5.yaml', DiagnosticStatus.OK),
])
def test_example_goal_messages_are_answered(start_node, ros_node, params, topic, example, level):
    start_node(*(['--params-file', str(EXAMPLES / params)] if params else []))
    statuses = []
    subscription = ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append, 10)
    message_type = PointStamped if topic == 'goal' else PoseStamped
    publisher = ros_node.create_publisher(message_type, topic, 10)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0 and
                          subscription.get_publisher_count() > 0, 10)
        publisher.publish(_message_from_example(message_type(), example))
        assert spin_until(ros_node, lambda: statuses, 10)
        assert statuses[0].level == level, statuses[0].message
    finally:
        ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(publisher)


def test_zero_stamped_goal_is_answered_with_the_node_clock(start_node, ros_node):
    start_node()
    answers = []
    ros_node.create_subscription(JointState, 'solution', answers.append, 10)
    publisher = ros_node.create_publisher(PointStamped, 'goal', 10)
    assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 10)
    message = PointStamped()
    message.point.x, message.point.y = 1.0, 1.0
    publisher.publish(message)
    assert spin_until(ros_node, lambda: answers, 10)
    assert answers[0].header.stamp.sec > 0
    assert answers[0].header.frame_id == 'base_link'


def test_markers_show_the_chain_and_the_goal(start_node, ros_node):
    _, client = start_node()
    arrays = []
    subscription = ros_node.create_subscription(MarkerArray, 'markers', arrays.append, 10)
    try:
        assert spin_until(ros_node, lambda: subscription.get_publisher_count() > 0, 10)
        # Seeing the publisher is not the publisher seeing us (markers are volatile):
        # ask again until an answer's markers arrive.
        for _ in range(10):
            answer = client.solve([1.2, 0.8], timeout=10.0)
            assert answer.converged
            if spin_until(ros_node, lambda: arrays, 2.0):
                break
        assert arrays
        strip, goal = arrays[-1].markers[:2]
        # Base, three joint origins, tool: five points ending on the goal.
        assert len(strip.points) == 5
        assert math.isclose(strip.points[-1].x, 1.2, abs_tol=1e-5)
        assert math.isclose(strip.points[-1].y, 0.8, abs_tol=1e-5)
        assert (goal.pose.position.x, goal.pose.position.y) == (1.2, 0.8)
    finally:
        ros_node.destroy_subscription(subscription)


@pytest.mark.parametrize('goal, frame, fragment', [
    ([math.nan, 1.0], '', 'NaN or inf'),
    ([math.inf, 1.0], '', 'NaN or inf'),
    ([1.0, 1.0], 'world', "goal frame 'world' is not the chain's base frame 'base_link'"),
    ([1.0, 1.0, 0.5], '', 'goal z must be 0'),
])
def test_invalid_goals_get_an_error_status_and_the_node_keeps_serving(
        start_node, goal, frame, fragment):
    process, client = start_node()
    answer = client.solve(goal, timeout=10.0, frame_id=frame)
    assert answer.status.level == DiagnosticStatus.ERROR
    assert fragment in answer.status.message
    assert answer.solution is None
    assert answer.values['reason'] == 'invalid_goal'
    assert client.solve([1.2, 0.8], timeout=10.0).converged
    assert process.alive()


def test_pose_goal_on_a_planar_chain_is_refused(start_node):
    _, client = start_node()
    answer = client.solve([1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], timeout=10.0)
    assert answer.status.level == DiagnosticStatus.ERROR
    assert 'planar' in answer.status.message


def test_unreachable_goal_gets_a_warning_and_no_solution_unless_asked(start_node, ros_node):
    _, client = start_node()
    answer = client.solve([5.0, 0.0], timeout=10.0)
    assert answer.status.level == DiagnosticStatus.WARN
    assert not answer.converged and answer.solution is None
    assert float(answer.values['position_error']) == pytest.approx(2.0, abs=0.05)
    results = set_parameters(ros_node, [Parameter('publish_unconverged', value=True)])
    assert results[0].successful
    answer = client.solve([5.0, 0.0], timeout=10.0)
    assert not answer.converged and answer.solution is not None
    assert np.linalg.norm(_reached(DEFAULT_CHAIN, answer)[:2, 3]) == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize('method', METHODS)
def test_every_method_serves_the_panda(start_node, ros_node, method, rng):
    # The transpose method converges linearly: it gets the patience it needs.
    _, client = start_node('--params-file', str(EXAMPLES / 'panda.yaml'),
                           '-p', f'method:={method}', '-p', 'timeout:=5.0',
                           '-p', 'max_iterations:=5000')
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    targets = chain.random_configurations(rng, 3)
    for target in targets:
        tool = forward_kinematics(chain, target)
        if method == 'transpose':
            # The transpose method is for positions: it crawls on full poses.
            answer = client.solve(tool[:3, 3], timeout=20.0)
        else:
            answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]),
                                  timeout=20.0)
        assert answer.converged, answer.status
        assert answer.values['method'] == method
        reached = _reached(chain, answer)
        assert np.linalg.norm(reached[:3, 3] - tool[:3, 3]) < 1e-5
        if method != 'transpose':
            angle = np.linalg.norm(rotation_error(reached[:3, :3], tool[:3, :3]))
            assert angle < 1e-4
        assert chain.within_limits(np.array(answer.solution.position))


def test_warm_start_gives_a_continuous_path_along_a_line(start_node, rng):
    _, client = start_node('--params-file', str(EXAMPLES / 'panda.yaml'))
    down = quaternion_to_matrix(np.array([1.0, 0.0, 0.0, 0.0]))
    path = []
    for y in np.linspace(-0.2, 0.2, 41):
        position = np.array([0.45, y, 0.4])
        answer = client.solve(position, matrix_to_quaternion(down), timeout=10.0)
        assert answer.converged, answer.status
        path.append(np.array(answer.solution.position))
    steps = np.abs(np.diff(np.array(path), axis=0)).max(axis=1)
    # 1 cm apart in space: no joint may jump, as a restart to another branch would.
    assert steps.max() < 0.1, steps


def test_parameters_describe_themselves_with_units_and_ranges(start_node, ros_node):
    start_node()
    client = ros_node.create_client(DescribeParameters, '/ik_node/describe_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(DescribeParameters.Request(
            names=['damping', 'max_restarts', 'link_lengths', 'method']))
        assert spin_until(ros_node, future.done, 10)
        damping, restarts, lengths, method = future.result().descriptors
    finally:
        ros_node.destroy_client(client)
    assert '[m]' in damping.description
    assert damping.floating_point_range[0].from_value == pytest.approx(1e-9)
    assert restarts.integer_range[0].to_value == 100000
    assert '[m]' in lengths.description and 'planar' in lengths.description.lower()
    assert 'lm, dls, pinv, svd, transpose' in method.description


def test_runtime_parameter_changes_are_accepted_or_refused_whole(start_node, ros_node):
    _, client = start_node()
    accepted = set_parameters(ros_node, [Parameter('link_lengths', value=[2.0, 2.0])])
    assert accepted[0].successful, accepted[0].reason
    answer = client.solve([3.0, 1.0], timeout=10.0)
    assert answer.converged
    assert np.linalg.norm(_reached(planar_chain([2.0, 2.0]), answer)[:2, 3] - [3.0, 1.0]) < 1e-5
    refusals = {
        'method': ('newton', 'unknown method'),
        'link_lengths': ([1.0, -1.0], '>= 0'),
        'urdf_file': ('/nonexistent/robot.urdf', 'tip_link must name the tool link'),
        'initial_positions': ([0.0, 0.0, 0.0], '3 values but the chain has 2 joints'),
    }
    for name, (value, fragment) in refusals.items():
        result = set_parameters(ros_node, [Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert fragment in result.reason, result.reason
    missing = set_parameters(ros_node, [Parameter('urdf_file', value='/nonexistent.urdf'),
                                        Parameter('tip_link', value='tool0')],
                             atomically=True)[0]
    assert not missing.successful and 'cannot read URDF file' in missing.reason
    malformed = set_parameters(ros_node, [Parameter('robot_description', value='<robot><link'),
                                          Parameter('tip_link', value='tool0')],
                               atomically=True)[0]
    assert not malformed.successful and 'malformed URDF XML' in malformed.reason
    # Out of the declared range: rclpy refuses it before the node sees it.
    result = set_parameters(ros_node, [Parameter('position_tolerance', value=-1.0)])[0]
    assert not result.successful
    # The 2-link chain still serves, unchanged.
    answer = client.solve([3.0, 1.0], timeout=10.0)
    assert answer.converged and len(answer.solution.position) == 2
    assert answer.values['method'] == 'lm'


def test_chain_swaps_from_planar_to_panda_at_runtime(start_node, ros_node):
    _, client = start_node()
    panda = [Parameter('robot_description', value=PANDA_URDF.read_text()),
             Parameter('base_link', value='panda_link0'),
             Parameter('tip_link', value='panda_hand')]
    # One at a time, the URDF alone has no tip link: refused, saying how to do it.
    alone = set_parameters(ros_node, panda[:1])[0]
    assert not alone.successful and 'together' in alone.reason
    result = set_parameters(ros_node, panda, atomically=True)[0]
    assert result.successful, result.reason
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    tool = forward_kinematics(chain, chain.middle_configuration() + 0.2)
    assert spin_until(ros_node, lambda: client.connected(pose=True), 10)
    answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=10.0,
                          frame_id='panda_link0')
    assert answer.converged, answer.status
    assert len(answer.solution.name) == 7
    # A half-done change (a tip that is not in the URDF) is refused whole.
    result = set_parameters(ros_node, [Parameter('tip_link', value='no_such_link')])[0]
    assert not result.successful and "'no_such_link' is not a link" in result.reason
    assert client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]),
                        timeout=10.0).converged


def test_chain_swaps_one_parameter_at_a_time_in_the_documented_order(start_node, ros_node):
    _, client = start_node()
    for name, value in (('base_link', 'panda_link0'), ('tip_link', 'panda_hand'),
                        ('urdf_file', str(PANDA_URDF))):
        result = set_parameters(ros_node, [Parameter(name, value=value)])[0]
        assert result.successful, (name, result.reason)
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    tool = forward_kinematics(chain, chain.middle_configuration() - 0.2)
    answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=10.0)
    assert answer.converged and len(answer.solution.name) == 7


def test_a_flood_of_goals_is_survived(start_node, ros_node):
    process, client = start_node()
    statuses = []
    subscription = ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append, 100)
    publisher = ros_node.create_publisher(PointStamped, 'goal', 100)
    pose_publisher = ros_node.create_publisher(PoseStamped, 'goal_pose', 100)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 10)
        message = PointStamped()
        for index in range(3000):
            # Unreachable, NaN and good goals mixed: the slowest and the invalid.
            message.point.x = (5.0, math.nan, 1.0)[index % 3]
            message.point.y = 0.5
            publisher.publish(message)
            if index % 100 == 0:
                pose_publisher.publish(PoseStamped())
        spin_until(ros_node, lambda: False, 2.0)
        assert process.alive()
        assert 0 < len(statuses) <= 3030
        assert client.solve([1.2, 0.8], timeout=60.0).converged
    finally:
        ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(publisher)
        ros_node.destroy_publisher(pose_publisher)


def test_a_burst_is_answered_in_batches_each_goal_with_its_own_answer(start_node, ros_node):
    start_node()
    solutions, statuses = {}, []
    sub_solutions = ros_node.create_subscription(
        JointState, 'solution', lambda m: solutions.setdefault(stamp_key(m.header.stamp), m),
        100)
    sub_statuses = ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append,
                                                100)
    publisher = ros_node.create_publisher(PointStamped, 'goal', 100)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0 and
                          sub_solutions.get_publisher_count() > 0, 10)
        goals = {}
        for index in range(80):
            message = PointStamped()
            message.header.stamp.sec, message.header.stamp.nanosec = 1000, index + 1
            angle = 0.05 * index
            message.point.x, message.point.y = 1.5 + 0.8 * math.cos(angle), 0.8 * math.sin(angle)
            goals[stamp_key(message.header.stamp)] = (message.point.x, message.point.y)
            publisher.publish(message)
        assert spin_until(ros_node, lambda: len(solutions) == 80, 20), len(solutions)
        for key, goal in goals.items():
            reached = forward_kinematics(DEFAULT_CHAIN, np.array(solutions[key].position))
            assert np.linalg.norm(reached[:2, 3] - goal) < 1e-5
        sizes = [int(status_values(status).get('batch_size', 1)) for status in statuses]
        assert sum(sizes) >= 80 and max(sizes) > 1, sizes
    finally:
        ros_node.destroy_subscription(sub_solutions)
        ros_node.destroy_subscription(sub_statuses)
        ros_node.destroy_publisher(publisher)


def test_namespaced_node_serves_relative_topics(start_node, ros_node):
    _, client = start_node(namespace='/arm')
    answer = client.solve([1.2, 0.8], timeout=10.0)
    assert answer.converged and answer.status.name == '/arm/ik_node'


@pytest.mark.parametrize('args, fragment', [
    (['-p', 'link_lengths:=[1.0, -1.0]'], '>= 0'),
    (['-p', 'method:=newton'], 'unknown method'),
    (['-p', 'timeout:=1'], "'timeout'"),
    (['-p', 'urdf_file:=/nonexistent.urdf', '-p', 'tip_link:=tool0'], 'cannot read URDF'),
])
def test_bad_chain_at_start_up_is_one_clear_line(args, fragment):
    completed = subprocess.run([ik_node_executable(), '--ros-args', *args], capture_output=True,
                               text=True, timeout=60)
    assert completed.returncode == 1
    output = completed.stdout + completed.stderr
    assert 'Traceback' not in output
    errors = [line for line in output.splitlines() if 'cannot start' in line]
    assert len(errors) == 1 and fragment in errors[0], output


# --- hostile input: nothing a message or parameter holds may stop the node ---------------

def test_messages_that_used_to_kill_the_node_get_error_statuses(start_node, ros_node):
    process, client = start_node('-p', f'robot_description:={PANDA_URDF.read_text()}',
                                 '-p', 'base_link:=panda_link0', '-p', 'tip_link:=panda_hand')
    far = client.solve([1e300, 0.0, 0.0], timeout=10.0)
    assert far.status.level == DiagnosticStatus.ERROR and 'out of range' in far.status.message
    far_pose = client.solve([1e300, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0], timeout=10.0)
    assert far_pose.status.level == DiagnosticStatus.ERROR
    # A quaternion whose norm overflows means its direction: a half turn about x.
    huge = client.solve([0.3, 0.0, 0.5], [1e200, 0.0, 0.0, 0.0], timeout=10.0)
    assert huge.status.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
    if huge.converged:
        chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
        reached = _reached(chain, huge)[:3, :3]
        goal = quaternion_to_matrix(np.array([1.0, 0.0, 0.0, 0.0]))
        assert np.linalg.norm(rotation_error(reached[None], goal[None])[0]) < 1e-4
    long_frame = client.solve([0.3, 0.0, 0.5], timeout=10.0, frame_id='f' * 1_000_000)
    assert long_frame.status.level == DiagnosticStatus.ERROR
    assert len(long_frame.status.message) < 1000
    assert process.alive()
    assert client.solve([0.3, 0.1, 0.5], timeout=10.0).converged


def test_hostile_chains_are_refused_and_the_old_chain_serves(start_node, ros_node):
    process, client = start_node()
    cycle = ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
             '<joint name="j1" type="continuous"><parent link="a"/><child link="b"/></joint>'
             '<joint name="j2" type="continuous"><parent link="b"/><child link="a"/></joint>'
             '</robot>')
    nameless = ('<robot name="r"><link name="a"/><link name="b"/><link name="c"/>'
                '<joint type="continuous"><parent link="a"/><child link="b"/></joint></robot>')
    for description, fragment in ((cycle, 'form a cycle'), (nameless, 'has no name')):
        start = time.monotonic()
        result = set_parameters(ros_node, [Parameter('robot_description', value=description),
                                           Parameter('base_link', value='c'),
                                           Parameter('tip_link', value='b')],
                                atomically=True)[0]
        assert not result.successful and fragment in result.reason, result.reason
        assert time.monotonic() - start < 10.0
    start = time.monotonic()
    result = set_parameters(ros_node, [Parameter('link_lengths', value=[0.1] * 1_000_000)],
                            timeout=30.0)[0]
    assert not result.successful and 'at most 1000 joints' in result.reason
    assert time.monotonic() - start < 20.0
    assert set_parameters(ros_node, [Parameter('use_sim_time', value=True)])[0].successful
    assert process.alive()
    answer = client.solve([1.2, 0.8], timeout=10.0)
    assert answer.converged and len(answer.solution.position) == 3


def test_parameter_calls_are_answered_during_a_long_solve(start_node, ros_node):
    _, client = start_node()
    assert set_parameters(ros_node, LONG_SOLVE, atomically=True)[0].successful
    future = client.solve_async([5.0, 0.0])
    spin_until(ros_node, lambda: False, 1.0)
    start = time.monotonic()
    result = set_parameters(ros_node, [Parameter('publish_unconverged', value=True)])[0]
    answered_in = time.monotonic() - start
    assert result.successful, result.reason
    assert spin_until(ros_node, future.done, 30.0)
    answer = future.result()
    assert not answer.converged
    assert float(answer.values['solve_time_ms']) > 5000.0, answer.values
    # Seconds before the solve ends (a busy machine may delay the answer, never by 9 s).
    assert answered_in < 3.0, answered_in


def test_the_first_goal_is_solved_as_fast_as_the_hundredth(start_node, ros_node):
    """The kernels are compiled or loaded before the topics open, not on the first goal."""
    _, client = start_node()
    times = []
    for index in range(100):
        angle = 2 * math.pi * index / 100
        answer = client.solve([1.5 + 0.5 * math.cos(angle), 0.5 * math.sin(angle)],
                              timeout=10.0)
        assert answer.converged
        times.append(float(answer.values['solve_time_ms']))
    # Compiling on the first goal would take tens of seconds; a loaded kernel takes
    # microseconds, and a busy machine may preempt a solve for some milliseconds.
    assert times[0] < 500.0, times[:5]


# --- a node that fits a ROS 2 system -----------------------------------------------------

def test_every_parameter_has_a_value_and_round_trips(start_node, ros_node):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    start_node()
    names = [spec.name for spec in PARAMETERS]
    client = ros_node.create_client(GetParameters, '/ik_node/get_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(GetParameters.Request(names=names))
        assert spin_until(ros_node, future.done, 10.0)
        values = {name: parameter_value_to_python(value)
                  for name, value in zip(names, future.result().values)}
    finally:
        ros_node.destroy_client(client)
    for spec in PARAMETERS:
        value = values[spec.name]
        assert value is not None, spec.name  # "not set" would lose it from a dump
        assert (list(value) if spec.kind.endswith('_array') else value) == spec.default
    # A dump loaded back (ros2 param load sends it as one SetParameters request) changes
    # nothing and is accepted whole.
    types = {'double_array': Parameter.Type.DOUBLE_ARRAY,
             'string_array': Parameter.Type.STRING_ARRAY}
    dumped = [Parameter(spec.name, types[spec.kind], list(values[spec.name]))
              if spec.kind in types else Parameter(spec.name, value=values[spec.name])
              for spec in PARAMETERS]
    results = set_parameters(ros_node, dumped)
    assert all(result.successful for result in results), [r.reason for r in results]


def test_method_lists_its_values(start_node, ros_node):
    start_node()
    client = ros_node.create_client(DescribeParameters, '/ik_node/describe_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(DescribeParameters.Request(names=['method']))
        assert spin_until(ros_node, future.done, 10.0)
        descriptor = future.result().descriptors[0]
    finally:
        ros_node.destroy_client(client)
    assert descriptor.additional_constraints == 'one of: ' + ', '.join(METHODS)


def test_a_parameter_file_loads_whole_whatever_its_key_order(start_node, ros_node):
    """As ros2 param load sends it: one SetParameters request, keys in file order."""
    _, client = start_node()
    section = yaml.safe_load((EXAMPLES / 'panda.yaml').read_text())['ik_node']
    parameters = [Parameter(name, value=value)
                  for name, value in section['ros__parameters'].items()]
    assert parameters[0].name == 'urdf_file'  # before its base_link and tip_link
    results = set_parameters(ros_node, parameters)
    assert all(result.successful for result in results), [r.reason for r in results]
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    tool = forward_kinematics(chain, chain.middle_configuration() + 0.1)
    answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=10.0)
    assert answer.converged and len(answer.solution.position) == 7


def test_a_coupled_parameter_alone_is_refused_with_advice(start_node, ros_node):
    start_node('-p', 'lower_limits:=[-1.0, -1.0, -1.0]', '-p', 'upper_limits:=[1.0, 1.0, 1.0]')
    result = set_parameters(ros_node, [Parameter('link_lengths', value=[1.0, 1.0])])[0]
    assert not result.successful
    assert 'lower_limits' in result.reason and 'SetParametersAtomically' in result.reason


def test_requests_never_cross_between_clients_on_simulated_time(start_node, ros_node):
    import rclpy
    from ik_node.client import IKClient
    start_node('-p', 'use_sim_time:=true')
    nodes = [rclpy.create_node(f'sim_client_{i}_{os.getpid()}', parameter_overrides=[
        Parameter('use_sim_time', value=True)]) for i in range(3)]
    executor = rclpy.executors.SingleThreadedExecutor()
    try:
        for node in nodes:
            executor.add_node(node)
        clients = [IKClient(node, spin=False) for node in nodes]
        deadline = time.monotonic() + 20.0
        while not all(c.connected() for c in clients) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert nodes[0].get_clock().now().nanoseconds == 0  # no /clock: time stands at 0
        goals = ([1.2, 0.8], [5.0, 0.0], [0.5, 2.0])
        for _ in range(3):
            futures = [client.solve_async(goal) for client, goal in zip(clients, goals)]
            deadline = time.monotonic() + 20.0
            while not all(f.done() for f in futures) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            answers = [future.result() for future in futures]
            assert len({future.key for future in futures}) == 3
            assert answers[0].converged and answers[2].converged
            assert not answers[1].converged and answers[1].solution is None
            for goal, answer in ((goals[0], answers[0]), (goals[2], answers[2])):
                assert np.linalg.norm(_reached(DEFAULT_CHAIN, answer)[:2, 3] - goal) < 1e-5
    finally:
        for node in nodes:
            node.destroy_node()


def test_diagnostics_report_the_node_once_a_second(start_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    _, client = start_node()
    reports = []
    subscription = ros_node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda array: reports.extend(
            status for status in array.status if status.name == '/ik_node'), 10)
    try:
        for goal in ([1.2, 0.8], [2.0, 1.0], [5.0, 0.0]):
            client.solve(goal, timeout=10.0)
        client.solve([1.0, 1.0], timeout=10.0, frame_id='elsewhere')
        # A report may come between the goals: the one after all three counts them.
        assert spin_until(ros_node, lambda: any(
            int(status_values(s)['goals_served_total']) >= 3 for s in reports), 10.0)
        report = next(s for s in reports if int(status_values(s)['goals_served_total']) >= 3)
        values = status_values(report)
        assert 'planar chain base_link -> tool with 3 joints' in values['chain']
        assert int(values['goals_served']) > 0
        assert float(values['p99_solve_time_ms']) >= float(values['mean_solve_time_ms']) > 0
        refusal = set_parameters(ros_node, [Parameter('method', value='newton')])[0]
        assert not refusal.successful
        count = len(reports)
        assert spin_until(ros_node, lambda: len(reports) > count + 1, 10.0)
        assert reports[-1].level == DiagnosticStatus.ERROR
        assert 'unknown method' in status_values(reports[-1])['last_refusal']
        assert set_parameters(ros_node, [Parameter('method', value='dls')])[0].successful
        count = len(reports)
        for _ in range(4):
            client.solve([5.0, 0.0], timeout=10.0)
        assert spin_until(ros_node, lambda: any(int(status_values(s)['goals_served']) > 0
                                                for s in reports[count:]), 10.0)
        failing = next(s for s in reports[count:] if int(status_values(s)['goals_served']))
        assert failing.level == DiagnosticStatus.WARN, status_values(failing)
        assert float(status_values(failing)['goals_converged_share']) == 0.0
    finally:
        ros_node.destroy_subscription(subscription)


def _robot_description_publisher(node):
    """Return a publisher of robot_description as robot_state_publisher makes it: latched."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return node.create_publisher(String, 'robot_description', latched)


def _pose_goal_and_poll(client, chain, offset):
    """Return a reachable pose goal of ``chain``, and a poll that it converges on the node."""
    tool = forward_kinematics(chain, chain.middle_configuration() + offset)
    goal = (tool[:3, 3], matrix_to_quaternion(tool[:3, :3]))

    def converges():
        try:
            return client.solve(*goal, timeout=2.0).converged
        except Exception:  # noqa: B902 - a planar chain refuses pose goals until the swap
            return False
    return goal, converges


def test_the_urdf_comes_from_robot_description_as_robot_state_publisher_shares_it(
        start_node, ros_node):
    from std_msgs.msg import String
    publisher = _robot_description_publisher(ros_node)
    try:
        # Published before the node starts: transient local hands it over on discovery.
        publisher.publish(String(data=PANDA_URDF.read_text()))
        _, client = start_node('-p', 'base_link:=panda_link0', '-p', 'tip_link:=panda_hand')
        chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
        goal, converges = _pose_goal_and_poll(client, chain, 0.1)
        assert spin_until(ros_node, converges, 20.0)
        answer = client.solve(*goal, timeout=10.0)
        assert answer.values['chain_source'] == 'robot_description topic'
        assert len(answer.solution.position) == 7
        # A URDF published later that lacks the tip link is refused; the Panda serves on.
        publisher.publish(String(data=(Path(__file__).parent.parent / 'robots' /
                                       'ur5_robot.urdf').read_text()))
        spin_until(ros_node, lambda: False, 1.0)
        answer = client.solve(*goal, timeout=10.0)
        assert answer.converged and len(answer.solution.position) == 7
    finally:
        ros_node.destroy_publisher(publisher)


def _seeded_once_seen(client, publisher, names, positions, goal, seed_words, timeout=30.0):
    """
    Publish a joint state until the node has it: until a goal's answer names this seed.

    joint_states and goal are two topics, with no order between them: a goal sent right
    after a joint state may be taken first. Return the answer that names the seed.
    """
    deadline = time.monotonic() + timeout
    while True:
        publisher.publish(JointState(name=names, position=positions))
        answer = client.solve(goal, timeout=10.0)
        if answer.values['seed'] == seed_words or time.monotonic() > deadline:
            return answer


def test_goals_start_from_where_the_robot_is(start_node, ros_node):
    _, client = start_node('-p', 'seed:=joint_states')
    publisher = ros_node.create_publisher(JointState, 'joint_states', 10)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 10.0)
        here = [0.3, -0.4, 0.5]
        goal = forward_kinematics(DEFAULT_CHAIN, here)[:2, 3].tolist()

        answer = client.solve(goal, timeout=10.0)
        assert answer.values['seed'].startswith('initial (no joint_states received')
        answer = _seeded_once_seen(client, publisher, ['gripper', 'joint3', 'joint1', 'joint2'],
                                   [0.01, here[2], here[0], here[1]], goal, 'joint_states')
        # Started where the robot is, which already meets the goal: no iteration needed.
        assert answer.values['seed'] == 'joint_states' and answer.values['iterations'] == '0'
        assert np.allclose(answer.solution.position, here)
        answer = _seeded_once_seen(client, publisher, ['joint1', 'joint2'], [0.0, 0.0],
                                   [1.2, 0.8], 'previous (joint_states lacks joint3)')
        assert answer.values['seed'] == 'previous (joint_states lacks joint3)', answer.values
        publisher.publish(JointState(name=['joint1', 'joint2', 'joint3'], position=here))
        spin_until(ros_node, lambda: False, 2.5)  # taken within 1.5 s, then over 1 s old
        answer = client.solve([1.2, 0.8], timeout=10.0)
        assert answer.values['seed'] == 'previous (joint_states older than 1 s)', answer.values
        assert set_parameters(ros_node, [Parameter('seed', value='initial')])[0].successful
        assert client.solve([1.2, 0.8], timeout=10.0).values['seed'] == 'initial'
        refused = set_parameters(ros_node, [Parameter('seed', value='anywhere')])[0]
        assert not refused.successful and 'previous, joint_states, initial' in refused.reason
    finally:
        ros_node.destroy_publisher(publisher)


def test_a_urdf_published_after_start_up_becomes_the_chain(start_node, ros_node):
    from conftest import UR5_URDF
    from std_msgs.msg import String
    # Started before any URDF: a planar chain whose frames already carry the UR5's names.
    # Without its SRDF the UR5's wrist links count as touching near this goal's pose, so
    # the swap is tested with answers unchecked (collision checking has tests of its own).
    _, client = start_node('-p', 'base_link:=base_link', '-p', 'tip_link:=tool0',
                           '-p', 'collision_check:=false')
    assert len(client.solve([1.2, 0.8], timeout=10.0).solution.position) == 3
    publisher = _robot_description_publisher(ros_node)
    try:
        publisher.publish(String(data=UR5_URDF.read_text()))
        chain = chain_from_urdf_file(UR5_URDF, 'base_link', 'tool0')
        goal, converges = _pose_goal_and_poll(client, chain, 0.2)
        assert spin_until(ros_node, converges, 20.0)
        answer = client.solve(*goal, timeout=10.0)
        assert list(answer.solution.name) == list(chain.joint_names)
        assert answer.values['chain_source'] == 'robot_description topic'
    finally:
        ros_node.destroy_publisher(publisher)


# --- Cartesian paths ---------------------------------------------------------------------

def _trajectory_times(trajectory):
    return np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                     for p in trajectory.points])


def test_a_path_request_is_answered_with_a_timed_trajectory(start_node, ros_node):
    _, client = start_node()
    waypoints = [[2.0, 1.0], [1.0, 2.0]]
    answer = client.solve_path(waypoints, timeout=20.0)
    assert answer.complete and answer.fraction == 1.0, answer.status
    assert answer.status.level == DiagnosticStatus.OK
    values = answer.values
    for key in ('fraction', 'points', 'reason', 'largest_joint_step', 'solve_time_ms',
                'duration', 'seed'):
        assert key in values
    assert values['reason'] == 'complete' and values['kind'] == 'path'
    trajectory = answer.trajectory
    assert stamp_key(trajectory.header.stamp) == values['goal_stamp']
    assert list(trajectory.joint_names) == list(DEFAULT_CHAIN.joint_names)
    assert len(trajectory.points) == int(values['points'])
    times = _trajectory_times(trajectory)
    assert times[0] == 0.0 and np.all(np.diff(times) > 0.0)
    assert times[-1] == pytest.approx(float(values['duration']), abs=1e-8)
    positions = np.array([p.positions for p in trajectory.points])
    velocities = np.array([p.velocities for p in trajectory.points])
    accelerations = np.array([p.accelerations for p in trajectory.points])
    assert velocities.shape == positions.shape == accelerations.shape
    # From rest, accelerating: a controller runs quintic segments through these.
    assert np.abs(accelerations[0]).max() > 0.0
    assert np.abs(np.diff(positions, axis=0)).max() <= 0.2
    # The largest step between path points; the points the timing adds lie between them.
    assert 0.0 < np.abs(np.diff(positions, axis=0)).max() <= \
        float(values['largest_joint_step']) + 1e-12
    assert 2 <= int(values['path_points']) <= len(trajectory.points)
    # The trajectory ends on the last waypoint, and the next request starts there.
    tool = forward_kinematics(DEFAULT_CHAIN, positions[-1])[:2, 3]
    assert np.linalg.norm(tool - waypoints[-1]) < 1e-5
    again = client.solve_path([[1.0, 2.0], [2.0, 1.0]], timeout=20.0)
    assert again.complete and again.values['seed'] == 'previous'
    np.testing.assert_allclose(again.trajectory.points[0].positions, positions[-1])


@pytest.mark.parametrize('params, example', [('panda.yaml', 'panda_line_path.yaml'),
                                             ('ur5.yaml', 'ur5_circle_path.yaml')])
def test_example_paths_are_followed(start_node, ros_node, params, example):
    from nav_msgs.msg import Path as PathMessage
    from trajectory_msgs.msg import JointTrajectory
    start_node('--params-file', str(EXAMPLES / params))
    trajectories, statuses = [], []
    subscriptions = [
        ros_node.create_subscription(JointTrajectory, 'trajectory', trajectories.append, 10),
        ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append, 10)]
    publisher = ros_node.create_publisher(PathMessage, 'goal_path', 10)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0 and
                          all(s.get_publisher_count() > 0 for s in subscriptions), 10)
        message = _message_from_example(PathMessage(), example)
        publisher.publish(message)
        assert spin_until(ros_node, lambda: trajectories and statuses, 20), statuses
        assert statuses[-1].level == DiagnosticStatus.OK, statuses[-1].message
        section = yaml.safe_load((EXAMPLES / params).read_text())['ik_node']['ros__parameters']
        chain = chain_from_urdf_file(PANDA_URDF if 'panda' in params else
                                     PANDA_URDF.with_name('ur5_robot.urdf'),
                                     section['base_link'], section['tip_link'])
        last = np.array(trajectories[0].points[-1].positions)
        goal = message.poses[-1].pose
        tool = forward_kinematics(chain, last)
        assert np.linalg.norm(tool[:3, 3] - [goal.position.x, goal.position.y,
                                             goal.position.z]) < 1e-5
        quaternion = [goal.orientation.x, goal.orientation.y, goal.orientation.z,
                      goal.orientation.w]
        assert rotation_error(tool[:3, :3], quaternion_to_matrix(quaternion))[1] < 1e-4
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(publisher)


def test_a_path_that_cannot_be_completed_reports_its_fraction(start_node, ros_node):
    _, client = start_node()
    answer = client.solve_path([[2.0, 0.0], [4.0, 0.0]], timeout=20.0)
    assert not answer.complete and answer.trajectory is None
    assert answer.status.level == DiagnosticStatus.WARN
    assert answer.values['reason'] == 'unreachable'
    assert 0.5 < answer.fraction < 1.0
    # With publish_unconverged the achieved part is published.
    assert all(r.successful for r in set_parameters(
        ros_node, [Parameter('publish_unconverged', value=True)]))
    partial = client.solve_path([[2.0, 0.0], [4.0, 0.0]], timeout=20.0)
    assert partial.trajectory is not None
    assert len(partial.trajectory.points) == int(partial.values['points']) > 1


@pytest.mark.parametrize('waypoints, frame, words', [
    ([[1.0, float('nan')]], '', 'waypoint position 0 is not finite'),
    ([[1.0, 0.5], [1e300, 0.0]], '', 'waypoint position 1 is out of range'),
    ([], '', 'a path needs at least one waypoint'),
    ([[1.0, 0.5]], 'world', "path frame 'world' is not the chain's base frame"),
    ([[1.0, 0.5, 0.2]], '', 'waypoint 0 has z = 0.2'),
    ([[1e5, 0.0]], '', 'the path would have 19999'),
])
def test_an_invalid_path_is_refused_and_the_node_serves_on(start_node, waypoints, frame,
                                                           words):
    _, client = start_node()
    answer = client.solve_path(waypoints, timeout=20.0, frame_id=frame)
    assert answer.status.level == DiagnosticStatus.ERROR
    assert answer.values['reason'] == 'invalid_path'
    assert words in answer.status.message
    assert answer.trajectory is None and answer.fraction == 0.0
    assert client.solve([1.2, 0.8], timeout=10.0).converged


def test_path_parameters_are_declared_with_ranges_and_validated(start_node, ros_node):
    start_node()
    results = set_parameters(ros_node, [Parameter('path_max_step', value=0.0)])
    assert not results[0].successful
    results = set_parameters(ros_node, [Parameter('path_max_step', value=0.01),
                                        Parameter('path_velocity_scaling', value=0.5)])
    assert all(result.successful for result in results)


def test_a_path_starts_from_where_the_robot_is(start_node, ros_node):
    _, client = start_node('-p', 'seed:=joint_states')
    publisher = ros_node.create_publisher(JointState, 'joint_states', 10)
    try:
        assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 10.0)
        here = [0.3, -0.4, 0.5]
        tool = forward_kinematics(DEFAULT_CHAIN, here)[:2, 3]
        _seeded_once_seen(client, publisher, ['joint1', 'joint2', 'joint3'], here,
                          tool.tolist(), 'joint_states')
        answer = client.solve_path([tool + [0.0, 0.049]], timeout=20.0)
        assert answer.complete and answer.values['seed'] == 'joint_states', answer.values
        assert list(answer.trajectory.points[0].positions) == here
        # The tool path starts at the robot's tool: 4.9 cm at 5 mm, 10 points after the seed
        # (and the timing may add points between them).
        assert int(answer.values['path_points']) == 11
        assert len(answer.trajectory.points) >= 11
    finally:
        ros_node.destroy_publisher(publisher)


def test_goals_past_the_queue_are_dropped_oldest_first_and_counted(start_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from ik_node.node import QUEUE_DEPTH
    _, client = start_node()
    # A 20 s solve on the solver thread, while the executor takes every goal that comes
    # and queues it.
    blocking = [Parameter('timeout', value=20.0) if parameter.name == 'timeout' else parameter
                for parameter in LONG_SOLVE]
    assert set_parameters(ros_node, blocking, atomically=True)[0].successful
    reports = []
    subscription = ros_node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda array: reports.extend(
            status for status in array.status if status.name == '/ik_node'), 10)
    try:
        blocker = client.solve_async([5.0, 0.0])
        spin_until(ros_node, lambda: False, 1.0)
        # In three parts: past the subscription's depth (QUEUE_DEPTH) at once, the
        # middleware would drop the oldest before the node takes them, uncounted.
        flood = []
        for index in range(QUEUE_DEPTH + 50):
            flood.append(client.solve_async([0.5, 0.002 * index]))
            if index % 50 == 49:
                spin_until(ros_node, lambda: False, 0.5)

        def dropped():
            return sum(int(status_values(s)['goals_dropped']) for s in reports)

        def dropped_total():
            return max((int(status_values(s)['goals_dropped_total']) for s in reports),
                       default=0)
        # A busy machine takes the flood slowly: wait for the node's own count of it.
        assert spin_until(ros_node, lambda: dropped_total() >= 50, 90.0), dropped_total()
        assert spin_until(ros_node, lambda: blocker.done() and flood[-1].done(), 90.0)
        # The newest goals are the ones kept and answered, the oldest never.
        assert spin_until(ros_node, lambda: all(goal.done() for goal in flood[50:]), 30.0)
        assert flood[-1].result().converged, flood[-1].result().values
        assert not any(goal.done() for goal in flood[:50])
        assert dropped() == 50
        assert int(status_values(reports[-1])['goals_dropped_total']) == 50
    finally:
        ros_node.destroy_subscription(subscription)
