"""Which answer: nearest, centered, manipulability and first, and every answer of a goal."""

import dataclasses
import math
import subprocess
import sys

from conftest import build_chain, EXAMPLES, ROBOTS
from ik_node.core import (forward_kinematics, GoalError, joint_frames, kinematics,
                          matrix_to_quaternion, PREFERENCES, SettingsError, Solver,
                          SolverSettings)
from ik_node.core import kernel
from ik_node.core.kernel import newton, preferences
import numpy as np
import pytest

ROOT = ROBOTS.parent


def _offset_goals(chain, rng, count, largest=(0.05, 1.0)):
    """Return (seeds, known answers, positions, quaternions): each known near its seed."""
    seeds, known = [], []
    while len(seeds) < count:
        seed = chain.random_configurations(rng, 1)[0]
        offset = rng.uniform(-1.0, 1.0, chain.dof)
        offset *= rng.uniform(*largest) / np.abs(offset).max()
        if chain.within_limits(seed + offset):
            seeds.append(seed)
            known.append(seed + offset)
    seeds, known = np.array(seeds), np.array(known)
    tool = forward_kinematics(chain, known)
    return seeds, known, tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])


def _solver(name, prefer, **settings):
    return Solver(build_chain(name), SolverSettings(prefer=prefer, **settings))


def _margin(chain, q):
    return np.min(np.minimum(q - chain.lower, chain.upper - q) / (chain.upper - chain.lower),
                  axis=-1)


def _manipulability(chain, q, rows=6):
    jacobians = kinematics(chain, q)[1][..., :rows, :]
    return np.sqrt(np.linalg.det(jacobians @ np.swapaxes(jacobians, -1, -2)))


def test_nearest_is_the_default_and_a_bad_preference_is_refused():
    assert SolverSettings().prefer == 'nearest'
    with pytest.raises(SettingsError, match="unknown prefer 'closest'.*nearest, centered"):
        SolverSettings(prefer='closest')


@pytest.mark.parametrize('name', ['panda', 'ur5'])
def test_nearest_answers_no_farther_than_a_known_near_answer(name, rng):
    seeds, known, positions, quaternions = _offset_goals(build_chain(name), rng, 60)
    nearest, first = _solver(name, 'nearest'), _solver(name, 'first')
    known_change = np.abs(known - seeds).max(axis=1)
    changes = {}
    for solver in (nearest, first):
        results = [solver.solve(p, q, s) for p, q, s in zip(positions, quaternions, seeds)]
        assert all(r.converged for r in results)
        changes[solver.settings.prefer] = np.array(
            [np.abs(r.positions - s).max() for r, s in zip(results, seeds)])
        # The status value is the answer's largest joint change, measured here anew.
        assert np.allclose([r.preference_value for r in results],
                           changes[solver.settings.prefer])
        assert {r.preference_measure for r in results} == {'joint_change'}
    no_farther = changes['nearest'] <= known_change + 1e-3
    assert no_farther.mean() >= 0.9, (no_farther.mean(), changes['nearest'] - known_change)
    assert changes['nearest'].mean() <= changes['first'].mean() + 1e-9


def test_nearest_turns_a_full_turn_joint_to_the_copy_nearest_the_seed():
    """The UR5's joints span +-2 pi: q and q - 2 pi are the same pose, one of them far."""
    chain = build_chain('ur5')
    seed = np.array([2.5, -1.2, 1.0, -1.4, 1.6, 3.0])
    goal_configuration = seed + 0.05
    tool = forward_kinematics(chain, goal_configuration)
    # Started from the far copy of every full-turn joint, first keeps the far copy.
    far = np.where(chain.upper - chain.lower >= 2 * math.pi, seed - 2 * math.pi, seed)
    far = np.clip(far, chain.lower, chain.upper)
    quaternion = matrix_to_quaternion(tool[:3, :3])
    answer = _solver('ur5', 'nearest').solve(tool[:3, 3], quaternion, far)
    assert answer.converged
    # Nearest of the copies to the seed it was given (far), within the limits.
    wrapped = chain.upper - chain.lower >= 2 * math.pi
    for j in np.flatnonzero(wrapped):
        copies = answer.positions[j] + 2 * math.pi * np.arange(-2, 3)
        copies = copies[(copies >= chain.lower[j]) & (copies <= chain.upper[j])]
        assert abs(answer.positions[j] - far[j]) <= np.abs(copies - far[j]).min() + 1e-12


