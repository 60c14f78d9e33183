"""
The compiled kernel against straightforward references, on seeded random and singular cases.

numpy's factorizations check the Cholesky and Jacobi SVD, numpy's rotation helpers the
log map, and plain formulas every step; the solve tests check that answers never depend
on batch size or thread count, and that the kernel runs as plain Python too.
"""

import math
import os
from pathlib import Path
import subprocess
import sys
import time

from conftest import ALL_CHAINS, build_chain, SPATIAL_CHAINS
from ik_node.core import (chain_from_urdf, forward_kinematics, kernel, matrix_to_quaternion,
                          METHODS, Solver, SolverSettings)
from ik_node.core.kernel.codes import FIRST, NEAREST
from ik_node.core.kernel.frames import cos_sin
from ik_node.core.kernel.lane_math import _cos_sin_lanes
from ik_node.core.kernel.lanes import LANES
from ik_node.core.kernel.preferences import restart_start
from ik_node.core.rotations import quaternion_to_matrix, rotation_error_and_angle
import numba
import numpy as np
import pytest
from test_urdf import SMALL

ROOT = Path(__file__).resolve().parent.parent


def _scratch(rows, dof):
    return (np.empty((dof, rows)), np.empty((rows, rows)), np.empty(rows),
            np.empty((rows, rows)), np.empty((rows, rows)), np.empty(rows))


def _random_rotation(rng):
    quaternion = rng.normal(size=4)
    return quaternion_to_matrix(quaternion / np.linalg.norm(quaternion))


@pytest.mark.parametrize('size', [2, 3, 6])
def test_cholesky_solve_matches_numpy(size, rng):
    for _ in range(20):
        a = rng.normal(size=(size, size + 3))
        matrix = a @ a.T + 1e-3 * np.eye(size)
        right = rng.normal(size=size)
        out = np.empty(size)
        assert kernel.cholesky_solve(matrix, right, np.empty((size, size)), out)
        assert np.allclose(out, np.linalg.solve(matrix, right), rtol=1e-9, atol=1e-12)


def test_cholesky_refuses_what_is_not_positive_definite():
    out = np.empty(3)
    singular = np.diag([1.0, 1.0, 0.0])
    assert not kernel.cholesky_solve(singular, np.ones(3), np.empty((3, 3)), out)
    indefinite = np.diag([1.0, -1.0, 1.0])
    assert not kernel.cholesky_solve(indefinite, np.ones(3), np.empty((3, 3)), out)


def _svd(matrix):
    rows, length = matrix.shape
    columns, rotations, singular = np.empty((length, rows)), np.empty((rows, rows)), np.empty(rows)
    kernel.singular_value_decomposition(matrix, columns, rotations, singular)
    return columns, rotations, singular


@pytest.mark.parametrize('rows, length', [(2, 3), (3, 7), (6, 6), (6, 7), (6, 100), (6, 3)])
@pytest.mark.parametrize('rank', ['full', 'deficient'])
def test_jacobi_svd_matches_numpy(rows, length, rank, rng):
    for _ in range(10):
        matrix = rng.normal(size=(rows, length))
        if rank == 'deficient':
            # Two equal rows and one zero row: rank drops by two.
            matrix[1] = matrix[0]
            matrix[-1] = 0.0
        columns, rotations, singular = _svd(matrix)
        assert np.allclose(rotations.T @ rotations, np.eye(rows), atol=1e-12)
        assert np.allclose(rotations @ columns.T, matrix, atol=1e-12)
        expected = np.linalg.svd(matrix, compute_uv=False)
        found = np.sort(singular)[::-1][:len(expected)]
        assert np.allclose(found, expected, atol=1e-12)
        gram = columns.T @ columns
        norms = np.sqrt(np.outer(np.diag(gram), np.diag(gram)))
        assert np.all(np.abs(gram - np.diag(np.diag(gram))) <= 1e-12 * norms
                      + 1e-13 * np.max(gram))


