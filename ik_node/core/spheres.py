"""
Fit spheres that cover a triangle mesh: every point of its surface lies inside one.

The fit (deterministic; its loops compiled in ``fitting``):

1. The surface is sampled by the voxels of side ``edge`` it passes through: every point
   of every triangle lies within ``SLACK_PER_STEP * edge`` of a voxel centre, so a
   sphere set that covers the centres, grown by that much, covers the whole surface, not
   only samples of it. A large link gets a longer edge, so that it has at most
   ``MOST_SAMPLES`` samples.
2. Candidate centres are the points of a grid of about ``_GRID_CELLS`` over the box that
   the surface encloses (``fitting.enclosed``: cells the outside cannot reach past the
   samples; robust to small holes and to links exported as many overlapping shells,
   where a winding number of a simplified copy found 2-5 % of the inside of a UR3's
   links and left their spheres 2-5 cm too large). A candidate at depth d below the
   surface that faces the outside (faces where two shells overlap lie within the link)
   gets radius d + ``excess``: its ball reaches at most ``excess`` beyond the surface,
   so the union never bulges far past the geometry.
3. Greedy set cover picks the candidate that covers the most uncovered samples until
   all are covered; samples no candidate reaches (a sharp corner) get spheres of radius
   ``excess`` centred on them. When more than ``most`` spheres are needed, the allowed
   excess grows by a quarter and the cover runs again.
4. Each sphere then shrinks to the samples it holds deepest (``fitting.shrink``).

A link of a UR10 (1,000 triangles over 0.45 m^2) fits in about a second, in memory that
does not grow with the mesh. Fits are cached on disk by the geometry's content
(``fit_cached``).
"""

import hashlib
import math
import os
from pathlib import Path
import tempfile
import threading

from ik_node.core.kernel import fitting
import numpy as np

__all__ = ['cache_directory', 'fit_cached', 'fit_name', 'fit_spheres', 'FIT_EDGE',
           'FIT_EXCESS', 'MOST_SPHERES', 'save_atomically', 'SHIPPED_FITS']

#: Side of the voxels that sample the surface, in [m] (``fitting.voxel_samples``).
FIT_EDGE = 0.0025
#: How far a sphere may first reach beyond the surface, in [m].
FIT_EXCESS = 0.005
#: Most spheres for one geometry (a link may hold several geometries): this many, or one
#: per ``_AREA_PER_SPHERE`` of surface for large ones, up to twice this many.
MOST_SPHERES = 64
_AREA_PER_SPHERE = 0.003
# Candidate centres: a grid of about this many points over the geometry's box, at
# least ``_GRID`` along its longest side.
_GRID_CELLS = 3000
_GRID = 20
#: Most surface samples of one geometry, and most lattice points walked to find them
#: (the step grows past either, and the slack with it).
MOST_SAMPLES = 40_000
MOST_LATTICE = 20_000_000
#: Most cells of the inside test's grid (``fitting.enclosed``): a larger box gets
#: longer cells (a byte and a word of memory each).
MOST_INSIDE_CELLS = 4_000_000
_SMALLEST_SPACING = 0.003
#: Fits that come with the package: those of the shipped robots (``bash dev.sh fits``
#: writes them anew after the fit changes; a test says when they are stale).
SHIPPED_FITS = Path(__file__).resolve().parent / 'fits'
# np.load parses a file's header with ast, which CPython 3.11 cannot do on two threads
# at once ("AST constructor recursion depth mismatch"): links fit in parallel load one
# at a time.
_LOADING = threading.Lock()
# Bump when the fit changes, so that old cache entries are not read.
_FIT_VERSION = 5


def cache_directory():
    """Return where fits are cached: ``$IK_NODE_CACHE`` or ``~/.cache/ik_node``."""
    configured = os.environ.get('IK_NODE_CACHE')
    if configured:
        return Path(configured)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'ik_node'


def _samples(triangles, step):
    """
    Return the surface's voxel samples (``fitting.voxel_samples``) and their step.

    The given step, or a longer one should that give more than ``MOST_SAMPLES`` samples
    (a large link) or walk more than ``MOST_LATTICE`` lattice points, so that the fit's
    time and memory stay bounded whatever the mesh (the slack added to every radius
    grows with the step).
    """
    low = triangles.reshape(-1, 3).min(axis=0)
    high = triangles.reshape(-1, 3).max(axis=0)
    while True:
        count = fitting.lattice_count(triangles, step)
        if count > MOST_LATTICE:
            step *= 1.05 * math.sqrt(count / MOST_LATTICE)
            continue
        shape = (np.floor((high - low) / step) + 1).astype(np.int64)
        points = fitting.voxel_samples(triangles, step, low, shape)
        if len(points) <= MOST_SAMPLES:
            return points, step
        step *= 1.05 * math.sqrt(len(points) / MOST_SAMPLES)


class _Grid:
    """Samples sorted into cubic cells, for the kernel's searches near a point."""

    def __init__(self, points, cell):
        self.points = points
        self.low = points.min(axis=0) - 0.5 * cell
        self.cell = float(cell)
        self.shape = (np.ceil((points.max(axis=0) + 0.5 * cell - self.low) / cell)
                      .astype(np.int64) + 1)
        self.order, self.start = fitting.point_grid(points, self.low, self.cell, self.shape)

    def arrays(self):
        return self.points, self.order, self.start, self.low, self.cell, self.shape


