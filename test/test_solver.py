"""The Newton solver: round trips for every method, limits, singularities, bad input."""

import math

from conftest import build_chain, PLANAR_CHAINS, SPATIAL_CHAINS
from ik_node.core import (forward_kinematics, GoalError, matrix_to_quaternion, METHODS,
                          planar_chain, quaternion_to_matrix, REASONS, rotation_error, Solver,
                          SolverSettings)
import numpy as np
import pytest

# The plain Newton and transpose iterations converge slowly or not at all from far away;
# they get more iterations here and are held to the same accuracy.
PATIENT = {'max_iterations': 2000, 'timeout': 5.0}


def _goals(chain, rng, count):
    q = chain.random_configurations(rng, count)
    tool = forward_kinematics(chain, q)
    positions = tool[:, :chain.goal_size, 3]
    orientations = None if chain.planar else matrix_to_quaternion(tool[:, :3, :3])
    return positions, orientations


def _check_answer(chain, result, position, orientation, settings):
    assert result.converged, result
    assert result.reason == 'converged'
    assert chain.within_limits(result.positions)
    tool = forward_kinematics(chain, result.positions)
    # Judge by our own FK, not by the solver's claim.
    assert np.linalg.norm(tool[:chain.goal_size, 3] - position) < settings.position_tolerance
    assert result.position_error < settings.position_tolerance
    if orientation is not None:
        goal = quaternion_to_matrix(np.asarray(orientation))
        angle = np.linalg.norm(rotation_error(tool[:3, :3][None], goal[None])[0])
        assert angle < settings.orientation_tolerance
    assert np.all(np.isfinite(result.positions))


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('name', ('planar2', 'planar3', 'planar10'))
def test_planar_round_trip_every_method(name, method, rng):
    chain = build_chain(name)
    settings = SolverSettings(method=method, **PATIENT)
    solver = Solver(chain, settings)
    positions, _ = _goals(chain, rng, 10)
    for position in positions:
        _check_answer(chain, solver.solve(position), position, None, settings)


@pytest.mark.parametrize('method', [m for m in METHODS if m != 'transpose'])
@pytest.mark.parametrize('name', SPATIAL_CHAINS)
@pytest.mark.parametrize('pose', [False, True], ids=['position', 'pose'])
def test_spatial_round_trip(name, method, pose, rng):
    chain = build_chain(name)
    settings = SolverSettings(method=method, **PATIENT)
    solver = Solver(chain, settings)
    positions, orientations = _goals(chain, rng, 8)
    for index, position in enumerate(positions):
        orientation = orientations[index] if pose else None
        result = solver.solve(position, orientation)
        _check_answer(chain, result, position, orientation, settings)


def test_transpose_reaches_full_poses_on_the_panda_given_patience(rng):
    """Linear convergence: full poses take thousands of iterations (see bench/)."""
    chain = build_chain('panda')
    settings = SolverSettings(method='transpose', max_iterations=20000, max_restarts=100,
                              timeout=30.0)
    solver = Solver(chain, settings)
    positions, orientations = _goals(chain, rng, 4)
    for position, orientation in zip(positions, orientations):
        _check_answer(chain, solver.solve(position, orientation), position, orientation,
                      settings)


@pytest.mark.parametrize('name', SPATIAL_CHAINS)
def test_transpose_reaches_position_goals_on_spatial_chains(name, rng):
    chain = build_chain(name)
    settings = SolverSettings(method='transpose', position_tolerance=1e-4, **PATIENT)
    solver = Solver(chain, settings)
    positions, _ = _goals(chain, rng, 4)
    for position in positions:
        _check_answer(chain, solver.solve(position), position, None, settings)


def test_answers_respect_tight_limits(rng):
    chain = planar_chain([1.0, 1.0, 1.0], lower=[-0.5, 0.0, 0.0], upper=[0.5, 1.5, 1.5])
    solver = Solver(chain)
    positions, _ = _goals(chain, rng, 30)
    for position in positions:
        result = solver.solve(position)
        assert result.converged
        assert chain.within_limits(result.positions, slack=0.0)


def test_panda_answers_stay_inside_its_negative_joint_four_range(rng):
    chain = build_chain('panda')
    solver = Solver(chain)
    positions, orientations = _goals(chain, rng, 20)
    results = solver.solve_batch(positions, orientations)
    assert results.converged.all()
    assert chain.within_limits(results.positions, slack=0.0).all()
    assert np.all(results.positions[:, 3] <= -0.0698)


