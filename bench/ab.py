"""
Time two source trees of ik_node against each other, alternated: ``python -m bench.ab A B``.

For a change that must not make anything slower (a refactor, an upgrade): each tree
runs the same probe in a process of its own (``PYTHONPATH=<tree>``, kernels loaded from
its cache first), A, B, A, B, ... so that the machine's load falls on both alike. The
probe times single solves (with and without collision checks), a batch, all solutions
and Cartesian paths on the shipped arms; the table gives each tree's median and the
ratio B / A. The trees need their kernels compiled (``python -m ik_node warm`` in each).
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np

PROBE = r"""
import json, sys, time
from dataclasses import replace
from pathlib import Path
import numpy as np
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core.path import solve_path
from ik_node.core.settings import PathSettings
from ik_node.core.warm import warm_up
from ik_node.params import build_config, read_parameter_file

examples = Path(sys.argv[1])
warm_up()


def solver_of(name, **settings):
    path = examples / f'{name}.yaml'
    solver = build_config(read_parameter_file(path), base_dir=path.parent).solver
    return type(solver)(solver.chain, replace(solver.settings, timeout=10.0, **settings),
                        solver.collision, solver.world)


def goals(chain, count, seed=7):
    rng = np.random.default_rng(seed)
    answers = chain.random_configurations(rng, count)
    tools = [forward_kinematics(chain, q) for q in answers]
    return (np.array([t[:3, 3] for t in tools]),
            np.array([matrix_to_quaternion(t[:3, :3]) for t in tools]),
            chain.random_configurations(rng, count))


times = {}
for name, prefer in (('ur5', 'nearest'), ('panda', 'nearest'), ('panda', 'first'),
                     ('ur5_table', 'nearest'), ('panda_shelf', 'nearest')):
    solver = solver_of(name, prefer=prefer)
    positions, quaternions, seeds = goals(solver.chain, 300)
    started = time.perf_counter()
    for k in range(len(positions)):
        solver.solve(positions[k], quaternions[k], seeds[k])
    times[f'{name} single, {prefer} [us]'] = (time.perf_counter() - started) / 300 * 1e6
solver = solver_of('panda', prefer='first')
positions, quaternions, seeds = goals(solver.chain, 4000)
started = time.perf_counter()
solver.solve_batch(positions, quaternions, seeds)
times['panda batch, first [us a goal]'] = (time.perf_counter() - started) / 4000 * 1e6
solver = solver_of('ur5')
positions, quaternions, seeds = goals(solver.chain, 20)
started = time.perf_counter()
for k in range(20):
    solver.solve_all(positions[k], quaternions[k], seeds[k], budget=0.02)
times['ur5 all solutions [ms a goal]'] = (time.perf_counter() - started) / 20 * 1e3
for name in ('ur5', 'panda'):
    solver = solver_of(name)
    positions, quaternions, seeds = goals(solver.chain, 10)
    points, started = 0, time.perf_counter()
    for k in range(10):
        start = forward_kinematics(solver.chain, seeds[k])[:3, 3]
        result = solve_path(solver, start + np.linspace(0.0, 0.15, 6)[1:, None] * [1, 0, 0],
                            None, seeds[k], PathSettings(timeout=10.0))
        points += len(result)
    times[f'{name} path [us a point]'] = (time.perf_counter() - started) / points * 1e6
print(json.dumps(times))
"""


def _run(tree, examples):
    env = {**os.environ, 'PYTHONPATH': str(tree)}
    done = subprocess.run([sys.executable, '-c', PROBE, str(examples)], capture_output=True,
                          text=True, env=env, cwd=tree, timeout=1800)
    if done.returncode:
        raise SystemExit(f'{tree}: {done.stderr[-2000:]}')
    return json.loads(done.stdout.splitlines()[-1])


def main():
    """Alternate the two trees, then print the table."""
    parser = argparse.ArgumentParser(prog='python -m bench.ab')
    parser.add_argument('before', type=Path, help='the tree to compare against (A)')
    parser.add_argument('after', type=Path, help='the changed tree (B)')
    parser.add_argument('--rounds', type=int, default=3, help='runs of each tree')
    arguments = parser.parse_args()
    examples = Path(__file__).resolve().parent.parent / 'msg_examples'
    runs = {'A': [], 'B': []}
    for round_ in range(arguments.rounds):
        for label, tree in (('A', arguments.before), ('B', arguments.after)):
            runs[label].append(_run(tree.resolve(), examples))
            print(f'round {round_ + 1}: {label} done', file=sys.stderr, flush=True)
    print('| measure | A (median) | B (median) | B / A |\n| --- | ---: | ---: | ---: |')
    for key in runs['A'][0]:
        a = float(np.median([run[key] for run in runs['A']]))
        b = float(np.median([run[key] for run in runs['B']]))
        print(f'| {key} | {a:.1f} | {b:.1f} | {b / a:.3f} |')


if __name__ == '__main__':
    main()