def _reference_step(method, jac, residual, cost, settings):
    if method in ('lm', 'dls'):
        damping_squared = settings.damping ** 2 + (0.1 * cost if method == 'lm' else 0.0)
        return jac.T @ np.linalg.solve(jac @ jac.T + damping_squared * np.eye(len(jac)), residual)
    if method == 'pinv':
        return np.linalg.pinv(jac, rcond=1e-15) @ residual
    if method == 'svd':
        return np.linalg.pinv(jac, rcond=settings.singular_value_cutoff) @ residual
    gradient = jac.T @ residual
    image = jac @ gradient
    return gradient * (residual @ image) / (image @ image)


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('case', ['random', 'singular', 'wide'])
def test_each_newton_step_matches_its_formula(method, case, rng):
    settings = SolverSettings(method=method, damping=0.05)
    for _ in range(10):
        rows, length = (6, 7) if case != 'wide' else (6, 30)
        jac = rng.normal(size=(rows, length))
        if case == 'singular':
            # A stretched arm: two rows dependent, as at a boundary of the workspace.
            jac[2] = 2.0 * jac[1]
        residual = rng.normal(size=rows)
        cost = 0.5 * residual @ residual
        delta = np.empty(length)
        kernel.newton_step(METHODS.index(method), jac, residual, cost, settings.damping,
                           settings.singular_value_cutoff, _scratch(rows, length), delta)
        expected = _reference_step(method, jac, residual, cost, settings)
        assert np.allclose(delta, expected, rtol=1e-7, atol=1e-9), (method, case)


def test_damped_step_at_an_exactly_singular_jacobian_falls_back_to_the_svd():
    jac = np.zeros((3, 4))
    jac[0] = [1.0, 1.0, 0.0, 0.0]
    residual = np.array([1.0, 2.0, 0.0])
    delta = np.empty(4)
    # damping 1e-9: J J^T + 1e-18 I is singular in floating point.
    kernel.newton_step(METHODS.index('dls'), jac, residual, 0.0, 1e-9, 1e-6,
                       _scratch(3, 4), delta)
    assert np.all(np.isfinite(delta))
    assert np.allclose(delta, np.linalg.pinv(jac) @ residual, atol=1e-9)


def test_log_map_matches_the_numpy_reference(rng):
    for _ in range(200):
        goal, current = _random_rotation(rng), _random_rotation(rng)
        tip = np.eye(4)
        tip[:3, :3] = current
        out = np.empty(3)
        angle = kernel.log_map(goal, tip, out)
        vector, expected_angle = rotation_error_and_angle(current, goal)
        assert angle == pytest.approx(expected_angle, abs=1e-12)
        assert np.allclose(out, vector, atol=1e-9)


@pytest.mark.parametrize('axis', [[1.0, 0.0, 0.0], [0.0, 0.6, 0.8], [-1.0, 2.0, 2.0]])
def test_log_map_at_a_half_turn(axis):
    axis = np.array(axis) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    half_turn = np.eye(3) + 2.0 * k @ k
    out = np.empty(3)
    angle = kernel.log_map(half_turn, np.eye(4), out)
    assert angle == pytest.approx(math.pi)
    assert abs(abs(out @ axis) - math.pi) < 1e-9 and np.linalg.norm(out) == pytest.approx(math.pi)


def test_project_clips_and_wraps_full_turn_joints():
    q = np.array([5.0, -9.0, 7.5, 0.2])
    lower = np.array([-1.0, -np.inf, -np.inf, -1.0])
    upper = np.array([1.0, np.inf, np.inf, 1.0])
    wrapped = np.array([False, True, True, False])
    wrap_lower = np.array([-1.0, -2 * np.pi, -2 * np.pi, -1.0])
    wrap_upper = np.array([1.0, 2 * np.pi, 2 * np.pi, 1.0])
    kernel.project(q, lower, upper, wrapped, wrap_lower, wrap_upper)
    assert q[0] == 1.0 and q[3] == 0.2
    # Turned by whole turns into [lower, lower + 2 pi): the same angle, within limits.
    assert q[1] == pytest.approx(-9.0 + 2 * np.pi) and q[2] == pytest.approx(7.5 - 4 * np.pi)


def test_restart_configurations_are_uniform_within_range_and_reproducible():
    low, high = np.array([-1.0, 0.0, -np.pi]), np.array([1.0, 0.04, np.pi])
    draws = np.empty((5000, 3))
    for restart in range(5000):
        kernel.restart_configuration(7, restart + 1, low, high, draws[restart])
    assert np.all(draws >= low) and np.all(draws < high)
    fractions = (draws - low) / (high - low)
    assert np.allclose(fractions.mean(axis=0), 0.5, atol=0.02)
    assert np.allclose(np.histogram(fractions[:, 0], bins=10, range=(0, 1))[0] / 5000, 0.1,
                       atol=0.02)
    again = np.empty(3)
    kernel.restart_configuration(7, 42, low, high, again)
    assert np.array_equal(again, draws[41])
    kernel.restart_configuration(8, 42, low, high, again)
    assert not np.array_equal(again, draws[41])


