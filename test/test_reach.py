"""Reachability maps: the grid, the orientations, the index, the file, the picture, bad input."""

import os
from pathlib import Path
import select
import signal
import subprocess
import sys
import time

from conftest import build_chain, EXAMPLES, free_configurations
from ik_node.cli import main
from ik_node.core import forward_kinematics, matrix_to_quaternion, quaternion_to_matrix
from ik_node.core.errors import MapError
from ik_node.core.reach import chain_reach, map_solver, plan_map, solve_chunk, \
    tool_orientations
from ik_node.params import build_config, read_parameter_file
import numba
import numpy as np
import pytest

h5py = pytest.importorskip('h5py')

WITHOUT_MAPS = Path(__file__).resolve().parent / 'without_maps'


def _config(name):
    return build_config(read_parameter_file(EXAMPLES / name), base_dir=EXAMPLES)


def _reach(*args):
    return subprocess.run([sys.executable, '-m', 'ik_node', 'reach', *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize('count, directions', [(1, 1), (12, 12), (50, 25), (200, 50)])
def test_orientations_are_unit_spread_and_turned(count, directions):
    quaternions = tool_orientations(count)
    assert quaternions.shape == (count, 4)
    assert np.allclose(np.linalg.norm(quaternions, axis=1), 1.0)
    frames = quaternion_to_matrix(quaternions)
    approach = frames[:, :, 2]
    turns = count // directions
    # The turns of a direction share its z axis and are spaced evenly about it.
    assert np.allclose(approach.reshape(directions, turns, 3),
                       approach[::turns][:, None, :])
    if turns > 1:
        x_axes = frames[:, :, 0].reshape(directions, turns, 3)
        cosines = np.sum(x_axes[:, 0] * x_axes[:, 1], axis=1)
        assert np.allclose(cosines, np.cos(2 * np.pi / turns))
    if directions >= 12:
        # Spread over the sphere: mean near zero, no two directions alike.
        unique = approach[::turns]
        assert np.linalg.norm(unique.mean(axis=0)) < 0.05
        angles = np.arccos(np.clip(unique @ unique.T, -1, 1)) + np.eye(directions) * 9
        assert angles.min() > 0.5 * np.sqrt(4 * np.pi / directions)


@pytest.mark.parametrize('name', ['panda', 'ur5'])
def test_the_reach_ball_holds_every_tool_position(name, rng):
    chain = build_chain(name)
    centre, radius = chain_reach(chain)
    tool = forward_kinematics(chain, chain.random_configurations(rng, 5000))[:, :3, 3]
    distances = np.linalg.norm(tool - centre, axis=1)
    assert distances.max() <= radius
    assert distances.max() > 0.75 * radius


def test_the_plan_takes_every_voxel_within_reach_and_no_other():
    chain = build_chain('ur5')
    plan = plan_map(chain, 0.2, 6)
    centre, radius = chain_reach(chain)
    grid = np.stack(np.meshgrid(*(np.arange(n) for n in plan.shape), indexing='ij'),
                    axis=-1).reshape(-1, 3)
    inside = np.linalg.norm(plan.centres(grid) - centre, axis=1) <= radius
    expected = {tuple(cell) for cell in grid[inside]}
    planned = plan.voxel_indices(0, plan.voxel_count)
    assert {tuple(cell) for cell in planned} == expected
    assert len(planned) == len(expected) == plan.voxel_count
    assert plan.pose_count == 6 * plan.voxel_count
    # The chunks cut the voxels into consecutive ranges, each pose once.
    ranges = [plan.chunk_range(index) for index in range(plan.chunk_count)]
    assert ranges[0][0] == 0 and ranges[-1][1] == plan.voxel_count
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    positions, quaternions = plan.chunk_poses(0)
    assert len(positions) == 6 * (ranges[0][1] - ranges[0][0])
    assert np.allclose(quaternions[:6], plan.orientations)


def test_an_extent_bounds_the_grid():
    plan = plan_map(build_chain('ur5'), 0.1, 4, extent=(0.0, 0.5, -0.2, 0.2, 0.0, 0.3))
    assert plan.shape == (5, 4, 3)
    centres = plan.centres(plan.voxel_indices(0, plan.voxel_count))
    assert centres.min(axis=0) == pytest.approx([0.05, -0.15, 0.05])
    assert centres.max(axis=0) == pytest.approx([0.45, 0.15, 0.25])


@pytest.mark.parametrize('resolution, orientations, extent, words', [
    (0.0, 50, None, 'resolution must be a finite number > 0'),
    (-0.05, 50, None, 'resolution must be a finite number > 0'),
    (float('nan'), 50, None, 'resolution must be a finite number > 0'),
    (0.001, 50, None, 'poses; the limit is 1e+09'),
    (1e-9, 50, None, 'poses; the limit is 1e+09'),
    (0.05, 0, None, 'orientations must be an integer within 1 .. 10000'),
    (0.05, 10001, None, 'orientations must be an integer within 1 .. 10000'),
    (0.05, 50, (0, 0, -1, 1, -1, 1), 'x min 0 must be below x max 0'),
    (0.05, 50, (0, 1, -1, 1, 2, 1), 'z min 2 must be below z max 1'),
    (0.05, 50, (0, 1, 2), 'extent must be 6 finite numbers'),
    (0.01, 1, (0, 800, 0, 800, 0, 0.01), 'columns of voxels; the limit is 1e+07'),
])
def test_bad_map_requests_are_refused(resolution, orientations, extent, words):
    with pytest.raises(MapError, match=words.replace('+', r'\+').replace('.', r'\.')):
        plan_map(build_chain('ur5'), resolution, orientations, extent)


def test_a_planar_chain_has_no_map():
    with pytest.raises(MapError, match='planar'):
        plan_map(build_chain('planar3'), 0.1, 4)


def test_a_chunk_is_the_same_on_any_number_of_threads():
    config = _config('ur5.yaml')
    solver = map_solver(config.solver, 0)
    plan = plan_map(config.chain, 0.1, 12)
    chunk = plan.chunk_count // 2
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        alone = solve_chunk(solver, plan, chunk)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        together = solve_chunk(solver, plan, chunk)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(alone, together)
    assert 0.05 < alone.mean() < 0.95


def test_neighbour_seeding_finds_what_many_restarts_find(rng):
    # The truth of a chunk: the same poses, each with the parameter file's 100 restarts.
    config = _config('panda.yaml')
    plan = plan_map(config.chain, 0.1, 12)
    chunk = plan.chunk_count // 2
    reached = solve_chunk(map_solver(config.solver, 0), plan, chunk)
    positions, quaternions = plan.chunk_poses(chunk)
    thorough = map_solver(config.solver, 100).solve_batch(
        positions, quaternions, config.chain.random_configurations(rng, len(positions)))
    # Next to nothing reached that a thorough solve cannot reach (one pose in 4,000 of
    # this chunk, since the sphere fit of version 4), and most of what it can.
    assert np.sum(reached & ~thorough.converged) <= 0.001 * reached.sum()
    assert reached.sum() >= 0.93 * thorough.converged.sum()


def _read(path):
    with h5py.File(path, 'r') as stream:
        return (stream['Spheres/sphere_dataset'][()], stream['Poses/poses_dataset'][()],
                dict(stream['Spheres/sphere_dataset'].attrs), dict(stream.attrs))


def test_a_map_file_in_reuleaux_layout_with_a_picture(tmp_path, capsys):
    out, picture = tmp_path / 'ur5.h5', tmp_path / 'ur5.png'
    assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.12',
                 '--orientations', '12', '--out', str(out), '--plot', str(picture)]) == 0
    summary = capsys.readouterr().err
    assert summary.startswith('reach: ') and 'poses/s' in summary and '% reached' in summary
    spheres, poses, sphere_attributes, attributes = _read(out)
    assert spheres.dtype == np.float64 and spheres.shape[1] == 4
    assert poses.dtype == np.float32 and poses.shape[1] == 10
    assert sphere_attributes['Resolution'] == np.float32(0.12)
    for name in ('base_frame', 'tool_frame', 'chain', 'settings', 'ik_node_version',
                 'orientations', 'grid_origin', 'grid_shape', 'collision_check'):
        assert name in attributes
    assert attributes['base_frame'] == 'base_link' and attributes['tool_frame'] == 'tool0'
    # Each voxel's index is 100 x its reached poses / 12, and every pose row lies in a
    # listed voxel with a unit quaternion.
    assert np.all((spheres[:, 3] > 0) & (spheres[:, 3] <= 100))
    counts = {tuple(np.round(c, 4)): 0 for c in spheres[:, :3]}
    for centre in np.round(poses[:, :3].astype(float), 4):
        counts[tuple(centre)] += 1
    assert np.allclose(np.array(list(counts.values())) * 100 / 12, spheres[:, 3])
    assert np.allclose(poses[:, :3], poses[:, 3:6])
    assert np.allclose(np.linalg.norm(poses[:, 6:], axis=1), 1.0, atol=1e-6)
    assert picture.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['ur5.h5', 'ur5.png']


