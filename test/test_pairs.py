"""Link pairs decided on the real meshes, the SRDF they write, and answers the meshes free."""

import subprocess
import sys

from conftest import EXAMPLES, UR5_URDF
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.core import pairs as pairs_module
from ik_node.params import build_config
import numpy as np
import pytest
import trimesh

UR5 = {'urdf_file': str(UR5_URDF), 'base_link': 'base_link', 'tip_link': 'tool0'}
TABLE = str(EXAMPLES / 'objects_table_ur5.yaml')
# Pairs the truth below does not check: those MoveIt's Setup Assistant drops whatever
# the sample (the never rule is the sample's verdict, which the truth re-tests).
_STRUCTURAL = ('adjacent', 'on one rigid body', pairs_module.RULES[1], pairs_module.RULES[2])


def _checked(model):
    return {frozenset((model.link_names[a], model.link_names[b])) for a, b in model.pairs}


class _Truth:
    """
    Exact collision by FCL itself on every mesh, every non-structural pair, no spheres.

    Not the package's check (``exact.py``, which runs only where the spheres touch and
    in one link's frame): each part placed in the base frame and tested against all.
    """

    def __init__(self, config):
        import fcl
        self.fcl, self.config, model = fcl, config, config.collision
        self.parts = []  # (link, origin, fcl object)
        for name, shapes in zip(model.link_names, model.exact.link_shapes):
            for shape in shapes:
                if shape.kind == 'mesh':
                    vertices, faces = shape.data
                elif shape.kind == 'box':
                    box = trimesh.creation.box(extents=shape.data)
                    vertices, faces = box.vertices, box.faces
                else:  # the UR5's tool0 stubs are boxes; nothing else is needed here
                    raise AssertionError(f'no truth for {shape.kind}')
                self.parts.append((name, shape.origin, _object(vertices, faces)))
        self.skip = {frozenset(item[:2]) for item in model.skipped if item[2] in _STRUCTURAL}
        self.obstacles = []
        for obstacle in config.solver.world.obstacles:
            box = trimesh.creation.box(extents=obstacle.size)
            item = _object(box.vertices, box.faces)
            item.setTransform(fcl.Transform(obstacle.pose[:3, :3], obstacle.pose[:3, 3]))
            self.obstacles.append(item)

    def pairs_in_contact(self, q):
        from ik_node.core import joint_frames
        fcl, model = self.fcl, self.config.collision
        frames, _ = joint_frames(self.config.chain, np.asarray(q)[None])
        poses = {name: model.link_pose(frames[0], link)
                 for link, name in enumerate(model.link_names)}
        for link, origin, item in self.parts:
            pose = poses[link] @ origin
            item.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))
        found = set()
        for i, (first, _, a) in enumerate(self.parts):
            moving = model.link_frames[model.link_names.index(first)] >= 0
            for index, obstacle in enumerate(self.obstacles):
                if moving and fcl.collide(a, obstacle, fcl.CollisionRequest(),
                                          fcl.CollisionResult()):
                    found.add((first, f'obstacle {index}'))
            for second, _, b in self.parts[i + 1:]:
                pair = frozenset((first, second))
                if first != second and pair not in self.skip and fcl.collide(
                        a, b, fcl.CollisionRequest(), fcl.CollisionResult()):
                    found.add(pair)
        return found


def _object(vertices, faces):
    import fcl
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int32))
    model.endModel()
    return fcl.CollisionObject(model, fcl.Transform())


def test_a_ur5_without_its_srdf_leaves_unchecked_only_pairs_its_meshes_never_touch(rng):
    config = build_config(dict(UR5))
    model = config.collision
    assert model.exact is not None
    reasons = {frozenset(item[:2]): item[2] for item in model.skipped}
    never = {pair for pair, reason in reasons.items() if reason == 'never in collision'}
    # The wrist's links, whose spheres touch and meshes do not.
    assert frozenset(('wrist_1_link', 'wrist_3_link')) in never
    assert 'never in collision' in model.describe_pairs()
    truth = _Truth(config)
    truth.skip -= never
    seen = set()
    for q in config.chain.random_configurations(rng, 400):
        seen |= truth.pairs_in_contact(q)
    assert not seen & never, seen & never
    # The sample sees contacts at all: the check above could fail.
    assert seen


