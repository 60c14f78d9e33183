"""
Draw the figures of docs/: a map, the spheres on a link, a trajectory's velocities, a placement.

Run from a clone after ``bash dev.sh test`` (or any set-up with the maps extra):
``.venv/bin/python docs/figures.py``. Each figure is computed by the package itself,
from the shipped robots and example files; nothing is drawn from stored numbers.
"""

from pathlib import Path
import sys

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from ik_node.core import forward_kinematics, matrix_to_quaternion  # noqa: E402
from ik_node.core.path import solve_path  # noqa: E402
from ik_node.core.place import place_base  # noqa: E402
from ik_node.core.reach import plan_map, solve_chunk, map_solver  # noqa: E402
from ik_node.files import read_waypoints  # noqa: E402
from ik_node.maps import _pyplot  # noqa: E402
from ik_node.params import build_config, read_parameter_file  # noqa: E402
import numpy as np  # noqa: E402

EXAMPLES = HERE.parent / 'msg_examples'


def _config(name):
    return build_config(read_parameter_file(EXAMPLES / name), base_dir=EXAMPLES)


def spheres_on_a_link(pyplot, out):
    """The Panda's collision spheres at its middle configuration, link by link."""
    config = _config('panda.yaml')
    spheres = config.solver.placed_spheres(config.chain.middle_configuration())
    model = config.collision
    figure = pyplot.figure(figsize=(5, 5))
    axes = figure.add_subplot(projection='3d')
    links = np.repeat(np.arange(len(model.sphere_start) - 1), np.diff(model.sphere_start))
    # Marker areas in points^2 for radii in metres, at this figure's scale (about 300
    # points to the metre).
    axes.scatter(spheres[:, 0], spheres[:, 1], spheres[:, 2], s=3e5 * spheres[:, 3] ** 2,
                 c=links, cmap='tab20', alpha=0.5, edgecolors='none')
    axes.set_title(f'Panda: {len(spheres)} spheres fitted to its meshes')
    low, high = spheres[:, :3].min(axis=0), spheres[:, :3].max(axis=0)
    middle, half = 0.5 * (low + high), 0.5 * np.max(high - low)
    axes.set_xlim(middle[0] - half, middle[0] + half)
    axes.set_ylim(middle[1] - half, middle[1] + half)
    axes.set_zlim(middle[2] - half, middle[2] + half)
    axes.set_box_aspect((1, 1, 1))
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    pyplot.close(figure)


def trajectory_velocities(pyplot, out):
    """The joint velocities of the Panda's line path, timed within its limits."""
    config = _config('panda.yaml')
    positions, orientations = read_waypoints(EXAMPLES / 'panda_line_path.yaml')
    result = solve_path(config.solver, positions, orientations, None, config.path_settings)
    trajectory = result.trajectory
    figure, axes = pyplot.subplots(figsize=(7, 3.5))
    for joint, name in enumerate(config.chain.joint_names):
        axes.plot(trajectory.times, trajectory.velocities[:, joint], label=name)
    axes.set_xlabel('time [s]')
    axes.set_ylabel('joint velocity [rad/s]')
    axes.set_title(f'panda_line_path.yaml: {len(trajectory)} points, '
                   f'{trajectory.times[-1]:.2f} s')
    axes.legend(fontsize='x-small', ncol=4)
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    pyplot.close(figure)


def reach_slice(pyplot, out):
    """The UR5's reachability index in the horizontal plane through its shoulder."""
    config = _config('ur5.yaml')
    plan = plan_map(config.chain, 0.1, 24)
    solver = map_solver(config.solver, 2)
    index = np.zeros(plan.shape)
    for chunk in range(plan.chunk_count):
        reached = solve_chunk(solver, plan, chunk).reshape(-1, len(plan.orientations))
        ix, iy, iz = plan.voxel_indices(*plan.chunk_range(chunk)).T
        index[ix, iy, iz] = 100.0 * reached.mean(axis=1)
    layer = int(np.argmax(index.sum(axis=(0, 1))))
    figure, axes = pyplot.subplots(figsize=(5, 4.2))
    extent = (plan.origin[0], plan.origin[0] + plan.shape[0] * plan.resolution,
              plan.origin[1], plan.origin[1] + plan.shape[1] * plan.resolution)
    image = axes.imshow(index[:, :, layer].T, origin='lower', extent=extent, cmap='viridis',
                        vmin=0, vmax=100)
    figure.colorbar(image, label='reachability index [%]')
    axes.set_title(f'UR5 at z = {plan.origin[2] + (layer + 0.5) * plan.resolution:.2f} m')
    axes.set_xlabel('x [m]')
    axes.set_ylabel('y [m]')
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    pyplot.close(figure)


def placement(pyplot, out):
    """Where the Panda may stand to reach 40 targets made from a place it is not told."""
    config = _config('panda.yaml')
    rng = np.random.default_rng(3)
    free = [q for q in config.chain.random_configurations(rng, 400)
            if config.solver.exactly_free(q)][:40]
    tool = forward_kinematics(config.chain, np.array(free))
    tool[:, :2, 3] += [0.8, 0.3]
    targets = np.column_stack([tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])])
    result = place_base(config.solver, targets)
    xs, ys = result.grid
    figure, axes = pyplot.subplots(figsize=(5, 4.2))
    image = axes.imshow(100 * result.heat.T, origin='lower', extent=(xs[0], xs[-1], ys[0],
                                                                     ys[-1]), cmap='viridis')
    axes.scatter(targets[:, 0], targets[:, 1], s=6, c='white', edgecolors='black',
                 linewidths=0.3)
    best = result.places[0]
    axes.plot([best.x], [best.y], 'r^', label=f'best: {100 * best.share:.0f} % verified')
    figure.colorbar(image, label='targets the map gives the place [%]')
    axes.legend(fontsize='small')
    axes.set_title('base placement (hidden place: 0.8, 0.3)')
    figure.tight_layout()
    figure.savefig(out, dpi=110)
    pyplot.close(figure)


def main():
    """Draw every figure into docs/."""
    pyplot = _pyplot()
    for name, draw in (('spheres_panda.png', spheres_on_a_link),
                       ('trajectory_panda.png', trajectory_velocities),
                       ('reach_ur5.png', reach_slice), ('place_panda.png', placement)):
        draw(pyplot, HERE / name)
        print(f'docs/{name}')


if __name__ == '__main__':
    main()
