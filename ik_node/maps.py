"""
Reachability map files: HDF5 in Reuleaux's layout, read back, and drawn for people.

The file opens in Reuleaux's readers: ``/Spheres/sphere_dataset`` holds one row
(x, y, z, index) per voxel with an index above 0 and the attribute ``Resolution``;
``/Poses/poses_dataset`` one float32 row per reached pose: the voxel centre, then the
pose (x, y, z, qx, qy, qz, qw). What Reuleaux does not record is in the file's own
attributes: the grid, the settings, the chain, the frames and the ik_node version.

h5py and matplotlib are imported here only, so that the node never needs them.
"""

import json
import os
from pathlib import Path

from ik_node import __version__
from ik_node.files import CommandError
import numpy as np

__all__ = ['chain_json', 'check_extras', 'MapWriter', 'plot_map', 'read_map', 'ReachMap',
           'settings_json']

_POSE_COLUMNS = 'sphere_x,sphere_y,sphere_z,x,y,z,qx,qy,qz,qw'
_FORMAT = 'ik_node reachability map 1'


def _h5py():
    try:
        import h5py
    except ImportError:
        raise CommandError("reachability maps need h5py: pip install 'ik_node[maps]'") \
            from None
    return h5py


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise CommandError("--plot needs matplotlib: pip install 'ik_node[maps]'") from None
    matplotlib.use('Agg')
    from matplotlib import pyplot
    return pyplot


def check_extras(plot):
    """
    Refuse, before any work, a map whose file or picture could not be written.

    :param plot: True when a picture is asked for
    :raises CommandError: h5py, or matplotlib for a picture, is not installed
    """
    _h5py()
    if plot:
        _pyplot()


class MapWriter:
    """
    Write a map as it is solved, to a temporary name renamed to the output at the end.

    Reached poses are appended chunk by chunk, so memory holds one chunk of them; the
    voxels' indices are written at ``finish``. An interrupted or failed map leaves no
    file under the output's name.
    """

    def __init__(self, path, plan, attributes):
        """
        Create the temporary file and its datasets.

        :param path: the output path
        :param plan: ``reach.MapPlan``
        :param attributes: dict of the file's attributes (str, numbers, arrays)
        """
        h5py = _h5py()
        self.path = Path(path)
        self.temporary = self.path.with_name(f'.{self.path.name}.{os.getpid()}.partial')
        self.plan = plan
        self.file = h5py.File(self.temporary, 'w', track_order=True)
        for name, value in attributes.items():
            self.file.attrs[name] = value
        self.file.attrs['format'] = _FORMAT
        self.file.attrs['ik_node_version'] = __version__
        self.poses = self.file.create_group('Poses').create_dataset(
            'poses_dataset', shape=(0, 10), maxshape=(None, 10), dtype=np.float32,
            chunks=(65536, 10), track_times=False)
        self.poses.attrs['columns'] = _POSE_COLUMNS
        self.reached = np.zeros(plan.voxel_count, dtype=np.uint16)

    def add_chunk(self, index, reached):
        """
        Record one solved chunk.

        :param index: chunk number
        :param reached: (P,) bool per pose of the chunk, as ``reach.solve_chunk`` returns
        """
        plan = self.plan
        start, stop = plan.chunk_range(index)
        count = len(plan.orientations)
        per_voxel = reached.reshape(stop - start, count)
        self.reached[start:stop] = per_voxel.sum(axis=1)
        positions, quaternions = plan.chunk_poses(index)
        rows = np.concatenate([positions, positions, quaternions], axis=1)[reached]
        if len(rows):
            end = self.poses.shape[0]
            self.poses.resize(end + len(rows), axis=0)
            self.poses[end:] = rows.astype(np.float32)

    def finish(self):
        """Write the voxels' indices, close the file, and give it the output's name."""
        plan = self.plan
        index = 100.0 * self.reached / len(plan.orientations)
        kept = np.flatnonzero(self.reached)
        centres = plan.centres(plan.indices_of(kept))
        spheres = self.file.create_group('Spheres').create_dataset(
            'sphere_dataset', data=np.column_stack([centres, index[kept]]), dtype=np.float64,
            track_times=False)
        spheres.attrs['Resolution'] = np.float32(plan.resolution)
        self.file.attrs['voxels_reached'] = len(kept)
        self.file.attrs['poses_reached'] = int(self.reached.sum(dtype=np.int64))
        self.file.close()
        os.replace(self.temporary, self.path)

    def discard(self):
        """Close and delete the temporary file (after an interruption or an error)."""
        try:
            self.file.close()
        finally:
            self.temporary.unlink(missing_ok=True)


class ReachMap:
    """
    A map read back: the reached voxels and what the file says of itself.

    :param centres: (V, 3) voxel centres in [m], base frame, of voxels with index > 0
    :param index: (V,) reachability index, 0 .. 100
    :param resolution: voxel edge in [m]
    :param attributes: dict of the file's attributes
    """

    def __init__(self, centres, index, resolution, attributes):
        """Hold the arrays."""
        self.centres = centres
        self.index = index
        self.resolution = resolution
        self.attributes = attributes

    @property
    def base_frame(self):
        """Return the frame the map is expressed in."""
        return str(self.attributes.get('base_frame', 'base_link'))

    def dense(self):
        """
        Return the index on the whole grid: 0 where nothing was reached.

        :return: ((nx, ny, nz) index, (3,) grid origin in [m])
        """
        origin = np.asarray(self.attributes['grid_origin'], dtype=float)
        shape = tuple(int(n) for n in self.attributes['grid_shape'])
        grid = np.zeros(shape)
        cells = np.floor((self.centres - origin) / self.resolution).astype(int)
        grid[tuple(cells.T)] = self.index
        return grid, origin


