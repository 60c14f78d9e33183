"""
Which answer: nearness to the seed, streams of nearby goals, every solution, preferences.

Goals come from the shipped parameter files (panda.yaml, ur5.yaml: self-collision
checked), so every answer of ik_node is collision-free; seeds, goals and known answers
are configurations free by pinocchio + coal on the meshes (with the SRDF), the truth
that also judges the answers. TRAC-IK (pytracik, Speed and Distance modes, 5 ms) solves
the same goals from the same seeds; it does not check collisions, so its share of
answers in collision is reported beside. The analytic reference for every solution of a
UR5 goal is EAIK (PyPI ``eaik``, subproblem decomposition), on the chain ik_node reads
from the URDF.
Answers are judged by ik_node's FK and limits (``chains.check``), never by a flag.
"""

import dataclasses
import math
from pathlib import Path
import time

from bench.chains import BenchChain, check, Goals, path_only_urdf
from bench.collision_bench import ExactCheck
from bench.peers import TracIK
from ik_node.core import forward_kinematics, joint_frames, kinematics, matrix_to_quaternion
from ik_node.core import Solver
from ik_node.core.warm import warm_up
from ik_node.params import build_config, read_parameter_file
import numpy as np

EXAMPLES = Path(__file__).resolve().parent.parent / 'msg_examples'
ROBOTS = EXAMPLES.parent / 'robots'
ARMS = (('Panda', 'panda.yaml'), ('UR5', 'ur5.yaml'))
PREFERENCES = ('first', 'nearest', 'centered', 'manipulability')
# How much farther than the known answer still counts as no farther, [rad].
SLACK = 1e-3


def _config(file):
    config = build_config(read_parameter_file(EXAMPLES / file), base_dir=EXAMPLES)
    # Untimed: the meshes' trees, else built by the first exact check of a timed solve.
    config.collision.exact.build()
    return config


def _bench_chain(title, config):
    chain = config.chain
    urdf = path_only_urdf(config.urdf_text, chain.base_frame, chain.tip_frame)
    return BenchChain(title, chain, urdf, chain.base_frame, chain.tip_frame)


def _solver(config, prefer):
    settings = dataclasses.replace(config.settings, prefer=prefer)
    return Solver(config.chain, settings, config.collision, config.solver.world)


def _free(config, q):
    return [hit is None for hit in config.solver.collisions(np.atleast_2d(q))]


def _exact(config, file):
    """Return pinocchio + coal's check of a shipped parameter file's robot and SRDF."""
    return ExactCheck(config, ROBOTS / file.replace('.yaml', '.srdf'))


def _goals(tool):
    return Goals(tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3]), tool[:, :3, :3], {})


def _free_goals(chain, free, rng, count):
    """Return (tool frames, goals, seeds) of random configurations ``free`` accepts."""
    targets = np.array([q for q in chain.random_configurations(rng, 3 * count) if free(q)][:count])
    tool = forward_kinematics(chain, targets)
    return tool, _goals(tool), chain.random_configurations(rng, count)


def _offset_goals(config, exact, count, rng):
    """Return (seeds, known answers): a free seed, and a free answer within 0.05-1 rad."""
    chain = config.chain
    seeds, known = [], []
    while len(seeds) < count:
        seed = chain.random_configurations(rng, 1)[0]
        offset = rng.uniform(-1.0, 1.0, chain.dof)
        offset *= rng.uniform(0.05, 1.0) / np.abs(offset).max()
        if chain.within_limits(seed + offset) and not exact.collides(seed) and \
                not exact.collides(seed + offset):
            seeds.append(seed)
            known.append(seed + offset)
    return np.array(seeds), np.array(known)


def _timed(solve, count):
    answers, times = [], []
    for index in range(count):
        start = time.perf_counter()
        answers.append(solve(index))
        times.append(time.perf_counter() - start)
    return answers, np.array(times)


def _ik_node(solver):
    def solve(position, quaternion, seed):
        result = solver.solve(position, quaternion, seed)
        return result.positions if result.converged else None
    return solve


def _trac_ik(bench_chain, mode):
    peer = TracIK(bench_chain, mode)
    return peer.solve


def _solvers(config, bench_chain, preferences=PREFERENCES):
    named = [(f'ik_node {prefer}', _ik_node(_solver(config, prefer))) for prefer in preferences]
    return named + [(f'TRAC-IK {mode}', _trac_ik(bench_chain, mode))
                    for mode in ('Speed', 'Distance')]


