"""
The offline commands: goal files, every answer of a goal, and Cartesian paths, no ROS.

``python -m ik_node solve`` solves a CSV file of goals, ``python -m ik_node solutions``
lists the distinct answers of one goal, ``python -m ik_node path`` solves a file of path
waypoints into a timed joint trajectory.

It reads the node's own parameter file, so a chain tried offline is the chain the node
will serve. ``solve`` solves the file a batch at a time, so memory stays bounded however
long the file is and the answers are the same whatever the batch size.
"""

import argparse
from collections import deque
from concurrent.futures import ThreadPoolExecutor
import csv
import os
from pathlib import Path
import stat
import sys
import time

from ik_node.core import IKError, METHODS, PREFERENCES
from ik_node.core.limits import MAX_BATCH_SIZE, parse_decimal, shorten_text
from ik_node.core.path import solve_path
from ik_node.files import (answer_rows, CommandError, number_blocks, numbers,
                           POSE_HEADER as _POSE_HEADER, POSITION_HEADERS as _POSITION_HEADERS,
                           read_waypoints)
from ik_node.params import build_config, read_parameter_file
from ik_node.placing import add_place_parser, run_place
import numba
import numpy as np

__all__ = ['CommandError', 'main']

DEFAULT_BATCH_SIZE = 4096
DEFAULT_MAP_RESTARTS = 0
#: Blocks of a goal file (or chunks of a map) solved at once while the one before them
#: is written: two, so that the cores a block's last slices leave idle start on the next.
SOLVING_BLOCKS = 2


def _blocks_at_once():
    """Return the blocks to solve at once: one when numba may use one thread only."""
    return SOLVING_BLOCKS if numba.get_num_threads() > 1 else 1


