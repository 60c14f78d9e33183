"""Two links by their convex hulls (kernel.hulls): apart only where the meshes are."""

from conftest import EXAMPLES, mesh_arm_urdf
from ik_node.core import chain_from_urdf_file, forward_kinematics, joint_frames, kernel
from ik_node.core import matrix_to_quaternion
from ik_node.core.collision import model_from_urdf
from ik_node.core.exact import convex_flags
from ik_node.params import build_config, read_parameter_file
import numpy as np
import pytest
import trimesh


def _verdicts(config, positions):
    model = config.collision
    verdicts = np.empty((len(positions), len(model.pairs)), dtype=np.int64)
    kernel.pair_hulls(config.chain.kernel_arrays, model.kernel_arrays, positions, verdicts)
    return verdicts


def _mesh_gaps(config, q):
    """Return FCL's distance between the meshes of every checked pair (0: they touch)."""
    import fcl
    model, exact = config.collision, config.collision.exact
    frames, _ = joint_frames(config.chain, q)
    for link in range(len(model.link_names)):
        exact.place(link, model.link_pose(frames, link))
    gaps = []
    for a, b in model.pairs:
        touch = exact.touch(a, b)
        gaps.append(0.0 if touch else min(
            fcl.distance(first, second, fcl.DistanceRequest(), fcl.DistanceResult())
            for first, _, _ in exact._link(a) for second, _, _ in exact._link(b)))
    return np.array(gaps)


@pytest.mark.parametrize('padding', [0.0, 0.02])
def test_hulls_are_apart_only_where_the_meshes_are_and_decide_most_free_pairs(padding, rng):
    values = {**read_parameter_file(EXAMPLES / 'panda.yaml'), 'collision_padding': padding}
    config = build_config(values, base_dir=EXAMPLES)
    positions = config.chain.random_configurations(rng, 300)
    verdicts = _verdicts(config, positions)
    near, decided = 0, 0
    for q, row in zip(positions, verdicts):
        gaps = _mesh_gaps(config, q)
        # APART is certified by a plane: the meshes (grown by the padding) never touch.
        assert np.all(gaps[row == kernel.APART] > 2 * padding)
        # Where the meshes are near but apart, the hulls mostly say so.
        close = (gaps > 2 * padding) & (gaps < 2 * padding + 0.05)
        near += int(close.sum())
        decided += int((close & (row == kernel.APART)).sum())
    assert near >= 100 and decided >= 0.8 * near, (decided, near)
    # Pairs whose meshes touch are never apart, and their hulls are seen to meet.
    assert np.any(verdicts == kernel.MEET)


def test_a_box_and_a_closed_convex_mesh_are_convex_a_dented_one_and_two_boxes_are_not(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.2, 0.3))
    dented = box.copy()
    dented.vertices[np.argmax(dented.vertices[:, 0] + dented.vertices[:, 1] +
                              dented.vertices[:, 2])] *= 0.5  # one corner pushed in
    opened = trimesh.Trimesh(box.vertices, box.faces[:-1])
    paths = []
    for name, mesh in (('box', box), ('cylinder', trimesh.creation.cylinder(0.05, 0.2)),
                       ('dented', dented), ('open', opened)):
        paths.append(tmp_path / f'{name}.stl')
        mesh.export(paths[-1])
    urdf, tip = mesh_arm_urdf(tmp_path, paths)
    text = urdf.read_text().replace(
        '<link name="base"/>', '<link name="base"><collision><geometry><box size="0.1 0.1 0.1"/>'
        '</geometry></collision><collision><origin xyz="0 0 0.2"/><geometry><box size="0.1 0.1 '
        '0.1"/></geometry></collision></link>')
    chain = chain_from_urdf_file(urdf, 'base', tip)
    model = model_from_urdf(text, chain, lambda name: name.replace('file://', ''))
    flags = dict(zip(model.link_names, convex_flags(model.exact, len(model.link_names))))
    # A tessellated cylinder is convex too; a dent or a missing face is not, nor two boxes.
    assert flags == {'base': 0, 'link0': 1, 'link1': 1, 'link2': 0, 'link3': 0}


def _box_arm(folder):
    """Write an arm of box links, 0.3 m long, that can fold its third link onto its first."""
    links, joints = ['<link name="base"/>'], []
    for index in range(4):
        links.append(f'<link name="link{index}"><collision><origin xyz="0 0 0.15"/><geometry>'
                     f'<box size="0.06 0.06 0.3"/></geometry></collision></link>')
        parent = 'base' if index == 0 else f'link{index - 1}'
        joints.append(f'<joint name="joint{index}" type="revolute"><parent link="{parent}"/>'
                      f'<child link="link{index}"/><origin xyz="0 0 {0.3 if index else 0}"/>'
                      f'<axis xyz="{"0 0 1" if index == 0 else "0 1 0"}"/>'
                      f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
    urdf = folder / 'boxes.urdf'
    urdf.write_text('<robot name="boxes">' + ''.join(links + joints) + '</robot>')
    return urdf


def test_two_convex_links_whose_hulls_meet_are_refused_in_the_kernel(tmp_path, rng):
    urdf = _box_arm(tmp_path)
    config = build_config({'urdf_file': str(urdf), 'base_link': 'base', 'tip_link': 'link3',
                           'prefer': 'first', 'max_restarts': 200})
    solver, model = config.solver, config.collision
    assert set(convex_flags(model.exact, len(model.link_names))) == {1}
    # Goals at the tool of folded postures, where the third link lies on the first: the
    # first answers of many collide, and no contact is the exact check's to decide.
    folded = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-0.5, 0.5, 200),
                              rng.uniform(2.6, 3.0, 200) * rng.choice([-1, 1], 200),
                              rng.uniform(-1, 1, 200)])
    verdicts = _verdicts(config, folded)
    assert np.mean(np.any(verdicts == kernel.MEET, axis=1)) > 0.2
    # Boxes are their hulls: the hulls meet exactly where FCL finds the boxes touching.
    for q, row in zip(folded, verdicts):
        np.testing.assert_array_equal(row, np.where(_mesh_gaps(config, q) == 0.0, kernel.MEET,
                                                    kernel.APART))
    calls = []
    checked = solver.exactly_free
    solver.exactly_free = lambda q: calls.append(q) or checked(q)
    tool = forward_kinematics(config.chain, folded)
    result = solver.solve_batch(tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3]),
                                np.tile(folded[:1], (len(folded), 1)))
    assert calls == []
    assert np.any(result.restarts > 0)
    for answer, converged in zip(result.positions, result.converged):
        if converged:
            assert checked(answer)
