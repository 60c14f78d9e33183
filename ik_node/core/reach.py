"""
Reachability maps: a voxel grid over the workspace, tool orientations per voxel, the index.

A map asks, for each voxel centre and each of ``N`` tool orientations, whether the arm
reaches that pose, and gives each voxel the reachability index of Zacharias et al. (2007):
100 x reached / N. The orientations are the Reuleaux and Zacharias kind: directions
spread evenly over a sphere (a Fibonacci lattice), the tool's z axis pointing from that
direction at the voxel centre, each direction with a few turns about it when the count
allows. The tool point is the voxel centre itself.

The poses are never held in memory whole. The voxels within the chain's reach are
numbered column by column (x, then y; z within a column), and a *chunk* is a fixed range
of those numbers: its poses, seeds and answers are built from the chunk's number alone.
So any chunk can be solved anywhere (a thread here, a Dask worker elsewhere) and the map
is the same bit for bit on any number of threads, workers or machines.
"""

from dataclasses import dataclass, replace
import math

from ik_node.core.errors import MapError
from ik_node.core.rotations import matrix_to_quaternion
import numpy as np

__all__ = ['CHUNK_POSES', 'MapPlan', 'MAX_ORIENTATIONS', 'MAX_POSES', 'chain_reach',
           'map_solver', 'nearest_orientations', 'plan_map', 'solve_chunk', 'tool_orientations']

#: Most poses a map may ask for; more is refused before any work.
MAX_POSES = 10**9
#: Most orientations per voxel.
MAX_ORIENTATIONS = 10_000
#: Poses per chunk, about: big enough that a Dask task's own cost (about a millisecond)
#: is well under 1 % of its solve, small enough that a progress bar moves.
CHUNK_POSES = 8192
#: The time budget of a map's solve: restarts bound the work, never the clock, so that
#: a loaded machine gives the same map.
_UNTIMED = 3600.0
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
#: Most x-y columns of a grid: the layout holds a few numbers per column (a flat extent
#: could otherwise ask for billions of columns of one voxel).
_MAX_COLUMNS = 10**7
#: Rounds of seeding missed poses from reached neighbours, and the orientations that
#: count as neighbours.
_NEIGHBOUR_ROUNDS = 8
_NEAREST_ORIENTATIONS = 4