def test_the_first_restart_starts_from_the_middle_unless_the_seed_was_there():
    low, high = np.array([-1.0, 0.0, -np.pi]), np.array([3.0, 0.04, np.pi])
    middle, seed = 0.5 * (low + high), np.array([0.5, 0.01, 2.0])
    scratch_low, scratch_high, q, random = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    restart_start(FIRST, 7, 1, seed, low, high, 0, 0.0, scratch_low, scratch_high, q)
    assert np.array_equal(q, middle)
    for restart in (1, 2, 5):  # from the middle already: the seeded random ones
        seed_at = middle if restart == 1 else seed
        restart_start(FIRST, 7, restart, seed_at, low, high, 0, 0.0, scratch_low, scratch_high,
                      q)
        kernel.restart_configuration(7, restart, low, high, random)
        assert np.array_equal(q, random)
    # nearest keeps its restarts about the seed (0.25 rad on every joint first).
    restart_start(NEAREST, 7, 1, seed, low, high, 0, 0.0, scratch_low, scratch_high, q)
    assert np.all(np.abs(q - seed) <= 0.25) and not np.array_equal(q, middle)


def test_cos_sin_is_libms_within_an_ulp_in_every_quadrant_and_far_out():
    rng = np.random.default_rng(3)
    quarter = np.pi / 4
    angles = np.concatenate([rng.uniform(-20.0, 20.0, 20000), quarter * np.arange(-40, 41),
                             quarter * np.arange(-40, 41) + 1e-12, [0.0, -0.0, 1e-300],
                             rng.uniform(-1e6, 1e6, 2000), [1e6, -3e7, 1e12]])
    for angle in angles:
        cosine, sine = cos_sin(angle)
        assert abs(cosine - math.cos(angle)) <= 2.3e-16 + 1e-16 * abs(angle) / 1e6
        assert abs(sine - math.sin(angle)) <= 2.3e-16 + 1e-16 * abs(angle) / 1e6
    assert cos_sin(2e6) == (math.cos(2e6), math.sin(2e6))  # far out: libm's own
    assert all(math.isnan(value) for value in cos_sin(math.nan) + cos_sin(math.inf))


def test_the_lanes_cos_sin_is_cos_sin_lane_by_lane_far_out_too():
    # The lanes take the branch-free reduction at once, and cos_sin's own where any lane
    # is beyond its range: bit for bit what a single solve's cos_sin gives, either way.
    rng = np.random.default_rng(4)
    near = rng.uniform(-20.0, 20.0, (2, LANES))
    far = near.copy()
    far[1, [0, 5]] = 3e7, -1e12
    far[1, 3] = math.nan
    for q in (near, far):
        turn = np.zeros((9, LANES))
        for j in range(len(q)):
            cosine, sine = _cos_sin_lanes(q, j, turn)
            expected = [cos_sin(angle) for angle in q[j]]
            assert np.array_equal(cosine, [c for c, _ in expected], equal_nan=True)
            assert np.array_equal(sine, [s for _, s in expected], equal_nan=True)


def test_the_kernel_clock_is_the_monotonic_clock():
    before = time.monotonic()
    now = kernel.monotonic_seconds()
    after = time.monotonic()
    assert before - 1e-3 <= now <= after + 1e-3


def _goals(chain, rng, count):
    q = chain.random_configurations(rng, count)
    tool = forward_kinematics(chain, q)
    orientations = None if chain.planar else matrix_to_quaternion(tool[:, :3, :3])
    return tool[:, :chain.goal_size, 3], orientations


def _assert_same(batch, singles):
    for index, single in enumerate(singles):
        assert np.array_equal(batch.positions[index], single.positions)
        assert batch.converged[index] == single.converged
        assert batch.reasons[index] == single.reason
        assert batch.iterations[index] == single.iterations
        assert batch.restarts[index] == single.restarts
        assert batch.position_error[index] == single.position_error
        assert batch.orientation_error[index] == single.orientation_error


