"""
Record what the kernels answer on fixed goals, paths and maps, or compare with a record.

``python -m bench.fingerprint --out F.npz`` solves a fixed set of cases (every method
and preference on the shipped arms with their scenes, batches, all solutions, timed
paths, a reachability chunk), untimed so that no answer depends on the machine's load,
and stores every array. ``--compare F.npz`` solves them again and says which differ,
bit for bit. Run it before and after a change that must not change answers (a
refactor of the kernels, an upgrade), from two checkouts.
"""

import argparse
from dataclasses import replace
from pathlib import Path
import sys

from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core.path import solve_path
from ik_node.core.reach import map_solver, plan_map, solve_chunk
from ik_node.core.settings import METHODS, PathSettings, PREFERENCES
from ik_node.params import build_config, read_parameter_file
import numpy as np

EXAMPLES = Path(__file__).resolve().parent.parent / 'msg_examples'
# Parameter files and goals per case: planar, and each arm with and without its scene.
CASES = (('planar3', 60), ('ur5', 60), ('ur5_table', 60), ('panda', 60), ('panda_shelf', 60))
UNTIMED = 60.0


def _config(name):
    path = EXAMPLES / f'{name}.yaml'
    return build_config(read_parameter_file(path), base_dir=path.parent)


def _goals(chain, count, rng):
    seeds = chain.random_configurations(rng, count)
    answers = chain.random_configurations(rng, count)
    poses = [forward_kinematics(chain, q) for q in answers]
    if chain.planar:
        return np.array([pose[:2, 3] for pose in poses]), None, seeds
    return (np.array([pose[:3, 3] for pose in poses]),
            np.array([matrix_to_quaternion(pose[:3, :3]) for pose in poses]), seeds)


def _solve_cases(name, count):
    config = _config(name)
    base = config.solver
    chain = base.chain
    rng = np.random.default_rng(sum(map(ord, name)))
    positions, quaternions, seeds = _goals(chain, count, rng)
    record = {}
    for method in METHODS:
        for prefer in PREFERENCES:
            settings = replace(base.settings, method=method, prefer=prefer, timeout=UNTIMED)
            solver = type(base)(chain, settings, base.collision, base.world)
            answers, statuses = [], []
            for k in range(count // (1 if prefer == 'nearest' else 3)):
                orientation = None if quaternions is None else quaternions[k]
                result = solver.solve(positions[k], orientation, seeds[k])
                answers.append(result.positions)
                statuses.append([result.converged, result.iterations, result.restarts])
            record[f'{name}/solve/{method}/{prefer}'] = np.array(answers)
            record[f'{name}/solve/{method}/{prefer}/status'] = np.array(statuses, dtype=float)
    solver = type(base)(chain, replace(base.settings, timeout=UNTIMED), base.collision,
                        base.world)
    batch = solver.solve_batch(positions, quaternions, seeds)
    record[f'{name}/batch'] = batch.positions
    record[f'{name}/batch/converged'] = batch.converged
    for k in range(4):
        orientation = None if quaternions is None else quaternions[k]
        solutions = solver.solve_all(positions[k], orientation, seeds[k], budget=UNTIMED)
        record[f'{name}/all/{k}'] = np.array(solutions.positions)
    path_settings = replace(PathSettings(), timeout=UNTIMED)
    for k in range(6):
        start = forward_kinematics(chain, seeds[k])[:len(positions[k]), 3]
        ends = np.linspace(start, positions[k], 5)[1:]
        path = solve_path(solver, ends, None, seeds[k], path_settings)
        record[f'{name}/path/{k}'] = path.positions
        record[f'{name}/path/{k}/times'] = np.asarray(path.times, dtype=float)
    if not chain.planar:
        plan = plan_map(chain, 0.2, 4)
        mapper = map_solver(solver, 2)
        record[f'{name}/map'] = solve_chunk(mapper, plan, 0)
    return record


def record_all():
    """Return {case name: array} for every case."""
    record = {}
    for name, count in CASES:
        record.update(_solve_cases(name, count))
        print(f'{name}: {sum(key.startswith(name + "/") for key in record)} arrays',
              file=sys.stderr, flush=True)
    return record


def main():
    """Record or compare."""
    parser = argparse.ArgumentParser(prog='python -m bench.fingerprint')
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument('--out', type=Path, help='write the record here (.npz)')
    group.add_argument('--compare', type=Path, help='compare with this record (.npz)')
    arguments = parser.parse_args()
    record = record_all()
    if arguments.out:
        np.savez_compressed(arguments.out, **record)
        print(f'{len(record)} arrays written to {arguments.out}')
        return 0
    stored = dict(np.load(arguments.compare))
    differ = sorted(key for key in set(stored) | set(record)
                    if key not in stored or key not in record
                    or stored[key].shape != record[key].shape
                    or stored[key].tobytes() != record[key].tobytes())
    values = sum(array.size for array in record.values())
    print(f'{len(record)} arrays ({values} values) compared: '
          f'{"all the same, bit for bit" if not differ else f"{len(differ)} differ"}')
    for key in differ:
        print(f'  differs: {key}')
    return 1 if differ else 0


if __name__ == '__main__':
    sys.exit(main())
