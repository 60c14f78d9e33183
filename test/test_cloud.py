"""Point-cloud obstacles without ROS: reading clouds, building them, solving around them."""

from dataclasses import dataclass, field
import math

from conftest import EXAMPLES
from ik_node.clouds import cloud_points, CloudError, read_cloud_file
from ik_node.core import forward_kinematics, matrix_to_quaternion, Solver
from ik_node.core.cloud import Cloud, MAX_CLOUD_POINTS
from ik_node.core.collision import CollisionError, World
from ik_node.core.kernel import clouds
from ik_node.params import build_config, read_parameter_file
import numpy as np
import pytest
import trimesh


@dataclass
class _Field:
    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass
class _Message:
    """What ``cloud_points`` reads of a sensor_msgs/PointCloud2."""

    fields: list
    width: int
    height: int
    point_step: int
    row_step: int
    data: bytes
    is_bigendian: bool = False
    header: object = field(default=None)


def _message(points, dtype='<f4', order='xyz', padding=4, height=1, row_padding=0):
    """Pack (N, 3) points as a PointCloud2 would: fields in ``order``, padded records."""
    points = np.asarray(points, dtype=float)
    size = np.dtype(dtype).itemsize
    offsets = {name: padding + index * size for index, name in enumerate(order)}
    point_step = padding + 3 * size + 4
    width = len(points) // height
    row_step = width * point_step + row_padding
    data = bytearray(row_step * height)
    record = np.dtype({'names': list('xyz'), 'formats': [dtype] * 3,
                       'offsets': [offsets[name] for name in 'xyz'], 'itemsize': point_step})
    for row in range(height):
        rows = np.zeros(width, dtype=record)
        for axis, name in enumerate('xyz'):
            rows[name] = points[row * width:(row + 1) * width, axis]
        data[row * row_step:row * row_step + width * point_step] = rows.tobytes()
    kind = 7 if size == 4 else 8
    fields = [_Field('intensity', 0, 7)] + [_Field(name, offsets[name], kind) for name in order]
    return _Message(fields, width, height, point_step, row_step, bytes(data),
                    is_bigendian=dtype.startswith('>'))


def _table_top(spacing=0.01, half=1.0, z=0.0):
    """Points on the UR5 table's top (a 2 m square at z = 0), ``spacing`` apart."""
    ticks = np.arange(-half, half, spacing) + 0.5 * spacing
    x, y = np.meshgrid(ticks, ticks)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


@pytest.mark.parametrize('dtype', ['<f4', '<f8', '>f4', '>f8'])
@pytest.mark.parametrize('order', ['xyz', 'zyx', 'yzx'])
def test_a_cloud_is_read_whatever_its_field_types_order_and_offsets(rng, dtype, order):
    points = rng.uniform(-2.0, 2.0, (60, 3))
    read = cloud_points(_message(points, dtype, order))
    assert read.shape == (60, 3)
    assert np.allclose(read, points, rtol=1e-6 if dtype.endswith('4') else 0.0, atol=0.0)


def test_an_organized_cloud_with_padded_rows_is_read_row_by_row(rng):
    points = rng.uniform(-1.0, 1.0, (48, 3))
    points[5] = np.nan  # a pixel without depth
    read = cloud_points(_message(points, height=6, row_padding=12))
    assert read.shape == (48, 3)
    assert np.isnan(read[5]).all()
    assert np.allclose(np.delete(read, 5, axis=0), np.delete(points, 5, axis=0), rtol=1e-6)


@pytest.mark.parametrize('change, words', [
    (lambda m: setattr(m, 'fields', [f for f in m.fields if f.name != 'y']), 'no y field'),
    (lambda m: setattr(m.fields[1], 'datatype', 5), r'float32 \(7\) or float64 \(8\)'),
    (lambda m: setattr(m, 'point_step', 8), 'point_step 8 is shorter'),
    (lambda m: (setattr(m, 'height', 2), setattr(m, 'width', 5), setattr(m, 'row_step', 10)),
     'row_step 10 is shorter'),
    (lambda m: setattr(m, 'data', m.data[:-1]), 'need'),
    (lambda m: (setattr(m, 'width', MAX_CLOUD_POINTS), setattr(m, 'height', 2)),
     'the limit is'),
])
def test_a_malformed_cloud_is_refused_with_what_is_wrong(rng, change, words):
    message = _message(rng.uniform(-1.0, 1.0, (10, 3)))
    change(message)
    with pytest.raises(CloudError, match=words) as error:
        cloud_points(message)
    assert '\n' not in str(error.value)


