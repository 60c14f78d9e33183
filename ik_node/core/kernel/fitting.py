"""
The compiled loops of the sphere fit (``spheres.py``): surface samples, inside test, cover.

Plain loops over flat arrays, compiled by numba and cached with the solver's kernels
(``kernel_cache``), without the GIL, so that two links fit at once on two cores. A
uniform grid of cells (``point_grid``) answers "which samples lie within r of c", so
that the greedy cover's cost is the samples near each candidate, not all of them: a
link of 250,000 samples fits in a fraction of a second instead of minutes. Calls
nothing in ik_node but ``kernel_cache``; ``spheres.py`` calls it.
"""

import math

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

__all__ = ['cover', 'enclosed', 'lattice_count', 'nearest_distances', 'point_grid', 'shrink',
           'SLACK_PER_STEP', 'voxel_samples', 'WALL']

#: How far a surface point may lie from its voxel sample, per voxel side (``voxel_samples``).
SLACK_PER_STEP = 1.0 / math.sqrt(3.0) + math.sqrt(3.0) / 2.0
#: Cells the wall of ``enclosed`` grows each way from a sample's cell. On cells of the
#: samples' own step, each sample at its cell's centre, that holds every point of the
#: surface (within ``SLACK_PER_STEP``, 1.45 steps, of a sample: less than the 1.5 the
#: grown cell reaches), so the outside cannot leak in between two samples. More would
#: also seal grooves and gaps up to 2 * WALL + 1 cells wide, and count them inside.
WALL = 1


@njit(cache=True, nogil=True)
def lattice_count(triangles, edge):
    """Return the points ``lattice_points`` makes of (f, 3, 3) triangles for ``edge``."""
    total = 0
    for index in range(triangles.shape[0]):
        k = _divisions(triangles[index], edge)
        total += (k + 1) * (k + 2) // 2
    return total


@njit(cache=True, nogil=True)
def _divisions(triangle, edge):
    longest = 0.0
    for a in range(3):
        b = (a + 1) % 3
        length = math.sqrt((triangle[a, 0] - triangle[b, 0]) ** 2
                           + (triangle[a, 1] - triangle[b, 1]) ** 2
                           + (triangle[a, 2] - triangle[b, 2]) ** 2)
        longest = max(longest, length)
    return max(1, int(math.ceil(longest / edge)))


@njit(cache=True, nogil=True)
def voxel_samples(triangles, step, low, shape):
    """
    Return the centres of the cubic voxels of side ``step`` that the surface passes through.

    Each triangle is walked by its barycentric lattice: a triangle whose longest edge is
    l gets k = ceil(l / step) steps along each side, so its k^2 sub-triangles are copies
    of it scaled by 1/k and every point of it lies within ``step / sqrt(3)`` of a lattice
    point. Each lattice point lies within ``step * sqrt(3) / 2`` of its voxel's centre:
    every point of the surface is within ``SLACK_PER_STEP * step`` of a returned centre.
    A voxel stands once however many lattice points fall in it, so slivers and fine
    meshes cost no more samples than their area needs.
    """
    keys = np.empty(lattice_count(triangles, step), dtype=np.int64)
    row = 0
    for index in range(triangles.shape[0]):
        t = triangles[index]
        k = _divisions(t, step)
        for i in range(k + 1):
            for j in range(k + 1 - i):
                u, v = i / k, j / k
                key = 0
                for axis in range(2, -1, -1):
                    x = t[0, axis] + u * (t[1, axis] - t[0, axis]) + v * (t[2, axis] - t[0, axis])
                    c = min(max(int((x - low[axis]) / step), 0), shape[axis] - 1)
                    key = key * shape[axis] + c
                keys[row] = key
                row += 1
    keys = np.unique(keys)
    out = np.empty((keys.shape[0], 3))
    for row in range(keys.shape[0]):
        key = keys[row]
        for axis in range(3):
            out[row, axis] = low[axis] + (key % shape[axis] + 0.5) * step
            key //= shape[axis]
    return out