def _parser():
    parser = argparse.ArgumentParser(
        prog='python -m ik_node',
        description='Newton IK for serial chains: solve goals offline, without ROS.',
        epilog="Each command takes the node's parameter file (--params). Documentation: "
               'docs/library.md; every parameter: docs/parameters.md.')
    commands = parser.add_subparsers(dest='command', required=True)
    add_place_parser(commands)
    solve = commands.add_parser('solve', help='solve a CSV file of goals')
    solve.add_argument('--params', required=True, type=Path,
                       help='ROS 2 parameter file (ik_node: ros__parameters: ...)')
    solve.add_argument('--goals', required=True, type=Path,
                       help='CSV with header x,y (planar), x,y,z or x,y,z,qx,qy,qz,qw')
    solve.add_argument('--seeds', type=Path,
                       help='CSV with one column per joint, headed by joint names')
    solve.add_argument('--out', type=Path, help='output CSV (default: stdout)')
    solve.add_argument('--method', choices=METHODS, help='override the method parameter')
    solve.add_argument('--prefer', choices=PREFERENCES, help='override the prefer parameter')
    solve.add_argument('--scheduler', default=os.environ.get('DASK_SCHEDULER_ADDRESS'),
                       help='Dask scheduler address (default $DASK_SCHEDULER_ADDRESS): solve '
                            "the batches on the cluster's workers")
    solve.add_argument('--quiet', action='store_true', help='no progress bar on a terminal')
    solve.add_argument('--batch-size', type=int, default=DEFAULT_BATCH_SIZE,
                       help=f'goals per parallel batch solve (default {DEFAULT_BATCH_SIZE}; '
                            '1 solves one goal at a time)')
    path = commands.add_parser(
        'path', help='solve a Cartesian path into a timed joint trajectory',
        description='Solve a Cartesian path. Writes one row per trajectory point '
                    '(time_from_start, joint positions, velocities, accelerations); the '
                    'fraction '
                    'achieved and the stop reason go to stderr. Exit status 0 when the '
                    'whole path is achieved, 1 when only part of it, 2 on bad input.')
    path.add_argument('--params', required=True, type=Path,
                      help='ROS 2 parameter file (ik_node: ros__parameters: ...)')
    path.add_argument('--waypoints', required=True, type=Path,
                      help='CSV with header x,y (planar), x,y,z or x,y,z,qx,qy,qz,qw; or a '
                           'nav_msgs/Path YAML file as msg_examples holds')
    path.add_argument('--seed', type=Path,
                      help='CSV headed by joint names with one row: where the path starts '
                           '(default initial_positions)')
    path.add_argument('--out', type=Path, help='output CSV (default: stdout)')
    path.add_argument('--method', choices=METHODS, help='override the method parameter')
    solutions = commands.add_parser(
        'solutions', help='list the distinct answers of one goal',
        description='Find the distinct answers of one goal within a time budget. Writes '
                    'one row per answer, the preferred first (joint positions, position '
                    "and orientation errors, the preference's measure); the count goes to "
                    'stderr. Exit status 0 when an answer was found, 1 when none, 2 on '
                    'bad input.')
    solutions.add_argument('--params', required=True, type=Path,
                           help='ROS 2 parameter file (ik_node: ros__parameters: ...)')
    solutions.add_argument('--goal', required=True, type=float, nargs='+',
                           metavar='VALUE',
                           help='X Y (planar), X Y Z, or X Y Z QX QY QZ QW')
    solutions.add_argument('--seed', type=Path,
                           help='CSV headed by joint names with one row: the reference of '
                                'nearest and the first start (default initial_positions)')
    solutions.add_argument('--timeout', type=float, default=0.02,
                           help='time budget in [s] (default 0.02)')
    solutions.add_argument('--out', type=Path, help='output CSV (default: stdout)')
    solutions.add_argument('--method', choices=METHODS,
                           help='override the method parameter')
    solutions.add_argument('--prefer', choices=PREFERENCES,
                           help='override the prefer parameter (the order of the rows)')
    reach = commands.add_parser(
        'reach', help='compute a reachability map into an HDF5 file',
        description='Solve every voxel of a grid at many tool orientations and write the '
                    "reachability index of each voxel (Reuleaux's HDF5 layout). A summary "
                    'line goes to stderr. Exit status 0 on success, 2 on bad input, 130 when '
                    'interrupted (no output file is left).')
    reach.add_argument('--params', required=True, type=Path,
                       help='ROS 2 parameter file (ik_node: ros__parameters: ...)')
    reach.add_argument('--resolution', type=float, default=0.05,
                       help='voxel edge in [m] (default 0.05)')
    reach.add_argument('--orientations', type=int, default=50,
                       help='tool orientations per voxel (default 50)')
    reach.add_argument('--extent', nargs='+', default=['auto'], metavar='VALUE',
                       help="auto (the box of the chain's reach) or X0 X1 Y0 Y1 Z0 Z1 in [m]")
    reach.add_argument('--restarts', type=int, default=DEFAULT_MAP_RESTARTS,
                       help='restarts per pose from seeded random configurations (default '
                            f'{DEFAULT_MAP_RESTARTS}); more finds more of the hard poses')
    reach.add_argument('--out', required=True, type=Path, help='output HDF5 file')
    reach.add_argument('--plot', type=Path, help='also draw the map into this PNG file')
    reach.add_argument('--scheduler', default=os.environ.get('DASK_SCHEDULER_ADDRESS'),
                       help='Dask scheduler address (default $DASK_SCHEDULER_ADDRESS); '
                            "without it the map is solved on this machine's cores")
    reach.add_argument('--quiet', action='store_true',
                       help='no progress bar and no summary line')
    markers = commands.add_parser(
        'markers', help='publish a map as RViz markers (needs ROS)',
        description='Publish a reachability map as a visualization_msgs/MarkerArray on '
                    'reachability (transient local), one cube per voxel coloured by its '
                    'index, until Ctrl-C. The same as ros2 run ik_node reach_markers.')
    markers.add_argument('map', type=Path, help='HDF5 map written by reach (or Reuleaux)')
    srdf = commands.add_parser(
        'srdf', help='write the link pairs never checked as an SRDF to review and ship',
        description="Decide the robot's link pairs as when it has no SRDF (adjacent, on one "
                    "rigid body, and MoveIt Setup Assistant's sampled rules on the real "
                    'meshes: in collision by default, always, never in 10,000 samples) and '
                    'write them as <disable_collisions> elements.')
    srdf.add_argument('--params', required=True, type=Path,
                      help='ROS 2 parameter file (its srdf_file is ignored)')
    srdf.add_argument('--out', type=Path, help='output SRDF (default: stdout)')
    commands.add_parser(
        'warm', help="compile the solver's kernels into numba's cache (once per install)",
        description="Compile the solver's kernels, or load them, into numba's on-disk "
                    'cache, so that the first node start or solve after it loads them in a '
                    'second. A colcon build does this itself; run it after pip install.')
    return parser