def test_centered_and_manipulability_improve_their_measure_over_first(rng):
    chain = build_chain('panda')
    q = chain.random_configurations(rng, 25)
    tool = forward_kinematics(chain, q)
    positions, quaternions = tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])
    answers = {}
    for prefer in ('first', 'centered', 'manipulability'):
        solver = _solver('panda', prefer)
        results = [solver.solve(p, o) for p, o in zip(positions, quaternions)]
        assert all(r.converged for r in results)
        answers[prefer] = np.array([r.positions for r in results])
        values = np.array([r.preference_value for r in results])
        if prefer == 'centered':
            assert np.allclose(values, _margin(chain, answers[prefer]))
        if prefer == 'manipulability':
            assert np.allclose(values, _manipulability(chain, answers[prefer]))
    assert _margin(chain, answers['centered']).mean() > \
        1.3 * _margin(chain, answers['first']).mean()
    assert _manipulability(chain, answers['manipulability']).mean() > \
        1.1 * _manipulability(chain, answers['first']).mean()


@pytest.mark.parametrize('name, kind, rows', [('panda', 'pose', 6), ('panda', 'position', 3),
                                              ('vectors3', 'planar', 2)])
def test_the_manipulability_gradient_matches_finite_differences(name, kind, rows, rng):
    chain = build_chain(name)
    code = kernel.GOAL_KINDS[kind]
    axes, prismatic = chain.kernel_arrays[1], chain.kernel_arrays[2]
    for q in chain.random_configurations(rng, 5):
        frames, tip = joint_frames(chain, q)
        pulling = newton.workspace(chain.dof, code)[8]
        preferences._manipulability_gradient(axes, prismatic, frames, tip, code, pulling)
        value = kernel.manipulability(axes, prismatic, frames, tip, code, pulling)
        assert value == pytest.approx(_manipulability(chain, q, rows), rel=1e-9)
        step = 1e-6
        numeric = [(np.log(_manipulability(chain, q + step * e, rows))
                    - np.log(_manipulability(chain, q - step * e, rows))) / (2 * step)
                   for e in np.eye(chain.dof)]
        assert np.allclose(pulling[5], numeric, atol=1e-5 * max(1.0, np.abs(numeric).max()))


@pytest.mark.parametrize('prefer', ['centered', 'manipulability', 'nearest'])
def test_a_batch_answers_every_preference_bit_for_bit_as_single_solves(prefer, rng):
    solver = _solver('panda', prefer, timeout=10.0)
    seeds, _, positions, quaternions = _offset_goals(solver.chain, rng, 20)
    batch = solver.solve_batch(positions, quaternions, seeds)
    for index in range(20):
        single = solver.solve(positions[index], quaternions[index], seeds[index])
        assert np.array_equal(batch[index].positions, single.positions)
        assert batch[index].preference_value == single.preference_value


def _same(a, b, wrapped, tolerance):
    difference = a - b
    difference[wrapped] = (difference[wrapped] + math.pi) % (2 * math.pi) - math.pi
    return np.all(np.abs(difference) < tolerance)


def test_solve_all_finds_distinct_answers_in_order_including_the_known_one(rng):
    solver = _solver('ur5', 'nearest')
    chain = solver.chain
    wrapped = chain.upper - chain.lower >= 2 * math.pi
    for known in chain.random_configurations(rng, 5):
        tool = forward_kinematics(chain, known)
        seed = np.clip(known + 0.3, chain.lower, chain.upper)
        found = solver.solve_all(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), seed)
        assert 1 <= len(found) <= 16 and found.attempts >= len(found)
        # Every answer meets the goal by our own FK, within the limits.
        reached = forward_kinematics(chain, found.positions)
        assert np.abs(reached[:, :3, 3] - tool[:3, 3]).max() < 1e-5
        assert all(chain.within_limits(q) for q in found.positions)
        for i in range(len(found)):
            for k in range(i):
                assert not _same(found.positions[i], found.positions[k], wrapped, 1e-2)
        changes = np.abs(found.positions - seed).max(axis=1)
        # Ordered by the largest change; near-ties by the sum of the changes.
        assert np.all(np.diff(changes) >= -1e-6)
        assert np.allclose(found.preference_values, changes)
        assert any(_same(q, known, wrapped, 1e-2) for q in found.positions)