def test_unlimited_solve_may_leave_the_limits_when_asked():
    chain = planar_chain([1.0, 1.0], lower=[0.0, 0.0], upper=[0.1, 0.1])
    free = Solver(chain, SolverSettings(respect_limits=False)).solve([0.0, 2.0])
    assert free.converged
    assert not chain.within_limits(free.positions)


@pytest.mark.parametrize('method', ['lm', 'dls', 'pinv', 'svd'])
def test_stretched_planar_arm_is_no_trap(method):
    """From the singular straight pose, the inverse-based methods still solve."""
    chain = planar_chain([1.0, 1.0, 1.0])
    solver = Solver(chain, SolverSettings(method=method, **PATIENT))
    for goal in ([2.0, 0.5], [2.999, 0.0], [1.0, 0.0]):
        result = solver.solve(goal, seed=np.zeros(3))
        assert np.all(np.isfinite(result.positions))
        assert result.converged, (method, goal, result)


def test_transpose_at_the_stretched_pose_fails_cleanly():
    """Along the straight arm J^T e = 0: the transpose method cannot move, but says so."""
    chain = planar_chain([1.0, 1.0, 1.0])
    settings = SolverSettings(method='transpose', max_restarts=0, max_iterations=500)
    result = Solver(chain, settings).solve([2.5, 0.0], seed=np.zeros(3))
    assert not result.converged and result.reason == 'stalled'
    assert np.array_equal(result.positions, np.zeros(3))
    assert result.position_error == pytest.approx(0.5)


@pytest.mark.parametrize('method', ['lm', 'dls', 'pinv', 'svd'])
def test_ur5_with_aligned_wrist_axes_converges(method):
    chain = build_chain('ur5')
    # wrist_2 = 0 lines up the wrist_1 and wrist_3 axes: a singular seed.
    seed = np.array([0.0, -1.2, 1.5, -0.3, 0.0, 0.4])
    target = np.array([0.3, -1.0, 1.2, -0.5, 0.6, 0.2])
    tool = forward_kinematics(chain, target)
    solver = Solver(chain, SolverSettings(method=method, **PATIENT))
    result = solver.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), seed=seed)
    assert result.converged and np.all(np.isfinite(result.positions))


@pytest.mark.parametrize('method', METHODS)
def test_unreachable_goal_returns_the_closest_reach_in_bounded_time(method):
    chain = planar_chain([1.0, 1.0, 1.0])
    settings = SolverSettings(method=method, max_restarts=5, max_iterations=50)
    result = Solver(chain, settings).solve([5.0, 0.0])
    assert not result.converged
    assert result.reason in ('stalled', 'iteration_limit')
    assert result.reason in REASONS
    # The closest reachable point is the stretched arm pointing at the goal: 2 m short.
    assert result.position_error == pytest.approx(2.0, abs=1e-3)
    assert result.restarts == 5
    assert np.all(np.isfinite(result.positions))


def test_time_budget_ends_a_hopeless_solve():
    chain = build_chain('panda')
    settings = SolverSettings(max_restarts=100000, timeout=0.02)
    result = Solver(chain, settings).solve([3.0, 0.0, 0.0])
    assert not result.converged
    assert result.reason == 'time_budget'
    assert result.restarts > 0


def test_seed_decides_which_solution():
    """The two elbow solutions of a 2-link arm: each seed keeps its own."""
    chain = planar_chain([1.0, 1.0])
    solver = Solver(chain)
    up = solver.solve([1.0, 1.0], seed=[0.0, 1.0])
    down = solver.solve([1.0, 1.0], seed=[1.5, -1.0])
    assert up.converged and down.converged
    assert up.positions[1] > 0 > down.positions[1]
    assert np.allclose(up.positions, [0.0, math.pi / 2], atol=1e-4)
    assert np.allclose(down.positions, [math.pi / 2, -math.pi / 2], atol=1e-4)


def test_results_are_reproducible_and_batch_equals_single(rng):
    chain = build_chain('panda')
    positions, orientations = _goals(chain, rng, 40)
    seeds = chain.random_configurations(rng, 40)
    solver = Solver(chain, SolverSettings(timeout=10.0))
    batch = solver.solve_batch(positions, orientations, seeds)
    again = Solver(chain, SolverSettings(timeout=10.0)).solve_batch(
        positions, orientations, seeds)
    assert np.array_equal(batch.positions, again.positions)
    for index in range(40):
        single = solver.solve(positions[index], orientations[index], seeds[index])
        assert np.array_equal(single.positions, batch.positions[index])
        assert single.iterations == batch.iterations[index]
        assert single.restarts == batch.restarts[index]
        assert single.reason == batch.reasons[index]