def _warm():
    import time
    from ik_node.core.warm import kernels_cached, warm_up
    cached = kernels_cached()
    start = time.perf_counter()
    warm_up()
    words = 'loaded from the cache' if cached else 'compiled into the cache'
    print(f'solver kernels {words} in {time.perf_counter() - start:.1f} s', file=sys.stderr)
    return 0


def main(argv=None):
    """
    Run the command line; return the exit status.

    :param argv: arguments without the program name; default ``sys.argv[1:]``
    :return: 0 on success, 2 on bad input
    """
    arguments = _parser().parse_args(argv)
    try:
        if arguments.command == 'warm':
            return _warm()
        if arguments.command == 'path':
            return _path(arguments)
        if arguments.command == 'solutions':
            return _solutions(arguments)
        if arguments.command == 'reach':
            return _reach(arguments)
        if arguments.command == 'srdf':
            return _srdf(arguments)
        if arguments.command == 'place':
            return run_place(arguments)
        if arguments.command == 'markers':
            from ik_node.reach_markers import main as markers_main
            return markers_main([str(arguments.map)])
        if not 1 <= arguments.batch_size <= MAX_BATCH_SIZE:
            raise CommandError(f'--batch-size must be within 1 .. {MAX_BATCH_SIZE}, got '
                               f'{arguments.batch_size}')
        return _solve(arguments)
    except KeyboardInterrupt:
        print(f'ik_node {arguments.command}: interrupted', file=sys.stderr)
        return 130
    except OSError as error:
        message = f'{error.strerror}: {error.filename}' if error.filename else str(error)
    except UnicodeDecodeError as error:
        message = f'an input file is not UTF-8 text ({error.reason})'
    except (CommandError, IKError, csv.Error) as error:
        message = str(error)
    print(f'ik_node {arguments.command}: error: {message}', file=sys.stderr)
    return 2


def _srdf(arguments):
    from ik_node.core.pairs import srdf_text
    from ik_node.core.urdf import parse_urdf
    values = read_parameter_file(arguments.params)
    values['srdf_file'] = ''
    config = build_config(values, base_dir=arguments.params.resolve().parent)
    model = config.collision
    if model is None:
        raise CommandError(f'no collision model to decide pairs for: {config.collision_check}')
    _refuse_overwriting_inputs(arguments, (('--params', arguments.params),))
    name = parse_urdf(config.urdf_text).get('name') or 'robot'
    exact = 'the real geometry' if model.exact is not None else 'the spheres'
    text = srdf_text(name, model.skipped, f'pairs decided on {exact}; '
                     f'{model.describe_pairs()}')
    if arguments.out:
        arguments.out.write_text(text, encoding='utf-8')
    else:
        sys.stdout.write(text)
    print(f'ik_node srdf: {model.describe_pairs()}', file=sys.stderr)
    return 0


def _config(arguments):
    """Return the ``Config`` of ``--params``, with ``--method`` and ``--prefer`` over it."""
    values = read_parameter_file(arguments.params)
    for name in ('method', 'prefer'):
        if getattr(arguments, name, None):
            values[name] = getattr(arguments, name)
    return build_config(values, base_dir=arguments.params.resolve().parent)


def _seed(arguments, config):
    """Return the ``--seed`` file's configuration, or the configuration's initial one."""
    if not arguments.seed:
        return config.initial_positions
    with open(arguments.seed, newline='', encoding='utf-8-sig') as seed_file:
        return _seed_reader(seed_file, config.chain, arguments.seed)(1, 1)[0]


