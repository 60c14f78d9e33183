"""Collision checking in the node as a user runs it: its console script over real DDS."""

from conftest import (EXAMPLES, free_configurations, ik_node_executable, mesh_arm_urdf,
                      spin_until)
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ik_node.conversions import status_values
from ik_node.core import forward_kinematics, matrix_to_quaternion
from ik_node.params import build_config, read_parameter_file
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
import trimesh
from visualization_msgs.msg import Marker, MarkerArray

_LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _pose_of(chain, configuration):
    tool = forward_kinematics(chain, configuration)
    return tool[:3, 3], matrix_to_quaternion(tool[:3, :3])


def _box(marker_id, position, size, action=Marker.ADD, frame='panda_link0'):
    marker = Marker(ns='test', id=marker_id, type=Marker.CUBE, action=action)
    marker.header.frame_id = frame
    marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = \
        (float(v) for v in position)
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in size)
    return marker


def test_the_shelf_scene_answers_free_goals_and_names_a_collision(start_node, ros_node, rng):
    _, client = start_node('--params-file', str(EXAMPLES / 'panda_shelf.yaml'))
    chain, configurations = free_configurations(EXAMPLES / 'panda_shelf.yaml', rng, 3)
    config = build_config(read_parameter_file(EXAMPLES / 'panda_shelf.yaml'),
                          base_dir=EXAMPLES)
    for configuration in configurations:
        answer = client.solve(*_pose_of(chain, configuration), timeout=10.0)
        assert answer.converged, answer.values
        assert answer.values['collision_check'] == 'self+world'
        answered = np.array(answer.solution.position)
        assert config.solver.collisions(answered) == [None]
    # The hand inside the top board: every answer that meets it collides.
    answer = client.solve([0.6, 0.0, 0.62], [0.0, 0.7071, 0.0, 0.7071], timeout=10.0)
    assert not answer.converged and answer.values['reason'] == 'collision'
    assert 'shelf/1' in answer.values['collision_pair'], answer.values
    assert answer.solution is None


def test_obstacles_on_collision_objects_take_effect_and_bad_ones_are_refused(
        start_node, ros_node, rng):
    process, client = start_node('--params-file', str(EXAMPLES / 'panda.yaml'))
    chain, configurations = free_configurations(EXAMPLES / 'panda.yaml', rng, 1)
    goal = _pose_of(chain, configurations[0])
    assert client.solve(*goal, timeout=10.0).converged
    reports = []
    subscription = ros_node.create_subscription(
        DiagnosticArray, '/diagnostics', lambda array: reports.extend(
            status for status in array.status if status.name == '/ik_node'), 10)
    publisher = ros_node.create_publisher(MarkerArray, 'collision_objects', _LATCHED)
    try:
        # A box around the goal: the hand can meet the goal only inside it.
        publisher.publish(MarkerArray(markers=[_box(1, goal[0], [0.3, 0.3, 0.3])]))

        def blocked():
            return client.solve(*goal, timeout=5.0).values.get('reason') == 'collision'
        assert spin_until(ros_node, blocked, 20.0)
        answer = client.solve(*goal, timeout=10.0)
        assert answer.values['collision_pair'].endswith('test/1'), answer.values
        assert answer.values['collision_check'] == 'self+world'
        # A bad marker refuses the whole change: the box stays, the node says why.
        bad = _box(2, [0.0, 0.0, 0.0], [float('nan'), 0.1, 0.1])
        publisher.publish(MarkerArray(markers=[_box(1, goal[0], [0.3, 0.3, 0.3], Marker.DELETE),
                                               bad]))
        assert spin_until(ros_node, lambda: any(
            status.level == DiagnosticStatus.ERROR and 'test/2' in status_values(status).get(
                'last_refusal', '') for status in reports), 10.0)
        assert client.solve(*goal, timeout=10.0).values['reason'] == 'collision'
        # DELETE alone clears it.
        publisher.publish(MarkerArray(markers=[_box(1, goal[0], [0.3, 0.3, 0.3],
                                                    Marker.DELETE)]))
        assert spin_until(ros_node, lambda: client.solve(*goal, timeout=5.0).converged, 20.0)
        assert client.solve(*goal, timeout=10.0).values['collision_check'] == 'self'
        assert process.alive()
    finally:
        ros_node.destroy_subscription(subscription)
        ros_node.destroy_publisher(publisher)


def test_obstacles_published_before_the_node_starts_reach_it(start_node, ros_node):
    publisher = ros_node.create_publisher(MarkerArray, 'collision_objects', _LATCHED)
    try:
        publisher.publish(MarkerArray(markers=[_box(0, [0.0, 0.0, -0.05], [2.0, 2.0, 0.1],
                                                    frame='base_link')]))
        _, client = start_node('--params-file', str(EXAMPLES / 'ur5.yaml'))
        below = ([0.4, 0.1, -0.05], [1.0, 0.0, 0.0, 0.0])
        assert spin_until(ros_node, lambda: client.solve(*below, timeout=5.0).values.get(
            'reason') == 'collision', 20.0)
    finally:
        ros_node.destroy_publisher(publisher)


