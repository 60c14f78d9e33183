"""The same maps and goal files on a Dask cluster: bit for bit the local answers."""

import os
from pathlib import Path
import subprocess
import sys
import time

from conftest import EXAMPLES, free_configurations
from ik_node.core import forward_kinematics, matrix_to_quaternion
import numpy as np
import pytest

distributed = pytest.importorskip('distributed')
h5py = pytest.importorskip('h5py')

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope='module')
def cluster():
    """Two worker processes of one thread each, as ``dask worker --nthreads 1`` starts."""
    local = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=None)
    yield local
    local.close()


def _command(*args, env=None):
    return subprocess.run([sys.executable, '-m', 'ik_node', *map(str, args)],
                          capture_output=True, text=True, timeout=300, env=env)


def _unhurried(tmp_path, name):
    """
    Return a copy of an example's parameter file with a time budget that never binds.

    Bit for bit holds where no solve runs out of time: on a machine busy with other
    suites, a thread held off the core for the 50 ms of panda.yaml's budget gave one of
    3000 answers another last digit.
    """
    import yaml
    from ik_node.params import read_parameter_file
    values = dict(read_parameter_file(EXAMPLES / name), timeout=5.0)
    path = tmp_path / name
    path.write_text(yaml.safe_dump({'ik_node': {'ros__parameters': values}}))
    return path


def _datasets(path):
    with h5py.File(path, 'r') as stream:
        return [stream[name][()] for name in ('Spheres/sphere_dataset', 'Poses/poses_dataset')], \
            dict(stream.attrs)


def test_a_map_on_the_cluster_equals_the_local_map_bit_for_bit(cluster, tmp_path):
    common = ('reach', '--params', _unhurried(tmp_path, 'ur5.yaml'), '--resolution', '0.1',
              '--orientations', '12')
    local = _command(*common, '--out', tmp_path / 'local.h5')
    assert local.returncode == 0, local.stderr
    # The scheduler's address from the environment, as --scheduler's default.
    env = dict(os.environ, DASK_SCHEDULER_ADDRESS=cluster.scheduler_address)
    remote = _command(*common, '--out', tmp_path / 'dask.h5', env=env)
    assert remote.returncode == 0, remote.stderr
    assert f'Dask at {cluster.scheduler_address}' in remote.stderr
    (spheres, poses), attributes = _datasets(tmp_path / 'local.h5')
    (dask_spheres, dask_poses), dask_attributes = _datasets(tmp_path / 'dask.h5')
    assert spheres.tobytes() == dask_spheres.tobytes() and len(spheres) > 100
    assert poses.tobytes() == dask_poses.tobytes()
    assert attributes.keys() == dask_attributes.keys()
    assert all(np.array_equal(attributes[k], dask_attributes[k]) for k in attributes)


def test_a_goal_file_on_the_cluster_gives_the_local_output_byte_for_byte(
        cluster, tmp_path, rng):
    chain, configurations = free_configurations(EXAMPLES / 'panda.yaml', rng, 3000)
    tool = forward_kinematics(chain, configurations)
    goals = tmp_path / 'goals.csv'
    rows = np.hstack([tool[:, :3, 3], matrix_to_quaternion(tool[:, :3, :3])]).tolist()
    body = ''.join(','.join(map(repr, row)) + '\n' for row in rows)
    goals.write_text('x,y,z,qx,qy,qz,qw\n' + body)
    common = ('solve', '--params', _unhurried(tmp_path, 'panda.yaml'), '--goals', goals,
              '--batch-size', 500)
    local = _command(*common, '--out', tmp_path / 'local.csv')
    remote = _command(*common, '--out', tmp_path / 'dask.csv', '--scheduler',
                      cluster.scheduler_address)
    assert local.returncode == remote.returncode == 0, local.stderr + remote.stderr
    assert (tmp_path / 'local.csv').read_bytes() == (tmp_path / 'dask.csv').read_bytes()
    assert (tmp_path / 'local.csv').read_text().count('\ntrue,') == 3000


def test_a_bad_row_on_the_cluster_is_reported_after_the_rows_before_it(cluster, tmp_path):
    goals = tmp_path / 'goals.csv'
    goals.write_text('x,y\n' + '1.0,1.0\n' * 7 + '1.0,oops\n')
    common = ('solve', '--params', EXAMPLES / 'planar3.yaml', '--goals', goals,
              '--batch-size', 3)
    local = _command(*common)
    remote = _command(*common, '--scheduler', cluster.scheduler_address)
    assert local.returncode == remote.returncode == 2
    # The header and the two whole blocks before the block of the bad row.
    assert local.stdout == remote.stdout and local.stdout.count('\n') == 7
    assert 'data row 8 must hold 2 numbers' in remote.stderr


def test_an_unreachable_scheduler_fails_fast_with_one_line(tmp_path):
    started = time.monotonic()
    done = _command('reach', '--params', EXAMPLES / 'ur5.yaml', '--out', tmp_path / 'm.h5',
                    '--scheduler', 'tcp://127.0.0.1:9')
    # ik_node waits CONNECT_TIMEOUT (5 s), not dask's 30 s; the rest is Python and Dask
    # starting, slower on a busy machine.
    assert time.monotonic() - started < 20.0
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'cannot reach the Dask scheduler at tcp://127.0.0.1:9' in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_a_worker_without_ik_node_is_a_clear_error_not_a_hang(tmp_path):
    scheduler = distributed.LocalCluster(n_workers=0, dashboard_address=None)
    # A worker whose Python cannot import ik_node, as on a machine without it.
    blocker = tmp_path / 'block_ik_node.py'
    blocker.write_text(
        'import sys\n'
        'class _Refuse:\n'
        '    def find_spec(self, name, path=None, target=None):\n'
        '        if name.split(".")[0] == "ik_node":\n'
        '            raise ModuleNotFoundError(f"No module named {name!r}")\n'
        'for name in [m for m in sys.modules if m.split(".")[0] == "ik_node"]:\n'
        '    del sys.modules[name]\n'
        'sys.meta_path.insert(0, _Refuse())\n')
    worker = subprocess.Popen(
        [sys.executable, '-m', 'distributed.cli.dask_worker', scheduler.scheduler_address,
         '--nthreads', '1', '--no-nanny', '--preload', str(blocker)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with distributed.Client(scheduler.scheduler_address) as client:
            client.wait_for_workers(1, timeout=60)
        done = _command('reach', '--params', EXAMPLES / 'ur5.yaml', '--resolution', '0.2',
                        '--out', tmp_path / 'm.h5', '--scheduler', scheduler.scheduler_address)
    finally:
        worker.kill()
        worker.wait()
        scheduler.close()
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and 'cannot import ik_node' in lines[0], done.stderr
    assert 'install ik_node on every worker' in lines[0]
    assert not (tmp_path / 'm.h5').exists()


def test_a_placement_map_on_the_cluster_equals_the_local_one(cluster, tmp_path):
    from ik_node.core.place import reach_table
    from ik_node.params import build_config, read_parameter_file
    from ik_node.placing import _cluster_chunks
    config = build_config(read_parameter_file(EXAMPLES / 'ur5.yaml'), base_dir=EXAMPLES)
    _, local, _ = reach_table(config.solver, tmp_path / 'local', resolution=0.25,
                              orientations=6)
    _, remote, cached = reach_table(config.solver, tmp_path / 'remote', resolution=0.25,
                                    orientations=6,
                                    chunks=_cluster_chunks(cluster.scheduler_address))
    assert not cached and local.any() and np.array_equal(local, remote)