def _assert_same_on_every_thread_count(solver, positions, orientations, seeds, singles):
    """Assert that a batch on one thread and on every thread equals the single solves."""
    threads = numba.get_num_threads()
    try:
        for count in sorted({1, threads}):
            numba.set_num_threads(count)
            _assert_same(solver.solve_batch(positions, orientations, seeds), singles)
    finally:
        numba.set_num_threads(threads)


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('name', ALL_CHAINS)
def test_batch_equals_single_bit_for_bit_on_any_number_of_threads(name, method, rng):
    chain = build_chain(name)
    # A generous budget: answers may differ only when a time budget ends a solve.
    settings = SolverSettings(method=method, max_iterations=300, max_restarts=3, timeout=10.0)
    solver = Solver(chain, settings)
    positions, orientations = _goals(chain, rng, 12)
    positions[3] *= 10.0  # unreachable: ends by stalling, through every restart
    seeds = chain.random_configurations(rng, 12)
    singles = [solver.solve(positions[i], None if orientations is None else orientations[i],
                            seeds[i]) for i in range(12)]
    _assert_same_on_every_thread_count(solver, positions, orientations, seeds, singles)
    # Any split of the batch gives the same answers.
    _assert_same(solver.solve_batch(positions[:5], None if orientations is None else
                                    orientations[:5], seeds[:5]), singles[:5])


@pytest.mark.parametrize('name', ALL_CHAINS + ('prismatic',))
def test_a_batch_in_lanes_equals_single_solves_bit_for_bit(name, rng):
    # lm, prefer first: the batch runs kernel.lanes, several goals an
    # iteration; a single solve runs solve_goal. 21 goals: lanes refilled, the last idle.
    chain = chain_from_urdf(SMALL, 'a', 'd') if name == 'prismatic' else build_chain(name)
    settings = SolverSettings(prefer='first', max_iterations=300, max_restarts=3, timeout=10.0)
    solver = Solver(chain, settings)
    count = 3 * LANES - 3
    positions, orientations = _goals(chain, rng, count)
    positions[3] *= 10.0  # unreachable: every restart ends, the lowest-cost one is the answer
    positions[7] *= 10.0
    seeds = chain.random_configurations(rng, count)
    # Every limited joint on its lower limit: the first steps release blocked joints.
    seeds[5] = np.where(chain.limited, chain.lower, 0.0)
    singles = [solver.solve(positions[i], None if orientations is None else orientations[i],
                            seeds[i]) for i in range(count)]
    assert not singles[3].converged and sum(single.converged for single in singles) > count // 2
    _assert_same_on_every_thread_count(solver, positions, orientations, seeds, singles)
    batch = solver.solve_batch(positions, orientations, seeds)
    assert np.array_equal(batch.preference_values, [one.preference_value for one in singles])


@pytest.mark.parametrize('prefer', ['first', 'nearest'])
@pytest.mark.parametrize('name', ALL_CHAINS)
def test_a_seed_that_meets_its_goal_is_answered_as_the_search_answers_it(name, prefer, rng):
    """
    A seed that already meets its goal is the single solve's answer at once, the same one.

    ``solve_goal`` takes it without the search's set-up; the batch in lanes has no such
    shortcut: answers, iterations, errors and values must agree bit for bit. A seed a
    hair off its goal (still within the tolerances) and one past its limits (clipped
    first, so not the answer as it stands) go the same way.
    """
    chain = build_chain(name)
    solver = Solver(chain, SolverSettings(prefer=prefer, timeout=10.0))
    count = 2 * LANES
    seeds = chain.random_configurations(rng, count)
    tool = forward_kinematics(chain, seeds)
    positions = tool[:, :chain.goal_size, 3]
    orientations = None if chain.planar else matrix_to_quaternion(tool[:, :3, :3])
    seeds[1] += 1e-9
    seeds[2] = np.where(chain.limited, chain.upper + 0.5, seeds[2])
    singles = [solver.solve(positions[i], None if orientations is None else orientations[i],
                            seeds[i]) for i in range(count)]
    for index in (0, 1, *range(3, count)):
        assert singles[index].converged and singles[index].iterations == 0
        assert singles[index].preference_value == 0.0
    assert np.array_equal(singles[0].positions, seeds[0])
    assert singles[1].position_error > 0.0
    _assert_same_on_every_thread_count(solver, positions, orientations, seeds, singles)
    batch = solver.solve_batch(positions, orientations, seeds)
    assert np.array_equal(batch.preference_values, [one.preference_value for one in singles])