def test_ten_million_points_are_refused_in_one_line_before_any_is_read():
    message = _message(np.zeros((1, 3)))
    message.width, message.height = 10_000_000, 1
    with pytest.raises(CloudError, match=f'10000000 points; the limit is {MAX_CLOUD_POINTS}'):
        cloud_points(message)


def test_points_at_1e30_are_refused_and_all_nan_has_no_point(rng):
    points = rng.uniform(-1.0, 1.0, (10, 3))
    points[3] = 1e30
    with pytest.raises(CloudError, match='1 points beyond'):
        cloud_points(_message(points, '<f8'))
    solver = _ur5().solver
    with pytest.raises(CollisionError, match='no finite point'):
        Cloud.build(np.full((100, 3), np.nan), solver)


def _ur5(name='ur5.yaml', **values):
    return build_config({**read_parameter_file(EXAMPLES / name), **values}, base_dir=EXAMPLES)


def test_the_query_finds_exactly_the_points_a_brute_force_finds(rng):
    solver = _ur5().solver
    cloud = Cloud.build(np.vstack([_table_top(0.013), rng.uniform(-0.8, 0.8, (3000, 3))]),
                        solver)
    centres, starts, header = cloud.kernel_arrays
    # Every kept centre is one voxel's: within half a diagonal of each point it stands for.
    assert header[7] == pytest.approx(0.5 * math.sqrt(3.0) * 0.01)
    for _ in range(2000):
        point, radius = rng.uniform(-1.1, 1.1, 3) * [1.0, 1.0, 0.3], rng.uniform(0.0, 0.1)
        truth = np.any(np.linalg.norm(centres - point, axis=1) < radius + header[7])
        assert clouds.cloud_touches(centres, starts, header, point[None], 0, radius) == truth


