"""Service-style requests: the IKClient class and the ik_request command, end to end."""

import os
from pathlib import Path
import subprocess
import sys

from conftest import EXAMPLES, spin_until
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
    env = dict(os.environ, ROS_DOMAIN_ID=str((int(os.environ['ROS_DOMAIN_ID']) + 50) % 101))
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