def test_every_reached_pose_is_reached_by_the_answer_of_a_solve():
    # Forward kinematics of an independent solve of each listed pose puts the tool there.
    out = Path(os.environ.get('TMPDIR', '/tmp')) / f'ik_node_reach_{os.getpid()}.h5'
    try:
        assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.2',
                     '--orientations', '6', '--quiet', '--out', str(out)]) == 0
        _, poses, _, _ = _read(out)
    finally:
        out.unlink(missing_ok=True)
    config = _config('ur5.yaml')
    sample = poses[::max(1, len(poses) // 200)].astype(float)
    result = map_solver(config.solver, 100).solve_batch(sample[:, 3:6], sample[:, 6:])
    assert result.converged.mean() > 0.99
    tool = forward_kinematics(config.chain, result.positions[result.converged])
    assert np.allclose(tool[:, :3, 3], sample[result.converged, 3:6], atol=1e-4)


def test_the_map_says_where_random_configurations_put_the_tool(tmp_path, rng):
    out = tmp_path / 'ur5.h5'
    assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.1',
                 '--orientations', '12', '--quiet', '--out', str(out)]) == 0
    spheres, _, _, attributes = _read(out)
    chain, configurations = free_configurations(EXAMPLES / 'ur5.yaml', rng, 500)
    tool = forward_kinematics(chain, configurations)[:, :3, 3]
    origin, resolution = attributes['grid_origin'], attributes['resolution']
    reached = {tuple(c) for c in np.floor((spheres[:, :3] - origin) / resolution).astype(int)}
    cells = np.floor((tool - origin) / resolution).astype(int)
    share = np.mean([tuple(cell) in reached for cell in cells])
    assert share > 0.9