def tool_orientations(count):
    """
    Return ``count`` tool orientations spread over the sphere of approach directions.

    Directions come from a Fibonacci lattice; with ``turns`` = the divisor of ``count``
    nearest sqrt(count / 12), each of ``count / turns`` directions gets ``turns`` turns
    of the tool about its own z axis (0, 2 pi / turns, ...): 50 orientations are 25
    directions x 2 turns.

    :param count: number of orientations, 1 .. ``MAX_ORIENTATIONS``
    :return: (count, 4) unit quaternions (x, y, z, w): the tool's z axis is the
        direction *towards* the voxel centre
    """
    turns = max(1, round(math.sqrt(count / 12.0)))
    while count % turns:
        turns -= 1
    directions = count // turns
    k = np.arange(directions)
    z = 1.0 - (2.0 * k + 1.0) / directions
    ring = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    azimuth = k * _GOLDEN_ANGLE
    outward = np.stack([ring * np.cos(azimuth), ring * np.sin(azimuth), z], axis=-1)
    approach = -outward
    # Any x axis normal to the approach will do; this one is continuous except near +-x.
    helper = np.where(np.abs(approach[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x_axis = helper - np.sum(helper * approach, axis=1, keepdims=True) * approach
    x_axis /= np.linalg.norm(x_axis, axis=1, keepdims=True)
    y_axis = np.cross(approach, x_axis)
    frames = []
    for turn in range(turns):
        angle = 2.0 * math.pi * turn / turns
        cos, sin = math.cos(angle), math.sin(angle)
        turned_x = cos * x_axis + sin * y_axis
        turned_y = np.cross(approach, turned_x)
        frames.append(np.stack([turned_x, turned_y, approach], axis=-1))
    # Direction-major: the turns of one direction sit side by side.
    return matrix_to_quaternion(np.stack(frames, axis=1).reshape(-1, 3, 3))


def nearest_orientations(quaternions, count=_NEAREST_ORIENTATIONS, block=512):
    """
    Return each orientation's ``count`` nearest others (by |q1 . q2|), nearest first.

    Row blocks keep memory at ``block`` x N numbers: 10,000 orientations would
    otherwise make a matrix of 800 MB.

    :param quaternions: (N, 4) unit quaternions
    :return: (N, min(count, N - 1)) orientation numbers
    """
    total = len(quaternions)
    nearest = min(count, total - 1)
    result = np.empty((total, nearest), dtype=np.int64)
    for start in range(0, total, block):
        similarity = np.abs(quaternions[start:start + block] @ quaternions.T)
        rows = np.arange(len(similarity))
        similarity[rows, start + rows] = -1.0
        # A stable sort of the negated similarity: ties go to the lower number, always.
        result[start:start + block] = np.argsort(-similarity, axis=1, kind='stable')[:, :nearest]
    return result


def chain_reach(chain):
    """
    Return a ball no tool position can leave: the first joint's origin and a radius.

    The first joint's origin never moves; every later link offset, the tool offset and
    each prismatic joint's longest travel can add at most their length to the distance.

    :param chain: ``Chain``
    :return: ((3,) centre in [m] in the base frame, radius in [m]); the radius is inf
        when a prismatic joint has no limit
    """
    centre = chain.origins[0, :3, 3].copy()
    radius = float(np.sum(np.linalg.norm(chain.origins[1:, :3, 3], axis=1)))
    radius += float(np.linalg.norm(chain.tool[:3, 3]))
    travel = np.maximum(np.abs(chain.lower), np.abs(chain.upper))[chain.prismatic]
    return centre, radius + float(np.sum(travel))


@dataclass(frozen=True, eq=False)
class MapPlan:
    """
    Which poses a map solves, numbered so that any chunk can be built on its own.

    :param resolution: voxel edge in [m]
    :param origin: (3,) lower corner of the grid in [m], base frame
    :param shape: (3,) voxels along x, y, z
    :param orientations: (N, 4) tool quaternions (x, y, z, w) tried in every voxel
    :param columns: (C, 3) the x and y voxel index of each column holding a voxel within
        reach, and the first such z index
    :param offsets: (C + 1,) number of voxels before each column; the last is the total
    :param neighbours: (N, k) each orientation's nearest others, nearest first
    :param random_seed: seed of the start configurations
    """

    resolution: float
    origin: np.ndarray
    shape: tuple
    orientations: np.ndarray
    columns: np.ndarray
    offsets: np.ndarray
    neighbours: np.ndarray
    random_seed: int = 0

    @property
    def voxel_count(self):
        """Return the number of voxels solved (those within the chain's reach)."""
        return int(self.offsets[-1])

    @property
    def pose_count(self):
        """Return the number of poses solved: voxels x orientations."""
        return self.voxel_count * len(self.orientations)

    @property
    def chunk_voxels(self):
        """Return the voxels of one chunk (the last may hold fewer)."""
        return max(1, CHUNK_POSES // len(self.orientations))

    @property
    def chunk_count(self):
        """Return the number of chunks."""
        return -(-self.voxel_count // self.chunk_voxels)

    def chunk_range(self, index):
        """Return the voxel numbers [start, stop) of chunk ``index``."""
        start = index * self.chunk_voxels
        return start, min(start + self.chunk_voxels, self.voxel_count)

    def voxel_indices(self, start, stop):
        """
        Return the grid indices of voxels numbered [start, stop).

        :return: (stop - start, 3) integer x, y, z indices
        """
        return self.indices_of(np.arange(start, stop))

    def indices_of(self, numbers):
        """
        Return the grid indices of the voxels of the given numbers.

        :param numbers: (k,) voxel numbers, 0 .. ``voxel_count - 1``
        :return: (k, 3) integer x, y, z indices
        """
        numbers = np.asarray(numbers, dtype=np.int64)
        column = np.searchsorted(self.offsets, numbers, side='right') - 1
        indices = self.columns[column].copy()
        indices[:, 2] += numbers - self.offsets[column]
        return indices

    def centres(self, indices):
        """Return the centres in [m] of voxels given by (k, 3) grid indices."""
        return self.origin + (np.asarray(indices) + 0.5) * self.resolution

    def chunk_poses(self, index):
        """
        Return the poses of chunk ``index``, voxel by voxel, each voxel's orientations in turn.

        :return: ((P, 3) positions in [m], (P, 4) quaternions)
        """
        centres = self.centres(self.voxel_indices(*self.chunk_range(index)))
        count = len(self.orientations)
        return (np.repeat(centres, count, axis=0),
                np.tile(self.orientations, (len(centres), 1)))


def plan_map(chain, resolution, orientation_count, extent=None, random_seed=0):
    """
    Lay out a map: the grid, the orientations and the voxels within reach.

    :param chain: spatial ``Chain``
    :param resolution: voxel edge in [m], > 0
    :param orientation_count: orientations per voxel, 1 .. ``MAX_ORIENTATIONS``
    :param extent: (x0, x1, y0, y1, z0, z1) box in [m] in the base frame, or None for
        the box around ``chain_reach``
    :param random_seed: seed of the start configurations
    :return: ``MapPlan``
    :raises MapError: a resolution that is not a positive number or asks for more than
        ``MAX_POSES`` poses (with the count), a bad orientation count or extent, a planar
        chain, or no extent for a chain of unbounded reach
    """
    if chain.planar:
        raise MapError('reachability maps are for spatial chains; this chain is planar')
    if isinstance(orientation_count, bool) or not isinstance(orientation_count, int) or \
            not 1 <= orientation_count <= MAX_ORIENTATIONS:
        raise MapError(f'orientations must be an integer within 1 .. {MAX_ORIENTATIONS}, got '
                       f'{orientation_count!r}')
    if not isinstance(resolution, (int, float)) or isinstance(resolution, bool) or \
            not math.isfinite(resolution) or resolution <= 0:
        raise MapError(f'resolution must be a finite number > 0 in [m], got {resolution!r}')
    centre, radius = chain_reach(chain)
    if extent is None:
        if not math.isfinite(radius):
            raise MapError('this chain has a prismatic joint without limits: give --extent')
        low, high = centre - radius, centre + radius
    else:
        box = np.asarray(extent, dtype=float)
        if box.shape != (6,) or not np.all(np.isfinite(box)):
            raise MapError(f'extent must be 6 finite numbers X0 X1 Y0 Y1 Z0 Z1 in [m], got '
                           f'{list(extent)!r}')
        low, high = box[0::2], box[1::2]
        for axis, a, b in zip('xyz', low, high):
            if a >= b:
                raise MapError(f'extent: {axis} min {a:g} must be below {axis} max {b:g}')
    # Before any array: a resolution of 1e-9 m would lay out 10^27 voxels.
    cells = np.ceil((high - low) / resolution)
    if float(np.prod(cells)) * orientation_count > MAX_POSES * 8:
        raise MapError(f'resolution {resolution:g} m makes about '
                       f'{float(np.prod(cells)) * orientation_count:.3g} poses; the limit is '
                       f'{MAX_POSES:.0e}')
    if cells[0] * cells[1] > _MAX_COLUMNS:
        raise MapError(f'resolution {resolution:g} m makes {cells[0]:.0f} x {cells[1]:.0f} '
                       f'columns of voxels; the limit is {_MAX_COLUMNS:.0e}')
    shape = tuple(int(c) for c in cells)
    origin = low.astype(float)
    # Per x-y column, the run of z indices whose centres lie within reach (a ball cuts a
    # column in one interval), clipped to the grid.
    ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing='ij')
    ix, iy = ix.ravel(), iy.ravel()
    dx = origin[0] + (ix + 0.5) * resolution - centre[0]
    dy = origin[1] + (iy + 0.5) * resolution - centre[1]
    inside = dx * dx + dy * dy <= radius * radius
    half = np.sqrt(np.where(inside, radius * radius - dx * dx - dy * dy, 0.0))
    z_low = np.ceil((centre[2] - half - origin[2]) / resolution - 0.5)
    z_high = np.floor((centre[2] + half - origin[2]) / resolution - 0.5)
    z_low = np.clip(np.where(np.isfinite(z_low), z_low, 0), 0, shape[2])
    z_high = np.clip(np.where(np.isfinite(z_high), z_high, shape[2] - 1), -1, shape[2] - 1)
    keep = inside & (z_high >= z_low)
    counts = (z_high - z_low + 1)[keep].astype(np.int64)
    columns = np.stack([ix[keep], iy[keep], z_low[keep].astype(np.int64)], axis=1)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    orientations = tool_orientations(orientation_count)
    plan = MapPlan(float(resolution), origin, shape, orientations, columns.astype(np.int64),
                   offsets, nearest_orientations(orientations), int(random_seed))
    if plan.pose_count > MAX_POSES:
        raise MapError(f'resolution {resolution:g} m makes {plan.pose_count} poses '
                       f'({plan.voxel_count} voxels x {orientation_count} orientations); the '
                       f'limit is {MAX_POSES:.0e}')
    return plan


def map_solver(solver, max_restarts):
    """
    Return the solver a map uses: the same chain, settings and collision model, untimed.

    A map needs to know whether a pose is reached, not which answer: ``prefer`` is
    ``first``; restarts, not a time budget, bound each solve, so the map does not depend
    on how busy the machine is.

    :param solver: ``Solver`` of the parameter file
    :param max_restarts: restarts per pose
    :return: ``Solver``
    """
    settings = replace(solver.settings, prefer='first', timeout=_UNTIMED,
                       max_restarts=int(max_restarts))
    return type(solver)(solver.chain, settings, solver.collision, solver.world)


def solve_chunk(solver, plan, index):
    """
    Solve every pose of one chunk; the same answers wherever and however it runs.

    First every pose from a seeded random configuration (with the solver's restarts).
    Then, round after round, each pose still missed starts once more from the answer of
    a reached neighbour: the same orientation in the voxel numbered one below or above
    (up or down its column, or the end of the next column), or one of the nearest
    orientations in the same voxel. Nearby poses have nearby answers, so this finds in
    one attempt most of what many random restarts would (measured on 8 chunks of the
    Panda at 5 cm: 49.7 % of poses reached at 51,000 poses/s, against 51.4 % at 7,200/s
    with 20 random restarts and no neighbours). It uses nothing outside the chunk.

    :param solver: ``Solver`` from ``map_solver``
    :param plan: ``MapPlan``
    :param index: chunk number, 0 .. ``plan.chunk_count - 1``
    :return: (P,) bool: which of the chunk's poses were reached (converged, free)
    """
    positions, quaternions = plan.chunk_poses(index)
    rng = np.random.default_rng((plan.random_seed, index))
    seeds = solver.chain.random_configurations(rng, len(positions))
    result = solver.solve_batch(positions, quaternions, seeds)
    reached, answers = result.converged.copy(), result.positions.copy()
    count = len(plan.orientations)
    neighbours = plan.neighbours
    for _ in range(_NEIGHBOUR_ROUNDS):
        missed = np.flatnonzero(~reached)
        voxel, orientation = np.divmod(missed, count)
        candidates = [missed - count, missed + count,
                      *(voxel * count + neighbours[orientation, k]
                        for k in range(neighbours.shape[1]))]
        source = np.full(len(missed), -1)
        for candidate in candidates:
            usable = (candidate >= 0) & (candidate < len(reached))
            usable[usable] &= reached[candidate[usable]]
            take = usable & (source < 0)
            source[take] = candidate[take]
        retry = source >= 0
        if not np.any(retry):
            break
        again = solver.solve_batch(positions[missed[retry]], quaternions[missed[retry]],
                                   answers[source[retry]])
        reached[missed[retry]] = again.converged
        answers[missed[retry]] = again.positions
        if not np.any(again.converged):
            break
    return reached
