"""
Hostile input, case by case: every one answered with a clear, bounded error, nothing lost.

Each test reproduces one way a message, file or parameter used to kill, hang or mislead
ik_node (issue 6), with real processes where the failure was in one.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

from conftest import EXAMPLES, PANDA_URDF
from ik_node.core import (chain_from_urdf, chain_from_urdf_file, ChainError, forward_kinematics,
                          GoalError, planar_chain, quaternion_to_matrix, rotation_error, Solver,
                          URDFError)
from ik_node.core.limits import MAX_ECHO, MAX_GOAL_MAGNITUDE, MAX_JOINTS
from ik_node.params import build_config, ParameterError, read_parameter_file
import numpy as np
import pytest


def _urdf(joints, links=('a', 'b', 'c')):
    body = ''.join(f'<link name="{link}"/>' for link in links)
    return f'<robot name="r">{body}{joints}</robot>'


def _joint(name, parent, child, extra=''):
    name_attribute = '' if name is None else f' name="{name}"'
    return (f'<joint{name_attribute} type="continuous"><parent link="{parent}"/>'
            f'<child link="{child}"/>{extra}</joint>')


# --- goals of any magnitude -------------------------------------------------------------

@pytest.mark.parametrize('goal', [[1e300, 0.0], [1.5e154, 0.0], [-2e6, 1.0]])
def test_huge_goals_are_refused_by_single_and_batch_solves(goal):
    solver = Solver(planar_chain([1.0, 1.0, 1.0]))
    with pytest.raises(GoalError, match='out of range'):
        solver.solve(goal)
    with pytest.raises(GoalError, match='goal position 1 is out of range'):
        solver.solve_batch([[1.0, 1.0], goal])


def test_goal_at_the_magnitude_limit_is_an_honest_failure():
    result = Solver(planar_chain([1.0, 1.0, 1.0])).solve([MAX_GOAL_MAGNITUDE, 0.0])
    assert not result.converged
    assert np.all(np.isfinite(result.positions))
    assert result.position_error == pytest.approx(MAX_GOAL_MAGNITUDE - 3.0)


@pytest.mark.parametrize('scale', [1e200, 1e-200, 1e300])
def test_quaternions_of_any_finite_size_mean_their_direction(scale):
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    tool = forward_kinematics(chain, chain.middle_configuration() + 0.2)
    # (1, 0, 0, 0) scaled: a half turn about x.
    result = Solver(chain).solve(tool[:3, 3], [scale, 0.0, 0.0, 0.0])
    reached = forward_kinematics(chain, result.positions)[:3, :3]
    goal = quaternion_to_matrix(np.array([1.0, 0.0, 0.0, 0.0]))
    angle = np.linalg.norm(rotation_error(reached[None], goal[None])[0])
    assert angle == pytest.approx(result.orientation_error, abs=1e-12)
    if result.converged:
        assert angle < 1e-4


def test_huge_urdf_origin_is_refused():
    text = _urdf(_joint('j', 'a', 'b', '<origin xyz="1e300 0 0"/>'), ('a', 'b'))
    with pytest.raises(URDFError, match='origin xyz of joint'):
        chain_from_urdf(text, 'a', 'b')


# --- URDF graphs that are not trees ------------------------------------------------------

@pytest.mark.parametrize('joints, fragment', [
    (_joint('j1', 'a', 'b') + _joint('j2', 'b', 'a'), 'form a cycle'),
    (_joint('j1', 'b', 'b'), 'form a cycle'),
    (_joint('j1', 'a', 'b') + _joint('j2', 'c', 'b'), "link 'b' is the child of two joints"),
    (_joint('j2', 'c', 'b') + _joint('j1', 'a', 'b'), "link 'b' is the child of two joints"),
    (_joint(None, 'a', 'b'), 'joint number 1 of the URDF has no name'),
    ('<joint name="j" type="continuous"><parent/><child link="b"/></joint>',
     'needs <parent link'),
])
def test_urdfs_that_are_not_trees_are_refused_at_once(joints, fragment):
    start = time.monotonic()
    with pytest.raises(URDFError, match=fragment):
        chain_from_urdf(_urdf(joints), 'c', 'b')
    assert time.monotonic() - start < 5.0


def test_urdf_numbers_are_plain_decimals():
    for text in ('1_2e-1 0 0', 'nan 0 1', '0 0 ０'):
        with pytest.raises(URDFError, match='axis of joint'):
            chain_from_urdf(_urdf(_joint('j', 'a', 'b', f'<axis xyz="{text}"/>'), ('a', 'b')),
                            'a', 'b')


def test_error_messages_echo_at_most_a_bounded_part_of_the_input():
    axis = '1 ' * 5_000_000
    with pytest.raises(URDFError) as error:
        chain_from_urdf(_urdf(_joint('j', 'a', 'b', f'<axis xyz="{axis}"/>'), ('a', 'b')),
                        'a', 'b')
    assert len(str(error.value)) < 3 * MAX_ECHO and '10000002 characters)' in str(error.value)
    links = [f'l{i}' for i in range(100_000)]
    with pytest.raises(URDFError) as error:
        chain_from_urdf(_urdf('', links), 'l0', 'gripper')
    assert len(str(error.value)) < 4 * MAX_ECHO


# --- files that are not files ------------------------------------------------------------

@pytest.mark.parametrize('path, fragment', [
    ('/dev/zero', 'not a regular file'),
    ('/proc/self', 'not a regular file'),
])
def test_urdf_files_must_be_regular(path, fragment):
    with pytest.raises(URDFError, match=fragment):
        chain_from_urdf_file(path, 'a', 'b')


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / 'robot.urdf'
    os.mkfifo(fifo)
    start = time.monotonic()
    with pytest.raises(URDFError, match='not a regular file'):
        chain_from_urdf_file(fifo, 'a', 'b')
    with pytest.raises(ParameterError, match='not a regular file'):
        read_parameter_file(fifo)
    assert time.monotonic() - start < 5.0


def test_a_file_over_the_size_limit_is_refused(tmp_path, monkeypatch):
    import ik_node.core.limits as limits
    big = tmp_path / 'big.urdf'
    big.write_text(PANDA_URDF.read_text())
    monkeypatch.setattr(limits.read_text_file, '__defaults__', (1000,))
    with pytest.raises(URDFError, match='larger than the limit of 1000 bytes'):
        chain_from_urdf_file(big, 'panda_link0', 'panda_hand')


def test_a_50_megabyte_urdf_with_inlined_meshes_is_read(tmp_path):
    mesh = '<!-- ' + 'v 0.1 0.2 0.3\n' * 3_500_000 + ' -->'
    text = PANDA_URDF.read_text().replace('</robot>', mesh + '</robot>')
    path = tmp_path / 'big.urdf'
    path.write_text(text)
    assert path.stat().st_size > 48_000_000
    assert chain_from_urdf_file(path, 'panda_link0', 'panda_hand').dof == 7


# --- parameters --------------------------------------------------------------------------

def test_a_yaml_alias_bomb_is_refused_at_once(tmp_path):
    lines = ['a0: &a0 [x, x, x, x, x, x, x, x, x]']
    lines += [f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']' for i in range(1, 10)]
    bomb = tmp_path / 'bomb.yaml'
    bomb.write_text('\n'.join(lines) + '\nik_node:\n  ros__parameters:\n    joint_names: *a9\n')
    start = time.monotonic()
    with pytest.raises(ParameterError, match='aliases are not supported') as error:
        read_parameter_file(bomb)
    assert time.monotonic() - start < 5.0 and len(str(error.value)) < 400


def test_ros_parameters_must_be_a_mapping(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('ik_node:\n  ros__parameters: [1, 2]\n')
    with pytest.raises(ParameterError, match='needs ros__parameters: a mapping'):
        read_parameter_file(path)
    for section in ('ik_node:\n  method: svd\n', 'ik_node: 5\n'):
        path.write_text(section)
        with pytest.raises(ParameterError, match="section 'ik_node' of .* has no ros__parameters"):
            read_parameter_file(path)


def test_a_million_links_are_refused_fast():
    start = time.monotonic()
    with pytest.raises(ParameterError, match=f'at most {MAX_JOINTS} joints'):
        build_config({'link_lengths': [0.1] * 1_000_000})
    assert time.monotonic() - start < 5.0
    assert build_config({'link_lengths': [0.01] * 100}).chain.dof == 100


def test_an_integer_for_a_double_is_refused_as_the_node_refuses_it():
    with pytest.raises(ParameterError, match="'timeout' must be a double: write 1.0, not 1"):
        build_config({'timeout': 1})


def test_link_vector_chain_over_the_joint_limit():
    from ik_node.core import link_vector_chain
    with pytest.raises(ChainError, match='over the limit'):
        link_vector_chain(np.ones((MAX_JOINTS + 1, 2)))


# --- the offline command -----------------------------------------------------------------

def _solve(*args):
    return subprocess.run([sys.executable, '-m', 'ik_node', 'solve', *map(str, args)],
                          capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).parent)


def _one_error_line(done, fragment):
    assert done.returncode == 2, done
    assert 'Traceback' not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], done.stderr


def test_cli_refuses_to_write_over_its_goals(tmp_path):
    goals = tmp_path / 'goals.csv'
    text = 'x,y\n' + '1.0,1.0\n' * 200_000
    goals.write_text(text)
    done = _solve('--params', EXAMPLES / 'planar3.yaml', '--goals', goals, '--out', goals)
    _one_error_line(done, 'is the --goals file')
    assert goals.read_text() == text


@pytest.mark.parametrize('goals_text, seeds_text, params_text, fragment', [
    ('x,y\n1,1\n', 'joint1,joint2,joint3\n0,0\n', None, 'seed row 1 has 2 cells for 3'),
    ('x,y\n1,1\n', None, 'ik_node:\n  ros__parameters: [1, 2]\n', 'a mapping'),
    ('x,y\n1_2e-1,1\n', None, None, 'plain decimals'),
    ('x,y\n1,1\n', None, 'ik_node:\n  ros__parameters:\n    timeout: 1\n', 'write 1.0'),
    ('x,y\n1e300,1\n', None, None, 'out of range'),
])
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, goals_text, seeds_text, params_text,
                                              fragment):
    goals = tmp_path / 'g.csv'
    goals.write_text(goals_text)
    params = EXAMPLES / 'planar3.yaml'
    if params_text:
        params = tmp_path / 'p.yaml'
        params.write_text(params_text)
    extra = []
    if seeds_text:
        (tmp_path / 's.csv').write_text(seeds_text)
        extra = ['--seeds', tmp_path / 's.csv']
    _one_error_line(_solve('--params', params, '--goals', goals, *extra), fragment)


def test_cli_reads_a_byte_order_mark_before_the_header(tmp_path):
    goals = tmp_path / 'g.csv'
    goals.write_bytes(b'\xef\xbb\xbfx,y\n1.2,0.8\n')
    done = _solve('--params', EXAMPLES / 'planar3.yaml', '--goals', goals)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[1].startswith('true')


def test_cli_write_errors_name_the_file(tmp_path):
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y\n1.2,0.8\n')
    done = _solve('--params', EXAMPLES / 'planar3.yaml', '--goals', goals, '--out',
                  '/proc/version')
    assert done.returncode == 2 and '/proc/version' in done.stderr, done.stderr
    assert 'Traceback' not in done.stderr


def test_cli_batch_size_is_bounded(tmp_path):
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y\n1.2,0.8\n')
    done = _solve('--params', EXAMPLES / 'planar3.yaml', '--goals', goals, '--batch-size',
                  10 ** 12)
    _one_error_line(done, '--batch-size must be within 1 .. 100000')


def test_cli_cyclic_urdf_ends_at_once(tmp_path):
    urdf = tmp_path / 'cycle.urdf'
    urdf.write_text(_urdf(_joint('j1', 'a', 'b') + _joint('j2', 'b', 'a')))
    params = tmp_path / 'p.yaml'
    params.write_text(f'ik_node:\n  ros__parameters:\n    urdf_file: {urdf}\n'
                      f'    base_link: c\n    tip_link: b\n')
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y,z\n0,0,0\n')
    _one_error_line(_solve('--params', params, '--goals', goals), 'form a cycle')


def test_cli_reads_no_more_of_dev_zero_than_the_limit(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('ik_node:\n  ros__parameters:\n    urdf_file: /dev/zero\n'
                      '    base_link: a\n    tip_link: b\n')
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y,z\n0,0,0\n')
    _one_error_line(_solve('--params', params, '--goals', goals), 'not a regular file')