def _solutions(arguments):
    config = _config(arguments)
    chain = config.chain
    _refuse_overwriting_inputs(arguments, (('--seed', arguments.seed),
                                           ('--params', arguments.params)))
    sizes = (2,) if chain.planar else (3, 7)
    if len(arguments.goal) not in sizes:
        raise CommandError(f'--goal takes {" or ".join(map(str, sizes))} numbers for this '
                           f'chain ({"X Y" if chain.planar else "X Y Z [QX QY QZ QW]"}), got '
                           f'{len(arguments.goal)}')
    if not 0.0 < arguments.timeout <= 60.0:
        raise CommandError(f'--timeout must be within (0, 60] s, got {arguments.timeout}')
    goal = arguments.goal
    size = chain.goal_size
    found = config.solver.solve_all(goal[:size], goal[size:] or None, _seed(arguments, config),
                                    budget=arguments.timeout)
    out_file = _Output(arguments.out) if arguments.out else sys.stdout
    try:
        writer = csv.writer(out_file, lineterminator='\n')
        writer.writerow([*chain.joint_names, 'position_error', 'orientation_error',
                         PREFERENCES[found.preference]])
        for index in range(len(found)):
            writer.writerow([*(repr(float(v)) for v in found.positions[index]),
                             repr(float(found.position_error[index])),
                             repr(float(found.orientation_error[index])),
                             repr(float(found.preference_values[index]))])
    finally:
        if arguments.out:
            out_file.close()
    print(f'{len(found)} distinct answer{"" if len(found) == 1 else "s"} in '
          f'{found.attempts} attempts (prefer {found.preference})', file=sys.stderr)
    return 0 if len(found) else 1


def _path(arguments):
    config = _config(arguments)
    chain = config.chain
    _refuse_overwriting_inputs(arguments, (('--waypoints', arguments.waypoints),
                                           ('--seed', arguments.seed),
                                           ('--params', arguments.params)))
    positions, orientations = read_waypoints(arguments.waypoints)
    expected = 2 if chain.planar else 3
    if positions.shape[1] != expected or (chain.planar and orientations is not None):
        raise CommandError(f'{arguments.waypoints}: a {"planar" if chain.planar else "spatial"} '
                           f'chain takes waypoints with header '
                           f'{"x,y" if chain.planar else "x,y,z or x,y,z,qx,qy,qz,qw"}')
    if config.path_positions_only:
        orientations = None
    result = solve_path(config.solver, positions, orientations, _seed(arguments, config),
                        config.path_settings)
    out_file = _Output(arguments.out) if arguments.out else sys.stdout
    try:
        writer = csv.writer(out_file, lineterminator='\n')
        writer.writerow(['time_from_start', *chain.joint_names,
                         *(f'{name}_velocity' for name in chain.joint_names),
                         *(f'{name}_acceleration' for name in chain.joint_names)])
        trajectory = result.trajectory
        for row in zip(trajectory.times, trajectory.positions, trajectory.velocities,
                       trajectory.accelerations):
            writer.writerow([repr(float(row[0])),
                             *(repr(float(v)) for values in row[1:] for v in values)])
    finally:
        if arguments.out:
            out_file.close()
    print(f'fraction {result.fraction:.6g}, {len(result)} path points, '
          f'{len(result.trajectory)} trajectory points, {result.times[-1]:.6g} s, '
          f'reason {result.reason}: {result.message}', file=sys.stderr)
    return 0 if result.complete else 1