def _nearness(count, log):
    lines = ['### Nearness to the seed', '',
             f'{count} goals per arm: a random free seed, moved by a random joint offset whose '
             'largest joint change is 0.05-1 rad (uniform) to a free known answer. '
             '"farther" counts the goals not answered, or answered with a largest joint '
             f"change above the known answer's + {SLACK:g} rad; changes in [rad]; "
             '"in collision": answers pinocchio + coal find colliding.', '',
             '| arm | solver | answered | farther than known | p50 change | p95 change | '
             'max change | in collision | mean [us] |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |']
    for title, file in ARMS:
        config = _config(file)
        exact = _exact(config, file)
        bench_chain = _bench_chain(title, config)
        seeds, known = _offset_goals(config, exact, count, np.random.default_rng(2015))
        goals = _goals(forward_kinematics(config.chain, known))
        known_change = np.abs(known - seeds).max(axis=1)
        log(f'nearness: {title}')
        for name, solve in _solvers(config, bench_chain):
            answers, times = _timed(lambda i: solve(goals.positions[i], goals.quaternions[i],
                                                    seeds[i]), count)
            met = np.array([check(bench_chain, goals, i, a) for i, a in enumerate(answers)])
            change = np.array([np.abs(np.asarray(a) - s).max() if ok else np.inf
                               for a, s, ok in zip(answers, seeds, met)])
            farther = ~(change <= known_change + SLACK)
            colliding = sum(exact.collides(np.asarray(a, dtype=float))
                            for a, ok in zip(answers, met) if ok)
            solved = change[met]
            lines.append(f'| {title} | {name} | {met.mean():.1%} | {farther.mean():.1%} | '
                         f'{np.median(solved):.3f} | {np.percentile(solved, 95):.3f} | '
                         f'{solved.max():.3f} | {colliding / max(met.sum(), 1):.1%} | '
                         f'{times.mean() * 1e6:.0f} |')
    return '\n'.join(lines)


def _walk(config, steps, rng):
    """Return a joint-space random walk of free configurations, each joint at most 0.02 rad."""
    chain = config.chain
    q = None
    while q is None or not _free(config, q)[0]:
        q = chain.random_configurations(rng, 1)[0]
    walk = [q]
    while len(walk) < steps:
        step = walk[-1] + rng.uniform(-0.02, 0.02, chain.dof)
        if chain.within_limits(step) and _free(config, step)[0]:
            walk.append(step)
    return np.array(walk)


def _streams(steps, log):
    lines = ['### Streams of nearby goals', '',
             f'{steps} tool poses along a random walk (each joint moves at most 0.02 rad a step, '
             'free of collisions), solved in order, each seeded with the previous answer (the '
             "node's `seed: previous`); the first from the walk's start. Steps in [rad]: the "
             'largest joint change between consecutive answers.', '',
             '| arm | solver | answered | largest step | steps > 0.2 rad | of which the tool '
             'moved < 1 cm | largest tool move [mm] |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: |']
    for title, file in ARMS:
        config = _config(file)
        bench_chain = _bench_chain(title, config)
        walk = _walk(config, steps, np.random.default_rng(2016))
        tool = forward_kinematics(config.chain, walk)
        goals = _goals(tool)
        moves = np.linalg.norm(np.diff(tool[:, :3, 3], axis=0), axis=1)
        log(f'streams: {title}')
        for name, solve in _solvers(config, bench_chain, ('first', 'nearest'))[:3]:
            previous, answers, met = walk[0], [], []
            for index in range(steps):
                answer = solve(goals.positions[index], goals.quaternions[index], previous)
                ok = check(bench_chain, goals, index, answer)
                met.append(ok)
                if ok:
                    previous = np.asarray(answer, dtype=float)
                answers.append(previous)
            jumps = np.abs(np.diff(np.array(answers), axis=0)).max(axis=1)
            big = jumps > 0.2
            lines.append(f'| {title} | {name} | {np.mean(met):.1%} | {jumps.max():.3f} | '
                         f'{big.sum()} | {(big & (moves < 0.01)).sum()} | '
                         f'{moves.max() * 1e3:.1f} |')
    return '\n'.join(lines)


def _analytic(chain):
    """Return EAIK's robot for a chain read by ik_node, or None without eaik."""
    try:
        import eaik.pybindings.EAIK as EAIK
    except ImportError:
        return None
    frames, tip = joint_frames(chain, np.zeros(chain.dof))
    axes = np.array([frames[i][:3, :3] @ chain.kernel_arrays[1][i] for i in range(chain.dof)])
    points = np.array([frames[i][:3, 3] for i in range(chain.dof)])
    offsets = np.vstack([points[0], np.diff(points, axis=0), tip[:3, 3] - points[-1]])
    return EAIK.Robot(axes.T, offsets.T, tip[:3, :3], [], True)


def _same(a, b, wrapped, tolerance):
    difference = a - b
    difference[wrapped] = (difference[wrapped] + math.pi) % (2 * math.pi) - math.pi
    return bool(np.all(np.abs(difference) < tolerance))