def test_the_srdf_command_writes_the_pairs_and_they_read_back_the_same(tmp_path):
    params = tmp_path / 'ur5.yaml'
    params.write_text('ik_node:\n  ros__parameters:\n' + ''.join(
        f'    {key}: {value}\n' for key, value in {**UR5, 'srdf_file': 'ignored.srdf'}.items()))
    out = tmp_path / 'ur5.srdf'
    done = subprocess.run([sys.executable, '-m', 'ik_node', 'srdf', '--params', str(params),
                           '--out', str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert 'never in collision' in done.stderr
    text = out.read_text()
    assert 'link1="wrist_1_link" link2="wrist_3_link" reason="Never"' in text
    assert 'reason="Adjacent"' in text
    decided = build_config(dict(UR5)).collision
    shipped = build_config({**UR5, 'srdf_file': str(out)}).collision
    assert _checked(shipped) == _checked(decided)
    assert all(reason in ('adjacent', 'on one rigid body', 'disabled by the SRDF')
               for _, _, reason in shipped.skipped)


def test_an_srdf_decides_alone_when_given():
    model = build_config({**UR5, 'srdf_file': str(UR5_URDF.parent / 'ur5.srdf')}).collision
    assert {reason for _, _, reason in model.skipped} <= {
        'adjacent', 'on one rigid body', 'disabled by the SRDF'}


def test_the_decision_is_cached_with_the_fit(tmp_path, monkeypatch):
    monkeypatch.setenv('IK_NODE_CACHE', str(tmp_path))
    first = build_config(dict(UR5)).collision
    assert list((tmp_path / 'pairs').glob('*.npy'))

    def refuse(*arguments):
        raise AssertionError('sampled again')
    monkeypatch.setattr(pairs_module, '_decide', refuse)
    again = build_config(dict(UR5)).collision
    assert _checked(again) == _checked(first) and again.skipped == first.skipped


def test_goals_whose_answers_the_spheres_refuse_are_answered_when_the_meshes_are_free(rng):
    # The UR5 on its table, no SRDF: the tight scene of the issue (24 % answered then).
    config = build_config({**UR5, 'collision_objects_file': TABLE})
    truth = _Truth(config)
    solver = config.solver
    goals = []
    for q in config.chain.random_configurations(rng, 2000):
        if not truth.pairs_in_contact(q):
            goals.append(forward_kinematics(config.chain, q))
        if len(goals) == 100:
            break
    answered, refused_by_spheres = 0, 0
    for pose in goals:
        result = solver.solve(pose[:3, 3], matrix_to_quaternion(pose[:3, :3]))
        if result.converged and result.free:
            answered += 1
            assert not truth.pairs_in_contact(result.positions), result.positions
            refused_by_spheres += solver.collisions(result.positions[None])[0] is not None
    assert answered >= 99, answered
    # Some answers were ones the spheres alone refuse: the exact check did decide.
    assert refused_by_spheres >= 1


def _build_one_link_arm(folder, mesh):
    """Build the configuration of a one-joint arm whose link l1 is ``mesh``."""
    urdf = folder / 'arm.urdf'
    urdf.write_text(
        '<robot name="r"><link name="base"/><link name="l1"><collision><geometry><mesh '
        f'filename="file://{mesh}"/></geometry></collision></link><joint name="j1" '
        'type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/><limit '
        'lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    return build_config({'urdf_file': str(urdf), 'base_link': 'base', 'tip_link': 'l1'})


@pytest.mark.parametrize('bad', ['empty', 'corrupt'])
def test_an_empty_or_corrupt_mesh_is_refused_naming_it(tmp_path, bad):
    from ik_node.core.collision import CollisionError
    mesh = tmp_path / 'link.stl'
    mesh.write_bytes(b'' if bad == 'empty' else b'solid x\nfacet normal 0 0 1\n garbage\n')
    with pytest.raises(CollisionError, match="link.stl' of link 'l1'"):
        _build_one_link_arm(tmp_path, mesh)


def test_a_mesh_of_5_million_triangles_is_refused_in_one_line_with_the_ways_out(tmp_path):
    from ik_node.core.collision import CollisionError
    mesh = tmp_path / 'scan.stl'
    triangles = 5_000_000
    with open(mesh, 'wb') as stream:  # a binary STL's header, then its 50-byte triangles
        stream.write(b'\0' * 80 + triangles.to_bytes(4, 'little'))
        stream.truncate(84 + 50 * triangles)  # sparse: 250 MB on paper, nothing on disk
    with pytest.raises(CollisionError) as refused:
        _build_one_link_arm(tmp_path, mesh)
    message = str(refused.value)
    assert '\n' not in message and "scan.stl' of link 'l1'" in message
    assert 'simplify it' in message and 'collision_spheres_file' in message and \
        'collision_check: false' in message


def test_a_urdf_of_200_links_is_modelled_with_bounded_work_and_says_how_far_it_is(
        tmp_path, monkeypatch):
    # A six-joint arm whose every link carries a spray of small boxes on fixed joints
    # (covers, sensors): 200 links with geometry, some 16,000 pairs to decide.
    monkeypatch.setenv('IK_NODE_CACHE', str(tmp_path / 'cache'))
    links, joints = ['<link name="base"/>'], []
    for index in range(200):
        arm, part = divmod(index, 34)
        name = f'arm{arm}' if part == 0 else f'arm{arm}_part{part}'
        size = 0.02 + 0.0001 * index  # a mesh of its own each, so each is fitted
        links.append(f'<link name="{name}"><collision><origin xyz="0 0 0.05"/><geometry><box '
                     f'size="{size} {size} 0.08"/></geometry></collision></link>')
        if part == 0:
            parent = 'base' if arm == 0 else f'arm{arm - 1}'
            joints.append(f'<joint name="j{arm}" type="revolute"><parent link="{parent}"/>'
                          f'<child link="{name}"/><origin xyz="0 0 {0.1 if arm else 0}"/>'
                          f'<axis xyz="{"0 0 1" if arm % 2 == 0 else "0 1 0"}"/><limit '
                          f'lower="-2" upper="2" effort="1" velocity="1"/></joint>')
        else:
            angle = 2 * np.pi * part / 34
            joints.append(f'<joint name="f{index}" type="fixed"><parent link="arm{arm}"/>'
                          f'<child link="{name}"/><origin xyz="{0.06 * np.cos(angle):.4f} '
                          f'{0.06 * np.sin(angle):.4f} 0"/></joint>')
    urdf = tmp_path / 'many.urdf'
    urdf.write_text('<robot name="many">' + ''.join(links + joints) + '</robot>')
    lines = []
    config = build_config({'urdf_file': str(urdf), 'base_link': 'base', 'tip_link': 'arm5'},
                          inform=lines.append)
    model = config.collision
    assert len(model.link_names) == 200
    assert len(model.pairs) + len(model.skipped) == 200 * 199 // 2
    assert any('of 200 links' in line for line in lines), lines
    # The sample stops at its bound and says so: the pairs it did not finish stay checked.
    assert any('bound of work' in line and 'stay checked' in line for line in lines), lines
    q = next(q for q in config.chain.random_configurations(np.random.default_rng(3), 500)
             if config.solver.exactly_free(q))
    result = config.solver.solve(forward_kinematics(config.chain, q)[:3, 3], seed=q + 0.05)
    assert result.converged and result.free
