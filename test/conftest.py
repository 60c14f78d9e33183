"""Shared fixtures: the test chains, built from files next to this one."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from ik_node.core import chain_from_urdf_file, link_vector_chain, planar_chain
import numpy as np
import pytest

ROBOTS = Path(__file__).resolve().parent.parent / 'robots'
PANDA_URDF = ROBOTS / 'panda.urdf'
UR5_URDF = ROBOTS / 'ur5_robot.urdf'


def mesh_arm_urdf(folder, mesh_paths, name='arm'):
    """
    Write a URDF: a serial arm whose link i has the mesh file ``mesh_paths[i]``.

    Joints alternate about z and y, 0.2 m apart; return its path and its tip link.
    """
    links, joints = ['<link name="base"/>'], []
    for index, path in enumerate(mesh_paths):
        links.append(f'<link name="link{index}"><collision><geometry><mesh '
                     f'filename="file://{path}"/></geometry></collision></link>')
        parent = 'base' if index == 0 else f'link{index - 1}'
        joints.append(f'<joint name="joint{index}" type="revolute"><parent link="{parent}"/>'
                      f'<child link="link{index}"/><origin xyz="0 0 {0.2 if index else 0}"/>'
                      f'<axis xyz="{"0 0 1" if index % 2 == 0 else "0 1 0"}"/>'
                      f'<limit lower="-2" upper="2" effort="1" velocity="1"/></joint>')
    urdf = Path(folder) / f'{name}.urdf'
    urdf.write_text(f'<robot name="{name}">' + ''.join(links + joints) + '</robot>')
    return urdf, f'link{len(mesh_paths) - 1}'


def build_chain(name):
    """Return one of the named test chains."""
    if name == 'planar2':
        return planar_chain([1.0, 0.5])
    if name == 'planar3':
        return planar_chain([1.0, 1.0, 1.0])
    if name == 'planar10':
        return planar_chain([0.3] * 10)
    if name == 'vectors3':
        return link_vector_chain([[1.0, 0.2], [0.5, -0.3], [0.4, 0.1]])
    if name == 'panda':
        return chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    if name == 'ur5':
        return chain_from_urdf_file(UR5_URDF, 'base_link', 'tool0')
    raise KeyError(name)


def free_configurations(params_file, rng, count):
    """
    Draw random in-limit configurations free in a parameter file's collision model.

    Goals made from them have an answer the node may give.

    :return: (chain, (count, dof) configurations)
    """
    from ik_node.params import build_config, read_parameter_file
    config = build_config(read_parameter_file(params_file), base_dir=params_file.parent)
    chain = config.chain
    found = []
    while len(found) < count:
        draws = chain.random_configurations(rng, count)
        found += [row for row, hit in zip(draws, config.solver.collisions(draws)) if hit is None]
    return chain, np.array(found[:count])


@pytest.fixture(scope='session', autouse=True)
def fitted_robots():
    """
    Fit the shipped robots' collision spheres once, before any test starts a node.

    A fit is cached on disk by content; on a fresh machine the first one takes tens of
    seconds, which a node started by a test with a start-up timeout must not spend.
    """
    from ik_node.params import build_config, read_parameter_file
    examples = Path(__file__).resolve().parent.parent / 'msg_examples'
    for name in ('panda.yaml', 'ur5.yaml'):
        build_config(read_parameter_file(examples / name), base_dir=examples)


PLANAR_CHAINS = ('planar2', 'planar3', 'planar10', 'vectors3')
SPATIAL_CHAINS = ('panda', 'ur5')
ALL_CHAINS = PLANAR_CHAINS + SPATIAL_CHAINS


@pytest.fixture(params=ALL_CHAINS)
def any_chain(request):
    """Each test chain in turn."""
    return build_chain(request.param)


@pytest.fixture
def rng():
    """Return a generator with a fixed seed, so every random case is reproducible."""
    return np.random.default_rng(20091)


# --- ROS: keep DDS on loopback and on a domain of this run's own -------------------------
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
# Under pytest-xdist each worker starts nodes of its own, with the same names and topics:
# each gets a domain of its own (and a test that needs an empty domain takes
# ``empty_domain()``), so no worker hears another's nodes.
_WORKER = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
_DOMAINS = 101  # 0 .. 100: domains whose ports never clash on one host
os.environ['ROS_DOMAIN_ID'] = str((int(os.environ['ROS_DOMAIN_ID']) + 17 * _WORKER) % _DOMAINS)


def empty_domain():
    """Return a domain id that no worker of this run uses."""
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    return str((int(os.environ['ROS_DOMAIN_ID']) + 17 * (workers - _WORKER) + 8) % _DOMAINS)


os.environ.setdefault('PYTHONUNBUFFERED', '1')
# The suite's processes are cameras and the node that reads them: both sides take the
# package's large-data DDS profile, as a robot's should (dds/large_data.xml says why; a
# 640 KB cloud is mostly lost under best effort without it).
LARGE_DATA_PROFILE = ROBOTS.parent / 'dds' / 'large_data.xml'
os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', str(LARGE_DATA_PROFILE))

EXAMPLES = Path(__file__).resolve().parent.parent / 'msg_examples'


def ik_node_executable():
    """Return the console script the package installs, next to this interpreter."""
    candidate = Path(sys.executable).with_name('ik_node')
    if not candidate.exists():
        pytest.skip('the ik_node console script is not installed (run: pip install -e .)')
    return str(candidate)


class NodeProcess:
    """An ik_node started through its console script, as a user would start it."""

    def __init__(self, *ros_args, namespace=None):
        command = [ik_node_executable(), '--ros-args', *ros_args]
        if namespace:
            command += ['-r', f'__ns:={namespace}']
        # A file, not a pipe: a node that logs a lot can never block on a full pipe.
        self.log = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(command, stdout=self.log, stderr=subprocess.STDOUT,
                                        text=True)

    def alive(self):
        """Tell whether the process still runs."""
        return self.process.poll() is None

    def stop(self):
        """Stop it with SIGINT, as Ctrl-C would; return its exit code and output."""
        if self.alive():
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.seek(0)
        return self.process.returncode, self.log.read()


@pytest.fixture(scope='session')
def ros_node():
    """Yield an rclpy node of the test's own, for clients, publishers and subscriptions."""
    rclpy = pytest.importorskip('rclpy')
    rclpy.init()
    node = rclpy.create_node(f'ik_node_test_{os.getpid()}')
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def spin_until(node, predicate, timeout):
    """Spin ``node`` until ``predicate()`` holds or ``timeout`` seconds pass; return it."""
    import rclpy
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.02)
    return predicate()


