"""
The robot's real collision geometry, checked exactly: meshes and primitives with FCL.

The spheres of ``collision.py`` cover each link's geometry with some excess, which is
what makes them fast and safe (spheres apart: geometry apart), and also what makes two
links touch that never do. Wherever the spheres say "touch", this module decides: the
link pairs of a robot without an SRDF (``pairs.py``), and the answers the spheres
refused (``solver.py``). Each link holds its ``<collision>`` elements as FCL objects:
meshes as bounding-volume trees of their triangles, boxes, cylinders and spheres as
themselves; obstacles are FCL primitives too. Each link's outline (its vertices and
corners, ``outline``) goes to the kernel, which settles a link against a box with it
(beside a face: clear; a point inside: a collision) before anything comes here.

python-fcl (the library trimesh's ``CollisionManager`` drives) is imported when a model
is built; without it, ``available()`` says so and the spheres alone decide, as before.
"""

import threading

from ik_node.core import kernel
import numpy as np

__all__ = ['available', 'CONVEX_TRIANGLES', 'convex_flags', 'ExactGeometry', 'outline_arrays',
           'OUTLINE_CLUSTER', 'Shape']

#: The kernel's codes of the primitives (``kernel.points_touch_primitive``).
_PRIMITIVE_CODES = {'box': 0, 'cylinder': 1, 'sphere': 2}
#: Obstacles whose FCL objects one geometry keeps; past it the store starts afresh (a
#: scene streamed as markers brings new obstacles for ever).
KEPT_OBSTACLES = 1024
#: Most points of a link's outline under one bounding sphere (``ExactGeometry.outline``).
OUTLINE_CLUSTER = 16
#: Most triangles of a mesh tested for convexity (``Shape.is_convex``): the test weighs
#: every vertex against every triangle's plane.
CONVEX_TRIANGLES = 5000
#: How far past a triangle's plane a vertex of a convex mesh may lie, as a share of the
#: mesh's size: an STL's float32 corners put a flat face's vertices that far off it.
CONVEX_SLACK = 1e-6


def available():
    """Tell whether python-fcl can be imported."""
    try:
        import fcl  # noqa: F401
    except ImportError:
        return False
    return True


