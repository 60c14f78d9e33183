"""A new robot's meshes: read once, STL without trimesh, FCL trees built beside the fit."""

import io
import threading

from conftest import mesh_arm_urdf, PANDA_URDF, ROBOTS
from ik_node.core import chain_from_urdf_file
from ik_node.core import exact, meshes, spheres
from ik_node.core.collision import model_from_urdf
from ik_node.params import resolve_path
import numpy as np
import trimesh


def _model(urdf, tip, **options):
    return model_from_urdf(urdf.read_text(), chain_from_urdf_file(urdf, 'base', tip),
                           lambda name: name.replace('file://', ''), **options)


def _box_file(folder, name, extents):
    path = folder / name
    trimesh.creation.box(extents=extents).export(path)
    return path


def test_a_binary_stl_is_read_as_trimesh_reads_it():
    for path in sorted((ROBOTS / 'meshes').rglob('*.stl'))[:6]:
        data = path.read_bytes()
        vertices, faces = meshes._binary_stl(data)
        theirs = trimesh.load(io.BytesIO(data), file_type='stl', force='mesh', process=False)
        assert np.array_equal(np.asarray(vertices, dtype=float), theirs.vertices)
        assert np.array_equal(faces, theirs.faces)


def test_what_is_not_a_binary_stl_goes_to_trimesh():
    ascii_stl = trimesh.exchange.stl.export_stl_ascii(trimesh.creation.box()).encode()
    binary = trimesh.exchange.stl.export_stl(trimesh.creation.box())
    assert meshes._binary_stl(ascii_stl) is None
    assert meshes._binary_stl(binary[:-1]) is None  # the count does not match the length
    assert meshes._binary_stl(binary[:84]) is None  # no triangle
    assert meshes._binary_stl(b'') is None


def test_a_mesh_file_of_many_links_is_read_fitted_and_built_once(tmp_path, monkeypatch):
    servo = _box_file(tmp_path, 'servo.stl', [0.03, 0.04, 0.05])
    other = _box_file(tmp_path, 'other.stl', [0.03, 0.03, 0.08])
    urdf, tip = mesh_arm_urdf(tmp_path, [servo, other, servo, servo])
    reads = []
    real_load = meshes.load_mesh
    monkeypatch.setattr(meshes, 'load_mesh', lambda path, *rest: reads.append(str(path)) or
                        real_load(path, *rest))
    model = _model(urdf, tip, cache=tmp_path / 'cache')
    assert sorted(reads) == sorted({str(servo), str(other)})
    shapes = [link[0] for link in model.exact.link_shapes]
    by_name = dict(zip(model.link_names, shapes))
    assert by_name['link0'].fcl_geometry() is by_name['link2'].fcl_geometry() is \
        by_name['link3'].fcl_geometry()
    assert by_name['link1'].fcl_geometry() is not by_name['link0'].fcl_geometry()


def test_a_new_robot_builds_its_fcl_trees_while_it_fits(tmp_path, monkeypatch):
    """The second mesh's fit waits until the first mesh's tree is being built: no deadlock."""
    urdf, tip = mesh_arm_urdf(tmp_path, [_box_file(tmp_path, f'link{i}.stl',
                                                   [0.03, 0.04, 0.05 + 0.01 * i])
                                         for i in range(2)])
    built = threading.Event()
    real_build, real_fit = exact.Shape._new_fcl_geometry, spheres.fit_spheres
    fits = []

    def build(shape):
        built.set()
        return real_build(shape)

    def fit(vertices, faces):
        fits.append(len(fits))
        if len(fits) == 2:
            assert built.wait(30), 'no tree was built while the spheres were fitted'
        return real_fit(vertices, faces)
    monkeypatch.setattr(exact.Shape, '_new_fcl_geometry', build)
    monkeypatch.setattr(spheres, 'fit_spheres', fit)
    model = _model(urdf, tip, cache=tmp_path / 'cache')
    assert len(fits) == 2 and model.exact is not None


def test_with_an_srdf_or_a_cached_fit_nothing_is_built_at_start(tmp_path, monkeypatch):
    urdf, tip = mesh_arm_urdf(tmp_path, [_box_file(tmp_path, f'link{i}.stl',
                                                   [0.03, 0.04, 0.05 + 0.01 * i])
                                         for i in range(3)])
    srdf = '<robot name="arm"><disable_collisions link1="link0" link2="link2" reason="User"/>' \
           '</robot>'
    model = _model(urdf, tip, cache=tmp_path / 'cache', srdf=srdf)
    assert all(shape._built[1] is None for link in model.exact.link_shapes for shape in link)
    _model(urdf, tip, cache=tmp_path / 'cache')  # decides the pairs: builds them
    again = _model(urdf, tip, cache=tmp_path / 'cache')
    assert all(shape._built[1] is None for link in again.exact.link_shapes for shape in link)


def test_merged_vertices_keep_every_triangle():
    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    soup = box.vertices[box.faces].reshape(-1, 3)
    faces = np.arange(len(soup)).reshape(-1, 3)
    vertices, merged_faces = exact._merged(soup, faces)
    assert len(vertices) == 8
    assert np.array_equal(vertices[merged_faces], soup[faces])


def test_merged_vertices_keep_the_soup_when_two_keys_collide(monkeypatch):
    monkeypatch.setattr(exact, '_mixed', lambda bits: np.zeros_like(bits))
    soup = np.random.default_rng(0).normal(size=(30, 3))
    faces = np.arange(30).reshape(-1, 3)
    vertices, same = exact._merged(soup, faces)
    assert vertices is not None and np.array_equal(vertices, soup) and same is faces


def test_the_shipped_panda_reads_the_same_as_through_trimesh(monkeypatch):
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    ours = model_from_urdf(PANDA_URDF.read_text(), chain, resolve_path)
    monkeypatch.setattr(meshes, '_binary_stl', lambda data: None)
    theirs = model_from_urdf(PANDA_URDF.read_text(), chain, resolve_path)
    for mine, other in zip(ours.exact.link_shapes, theirs.exact.link_shapes):
        for a, b in zip(mine, other):
            assert np.array_equal(a.data[0], b.data[0]) and np.array_equal(a.data[1], b.data[1])
    assert all(np.array_equal(a, b) for a, b in zip(ours.kernel_arrays, theirs.kernel_arrays))
