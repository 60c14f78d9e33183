"""The ROS-native path: colcon build, then the lookup ``ros2 run ik_node ik_node`` does."""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import sysconfig

from conftest import spin_until
from ik_node.client import IKClient
from ik_node.core import chain_from_urdf_file, forward_kinematics, matrix_to_quaternion
import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.build, pytest.mark.ros]


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
    """Build the package with colcon into a fresh install space; return its path."""
    colcon = shutil.which('colcon') or str(Path(sys.executable).with_name('colcon'))
    if not Path(colcon).exists():
        pytest.skip('colcon is not installed (pip install colcon-common-extensions)')
    workspace = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get('AMENT_PREFIX_PATH', sys.prefix))
    done = subprocess.run([colcon, 'build', '--base-paths', str(ROOT), '--build-base',
                           str(workspace / 'build'), '--install-base',
                           str(workspace / 'install')],
                          cwd=workspace, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    return workspace / 'install'


def _sourced_env(install):
    """Return the environment ``source install/setup.bash`` would give."""
    site = Path(sysconfig.get_path('purelib', vars={'base': str(install / 'ik_node')}))
    prefixes = [str(install / 'ik_node'), os.environ.get('AMENT_PREFIX_PATH', sys.prefix)]
    return dict(os.environ, AMENT_PREFIX_PATH=os.pathsep.join(prefixes),
                PYTHONPATH=os.pathsep.join([str(site), os.environ.get('PYTHONPATH', '')]))


def test_colcon_install_is_where_ros2_run_looks(colcon_install):
    env = _sourced_env(colcon_install)
    lookup = subprocess.run(
        [sys.executable, '-c', 'from ament_index_python.packages import get_package_prefix;'
         'print(get_package_prefix("ik_node"))'],
        env=env, capture_output=True, text=True, timeout=60)
    assert lookup.returncode == 0, lookup.stderr
    prefix = Path(lookup.stdout.strip())
    assert prefix == colcon_install / 'ik_node'
    for executable in ('ik_node', 'ik_request'):
        path = prefix / 'lib' / 'ik_node' / executable
        assert path.is_file() and os.access(path, os.X_OK), path
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'ik_node').exists()
    assert (prefix / 'share' / 'ik_node' / 'package.xml').exists()
    assert (prefix / 'share' / 'ik_node' / 'msg_examples' / 'panda.yaml').exists()


def test_colcon_build_shares_the_kernels_compiled_for_the_same_sources(colcon_install):
    from ik_node.core.kernel_cache import kernel_cache_directory
    env = _sourced_env(colcon_install)
    # From the install space, not the source tree, which python -m would find first.
    where = subprocess.run(
        [sys.executable, '-c', 'from ik_node.core import kernel_cache;'
         'print(kernel_cache.__file__); print(kernel_cache.kernel_cache_directory())'],
        env=env, cwd=colcon_install, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0, where.stderr
    module, directory = where.stdout.split()
    assert module.startswith(str(colcon_install))
    assert directory == str(kernel_cache_directory())
    warm = subprocess.run([sys.executable, '-m', 'ik_node', 'warm'], env=env,
                          cwd=colcon_install, capture_output=True, text=True, timeout=600)
    assert warm.returncode == 0 and 'loaded from the cache' in warm.stderr, warm.stderr


def test_installed_executable_serves_the_panda_through_package_urls(colcon_install, ros_node):
    env = _sourced_env(colcon_install)
    executable = colcon_install / 'ik_node' / 'lib' / 'ik_node' / 'ik_node'
    params = colcon_install / 'ik_node' / 'share' / 'ik_node' / 'msg_examples' / 'panda.yaml'
    process = subprocess.Popen([str(executable), '--ros-args', '--params-file', str(params)],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True)
    try:
        client = IKClient(ros_node)
        # A fresh install compiles its solver kernels once (30-60 s) before it opens its
        # topics; later starts load them from the cache.
        assert spin_until(ros_node, lambda: client.connected(pose=True) or
                          process.poll() is not None, 180), 'node did not come up'
        assert process.poll() is None, process.communicate()[0]
        chain = chain_from_urdf_file(ROOT / 'robots' / 'panda.urdf', 'panda_link0',
                                     'panda_hand')
        tool = forward_kinematics(chain, chain.middle_configuration() + 0.1)
        answer = client.solve(tool[:3, 3], matrix_to_quaternion(tool[:3, :3]), timeout=10.0)
        assert answer.converged, answer.status
    finally:
        process.terminate()
        output = process.communicate(timeout=10)[0]
    # The module it ran is the colcon-installed one, not the source tree.
    assert 'serving spatial chain panda_link0 -> panda_hand' in output