def _solve(arguments):
    config = _config(arguments)
    chain = config.chain
    _refuse_overwriting_inputs(arguments, (('--goals', arguments.goals),
                                           ('--seeds', arguments.seeds),
                                           ('--params', arguments.params)))
    # utf-8-sig: a byte order mark (as some spreadsheets write) is not part of the header.
    with open(arguments.goals, newline='', encoding='utf-8-sig') as goals_file:
        goals = csv.reader(goals_file)
        header = [name.strip() for name in next(goals, [])]
        pose = _check_goal_header(header, chain, arguments.goals)
        seeds_file = open(arguments.seeds, newline='', encoding='utf-8-sig') \
            if arguments.seeds else None
        runner = _runner(arguments.scheduler, config.solver)
        out_file = _Output(arguments.out) if arguments.out else sys.stdout
        try:
            seeds = _seed_reader(seeds_file, chain, arguments.seeds) if seeds_file else None
            writer = csv.writer(out_file, lineterminator='\n')
            writer.writerow(['converged', 'iterations', 'position_error', 'orientation_error',
                             *chain.joint_names])
            progress = _Progress.for_file(arguments.goals) \
                if sys.stderr.isatty() and not arguments.quiet else None
            blocks = number_blocks(goals_file, len(header), arguments.batch_size,
                                   arguments.goals)
            written = _solve_blocks(runner, config, pose, seeds, out_file, blocks)
            for done in written:
                if progress:
                    progress.update(done)
            if progress:
                progress.finish()
        finally:
            if seeds_file:
                seeds_file.close()
            if arguments.out:
                out_file.close()
            runner.close()
    return 0


def _reach(arguments):
    from ik_node.core.reach import map_solver, plan_map
    from ik_node.maps import chain_json, check_extras, MapWriter, plot_map, read_map, \
        settings_json
    check_extras(arguments.plot is not None)
    for option, path in (('--out', arguments.out), ('--plot', arguments.plot)):
        if path is not None:
            _check_writable(option, path)
    _refuse_overwriting_inputs(arguments, (('--params', arguments.params),))
    if arguments.plot is not None and arguments.plot.exists() and arguments.params.exists() \
            and os.path.samefile(arguments.plot, arguments.params):
        raise CommandError('--plot is the --params file; drawing there would destroy it')
    if arguments.plot is not None and arguments.plot.resolve() == arguments.out.resolve():
        raise CommandError('--plot and --out name the same file; the picture would replace '
                           'the map')
    if not 0 <= arguments.restarts <= 1000:
        raise CommandError(f'--restarts must be within 0 .. 1000, got {arguments.restarts}')
    extent = _extent(arguments.extent)
    config = _config(arguments)
    plan = plan_map(config.chain, arguments.resolution, arguments.orientations, extent,
                    config.solver.settings.random_seed)
    solver = map_solver(config.solver, arguments.restarts)
    runner = _runner(arguments.scheduler, solver)
    chain = config.chain
    attributes = {
        'base_frame': chain.base_frame, 'tool_frame': chain.tip_frame,
        'joint_names': list(chain.joint_names), 'chain': chain_json(chain),
        'settings': settings_json(solver.settings), 'resolution': plan.resolution,
        'orientations': len(plan.orientations), 'grid_origin': plan.origin,
        'grid_shape': np.asarray(plan.shape), 'extent': np.concatenate(
            [[plan.origin[i], plan.origin[i] + plan.shape[i] * plan.resolution]
             for i in range(3)]),
        'voxels': plan.voxel_count, 'poses': plan.pose_count,
        'max_restarts': arguments.restarts, 'random_seed': plan.random_seed,
        'collision_check': solver.checking,
        'obstacles': list(solver.world.names()) if solver.world and solver.checking else [],
        'parameter_file': str(arguments.params)}
    progress = None if arguments.quiet or not sys.stderr.isatty() else \
        _Progress(plan.pose_count, 'poses')
    start = time.perf_counter()
    try:
        writer = MapWriter(arguments.out, plan, attributes)
    except BaseException:
        runner.close()
        raise
    try:
        tasks = (runner.solve_chunk(plan, index) for index in range(plan.chunk_count))
        done = 0
        for index, reached in enumerate(_in_order(tasks, runner.window)):
            writer.add_chunk(index, reached)
            done += len(reached)
            if progress:
                progress.update(done)
        writer.finish()
    except BaseException:
        writer.discard()
        raise
    finally:
        if progress:
            progress.finish()
        runner.close()
    seconds = time.perf_counter() - start
    if arguments.plot is not None:
        plot_map(read_map(arguments.out), arguments.plot)
    if not arguments.quiet:
        share = writer.reached.sum(dtype=np.int64) / max(plan.pose_count, 1)
        where = f'Dask at {arguments.scheduler}' if arguments.scheduler else \
            f'{numba.get_num_threads()} threads'
        print(f'reach: {plan.voxel_count} voxels, {plan.pose_count} poses, {100 * share:.1f} % '
              f'reached, {seconds:.1f} s, {plan.pose_count / max(seconds, 1e-9):.0f} poses/s '
              f'({where}) -> {arguments.out}', file=sys.stderr)
    return 0