def fit_spheres(vertices, faces, edge=FIT_EDGE, excess=FIT_EXCESS, most=None):
    """
    Fit spheres whose union covers a triangle mesh's whole surface.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles as vertex indices
    :param edge: longest edge of the sampled surface in [m] (longer for a large link)
    :param excess: how far a sphere may first reach beyond the surface, in [m]
    :param most: most spheres; default ``MOST_SPHERES`` or more for a large surface
    :return: (k, 4) spheres: centre x, y, z and radius, in [m]
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    triangles = np.ascontiguousarray(vertices[faces])
    if most is None:
        area = 0.5 * np.sum(np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0],
                                                    triangles[:, 2] - triangles[:, 0]), axis=1))
        most = int(np.clip(area / _AREA_PER_SPHERE, MOST_SPHERES, 2 * MOST_SPHERES))
    points, edge = _samples(triangles, edge)
    slack = fitting.SLACK_PER_STEP * edge
    low, high = points.min(axis=0), points.max(axis=0)
    longest = float(np.max(high - low))
    sides = np.maximum(high - low, longest / _GRID)
    spacing = max(float(np.prod(sides) / _GRID_CELLS) ** (1.0 / 3.0), _SMALLEST_SPACING)
    axes = [np.arange(lo + 0.5 * spacing, hi, spacing) if hi - lo > spacing else
            np.array([0.5 * (lo + hi)]) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    cell = edge
    if np.prod((high - low) / edge + 6.0) > MOST_INSIDE_CELLS:
        cell = max(1.5 * edge, float(np.prod(high - low + 6.0 * edge) / MOST_INSIDE_CELLS)
                   ** (1.0 / 3.0))
    enclosed, facing = fitting.enclosed(grid, points, cell)
    inside = grid[enclosed]
    if not len(inside):
        # Too thin for the grid (or open): one sphere about the middle covers it.
        inside = 0.5 * (low + high)[None]
    inside = np.ascontiguousarray(inside)
    samples = _Grid(points, max(spacing, longest / _GRID_CELLS ** (1.0 / 3.0)))
    # Depth below the surface that faces the outside: faces where two bodies of the mesh
    # overlap lie inside the link, and a ball may pass them (it must still cover them).
    outer = _Grid(points[facing], samples.cell) if np.any(facing) else samples
    depth = fitting.nearest_distances(inside, *outer.arrays())
    # Covering a subset never takes more spheres than covering the whole: the excess at
    # which every eighth sample is covered by ``most`` is where the full search starts,
    # which spares it most of its rounds.
    subset = np.ascontiguousarray(points[::8])
    if len(subset) >= 64:
        few = _Grid(subset, samples.cell)
        while len(fitting.cover(*few.arrays(), inside, depth + excess, excess)) > most:
            excess *= 1.25
    while True:
        spheres = fitting.cover(*samples.arrays(), inside, depth + excess, excess)
        if len(spheres) <= most:
            break
        excess *= 1.25
    fitting.shrink(spheres, *samples.arrays())
    spheres = spheres[spheres[:, 3] > 0.0]
    spheres[:, 3] += slack
    return spheres


def save_atomically(path, array):
    """
    Write an array to ``path`` through a temporary file, so a reader never sees half.

    A cache that cannot be written is only a slower next start: errors are ignored.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix='.npy', delete=False) as stream:
            np.save(stream, array)
        os.replace(stream.name, path)
    except OSError:
        pass


def fit_name(vertices, faces):
    """Return the cache file name of a mesh's fit: a hash of the fit and of the geometry."""
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    digest = hashlib.sha256(repr((_FIT_VERSION, FIT_EDGE, FIT_EXCESS, MOST_SPHERES, _GRID,
                                  vertices.shape, faces.shape)).encode())
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    return f'{digest.hexdigest()[:32]}.npy'


def fit_cached(vertices, faces, directory=None, on_fit=None):
    """
    Return ``fit_spheres`` of a mesh, from the on-disk cache when it has been fitted before.

    The key is a hash of the fit's version and settings and of the geometry itself, so a
    changed mesh is fitted anew; a cache that cannot be written is only a slower start.
    The fits of the shipped robots come with the package (``SHIPPED_FITS``), so their
    first start on a new machine fits nothing.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles
    :param directory: cache directory; default ``cache_directory()``
    :param on_fit: called before a mesh that no cache holds is fitted
    :return: (k, 4) spheres
    """
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    name = fit_name(vertices, faces)
    folder = Path(directory or cache_directory()) / 'spheres'
    path = folder / name
    for candidate in (path, SHIPPED_FITS / name):
        try:
            with _LOADING:
                spheres = np.load(candidate, allow_pickle=False)
            if spheres.ndim == 2 and spheres.shape[1] == 4 and np.all(np.isfinite(spheres)):
                return spheres
        except (OSError, ValueError):
            pass
    if on_fit is not None:
        on_fit()
    spheres = fit_spheres(vertices, faces)
    save_atomically(path, spheres)
    return spheres
