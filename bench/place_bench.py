"""
Base placement: targets made from base places the search is not told, found and verified.

Per arm and count, targets are the tool poses of random self-collision-free
configurations seen from a hidden place (off the search's grid); the search ranks
places by its map and verifies the best by solving every target. Reported: the time to
the answer from an empty map cache and from a cached map, the verified share of the best
place, and, for the smaller sets, the same search brute-forced (every candidate of a
10 cm, 12-yaw grid verified by IK) as the truth of the best share. With obstacles: the
Panda's shelf, in the world frame, the hidden place facing it. Reuleaux's and capability
maps' published times are beside them.
"""

import tempfile
import time

from bench.collision_bench import _COMPARTMENT, EXAMPLES
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core.place import _solve_from, place_base
from ik_node.core.reach import map_solver
from ik_node.core.rotations import quaternion_to_matrix
from ik_node.params import build_config, read_parameter_file
import numpy as np

CASES = (('Panda', 'panda.yaml', (1.237, 0.418, -2.2)),
         ('UR5', 'ur5.yaml', (-0.613, 0.871, 0.9)),
         ('Panda before its shelf', 'panda_shelf.yaml', (0.0, 0.0, 0.0)))
COUNTS = (20, 100, 1000)
BRUTE_FORCE_UP_TO = 20


def _turn(yaw):
    return np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0],
                     [0.0, 0.0, 1.0]])


def _targets(config, count, place, rng, inside=None):
    solver = config.solver
    free = []
    while len(free) < count:
        draws = config.chain.random_configurations(rng, 20 * count)
        if inside is not None:
            tool = forward_kinematics(config.chain, draws)[:, :3, 3]
            draws = draws[np.all((tool >= inside[0]) & (tool <= inside[1]), axis=1)]
        free += [q for q in draws if solver.exactly_free(q)]
    tool = forward_kinematics(config.chain, np.array(free[:count]))
    pose = np.eye(4)
    pose[:3, :3], pose[:2, 3] = _turn(place[2]), place[:2]
    world = pose @ tool
    return np.column_stack([world[:, :3, 3], matrix_to_quaternion(world[:, :3, :3])])


def _brute_force(solver, targets, region):
    """Return the best share of every place of a 10 cm, 12-yaw grid, each verified."""
    solver = map_solver(solver, 5)  # as the search screens: 5 restarts a target
    rotations = quaternion_to_matrix(targets[:, 3:])
    best = 0.0
    for x in np.arange(region[0], region[1] + 1e-9, 0.1):
        for y in np.arange(region[2], region[3] + 1e-9, 0.1):
            for yaw in np.arange(12) * np.pi / 6:
                solved = _solve_from(solver, targets, rotations, (x, y, yaw, 0.0), 0)
                if solved is not None:
                    best = max(best, solved[0].share)
    return best


def run(log=print):
    """Run the placement benchmark; return its Markdown section."""
    lines = ['| arm | targets | empty cache [s] | cached map [s] | verified share of the best '
             '| brute force, 10 cm x 12 yaws: best share [s] | best place found (hidden) |',
             '| --- | ---: | ---: | ---: | ---: | ---: | --- |']
    rng = np.random.default_rng(42)
    for name, file, hidden in CASES:
        config = build_config(read_parameter_file(EXAMPLES / file), base_dir=EXAMPLES)
        inside = _COMPARTMENT if 'shelf' in file else None
        for count in COUNTS:
            log(f'{name}, {count} targets')
            targets = _targets(config, count, hidden, rng, inside)
            with tempfile.TemporaryDirectory() as cache:
                began = time.perf_counter()
                cold = place_base(config.solver, targets, cache_dir=cache)
                cold_seconds = time.perf_counter() - began
                began = time.perf_counter()
                warm = place_base(config.solver, targets, cache_dir=cache)
                warm_seconds = time.perf_counter() - began
            best = warm.places[0]
            truth = '-'
            if count <= BRUTE_FORCE_UP_TO:
                xs, ys = warm.grid
                began = time.perf_counter()
                share = _brute_force(config.solver, targets, (xs[0], xs[-1], ys[0], ys[-1]))
                truth = f'{100 * share:.1f} % [{time.perf_counter() - began:.0f} s]'
            del cold
            lines.append(
                f'| {name} | {count} | {cold_seconds:.1f} | {warm_seconds:.1f} | '
                f'{100 * best.share:.1f} % | {truth} | ({best.x:.3f}, {best.y:.3f}, '
                f'{np.degrees(best.yaw):.0f} deg) ({hidden[0]:g}, {hidden[1]:g}, '
                f'{np.degrees(hidden[2]):.0f} deg) |')
    lines += ['', 'Published, for comparison (not run here): Reuleaux (ROS-Industrial) inverts '
              'its map for base placement with IKFast (6-joint arms only), maps below 5 cm '
              '"can take hours"; capability maps for the PR2 took 25 min at 5 cm and 3 h at '
              '2.5 cm. Neither verifies its answer with IK solutions. The yaw of a place is '
              "partly interchangeable with an arm's first joint, so the best place found may "
              'stand at another yaw than the hidden one and reach as many targets.']
    return '\n'.join(lines)
