"""
Fit spheres that cover a triangle mesh: every point of its surface lies inside one.

The fit (deterministic, numpy only):

1. The surface is subdivided until no edge is longer than ``edge``; every point of a
   triangle then lies within ``edge / sqrt(3)`` (its circumradius bound) of one of its
   vertices, so a sphere set that covers the vertices, grown by that much, covers the
   whole surface, not only samples of it.
2. Candidate centres are the points of a grid that lie inside the mesh (generalized
   winding number, robust to small holes). A candidate at depth d below the surface
   gets radius d + ``excess``: its ball reaches at most ``excess`` beyond the surface,
   so the union never bulges far past the geometry.
3. Greedy set cover picks the candidate that covers the most uncovered vertices (of an
   even subsample) until all are covered; then every vertex that no sphere holds (a
   sharp corner, a vertex between samples) grows the sphere that must grow least.
   When more than ``most`` spheres are needed, the allowed excess grows
   by half and the fit runs again.

Fits are cached on disk by the geometry's content (``fit_cached``).
"""

import hashlib
import math
import os
from pathlib import Path
import tempfile

import numpy as np

__all__ = ['cache_directory', 'fit_cached', 'fit_spheres', 'FIT_EDGE', 'FIT_EXCESS',
           'MOST_SPHERES', 'winding_numbers']

#: Longest edge of the subdivided surface, in [m].
FIT_EDGE = 0.004
#: How far a sphere may first reach beyond the surface, in [m].
FIT_EXCESS = 0.01
#: Most spheres for one geometry (a link may hold several geometries).
MOST_SPHERES = 24
# Grid candidates along the longest side of the geometry's box.
_GRID = 16
# Surface points the greedy cover works on; every point is checked after it.
_COVER_POINTS = 6000
# Bump when the fit changes, so that old cache entries are not read.
_FIT_VERSION = 1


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


def _subdivide(vertices, faces, edge):
    """Return the vertices of the surface split until no edge is longer than ``edge``."""
    import trimesh
    points, _ = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=edge, max_iter=30)
    return np.unique(np.round(points, 12), axis=0)


def fit_spheres(vertices, faces, edge=FIT_EDGE, excess=FIT_EXCESS, most=MOST_SPHERES):
    """
    Fit spheres whose union covers a triangle mesh's whole surface.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles as vertex indices
    :param edge: longest edge of the subdivided surface in [m]
    :param excess: how far a sphere may first reach beyond the surface, in [m]
    :param most: most spheres
    :return: (k, 4) spheres: centre x, y, z and radius, in [m]
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    points = _subdivide(vertices, faces, edge)
    slack = edge / math.sqrt(3.0)
    low, high = points.min(axis=0), points.max(axis=0)
    spacing = max(float(np.max(high - low)), 1e-6) / _GRID
    axes = [np.arange(lo + 0.5 * spacing, hi, spacing) if hi - lo > spacing else
            np.array([0.5 * (lo + hi)]) for lo, hi in zip(low, high)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    inside = grid[np.abs(winding_numbers(grid, vertices, faces)) > 0.5]
    if not len(inside):
        # Too thin for the grid (or open): one sphere about the middle covers it.
        inside = 0.5 * (low + high)[None]
    sample = points[::max(1, len(points) // _COVER_POINTS)]
    squared = _squared_distances(inside, sample)
    depth = np.sqrt(squared.min(axis=1))
    while True:
        spheres = _cover(sample, inside, squared, depth, excess)
        if len(spheres) <= most:
            break
        excess *= 1.5
    _grow_to_cover(spheres, points)
    spheres[:, 3] += slack
    return spheres


def _squared_distances(left, right):
    """Return the (l, r) squared distances between two point sets, by one product."""
    squared = (np.einsum('ij,ij->i', left, left)[:, None]
               + np.einsum('ij,ij->i', right, right)[None] - 2.0 * left @ right.T)
    return np.maximum(squared, 0.0, out=squared)


def _cover(points, candidates, squared, depth, excess):
    """Return spheres from ``candidates`` that cover every point, chosen greedily."""
    radii = depth + excess
    covers = squared <= (radii * radii)[:, None]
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
    return spheres


def _grow_to_cover(spheres, points):
    """Grow, for each point no sphere holds, the sphere that needs to grow least."""
    for start in range(0, len(points), 8192):
        block = points[start:start + 8192]
        reach = np.sqrt(_squared_distances(block, spheres[:, :3])) - spheres[None, :, 3]
        outside = np.flatnonzero(reach.min(axis=1) > 0.0)
        for row in outside:
            reach_row = np.linalg.norm(spheres[:, :3] - block[row], axis=1) - spheres[:, 3]
            nearest = int(np.argmin(reach_row))
            spheres[nearest, 3] += max(reach_row[nearest], 0.0)


def fit_cached(vertices, faces, directory=None):
    """
    Return ``fit_spheres`` of a mesh, from the on-disk cache when it has been fitted before.

    The key is a hash of the fit's version and settings and of the geometry itself, so a
    changed mesh is fitted anew; a cache that cannot be written is only a slower start.

    :param vertices: (v, 3) vertices in [m]
    :param faces: (f, 3) triangles
    :param directory: cache directory; default ``cache_directory()``
    :return: (k, 4) spheres
    """
    vertices = np.ascontiguousarray(vertices, dtype=float)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    digest = hashlib.sha256(repr((_FIT_VERSION, FIT_EDGE, FIT_EXCESS, MOST_SPHERES, _GRID,
                                  vertices.shape, faces.shape)).encode())
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    folder = Path(directory or cache_directory()) / 'spheres'
    path = folder / f'{digest.hexdigest()[:32]}.npy'
    try:
        spheres = np.load(path, allow_pickle=False)
        if spheres.ndim == 2 and spheres.shape[1] == 4 and np.all(np.isfinite(spheres)):
            return spheres
    except (OSError, ValueError):
        pass
    spheres = fit_spheres(vertices, faces)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, suffix='.npy', delete=False) as stream:
            np.save(stream, spheres)
        os.replace(stream.name, path)
    except OSError:
        pass
    return spheres
