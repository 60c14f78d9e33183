"""
Path benchmark: Cartesian lines and arcs solved by ik_node and point by point by TRAC-IK.

Per arm (UR5, Panda), random paths start at the tool pose of a random in-limit
configuration (which seeds every solver) and hold its orientation: half are straight
lines of 10-20 cm, half arcs of radius 5-10 cm over 90-180 degrees in a random plane,
all cut into points 5 mm apart. Every solver gets the same points. ik_node solves each
path with ``solve_path`` (waypoints = the points, so it interpolates nothing); TRAC-IK
solves the points in order, seeded from its previous answer, and separately from a fresh
random configuration each point (goal-by-goal IK with no memory of the path). A path
ends at its first point a solver fails; ``fraction`` is the share of points before it. A
jump is a step of any joint above 0.2 rad between consecutive points. Every answer is
checked by ``bench.chains``' FK check. Compare ratios: the machines are shared.
"""

import time

from bench.chains import bench_chains, check, Goals, make_goals
from bench.peers import TracIK
from ik_node.core import forward_kinematics, matrix_to_quaternion, Solver
from ik_node.core.path import controller_curve, PathSettings, solve_path, timing_limits
from ik_node.core.warm import warm_up
import numpy as np

POINT_SPACING = 0.005
JUMP = 0.2


def make_paths(bench_chain, count, seed=1696):
    """Return ``count`` (seed configuration, (m, 3) points, (4,) quaternion) paths."""
    chain = bench_chain.chain
    rng = np.random.default_rng(seed)
    paths = []
    for index in range(count):
        start = chain.random_configurations(rng, 1)[0]
        tool = forward_kinematics(chain, start)
        origin = tool[:3, 3]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        if index % 2 == 0:
            length = rng.uniform(0.1, 0.2)
            steps = int(np.ceil(length / POINT_SPACING))
            points = origin + np.outer(np.arange(1, steps + 1) / steps * length, direction)
        else:
            radius, sweep = rng.uniform(0.05, 0.1), np.radians(rng.uniform(90.0, 180.0))
            normal = np.cross(direction, rng.normal(size=3))
            normal /= np.linalg.norm(normal)
            center = origin - radius * direction
            other = np.cross(normal, direction)
            steps = int(np.ceil(radius * sweep / POINT_SPACING))
            # Chords of 5 mm at most: a step of angle sweep / steps.
            angles = np.arange(1, steps + 1) / steps * sweep
            points = center + radius * (np.outer(np.cos(angles), direction) +
                                        np.outer(np.sin(angles), other))
        paths.append((start, points, matrix_to_quaternion(tool[:3, :3])))
    return paths


def _jumps(start, answers):
    """Return (number of jumps, number of points before the first jump)."""
    joints = np.vstack([start, answers]) if len(answers) else start[None]
    if len(joints) < 2:
        return 0, 0
    jumped = np.abs(np.diff(joints, axis=0)).max(axis=1) > JUMP
    return int(jumped.sum()), int(np.argmax(jumped)) if jumped.any() else len(answers)


def _point_goals(bench_chain, points, quaternion):
    quaternions = np.tile(quaternion, (len(points), 1))
    from ik_node.core import quaternion_to_matrix
    rotation = quaternion_to_matrix(quaternion)
    return Goals(points, quaternions, np.tile(rotation, (len(points), 1, 1)), {})


def bench_ik_node(bench_chain, paths):
    """Solve every path with ``solve_path``; return per-path rows as ``bench_trac_ik``."""
    solver = Solver(bench_chain.chain)
    settings = PathSettings(max_step=POINT_SPACING * (1 + 1e-9))
    rows = []
    for start, points, quaternion in paths:
        began = time.perf_counter()
        result = solve_path(solver, points, np.tile(quaternion, (len(points), 1)), start,
                            settings)
        elapsed = time.perf_counter() - began
        # Each trajectory point against the tool pose it was solved for (halved steps
        # add points between the benchmark's).
        goals = _point_goals(bench_chain, result.tool_points[1:], quaternion)
        bad = sum(not check(bench_chain, goals, k, result.positions[k + 1])
                  for k in range(len(result) - 1))
        jumps, _ = _jumps(start, result.positions[1:])
        rows.append((result.fraction, jumps, result.fraction if jumps == 0 else 0.0,
                     elapsed / len(points), bad, result))
    return rows


def _quintic_peaks(result, samples=200):
    """Return the (dof,) peaks of |velocity| and |acceleration| on the controller's curve."""
    _, velocity, acceleration, _ = controller_curve(result.trajectory, samples)
    return np.abs(velocity).max(axis=(0, 1)), np.abs(acceleration).max(axis=(0, 1))


