"""
A URDF's collision geometry read from its files: each link's spheres and exact shapes.

Meshes (STL, binary or ASCII, DAE, OBJ, PLY, OFF, glTF) by trimesh, a binary STL (most
ROS meshes) by numpy alone, which spares a start trimesh's second of import; boxes,
cylinders and spheres from their sizes. Each mesh is fitted with spheres
(``spheres.fit_cached``) and kept as an ``exact.Shape``; a file several links use is
read, fitted and built once (``Once``).
"""

import io
from pathlib import Path
import threading

from ik_node.core import exact as exact_geometry
from ik_node.core.errors import CollisionError, IKError
from ik_node.core.limits import MAX_GOAL_MAGNITUDE, read_bytes_file, shorten, shorten_text
from ik_node.core.spheres import fit_cached
from ik_node.core.urdf import element_origin, floats
import numpy as np

__all__ = ['link_geometry', 'load_mesh', 'MAX_MESH_BYTES', 'MissingMesh', 'Once']

#: Largest mesh file read, in bytes.
MAX_MESH_BYTES = 50_000_000
_MESH_TYPES = {'.stl': 'stl', '.obj': 'obj', '.dae': 'dae', '.ply': 'ply', '.off': 'off',
               '.glb': 'glb', '.gltf': 'gltf'}
#: One triangle of a binary STL: normal, three corners, attribute bytes.
_STL_TRIANGLE = np.dtype([('normal', '<f4', (3,)), ('vertices', '<f4', (3, 3)),
                          ('attributes', '<u2')])


def _read_mesh_bytes(path, link):
    """Read a mesh file of at most ``MAX_MESH_BYTES``, never blocking on a FIFO."""
    where = f'mesh {shorten(str(path))} of link {shorten(link)}'
    # The limit read at call time, so that a test can lower it.
    try:
        data = read_bytes_file(path, f'mesh of link {shorten(link)},', CollisionError,
                               MAX_MESH_BYTES)
    except CollisionError as error:
        if 'larger than the limit' not in str(error):
            raise
        raise CollisionError(
            f'{where} is larger than the limit of {MAX_MESH_BYTES} bytes (about a million '
            f'triangles); simplify it for collision (a few thousand to 50,000 triangles '
            f'serve), give the robot a sphere file (collision_spheres_file), or turn '
            f'checking off (collision_check: false)') from None
    if not data:
        raise CollisionError(f'{where} is empty')
    return data


def _binary_stl(data):
    """
    Return (vertices, faces) of a binary STL's bytes as trimesh reads them, else None.

    The format of most ROS meshes, read without trimesh's import; an ASCII STL (or a
    binary one whose length does not match its count) goes to trimesh.
    """
    if len(data) < 84:
        return None
    count = int.from_bytes(data[80:84], 'little')
    if not count or len(data) != 84 + _STL_TRIANGLE.itemsize * count:
        return None
    corners = np.frombuffer(data, dtype=_STL_TRIANGLE, offset=84)['vertices']
    return corners.reshape(-1, 3), np.arange(3 * count, dtype=np.int64).reshape(-1, 3)


def load_mesh(path, link, scale):
    """Return (vertices, faces) of a mesh file, scaled, or raise naming the file."""
    where = f'mesh {shorten(str(path))} of link {shorten(link)}'
    file_type = _MESH_TYPES.get(Path(path).suffix.lower())
    if file_type is None:
        raise CollisionError(f'{where}: unknown mesh type; types are '
                             f'{", ".join(sorted(_MESH_TYPES))}')
    data = _read_mesh_bytes(path, link)
    try:
        mesh = _binary_stl(data) if file_type == 'stl' else None
        if mesh is None:
            import trimesh  # a second's import (scipy, networkx): only where it is needed
            loaded = trimesh.load(io.BytesIO(data), file_type=file_type, force='mesh',
                                  process=False)
            mesh = loaded.vertices, loaded.faces
        vertices = np.asarray(mesh[0], dtype=float)
        faces = np.asarray(mesh[1], dtype=np.int64)
    except Exception as error:  # noqa: B902 - trimesh raises many kinds on a corrupt file
        raise CollisionError(f'{where} cannot be read as {file_type}: '
                             f'{shorten_text(str(error) or type(error).__name__, 200)}') from None
    if vertices.ndim != 2 or vertices.shape[1:] != (3,) or faces.ndim != 2 or \
            faces.shape[1:] != (3,) or not len(faces):
        raise CollisionError(f'{where} holds no triangles')
    if not np.all(np.isfinite(vertices)) or np.max(np.abs(vertices)) > MAX_GOAL_MAGNITUDE or \
            faces.min() < 0 or faces.max() >= len(vertices):
        raise CollisionError(f'{where} has vertices that are not finite or faces that '
                             f'name no vertex')
    return vertices * scale, faces