def test_a_full_answer_list_stays_spread_over_the_answers_found():
    from ik_node.core import kernel
    wrapped = np.zeros(2, dtype=np.bool_)
    seed = np.array([-0.01, 0.0])
    kept, errors = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 0.0]]), np.zeros((3, 2))

    def keep(q):
        return kernel.keep_answer(np.array(q), np.array([0.0, 1e-7, 2e-7]), seed, wrapped,
                                  1e-2, kept, errors, 3)

    # Nearer to the closest kept answer than the closest two are apart: left out.
    assert keep([0.05, 0.0]) == (3, False)
    assert kept.tolist() == [[0.0, 0.0], [0.1, 0.0], [1.0, 0.0]]
    # Farther: it takes the place of one of the closest two; new ground when more than
    # twice as far as they are apart.
    assert keep([1.15, 0.0]) == (3, False)
    assert kept.tolist() == [[0.0, 0.0], [1.15, 0.0], [1.0, 0.0]]
    assert keep([3.0, 0.0]) == (3, True)
    assert kept.tolist() == [[0.0, 0.0], [1.15, 0.0], [3.0, 0.0]]
    np.testing.assert_array_equal(errors[2], [1e-7, 2e-7])
    # The same answer (every joint within 0.01) nearer the seed takes its copy's place.
    assert keep([-0.005, 0.0]) == (3, False)
    assert kept[0].tolist() == [-0.005, 0.0]
    # Not full: a distinct answer is added.
    assert kernel.keep_answer(np.array([5.0, 0.0]), np.zeros(3), seed, wrapped, 1e-2,
                              np.vstack([kept, np.zeros((1, 2))]), np.zeros((4, 2)),
                              3) == (4, True)


def test_solve_all_refuses_bad_input_and_finds_nothing_out_of_reach():
    solver = _solver('panda', 'first')
    with pytest.raises(GoalError, match='budget must be a positive number'):
        solver.solve_all([0.3, 0.0, 0.5], budget=0.0)
    with pytest.raises(GoalError, match='not finite'):
        solver.solve_all([math.nan, 0.0, 0.5])
    nothing = solver.solve_all([5.0, 0.0, 0.5], budget=0.005)
    assert len(nothing) == 0 and nothing.positions.shape == (0, 7)


def test_the_statuses_value_names_follow_the_preference():
    assert PREFERENCES == {'first': 'joint_change', 'nearest': 'joint_change',
                           'centered': 'limit_margin', 'manipulability': 'manipulability'}
    result = _solver('planar3', 'centered').solve([1.0, 1.0])
    assert result.preference == 'centered' and result.preference_measure == 'limit_margin'
    assert dataclasses.replace(result, preference='first').preference_measure == 'joint_change'


