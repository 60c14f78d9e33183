"""
Two links' real geometry against each other by their convex hulls: GJK.

A link's outline (``exact.outline_arrays``) is points whose convex hull holds its real
geometry. Where two links' spheres touch, their hulls decide what they can: hulls apart
put the links apart, however far the spheres reach past the surfaces; hulls that meet
are a collision of the links themselves when both links are convex (one box, or one
closed convex mesh: ``exact.ExactGeometry.convex``). Whatever else stays the exact
check's.

GJK (Gilbert, Johnson and Keerthi, 1988), in its boolean form: the origin is sought in
the Minkowski difference of the two hulls, each grown by the model's padding, from the
supporting points of the two outlines in a direction. ``APART`` is certified by a plane:
the difference's supporting point s in direction d has d . s < 0, so every point of it
lies beyond that plane from the origin, however the simplex's arithmetic rounds. ``MEET``
is a simplex of the difference's points that holds the origin (a collision only to
within rounding, where the two hulls touch). Out of iterations: ``UNDECIDED``. Calls
nothing in ik_node but ``kernel_cache``.
"""

import math

from ik_node.core import kernel_cache
from numba import njit
import numpy as np

kernel_cache.register()

APART, MEET, UNDECIDED = 0, 1, 2
#: Iterations before GJK gives up (UNDECIDED): it takes 5 to 15 on two links' outlines.
GJK_ITERATIONS = 64
#: Most points of an outline GJK runs on: a supporting point is a pass over its clusters
#: and the points of those that may hold it; past this the exact check decides.
HULL_POINTS = 4096
#: Added to the gap that counts as contact [m]: "apart" is never said of two hulls that
#: only rounding puts apart.
GAP_SLACK = 1e-9


#: The floats of GJK's working array (``hull_scratch``).
HULL_SCRATCH = 12