@njit(cache=True, nogil=True)
def point_grid(points, low, cell, shape):
    """
    Sort points into a uniform grid of cubic cells.

    :return: (order, start): the point indices sorted by cell, and where each cell's run
        begins in ``order`` (cells + 1 entries, x fastest)
    """
    cells = shape[0] * shape[1] * shape[2]
    keys = np.empty(points.shape[0], dtype=np.int64)
    for index in range(points.shape[0]):
        keys[index] = _cell_key(points[index], low, cell, shape)
    order = np.argsort(keys, kind='mergesort')
    start = np.zeros(cells + 1, dtype=np.int64)
    for index in range(points.shape[0]):
        start[keys[index] + 1] += 1
    for key in range(cells):
        start[key + 1] += start[key]
    return order, start


@njit(cache=True, nogil=True)
def _cell_key(point, low, cell, shape):
    key = 0
    for axis in range(2, -1, -1):
        c = int((point[axis] - low[axis]) / cell)
        c = min(max(c, 0), shape[axis] - 1)
        key = key * shape[axis] + c
    return key


@njit(cache=True, nogil=True)
def _cell_range(center, radius, low, cell, shape, axis):
    first = int(math.floor((center[axis] - radius - low[axis]) / cell))
    last = int(math.floor((center[axis] + radius - low[axis]) / cell))
    return max(first, 0), min(last, shape[axis] - 1)


@njit(cache=True, nogil=True)
def _cell_box(center, radius, low, cell, shape):
    """Return the first and last cell along x, y and z that a ball of ``radius`` reaches."""
    x0, x1 = _cell_range(center, radius, low, cell, shape, 0)
    y0, y1 = _cell_range(center, radius, low, cell, shape, 1)
    z0, z1 = _cell_range(center, radius, low, cell, shape, 2)
    return x0, x1, y0, y1, z0, z1


@njit(cache=True, nogil=True)
def _ball(points, order, start, low, cell, shape, center, radius, flags, mode):
    """
    Visit the points within ``radius`` of ``center``.

    mode 0: count those whose flag is set; mode 1: clear their flags (and count them).
    """
    x0, x1, y0, y1, z0, z1 = _cell_box(center, radius, low, cell, shape)
    squared = radius * radius
    count = 0
    for z in range(z0, z1 + 1):
        for y in range(y0, y1 + 1):
            base = (z * shape[1] + y) * shape[0]
            for slot in range(start[base + x0], start[base + x1 + 1]):
                index = order[slot]
                if not flags[index]:
                    continue
                p = points[index]
                if (p[0] - center[0]) ** 2 + (p[1] - center[1]) ** 2 + \
                        (p[2] - center[2]) ** 2 <= squared:
                    count += 1
                    if mode == 1:
                        flags[index] = False
    return count


@njit(cache=True, nogil=True)
def nearest_distances(queries, points, order, start, low, cell, shape):
    """Return each query's distance to its nearest point, by widening searches of the grid."""
    out = np.empty(queries.shape[0])
    for q in range(queries.shape[0]):
        center = queries[q]
        radius = cell
        best = np.inf
        while True:
            x0, x1, y0, y1, z0, z1 = _cell_box(center, radius, low, cell, shape)
            for z in range(z0, z1 + 1):
                for y in range(y0, y1 + 1):
                    base = (z * shape[1] + y) * shape[0]
                    for slot in range(start[base + x0], start[base + x1 + 1]):
                        p = points[order[slot]]
                        d = (p[0] - center[0]) ** 2 + (p[1] - center[1]) ** 2 + \
                            (p[2] - center[2]) ** 2
                        best = min(best, d)
            # A point within the searched radius is the nearest: any nearer one lies in
            # the cells searched. Past the whole grid, what was found is all there is.
            if best <= radius * radius or (x0 == 0 and y0 == 0 and z0 == 0 and
                                           x1 == shape[0] - 1 and y1 == shape[1] - 1 and
                                           z1 == shape[2] - 1):
                break
            radius *= 2.0
        out[q] = math.sqrt(best)
    return out