def _runner(scheduler, solver):
    """Return where the solves run: this machine's threads, or the Dask cluster named."""
    if not scheduler:
        return _Threads(solver)
    from ik_node.cluster import Cluster, connect
    client = connect(scheduler)
    try:
        return Cluster(client, solver)
    except BaseException:
        client.close()
        raise


class _Threads:
    """
    The solves of an offline command on this machine, with the face of ``cluster.Cluster``.

    ``SOLVING_BLOCKS`` blocks (or chunks of a map) at once, each on every core numba may
    use, so that the cores a block's last slices (and a chunk's small rounds of
    neighbour seeding) leave idle start on the next; one at a time when numba may use
    one thread only.
    """

    def __init__(self, solver):
        """Start the threads that run ``solver``'s solves."""
        self.solver = solver
        self.window = _blocks_at_once()
        self.pool = ThreadPoolExecutor(self.window, thread_name_prefix='ik_node_solve')

    def solve_rows(self, positions, orientations, seeds):
        """Return a future of ``files.answer_rows`` of these goals, solved and written here."""
        return self.pool.submit(_solved_rows, self.solver, positions, orientations, seeds)

    def solve_chunk(self, plan, index):
        """Return a future of ``reach.solve_chunk`` of one chunk of a map."""
        from ik_node.core.reach import solve_chunk
        return self.pool.submit(solve_chunk, self.solver, plan, index)

    def close(self):
        """Wait for the solves under way; drop those not begun."""
        self.pool.shutdown(wait=True, cancel_futures=True)


def _solved_rows(solver, positions, orientations, seeds):
    return answer_rows(solver.solve_batch(positions, orientations, seeds))


def _in_order(tasks, window):
    """
    Yield the results of futures in the order given, with ``window`` more in flight.

    :param tasks: iterator of futures (each submitted as it is drawn)
    :param window: futures drawn ahead of the one whose result is awaited
    :return: iterator of their results
    """
    pending = deque()
    try:
        for future in tasks:
            pending.append(future)
            if len(pending) > window:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        for future in pending:
            future.cancel()


def _extent(words):
    """Return None for ``auto``, else the six numbers of ``--extent``."""
    if words == ['auto']:
        return None
    values = [parse_decimal(word) for word in words]
    if len(values) != 6 or None in values:
        raise CommandError(f'--extent takes auto or 6 numbers X0 X1 Y0 Y1 Z0 Z1 in [m], got '
                           f'{shorten_text(" ".join(words))}')
    return values


def _check_writable(option, path):
    """Refuse, before any work, an output whose folder is missing or not writable."""
    folder = path.resolve().parent
    if not folder.is_dir():
        raise CommandError(f'{option} {shorten_text(str(path))}: the folder {folder} does not '
                           f'exist')
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CommandError(f'{option} {shorten_text(str(path))}: the folder {folder} is not '
                           f'writable')
    if path.is_dir():
        raise CommandError(f'{option} {shorten_text(str(path))} is a folder, not a file')


def _solve_blocks(runner, config, pose, seeds, out_file, blocks):
    """
    Solve blocks of goals and write their answers in file order, reading while solving.

    Blocks solve, and their rows are written as text (``answer_rows``), on the runner's
    threads or workers (the kernels release the GIL) while the rows before them go to
    the file and the next block is read. The output is the same
    as one block after another, and a bad row is reported after the rows of every block
    before its own are written, as before. Yields the number of goals written.
    """
    chain = config.chain
    failure = []

    def tasks():
        taken = 0
        try:
            for goal_array in blocks:
                seed_array = config.initial_positions if seeds is None else \
                    seeds(len(goal_array), taken + 1)
                taken += len(goal_array)
                yield runner.solve_rows(goal_array[:, :chain.goal_size],
                                        goal_array[:, 3:] if pose else None, seed_array)
        except (CommandError, csv.Error, UnicodeDecodeError) as error:
            failure.append(error)
    done = 0
    for count, rows in _in_order(tasks(), runner.window):
        out_file.write(rows)
        done += count
        yield done
    if failure:
        raise failure[0]