def read_map(path):
    """
    Read a map written by ``reach`` (or Reuleaux's spheres, for the markers).

    :param path: HDF5 file
    :return: ``ReachMap``
    :raises CommandError: not an HDF5 file, or one without a reachability map in it
    """
    h5py = _h5py()
    try:
        with h5py.File(path, 'r') as stream:
            if 'Spheres/sphere_dataset' not in stream:
                raise CommandError(f'{path}: an HDF5 file without /Spheres/sphere_dataset: not '
                                   f'a reachability map')
            spheres = stream['Spheres/sphere_dataset']
            if spheres.ndim != 2 or spheres.shape[1] != 4 or 'Resolution' not in spheres.attrs:
                raise CommandError(f'{path}: /Spheres/sphere_dataset must be (N, 4) with a '
                                   f'Resolution attribute, as Reuleaux writes it')
            values = np.asarray(spheres[()], dtype=float)
            resolution = float(np.asarray(spheres.attrs['Resolution']).ravel()[0])
            attributes = dict(stream.attrs)
    except OSError as error:
        raise CommandError(f'{path}: not a readable HDF5 file ({error})') from None
    if not np.all(np.isfinite(values)) or not (np.isfinite(resolution) and resolution > 0):
        raise CommandError(f'{path}: the map holds values that are not finite numbers, or a '
                           f'resolution that is not positive')
    if 'grid_origin' not in attributes:
        # A Reuleaux map: its grid is the box of its spheres.
        attributes['grid_origin'] = values[:, :3].min(axis=0) - resolution / 2 \
            if len(values) else np.zeros(3)
        span = values[:, :3].max(axis=0) - values[:, :3].min(axis=0) if len(values) \
            else np.zeros(3)
        attributes['grid_shape'] = np.round(span / resolution).astype(int) + 1
    return ReachMap(values[:, :3], values[:, 3], resolution, attributes)


def plot_map(reach_map, path, slices=6):
    """
    Draw the map for a person: horizontal slices as heat maps and a vertical one.

    :param reach_map: ``ReachMap``
    :param path: PNG file to write
    :param slices: number of horizontal slices
    """
    pyplot = _pyplot()
    grid, origin = reach_map.dense()
    # Voxels with nothing reached stay blank, so the reached region stands out.
    shown = np.ma.masked_equal(grid, 0.0)
    resolution = reach_map.resolution
    shape = grid.shape
    heights = origin[2] + (np.arange(shape[2]) + 0.5) * resolution
    filled = np.flatnonzero(grid.max(axis=(0, 1)) > 0)
    levels = np.unique(np.linspace(filled[0], filled[-1], slices).round().astype(int)) \
        if len(filled) else np.array([shape[2] // 2])
    columns = 3
    rows = -(-(len(levels) + 1) // columns)
    figure, axes = pyplot.subplots(rows, columns, figsize=(4.2 * columns, 3.8 * rows),
                                   squeeze=False, constrained_layout=True)
    box = (origin[0], origin[0] + shape[0] * resolution,
           origin[1], origin[1] + shape[1] * resolution)
    image = None
    for axis, level in zip(axes.flat, levels):
        image = axis.imshow(shown[:, :, level].T, origin='lower', extent=box, vmin=0, vmax=100,
                            cmap='viridis', interpolation='nearest')
        axis.plot(0.0, 0.0, marker='+', color='red', markersize=12, mew=2)
        axis.set_title(f'z = {heights[level]:.3f} m')
        axis.set_facecolor('0.92')
        axis.set_xlabel('x [m]')
        axis.set_ylabel('y [m]')
    # The vertical slice through the base: the x-z plane at y = 0.
    vertical = axes.flat[len(levels)]
    row = int(np.clip(np.floor((0.0 - origin[1]) / resolution), 0, shape[1] - 1))
    image = vertical.imshow(shown[:, row, :].T, origin='lower', vmin=0, vmax=100,
                            extent=(box[0], box[1], origin[2],
                                    origin[2] + shape[2] * resolution),
                            cmap='viridis', interpolation='nearest')
    vertical.plot(0.0, 0.0, marker='+', color='red', markersize=12, mew=2)
    vertical.set_title('vertical slice y = 0 (through the base)')
    vertical.set_facecolor('0.92')
    vertical.set_xlabel('x [m]')
    vertical.set_ylabel('z [m]')
    for axis in list(axes.flat)[len(levels) + 1:]:
        axis.axis('off')
    figure.colorbar(image, ax=axes, shrink=0.8, label='reachability index [%]')
    attributes = reach_map.attributes
    figure.suptitle(f'reachability of {attributes.get("tool_frame", "the tool")} in '
                    f'{reach_map.base_frame}: {resolution * 100:g} cm voxels, '
                    f'{attributes.get("orientations", "?")} orientations each '
                    f'(+ marks the base; grey: nothing reached)')
    figure.savefig(path, dpi=90)
    pyplot.close(figure)


def settings_json(settings):
    """Return solver or path settings as a JSON object, for a file's attributes."""
    return json.dumps({name: getattr(settings, name) for name in settings.field_names()})


def chain_json(chain):
    """Return a chain's joints and tool as a JSON object, for a file's attributes."""
    return json.dumps({
        'base_frame': chain.base_frame, 'tip_frame': chain.tip_frame,
        'joints': [{'name': joint.name, 'type': joint.joint_type,
                    'origin': np.asarray(joint.origin).tolist(),
                    'axis': np.asarray(joint.axis).tolist(),
                    'lower': joint.lower, 'upper': joint.upper} for joint in chain.joints],
        'tool': chain.tool.tolist()})