def _all_solutions(count, log):
    config = _config('ur5.yaml')
    exact = _exact(config, 'ur5.yaml')
    chain = config.chain
    bench_chain = _bench_chain('UR5', config)
    robot = _analytic(chain)
    if robot is None:
        return '### Every solution of a goal\n\nNot run: eaik is not installed (bench extra).'
    rng = np.random.default_rng(2017)
    tool, goals, seeds = _free_goals(chain, lambda q: not exact.collides(q), rng, count)
    solver = config.solver
    wrapped = chain.upper - chain.lower >= 2 * math.pi
    log('all solutions: UR5')
    # Untimed, as for every solver here: the first call loads the kernels and builds the
    # meshes' trees.
    solver.solve_all(goals.positions[0], goals.quaternions[0], seeds[0])
    branches, found, complete, times, eaik_times, attempts = [], [], [], [], [], []
    for index in range(count):
        start = time.perf_counter()
        analytic = robot.calculate_IK(tool[index])
        eaik_times.append(time.perf_counter() - start)
        # Analytic branches that are exact, within the limits (a full-turn joint at some
        # turn) and free: the answers solve_all may give.
        reference = []
        for q, least_squares in zip(np.array(analytic.Q), analytic.is_LS):
            if least_squares or not check(bench_chain, goals, index, q):
                continue
            if not exact.collides(q) and not any(_same(q, r, wrapped, 1e-2) for r in reference):
                reference.append(q)
        start = time.perf_counter()
        answers = solver.solve_all(goals.positions[index], goals.quaternions[index],
                                   seeds[index])
        times.append(time.perf_counter() - start)
        attempts.append(answers.attempts)
        # A branch near a singularity is met by answers a few 1e-3 rad apart.
        matched = [any(_same(r, q, wrapped, 0.05) for q in answers.positions)
                   for r in reference]
        branches.append(len(reference))
        found.append(len(answers))
        complete.append(all(matched))
    times, eaik_times = np.array(times), np.array(eaik_times)
    return '\n'.join([
        '### Every solution of a goal', '',
        f'{count} UR5 goals (tool poses of random free configurations), random seeds. '
        '`solve_all` (budget 20 ms, answers distinct by 0.01 rad, full turns aside) against '
        "EAIK's analytic branches that are exact, within the limits and free by pinocchio + "
        'coal on the meshes (a branch counts as found when an answer lies within 0.05 rad of '
        "it on every joint; the meshes' trees built before the first goal).", '',
        '| | value |', '| --- | ---: |',
        f'| analytic branches per goal (mean, within limits and free) | {np.mean(branches):.2f} |',
        f'| answers found by solve_all per goal (mean) | {np.mean(found):.2f} |',
        f'| goals with every analytic branch found | {np.mean(complete):.1%} |',
        f'| solve_all time per goal, mean / p99 / max [ms] | {times.mean() * 1e3:.2f} / '
        f'{np.percentile(times, 99) * 1e3:.2f} / {times.max() * 1e3:.2f} |',
        f'| goals solved within 20 ms | {np.mean(times <= 0.02):.1%} |',
        f'| solve_all attempts per goal (mean) | {np.mean(attempts):.0f} |',
        f'| EAIK time per goal, mean [us] | {eaik_times.mean() * 1e6:.1f} |'])


