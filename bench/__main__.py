"""
Run the benchmarks and rewrite ``bench/RESULTS.md``: ``python -m bench [--only NAME]``.

NAME is ik, node, path, collision, cloud, robot, prefer, startup, reach or throughput.

Each benchmark owns one section of RESULTS.md between markers, so one can be re-run
alone without losing the other's numbers.
"""

import argparse
import datetime
import importlib
import os
from pathlib import Path
import platform
import re

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / 'RESULTS.md'
HEADER = '# Benchmark results\n\nWritten by `bash dev.sh bench` (`python -m bench`). '\
    'Numbers from one run on one shared machine: compare ratios within a table, not ' \
    'absolute times across runs.\n'


def _machine():
    model = platform.processor() or 'unknown CPU'
    try:
        with open('/proc/cpuinfo') as stream:
            model = next(line.split(':', 1)[1].strip() for line in stream
                         if line.startswith('model name'))
    except (OSError, StopIteration):
        pass
    return (f'{datetime.date.today()}, {model}, {os.cpu_count()} cores, Python '
            f'{platform.python_version()}, numpy {np.__version__}')


def _replace_section(text, name, body):
    start, end = f'<!-- {name} -->', f'<!-- /{name} -->'
    block = f'{start}\n{body.strip()}\n{end}'
    if start in text:
        return re.sub(re.escape(start) + '.*?' + re.escape(end), lambda _: block, text,
                      flags=re.S)
    return text.rstrip() + '\n\n' + block + '\n'


def main():
    """Run the chosen benchmarks and write their sections."""
    parser = argparse.ArgumentParser(prog='python -m bench')
    parser.add_argument('--only', choices=[benchmark[0] for benchmark in _BENCHMARKS])
    parser.add_argument('--collision-goals', type=int, default=500,
                        help='goals per scene (collision)')
    parser.add_argument('--goals', type=int, default=1000, help='goals per chain (ik)')
    parser.add_argument('--cloud-goals', type=int, default=300, help='goals per scene (cloud)')
    parser.add_argument('--cloud-dds-goals', type=int, default=100,
                        help='goals per scene (cloud_dds)')
    parser.add_argument('--robot-goals', type=int, default=200, help='goals per robot (robot)')
    parser.add_argument('--prefer-goals', type=int, default=500,
                        help='offset goals per arm (prefer)')
    parser.add_argument('--speed-goals', type=int, default=1000,
                        help='goals per set and arm (speed)')
    parser.add_argument('--seconds', type=float, default=2.0,
                        help='seconds per offered rate (node)')
    parser.add_argument('--paths', type=int, default=100, help='paths per arm (path)')
    parser.add_argument('--throughput-goals', type=int, default=1_000_000,
                        help='rows of the goal file (throughput)')
    arguments = parser.parse_args()
    text = RESULTS.read_text() if RESULTS.exists() else HEADER
    for name, title, run, detail in _BENCHMARKS:
        if arguments.only in (None, name):
            body = run(importlib.import_module(f'bench.{name}_bench'), arguments)
            text = _replace_section(text, name, f'## {title}\n\nRun: {_machine()}'
                                    f'{detail(arguments)}.\n\n{body}')
            RESULTS.write_text(text)


# Each benchmark in the order they run: its name (module bench.<name>_bench and section
# marker), its section's title, how it runs on the arguments, and what the run line adds.
_BENCHMARKS = (
    ('ik', 'Solver', lambda module, a: module.run(a.goals, HERE / 'convergence.png')[0],
     lambda a: f'; {a.goals} goals per chain'),
    ('path', 'Cartesian paths', lambda module, a: module.run(a.paths), lambda a: ''),
    ('collision', 'Collision-free IK', lambda module, a: module.run(a.collision_goals),
     lambda a: ''),
    ('cloud', 'Point-cloud obstacles', lambda module, a: module.run(a.cloud_goals),
     lambda a: f'; {a.cloud_goals} goals per scene'),
    ('cloud_dds', 'Point clouds over DDS', lambda module, a: module.run(a.cloud_dds_goals),
     lambda a: f'; {a.cloud_dds_goals} goals per scene'),
    ('robot', 'Your robot', lambda module, a: module.run(a.robot_goals),
     lambda a: f'; {a.robot_goals} goals per robot, no SRDF'),
    ('prefer', 'Which answer', lambda module, a: module.run(a.prefer_goals), lambda a: ''),
    ('servo', 'Servo', lambda module, a: module.run(), lambda a: ''),
    ('speed', 'Speed to the limit', lambda module, a: module.run(a.speed_goals),
     lambda a: f'; {a.speed_goals} goals per set and arm'),
    ('place', 'Base placement', lambda module, a: module.run(), lambda a: ''),
    ('startup', 'Start-up', lambda module, a: module.run(), lambda a: ''),
    ('node', 'Node', lambda module, a: module.run(a.seconds), lambda a: ''),
    ('reach', 'Reachability maps', lambda module, a: module.run(), lambda a: ''),
    ('throughput', 'Offline throughput', lambda module, a: module.run(a.throughput_goals),
     lambda a: f'; {a.throughput_goals} Panda pose goals'),
)

if __name__ == '__main__':
    main()
