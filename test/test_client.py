"""Service-style requests: the IKClient class and the ik_request command, end to end."""

import os
from pathlib import Path
import subprocess
import sys
import time

from conftest import empty_domain, EXAMPLES, spin_until
from ik_node.client import IKClient, IKRequestTimeout
from ik_node.core import forward_kinematics, planar_chain
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.ros


def _ik_request(*args, env=None):
    command = [str(Path(sys.executable).with_name('ik_request')), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=60, env=env)


def test_many_requests_in_flight_are_each_matched(start_node, ros_node):
    _, client = start_node()
    goals = [[1.0 + 0.05 * i, 0.5] for i in range(20)] + [[9.0, 0.0], [1.0, float('nan')]]
    futures = [client.solve_async(goal) for goal in goals]
    assert spin_until(ros_node, lambda: all(future.done() for future in futures), 30)
    chain = planar_chain([1.0, 1.0, 1.0])
    for goal, future in zip(goals[:20], futures[:20]):
        answer = future.result()
        assert answer.converged
        reached = forward_kinematics(chain, np.array(answer.solution.position))[:2, 3]
        assert np.linalg.norm(reached - goal) < 1e-5
        assert answer.values['goal_stamp'] == future.key
    assert not futures[20].result().converged and futures[20].result().values['reason'] in (
        'stalled', 'iteration_limit', 'time_budget')
    assert futures[21].result().values['reason'] == 'invalid_goal'


def test_a_repeats_status_does_not_stand_in_for_the_first_answers(ros_node):
    # A resend answered from the node's memory: its status ('request: repeat') can come
    # in before the first answer's solution, as two topics interleave in the executor
    # (seen in CI under load). The answer is the first status with its solution.
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    client = IKClient(ros_node, namespace='/nobody_here')
    future = client.solve_async([1.0, 1.0])

    def status(request):
        return DiagnosticStatus(name='ik_node', values=[
            KeyValue(key='goal_stamp', value=future.key),
            KeyValue(key='solution_published', value='true'),
            KeyValue(key='request', value=request)])
    solution = JointState(name=['joint1'], position=[0.5])
    client._on_status(status('new'))
    client._on_status(status('repeat'))
    assert not future.done()
    client._record(future.key, 'solution', solution)
    assert future.done()
    assert future.result().values['request'] == 'new'
    assert list(future.result().solution.position) == [0.5]


def test_timeout_is_clear_when_no_node_answers(ros_node):
    client = IKClient(ros_node, namespace='/nobody_here')
    with pytest.raises(IKRequestTimeout, match='no ik_node found'):
        client.solve([1.0, 1.0], timeout=0.5)


def test_ik_request_prints_yaml_and_exit_codes(start_node):
    start_node()
    done = _ik_request('1.2', '0.8')
    assert done.returncode == 0, done.stderr
    document = yaml.safe_load(done.stdout)
    assert document['converged'] is True and document['level'] == 'OK'
    positions = [document['joints'][f'joint{i}'] for i in (1, 2, 3)]
    reached = forward_kinematics(planar_chain([1.0, 1.0, 1.0]), positions)[:2, 3]
    assert np.linalg.norm(reached - [1.2, 0.8]) < 1e-5
    unmet = _ik_request('5', '0')
    assert unmet.returncode == 1
    assert yaml.safe_load(unmet.stdout)['level'] == 'WARN'
    invalid = _ik_request('1', '1', '--frame', 'world')
    assert invalid.returncode == 1
    assert 'not the chain' in yaml.safe_load(invalid.stdout)['message']


def test_ik_request_pose_form_on_the_ur5(start_node):
    start_node('--params-file', str(EXAMPLES / 'ur5.yaml'))
    goal = yaml.safe_load((EXAMPLES / 'goal_pose_ur5.yaml').read_text())['pose']
    numbers = [goal['position'][k] for k in 'xyz'] + [goal['orientation'][k] for k in 'xyzw']
    done = _ik_request(*map(str, numbers))
    assert done.returncode == 0, done.stdout + done.stderr
    assert len(yaml.safe_load(done.stdout)['joints']) == 6


def test_ik_request_times_out_without_a_node():
    env = dict(os.environ, ROS_DOMAIN_ID=empty_domain())
    done = _ik_request('1', '1', '--timeout', '0.5', env=env)
    assert done.returncode == 3
    assert 'no ik_node found' in done.stderr


def test_ik_request_refuses_a_wrong_count_of_numbers():
    done = _ik_request('1', '2', '3', '4')
    assert done.returncode == 2 and 'give 2, 3 or 7 numbers' in done.stderr


