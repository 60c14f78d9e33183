"""
Point clouds as obstacles: downsampled, the robot filtered out, gridded for queries.

``build_cloud`` turns a camera's points into what the collision check queries: the
points within reach of the chain, one per occupied voxel of ``resolution`` (the voxel's
centre), those within the robot's own spheres (plus a padding) removed, sorted into a
uniform grid of cells. ``cloud_touches`` then answers "is any point within r of this
sphere" by visiting only the cells the sphere's box meets. Every point of the cloud
lies within half a voxel's diagonal of a kept centre, so queries grow r by that
(``header[7]``): a sphere the query calls apart is apart from every original point.

A cloud is three arrays: centres (M, 3); the first centre of each cell (C + 1,), cells
numbered x fastest; and a header of 14 numbers: the grid's low corner (3), its cell
side, its cells along x, y, z, the inflation, then the box that holds every centre, low
(3) and high (3). Calls nothing in the kernels.
"""

import math

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

HEADER_SIZE = 14


def empty_cloud():
    """Return the arrays of a cloud without points."""
    header = np.zeros(HEADER_SIZE)
    header[3] = 1.0
    return np.zeros((0, 3)), np.zeros(1, dtype=np.int64), header


@njit(cache=True, nogil=True)
def build_cloud(points, centre, reach, resolution, cell, robot_spheres, padding, occupied):
    """
    Return a cloud's query arrays from raw points (N, 3); the count of points in reach.

    ``occupied`` is the caller's, kept between builds: all zeros on entry, and left so,
    since only the voxels a build touched are cleared (zeroing the reach's cube costs
    more than a cloud of 100,000 points).

    :param points: (N, 3) points in the chain's base frame; NaN and infinite rows skipped
    :param centre: (3,) where the chain's reach is centred (its first joint)
    :param reach: radius around ``centre`` beyond which no link goes, [m]
    :param resolution: voxel side, [m]
    :param cell: side of the query grid's cells, [m], at least ``resolution``
    :param robot_spheres: (S, 4) the robot's spheres (centre, radius) where it stands
    :param padding: points within a sphere's radius plus this are the robot's own
    :param occupied: (at least voxels^3,) uint8 zeros, voxels = ceil(2 reach / resolution)
    :return: (centres, starts, header, points in reach, the points of the voxels kept
        (K, 3) sorted into the same cells, their cells' first rows)
    """
    voxels = max(1, int(math.ceil(2.0 * reach / resolution)))
    low = np.empty(3)
    for axis in range(3):
        low[axis] = centre[axis] - 0.5 * voxels * resolution
    # The occupied voxels in the order the points first meet them: no pass over all.
    firsts = np.empty(points.shape[0], dtype=np.int64)
    seen, within = 0, 0
    # The box of the occupied voxels: the robot's spheres outside it have nothing to remove.
    box_low = np.full(3, voxels, dtype=np.int64)
    box_high = np.full(3, -1, dtype=np.int64)
    reach_squared = reach * reach
    for row in range(points.shape[0]):
        voxel = _voxel(points, row, centre, reach_squared, low, resolution, voxels)
        if voxel < 0:
            continue
        i, j, k = voxel % voxels, (voxel // voxels) % voxels, voxel // (voxels * voxels)
        if not occupied[voxel]:
            occupied[voxel] = 1
            firsts[seen] = voxel
            seen += 1
            box_low[0], box_high[0] = min(box_low[0], i), max(box_high[0], i)
            box_low[1], box_high[1] = min(box_low[1], j), max(box_high[1], j)
            box_low[2], box_high[2] = min(box_low[2], k), max(box_high[2], k)
        within += 1
    # The robot's own points: voxels whose centre lies within a sphere plus the padding.
    for sphere in range(robot_spheres.shape[0]):
        radius = robot_spheres[sphere, 3] + padding
        first, last = np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64)
        for axis in range(3):
            first[axis] = max(box_low[axis], int(math.floor(
                (robot_spheres[sphere, axis] - radius - low[axis]) / resolution)))
            last[axis] = min(box_high[axis], int(math.floor(
                (robot_spheres[sphere, axis] + radius - low[axis]) / resolution)))
        for k in range(first[2], last[2] + 1):
            dz = low[2] + (k + 0.5) * resolution - robot_spheres[sphere, 2]
            for j in range(first[1], last[1] + 1):
                dy = low[1] + (j + 0.5) * resolution - robot_spheres[sphere, 1]
                for i in range(first[0], last[0] + 1):
                    dx = low[0] + (i + 0.5) * resolution - robot_spheres[sphere, 0]
                    if dx * dx + dy * dy + dz * dz <= radius * radius:
                        occupied[(k * voxels + j) * voxels + i] = 0
    # The points themselves in the voxels kept, for the exact check of a link (``points``).
    exact_rows = np.empty(within, dtype=np.int64)
    exact_count = 0
    for row in range(points.shape[0]):
        voxel = _voxel(points, row, centre, reach_squared, low, resolution, voxels)
        if voxel >= 0 and occupied[voxel]:
            exact_rows[exact_count] = row
            exact_count += 1
    count = 0
    for index in range(seen):
        count += occupied[firsts[index]]
    centres = np.empty((count, 3))
    filled = 0
    for index in range(seen):
        voxel = firsts[index]
        if occupied[voxel]:
            i, j, k = voxel % voxels, (voxel // voxels) % voxels, voxel // (voxels * voxels)
            centres[filled, 0] = low[0] + (i + 0.5) * resolution
            centres[filled, 1] = low[1] + (j + 0.5) * resolution
            centres[filled, 2] = low[2] + (k + 0.5) * resolution
            filled += 1
        occupied[voxel] = 0
    cells = max(1, int(math.ceil(voxels * resolution / cell)))
    header = np.zeros(HEADER_SIZE)
    header[:3] = low
    header[3] = cell
    header[4] = header[5] = header[6] = cells
    header[7] = 0.5 * math.sqrt(3.0) * resolution
    header[8:11] = np.inf
    header[11:14] = -np.inf
    for row in range(count):
        for axis in range(3):
            header[8 + axis] = min(header[8 + axis], centres[row, axis])
            header[11 + axis] = max(header[11 + axis], centres[row, axis])
    exact = np.empty((exact_count, 3))
    for row in range(exact_count):
        exact[row] = points[exact_rows[row]]
    ordered, starts = _into_cells(centres, low, cell, cells)
    exact_ordered, exact_starts = _into_cells(exact, low, cell, cells)
    return ordered, starts, header, within, exact_ordered, exact_starts


@njit(cache=True, nogil=True, inline='always')
def _voxel(points, row, centre, reach_squared, low, resolution, voxels):
    """Return the voxel of ``points[row]``, or -1 for a point not finite or out of reach."""
    x, y, z = points[row, 0], points[row, 1], points[row, 2]
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return -1
    dx, dy, dz = x - centre[0], y - centre[1], z - centre[2]
    if dx * dx + dy * dy + dz * dz > reach_squared:
        return -1
    i = min(int((x - low[0]) / resolution), voxels - 1)
    j = min(int((y - low[1]) / resolution), voxels - 1)
    k = min(int((z - low[2]) / resolution), voxels - 1)
    return (k * voxels + j) * voxels + i


@njit(cache=True, nogil=True)
def _into_cells(rows, low, cell, cells):
    """Return ``rows`` sorted into the grid's cells (x fastest), and each cell's first row."""
    counts = np.zeros(cells * cells * cells + 1, dtype=np.int64)
    slots = np.empty(len(rows), dtype=np.int64)
    for row in range(len(rows)):
        index = 0
        for axis in (2, 1, 0):
            index = index * cells + max(0, min(int((rows[row, axis] - low[axis]) / cell),
                                               cells - 1))
        slots[row] = index
        counts[index + 1] += 1
    for index in range(1, len(counts)):
        counts[index] += counts[index - 1]
    starts = counts.copy()
    ordered = np.empty((len(rows), 3))
    for row in range(len(rows)):
        ordered[counts[slots[row]]] = rows[row]
        counts[slots[row]] += 1
    return ordered, starts


@njit(cache=True, nogil=True, inline='always')
def near_cloud_box(header, points, row, radius):
    """Tell whether a sphere at ``points[row]`` meets the centres' box, grown by the inflation."""
    reach = radius + header[7]
    gap = 0.0
    for axis in range(3):
        below = header[8 + axis] - points[row, axis]
        above = points[row, axis] - header[11 + axis]
        outside = max(below, above, 0.0)
        gap += outside * outside
    return gap < reach * reach


@njit(cache=True, nogil=True, inline='always')
def _cells_met(header, x, y, z, reach):
    """
    Return the cells a sphere's box meets, clipped to the grid, as six scalars.

    (first x, last x, first y, last y, first z, last z); a range is empty where first >
    last. Scalars, so that a query allocates nothing.
    """
    cell, cells = header[3], int(header[4])
    return (max(0, int(math.floor((x - reach - header[0]) / cell))),
            min(cells - 1, int(math.floor((x + reach - header[0]) / cell))),
            max(0, int(math.floor((y - reach - header[1]) / cell))),
            min(cells - 1, int(math.floor((y + reach - header[1]) / cell))),
            max(0, int(math.floor((z - reach - header[2]) / cell))),
            min(cells - 1, int(math.floor((z + reach - header[2]) / cell))))


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def cloud_touches(centres, starts, header, points, row, radius):
    """Tell whether any point of the cloud lies within ``radius`` of ``points[row]``."""
    reach = radius + header[7]
    cells = int(header[4])
    x, y, z = points[row, 0], points[row, 1], points[row, 2]
    first_x, last_x, first_y, last_y, first_z, last_z = _cells_met(header, x, y, z, reach)
    if first_x > last_x or first_y > last_y or first_z > last_z:
        return False
    squared = reach * reach
    for k in range(first_z, last_z + 1):
        for j in range(first_y, last_y + 1):
            row_start = (k * cells + j) * cells
            for index in range(starts[row_start + first_x], starts[row_start + last_x + 1]):
                dx = centres[index, 0] - x
                dy = centres[index, 1] - y
                dz = centres[index, 2] - z
                if dx * dx + dy * dy + dz * dz < squared:
                    return True
    return False


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def cloud_points_within(centres, starts, header, spheres, inflation, out):
    """
    Write the points within any sphere grown by ``inflation`` into ``out``; return how many.

    The points a link's spheres caught, for the exact check of the link itself
    (``points``); each point is written once, by the first sphere that holds it.

    :param centres: (M, 3) points sorted into the grid's cells, ``starts`` their cells'
        first rows: a cloud's centres, or the points of its voxels
    :param spheres: (k, 4) centre and radius [m]
    :param out: (at least M, 3)
    """
    cells = int(header[4])
    found = 0
    for sphere in range(spheres.shape[0]):
        first_x, last_x, first_y, last_y, first_z, last_z = _cells_met(
            header, spheres[sphere, 0], spheres[sphere, 1], spheres[sphere, 2],
            spheres[sphere, 3] + inflation)
        if first_x > last_x:
            continue
        for k in range(first_z, last_z + 1):
            for j in range(first_y, last_y + 1):
                row_start = (k * cells + j) * cells
                for index in range(starts[row_start + first_x], starts[row_start + last_x + 1]):
                    if _within_sphere(centres, index, spheres, sphere, inflation) and \
                            not _within_earlier(centres, index, spheres, sphere, inflation):
                        out[found, 0] = centres[index, 0]
                        out[found, 1] = centres[index, 1]
                        out[found, 2] = centres[index, 2]
                        found += 1
    return found


@njit(cache=True, nogil=True, inline='always')
def _within_sphere(centres, index, spheres, sphere, inflation):
    dx = centres[index, 0] - spheres[sphere, 0]
    dy = centres[index, 1] - spheres[sphere, 1]
    dz = centres[index, 2] - spheres[sphere, 2]
    reach = spheres[sphere, 3] + inflation
    return dx * dx + dy * dy + dz * dz < reach * reach


@njit(cache=True, nogil=True, inline='always')
def _within_earlier(centres, index, spheres, sphere, inflation):
    for earlier in range(sphere):
        if _within_sphere(centres, index, spheres, earlier, inflation):
            return True
    return False


@njit(cache=True, nogil=True)
def gather_points(x, y, z, limit, out):
    """
    Write the points of (H, W) coordinate views into ``out`` (H W, 3), float64.

    The views are strided windows on a message's bytes (float32 or float64), so the one
    copy of a cloud happens here, without the interpreter's lock.

    :return: the points with a finite coordinate beyond ``limit`` (NaN and inf are left
        for the build to skip)
    """
    far, row = 0, 0
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            a, b, c = float(x[i, j]), float(y[i, j]), float(z[i, j])
            out[row, 0], out[row, 1], out[row, 2] = a, b, c
            if (math.isfinite(a) and abs(a) > limit) or (math.isfinite(b) and abs(b) > limit) \
                    or (math.isfinite(c) and abs(c) > limit):
                far += 1
            row += 1
    return far
