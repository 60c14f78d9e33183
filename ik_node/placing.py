"""
``python -m ik_node place``: targets from a CSV file, the verified places and answers out.

The face of ``core.place.place_base``: reads the tool poses (``x,y,z,qx,qy,qz,qw`` in the
world frame, the floor's), writes ``PLACES.csv`` (one row per place verified, best
first), ``ANSWERS.csv`` (the best place's answer for each target), and on request a heat
map PNG of the best map share per (x, y) with the targets drawn, and the best places as
RViz arrows in a MarkerArray YAML file that ``ros2 topic pub`` takes.
"""

import csv
import math
import os
from pathlib import Path
import sys

from ik_node.core.place import place_base
from ik_node.files import CommandError
from ik_node.params import build_config, read_parameter_file
import numpy as np
import yaml

__all__ = ['add_place_parser', 'run_place']

#: Places drawn as arrows in the markers file.
MARKED_PLACES = 10
_COLUMNS = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')


def add_place_parser(commands):
    """Add the ``place`` command to the command line's subparsers."""
    place = commands.add_parser('place', help='find where to stand the robot to reach targets',
                                description='Rank base places by the reachability map '
                                'inverted, verify the best by solving every target, write '
                                "the places and the best one's answers.")
    place.add_argument('--params', required=True, type=Path,
                       help='ROS 2 parameter file of the robot (its collision_objects_file '
                            'in the world frame)')
    place.add_argument('--targets', required=True, type=Path,
                       help='CSV with header x,y,z,qx,qy,qz,qw: tool poses in the world frame')
    place.add_argument('--out', required=True, type=Path, help='PLACES.csv to write')
    place.add_argument('--answers', type=Path, help='ANSWERS.csv to write')
    place.add_argument('--plot', type=Path, help='heat map PNG to write (the maps extra)')
    place.add_argument('--markers', type=Path,
                       help='MarkerArray YAML of the best places, for ros2 topic pub')
    place.add_argument('--region', type=float, nargs=4, metavar=('XMIN', 'XMAX', 'YMIN', 'YMAX'),
                       help='where the base may stand [m] (default: around the targets)')
    place.add_argument('--resolution', type=float, default=0.05,
                       help='spacing of candidate places [m] (default 0.05)')
    place.add_argument('--yaw-steps', type=int, default=36, help='yaws tried (default 36)')
    place.add_argument('--height', type=float, nargs=2, metavar=('ZMIN', 'ZMAX'),
                       default=(0.0, 0.0), help='base heights [m], for a lift or a torso')
    place.add_argument('--scheduler', default=os.environ.get('DASK_SCHEDULER_ADDRESS'),
                       help='Dask scheduler address (default $DASK_SCHEDULER_ADDRESS): build '
                            "the robot's map on the cluster's workers (the same map)")


def run_place(arguments):
    """Run ``place``; return the exit status (0 when the best place reaches every target)."""
    values = read_parameter_file(arguments.params)
    config = build_config(values, base_dir=arguments.params.resolve().parent)
    if config.chain.planar:
        raise CommandError('place is for spatial chains; this chain is planar')
    targets = read_targets(arguments.targets)
    result = place_base(config.solver, targets, arguments.region, arguments.resolution,
                        arguments.yaw_steps, arguments.height,
                        chunks=_cluster_chunks(arguments.scheduler))
    if not result.places:
        raise CommandError('no candidate place was free of the obstacles: widen --region')
    _write_places(arguments.out, result.places)
    if arguments.answers:
        _write_answers(arguments.answers, config.chain, result)
    if arguments.plot:
        _plot(arguments.plot, result, targets)
    if arguments.markers:
        _write_markers(arguments.markers, result.places[:MARKED_PLACES])
    best = result.places[0]
    print(f'best place x {best.x:.3f} m, y {best.y:.3f} m, yaw {math.degrees(best.yaw):.1f} '
          f'deg, z {best.z:.3f} m: {best.reached} of {len(targets)} targets reached '
          f'({100 * best.share:.1f} %); {len(result.places)} places verified; map '
          f'{"cached" if result.map_cached else "built"} in {result.seconds[0]:.1f} s, '
          f'ranked in {result.seconds[1]:.1f} s, verified in {result.seconds[2]:.1f} s',
          file=sys.stderr)
    return 0 if best.share == 1.0 else 1


