"""
Point-cloud obstacles: what a depth camera sees, made ready for the collision check.

``Cloud.build`` keeps the points within reach of the chain, one per occupied voxel of
``resolution``, removes those within the robot's own spheres (plus ``self_padding``)
where the robot stands (those of the links no joint moves always), and grids them
(``kernel.build_cloud``); a ``World`` holds at most one cloud beside its obstacles.
Where a link's spheres catch points, the link's own shapes decide (``Solver.exactly_free``,
``kernel.points``), as they decide link pairs and obstacles.
"""

from dataclasses import dataclass, field
import threading
import time

from ik_node.core import kernel
from ik_node.core.collision import CollisionError
from ik_node.core.reach import chain_reach
import numpy as np

__all__ = ['Cloud', 'MAX_CLOUD_POINTS', 'MAX_CLOUD_VOXELS']

#: Points a cloud may hold before it is read: a 1080p depth image holds 2.1 million.
MAX_CLOUD_POINTS = 5_000_000
#: Voxels of the reach's cube at ``resolution``: the occupancy is one byte a voxel.
MAX_CLOUD_VOXELS = 256_000_000
#: The query grid's cells are this many voxels on a side (and at least 4 cm): near a
#: robot sphere's size, so a query visits a few cells.
_CELL_VOXELS = 4
_SMALLEST_CELL = 0.04
# Each thread's voxel occupancy, kept zero between builds (``kernel.build_cloud``).
_BUFFERS = threading.local()


@dataclass(frozen=True, eq=False)
class Cloud:
    """
    A point cloud ready for the collision check.

    :param points: (M, 3) the voxel centres kept, in the base frame [m]
    :param kernel_arrays: (centres, cell starts, header) for the kernel
    :param exact_arrays: (points (K, 3), cell starts): the points themselves in the voxels
        kept, in the same cells, for the exact check of a link the spheres found near them
    :param stamp: the cloud's stamp [s] (its header's, or when it was read)
    :param received: ``time.monotonic()`` when it was received
    :param source_points: points the message or file held
    :param within_reach: finite points within the chain's reach
    :param resolution: voxel side [m]
    :param build_seconds: time the build took
    """

    points: np.ndarray
    kernel_arrays: tuple = field(repr=False)
    exact_arrays: tuple = field(repr=False)
    stamp: float = 0.0
    received: float = 0.0
    source_points: int = 0
    within_reach: int = 0
    resolution: float = 0.01
    build_seconds: float = 0.0

    @classmethod
    def build(cls, points, solver, positions=None, resolution=0.01, self_padding=0.02,
              stamp=0.0):
        """
        Build a cloud for a solver's chain from raw points in its base frame.

        :param points: (N, 3) float points; NaN and infinite rows are skipped
        :param solver: the ``Solver`` whose chain and collision model it is for
        :param positions: (dof,) where the robot stands, to filter it out of its own
            cloud; None: not known, only the links no joint moves are filtered out
        :param resolution: voxel side [m]
        :param self_padding: added to each robot sphere's radius in the filter [m]
        :param stamp: the cloud's stamp [s]
        :raises CollisionError: too many points, not (N, 3), no finite point, or a
            resolution too fine for the reach
        """
        started = time.perf_counter()
        points = np.asarray(points)
        if points.ndim != 2 or points.shape[1] != 3:
            raise CollisionError(f'a cloud needs (N, 3) points, got shape {points.shape}')
        if len(points) > MAX_CLOUD_POINTS:
            raise CollisionError(f'a cloud of {len(points)} points; the limit is '
                                 f'{MAX_CLOUD_POINTS}')
        if not resolution > 0.0:
            raise CollisionError(f'cloud resolution must be > 0, got {resolution}')
        centre, reach = chain_reach(solver.chain)
        spheres = np.zeros((0, 4))
        model = solver.collision
        if model is not None:
            reach += float(np.max(model.radii, initial=0.0))
            # The links no joint moves are where they are whatever the joints: their own
            # points go always; the moving links' only where the robot is known to stand.
            standing = solver.chain.middle_configuration() if positions is None else positions
            spheres = solver.placed_spheres(standing)
            if positions is None:
                fixed = np.repeat(model.link_frames < 0, np.diff(model.sphere_start))
                spheres = spheres[fixed]
        if not np.isfinite(reach):
            raise CollisionError('a chain with an unlimited prismatic joint has no bounded '
                                 'reach to crop a cloud to')
        voxels = int(np.ceil(2.0 * reach / resolution)) ** 3
        if voxels > MAX_CLOUD_VOXELS:
            raise CollisionError(f'cloud_resolution {resolution} m is too fine for a reach '
                                 f'of {reach:.2f} m ({voxels} voxels; the limit is '
                                 f'{MAX_CLOUD_VOXELS}): choose a coarser one')
        rows = np.ascontiguousarray(points, dtype=float)
        occupied = getattr(_BUFFERS, 'occupied', None)
        if occupied is None or len(occupied) < voxels:
            occupied = _BUFFERS.occupied = np.zeros(voxels, dtype=np.uint8)
        centres, starts, header, within, exact, exact_starts = kernel.build_cloud(
            rows, np.ascontiguousarray(centre, dtype=float), float(reach), float(resolution),
            max(_SMALLEST_CELL, _CELL_VOXELS * resolution), np.ascontiguousarray(spheres),
            float(self_padding), occupied)
        if within == 0 and len(rows) and not np.any(np.isfinite(rows).all(axis=1)):
            raise CollisionError(f'a cloud of {len(rows)} points has no finite point')
        return cls(centres, (centres, starts, header), (exact, exact_starts), float(stamp),
                   time.monotonic(),
                   len(rows), int(within), float(resolution), time.perf_counter() - started)

    def describe(self):
        """Return the cloud in words, for statuses and logs."""
        return (f'stamp {self.stamp:.3f}, {len(self.points)} points kept of '
                f'{self.source_points} ({self.within_reach} within reach, '
                f'{self.resolution * 100:g} cm voxels)')

    def age(self, now=None):
        """Return the seconds since the cloud was received."""
        return (time.monotonic() if now is None else now) - self.received