@pytest.mark.parametrize('name', SPATIAL_CHAINS)
def test_the_time_budget_ends_a_hopeless_solve(name):
    chain = build_chain(name)
    # Restarts enough that the budget ends the solve on any machine: 100,000 stalled
    # attempts once took longer than 0.2 s, and after a faster attempt they did not.
    settings = SolverSettings(max_iterations=100000, max_restarts=10**9, timeout=0.2)
    start = time.monotonic()
    result = Solver(chain, settings).solve([5.0, 5.0, 5.0], [0.0, 0.0, 0.0, 1.0])
    elapsed = time.monotonic() - start
    assert result.reason == 'time_budget' and not result.converged
    assert 0.2 <= elapsed < 5.0
    assert np.all(np.isfinite(result.positions)) and chain.within_limits(result.positions)


def test_the_same_source_runs_as_plain_python():
    script = (
        'from ik_node.core import planar_chain, Solver\n'
        'import numba, ik_node.core.kernel as k\n'
        'assert numba.config.DISABLE_JIT and not hasattr(k.solve_goal, "signatures")\n'
        'r = Solver(planar_chain([1.0, 1.0, 1.0])).solve([1.2, 0.8])\n'
        'print(r.converged, *r.positions.tolist())\n')
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=120, env={**os.environ, 'NUMBA_DISABLE_JIT': '1'}, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    words = done.stdout.split()
    compiled = Solver(build_chain('planar3')).solve([1.2, 0.8])
    assert words[0] == 'True' and compiled.converged
    assert np.allclose([float(w) for w in words[1:]], compiled.positions, atol=1e-9)


def test_a_batch_begins_no_goal_after_its_start_within():
    chain = build_chain('planar3')
    solver = Solver(chain, SolverSettings(max_iterations=100000, max_restarts=100000,
                                          timeout=0.05))
    goals = np.tile([5.0, 0.0], (40, 1))  # unreachable: each takes its whole budget
    numba_threads = numba.get_num_threads()
    solver.solve_batch(goals[:4], start_within=0.0)  # the first goal always begins
    start = time.monotonic()
    batch = solver.solve_batch(goals, start_within=0.01)
    elapsed = time.monotonic() - start
    begun = batch.reasons != 'not_started'
    # lm batches run in lanes: each thread begins LANES goals at once, then one a lane.
    assert 1 <= begun.sum() <= 2 * numba_threads * LANES and elapsed < 0.9
    assert set(batch.reasons[begun]) == {'time_budget'}
    skipped = int((~begun).sum())
    assert np.array_equal(batch.positions[~begun],
                          np.tile(chain.middle_configuration(), (skipped, 1)))
    assert not batch.converged[~begun].any() and np.all(batch.iterations[~begun] == 0)


def _written(values):
    """Return the texts ``kernel.write_answer_rows`` writes of these floats, one a row."""
    values = np.ascontiguousarray(values, dtype=float).reshape(-1, 1)
    out = np.empty(len(values) * kernel.row_bytes(1), dtype=np.uint8)
    length = kernel.write_answer_rows(np.ones(len(values), dtype=bool),
                                      np.arange(len(values)), values.view(np.uint64), out)
    rows = out[:length].tobytes().decode('ascii').split('\n')
    assert rows.pop() == ''
    assert all(row.startswith(f'true,{index},') for index, row in enumerate(rows))
    return [row.split(',', 2)[2] for row in rows]