def _toppra(positions, velocity_limits, acceleration_limits):
    """Return (duration, seconds to compute) of TOPP-RA on the natural spline, 10x grid."""
    import toppra
    import toppra.algorithm
    import toppra.constraint
    toppra.setup_logging('WARNING')
    began = time.perf_counter()
    knots = np.arange(len(positions), dtype=float)
    path = toppra.SplineInterpolator(knots, positions, bc_type='natural')
    constraints = [
        toppra.constraint.JointVelocityConstraint(np.stack([-velocity_limits,
                                                            velocity_limits], axis=1)),
        toppra.constraint.JointAccelerationConstraint(np.stack([-acceleration_limits,
                                                                acceleration_limits], axis=1))]
    grid = np.linspace(0.0, knots[-1], 10 * (len(positions) - 1) + 1)
    instance = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid,
                                       parametrizer='ParametrizeConstAccel')
    trajectory = instance.compute_trajectory(0.0, 0.0)
    # None: TOPP-RA's solver found the path infeasible or failed.
    duration = None if trajectory is None else trajectory.duration
    return duration, time.perf_counter() - began


def _timing_rows(bench_chain, rows):
    """
    Return the timing table's row of one arm: ik_node's timing against TOPP-RA's.

    :return: (the row, the (paths,) duration ratios, the mean timing time a point in [s])
    """
    from ik_node.core import kernel
    chain = bench_chain.chain
    velocity_limits, acceleration_limits = timing_limits(chain, PathSettings())
    ratios, velocity_peaks, acceleration_peaks, ours, theirs, added = [], [], [], [], [], []
    failed = 0
    for row in rows:
        result = row[5]
        if len(result) < 3:
            continue
        duration, seconds = _toppra(result.positions, velocity_limits, acceleration_limits)
        if duration is None:
            failed += 1
            continue
        ratios.append(result.times[-1] / duration)
        velocity, acceleration = _quintic_peaks(result)
        velocity_peaks.append(np.max(velocity / velocity_limits))
        acceleration_peaks.append(np.max(acceleration / acceleration_limits))
        added.append(len(result.trajectory) / len(result))
        began = time.perf_counter()
        for _ in range(5):
            kernel.time_path(result.positions, velocity_limits, acceleration_limits,
                             np.zeros(chain.dof))
        ours.append((time.perf_counter() - began) / 5 / len(result))
        theirs.append(seconds / len(result))
    ratios = np.array(ratios)
    return (f'| {bench_chain.name} | {len(ratios)} ({failed}) | {np.median(ratios):.4f} | '
            f'{ratios.min():.4f} - {ratios.max():.4f} | {max(velocity_peaks):.4f} | '
            f'{max(acceleration_peaks):.4f} | {np.mean(added):.2f} | '
            f'{np.mean(ours) * 1e6:.1f} | {np.mean(theirs) * 1e6:.0f} |'), ratios, np.mean(ours)


def bench_trac_ik(bench_chain, paths, seeding, rng):
    """
    Solve every path point by point with TRAC-IK, seeded from the previous answer or at random.

    :return: per path (fraction, jumps, fraction before the first jump, s per point, answers
        failing the check)
    """
    peer = TracIK(bench_chain)
    chain = bench_chain.chain
    rows = []
    for start, points, quaternion in paths:
        goals = _point_goals(bench_chain, points, quaternion)
        previous = start
        answers = []
        random_seeds = chain.random_configurations(rng, len(points))
        began = time.perf_counter()
        for k, point in enumerate(points):
            seed = previous if seeding == 'previous' else random_seeds[k]
            answer = peer.solve(point, quaternion, seed)
            if not check(bench_chain, goals, k, answer):
                break
            answers.append(np.asarray(answer, dtype=float))
            previous = answers[-1]
        elapsed = time.perf_counter() - began
        jumps, before = _jumps(start, np.array(answers))
        attempted = len(answers) + 1 if len(answers) < len(points) else len(points)
        rows.append((len(answers) / len(points), jumps, before / len(points),
                     elapsed / attempted, 0))
    return rows


def _single_solve_time(bench_chain, count=300):
    """Return TRAC-IK's mean time of a single solve from a random seed, in [s]."""
    peer = TracIK(bench_chain)
    goals = make_goals(bench_chain, count, seed=42)
    began = time.perf_counter()
    for index in range(count):
        peer.solve(goals.positions[index], goals.quaternions[index],
                   goals.seeds['random'][index])
    return (time.perf_counter() - began) / count