def _families(answers, reach):
    """Return each answer's family: the connected parts of answers ``reach`` apart or less."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree
    pairs = cKDTree(answers).query_pairs(reach, p=np.inf, output_type='ndarray')
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(answers), len(answers)))
    return connected_components(graph, directed=False)[1]


def _panda_families(count, log, restarts=10_000, reach=0.4, budget=0.02):
    """
    Return the section of solve_all on the Panda against the families of 10,000 restarts.

    A redundant arm's answers of one goal form continuous families (self-motion
    manifolds, cut by the limits and by collisions). The truth: ``restarts`` random
    seeds solved by ik_node with collision checking off (a batch; plain Newton from each
    seed, not solve_all's search), the converged answers free by pinocchio + coal, and
    their families by single linkage (answers within ``reach`` rad on every joint are
    one family). A family counts as found when an answer of solve_all lies within
    ``reach`` of one of its members.
    """
    config = _config('panda.yaml')
    exact = _exact(config, 'panda.yaml')
    chain = config.chain
    rng = np.random.default_rng(2019)
    _, goals, seeds = _free_goals(chain, lambda q: not exact.collides(q), rng, count)
    plain = Solver(chain, dataclasses.replace(config.settings, max_restarts=0, prefer='first'))
    log('solve_all families: Panda')
    config.solver.solve_all(goals.positions[0], goals.quaternions[0], seeds[0])  # untimed
    families, found, complete, times, samples = [], [], [], [], []
    for index in range(count):
        batch = plain.solve_batch(np.tile(goals.positions[index], (restarts, 1)),
                                  np.tile(goals.quaternions[index], (restarts, 1)),
                                  seeds=chain.random_configurations(rng, restarts))
        truth = batch.positions[batch.converged]
        truth = truth[[not exact.collides(q) for q in truth]]
        family = _families(truth, reach) if len(truth) else np.zeros(0, int)
        start = time.perf_counter()
        answers = config.solver.solve_all(goals.positions[index], goals.quaternions[index],
                                          seeds[index], budget=budget)
        times.append(time.perf_counter() - start)
        hit = set()
        for q in answers.positions:
            near = np.flatnonzero(np.abs(truth - q).max(axis=1) <= reach)
            hit.update(family[near].tolist())
        families.append(len(set(family.tolist())))
        found.append(len(hit))
        complete.append(len(hit) == families[-1])
        samples.append(len(truth))
    times = np.array(times)
    return '\n'.join([
        '### Every family of a Panda goal', '',
        f'{count} Panda goals (tool poses of random free configurations), random seeds. '
        f'Truth: {restarts:,} random seeds per goal solved by plain Newton (collision '
        'checking off, no restarts), the converged answers free by pinocchio + coal on the '
        f'meshes, grouped into families by single linkage (answers within {reach} rad on '
        'every joint are one family: a self-motion manifold, cut by limits and '
        f'collisions). `solve_all` (budget 20 ms, its defaults) finds a family when one of '
        f'its answers lies within {reach} rad of a member.', '',
        '| | value |', '| --- | ---: |',
        f'| free answers of the restarts per goal (mean) | {np.mean(samples):.0f} |',
        f'| families per goal (mean / max) | {np.mean(families):.2f} / {max(families)} |',
        f'| families found by solve_all per goal (mean) | {np.mean(found):.2f} |',
        f'| goals with every family found | {np.mean(complete):.1%} |',
        f'| solve_all time per goal, mean / p99 / max [ms] | {times.mean() * 1e3:.2f} / '
        f'{np.percentile(times, 99) * 1e3:.2f} / {times.max() * 1e3:.2f} |',
        f'| goals solved within 20 ms | {np.mean(times <= 0.02):.1%} |'])


def _measures(count, log):
    config = _config('panda.yaml')
    chain = config.chain
    rng = np.random.default_rng(2018)
    _, goals, seeds = _free_goals(chain, lambda q: _free(config, q)[0], rng, count)
    bench_chain = _bench_chain('Panda', config)
    log('preferences: Panda')
    lines = ['### What the preferences buy on the Panda', '',
             f'{count} goals (tool poses of random free configurations), random seeds. '
             'Limit margin: the smallest distance of a joint from its nearer limit, relative '
             "to its range (0.5 is the middle of every range); manipulability: Yoshikawa's "
             'sqrt(det(J J^T)) of the 6 x 7 Jacobian. Means over the goals each solver '
             'answered.', '',
             '| solver | answered | limit margin | manipulability | mean [us] |',
             '| --- | ---: | ---: | ---: | ---: |']
    rows = {}
    for prefer in ('first', 'centered', 'manipulability'):
        solver = _solver(config, prefer)
        answers, times = _timed(lambda i: solver.solve(goals.positions[i], goals.quaternions[i],
                                                       seeds[i]).positions, count)
        met = [check(bench_chain, goals, i, a) for i, a in enumerate(answers)]
        q = np.array([a for a, ok in zip(answers, met) if ok])
        margin = np.min(np.minimum(q - chain.lower, chain.upper - q) / (chain.upper - chain.lower),
                        axis=1).mean()
        jacobians = kinematics(chain, q)[1]
        manipulability = np.sqrt(np.linalg.det(jacobians @ np.swapaxes(jacobians, 1, 2))).mean()
        rows[prefer] = (margin, manipulability)
        lines.append(f'| ik_node {prefer} | {np.mean(met):.1%} | {margin:.3f} | '
                     f'{manipulability:.4f} | {times.mean() * 1e6:.0f} |')
    margin_gain = rows['centered'][0] / rows['first'][0]
    manipulability_gain = rows['manipulability'][1] / rows['first'][1]
    lines += ['', f'centered lifts the mean limit margin {margin_gain:.2f}x over first; '
              f'manipulability lifts the mean manipulability {manipulability_gain:.2f}x.']
    return '\n'.join(lines)


def run(count=500, steps=1000, log=print):
    """Run the preference benchmark; return its Markdown section."""
    warm_up()
    return '\n\n'.join([_nearness(count, log), _streams(steps, log),
                        _all_solutions(min(count, 200), log),
                        _panda_families(min(count, 50), log), _measures(min(count, 200), log)])