@njit(cache=True, nogil=True)
def cover(points, order, start, low, cell, shape, candidates, radii, corner_radius):
    """
    Choose spheres that hold every point: greedy set cover, then spheres on the corners.

    Lazy greedy: a candidate's count of uncovered points only falls as others are
    chosen, so a stale count is an upper bound, and the best candidate whose fresh count
    still tops every stale one is the greedy choice. Points no candidate holds (sharp
    corners) get spheres of ``corner_radius`` centred on them.

    :return: (k, 4) spheres
    """
    uncovered = np.ones(points.shape[0], dtype=np.bool_)
    gains = np.empty(candidates.shape[0], dtype=np.int64)
    for c in range(candidates.shape[0]):
        gains[c] = _ball(points, order, start, low, cell, shape, candidates[c], radii[c],
                         uncovered, 0)
    chosen = []
    while candidates.shape[0]:
        best = int(np.argmax(gains))
        if gains[best] == 0:
            break
        fresh = _ball(points, order, start, low, cell, shape, candidates[best], radii[best],
                      uncovered, 0)
        if fresh < gains[best]:
            gains[best] = fresh
            continue
        _ball(points, order, start, low, cell, shape, candidates[best], radii[best],
              uncovered, 1)
        chosen.append(best)
        gains[best] = 0
    corners = []
    for index in range(points.shape[0]):
        if uncovered[index]:
            corners.append(index)
            _ball(points, order, start, low, cell, shape, points[index], corner_radius,
                  uncovered, 1)
    spheres = np.empty((len(chosen) + len(corners), 4))
    for row in range(len(chosen)):
        spheres[row, :3] = candidates[chosen[row]]
        spheres[row, 3] = radii[chosen[row]]
    for row in range(len(corners)):
        spheres[len(chosen) + row, :3] = points[corners[row]]
        spheres[len(chosen) + row, 3] = corner_radius
    return spheres


@njit(cache=True, nogil=True)
def shrink(spheres, points, order, start, low, cell, shape):
    """
    Shrink each sphere to the points it alone must hold, in place.

    Each point goes to the sphere that holds it deepest (relative to the radius); a
    sphere's radius becomes the distance to its farthest point (0: it holds none). Every
    point stays held, and no sphere grows.
    """
    share = np.full(points.shape[0], -np.inf)
    owner = np.full(points.shape[0], -1, dtype=np.int64)
    for s in range(spheres.shape[0]):
        center, radius = spheres[s, :3], spheres[s, 3]
        x0, x1, y0, y1, z0, z1 = _cell_box(center, radius, low, cell, shape)
        for z in range(z0, z1 + 1):
            for y in range(y0, y1 + 1):
                base = (z * shape[1] + y) * shape[0]
                for slot in range(start[base + x0], start[base + x1 + 1]):
                    index = order[slot]
                    p = points[index]
                    d = math.sqrt((p[0] - center[0]) ** 2 + (p[1] - center[1]) ** 2
                                  + (p[2] - center[2]) ** 2)
                    if d <= radius and 1.0 - d / radius > share[index]:
                        share[index] = 1.0 - d / radius
                        owner[index] = s
    reach = np.zeros(spheres.shape[0])
    for index in range(points.shape[0]):
        s = owner[index]
        p = points[index]
        d = math.sqrt((p[0] - spheres[s, 0]) ** 2 + (p[1] - spheres[s, 1]) ** 2
                      + (p[2] - spheres[s, 2]) ** 2)
        reach[s] = max(reach[s], d)
    spheres[:, 3] = reach


