"""The offline solve command end to end on files: answers, batch sizes, bad input."""

import csv
import io
from pathlib import Path
import subprocess
import sys

from conftest import EXAMPLES, free_configurations, PANDA_URDF
from ik_node.cli import main
from ik_node.core import chain_from_urdf_file, forward_kinematics, matrix_to_quaternion
import numpy as np
import pytest


def _run(*args):
    """Run the command as a user would: python -m ik_node."""
    return subprocess.run([sys.executable, '-m', 'ik_node', *map(str, args)],
                          capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).parent)


def _rows(text):
    return list(csv.DictReader(io.StringIO(text)))


def _write_panda_goals(path, rng, count):
    # Tool poses of configurations free of collision: each goal has an answer to give.
    chain, configurations = free_configurations(EXAMPLES / 'panda.yaml', rng, count)
    tool = forward_kinematics(chain, configurations)
    goals = np.hstack([tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])])
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        writer.writerow(['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw'])
        writer.writerows(goals.tolist())
    return chain, goals


def test_warm_fills_the_kernel_cache():
    done = _run('warm')
    assert done.returncode == 0 and 'solver kernels' in done.stderr, done.stderr


def test_planar_example_file(tmp_path):
    out = tmp_path / 'out.csv'
    done = _run('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals',
                EXAMPLES / 'goals_planar3.csv', '--out', out)
    assert done.returncode == 0, done.stderr
    rows = _rows(out.read_text())
    assert list(rows[0]) == ['converged', 'iterations', 'position_error', 'orientation_error',
                             'joint1', 'joint2', 'joint3']
    assert [row['converged'] for row in rows] == ['true'] * 4 + ['false']
    assert float(rows[4]['position_error']) == pytest.approx(2.0, abs=0.05)


def test_panda_pose_file_with_seeds_and_every_batch_size(tmp_path, rng):
    goals_path = tmp_path / 'goals.csv'
    chain, goals = _write_panda_goals(goals_path, rng, 30)
    seeds_path = tmp_path / 'seeds.csv'
    seeds = chain.random_configurations(rng, 30)
    with open(seeds_path, 'w', newline='') as stream:
        writer = csv.writer(stream)
        # Columns in another order than the chain's: matched by name.
        names = list(reversed(chain.joint_names))
        writer.writerow(names)
        writer.writerows(seeds[:, ::-1].tolist())
    outputs = []
    for batch_size in (1, 7, 4096):
        done = _run('solve', '--params', EXAMPLES / 'panda.yaml', '--goals', goals_path,
                    '--seeds', seeds_path, '--batch-size', batch_size)
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout)
    assert outputs[0] == outputs[1] == outputs[2]
    rows = _rows(outputs[0])
    assert len(rows) == 30 and all(row['converged'] == 'true' for row in rows)
    answers = np.array([[float(row[name]) for name in chain.joint_names] for row in rows])
    reached = forward_kinematics(chain, answers)
    assert np.abs(reached[:, :3, 3] - goals[:, :3]).max() < 1e-5
    assert chain.within_limits(answers).all()


def test_method_override_and_position_goals(tmp_path):
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y,z\n0.4,0.1,0.5\n0.3,-0.2,0.6\n')
    done = _run('solve', '--params', EXAMPLES / 'ur5.yaml', '--goals', goals,
                '--method', 'svd')
    assert done.returncode == 0, done.stderr
    assert all(row['converged'] == 'true' for row in _rows(done.stdout))


@pytest.mark.parametrize('goals_text, params, fragment', [
    ('x,y\n1,1\n', 'missing.yaml', 'cannot read parameter file'),
    ('a,b\n1,1\n', 'planar3.yaml', 'header a,b does not fit this chain; expected x,y'),
    ('x,y\n1,nan\n', 'planar3.yaml', 'data row 1 is not finite'),
    ('x,y\n1,1\n2,oops\n', 'planar3.yaml', 'data row 2 must hold 2 numbers'),
    ('x,y,z\n1,1,1\n', 'planar3.yaml', 'expected x,y'),
])
def test_bad_input_is_one_line_and_a_nonzero_exit(tmp_path, goals_text, params, fragment):
    goals = tmp_path / 'g.csv'
    goals.write_text(goals_text)
    params_path = EXAMPLES / params if params != 'missing.yaml' else tmp_path / params
    done = _run('solve', '--params', params_path, '--goals', goals)
    assert done.returncode == 2
    assert 'Traceback' not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], done.stderr


