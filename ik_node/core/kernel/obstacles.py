"""
The world's primitives, one at a time: a point's gap to one, a link's outline and a box.

Boxes, spheres and cylinders as ``packing.world_views`` unpacks them: kinds (0 box,
1 sphere, 2 cylinder), frames (O, 3, 4) of rotation and centre, half sizes (O, 3),
bounding radii (O,). ``collision`` asks these questions for its spheres; where they
touch a box, ``beside_box`` and ``inside_box`` answer with the link's real geometry (its
outline, ``exact.outline_arrays``): clear of the box, or surely in it.
Calls nothing in ik_node but ``kernel_cache``.
"""

import math

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()


@njit(cache=True, nogil=True, inline='always')
def obstacle_gap_squared(world, index, points, row):
    """Return the squared distance from ``points[row]`` to obstacle ``index`` (0 inside it)."""
    kind, frames, half = world[0][index], world[1], world[2]
    dx = points[row, 0] - frames[index, 0, 3]
    dy = points[row, 1] - frames[index, 1, 3]
    dz = points[row, 2] - frames[index, 2, 3]
    if kind == 1:
        return max(math.sqrt(dx * dx + dy * dy + dz * dz) - half[index, 0], 0.0) ** 2
    # The point in the obstacle's frame: R^T (p - c).
    x = frames[index, 0, 0] * dx + frames[index, 1, 0] * dy + frames[index, 2, 0] * dz
    y = frames[index, 0, 1] * dx + frames[index, 1, 1] * dy + frames[index, 2, 1] * dz
    z = frames[index, 0, 2] * dx + frames[index, 1, 2] * dy + frames[index, 2, 2] * dz
    if kind == 0:
        gx = max(abs(x) - half[index, 0], 0.0)
        gy = max(abs(y) - half[index, 1], 0.0)
        gz = max(abs(z) - half[index, 2], 0.0)
        return gx * gx + gy * gy + gz * gz
    radial = max(math.sqrt(x * x + y * y) - half[index, 0], 0.0)
    axial = max(abs(z) - half[index, 1], 0.0)
    return radial * radial + axial * axial


@njit(cache=True, nogil=True, inline='always')
def link_meets_obstacle(world, index, placed_bounds, link, radius):
    """Tell whether link ``link``'s bounding sphere meets obstacle ``index``."""
    frames, bounding = world[1], world[3]
    dx = placed_bounds[link, 0] - frames[index, 0, 3]
    dy = placed_bounds[link, 1] - frames[index, 1, 3]
    dz = placed_bounds[link, 2] - frames[index, 2, 3]
    reach = radius + bounding[index]
    return dx * dx + dy * dy + dz * dz < reach * reach and \
        obstacle_gap_squared(world, index, placed_bounds, link) < radius * radius


@njit(cache=True, nogil=True, inline='always')
def _to_box(box, index, frames, carrier, row, col):
    """Return entry (row, col) of R^T [F | t - c]: the carrying frame to the box's."""
    value = box[index, 0, row] * frames[carrier, 0, col] + \
        box[index, 1, row] * frames[carrier, 1, col] + box[index, 2, row] * frames[carrier, 2, col]
    if col == 3:
        value -= box[index, 0, row] * box[index, 0, 3] + box[index, 1, row] * box[index, 1, 3] + \
            box[index, 2, row] * box[index, 2, 3]
    return value


@njit(cache=True, nogil=True, inline='always')
def _box_transform(box, index, frames, carrier):
    """Return R^T [F | t - c] row by row (12 entries): a carrying frame to a box's."""
    return (_to_box(box, index, frames, carrier, 0, 0), _to_box(box, index, frames, carrier, 0, 1),
            _to_box(box, index, frames, carrier, 0, 2), _to_box(box, index, frames, carrier, 0, 3),
            _to_box(box, index, frames, carrier, 1, 0), _to_box(box, index, frames, carrier, 1, 1),
            _to_box(box, index, frames, carrier, 1, 2), _to_box(box, index, frames, carrier, 1, 3),
            _to_box(box, index, frames, carrier, 2, 0), _to_box(box, index, frames, carrier, 2, 1),
            _to_box(box, index, frames, carrier, 2, 2), _to_box(box, index, frames, carrier, 2, 3))