def _refuse_overwriting_inputs(arguments, inputs):
    """Refuse an ``--out`` that names an input: opening it for writing would empty it."""
    if not arguments.out or not arguments.out.exists():
        return
    for option, path in inputs:
        if path is not None and path.exists() and os.path.samefile(arguments.out, path):
            raise CommandError(f'--out {shorten_text(str(arguments.out))} is the {option} file; '
                               f'writing the answers there would destroy it')


class _Output:
    """The ``--out`` file: a write error names the file, which the OS error does not."""

    def __init__(self, path):
        self.path = path
        self.stream = open(path, 'w', newline='', encoding='utf-8')

    def write(self, text):
        try:
            return self.stream.write(text)
        except OSError as error:
            raise OSError(error.errno, error.strerror, str(self.path)) from None

    def close(self):
        try:
            self.stream.close()
        except OSError as error:
            raise OSError(error.errno, error.strerror, str(self.path)) from None


def _check_goal_header(header, chain, path):
    if chain.planar:
        expected = [_POSITION_HEADERS[2]]
    else:
        expected = [_POSITION_HEADERS[3], _POSE_HEADER]
    if header not in expected:
        raise CommandError(f'{path}: header {shorten_text(",".join(header)) or "(empty)"} does '
                           f'not fit this chain; expected '
                           f'{" or ".join(",".join(e) for e in expected)}')
    return header == _POSE_HEADER


def _seed_reader(stream, chain, path):
    reader = csv.reader(stream)
    header = [name.strip() for name in next(reader, [])]
    missing = [name for name in chain.joint_names if name not in header]
    if missing:
        raise CommandError(f'{path}: header lacks joint column(s) '
                           f'{shorten_text(", ".join(missing))}; the chain\'s joints are '
                           f'{shorten_text(", ".join(chain.joint_names))}')
    columns = [header.index(name) for name in chain.joint_names]
    rows = (row for row in reader if row and any(cell.strip() for cell in row))

    def take(count, first_line):
        chunk = []
        for _ in range(count):
            row = next(rows, None)
            if row is None:
                raise CommandError(f'{path}: has fewer seed rows than there are goals '
                                   f'(ran out at goal {first_line + len(chunk)})')
            if len(row) != len(header):
                raise CommandError(f'{path}: seed row {first_line + len(chunk)} has '
                                   f'{len(row)} cells for {len(header)} columns')
            chunk.append(row)
        return numbers([[row[c] for c in columns] for row in chunk], chain.dof, path,
                       first_line)
    return take


class _Progress:
    """A one-line progress bar on stderr (for terminals only): done, rate, time left."""

    def __init__(self, total, unit='goals'):
        self.total = max(total, 1)
        self.unit = unit
        self.start = time.perf_counter()
        self.shown = 0.0

    @classmethod
    def for_file(cls, path):
        """Return a bar for a regular goals file; a pipe has no length to show."""
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        with open(path, 'rb') as stream:
            blocks = iter(lambda: stream.read(1 << 20), b'')
            return cls(sum(block.count(b'\n') for block in blocks) - 1)

    def update(self, done):
        """Redraw the bar, at most ten times a second."""
        now = time.perf_counter()
        if now - self.shown < 0.1 and done < self.total:
            return
        self.shown = now
        width = 30
        filled = int(width * min(done, self.total) / self.total)
        rate = done / max(now - self.start, 1e-9)
        left = (self.total - done) / rate if rate > 0 else float('inf')
        sys.stderr.write(f'\r[{"#" * filled}{"." * (width - filled)}] {done}/{self.total} '
                         f'{self.unit}, {rate:.0f}/s, {left:.0f} s left ')
        sys.stderr.flush()

    def finish(self):
        sys.stderr.write('\n')