def test_the_same_file_and_settings_give_the_same_map(tmp_path):
    maps = []
    for name in ('a.h5', 'b.h5'):
        assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.2',
                     '--orientations', '8', '--quiet', '--out', str(tmp_path / name)]) == 0
        maps.append(_read(tmp_path / name))
    for first, second in zip(*maps):
        if isinstance(first, dict):
            assert first.keys() == second.keys()
            assert all(np.array_equal(first[k], second[k]) for k in first)
        else:
            assert np.array_equal(first, second)


def test_one_thread_and_every_thread_give_the_same_map_file(tmp_path):
    maps = []
    for threads in ('1', str(numba.config.NUMBA_NUM_THREADS)):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        out = tmp_path / f'{threads}.h5'
        done = subprocess.run([sys.executable, '-m', 'ik_node', 'reach', '--params',
                               str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.15',
                               '--orientations', '8', '--out', str(out)],
                              capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0 and f'({threads} threads)' in done.stderr, done.stderr
        maps.append(_read(out))
    assert maps[0][0].tobytes() == maps[1][0].tobytes()
    assert maps[0][1].tobytes() == maps[1][1].tobytes()


def _args(tmp_path, **changes):
    values = {'--params': str(EXAMPLES / 'ur5.yaml'), '--resolution': '0.1',
              '--orientations': '12', '--out': str(tmp_path / 'm.h5')}
    values.update(changes)
    return [word for key, value in values.items() for word in (key, *value.split())]


@pytest.mark.parametrize('changes, words', [
    ({'--resolution': '0'}, 'resolution must be a finite number > 0'),
    ({'--resolution': '-1'}, 'resolution must be a finite number > 0'),
    ({'--resolution': 'nan'}, 'resolution must be a finite number > 0'),
    ({'--resolution': '0.0005'}, 'poses; the limit is 1e+09'),
    ({'--extent': '0 0 -1 1 -1 1'}, 'x min 0 must be below x max 0'),
    ({'--extent': '0 1 -1 1'}, '--extent takes auto or 6 numbers'),
    ({'--orientations': '0'}, 'orientations must be an integer within 1 .. 10000'),
    ({'--orientations': '10001'}, 'orientations must be an integer within 1 .. 10000'),
    ({'--out': str(EXAMPLES / 'ur5.yaml')}, 'is the --params file'),
    ({'--out': '/nonexistent-folder/m.h5'}, 'the folder /nonexistent-folder does not exist'),
    ({'--plot': '/nonexistent-folder/m.png'}, 'the folder /nonexistent-folder does not'),
    ({'--restarts': '-1'}, '--restarts must be within 0 .. 1000'),
])
def test_bad_reach_input_is_one_line_and_exit_2(tmp_path, changes, words):
    done = _reach(*_args(tmp_path, **changes))
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason='root writes into read-only folders')
def test_an_output_folder_that_is_not_writable_is_refused_before_any_work(tmp_path):
    folder = tmp_path / 'locked'
    folder.mkdir()
    folder.chmod(0o500)
    try:
        done = _reach(*_args(tmp_path, **{'--out': str(folder / 'm.h5')}))
    finally:
        folder.chmod(0o700)
    assert done.returncode == 2 and 'is not writable' in done.stderr