def _primitive_mesh(kind, dimensions):
    import trimesh
    if kind == 'box':
        mesh = trimesh.creation.box(extents=dimensions)
    else:
        mesh = trimesh.creation.cylinder(radius=dimensions[0], height=dimensions[1],
                                         sections=32)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def _positive(text, count, what):
    values = floats(text or '', count, what, MAX_GOAL_MAGNITUDE)
    if any(value <= 0.0 for value in values):
        raise CollisionError(f'{what} must be > 0, got {shorten(text)}')
    return values


def link_geometry(element, resolve, cache, meshes, on_fit=None):
    """
    Return a link's ``<collision>`` elements: (k, 4) spheres in its frame, and shapes.

    ``meshes``, a ``Once`` shared by a robot's links, reads each mesh file (at a scale)
    once for all of them; ``on_fit(shape)`` is called with each ``Shape`` that no cache
    holds a fit of, before it is fitted.
    """
    def fit(vertices, faces, shape):
        return fit_cached(vertices, faces, cache,
                          None if on_fit is None else lambda: on_fit(shape))

    link = element.get('name')
    spheres, shapes = [], []
    for index, collision in enumerate(element.findall('collision')):
        what = f'collision {index} of link {shorten(link)}'
        origin = element_origin(collision, what)
        geometry = collision.find('geometry')
        shape = None if geometry is None else next(iter(geometry), None)
        if shape is None:
            raise CollisionError(f'{what} has no geometry')
        if shape.tag == 'sphere':
            radius = _positive(shape.get('radius'), 1, f'sphere radius of {what}')[0]
            fitted = np.array([[0.0, 0.0, 0.0, radius]])
            shapes.append(exact_geometry.Shape('sphere', [radius], origin))
        elif shape.tag in ('box', 'cylinder'):
            if shape.tag == 'box':
                dimensions = _positive(shape.get('size'), 3, f'box size of {what}')
            else:
                dimensions = [_positive(shape.get('radius'), 1, f'cylinder radius of {what}')[0],
                              _positive(shape.get('length'), 1, f'cylinder length of {what}')[0]]
            shapes.append(exact_geometry.Shape(shape.tag, dimensions, origin))
            fitted = fit(*_primitive_mesh(shape.tag, dimensions), shapes[-1])
        elif shape.tag == 'mesh':
            filename = shape.get('filename') or ''
            scale = np.array(_positive(shape.get('scale', '1 1 1'), 3, f'mesh scale of {what}'))
            try:
                path = resolve(filename)
            except IKError as error:  # a package:// path whose package is not installed
                raise MissingMesh(filename, link, f'cannot be found: {error}') from None
            if not Path(path).exists():
                raise MissingMesh(filename, link,
                                  f'not found (looked at {shorten(str(path))})')

            def read(path=path, scale=scale):
                first = exact_geometry.Shape('mesh', load_mesh(path, link, scale), origin)
                return fit(*first.data, first), first
            fitted, first = meshes.once((str(path), tuple(scale)), read)
            shapes.append(exact_geometry.Shape('mesh', first.data, origin, same_as=first))
        else:
            raise CollisionError(f'{what} has geometry <{shorten_text(shape.tag)}>; geometries '
                                 f'are box, cylinder, sphere and mesh')
        centers = fitted[:, :3] @ origin[:3, :3].T + origin[:3, 3]
        spheres.append(np.column_stack([centers, fitted[:, 3]]))
    return (np.vstack(spheres) if spheres else np.zeros((0, 4))), shapes


class Once:
    """Values made once per key, whichever thread asks first; the others wait for it."""

    def __init__(self):
        """Start empty."""
        self._lock, self._entries = threading.Lock(), {}

    def once(self, key, make):
        """Return ``make()``'s value for ``key``, made at the first call (a raise: not kept)."""
        with self._lock:
            entry = self._entries.setdefault(key, [threading.Lock(), None])
        with entry[0]:
            if entry[1] is None:
                entry[1] = (make(),)
            return entry[1][0]


class MissingMesh(CollisionError):
    """A mesh a URDF names cannot be found."""

    def __init__(self, filename, link, problem):
        """Name the file, the link, what went wrong and the ways out."""
        super().__init__(
            f'collision mesh {shorten(filename)} of link {shorten(link)} {problem}; install '
            f'the package or put the mesh there, give the robot a sphere file '
            f'(collision_spheres_file), or turn checking off (collision_check: false)')