@njit(cache=True, nogil=True, inline='always')
def _along(m, axis, points, row):
    """Return coordinate ``axis`` in the box's frame of ``points[row]`` (m: 12 entries)."""
    base = 4 * axis
    return m[base] * points[row, 0] + m[base + 1] * points[row, 1] + \
        m[base + 2] * points[row, 2] + m[base + 3]


@njit(cache=True, nogil=True, inline='always')
def _outline_clusters(collision, world, link, index):
    """
    Return the first and last cluster of a link's outline to test against obstacle ``index``.

    None (first == last) for a link without an outline, one the chain does not move, or an
    obstacle that is not a box.
    """
    first, last = collision[11][link], collision[11][link + 1]
    if collision[3][link] < 0 or world[0][index] != 0:
        return first, first
    return first, last


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def beside_box(collision, world, frames, link, index):
    """
    Tell whether a link's real geometry lies wholly beyond a face of box ``index``.

    Exact, not a bound: the link's outline holds its geometry in its convex hull, so when
    every outline point lies beyond the plane of one face (by the model's padding), all
    of the link does, and the link is clear of the box however far its spheres reach past
    its surface. A cluster whose bounding sphere lies beyond a face stands for its points;
    the others' points are tested one by one, and the test ends once no face is left.
    A link without an outline (spheres from a file, a cylinder or a sphere) never is.
    """
    outline, clusters, cluster_points = collision[9], collision[10], collision[12]
    first, last = _outline_clusters(collision, world, link, index)
    if first == last:
        return False
    half, m = world[2], _box_transform(world[1], index, frames, collision[3][link])
    padding = outline[cluster_points[first], 3]
    # The faces still beside, one bit each: +x, -x, +y, -y, +z, -z (beyond +x: x > half
    # x + padding).
    left = 63
    for cluster in range(first, last):
        for face in range(6):
            if not left & (1 << face):
                continue
            axis, sign = face // 2, 1.0 - 2.0 * (face % 2)
            reach = half[index, axis] + padding
            if sign * _along(m, axis, clusters, cluster) - clusters[cluster, 3] > reach:
                continue
            for row in range(cluster_points[cluster], cluster_points[cluster + 1]):
                if sign * _along(m, axis, outline, row) <= reach:
                    left &= ~(1 << face)
                    break
        if not left:
            return False
    return True


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def inside_box(collision, world, frames, link, index):
    """
    Tell whether a point of a link's outline lies inside box ``index``: a sure collision.

    The outline's points are the link's real vertices and corners, so one inside the box
    is a point of the link inside it, which the exact check too would call a collision
    (python-fcl meets the triangle or primitive there with the box's solid). A cluster
    whose bounding sphere misses the box is passed whole.
    """
    outline, clusters, cluster_points = collision[9], collision[10], collision[12]
    first, last = _outline_clusters(collision, world, link, index)
    if first == last:
        return False
    half, m = world[2], _box_transform(world[1], index, frames, collision[3][link])
    for cluster in range(first, last):
        reach, gap = clusters[cluster, 3], 0.0
        for axis in range(3):
            gap += max(abs(_along(m, axis, clusters, cluster)) - half[index, axis], 0.0) ** 2
        if gap >= reach * reach:
            continue
        for row in range(cluster_points[cluster], cluster_points[cluster + 1]):
            if abs(_along(m, 0, outline, row)) < half[index, 0] and \
                    abs(_along(m, 1, outline, row)) < half[index, 1] and \
                    abs(_along(m, 2, outline, row)) < half[index, 2]:
                return True
    return False