class Shape:
    """
    One ``<collision>`` element: a mesh or a primitive, placed in its link's frame.

    :param kind: ``mesh``, ``box``, ``cylinder`` or ``sphere``
    :param data: (vertices, faces) of a mesh; box sizes (3,); cylinder (radius, length);
        sphere (radius,)
    :param origin: (4, 4) pose in the link's frame
    :param same_as: a ``Shape`` of the same kind and data (one mesh file that several
        links use), whose FCL object this one shares
    """

    def __init__(self, kind, data, origin, same_as=None):
        """Keep the geometry; FCL's object is built on first use."""
        self.kind, self.data, self.origin = kind, data, np.asarray(origin, dtype=float)
        # [lock, FCL object, merged mesh, convex, bounds]: one per geometry, shared by the
        # shapes
        # that place it.
        self._built = same_as._built if same_as is not None else \
            [threading.Lock(), None, None, None, None]

    def __getstate__(self):
        """Pickle the geometry's description (FCL objects and locks do not pickle)."""
        return {'kind': self.kind, 'data': self.data, 'origin': self.origin}

    def __setstate__(self, state):
        """Rebuild from the description."""
        self.__init__(state['kind'], state['data'], state['origin'])

    def digest_bytes(self):
        """Return bytes that identify the geometry (for cache keys)."""
        parts = [self.kind.encode(), self.origin.tobytes()]
        if self.kind == 'mesh':
            parts += [np.ascontiguousarray(array).tobytes() for array in self.data]
        else:
            parts.append(np.asarray(self.data, dtype=float).tobytes())
        return b'|'.join(parts)

    def outline_points(self):
        """
        Return points of the shape that hold it in their convex hull (n, 3), or None.

        A mesh's vertices (those its triangles use), a box's corners, in the link's frame:
        every point lies on the geometry and the geometry in their hull. A cylinder or a
        sphere has no such finite set: None.
        """
        if self.kind == 'mesh':
            vertices, faces = self.merged()
            used = np.zeros(len(vertices), dtype=bool)
            used[np.asarray(faces).ravel()] = True
            points = vertices[used]
        elif self.kind == 'box':
            half = 0.5 * np.asarray(self.data, dtype=float)
            points = np.array(np.meshgrid(*[[-size, size] for size in half])).reshape(3, -1).T
        else:
            return None
        return points @ self.origin[:3, :3].T + self.origin[:3, 3]

    def fcl_geometry(self):
        """
        Return the FCL geometry of this shape, built once (any thread; others wait).

        A mesh's bounding-volume tree costs microseconds a triangle, under the GIL: a new
        robot's are built on a thread of their own while the spheres are fitted
        (``collision.model_from_urdf``), shared by every model of the same shapes.
        """
        with self._built[0]:
            if self._built[1] is None:
                self._built[1] = self._new_fcl_geometry()
            return self._built[1]

    def is_convex(self):
        """
        Tell whether the shape is its own convex hull: a box, or a closed convex mesh.

        A mesh is when every edge lies on two triangles and every triangle's plane has all
        the vertices on one side (to ``CONVEX_SLACK`` of its size); one of more than
        ``CONVEX_TRIANGLES`` triangles is not tested, and taken as not convex. Decided once
        a geometry: every model of the robot (a new padding, a finger moved) asks again.
        """
        if self._built[3] is None:
            if self.kind == 'mesh':
                vertices, faces = self.merged()
                self._built[3] = _closed_convex(np.asarray(vertices, dtype=float),
                                                np.asarray(faces))
            else:
                self._built[3] = self.kind == 'box'
        return self._built[3]

    def bounds(self):
        """Return the shape's box in its own frame: (low (3,), high (3,)) [m], made once."""
        if self._built[4] is None:
            if self.kind == 'mesh':
                vertices = np.asarray(self.merged()[0], dtype=float)
                half = None
                low, high = vertices.min(axis=0), vertices.max(axis=0)
            elif self.kind == 'box':
                half = 0.5 * np.asarray(self.data, dtype=float)
            elif self.kind == 'cylinder':
                radius, length = map(float, self.data)
                half = np.array([radius, radius, 0.5 * length])
            else:
                half = np.full(3, float(self.data[0]))
            self._built[4] = (low, high) if half is None else (-half, half)
        return self._built[4]

    def merged(self):
        """Return a mesh's (vertices, faces) with each vertex once (``_merged``), made once."""
        if self._built[2] is None:
            self._built[2] = _merged(*self.data)
        return self._built[2]

    def _new_fcl_geometry(self):
        import fcl
        if self.kind == 'mesh':
            vertices, faces = self.merged()
            model = fcl.BVHModel()
            model.beginModel(len(vertices), len(faces))
            model.addSubModel(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int32))
            model.endModel()
            return model
        if self.kind == 'box':
            return fcl.Box(*map(float, self.data))
        if self.kind == 'cylinder':
            return fcl.Cylinder(float(self.data[0]), float(self.data[1]))
        return fcl.Sphere(float(self.data[0]))


def _merged(vertices, faces):
    """
    Return a mesh with each vertex once (equal bits), the same triangles on them.

    An STL is a triangle soup, three vertices a triangle; python-fcl copies vertices one
    at a time (about a microsecond each), so a merged mesh builds its tree in half the
    time. Vertices are keyed by a hash of their bits, checked: a collision keeps the soup.
    """
    vertices = np.ascontiguousarray(vertices, dtype=float)
    bits = vertices.view(np.uint64)
    _, first, inverse = np.unique(_mixed(_mixed(_mixed(bits[:, 0]) ^ bits[:, 1]) ^ bits[:, 2]),
                                  return_index=True, return_inverse=True)
    kept = vertices[first]
    if len(kept) == len(vertices) or not np.array_equal(kept[inverse], vertices):
        return vertices, faces
    return kept, inverse.reshape(-1)[np.asarray(faces)]