def test_a_malformed_srdf_on_the_topic_is_refused_and_the_node_serves_on(
        start_node, ros_node, rng):
    process, client = start_node('-p', f'urdf_file:={EXAMPLES.parent / "robots/panda.urdf"}',
                                 '-p', 'base_link:=panda_link0', '-p', 'tip_link:=panda_hand')
    publisher = ros_node.create_publisher(String, 'robot_description_semantic', _LATCHED)
    try:
        publisher.publish(String(data='<robot name="panda"><disable_collisions'))
        spin_until(ros_node, lambda: False, 1.0)
        chain, configurations = free_configurations(EXAMPLES / 'panda.yaml', rng, 1)
        answer = client.solve(*_pose_of(chain, configurations[0]), timeout=10.0)
        assert answer.values['collision_check'] == 'self' and process.alive()
    finally:
        ros_node.destroy_publisher(publisher)
    code, output = process.stop()
    assert 'SRDF from robot_description_semantic refused' in output
    assert 'malformed SRDF' in output


def test_spheres_show_on_markers_when_asked(start_node, ros_node, rng):
    _, client = start_node('--params-file', str(EXAMPLES / 'panda_shelf.yaml'),
                           '-p', 'publish_collision_spheres:=true')
    arrays = []
    subscription = ros_node.create_subscription(MarkerArray, 'markers', arrays.append, 10)
    try:
        assert spin_until(ros_node, lambda: subscription.get_publisher_count() > 0, 10.0)
        chain, configurations = free_configurations(EXAMPLES / 'panda.yaml', rng, 1)
        client.solve(*_pose_of(chain, configurations[0]), timeout=10.0)
        assert spin_until(ros_node, lambda: any(
            any(m.ns == 'collision_spheres' for m in array.markers) for array in arrays), 10.0)
        array = next(a for a in arrays if any(m.ns == 'collision_spheres' for m in a.markers))
        namespaces = [marker.ns for marker in array.markers]
        assert namespaces.count('obstacles') == 6  # DELETEALL and the shelf's five boxes
        assert namespaces.count('collision_spheres') > 100
    finally:
        ros_node.destroy_subscription(subscription)


def test_a_urdf_with_missing_meshes_is_refused_at_start_with_the_ways_out(tmp_path):
    import subprocess
    text = (EXAMPLES.parent / 'robots/panda.urdf').read_text().replace(
        'package://ik_node/robots/meshes/panda/', 'missing/')
    (tmp_path / 'panda.urdf').write_text(text)
    done = subprocess.run([ik_node_executable(), '--ros-args', '-p',
                           f'urdf_file:={tmp_path / "panda.urdf"}', '-p',
                           'base_link:=panda_link0', '-p', 'tip_link:=panda_hand'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    output = done.stdout + done.stderr
    assert 'missing/link0.stl' in output and 'collision_spheres_file' in output and \
        'collision_check: false' in output


# Every mesh format a ROS URDF uses, each written by the test itself with trimesh.
MESH_FORMATS = ('stl', 'stl_ascii', 'dae', 'obj', 'ply')


def _write_mesh(mesh, folder, kind):
    path = folder / f'link_{kind}.{kind.split("_")[0]}'
    if kind == 'stl_ascii':
        path.write_text(trimesh.exchange.stl.export_stl_ascii(mesh))
    else:
        mesh.export(path)
    return path


def _arm_of_meshes(folder, kinds):
    """Write a URDF: a serial arm whose link i has a small box mesh in format kinds[i]."""
    paths = []
    for index, kind in enumerate(kinds):
        mesh = trimesh.creation.box(extents=[0.02, 0.02, 0.04 + 0.01 * index])
        mesh.apply_translation([0.0, 0.0, 0.1])
        paths.append(_write_mesh(mesh, folder, kind))
    return mesh_arm_urdf(folder, paths, 'formats')[0]


@pytest.mark.parametrize('kind', MESH_FORMATS)
def test_each_mesh_format_is_read_to_the_same_vertices(tmp_path, kind):
    from ik_node.core.meshes import load_mesh
    mesh = trimesh.creation.box(extents=[0.02, 0.03, 0.04])
    vertices, faces = load_mesh(_write_mesh(mesh, tmp_path, kind), 'link', np.ones(3))
    # Every format may order or repeat vertices its own way: compare the triangles.
    expected = np.sort(np.round(mesh.vertices[mesh.faces], 6).reshape(-1, 9), axis=0)
    read = np.sort(np.round(vertices[faces], 6).reshape(-1, 9), axis=0)
    assert read.shape == expected.shape
    assert np.allclose(np.sort(read.reshape(-1, 3), axis=0),
                       np.sort(expected.reshape(-1, 3), axis=0), atol=1e-6)


def test_the_node_starts_on_an_arm_of_every_mesh_format(start_node, ros_node, tmp_path):
    urdf = _arm_of_meshes(tmp_path, MESH_FORMATS)
    process, client = start_node('-p', f'urdf_file:={urdf}', '-p', 'base_link:=base',
                                 '-p', f'tip_link:=link{len(MESH_FORMATS) - 1}',
                                 '-p', 'collision_check:=true')
    config = build_config({'urdf_file': str(urdf), 'base_link': 'base',
                           'tip_link': f'link{len(MESH_FORMATS) - 1}',
                           'collision_check': True})
    assert config.collision_check == 'self'
    assert sorted(config.collision.link_names) == [f'link{i}' for i in range(len(MESH_FORMATS))]
    rng = np.random.default_rng(7)
    free = [q for q in config.chain.random_configurations(rng, 50)
            if config.solver.collisions(q[None])[0] is None]
    position = forward_kinematics(config.chain, free[0])[:3, 3]
    answer = client.solve(position, timeout=10.0)
    assert answer.converged and answer.values['collision_check'] == 'self', answer.values
    code, output = process.stop()
    assert f'on {len(MESH_FORMATS)} links from URDF collision geometry' in output, output