def _solutions(*arguments):
    return subprocess.run([sys.executable, '-m', 'ik_node', 'solutions', *arguments],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_the_solutions_command_writes_one_row_per_distinct_answer(tmp_path):
    chain = build_chain('ur5')
    known = np.array([0.3, -1.2, 1.4, -1.5, -1.4, 0.4])
    tool = forward_kinematics(chain, known)
    goal = [*tool[:3, 3], *matrix_to_quaternion(tool[:3, :3])]
    out = tmp_path / 'answers.csv'
    done = _solutions('--params', str(EXAMPLES / 'ur5.yaml'), '--goal',
                      *(repr(float(v)) for v in goal),
                      '--out', str(out))
    assert done.returncode == 0, done.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == ','.join([*chain.joint_names, 'position_error', 'orientation_error',
                                 'joint_change'])
    rows = np.array([[float(v) for v in line.split(',')] for line in lines[1:]])
    assert f'{len(rows)} distinct answers' in done.stderr and len(rows) >= 2
    assert np.abs(forward_kinematics(chain, rows[:, :6])[:, :3, 3] - tool[:3, 3]).max() < 1e-5
    far = _solutions('--params', str(EXAMPLES / 'ur5.yaml'), '--goal', '5', '0', '0',
                     '--timeout', '0.005', '--prefer', 'centered')
    assert far.returncode == 1 and far.stdout.splitlines() == [
        ','.join([*chain.joint_names, 'position_error', 'orientation_error', 'limit_margin'])]
    for arguments, words in ((('--goal', '1', '2'), 'takes 3 or 7 numbers'),
                             (('--goal', 'nan', '0', '0.5'), 'not finite'),
                             (('--goal', '0.4', '0', '0.5', '0', '0', '0', '0'),
                              'zero quaternion'),
                             (('--goal', '0.4', '0', '0.5', '--timeout', '0'),
                              '--timeout must be within')):
        bad = _solutions('--params', str(EXAMPLES / 'ur5.yaml'), *arguments)
        assert bad.returncode == 2 and words in bad.stderr, bad.stderr
        assert len(bad.stderr.splitlines()) == 1


def _checked_solver(name, prefer):
    """Return the shipped parameter file's solver (spheres, SRDF, exact meshes), unhurried."""
    from ik_node.params import build_config, read_parameter_file
    config = build_config(read_parameter_file(EXAMPLES / f'{name}.yaml'), base_dir=EXAMPLES)
    # A timeout no busy machine reaches: answers depend on the restarts, not the clock.
    settings = dataclasses.replace(config.settings, prefer=prefer, timeout=5.0)
    return Solver(config.chain, settings, config.collision, config.solver.world)


def _touching_but_free(solver, rng, count, judge=None):
    """
    Return configurations the kernel finds touching but whose meshes are apart.

    The kernel's check (spheres, then the hulls of links whose spheres touch) hands these
    to the exact check; ``judge``, another solver, asks its own check instead.
    """
    found = []
    while len(found) < count:
        for q in solver.chain.random_configurations(rng, 200):
            if (judge or solver).collisions(q[None])[0] is not None and solver.exactly_free(q):
                found.append(q)
    return np.array(found[:count])


@pytest.mark.parametrize('name', ['panda', 'ur5'])
@pytest.mark.parametrize('population', ['spheres', 'hulls'])
def test_nearest_weighs_answers_whose_spheres_touch_against_the_free_ones(
        name, population, rng):
    # The known answer's spheres touch, its meshes do not: the real geometry frees it, and
    # nearest takes it (or one as near) over a farther answer the spheres find free.
    # 'spheres': every such answer (the hulls free most of them in the kernel); 'hulls':
    # those whose hulls meet too, which only the exact check frees.
    solver = _checked_solver(name, 'nearest')
    chain = solver.chain
    judge = None if population == 'hulls' else Solver(
        chain, solver.settings, dataclasses.replace(solver.collision, exact=None), solver.world)
    known = _touching_but_free(solver, rng, 12, judge)
    seeds = np.clip(known + rng.uniform(-0.3, 0.3, known.shape), chain.lower, chain.upper)
    tool = forward_kinematics(chain, known)
    near = 0
    for seed, q, pose in zip(seeds, known, tool):
        result = solver.solve(pose[:3, 3], matrix_to_quaternion(pose[:3, :3]), seed)
        assert result.converged and result.free and solver.exactly_free(result.positions)
        near += np.abs(result.positions - seed).max() <= np.abs(q - seed).max() + 1e-3
    # Spheres: 9 of 12 (Panda) and 12 of 12 (UR5) when written, 12 and 12 since the hulls
    # decide in the kernel; 7 and 12 before touching answers were weighed (the Panda's
    # misses: other parts of its self-motion). Hulls meeting, a harder lot: the Panda 7,
    # 8, 11 and 10 of 12 on four draws, the UR5 12.
    assert near >= (6 if (name, population) == ('panda', 'hulls') else 9), near


def test_solve_all_keeps_the_branches_whose_spheres_touch_but_meshes_do_not(rng):
    solver = _checked_solver('ur5', 'nearest')
    chain = solver.chain
    wrapped = chain.upper - chain.lower >= 2 * math.pi
    for known in _touching_but_free(solver, rng, 4):
        tool = forward_kinematics(chain, known)
        found = solver.solve_all(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]),
                                 chain.middle_configuration(), budget=0.5)
        assert any(_same(q, known, wrapped, 5e-2) for q in found.positions)
        # Every answer is free by the meshes, the touching ones included.
        assert all(solver.exactly_free(q) for q in found.positions)


def test_a_check_the_machine_held_up_does_not_stop_the_checks_of_later_calls(rng):
    solver = _checked_solver('ur5', 'nearest')
    chain = solver.chain
    wrapped = chain.upper - chain.lower >= 2 * math.pi
    known = _touching_but_free(solver, rng, 1)[0]
    tool = forward_kinematics(chain, known)
    goal = (tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), chain.middle_configuration())
    # As if the last check had taken 4 s: no check fits in a 0.5 s budget after it, and
    # the branch whose spheres touch is not found; the estimate halves with each call,
    # and within a few calls the checks run again.
    solver._longest_exact_check = 4.0
    found = [solver.solve_all(*goal, budget=0.5).positions for _ in range(8)]
    assert not any(_same(q, known, wrapped, 5e-2) for q in found[0])
    assert any(_same(q, known, wrapped, 5e-2) for q in found[-1])
