"""
Run the benchmarks and rewrite ``bench/RESULTS.md``: ``python -m bench [--only NAME]``.

NAME is ik, node, path, collision, prefer or startup.

Each benchmark owns one section of RESULTS.md between markers, so one can be re-run
alone without losing the other's numbers.
"""

import argparse
import datetime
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
    parser.add_argument('--only', choices=('ik', 'node', 'path', 'collision', 'prefer',
                                                 'startup'))
    parser.add_argument('--collision-goals', type=int, default=500,
                        help='goals per scene (collision)')
    parser.add_argument('--goals', type=int, default=1000, help='goals per chain (ik)')
    parser.add_argument('--prefer-goals', type=int, default=500,
                        help='offset goals per arm (prefer)')
    parser.add_argument('--seconds', type=float, default=2.0,
                        help='seconds per offered rate (node)')
    parser.add_argument('--paths', type=int, default=100, help='paths per arm (path)')
    arguments = parser.parse_args()
    text = RESULTS.read_text() if RESULTS.exists() else HEADER
    if arguments.only in (None, 'ik'):
        from bench import ik_bench
        body, _ = ik_bench.run(arguments.goals, HERE / 'convergence.png')
        text = _replace_section(text, 'ik', f'## Solver\n\nRun: {_machine()}; '
                                f'{arguments.goals} goals per chain.\n\n{body}')
        RESULTS.write_text(text)
    if arguments.only in (None, 'path'):
        from bench import path_bench
        body = path_bench.run(arguments.paths)
        text = _replace_section(text, 'path', f'## Cartesian paths\n\nRun: {_machine()}.\n\n'
                                f'{body}')
        RESULTS.write_text(text)
    if arguments.only in (None, 'collision'):
        from bench import collision_bench
        body = collision_bench.run(arguments.collision_goals)
        text = _replace_section(text, 'collision', f'## Collision-free IK\n\nRun: '
                                f'{_machine()}.\n\n{body}')
        RESULTS.write_text(text)
    if arguments.only in (None, 'prefer'):
        from bench import prefer_bench
        body = prefer_bench.run(arguments.prefer_goals)
        text = _replace_section(text, 'prefer', f'## Which answer\n\nRun: {_machine()}.\n\n'
                                f'{body}')
        RESULTS.write_text(text)
    if arguments.only in (None, 'startup'):
        from bench import startup_bench
        body = startup_bench.run()
        text = _replace_section(text, 'startup', f'## Start-up\n\nRun: {_machine()}.\n\n'
                                f'{body}')
        RESULTS.write_text(text)
    if arguments.only in (None, 'node'):
        from bench import node_bench
        body = node_bench.run(arguments.seconds)
        text = _replace_section(text, 'node', f'## Node\n\nRun: {_machine()}.\n\n{body}')
        RESULTS.write_text(text)


if __name__ == '__main__':
    main()