def test_unknown_link_and_method_and_missing_goals(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('ik_node:\n  ros__parameters:\n    urdf_file: package://ik_node/robots/'
                      'panda.urdf\n    base_link: panda_link0\n    tip_link: gripper\n')
    goals = tmp_path / 'g.csv'
    goals.write_text('x,y,z\n0.4,0.1,0.5\n')
    assert main(['solve', '--params', str(params), '--goals', str(goals)]) == 2
    assert "tip_link 'gripper' is not a link" in capsys.readouterr().err
    assert main(['solve', '--params', str(EXAMPLES / 'planar3.yaml'), '--goals',
                 str(tmp_path / 'none.csv')]) == 2
    assert 'No such file or directory' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['solve', '--params', str(params), '--goals', str(goals), '--method', 'newton'])


def test_progress_bar_only_on_a_terminal(tmp_path):
    import os
    import pty
    main_fd, terminal = pty.openpty()
    try:
        done = subprocess.run([sys.executable, '-m', 'ik_node', 'solve', '--params',
                               str(EXAMPLES / 'planar3.yaml'), '--goals',
                               str(EXAMPLES / 'goals_planar3.csv'), '--out',
                               str(tmp_path / 'o.csv')], stderr=terminal, timeout=120)
        os.close(terminal)
        terminal = None
        shown = b''
        while True:
            try:
                chunk = os.read(main_fd, 4096)
            except OSError:
                break
            if not chunk:
                break
            shown += chunk
    finally:
        if terminal is not None:
            os.close(terminal)
        os.close(main_fd)
    assert done.returncode == 0
    assert b'5/5 goals' in shown
    # Without a terminal (as in every other test here) stderr stays empty.
    quiet = _run('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals',
                 EXAMPLES / 'goals_planar3.csv', '--out', tmp_path / 'o2.csv')
    assert quiet.returncode == 0 and quiet.stderr == ''


def test_binary_goal_file_is_one_line_too(tmp_path):
    goals = tmp_path / 'g.csv'
    goals.write_bytes(b'x,y\n\xff\xfe\x00\x01\n')
    done = _run('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals', goals)
    assert done.returncode == 2 and 'Traceback' not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_seed_file_without_a_joint_column(tmp_path):
    seeds = tmp_path / 's.csv'
    seeds.write_text('joint1,joint2\n0,0\n')
    done = _run('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals',
                EXAMPLES / 'goals_planar3.csv', '--seeds', seeds)
    assert done.returncode == 2 and 'lacks joint column(s) joint3' in done.stderr


# --- python -m ik_node path --------------------------------------------------------------

def test_path_command_writes_a_timed_trajectory(tmp_path):
    out = tmp_path / 'trajectory.csv'
    done = _run('path', '--params', EXAMPLES / 'panda.yaml', '--waypoints',
                EXAMPLES / 'panda_line_path.yaml', '--out', out)
    assert done.returncode == 0, done.stderr
    assert 'fraction 1,' in done.stderr and 'reason complete' in done.stderr
    rows = _rows(out.read_text())
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    times = np.array([float(row['time_from_start']) for row in rows])
    positions = np.array([[float(row[name]) for name in chain.joint_names] for row in rows])
    velocities = np.array([[float(row[f'{name}_velocity']) for name in chain.joint_names]
                           for row in rows])
    accelerations = np.array([[float(row[f'{name}_acceleration']) for name in chain.joint_names]
                              for row in rows])
    assert times[0] == 0.0 and np.all(np.diff(times) > 0.0)
    np.testing.assert_array_equal(velocities[[0, -1]], 0.0)
    assert np.all(np.abs(velocities) <= chain.velocity_limits)
    # panda.yaml's path_max_acceleration.
    assert np.all(np.abs(accelerations) <= 2.0 * (1 + 1e-9)) and np.abs(accelerations).max() > 1
    # The start is initial_positions (here the middle of the ranges); the end the last
    # waypoint of the example: (0.307, 0.1, 0.59), hand down.
    np.testing.assert_allclose(positions[0], chain.middle_configuration())
    tool = forward_kinematics(chain, positions[-1])
    np.testing.assert_allclose(tool[:3, 3], [0.307, 0.1, 0.59], atol=1e-5)
    assert np.abs(np.diff(positions, axis=0)).max() <= 0.2


