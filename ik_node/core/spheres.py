"""
Fit spheres that cover a triangle mesh: every point of its surface lies inside one.

The fit (deterministic, numpy only):

1. The surface is subdivided until no edge is longer than ``edge``; every point of a
   triangle then lies within ``edge / sqrt(3)`` (its circumradius bound) of one of its
   vertices, so a sphere set that covers the vertices, grown by that much, covers the
   whole surface, not only samples of it.
2. Candidate centres are the points of a grid that lie inside the mesh (generalized
   winding number, robust to small holes; for a mesh of more than ``INSIDE_FACES``
   triangles, of a copy simplified to that many, which only chooses candidates: the
   cover below is still of the whole surface). A candidate at depth d below the surface
   gets radius d + ``excess``: its ball reaches at most ``excess`` beyond the surface,
   so the union never bulges far past the geometry.
3. Greedy set cover picks the candidate that covers the most uncovered vertices until
   all are covered; vertices no candidate reaches (a sharp corner) get spheres of
   radius ``excess`` centred on them. When more than ``most`` spheres are needed, the
   allowed excess grows by a quarter and the fit runs again.
4. Each sphere then shrinks to the vertices it holds deepest (``_shrink``).

Fits are cached on disk by the geometry's content (``fit_cached``).
"""

import hashlib
import math
import os
from pathlib import Path
import tempfile

import numpy as np

__all__ = ['cache_directory', 'fit_cached', 'fit_name', 'fit_spheres', 'FIT_EDGE',
           'FIT_EXCESS', 'MOST_SPHERES', 'save_atomically', 'SHIPPED_FITS', 'winding_numbers']

#: Longest edge of the subdivided surface, in [m].
FIT_EDGE = 0.004
#: How far a sphere may first reach beyond the surface, in [m].
FIT_EXCESS = 0.005
#: Most spheres for one geometry (a link may hold several geometries): this many, or one
#: per ``_AREA_PER_SPHERE`` of surface for large ones, up to twice this many.
MOST_SPHERES = 64
_AREA_PER_SPHERE = 0.003
# Grid candidates along the longest side of the geometry's box.
_GRID = 20
#: Most triangles the inside test of the grid runs on; a finer mesh is simplified first
#: (its winding numbers cost a grid point times a triangle: 50,000 triangles took minutes
#: and gigabytes, a copy of 2,000 a second).
INSIDE_FACES = 2000
_SMALLEST_SPACING = 0.003
#: Fits that come with the package: those of the shipped robots (``bash dev.sh fits``
#: writes them anew after the fit changes; a test says when they are stale).
SHIPPED_FITS = Path(__file__).resolve().parent / 'fits'
# Bump when the fit changes, so that old cache entries are not read.
_FIT_VERSION = 3


def cache_directory():
    """Return where fits are cached: ``$IK_NODE_CACHE`` or ``~/.cache/ik_node``."""
    configured = os.environ.get('IK_NODE_CACHE')
    if configured:
        return Path(configured)
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'ik_node'


def winding_numbers(points, vertices, faces):
    """
    Return the generalized winding number of each point: +-1 inside, 0 outside.

    The sign is the faces' orientation.

    Van Oosterom and Strackee's solid angle of every triangle, summed over 4 pi.

    :param points: (p, 3) query points
    :param vertices: (v, 3) mesh vertices
    :param faces: (f, 3) vertex indices
    :return: (p,) winding numbers
    """
    total = np.zeros(len(points))
    triangles = vertices[faces]
    for start in range(0, len(points), 512):
        block = points[start:start + 512, None, None, :] - triangles[None]
        lengths = np.linalg.norm(block, axis=-1)
        a, b, c = block[..., 0, :], block[..., 1, :], block[..., 2, :]
        la, lb, lc = lengths[..., 0], lengths[..., 1], lengths[..., 2]
        numerator = np.einsum('pfi,pfi->pf', a, np.cross(b, c))
        denominator = (la * lb * lc + np.einsum('pfi,pfi->pf', a, b) * lc
                       + np.einsum('pfi,pfi->pf', b, c) * la
                       + np.einsum('pfi,pfi->pf', c, a) * lb)
        total[start:start + 512] = np.arctan2(numerator, denominator).sum(axis=1)
    return total / (2.0 * math.pi)


def _inside_proxy(vertices, faces):
    """Return the mesh, or for more than ``INSIDE_FACES`` triangles a simplified copy."""
    if len(faces) <= INSIDE_FACES:
        return vertices, faces
    try:
        import fast_simplification
    except ImportError:  # a ROS install without it (no rosdep key): slower, as exact
        return vertices, faces
    simple_vertices, simple_faces = fast_simplification.simplify(
        vertices.astype(np.float32), faces.astype(np.int32),
        target_reduction=1.0 - INSIDE_FACES / len(faces))
    if not len(simple_faces):
        return vertices, faces
    return np.asarray(simple_vertices, dtype=float), np.asarray(simple_faces, dtype=np.int64)


def _subdivide(vertices, faces, edge):
    """Return the vertices of the surface split until no edge is longer than ``edge``."""
    import trimesh
    points, _ = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=edge, max_iter=30)
    return np.unique(np.round(points, 12), axis=0)