def test_ik_request_sends_a_path_file(start_node, tmp_path):
    start_node()
    waypoints = tmp_path / 'line.csv'
    waypoints.write_text('x,y\n2.0,1.0\n1.0,2.0\n')
    done = _ik_request('--path', str(waypoints), '--timeout', '20')
    assert done.returncode == 0, done.stdout + done.stderr
    document = yaml.safe_load(done.stdout)
    assert document['complete'] is True and document['fraction'] == 1.0
    reached = forward_kinematics(planar_chain([1.0, 1.0, 1.0]),
                                 document['final_positions'])[:2, 3]
    assert np.linalg.norm(reached - [1.0, 2.0]) < 1e-5
    assert document['points'] == int(document['status']['points'])
    waypoints.write_text('x,y\n4.0,0.0\n')
    partial = _ik_request('--path', str(waypoints), '--timeout', '20')
    assert partial.returncode == 1
    assert 0.0 < yaml.safe_load(partial.stdout)['fraction'] < 1.0
    waypoints.write_text('a,b\n1,2\n')
    bad = _ik_request('--path', str(waypoints))
    assert bad.returncode == 2 and 'header' in bad.stderr


def _requests_for_the_ur5():
    """One request of each kind, each with a stamp of its own, reachable by the UR5."""
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Path as PathMessage
    goal = yaml.safe_load((EXAMPLES / 'goal_pose_ur5.yaml').read_text())['pose']
    point = PointStamped()
    point.point.x, point.point.y, point.point.z = (goal['position'][k] for k in 'xyz')
    pose = PoseStamped()
    for k in 'xyz':
        setattr(pose.pose.position, k, goal['position'][k])
    for k in 'xyzw':
        setattr(pose.pose.orientation, k, goal['orientation'][k])
    path = PathMessage()
    for dz in (0.0, 0.05):
        waypoint = PoseStamped()
        waypoint.pose = type(pose.pose)()
        waypoint.pose.position.x = pose.pose.position.x
        waypoint.pose.position.y = pose.pose.position.y
        waypoint.pose.position.z = pose.pose.position.z + dz
        waypoint.pose.orientation = pose.pose.orientation
        path.poses.append(waypoint)
    return [('goal', point, 'solution'), ('goal_pose', pose, 'solution'),
            ('goal_path', path, 'trajectory')]