def _probe(client, process, timeout=30.0):
    """
    Wait until this very node answers a request, not just until a publisher matches.

    A node stopped by the previous test can linger in DDS discovery for a while, so a
    matched subscription does not prove that the new node hears us. A goal in a frame
    no chain has is answered at once with an ERROR status: that round trip does.
    """
    from ik_node.client import IKRequestTimeout
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.alive():
        for pose in (False, True):
            try:
                client.solve([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0] if pose else None,
                             timeout=1.0, frame_id='__probe__')
            except IKRequestTimeout:
                break
        else:
            return
    code, output = process.stop()
    pytest.fail(f'ik_node did not answer a probe (exit {code}):\n{output}')


@pytest.fixture
def start_node(ros_node):
    """Start ik_node processes with the given ROS arguments; stop them after the test."""
    started = []

    def start(*ros_args, namespace=None):
        from ik_node.client import IKClient
        process = NodeProcess(*ros_args, namespace=namespace)
        started.append(process)
        client = IKClient(ros_node, namespace or '')
        if not spin_until(ros_node, lambda: client.connected() or not process.alive(), 30.0):
            code, output = process.stop()
            pytest.fail(f'ik_node did not come up (exit {code}):\n{output}')
        if not process.alive():
            code, output = process.stop()
            pytest.fail(f'ik_node exited with {code}:\n{output}')
        _probe(client, process)
        return process, client

    yield start
    for process in started:
        process.stop()


def set_parameters(node, parameters, atomically=False, timeout=10.0):
    """Set parameters of the running ik_node as ros2 param set does; return the results."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    service = SetParametersAtomically if atomically else SetParameters
    name = 'set_parameters_atomically' if atomically else 'set_parameters'
    client = node.create_client(service, f'/ik_node/{name}')
    try:
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(service.Request(
            parameters=[p.to_parameter_msg() for p in parameters]))
        assert spin_until(node, future.done, timeout)
        response = future.result()
        return [response.result] if atomically else response.results
    finally:
        node.destroy_client(client)