def _mixed(bits):
    """Return splitmix64's finalizer of unsigned 64-bit integers (a bijection that mixes)."""
    bits = (bits ^ (bits >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    return (bits ^ (bits >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)


def _transform(pose):
    import fcl
    return fcl.Transform(np.ascontiguousarray(pose[:3, :3]), np.ascontiguousarray(pose[:3, 3]))


class ExactGeometry:
    """
    Every link's shapes as FCL objects, and exact checks of link pairs and obstacles.

    :param link_shapes: per link of the collision model (its order), a list of ``Shape``
    """

    def __init__(self, link_shapes):
        """Keep the shapes; each link's FCL objects are built when first checked."""
        import fcl
        self._fcl = fcl
        self.link_shapes = tuple(tuple(shapes) for shapes in link_shapes)
        # A mesh's bounding-volume tree costs microseconds a triangle: built at the first
        # check, a cached robot starts without that cost.
        self._built = [None] * len(self.link_shapes)
        self._request, self._distance_request = fcl.CollisionRequest(), fcl.DistanceRequest()
        self._obstacles = {}
        self._outlines = {}
        #: Held while shapes are placed and checked: the FCL objects are shared, and two
        #: batches may check on two threads (the offline solve). ``place`` callers hold it.
        self.lock = threading.RLock()

    def __getstate__(self):
        """Pickle the shapes only (a Dask worker builds its own FCL objects)."""
        return {'link_shapes': self.link_shapes}

    def __setstate__(self, state):
        """Rebuild from the shapes."""
        self.__init__(state['link_shapes'])

    def build(self):
        """Build every link's FCL objects now (else at the first check: tens of ms a mesh)."""
        if self._built:
            self._link(0)  # builds them all at once

    def _link(self, link):
        """Return a link's [(FCL object, origin, origin as an FCL transform)], built once."""
        if self._built[link] is None:
            with self.lock:
                if self._built[link] is None:
                    self._build()
        return self._built[link]

    def _build(self):
        """Build every link's FCL objects: the cost falls on one check, not on many goals."""
        fcl = self._fcl
        for index, shapes in enumerate(self.link_shapes):
            self._built[index] = [(fcl.CollisionObject(shape.fcl_geometry(), fcl.Transform()),
                                   shape.origin, _transform(shape.origin)) for shape in shapes]

    def outline(self, link):
        """
        Return points of a link's geometry whose convex hull holds it, in clusters.

        For the kernel's exact tests of a link against a box (``kernel.obstacles``):
        every point beyond one face puts the whole link beyond it; one point inside the
        box puts the link in it. The points are ordered along a Morton curve and cut into
        runs of ``OUTLINE_CLUSTER``, each under a bounding sphere, so that one test of a
        cluster stands for its points where it lies clear of a face. Computed once a
        link; a link with a cylinder or a sphere has none (the tests do not apply).

        :return: (points (n, 3) in cluster order, clusters (c, 4) centre and radius,
            (c + 1,) each cluster's first point), in the link's frame
        """
        if link not in self._outlines:
            parts = [shape.outline_points() for shape in self.link_shapes[link]]
            points = np.zeros((0, 3)) if any(part is None for part in parts) or not parts \
                else np.vstack(parts)
            self._outlines[link] = _clustered(points)
        return self._outlines[link]

    def digest_bytes(self):
        """Return bytes that identify every link's geometry (for cache keys)."""
        return b'#'.join(b'&'.join(shape.digest_bytes() for shape in shapes)
                         for shapes in self.link_shapes)

    def place(self, link, pose):
        """Put every shape of ``link`` where the link's frame is ``pose`` (4, 4)."""
        for item, origin, _ in self._link(link):
            item.setTransform(_transform(pose @ origin))

    def touch(self, a, b, clearance=0.0):
        """
        Tell whether placed links ``a`` and ``b`` are in contact, or nearer than ``clearance``.

        :param clearance: the gap that still counts as contact, in [m] (twice the model's
            padding: each link grown by it, as its spheres are)
        """
        for first, _, _ in self._link(a):
            for second, _, _ in self._link(b):
                if self._within(first, second, clearance):
                    return True
        return False

    def _within(self, first, second, clearance):
        """Tell whether two placed FCL objects touch, or lie nearer than ``clearance``."""
        fcl = self._fcl
        if clearance <= 0.0:
            return fcl.collide(first, second, self._request, fcl.CollisionResult()) > 0
        # FCL's distance: 0 or negative for objects that overlap.
        return fcl.distance(first, second, self._distance_request,
                            fcl.DistanceResult()) < clearance

    def touch_relative(self, a, b, relative):
        """
        Tell whether links ``a`` and ``b`` touch when b's frame is ``relative`` in a's.

        One transform to build instead of two: the pair is checked in a's frame.
        """
        with self.lock:
            for item, _, at_origin in self._link(a):
                item.setTransform(at_origin)
            for item, origin, _ in self._link(b):
                item.setTransform(_transform(relative @ origin))
            return self.touch(a, b)

    def touches_obstacle(self, link, obstacle, clearance=0.0):
        """
        Tell whether placed ``link`` touches an obstacle, or is nearer it than ``clearance``.

        :param obstacle: a ``collision.Obstacle``
        :param clearance: the gap that still counts as contact, in [m] (the model's padding)
        """
        fcl = self._fcl
        size = np.asarray(obstacle.size, dtype=float)
        pose = np.asarray(obstacle.pose, dtype=float)
        # One FCL object an obstacle, built at its first check: a scene's obstacles stay
        # for many goals, and building one costs more than the check.
        key = (obstacle.kind, size.tobytes(), pose.tobytes())
        other = self._obstacles.get(key)
        if other is None:
            if obstacle.kind == 'box':
                geometry = fcl.Box(*size)
            elif obstacle.kind == 'sphere':
                geometry = fcl.Sphere(0.5 * size[0])
            else:
                geometry = fcl.Cylinder(0.5 * size[0], size[2])
            if len(self._obstacles) >= KEPT_OBSTACLES:
                self._obstacles.clear()
            other = self._obstacles[key] = fcl.CollisionObject(geometry, _transform(pose))
        return any(self._within(item, other, clearance) for item, _, _ in self._link(link))

    def touches_points(self, link, pose, points, clearance):
        """
        Tell whether a link is within ``clearance`` of any of ``points``, or holds one.

        The real shapes decide a cloud contact (``kernel.points``): each point is taken
        into each shape's frame, and a mesh answers by its nearest triangle and its
        winding number, a primitive by its surface. A link without shapes has nothing
        to decide with: its spheres' contact stands.

        :param link: the link, in the collision model's order
        :param pose: (4, 4) the link's pose in the base frame
        :param points: (m, 3) points in the base frame (those the link's spheres caught)
        :param clearance: the gap that still counts as contact, in [m]
        """
        shapes = self.link_shapes[link]
        if not shapes:
            return True
        for shape in shapes:
            placed = pose @ shape.origin
            local = (points - placed[:3, 3]) @ placed[:3, :3]
            # Beyond the shape's box by more than the clearance: beyond the shape.
            low, high = shape.bounds()
            local = np.ascontiguousarray(local[np.all((local > low - clearance) &
                                                      (local < high + clearance), axis=1)])
            if not len(local):
                continue
            if shape.kind == 'mesh':
                vertices, faces = shape.merged()
                touched = kernel.points_touch_mesh(
                    np.ascontiguousarray(vertices, dtype=float),
                    np.ascontiguousarray(faces, dtype=np.int64), local, len(local), clearance)
            else:
                touched = kernel.points_touch_primitive(
                    _PRIMITIVE_CODES[shape.kind], np.asarray(shape.data, dtype=float).ravel(),
                    local, len(local), clearance)
            if touched:
                return True
        return False


def convex_flags(exact, links):
    """
    Return 1 for each link that is one convex shape (``Shape.is_convex``), else 0 (links,).

    For the kernel (``kernel.collision.sure_contact``): two such links whose hulls meet
    collide. None for ``exact``: no link is.
    """
    if exact is None:
        return np.zeros(links, dtype=np.int64)
    return np.array([len(shapes) == 1 and shapes[0].is_convex() for shapes in exact.link_shapes],
                    dtype=np.int64)


def _closed_convex(vertices, faces):
    """Tell whether a mesh is closed and lies behind each of its triangles' planes."""
    if not 4 <= len(faces) <= CONVEX_TRIANGLES:
        return False
    edges = np.sort(np.concatenate([faces[:, :2], faces[:, 1:], faces[:, ::2]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if np.any(counts != 2):
        return False
    corners = vertices[faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    keep = lengths > 0.0
    if not np.any(keep):
        return False
    normals = normals[keep] / lengths[keep, None]
    offsets = np.einsum('ij,ij->i', normals, corners[keep, 0])
    slack = CONVEX_SLACK * float(np.max(np.ptp(vertices, axis=0)))
    # A few hundred planes at a time: vertices x planes stays small.
    for first in range(0, len(normals), 256):
        heights = vertices @ normals[first:first + 256].T - offsets[first:first + 256]
        if not np.all((heights.max(axis=0) <= slack) | (heights.min(axis=0) >= -slack)):
            return False
    return True


def outline_arrays(exact, offsets, padding):
    """
    Return every link's outline (``ExactGeometry.outline``) in its carrying frame.

    :param exact: an ``ExactGeometry`` or None (no outlines: the kernel's test is off)
    :param offsets: (L, 4, 4) each link's frame in its carrying frame
    :param padding: kept beside each point (the kernel keeps it from the face too)
    :return: (points (V, 4): x, y, z, padding; clusters (C, 4); each link's first
        cluster (L + 1,); each cluster's first point (C + 1,), from 0)
    """
    points, clusters, cluster_start, point_start = [np.zeros((0, 4))], [np.zeros((0, 4))], \
        [0], [0]
    for link, offset in enumerate(offsets):
        count = 0
        if exact is not None and exact.link_shapes[link]:
            placed, bounds, starts = exact.outline(link)
            rotation, shift = offset[:3, :3], offset[:3, 3]
            points.append(np.column_stack([placed @ rotation.T + shift,
                                           np.full(len(placed), padding)]))
            clusters.append(np.column_stack([bounds[:, :3] @ rotation.T + shift, bounds[:, 3]]))
            point_start += list(point_start[-1] + starts[1:])
            count = len(bounds)
        cluster_start.append(cluster_start[-1] + count)
    return (np.vstack(points), np.vstack(clusters), np.array(cluster_start, dtype=np.int64),
            np.array(point_start, dtype=np.int64))


def _clustered(points):
    """Return ``outline``'s (points, clusters, starts) of points (n, 3)."""
    if not len(points):
        return points, np.zeros((0, 4)), np.zeros(1, dtype=np.int64)
    low, high = points.min(axis=0), points.max(axis=0)
    cells = np.minimum(((points - low) / max(float(np.max(high - low)), 1e-12) * 1023.0)
                       .astype(np.int64), 1023)
    code = _SPREAD[cells[:, 0]] | (_SPREAD[cells[:, 1]] << 1) | (_SPREAD[cells[:, 2]] << 2)
    points = points[np.argsort(code, kind='stable')]
    # A mesh stored a triangle at a time repeats each vertex; the copies now lie together.
    points = points[np.concatenate([[True], np.any(points[1:] != points[:-1], axis=1)])]
    count = len(points)
    starts = np.append(np.arange(0, count, OUTLINE_CLUSTER), count).astype(np.int64)
    # Runs padded with their last point to OUTLINE_CLUSTER rows, for one vectorized bound.
    rows = np.minimum(starts[:-1, None] + np.arange(OUTLINE_CLUSTER), starts[1:, None] - 1)
    runs = points[rows]
    centres = 0.5 * (runs.min(axis=1) + runs.max(axis=1))
    radii = np.linalg.norm(runs - centres[:, None], axis=2).max(axis=1)
    return points, np.column_stack([centres, radii]), starts


def _spread_bits():
    """Return each 10-bit number with two zero bits after each of its bits (Morton codes)."""
    values = np.arange(1024, dtype=np.int64)
    spread = np.zeros(1024, dtype=np.int64)
    for bit in range(10):
        spread |= ((values >> bit) & 1) << (3 * bit)
    return spread


_SPREAD = _spread_bits()