@njit(cache=True, nogil=True)
def hull_scratch():
    """Return GJK's working array: the simplex, up to four points of the difference."""
    return np.empty((HULL_SCRATCH // 3, 3))


@njit(cache=True, nogil=True, inline='always')
def _support(collision, frames, link, dx, dy, dz):
    """
    Return the point of a link's outline farthest along (dx, dy, dz), in the base frame.

    A cluster whose bounding sphere reaches no farther than the best point yet is
    passed whole.
    """
    outline, clusters, cluster_start, cluster_points = collision[9], collision[10], \
        collision[11], collision[12]
    carrier = collision[3][link]
    # The direction in the carrying frame: R^T d.
    if carrier < 0:
        lx, ly, lz = dx, dy, dz
    else:
        lx = frames[carrier, 0, 0] * dx + frames[carrier, 1, 0] * dy + frames[carrier, 2, 0] * dz
        ly = frames[carrier, 0, 1] * dx + frames[carrier, 1, 1] * dy + frames[carrier, 2, 1] * dz
        lz = frames[carrier, 0, 2] * dx + frames[carrier, 1, 2] * dy + frames[carrier, 2, 2] * dz
    length = math.sqrt(lx * lx + ly * ly + lz * lz)
    best, pick = -np.inf, cluster_points[cluster_start[link]]
    for cluster in range(cluster_start[link], cluster_start[link + 1]):
        reach = clusters[cluster, 0] * lx + clusters[cluster, 1] * ly + \
            clusters[cluster, 2] * lz + clusters[cluster, 3] * length
        if reach <= best:
            continue
        for row in range(cluster_points[cluster], cluster_points[cluster + 1]):
            along = outline[row, 0] * lx + outline[row, 1] * ly + outline[row, 2] * lz
            if along > best:
                best, pick = along, row
    return _in_base(frames, carrier, outline[pick, 0], outline[pick, 1], outline[pick, 2])


@njit(cache=True, nogil=True, inline='always')
def _placed_centre(collision, frames, link):
    """Return the centre of a link's bounding sphere in the base frame."""
    bounds = collision[4]
    return _in_base(frames, collision[3][link], bounds[link, 0], bounds[link, 1],
                    bounds[link, 2])


@njit(cache=True, nogil=True, inline='always')
def _in_base(frames, carrier, x, y, z):
    """Return a point of a carrying frame (-1: the base) in the base frame."""
    if carrier < 0:
        return x, y, z
    return (frames[carrier, 0, 0] * x + frames[carrier, 0, 1] * y + frames[carrier, 0, 2] * z
            + frames[carrier, 0, 3],
            frames[carrier, 1, 0] * x + frames[carrier, 1, 1] * y + frames[carrier, 1, 2] * z
            + frames[carrier, 1, 3],
            frames[carrier, 2, 0] * x + frames[carrier, 2, 1] * y + frames[carrier, 2, 2] * z
            + frames[carrier, 2, 3])


@njit(cache=True, nogil=True, inline='always')
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, nogil=True, inline='always')
def _towards_origin_from_edge(ax, ay, az, bx, by, bz):
    """Return the direction from edge a-b to the origin, square to the edge: (ab x ao) x ab."""
    ex, ey, ez = bx - ax, by - ay, bz - az
    cx, cy, cz = _cross(ex, ey, ez, -ax, -ay, -az)
    return _cross(cx, cy, cz, ex, ey, ez)


@njit(cache=True, nogil=True, inline='always')
def _going_on(dx, dy, dz):
    """Return -1 (go on) for a direction, MEET for none: the origin on the simplex."""
    return -1 if dx != 0.0 or dy != 0.0 or dz != 0.0 else MEET


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def _reduce(simplex, count):
    """
    Keep the simplex's feature nearest the origin; return (count, direction, verdict).

    ``simplex[count - 1]`` is the point just added. The direction points from the kept
    feature to the origin; the verdict is MEET where a tetrahedron holds the origin or
    the origin lies on the simplex (no direction to go on in: two hulls touching),
    UNDECIDED for a flat tetrahedron or a triangle on a line, else -1: go on.
    """
    while True:
        ax, ay, az = simplex[count - 1, 0], simplex[count - 1, 1], simplex[count - 1, 2]
        if count == 1:
            return 1, -ax, -ay, -az, _going_on(-ax, -ay, -az)
        bx, by, bz = simplex[count - 2, 0], simplex[count - 2, 1], simplex[count - 2, 2]
        if count == 2:
            if (bx - ax) * -ax + (by - ay) * -ay + (bz - az) * -az > 0.0:
                dx, dy, dz = _towards_origin_from_edge(ax, ay, az, bx, by, bz)
                return 2, dx, dy, dz, _going_on(dx, dy, dz)
            simplex[0, 0], simplex[0, 1], simplex[0, 2] = ax, ay, az
            count = 1
            continue
        cx, cy, cz = simplex[count - 3, 0], simplex[count - 3, 1], simplex[count - 3, 2]
        if count == 4:
            # Each face with the new point a, its normal away from the vertex opposite.
            wx, wy, wz = simplex[0, 0], simplex[0, 1], simplex[0, 2]
            nx, ny, nz = _cross(bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az)
            if nx * (wx - ax) + ny * (wy - ay) + nz * (wz - az) == 0.0:
                return 4, 0.0, 0.0, 0.0, UNDECIDED  # flat
            outside = -1
            for face in range(3):
                if face == 0:  # a b c, opposite w
                    px, py, pz, qx, qy, qz, ox, oy, oz = bx, by, bz, cx, cy, cz, wx, wy, wz
                elif face == 1:  # a c w, opposite b
                    px, py, pz, qx, qy, qz, ox, oy, oz = cx, cy, cz, wx, wy, wz, bx, by, bz
                else:  # a w b, opposite c
                    px, py, pz, qx, qy, qz, ox, oy, oz = wx, wy, wz, bx, by, bz, cx, cy, cz
                nx, ny, nz = _cross(px - ax, py - ay, pz - az, qx - ax, qy - ay, qz - az)
                if nx * (ox - ax) + ny * (oy - ay) + nz * (oz - az) > 0.0:
                    nx, ny, nz = -nx, -ny, -nz
                if nx * -ax + ny * -ay + nz * -az > 0.0:
                    outside = face
                    break
            if outside < 0:
                return 4, 0.0, 0.0, 0.0, MEET
            # Down to the face the origin lies beyond: (p, q, a), a last.
            simplex[0, 0], simplex[0, 1], simplex[0, 2] = px, py, pz
            simplex[1, 0], simplex[1, 1], simplex[1, 2] = qx, qy, qz
            simplex[2, 0], simplex[2, 1], simplex[2, 2] = ax, ay, az
            count = 3
            continue
        # A triangle c b a, a newest.
        abx, aby, abz = bx - ax, by - ay, bz - az
        acx, acy, acz = cx - ax, cy - ay, cz - az
        nx, ny, nz = _cross(abx, aby, abz, acx, acy, acz)
        if nx == 0.0 and ny == 0.0 and nz == 0.0:
            return 3, 0.0, 0.0, 0.0, UNDECIDED  # three points on a line
        ex, ey, ez = _cross(nx, ny, nz, acx, acy, acz)  # in the plane, out of edge a-c
        if ex * -ax + ey * -ay + ez * -az > 0.0:
            if acx * -ax + acy * -ay + acz * -az > 0.0:
                simplex[0, 0], simplex[0, 1], simplex[0, 2] = cx, cy, cz
                simplex[1, 0], simplex[1, 1], simplex[1, 2] = ax, ay, az
                count = 2
                dx, dy, dz = _towards_origin_from_edge(ax, ay, az, cx, cy, cz)
                return 2, dx, dy, dz, _going_on(dx, dy, dz)
            simplex[0, 0], simplex[0, 1], simplex[0, 2] = bx, by, bz
            simplex[1, 0], simplex[1, 1], simplex[1, 2] = ax, ay, az
            count = 2
            continue
        fx, fy, fz = _cross(abx, aby, abz, nx, ny, nz)  # in the plane, out of edge a-b
        if fx * -ax + fy * -ay + fz * -az > 0.0:
            simplex[0, 0], simplex[0, 1], simplex[0, 2] = bx, by, bz
            simplex[1, 0], simplex[1, 1], simplex[1, 2] = ax, ay, az
            count = 2
            continue
        above = nx * -ax + ny * -ay + nz * -az
        if above < 0.0:
            nx, ny, nz = -nx, -ny, -nz
        # Keep (c, b, a) in place: the tetrahedron's test orients its faces itself. In
        # the triangle's plane, the origin is on it (two boxes' faces flush).
        return 3, nx, ny, nz, -1 if above != 0.0 else MEET


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def hulls_meet(collision, frames, a, b, simplex):
    """
    Tell how the hulls of links a and b lie, each grown by the padding: APART, MEET, UNDECIDED.

    UNDECIDED too for a link without an outline, or one of more than HULL_POINTS points.

    :param simplex: ``hull_scratch()``
    """
    cluster_start, cluster_points, outline = collision[11], collision[12], collision[9]
    for link in (a, b):
        first, last = cluster_start[link], cluster_start[link + 1]
        if first == last or cluster_points[last] - cluster_points[first] > HULL_POINTS:
            return UNDECIDED
    # Each hull grown by the padding: the difference by twice it, and the slack.
    margin = 2.0 * outline[cluster_points[cluster_start[a]], 3] + GAP_SLACK
    # First look from a's bounding centre towards b's: two links apart along that line
    # (most whose spheres touch only by their excess) are certified at the first point.
    ax, ay, az = _placed_centre(collision, frames, a)
    bx, by, bz = _placed_centre(collision, frames, b)
    dx, dy, dz = bx - ax, by - ay, bz - az
    if dx == 0.0 and dy == 0.0 and dz == 0.0:
        dx = 1.0
    count = 0
    for _ in range(GJK_ITERATIONS):
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        px, py, pz = _support(collision, frames, a, dx, dy, dz)
        qx, qy, qz = _support(collision, frames, b, -dx, -dy, -dz)
        sx = px - qx + margin * dx / length
        sy = py - qy + margin * dy / length
        sz = pz - qz + margin * dz / length
        if sx * dx + sy * dy + sz * dz < 0.0:
            return APART
        simplex[count, 0], simplex[count, 1], simplex[count, 2] = sx, sy, sz
        count, dx, dy, dz, verdict = _reduce(simplex, count + 1)
        if verdict >= 0:
            return verdict
    return UNDECIDED