def test_ctrl_c_stops_at_once_and_leaves_no_file(tmp_path):
    out = tmp_path / 'panda.h5'
    process = subprocess.Popen(
        [sys.executable, '-m', 'ik_node', 'reach', '--params', str(EXAMPLES / 'panda.yaml'),
         '--resolution', '0.03', '--out', str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob('.*.partial')) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob('.*.partial')), 'the map never started'
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    asked = time.monotonic()
    _, errors = process.communicate(timeout=30)
    # Within a second on a quiet machine; the bound is loose for a loaded one.
    assert time.monotonic() - asked < 10.0
    assert process.returncode == 130 and 'interrupted' in errors
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('content, words', [
    (b'not an hdf5 file at all\n' * 10, 'not a readable HDF5 file'),
    (None, 'without /Spheres/sphere_dataset'),
])
def test_a_corrupt_or_foreign_file_gets_one_line_from_the_markers(tmp_path, content, words):
    path = tmp_path / 'bad.h5'
    if content is None:
        with h5py.File(path, 'w') as stream:
            stream['something/else'] = np.zeros(3)
    else:
        path.write_bytes(content)
    for command in ([sys.executable, '-m', 'ik_node', 'markers', str(path)],
                    [str(Path(sys.executable).with_name('reach_markers')), str(path)]):
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], done.stderr


def test_a_truncated_map_file_gets_one_line_too(tmp_path):
    good = tmp_path / 'good.h5'
    assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.2',
                 '--orientations', '4', '--quiet', '--out', str(good)]) == 0
    bad = tmp_path / 'bad.h5'
    bad.write_bytes(good.read_bytes()[:2000])
    done = subprocess.run([sys.executable, '-m', 'ik_node', 'markers', str(bad)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_node_and_the_commands_run_without_the_maps_extras(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(WITHOUT_MAPS), os.environ.get('PYTHONPATH', '')]))
    probe = subprocess.run(
        [sys.executable, '-c', 'import sys, ik_node.node, ik_node.cli, ik_node.client\n'
         'import ik_node.core.reach, ik_node.conversions\n'
         'hidden = ("h5py", "matplotlib", "dask", "distributed")\n'
         'assert not [m for m in sys.modules if m.split(".")[0] in hidden]\n'
         'try:\n    import h5py\nexcept ImportError:\n    print("hidden")'],
        capture_output=True, text=True, env=env, timeout=120)
    assert probe.returncode == 0 and probe.stdout.strip() == 'hidden', probe.stderr
    solved = subprocess.run(
        [sys.executable, '-m', 'ik_node', 'solve', '--params', str(EXAMPLES / 'planar3.yaml'),
         '--goals', str(EXAMPLES / 'goals_planar3.csv')], capture_output=True, text=True,
        env=env, timeout=120)
    assert solved.returncode == 0, solved.stderr
    refused = subprocess.run(
        [sys.executable, '-m', 'ik_node', 'reach', '--params', str(EXAMPLES / 'ur5.yaml'),
         '--out', str(tmp_path / 'm.h5')], capture_output=True, text=True, env=env, timeout=120)
    assert refused.returncode == 2
    assert refused.stderr.strip() == ('ik_node reach: error: reachability maps need h5py: pip '
                                      "install 'ik_node[maps]'")