def run(count=100):
    """Run the path benchmark; return its Markdown section body."""
    warm_up()
    lines = ['| arm | solver | mean fraction | mean fraction before the first jump | complete '
             'paths | paths with a jump | jumps > 0.2 rad | time per point (us) | answers '
             'failing the check |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    targets, timing, timing_targets = [], [], []
    rng = np.random.default_rng(797)
    for bench_chain in bench_chains():
        if bench_chain.chain.planar:
            continue
        paths = make_paths(bench_chain, count)
        results = {'ik_node solve_path': bench_ik_node(bench_chain, paths),
                   'TRAC-IK, seeded from the previous point':
                       bench_trac_ik(bench_chain, paths, 'previous', rng),
                   'TRAC-IK, seeded at random each point':
                       bench_trac_ik(bench_chain, paths, 'random', rng)}
        timing_row, ratios, per_point = _timing_rows(bench_chain, results['ik_node solve_path'])
        timing.append(timing_row)
        timing_targets.append(
            f'- {bench_chain.name}: duration <= 1.05x TOPP-RA on every path: '
            f'{"MET" if ratios.max() <= 1.05 else "NOT MET"} (max {ratios.max():.4f}); '
            f'median <= 1.02x: {"MET" if np.median(ratios) <= 1.02 else "NOT MET"} '
            f'({np.median(ratios):.4f}); timing <= 20 us a point: '
            f'{"MET" if per_point <= 20e-6 else "NOT MET"} ({per_point * 1e6:.1f} us)')
        for name, rows in results.items():
            fraction, jumps, clean, per_point, bad = (np.array([row[i] for row in rows])
                                                      for i in range(5))
            lines.append(f'| {bench_chain.name} | {name} | {fraction.mean():.3f} | '
                         f'{clean.mean():.3f} | {int(np.sum(fraction == 1.0))}/{len(rows)} | '
                         f'{int(np.sum(jumps > 0))} | {int(jumps.sum())} | '
                         f'{per_point.mean() * 1e6:.1f} | {int(bad.sum())} |')
        single = _single_solve_time(bench_chain)
        ours = np.array([row[3] for row in results['ik_node solve_path']]).mean()
        our_fraction = np.mean([row[0] for row in results['ik_node solve_path']])
        trac = results['TRAC-IK, seeded from the previous point']
        trac_fraction = np.mean([row[0] for row in trac])
        trac_clean = np.mean([row[2] for row in trac])
        our_jumps = sum(row[1] for row in results['ik_node solve_path'])
        targets.append(
            f'- {bench_chain.name}: jumps in ik_node trajectories {our_jumps} (target 0: '
            f'{"MET" if our_jumps == 0 else "NOT MET"}); mean fraction {our_fraction:.3f} vs '
            f"TRAC-IK's {trac_fraction:.3f} counting its jumps (target >=: "
            f'{"MET" if our_fraction >= trac_fraction else "NOT MET"}) and {trac_clean:.3f} '
            f'up to its first jump, where a jump check would cut it (target >=: '
            f'{"MET" if our_fraction >= trac_clean else "NOT MET"}); time per point '
            f"{ours * 1e6:.1f} us = {ours / single:.3f}x TRAC-IK's single solve from a random "
            f'seed ({single * 1e6:.0f} us, this run; target <= 0.1x: '
            f'{"MET" if ours <= 0.1 * single else "NOT MET"})')
    return (f'{count} paths per arm (lines and arcs, points {POINT_SPACING * 1e3:g} mm apart). '
            'ik_node: default path settings (jump threshold 0.2 rad, so its steps are '
            'bounded by construction; its time per point includes interpolation, the jump '
            'checks and the timing of the trajectory). TRAC-IK: pytracik, 5 ms, 1e-5, '
            'Speed.\n\n' + '\n'.join(lines) + '\n\nTargets (this run):\n\n' +
            '\n'.join(targets) + '\n\n' + _TIMING_HEADER + '\n'.join(timing) +
            '\n\nTargets (this run):\n\n' + '\n'.join(timing_targets))


_TIMING_HEADER = (
    '### Trajectory timing\n\n'
    "The same ik_node trajectories (paths of 3 points or more), default limits (the URDF's "
    'velocity limits, 2 rad/s^2). Duration against TOPP-RA (PyPI `toppra`, its '
    '`ParametrizeConstAccel` profile) on the same joint points: the same natural cubic '
    'spline through them, the same limits, a grid 10x finer than the points. Peaks: the '
    "largest velocity and acceleration of the controller's curve (quintic segments through "
    "the points' positions, velocities and accelerations, sampled 200 times a segment), "
    "relative to each joint's limit. Trajectory points: the trajectory's points over the "
    "path's (ik_node adds points of the spline where the optimal acceleration switches). "
    "Time: ik_node's `time_path` per path point, and TOPP-RA's (spline, constraints and "
    'solve) per point.\n\n'
    '| arm | paths (TOPP-RA failed) | duration / TOPP-RA, median | min - max | '
    'velocity peak / limit | acceleration peak / limit | trajectory points / path points | '
    'ik_node timing [us/point] | TOPP-RA [us/point] |\n'
    '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n')
