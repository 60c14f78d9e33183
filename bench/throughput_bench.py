"""
Offline throughput: ``python -m ik_node solve`` on a goal file of a million rows.

The same goals three ways, in fresh processes, on the same machine in the same run:
the library's batch (``Solver.solve_batch`` over blocks of 4096 goals, and in one call
of all the goals, the goals already in memory: the kernel's rate, the faster of the
two counts), the ``solve`` command of this tree (wall time
from start to exit, start-up and all), and the ``solve`` command of ``BEFORE`` (the
commit before this work, checked out into a temporary folder), whose output this
tree's must equal byte for byte. Goals: tool poses of random collision-free Panda
configurations, ``panda.yaml`` (collision checking on, prefer nearest).
"""

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / 'msg_examples' / 'panda.yaml'
# The solve command before this work: csv rows one at a time.
BEFORE = '439811c'

_LIBRARY = r"""
import sys, time, numpy as np
from ik_node.params import build_config, read_parameter_file
config = build_config(read_parameter_file(sys.argv[1]), base_dir=sys.argv[3])
goals = np.load(sys.argv[2])
config.solver.solve_batch(goals[:64, :3], goals[:64, 3:], config.initial_positions)
start = time.perf_counter()
for first in range(0, len(goals), 4096):
    block = goals[first:first + 4096]
    config.solver.solve_batch(block[:, :3], block[:, 3:], config.initial_positions)
blocks = len(goals) / (time.perf_counter() - start)
start = time.perf_counter()
config.solver.solve_batch(goals[:, :3], goals[:, 3:], config.initial_positions)
print(blocks, len(goals) / (time.perf_counter() - start))
"""


def _goals(folder, count):
    from ik_node.core import forward_kinematics, matrix_to_quaternion
    from ik_node.params import build_config, read_parameter_file
    config = build_config(read_parameter_file(PARAMS), base_dir=PARAMS.parent)
    rng = np.random.default_rng(29)
    found = []
    while sum(map(len, found)) < count:
        draws = config.chain.random_configurations(rng, 100_000)
        found.append(draws[[hit is None for hit in config.solver.collisions(draws)]])
    tool = forward_kinematics(config.chain, np.concatenate(found)[:count])
    goals = np.hstack([tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])])
    np.save(folder / 'goals.npy', goals)
    with open(folder / 'goals.csv', 'w') as stream:
        stream.write('x,y,z,qx,qy,qz,qw\n')
        for first in range(0, count, 100_000):
            rows = goals[first:first + 100_000].tolist()
            stream.write(''.join(','.join(map(repr, row)) + '\n' for row in rows))
    return folder / 'goals.csv'


def _command(tree, goals, out):
    """Run a tree's solve command; return (wall seconds, peak RSS in [MB])."""
    from bench.reach_bench import LAUNCHER
    env = dict(os.environ, PYTHONPATH=str(tree))
    start = time.perf_counter()
    done = subprocess.run([sys.executable, '-c', LAUNCHER, sys.executable, '-m', 'ik_node',
                           'solve', '--params', str(PARAMS), '--goals', str(goals), '--out',
                           str(out)], env=env, cwd=tree, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode:
        raise RuntimeError(f'solve failed in {tree}: {done.stderr}')
    return seconds, float(done.stdout.split()[-1])


def _library_rate(folder, params=PARAMS):
    """Return ``solve_batch``'s rates (blocks of 4096, one batch) on the folder's goals."""
    done = subprocess.run([sys.executable, '-c', _LIBRARY, str(params), str(folder / 'goals.npy'),
                           str(PARAMS.parent)], capture_output=True, text=True, check=True,
                          cwd=ROOT)
    return tuple(map(float, done.stdout.split()))


def run(count):
    """Run the throughput benchmark on ``count`` goals; return its Markdown."""
    with tempfile.TemporaryDirectory(prefix='ik_node_throughput_') as folder:
        folder = Path(folder)
        goals = _goals(folder, count)
        before = folder / 'before'
        before.mkdir()
        archive = subprocess.run(['git', 'archive', BEFORE], cwd=ROOT, capture_output=True,
                                 check=True).stdout
        subprocess.run(['tar', '-x', '-C', str(before)], input=archive, check=True)
        # Its kernels compile once here (numba's cache is per source path), not in the timing.
        subprocess.run([sys.executable, '-m', 'ik_node', 'warm'], cwd=before, check=True,
                       env=dict(os.environ, PYTHONPATH=str(before)), capture_output=True)
        rows = []
        for attempt in range(3):
            blocks, whole = _library_rate(folder)
            library = max(blocks, whole)
            now, now_rss = _command(ROOT, goals, folder / 'now.csv')
            old, old_rss = _command(before, goals, folder / 'before.csv')
            same = (folder / 'now.csv').read_bytes() == (folder / 'before.csv').read_bytes()
            rows.append((blocks, whole, library, count / now, now_rss, count / old, old_rss,
                         same))
            print('throughput', rows[-1], file=sys.stderr)
    lines = ['| run | library, blocks of 4096 [goals/s] | library, one batch [goals/s] | '
             '`solve` now [goals/s] | now / library (the faster) | peak RSS now [MB] | '
             '`solve` before [goals/s] | before / library | peak RSS before [MB] | output '
             'byte for byte the same |',
             '| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |']
    for index, (blocks, whole, library, now, now_rss, old, old_rss, same) in \
            enumerate(rows, 1):
        lines.append(f'| {index} | {blocks:,.0f} | {whole:,.0f} | {now:,.0f} | '
                     f'{now / library:.2f} | {now_rss:.0f} | {old:,.0f} | {old / library:.2f} | '
                     f'{old_rss:.0f} | {"yes" if same else "NO"} |')
    return ('The `solve` rates count the whole command, from process start to exit, '
            'start-up (about 2 s: imports, the Panda model, the kernels) included.\n\n' +
            '\n'.join(lines))