def test_the_version_is_the_package_version():
    import ik_node
    text = (Path(__file__).resolve().parent.parent / 'package.xml').read_text()
    assert f'<version>{ik_node.__version__}</version>' in text


def test_a_pose_from_the_file_matches_its_orientation_sample(tmp_path):
    out = tmp_path / 'm.h5'
    assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.2',
                 '--orientations', '6', '--quiet', '--out', str(out)]) == 0
    _, poses, _, _ = _read(out)
    samples = tool_orientations(6)
    nearest = np.max(np.abs(poses[:, 6:].astype(float) @ samples.T), axis=1)
    assert np.allclose(nearest, 1.0, atol=1e-6)
    assert matrix_to_quaternion(quaternion_to_matrix(samples)) == pytest.approx(samples)


def test_reach_markers_publishes_the_map_latched_for_rviz(ros_node, tmp_path):
    from conftest import spin_until
    from ik_node.node.topics import latched_qos
    from visualization_msgs.msg import Marker, MarkerArray
    out = tmp_path / 'm.h5'
    assert main(['reach', '--params', str(EXAMPLES / 'ur5.yaml'), '--resolution', '0.15',
                 '--orientations', '6', '--quiet', '--out', str(out)]) == 0
    spheres, _, _, _ = _read(out)
    process = subprocess.Popen([str(Path(sys.executable).with_name('reach_markers')), str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        # Subscribe only once it has published (it says so): transient local hands over
        # what came before.
        said = ''
        deadline = time.monotonic() + 60
        while 'published' not in said and process.poll() is None and \
                time.monotonic() < deadline:
            if select.select([process.stderr], [], [], 0.1)[0]:
                said += process.stderr.readline()
        assert 'published' in said, said
        received = []
        subscription = ros_node.create_subscription(MarkerArray, 'reachability',
                                                    received.append, latched_qos())
        assert spin_until(ros_node, lambda: received, 30.0), 'no markers arrived'
        ros_node.destroy_subscription(subscription)
    finally:
        process.send_signal(signal.SIGINT)
        _, errors = process.communicate(timeout=30)
    assert process.returncode == 0, errors
    clear, cubes = received[0].markers
    assert clear.action == Marker.DELETEALL
    assert cubes.type == Marker.CUBE_LIST and cubes.header.frame_id == 'base_link'
    assert len(cubes.points) == len(cubes.colors) == len(spheres)
    assert cubes.scale.x == pytest.approx(0.9 * 0.15)
    points = np.array([[p.x, p.y, p.z] for p in cubes.points])
    assert np.allclose(points, spheres[:, :3])
    # Viridis: the best voxels yellow (much red, little blue), the worst violet.
    reds = np.array([c.r for c in cubes.colors])
    assert reds[np.argmax(spheres[:, 3])] > reds[np.argmin(spheres[:, 3])]


def test_the_node_starts_and_serves_without_the_maps_extras(start_node, monkeypatch):
    monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
        [str(WITHOUT_MAPS), os.environ.get('PYTHONPATH', '')]))
    _, client = start_node('-p', 'link_lengths:=[1.0, 1.0, 1.0]')
    answer = client.solve([1.5, 1.0, 0.0], timeout=30.0)
    assert answer.converged


def test_nearest_orientations_in_blocks_equal_the_whole_matrix():
    from ik_node.core.reach import nearest_orientations
    quaternions = tool_orientations(300)
    similarity = np.abs(quaternions @ quaternions.T)
    np.fill_diagonal(similarity, -1.0)
    expected = np.argsort(-similarity, axis=1, kind='stable')[:, :4]
    assert np.array_equal(nearest_orientations(quaternions, block=64), expected)
    assert nearest_orientations(tool_orientations(1)).shape == (1, 0)


def test_the_picture_may_not_replace_the_map(tmp_path):
    done = _reach(*_args(tmp_path, **{'--plot': str(tmp_path / 'm.h5')}))
    assert done.returncode == 2 and '--plot and --out name the same file' in done.stderr