def test_batch_of_planar_goals_with_one_seed_for_all(rng):
    chain = build_chain('planar3')
    positions, _ = _goals(chain, rng, 50)
    batch = Solver(chain).solve_batch(positions, seeds=np.full(3, 0.3))
    assert len(batch) == 50 and batch.converged.all()
    reached = forward_kinematics(chain, batch.positions)[:, :2, 3]
    assert np.abs(reached - positions).max() < 1e-5


def test_unnormalized_quaternions_are_normalized(rng):
    chain = build_chain('ur5')
    positions, orientations = _goals(chain, rng, 1)
    result = Solver(chain).solve(positions[0], 3.0 * orientations[0])
    assert result.converged


@pytest.mark.parametrize('name', PLANAR_CHAINS[:1] + SPATIAL_CHAINS[:1])
def test_invalid_goals_and_seeds_raise_goal_errors_that_name_them(name):
    chain = build_chain(name)
    solver = Solver(chain)
    good = np.zeros(chain.goal_size)
    with pytest.raises(GoalError, match='not finite'):
        solver.solve(np.full(chain.goal_size, np.nan))
    with pytest.raises(GoalError, match='inf'):
        solver.solve(np.concatenate([[np.inf], good[1:]]))
    with pytest.raises(GoalError, match=f'{chain.goal_size}-D position goals'):
        solver.solve(np.zeros(chain.goal_size + 1))
    with pytest.raises(GoalError, match=f'{chain.dof} joint positions'):
        solver.solve(good, seed=np.zeros(chain.dof + 1))
    with pytest.raises(GoalError, match='seed 0 is not finite'):
        solver.solve(good, seed=np.full(chain.dof, np.nan))
    if chain.planar:
        with pytest.raises(GoalError, match='position goals only'):
            solver.solve(good, [0.0, 0.0, 0.0, 1.0])
    else:
        with pytest.raises(GoalError, match='zero quaternion'):
            solver.solve(good, [0.0, 0.0, 0.0, 0.0])
        with pytest.raises(GoalError, match='goal orientation 0 is not finite'):
            solver.solve(good, [np.nan, 0.0, 0.0, 1.0])


def test_batch_error_names_the_row():
    solver = Solver(build_chain('planar3'))
    positions = np.ones((5, 2))
    positions[3, 1] = np.nan
    with pytest.raises(GoalError, match='goal position 3 is not finite'):
        solver.solve_batch(positions)


def test_seed_outside_limits_is_clipped_not_refused():
    chain = planar_chain([1.0, 1.0], lower=[-1.0, -1.0], upper=[1.0, 1.0])
    goal = forward_kinematics(chain, [0.3, 0.8])[:2, 3]
    result = Solver(chain).solve(goal, seed=[5.0, -5.0])
    assert result.converged and chain.within_limits(result.positions)


def test_single_solves_from_several_threads_at_once_give_the_answers_of_one_thread(rng):
    """
    Each thread has its own working memory: answers never depend on another thread's solve.

    A solve's working memory belongs to its solver, one set a thread, and outlives the
    call: the same goals solved in another order, and from four threads at once (the
    kernel runs without the GIL), must give bit for bit the answers of one thread.
    """
    from concurrent.futures import ThreadPoolExecutor
    from dataclasses import replace
    from pathlib import Path
    from ik_node.params import build_config, read_parameter_file
    examples = Path(__file__).resolve().parent.parent / 'msg_examples'
    built = build_config(read_parameter_file(examples / 'panda.yaml'), base_dir=examples).solver
    # A budget no goal meets, so that answers depend on nothing but the goal and seed.
    solver = Solver(built.chain, replace(built.settings, timeout=30.0), built.collision,
                    built.world)
    chain = solver.chain
    positions, orientations = _goals(chain, rng, 60)
    seeds = chain.random_configurations(rng, 60)

    def solve(index):
        result = solver.solve(positions[index], orientations[index], seeds[index])
        return result.positions, result.converged, result.iterations, result.free

    serial = [solve(index) for index in range(60)]
    assert sum(converged for _, converged, _, _ in serial) >= 55
    backwards = [solve(index) for index in reversed(range(60))][::-1]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(solve, [index for _ in range(3) for index in range(60)]))
    for other in (backwards, threaded[:60], threaded[60:120], threaded[120:]):
        for (q, converged, iterations, free), (q2, converged2, iterations2, free2) in \
                zip(serial, other):
            assert np.array_equal(q, q2)
            assert (converged, iterations, free) == (converged2, iterations2, free2)