def test_numbers_are_written_as_repr_writes_them(rng):
    # Ryu against CPython's repr (David Gay's shortest text that reads back, the nearest
    # of those): bit patterns of every binade and sign, subnormals, every power of two
    # and of ten, integers below and beyond 2^53, short decimals (ties of the shortest),
    # the layouts' edges (1e16 / 1e15, 1e-4 / 1e-5) and the specials.
    bits = rng.integers(0, 2 ** 64 - 1, 200_000, dtype=np.uint64, endpoint=True)
    values = [bits.view(float), rng.uniform(-7.0, 7.0, 50_000), rng.uniform(0.0, 1e-6, 20_000),
              rng.integers(1, 2 ** 52, 20_000, dtype=np.uint64).view(float),
              np.ldexp(1.0, np.arange(-1074, 1024)),
              np.array([float(f'1e{e}') for e in range(-323, 309)]),
              rng.integers(-2 ** 62, 2 ** 62, 20_000).astype(float),
              rng.integers(-10 ** 6, 10 ** 6, 5_000).astype(float),
              np.array([float(f'{rng.integers(1, 10 ** digits)}e{rng.integers(-40, 40)}')
                        for digits in rng.integers(1, 18, 20_000)]),
              np.array([0.0, -0.0, 0.1, 0.3, 1 / 3, 1e16, 1e15, 9999999999999998.0, 1e-4,
                        1e-5, 9.999e-5, 1e22, 1e23, 5e-324, 2.2250738585072014e-308,
                        1.7976931348623157e308, 2.0 ** 53, 2.0 ** 53 + 2.0, np.inf, -np.inf,
                        np.nan, -np.nan])]
    values = np.concatenate(values)
    written = _written(values)
    wrong = [(repr(value), text) for value, text in zip(values.tolist(), written)
             if repr(value) != text]
    assert not wrong, f'{len(wrong)} of {len(values)} differ, e.g. {wrong[:5]}'


def test_decimals_are_read_as_float_reads_them_or_left_to_it(rng):
    # Eisel-Lemire against float(): the shortest texts of any double, long decimals of
    # 19 digits over the whole exponent range, short ones, and the forms a CSV holds;
    # a number it cannot be sure of, or a cell that is not a plain decimal, leaves the
    # whole block to float() (False), never a wrong number.
    bits = rng.integers(0, 2 ** 63, 100_000, dtype=np.uint64).view(float)
    cells = [repr(value) for value in bits[np.isfinite(bits)].tolist()]
    cells += [repr(value) for value in rng.uniform(-7.0, 7.0, 50_000).tolist()]
    cells += [f'{rng.integers(10 ** 18, 10 ** 19 - 1, dtype=np.uint64)}e{rng.integers(-300, 280)}'
              for _ in range(30_000)]
    cells += [f'{rng.integers(0, 10 ** int(digits))}e{rng.integers(-40, 40)}'
              for digits in rng.integers(1, 16, 20_000)]
    cells += ['1.', '.5', '+1', '-0', '-0.0', ' 1.5\t', '1E5', '1e+5', '00012.5000',
              '9007199254740993', '0.1', '1.7976931348623157e308', '5e-324', '1e0000000001']

    def wrong_in(chunk):
        """Return the numbers of chunk read wrong, or None when the kernel leaves it."""
        text = np.frombuffer('\n'.join(chunk).encode(), dtype=np.uint8)
        out = np.empty((len(chunk), 1), dtype=np.uint64)
        if not kernel.read_decimal_rows(text, out):
            return None
        return int(np.sum(out[:, 0] != np.array([float(c) for c in chunk]).view(np.uint64)))
    read = wrong = 0
    for start in range(0, len(cells), 500):
        chunk = cells[start:start + 500]
        whole = wrong_in(chunk)
        # A chunk left to float(): each of its cells alone, to count those read.
        for outcome in [whole] if whole is not None else [wrong_in([c]) for c in chunk]:
            if outcome is not None:
                wrong += outcome
                read += len(chunk) if whole is not None else 1
    assert wrong == 0
    assert read >= 0.99 * len(cells)  # left to float(): subnormals, ties, the far range
    for row, width in (('1,2', 2), (' 1 , 2 ', 2), ('1,2\r', 2)):
        out = np.empty((1, width), dtype=np.uint64)
        assert kernel.read_decimal_rows(np.frombuffer(row.encode(), dtype=np.uint8), out)
        assert out.view(float).tolist() == [[1.0, 2.0]]
    for bad, width in (('1.2.3', 1), ('--1', 1), ('1e', 1), ('+', 1), ('.', 1), ('1 2', 1),
                       ('e5', 1), ('1,2', 1), ('1', 2), ('1,2,3', 2), ('1,,2', 3)):
        out = np.empty((1, width), dtype=np.uint64)
        assert not kernel.read_decimal_rows(np.frombuffer(bad.encode(), dtype=np.uint8), out)