@njit(cache=True, nogil=True)
def enclosed(queries, samples, cell):
    """
    Tell which query points the surface encloses, and which samples face the outside.

    The samples' cells, grown by ``WALL`` cells each way, make a wall; the outside is
    every cell a walk of face-neighbours reaches from the grid's border without entering
    the wall, and then, ``WALL`` steps more, the wall's cells that hold no sample (so the
    outside comes back to the surface, and no further: a gap in the samples lets it in
    ``WALL`` cells, not through). A point is inside when its cell is neither outside
    nor a sample's (a sample's cell may reach past the surface); a sample faces the
    outside when a cell within two of its own is outside. Unlike a winding
    number, this does not care how the surface is cut into shells: a link exported as
    overlapping closed bodies, or with small holes, encloses its whole volume, and the
    faces inside it (where two bodies overlap) are told from those outside.

    :param queries: (q, 3) points
    :param samples: (s, 3) voxel samples of the surface (``voxel_samples``)
    :param cell: side of the grid's cells in [m]: the samples' step (each sample is then
        its cell's centre), or at least 1.5 steps
    :return: ((q,) True inside, (s,) True facing the outside)
    """
    border = WALL + 1
    low = np.empty(3)
    shape = np.empty(3, dtype=np.int64)
    for axis in range(3):
        low[axis] = samples[:, axis].min() - (border + 0.5) * cell
        shape[axis] = int((samples[:, axis].max() - low[axis]) / cell) + border + 2
    nx, ny, nz = shape[0], shape[1], shape[2]
    wall = np.zeros(nx * ny * nz, dtype=np.bool_)
    surface = np.zeros(wall.shape[0], dtype=np.bool_)
    keys = np.empty(samples.shape[0], dtype=np.int64)
    for index in range(samples.shape[0]):
        x = int((samples[index, 0] - low[0]) / cell)
        y = int((samples[index, 1] - low[1]) / cell)
        z = int((samples[index, 2] - low[2]) / cell)
        keys[index] = x + nx * (y + ny * z)
        surface[keys[index]] = True
        for k in range(z - WALL, z + WALL + 1):
            for j in range(y - WALL, y + WALL + 1):
                for i in range(x - WALL, x + WALL + 1):
                    wall[i + nx * (j + ny * k)] = True
    # The border layer holds no wall: a walk from cell 0 reaches all of the outside.
    outside = np.zeros(wall.shape[0], dtype=np.bool_)
    stack = np.empty(wall.shape[0], dtype=np.int64)
    outside[0] = True
    stack[0] = 0
    top = 1
    while top:
        top -= 1
        key = stack[top]
        i, j, k = key % nx, (key // nx) % ny, key // (nx * ny)
        for side in range(6):
            neighbour = _beside(i, j, k, side, nx, ny, nz)
            if neighbour >= 0 and not wall[neighbour] and not outside[neighbour]:
                outside[neighbour] = True
                stack[top] = neighbour
                top += 1
    for _ in range(WALL):
        reached = outside.copy()
        for key in range(wall.shape[0]):
            if outside[key] or surface[key]:
                continue
            i, j, k = key % nx, (key // nx) % ny, key // (nx * ny)
            for side in range(6):
                neighbour = _beside(i, j, k, side, nx, ny, nz)
                if neighbour >= 0 and outside[neighbour]:
                    reached[key] = True
                    break
        outside = reached
    inside = np.empty(queries.shape[0], dtype=np.bool_)
    for index in range(queries.shape[0]):
        key = 0
        for axis in range(2, -1, -1):
            c = min(max(int((queries[index, axis] - low[axis]) / cell), 0), shape[axis] - 1)
            key = key * shape[axis] + c
        inside[index] = not outside[key] and not surface[key]
    # The samples of a surface are a sheet of one to three cells: a sample of its inner
    # layer lies two cells from the outside.
    facing = np.zeros(samples.shape[0], dtype=np.bool_)
    for index in range(samples.shape[0]):
        key = keys[index]
        i, j, k = key % nx, (key // nx) % ny, key // (nx * ny)
        for c in range(max(k - 2, 0), min(k + 3, nz)):
            for b in range(max(j - 2, 0), min(j + 3, ny)):
                for a in range(max(i - 2, 0), min(i + 3, nx)):
                    if outside[a + nx * (b + ny * c)]:
                        facing[index] = True
    return inside, facing


@njit(cache=True, nogil=True)
def _beside(i, j, k, side, nx, ny, nz):
    """Return the key of cell (i, j, k)'s neighbour on ``side`` (0-5), -1 past the grid."""
    axis, sign = side // 2, 2 * (side % 2) - 1
    if axis == 0:
        i += sign
    elif axis == 1:
        j += sign
    else:
        k += sign
    if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
        return -1
    return i + nx * (j + ny * k)
