"""
A cloud's points against one link's real geometry: triangle meshes and primitives.

Where a link's spheres touch cloud points, the spheres' excess would refuse answers that
pass a shelf board by a centimetre. These decide instead, on the few points the spheres
caught, in the shape's own frame: a point is in contact when it lies within
``clearance`` of the surface (a mesh's nearest triangle, a box's, a cylinder's or a
sphere's surface) or inside the shape (a mesh's generalized winding number: the solid
angle its triangles subtend, over 4 pi, is 1 inside a closed mesh and 0 outside, and
near 1/2 on a mesh with holes, so a scanned mesh with a gap still has an inside).
Calls nothing in the kernels.
"""

import math

from ik_node.core import kernel_cache
from numba import njit

kernel_cache.register()

#: The winding number above which a point is inside a mesh.
INSIDE_WINDING = 0.5


@njit(cache=True, nogil=True, inline='always')
def _triangle_distance_squared(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Return the squared distance from a point to a triangle (Ericson's region test)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            t = d1 / (d1 - d3)
            qx, qy, qz = ax + t * abx, ay + t * aby, az + t * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            t = d2 / (d2 - d6)
            qx, qy, qz = ax + t * acx, ay + t * acy, az + t * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + t * (cx - bx), by + t * (cy - by), bz + t * (cz - bz)
        else:
            total = va + vb + vc
            if total <= 0.0:  # a degenerate triangle: its first corner stands for it
                qx, qy, qz = ax, ay, az
            else:
                v, w = vb / total, vc / total
                qx, qy, qz = ax + v * abx + w * acx, ay + v * aby + w * acy, \
                    az + v * abz + w * acz
    dx, dy, dz = px - qx, py - qy, pz - qz
    return dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True, inline='always')
def _solid_angle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Return the signed solid angle a triangle subtends at a point (Van Oosterom-Strackee)."""
    ax, ay, az = ax - px, ay - py, az - pz
    bx, by, bz = bx - px, by - py, bz - pz
    cx, cy, cz = cx - px, cy - py, cz - pz
    la = math.sqrt(ax * ax + ay * ay + az * az)
    lb = math.sqrt(bx * bx + by * by + bz * bz)
    lc = math.sqrt(cx * cx + cy * cy + cz * cz)
    triple = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    below = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + \
        (ax * cx + ay * cy + az * cz) * lb + (bx * cx + by * cy + bz * cz) * la
    return 2.0 * math.atan2(triple, below)


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def points_touch_mesh(vertices, faces, points, count, clearance):
    """
    Tell whether any of the first ``count`` points is within ``clearance`` of a mesh or in it.

    :param vertices: (V, 3) the mesh's vertices, in the points' frame [m]
    :param faces: (F, 3) vertex indices of each triangle
    :param points: (at least count, 3) points [m]
    :param clearance: the distance that counts as contact [m]
    """
    squared = clearance * clearance
    for row in range(count):
        px, py, pz = points[row, 0], points[row, 1], points[row, 2]
        angle = 0.0
        for face in range(faces.shape[0]):
            a, b, c = faces[face, 0], faces[face, 1], faces[face, 2]
            ax, ay, az = vertices[a, 0], vertices[a, 1], vertices[a, 2]
            bx, by, bz = vertices[b, 0], vertices[b, 1], vertices[b, 2]
            cx, cy, cz = vertices[c, 0], vertices[c, 1], vertices[c, 2]
            if _triangle_distance_squared(px, py, pz, ax, ay, az, bx, by, bz, cx, cy,
                                          cz) < squared:
                return True
            angle += _solid_angle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
        if abs(angle) > INSIDE_WINDING * 4.0 * math.pi:
            return True
    return False


@njit(cache=True, nogil=True, **kernel_cache.UNCOUNTED)
def points_touch_primitive(kind, size, points, count, clearance):
    """
    Tell whether any of the first ``count`` points is within ``clearance`` of a primitive or in it.

    The primitive is centred at the points' origin, a cylinder along z, as in a URDF.

    :param kind: 0 box, 1 cylinder, 2 sphere
    :param size: box (x, y, z) sides; cylinder (radius, length); sphere (radius,) [m]
    :param points: (at least count, 3) points [m]
    :param clearance: the distance that counts as contact [m]
    """
    for row in range(count):
        x, y, z = abs(points[row, 0]), abs(points[row, 1]), abs(points[row, 2])
        if kind == 0:
            gx = max(x - 0.5 * size[0], 0.0)
            gy = max(y - 0.5 * size[1], 0.0)
            gz = max(z - 0.5 * size[2], 0.0)
            gap = math.sqrt(gx * gx + gy * gy + gz * gz)
        elif kind == 1:
            radial = max(math.sqrt(x * x + y * y) - size[0], 0.0)
            axial = max(z - 0.5 * size[1], 0.0)
            gap = math.sqrt(radial * radial + axial * axial)
        else:
            gap = max(math.sqrt(x * x + y * y + z * z) - size[0], 0.0)
        if gap <= 0.0 or gap < clearance:
            return True
    return False
