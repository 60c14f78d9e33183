"""
The offline command: ``python -m ik_node solve`` solves a CSV file of goals without ROS.

It reads the node's own parameter file, so a chain tried offline is the chain the node
will serve, and it solves the file a batch at a time, so memory stays bounded however
long the file is and the answers are the same whatever the batch size.
"""

import argparse
import csv
from pathlib import Path
import sys

from ik_node.core import IKError, METHODS
from ik_node.params import build_config, read_parameter_file
import numpy as np

__all__ = ['main']

_POSITION_HEADERS = {2: ['x', 'y'], 3: ['x', 'y', 'z']}
_POSE_HEADER = ['x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']
DEFAULT_BATCH_SIZE = 4096


class CommandError(Exception):
    """A problem with the command's input, reported as one line on stderr."""


def _parser():
    parser = argparse.ArgumentParser(
        prog='python -m ik_node',
        description='Newton IK for serial chains: solve goals offline, without ROS.')
    commands = parser.add_subparsers(dest='command', required=True)
    solve = commands.add_parser('solve', help='solve a CSV file of goals')
    solve.add_argument('--params', required=True, type=Path,
                       help='ROS 2 parameter file (ik_node: ros__parameters: ...)')
    solve.add_argument('--goals', required=True, type=Path,
                       help='CSV with header x,y (planar), x,y,z or x,y,z,qx,qy,qz,qw')
    solve.add_argument('--seeds', type=Path,
                       help='CSV with one column per joint, headed by joint names')
    solve.add_argument('--out', type=Path, help='output CSV (default: stdout)')
    solve.add_argument('--method', choices=METHODS, help='override the method parameter')
    solve.add_argument('--batch-size', type=int, default=DEFAULT_BATCH_SIZE,
                       help=f'goals per vectorized solve (default {DEFAULT_BATCH_SIZE}; '
                            '1 solves one goal at a time)')
    return parser


def main(argv=None):
    """
    Run the command line; return the exit status.

    :param argv: arguments without the program name; default ``sys.argv[1:]``
    :return: 0 on success, 2 on bad input
    """
    arguments = _parser().parse_args(argv)
    try:
        if arguments.batch_size < 1:
            raise CommandError(f'--batch-size must be at least 1, got {arguments.batch_size}')
        return _solve(arguments)
    except OSError as error:
        message = f'{error.strerror}: {error.filename}' if error.filename else str(error)
    except UnicodeDecodeError as error:
        message = f'an input file is not UTF-8 text ({error.reason})'
    except (CommandError, IKError, csv.Error) as error:
        message = str(error)
    print(f'ik_node solve: error: {message}', file=sys.stderr)
    return 2


def _solve(arguments):
    values = read_parameter_file(arguments.params)
    if arguments.method:
        values['method'] = arguments.method
    config = build_config(values, base_dir=arguments.params.resolve().parent)
    chain = config.chain
    with open(arguments.goals, newline='', encoding='utf-8') as goals_file:
        goals = csv.reader(goals_file)
        header = [name.strip() for name in next(goals, [])]
        pose = _check_goal_header(header, chain, arguments.goals)
        seeds_file = open(arguments.seeds, newline='', encoding='utf-8') if arguments.seeds \
            else None
        out_file = open(arguments.out, 'w', newline='', encoding='utf-8') if arguments.out \
            else sys.stdout
        try:
            seeds = _seed_reader(seeds_file, chain, arguments.seeds) if seeds_file else None
            writer = csv.writer(out_file, lineterminator='\n')
            writer.writerow(['converged', 'iterations', 'position_error', 'orientation_error',
                             *chain.joint_names])
            progress = _Progress(arguments.goals) if sys.stderr.isatty() else None
            line = 1
            for rows in _batches(goals, arguments.batch_size):
                goal_array = _numbers(rows, len(header), arguments.goals, line)
                seed_array = config.initial_positions if seeds is None else seeds(len(rows), line)
                result = config.solver.solve_batch(
                    goal_array[:, :chain.goal_size], goal_array[:, 3:] if pose else None,
                    seed_array)
                for index in range(len(result)):
                    writer.writerow([
                        'true' if result.converged[index] else 'false',
                        int(result.iterations[index]), repr(float(result.position_error[index])),
                        repr(float(result.orientation_error[index])),
                        *(repr(float(v)) for v in result.positions[index])])
                line += len(rows)
                if progress:
                    progress.update(line - 1)
            if progress:
                progress.finish()
        finally:
            if seeds_file:
                seeds_file.close()
            if arguments.out:
                out_file.close()
    return 0


def _check_goal_header(header, chain, path):
    if chain.planar:
        expected = [_POSITION_HEADERS[2]]
    else:
        expected = [_POSITION_HEADERS[3], _POSE_HEADER]
    if header not in expected:
        raise CommandError(f'{path}: header {",".join(header) or "(empty)"} does not fit this '
                           f'chain; expected {" or ".join(",".join(e) for e in expected)}')
    return header == _POSE_HEADER


def _batches(reader, size):
    rows = []
    for row in reader:
        if not row or not any(cell.strip() for cell in row):
            continue
        rows.append(row)
        if len(rows) == size:
            yield rows
            rows = []
    if rows:
        yield rows


def _numbers(rows, width, path, first_line):
    try:
        array = np.array([[float(cell) for cell in row] for row in rows])
    except ValueError:
        array = None
    if array is None or array.ndim != 2 or array.shape[1] != width:
        for offset, row in enumerate(rows):
            try:
                if len(row) != width:
                    raise ValueError
                [float(cell) for cell in row]
            except ValueError:
                raise CommandError(f'{path}: data row {first_line + offset} must hold {width} '
                                   f'numbers, got {",".join(row)!r}') from None
    bad = ~np.all(np.isfinite(array), axis=1)
    if bad.any():
        row = int(np.argmax(bad))
        raise CommandError(f'{path}: data row {first_line + row} is not finite: '
                           f'{",".join(rows[row])}')
    return array


def _seed_reader(stream, chain, path):
    reader = csv.reader(stream)
    header = [name.strip() for name in next(reader, [])]
    missing = [name for name in chain.joint_names if name not in header]
    if missing:
        raise CommandError(f'{path}: header lacks joint column(s) {", ".join(missing)}; '
                           f'the chain\'s joints are {", ".join(chain.joint_names)}')
    columns = [header.index(name) for name in chain.joint_names]
    rows = (row for row in reader if row and any(cell.strip() for cell in row))

    def take(count, first_line):
        chunk = []
        for _ in range(count):
            row = next(rows, None)
            if row is None:
                raise CommandError(f'{path}: has fewer seed rows than there are goals '
                                   f'(ran out at goal {first_line + len(chunk)})')
            chunk.append(row)
        return _numbers([[row[c] for c in columns] for row in chunk], chain.dof, path,
                        first_line)
    return take


class _Progress:
    """A one-line progress bar on stderr, for terminals only."""

    def __init__(self, path):
        with open(path, 'rb') as stream:
            self.total = max(sum(1 for _ in stream) - 1, 1)

    def update(self, done):
        width = 30
        filled = int(width * done / self.total)
        sys.stderr.write(f'\r[{"#" * filled}{"." * (width - filled)}] {done}/{self.total} goals')
        sys.stderr.flush()

    def finish(self):
        sys.stderr.write('\n')