def test_a_resent_request_is_answered_identically_and_solved_once(start_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from ik_node.conversions import stamp_key, status_values
    from ik_node.node import topic_qos
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    start_node('--params-file', str(EXAMPLES / 'ur5.yaml'))
    statuses, answers, reports = [], {'solution': [], 'trajectory': []}, []
    subscriptions = [
        ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append, topic_qos()),
        ros_node.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)]
    for topic, kind in (('solution', JointState), ('trajectory', JointTrajectory)):
        subscriptions.append(ros_node.create_subscription(
            kind, topic, answers[topic].append, topic_qos(), raw=True))
    publishers = []
    try:
        stamp = 1_700_000_000_000_000_000
        ends = []
        for topic, message, answer_topic in _requests_for_the_ur5():
            publisher = ros_node.create_publisher(type(message), topic, topic_qos())
            publishers.append(publisher)
            assert spin_until(ros_node, lambda: publisher.get_subscription_count() > 0, 20)
            stamp += 1_000_000
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 10**9)
            key = stamp_key(message.header.stamp)

            def mine(key=key):
                return [s for s in statuses if status_values(s).get('goal_stamp') == key]
            publisher.publish(message)
            assert spin_until(ros_node, lambda: mine(), 20), topic
            for _ in range(2):
                publisher.publish(message)
            assert spin_until(ros_node, lambda: len(mine()) == 3, 20), topic
            spin_until(ros_node, lambda: False, 0.3)  # nothing more may come for it
            values = [status_values(s) for s in mine()]
            assert len(values) == 3 and values[0]['converged'] == 'true', values[0]
            assert [v.pop('request') for v in values] == ['new', 'repeat', 'repeat'], topic
            assert values[0] == values[1] == values[2]
            kind = JointState if answer_topic == 'solution' else JointTrajectory
            mine_answers = [data for data in answers[answer_topic]
                            if stamp_key(deserialize_message(data, kind).header.stamp) == key]
            assert len(mine_answers) == 3 and len(set(mine_answers)) == 1, topic
            answer = deserialize_message(mine_answers[0], kind)
            ends.append(answer.position if kind is JointState else answer.points[-1].positions)
        # The 6 copies are counted (and any copies of start_node's probes), each in the
        # report of the second it came in; one solve each: 3 served since start (the
        # probes are refused, not served).

        def repeats():
            return sum(int(status_values(r.status[0])['requests_repeated']) for r in reports)
        assert spin_until(ros_node, lambda: repeats() >= 6, 10), repeats()
        assert status_values(reports[-1].status[0])['goals_served_total'] == '3'
        # A fresh path starts where the first answer to the last path ended: the state
        # moved once, not once a copy.
        from ik_node.client import IKClient
        waypoints = [[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                     for p in _requests_for_the_ur5()[2][1].poses]
        again = IKClient(ros_node).solve_path(waypoints[::-1], timeout=20.0)
        assert again.complete and again.values['request'] == 'new'
        np.testing.assert_allclose(again.trajectory.points[0].positions, ends[2])
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
        for publisher in publishers:
            ros_node.destroy_publisher(publisher)


def test_a_reused_stamp_with_other_content_is_solved_as_new(start_node, ros_node):
    from ik_node.conversions import time_from_nanoseconds
    _, client = start_node()
    future = client.solve_async([1.2, 0.8])
    assert spin_until(ros_node, future.done, 20)
    first = future.result()
    assert first.converged and first.values['request'] == 'new'
    # Another client that reads the same clock sends the same stamp for another goal.
    other = IKClient(ros_node)
    stamp = time_from_nanoseconds(int(future.key.replace('.', '')))
    other._fresh_stamp = lambda: stamp
    second = other.solve([1.5, 0.3], timeout=10.0)
    assert second.converged and second.values['request'] == 'stamp_reused'
    reached = forward_kinematics(planar_chain([1.0, 1.0, 1.0]),
                                 np.array(second.solution.position))[:2, 3]
    assert np.linalg.norm(reached - [1.5, 0.3]) < 1e-5


@pytest.mark.parametrize('kind', ['goal', 'path'])
def test_the_clients_resends_to_a_stalled_node_are_solved_once(start_node, ros_node, kind,
                                                               monkeypatch):
    import signal
    import threading
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    import ik_node.client
    from ik_node.conversions import status_values
    # Resends every 2 s, as with the default 3 in 8 s, but for 24 s: on a machine busy
    # with a compile and two other suites the path's answer had not come 5.5 s after the
    # node went on (0.4 s on a quiet one, 0.1 s beside four busy loops), past the 8 s.
    monkeypatch.setattr(ik_node.client, 'MAX_RESENDS', 11)
    MAX_RESENDS = ik_node.client.MAX_RESENDS
    process, client = start_node()
    statuses, reports = [], []
    subscriptions = [
        ros_node.create_subscription(DiagnosticStatus, 'status', statuses.append, 100),
        ros_node.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)]
    # The node is stopped (SIGSTOP) for 2.5 s from just before the request is sent: the
    # client's first resend (every 2 s) reaches a node still busy with the first copy, or
    # one that has just answered it.
    stopped = threading.Event()

    def stall():
        process.process.send_signal(signal.SIGSTOP)
        stopped.set()
        try:
            time.sleep(2.5)
        finally:
            process.process.send_signal(signal.SIGCONT)
    staller = threading.Thread(target=stall)
    publisher = client._point_publisher if kind == 'goal' else client._path_publisher
    publish, sent = publisher.publish, []

    def counted(message):
        sent.append(message)
        publish(message)
    publisher.publish = counted
    staller.start()
    stopped.wait()
    if kind == 'goal':
        answer = client.solve([1.2, 0.8], timeout=24.0)
    else:
        answer = client.solve_path([[2.0, 1.0], [1.0, 2.0]], timeout=24.0)
    staller.join()
    try:
        assert 2 <= len(sent) <= 1 + MAX_RESENDS
        key = answer.values['goal_stamp']
        assert answer.values['converged'] == 'true' and answer.values['request'] == 'new'
        # Every copy reached the node and was counted, none was solved: served once.

        def copies():
            return sum(int(status_values(r.status[0])['requests_repeated']) +
                       int(status_values(r.status[0])['resends_in_flight']) for r in reports)
        assert spin_until(ros_node, lambda: copies() >= len(sent) - 1, 10), copies()
        spin_until(ros_node, lambda: False, 1.2)
        assert status_values(reports[-1].status[0])['goals_served_total'] == '1'
        mine = [status_values(s) for s in statuses if status_values(s)['goal_stamp'] == key]
        assert [v['request'] for v in mine].count('new') == 1
        assert {v['request'] for v in mine} <= {'new', 'repeat'}
    finally:
        for subscription in subscriptions:
            ros_node.destroy_subscription(subscription)