def test_path_command_exit_status_says_whether_the_path_was_achieved(tmp_path):
    waypoints = tmp_path / 'waypoints.csv'
    waypoints.write_text('x,y\n2.0,0.0\n4.0,0.0\n')
    seed = tmp_path / 'seed.csv'
    seed.write_text('joint3,joint1,joint2\n0.2,0.3,-0.3\n')
    out = tmp_path / 'out.csv'
    done = _run('path', '--params', EXAMPLES / 'planar3.yaml', '--waypoints', waypoints,
                '--seed', seed, '--out', out)
    assert done.returncode == 1, done.stderr
    assert 'reason unreachable' in done.stderr
    fraction = float(done.stderr.split('fraction ')[1].split(',')[0])
    assert 0.5 < fraction < 1.0
    first = _rows(out.read_text())[0]
    assert [float(first[f'joint{i}']) for i in (1, 2, 3)] == [0.3, -0.3, 0.2]


@pytest.mark.parametrize('content, words', [
    ('x,y,z\n1,1,0\n', 'a planar chain takes waypoints with header x,y'),
    ('x,y\n1,nan\n', 'data row 1 is not finite'),
    ('x,y\n', 'has no waypoints'),
    ('x,q\n1,2\n', 'header x,q must be'),
])
def test_path_command_refuses_bad_waypoints(tmp_path, content, words):
    waypoints = tmp_path / 'waypoints.csv'
    waypoints.write_text(content)
    done = _run('path', '--params', EXAMPLES / 'planar3.yaml', '--waypoints', waypoints)
    assert done.returncode == 2 and words in done.stderr, done.stderr
    assert done.stdout == ''


def test_path_command_refuses_to_overwrite_its_waypoints(tmp_path):
    waypoints = tmp_path / 'waypoints.csv'
    waypoints.write_text('x,y\n2.0,1.0\n')
    done = _run('path', '--params', EXAMPLES / 'planar3.yaml', '--waypoints', waypoints,
                '--out', waypoints)
    assert done.returncode == 2 and 'is the --waypoints file' in done.stderr
    assert waypoints.read_text() == 'x,y\n2.0,1.0\n'


def test_path_command_refuses_a_yaml_alias_bomb(tmp_path):
    waypoints = tmp_path / 'bomb.yaml'
    waypoints.write_text('a: &a [1, 1]\nb: &b [*a, *a]\nposes: [*b, *b]\n')
    done = _run('path', '--params', EXAMPLES / 'planar3.yaml', '--waypoints', waypoints)
    assert done.returncode == 2 and 'alias' in done.stderr


def test_fast_and_careful_reading_give_the_same_answers_as_csv_row_by_row(tmp_path):
    # Blocks of plain decimals take the fast road; quotes, blank lines, CRLF, spaces and
    # exponents the careful one; the output must be what csv.writer wrote row by row.
    import csv as csv_module
    from ik_node.core.limits import parse_decimal
    from ik_node.params import build_config, read_parameter_file
    lines = ['1.5,1.0', ' 1.2 , 0.5 ', '"1.0",1.0', '', '1e0,5e-1', '+1.1,-0.2', '.9,1.',
             '1.4,1.0', '0.3,2.0', '1.0,1.0']
    goals = tmp_path / 'g.csv'
    goals.write_bytes(('x,y\r\n' + '\r\n'.join(lines) + '\r\n').encode())
    done = _run('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals', goals,
                '--batch-size', 3)
    assert done.returncode == 0, done.stderr
    config = build_config(read_parameter_file(EXAMPLES / 'planar3.yaml'), base_dir=EXAMPLES)
    rows = [row for row in csv_module.reader(io.StringIO('\n'.join(lines))) if row]
    result = config.solver.solve_batch(
        np.array([[parse_decimal(cell) for cell in row] for row in rows]),
        seeds=config.initial_positions)
    expected = io.StringIO()
    writer = csv_module.writer(expected, lineterminator='\n')
    writer.writerow(['converged', 'iterations', 'position_error', 'orientation_error',
                     *config.chain.joint_names])
    for index in range(len(result)):
        writer.writerow(['true' if result.converged[index] else 'false',
                         int(result.iterations[index]), repr(float(result.position_error[index])),
                         repr(float(result.orientation_error[index])),
                         *(repr(float(v)) for v in result.positions[index])])
    assert done.stdout == expected.getvalue()