def test_a_cloud_keeps_one_point_a_voxel_within_reach_and_drops_the_robot(rng):
    config = _ur5()
    solver = config.solver
    far = rng.uniform(5.0, 6.0, (500, 3))
    # A 60 cm patch of table away from the base, four points near each voxel's middle.
    dense = np.repeat(_table_top(0.01, 0.3), 4, axis=0) + rng.uniform(-1e-3, 1e-3, (14400, 3))
    dense += [0.55, 0.0, 0.0]
    cloud = Cloud.build(np.vstack([dense, far]), solver)
    assert cloud.within_reach == len(dense) and cloud.source_points == len(dense) + 500
    assert 3600 <= len(cloud.points) <= 3600 * 1.2  # one a 1 cm voxel, 4 points in each
    # Points on the robot itself, where it stands: removed with the padding.
    standing = config.initial_positions
    spheres = solver.placed_spheres(standing)
    directions = rng.normal(size=(len(spheres), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    depths = rng.uniform(0.0, 0.9, (len(spheres), 1))
    on_robot = spheres[:, :3] + directions * spheres[:, 3:] * depths
    seen = Cloud.build(np.vstack([on_robot, far]), solver, standing)
    assert len(seen.points) == 0
    kept = Cloud.build(np.vstack([on_robot, far]), solver)
    assert len(kept.points) > 0.5 * len(on_robot)
    gaps = np.linalg.norm(kept.points[:, None, :] - spheres[None, :, :3], axis=2) - \
        spheres[None, :, 3]
    assert np.all(gaps.min(axis=1) < 0.02)


def test_the_exact_points_are_the_cloud_s_own_in_the_voxels_kept(rng):
    config = _ur5()
    table = _table_top(0.007) + rng.uniform(-2e-3, 2e-3, (len(_table_top(0.007)), 3))
    cloud = Cloud.build(table, config.solver, config.initial_positions)
    points, starts = cloud.exact_arrays
    centres, _, header = cloud.kernel_arrays
    # Each exact point is one of the cloud's, within half a voxel's diagonal of a centre
    # kept; a voxel the robot's filter removed keeps none of its points.
    assert len(points) <= len(table) and starts[-1] == len(points)
    assert np.isin(points.view([('', float)] * 3), table.view([('', float)] * 3)).all()
    # Against the centres of a strip as wide as that around the point's x (sorted): the
    # same test as against every centre, without a 2 GB array of distances.
    ordered = centres[np.argsort(centres[:, 0])]
    reach = header[7] + 1e-12
    for point in points[::37]:
        low, high = np.searchsorted(ordered[:, 0], [point[0] - reach, point[0] + reach])
        assert low < high and np.linalg.norm(ordered[low:high] - point, axis=1).min() <= reach
    assert len(points) > len(centres)  # 0.7 cm apart: some voxels hold two or more
    for _ in range(300):
        spheres = np.column_stack([rng.uniform(-0.9, 0.9, (3, 3)) * [1, 1, 0.05],
                                   rng.uniform(0.0, 0.1, 3)])
        out = np.empty((len(points), 3))
        count = clouds.cloud_points_within(points, starts, header, spheres, 0.004, out)
        inside = np.any(np.linalg.norm(points[:, None] - spheres[None, :, :3], axis=2)
                        < spheres[None, :, 3] + 0.004, axis=1)
        assert count == inside.sum()
        assert sorted(map(tuple, out[:count])) == sorted(map(tuple, points[inside]))


@pytest.mark.parametrize('clearance', [0.0, 0.01, 0.03])
def test_a_point_touches_a_mesh_or_a_primitive_exactly_where_the_geometry_says(rng,
                                                                               clearance):
    from ik_node.core.kernel import points_touch_mesh, points_touch_primitive
    points = rng.uniform(-0.2, 0.2, (3000, 3))
    size = np.array([0.1, 0.2, 0.3])
    box = trimesh.creation.box(size)
    vertices = np.ascontiguousarray(box.vertices, dtype=float)
    faces = np.ascontiguousarray(box.faces, dtype=np.int64)
    # The truths by hand: a box's gap; a cylinder's radial and axial gaps; a sphere's.
    box_gap = np.linalg.norm(np.maximum(np.abs(points) - size / 2, 0.0), axis=1)
    radial = np.maximum(np.linalg.norm(points[:, :2], axis=1) - 0.05, 0.0)
    cylinder_gap = np.hypot(radial, np.maximum(np.abs(points[:, 2]) - 0.1, 0.0))
    sphere_gap = np.maximum(np.linalg.norm(points, axis=1) - 0.12, 0.0)
    for row, point in enumerate(points):
        one = point[None]
        expected = box_gap[row] <= 0.0 or box_gap[row] < clearance
        # The mesh answers by its nearest triangle and its winding number: the same.
        assert points_touch_mesh(vertices, faces, one, 1, clearance) == expected
        assert points_touch_primitive(0, size, one, 1, clearance) == expected
        assert points_touch_primitive(1, np.array([0.05, 0.2]), one, 1, clearance) == \
            (cylinder_gap[row] <= 0.0 or cylinder_gap[row] < clearance)
        assert points_touch_primitive(2, np.array([0.12]), one, 1, clearance) == \
            (sphere_gap[row] <= 0.0 or sphere_gap[row] < clearance)
    # Only the first ``count`` points are asked.
    inside = np.zeros((2, 3))
    assert not points_touch_mesh(vertices, faces, inside + 1.0, 2, clearance)
    assert points_touch_mesh(vertices, faces, inside, 1, clearance)
    assert not points_touch_mesh(vertices, faces, np.vstack([[1.0, 1.0, 1.0], [0, 0, 0]]), 1,
                                 clearance)


def test_a_shelf_seen_only_as_a_cloud_is_decided_by_the_links_own_meshes():
    from ik_node.core.collision import obstacle
    boxed = build_config(read_parameter_file(EXAMPLES / 'panda_shelf.yaml'),
                         base_dir=EXAMPLES)
    obstacles = boxed.solver.world.obstacles
    plain = boxed.with_world({})
    clouded = plain.with_cloud(Cloud.build(np.vstack([_box_faces(item) for item in obstacles]),
                                           plain.solver)).solver
    # The same boxes 2 mm smaller on every side: a configuration in them is one whose links
    # go more than 2 mm into the shelf, deeper than a 1 cm sampling can hide.
    shrunk = Solver(boxed.chain, boxed.solver.settings, boxed.solver.collision, World([
        obstacle(item.name, 'box', item.pose[:3, 3], matrix_to_quaternion(item.pose[:3, :3]),
                 np.asarray(item.size) - 0.004) for item in obstacles]))
    rng = np.random.default_rng(3)
    draws = boxed.chain.random_configurations(rng, 12_000)
    tool = forward_kinematics(boxed.chain, draws)[:, :3, 3]
    near = draws[np.all((tool >= [0.52, -0.43, 0.17]) & (tool <= [0.98, 0.43, 0.63]),
                        axis=1)][:250]
    assert len(near) >= 200
    free = np.array([boxed.solver.exactly_free(q) for q in near])
    deep = np.array([not shrunk.exactly_free(q) for q in near])
    by_cloud = np.array([clouded.exactly_free(q) for q in near])
    assert free.sum() >= 40 and deep.sum() >= 100
    # Every configuration free of the boxes is free of their cloud (the spheres alone
    # refused a sixth of them), and every one in them collides with it: deep in them, and
    # grazing them (the cloud's margin, CLOUD_MARGIN).
    assert np.all(by_cloud[free]) and not np.any(by_cloud[deep])
    assert not np.any(by_cloud[~free])


def test_a_too_fine_resolution_and_a_bad_shape_are_refused():
    solver = _ur5().solver
    with pytest.raises(CollisionError, match='too fine'):
        Cloud.build(np.zeros((1, 3)), solver, resolution=1e-4)
    with pytest.raises(CollisionError, match=r'\(N, 3\)'):
        Cloud.build(np.zeros((5, 2)), solver)


def _free_goals(solver, rng, count):
    chain, goals = solver.chain, []
    while len(goals) < count:
        q = chain.random_configurations(rng, 1)[0]
        if solver.exactly_free(q):
            tool = forward_kinematics(chain, q)
            goals.append((tool[:3, 3], matrix_to_quaternion(tool[:3, :3])))
    return goals, chain.random_configurations(rng, count)


def test_the_table_as_a_cloud_answers_free_goals_and_none_into_the_table(rng):
    boxed = _ur5('ur5_table.yaml').solver  # the table as a box: the exact truth
    plain = Solver(boxed.chain, boxed.settings, boxed.collision)
    cloud = Cloud.build(_table_top(0.01), plain, boxed.chain.middle_configuration())
    assert len(cloud.points) > 35_000
    clouded = Solver(boxed.chain, boxed.settings, boxed.collision, World([], cloud))
    goals, seeds = _free_goals(boxed, rng, 100)
    answers = [clouded.solve(position, quaternion, seed)
               for (position, quaternion), seed in zip(goals, seeds)]
    answered = [answer for answer in answers if answer.converged]
    assert len(answered) >= 99
    assert all(boxed.exactly_free(answer.positions) for answer in answered)
    # Under the table top every answer meets the cloud, and the status names it.
    below = clouded.solve([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0])
    assert not below.converged and below.reason == 'collision'
    assert below.contact[1] == 'collision_cloud'


def test_a_cloud_file_of_each_format_is_read_and_a_wrong_one_refused(tmp_path, rng):
    points = rng.uniform(-1.0, 1.0, (200, 3))
    np.save(tmp_path / 'cloud.npy', points)
    trimesh.PointCloud(points).export(str(tmp_path / 'cloud.ply'))
    header = ('# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\n'
              'COUNT 1 1 1 1\nWIDTH 200\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 200\n')
    rows = '\n'.join(f'{x!r} {y!r} {z!r} 0' for x, y, z in points.tolist())
    (tmp_path / 'ascii.pcd').write_text(header + 'DATA ascii\n' + rows + '\n')
    record = np.zeros(200, dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('rgb', '<u4')])
    record['x'], record['y'], record['z'] = points.T
    (tmp_path / 'binary.pcd').write_bytes((header + 'DATA binary\n').encode() +
                                          record.tobytes())
    for name, tolerance in (('cloud.npy', 0.0), ('cloud.ply', 1e-6), ('ascii.pcd', 0.0),
                            ('binary.pcd', 1e-6)):
        read = read_cloud_file(tmp_path / name)
        assert read.shape == (200, 3) and np.allclose(read, points, atol=tolerance), name
    np.save(tmp_path / 'flat.npy', points[:, :2])
    for name, words in (('flat.npy', 'N x 3'), ('missing.npy', 'not a file')):
        with pytest.raises(CloudError, match=words):
            read_cloud_file(tmp_path / name)
    (tmp_path / 'cloud.xyz').write_text('0 0 0\n')
    with pytest.raises(CloudError, match='.ply, .pcd or .npy'):
        read_cloud_file(tmp_path / 'cloud.xyz')
    (tmp_path / 'short.pcd').write_bytes((header + 'DATA binary\n').encode() + b'\0' * 10)
    with pytest.raises(CloudError, match='less data'):
        read_cloud_file(tmp_path / 'short.pcd')


def test_the_offline_parameters_take_a_cloud_file(tmp_path):
    np.save(tmp_path / 'table.npy', _table_top(0.01))
    config = _ur5(collision_cloud_file=str(tmp_path / 'table.npy'))
    assert config.collision_check == 'self+world' and len(config.cloud.points) > 35_000
    below = config.solver.solve([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0])
    assert below.reason == 'collision' and below.contact[1] == 'collision_cloud'
    assert config.solver.solve([0.4, 0.1, 0.3], [1.0, 0.0, 0.0, 0.0]).converged


def test_the_offline_command_avoids_a_cloud_file_and_refuses_a_bad_one(tmp_path):
    import subprocess
    import sys
    np.save(tmp_path / 'table.npy', _table_top(0.01))
    line = f'    collision_cloud_file: {tmp_path}/table.npy\n'
    text = (EXAMPLES / 'ur5.yaml').read_text().replace('ros__parameters:\n',
                                                       'ros__parameters:\n' + line, 1)
    params = tmp_path / 'ur5_cloud.yaml'
    params.write_text(text.replace('package://ik_node/', f'{EXAMPLES.parent}/'))
    goals = tmp_path / 'goals.csv'
    goals.write_text('x,y,z,qx,qy,qz,qw\n0.4,0.1,-0.05,1,0,0,0\n0.4,0.1,0.3,1,0,0,0\n')

    def solve(parameters):
        return subprocess.run([sys.executable, '-m', 'ik_node', 'solve', '--params',
                               str(parameters), '--goals', str(goals)], capture_output=True,
                              text=True, timeout=300, cwd=tmp_path)
    done = solve(params)
    rows = done.stdout.strip().splitlines()
    assert len(rows) == 3, done.stderr
    assert rows[1].startswith('false,') and rows[2].startswith('true,'), done.stdout
    (tmp_path / 'table.npy').write_bytes(b'not numpy')
    done = solve(params)
    assert done.returncode == 2 and 'collision cloud file' in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def _box_faces(item, spacing=0.01):
    """Return points on every face of a box obstacle, ``spacing`` apart, in the base frame."""
    half = 0.5 * np.asarray(item.size, dtype=float)
    faces = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        u, v = np.meshgrid(*[np.arange(-half[k], half[k] + 1e-9, spacing) for k in others])
        for side in (-1.0, 1.0):
            face = np.zeros((u.size, 3))
            face[:, others[0]], face[:, others[1]] = u.ravel(), v.ravel()
            face[:, axis] = side * half[axis]
            faces.append(face)
    local = np.vstack(faces)
    return local @ item.pose[:3, :3].T + item.pose[:3, 3]