def _cluster_chunks(scheduler):
    """Return how the map's chunks are solved: on the named Dask cluster, or None (here)."""
    if not scheduler:
        return None

    def on_the_cluster(solver, plan):
        from ik_node.cluster import Cluster, connect
        client = connect(scheduler)
        try:
            cluster = Cluster(client, solver)
            futures = [(index, cluster.solve_chunk(plan, index))
                       for index in range(plan.chunk_count)]
            for index, future in futures:
                yield index, future.result()
        finally:
            client.close()
    return on_the_cluster


def read_targets(path):
    """
    Return (T, 7) tool poses from a CSV file headed x,y,z,qx,qy,qz,qw.

    :raises CommandError: an empty file, another header, a row that is not 7 numbers
    """
    with open(path, newline='') as stream:
        rows = list(csv.reader(stream))
    if not rows:
        raise CommandError(f'{path} is empty: it needs a header x,y,z,qx,qy,qz,qw and a row '
                           f'a target')
    header = [cell.strip() for cell in rows[0]]
    if header != list(_COLUMNS):
        raise CommandError(f'{path}: the header must be {",".join(_COLUMNS)}, got '
                           f'{",".join(header)[:200]}')
    targets = []
    for number, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            values = [float(cell) for cell in row]
        except ValueError:
            raise CommandError(f'{path} line {number}: not a number in {row[:7]}') from None
        if len(values) != 7:
            raise CommandError(f'{path} line {number}: {len(values)} values, 7 needed')
        targets.append(values)
    if not targets:
        raise CommandError(f'{path} has a header but no target')
    return np.array(targets)


def _write_places(path, places):
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(['x', 'y', 'yaw', 'z', 'reached', 'share', 'score', 'map_votes'])
        for item in places:
            writer.writerow([f'{item.x:.6f}', f'{item.y:.6f}', f'{item.yaw:.6f}', f'{item.z:.6f}',
                             item.reached, f'{item.share:.6f}', f'{item.score:.6f}', item.votes])


def _write_answers(path, chain, result):
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(['target', 'converged', *chain.joint_names])
        for index, (converged, answer) in enumerate(zip(result.converged, result.answers)):
            writer.writerow([index, 'true' if converged else 'false',
                             *(repr(float(value)) for value in answer)])


def _plot(path, result, targets):
    from ik_node.maps import _pyplot
    pyplot = _pyplot()
    xs, ys = result.grid
    figure, axes = pyplot.subplots(figsize=(6, 5))
    image = axes.imshow(100 * result.heat.T, origin='lower', cmap='viridis', vmin=0, vmax=100,
                        extent=(xs[0], xs[-1], ys[0], ys[-1]), aspect='equal')
    axes.scatter(targets[:, 0], targets[:, 1], s=6, c='white', edgecolors='black',
                 linewidths=0.3, label='targets')
    best = result.places[0]
    axes.arrow(best.x, best.y, 0.15 * math.cos(best.yaw), 0.15 * math.sin(best.yaw),
               color='red', width=0.01, label='best place')
    axes.set_xlabel('x [m]')
    axes.set_ylabel('y [m]')
    axes.set_title('targets the map says each base place reaches (best yaw)')
    figure.colorbar(image, label='share of targets [%]')
    axes.legend(loc='upper right', fontsize='small')
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    pyplot.close(figure)


def _write_markers(path, places):
    markers = []
    for index, item in enumerate(places):
        half = 0.5 * item.yaw
        # Green for every target reached, red for none: an arrow on the floor.
        markers.append({
            'header': {'frame_id': 'world'}, 'ns': 'place', 'id': index, 'type': 0,
            'action': 0,
            'pose': {'position': {'x': item.x, 'y': item.y, 'z': item.z},
                     'orientation': {'x': 0.0, 'y': 0.0, 'z': math.sin(half),
                                     'w': math.cos(half)}},
            'scale': {'x': 0.2, 'y': 0.03, 'z': 0.03},
            'color': {'r': 1.0 - item.share, 'g': item.share, 'b': 0.0,
                      'a': 1.0 if index == 0 else 0.5}})
    Path(path).write_text(yaml.safe_dump({'markers': markers}, sort_keys=False))