def fit_spheres(vertices, faces, edge=FIT_EDGE, excess=FIT_EXCESS, most=None):
    """
    Fit spheres whose union covers a triangle mesh's whole surface.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles as vertex indices
    :param edge: longest edge of the subdivided surface in [m]
    :param excess: how far a sphere may first reach beyond the surface, in [m]
    :param most: most spheres; default ``MOST_SPHERES`` or more for a large surface
    :return: (k, 4) spheres: centre x, y, z and radius, in [m]
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    if most is None:
        triangles = vertices[faces]
        area = 0.5 * np.sum(np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0],
                                                    triangles[:, 2] - triangles[:, 0]), axis=1))
        most = int(np.clip(area / _AREA_PER_SPHERE, MOST_SPHERES, 2 * MOST_SPHERES))
    points = _subdivide(vertices, faces, edge)
    slack = edge / math.sqrt(3.0)
    low, high = points.min(axis=0), points.max(axis=0)
    spacing = max(float(np.max(high - low)) / _GRID, _SMALLEST_SPACING)
    axes = [np.arange(lo + 0.5 * spacing, hi, spacing) if hi - lo > spacing else
            np.array([0.5 * (lo + hi)]) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    inside = grid[np.abs(winding_numbers(grid, *_inside_proxy(vertices, faces))) > 0.5]
    if not len(inside):
        # Too thin for the grid (or open): one sphere about the middle covers it.
        inside = 0.5 * (low + high)[None]
    # Candidate-to-point distances, once for every retry (float32: a few hundred MB at most).
    squared = np.concatenate([_squared_distances(inside, points[start:start + 4096]).astype(
        np.float32) for start in range(0, len(points), 4096)], axis=1)
    depth = np.sqrt(squared.min(axis=1).astype(float))
    while True:
        spheres = _cover(points, inside, squared, depth, excess)
        if len(spheres) <= most:
            break
        excess *= 1.25
    _shrink(spheres, points)
    spheres[:, 3] += slack
    return spheres


def _shrink(spheres, points):
    """
    Shrink each sphere to the points it alone must hold.

    Each point goes to the sphere that holds it deepest (relative to the radius); a
    sphere's radius becomes the distance to its farthest point. Every point stays held,
    and no sphere grows.
    """
    depth = np.full(len(points), -np.inf)
    owner = np.zeros(len(points), dtype=np.int64)
    for index, sphere in enumerate(spheres):
        share = 1.0 - np.linalg.norm(points - sphere[:3], axis=1) / sphere[3]
        better = share > depth
        depth[better], owner[better] = share[better], index
    for index, sphere in enumerate(spheres):
        mine = points[owner == index]
        sphere[3] = np.max(np.linalg.norm(mine - sphere[:3], axis=1)) if len(mine) else 0.0
    keep = spheres[:, 3] > 0.0
    spheres[~keep, 3] = 0.0


def _squared_distances(left, right):
    """Return the (l, r) squared distances between two point sets, by one product."""
    squared = (np.einsum('ij,ij->i', left, left)[:, None]
               + np.einsum('ij,ij->i', right, right)[None] - 2.0 * left @ right.T)
    return np.maximum(squared, 0.0, out=squared)


def _cover(points, candidates, squared, depth, excess):
    """Return spheres from ``candidates`` that cover every point, chosen greedily."""
    radii = depth + excess
    covers = squared <= (radii * radii).astype(np.float32)[:, None]
    gains = covers.sum(axis=1)
    uncovered = np.ones(len(points), dtype=bool)
    chosen = []
    while uncovered.any():
        best = int(np.argmax(gains))
        if gains[best] == 0:
            break
        chosen.append(best)
        newly = np.flatnonzero(covers[best] & uncovered)
        uncovered[newly] = False
        gains -= covers[:, newly].sum(axis=1)
    spheres = np.column_stack([candidates[chosen], radii[chosen]]) if chosen else \
        np.array([[*candidates[0], radii[0]]])
    # A corner no candidate reaches gets a sphere of radius ``excess`` centred on it,
    # which reaches no further beyond the surface than the others.
    corners = []
    left = points[uncovered]
    while len(left):
        corners.append([*left[0], excess])
        left = left[np.linalg.norm(left - left[0], axis=1) > excess]
    return np.vstack([spheres, corners]) if corners else spheres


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


def fit_cached(vertices, faces, directory=None):
    """
    Return ``fit_spheres`` of a mesh, from the on-disk cache when it has been fitted before.

    The key is a hash of the fit's version and settings and of the geometry itself, so a
    changed mesh is fitted anew; a cache that cannot be written is only a slower start.
    The fits of the shipped robots come with the package (``SHIPPED_FITS``), so their
    first start on a new machine fits nothing.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles
    :param directory: cache directory; default ``cache_directory()``
    :return: (k, 4) spheres
    """
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    name = fit_name(vertices, faces)
    folder = Path(directory or cache_directory()) / 'spheres'
    path = folder / name
    for candidate in (path, SHIPPED_FITS / name):
        try:
            spheres = np.load(candidate, allow_pickle=False)
            if spheres.ndim == 2 and spheres.shape[1] == 4 and np.all(np.isfinite(spheres)):
                return spheres
        except (OSError, ValueError):
            pass
    spheres = fit_spheres(vertices, faces)
    save_atomically(path, spheres)
    return spheres
