"""URDF reading: the real Panda and UR5 files, and every malformed case named."""

import math

from conftest import PANDA_URDF, UR5_URDF
from ik_node.core import chain_from_urdf, chain_from_urdf_file, forward_kinematics, URDFError
import numpy as np
import pytest


def test_panda_chain_skips_fingers_and_reads_limits():
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_hand')
    assert chain.joint_names == tuple(f'panda_joint{i}' for i in range(1, 8))
    assert chain.lower[3] == pytest.approx(-3.0718)
    assert chain.upper[3] == pytest.approx(-0.0698)
    assert not chain.planar


def test_ur5_ignores_transmissions_and_folds_fixed_joints():
    chain = chain_from_urdf_file(UR5_URDF, 'base_link', 'tool0')
    assert chain.joint_names == ('shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint',
                                 'wrist_1_joint', 'wrist_2_joint', 'wrist_3_joint')
    assert np.allclose(chain.upper, [2 * math.pi] * 2 + [math.pi] + [2 * math.pi] * 3, atol=1e-9)
    # The fixed wrist_3 -> tool0 joint (xyz 0 0.0823, rpy -pi/2 0 0) becomes the tool.
    assert np.allclose(chain.tool[:3, 3], [0.0, 0.0823, 0.0])


def test_ur5_zero_pose_matches_its_published_geometry():
    chain = chain_from_urdf_file(UR5_URDF, 'base_link', 'tool0')
    tool = forward_kinematics(chain, np.zeros(6))
    # Upper arm 0.425 and forearm 0.39225 along x; shoulder, wrist offsets along y/z.
    expected = [0.425 + 0.39225, 0.13585 - 0.1197 + 0.093 + 0.0823, 0.089159 - 0.09465]
    assert np.allclose(tool[:3, 3], expected, atol=1e-9)


def test_panda_zero_pose_reaches_its_published_flange_height():
    chain = chain_from_urdf_file(PANDA_URDF, 'panda_link0', 'panda_link8')
    tool = forward_kinematics(chain, np.zeros(7))
    # At zero, the Panda stands straight up: 0.333 + 0.316 + 0.384 - 0.107, reach 0.088.
    assert np.allclose(tool[:3, 3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-9)


SMALL = """<robot name="r">
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="1 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.5"/></joint>
  <joint name="f" type="fixed"><parent link="c"/><child link="d"/>
    <origin xyz="0 0 0.25"/></joint>
  <transmission name="t"><joint name="j1"/></transmission>
</robot>"""


def test_small_urdf_with_prismatic_and_fixed_tool():
    chain = chain_from_urdf(SMALL, 'a', 'd')
    assert [joint.joint_type for joint in chain.joints] == ['revolute', 'prismatic']
    tool = forward_kinematics(chain, [math.pi / 2, 0.5])
    # Turn 90 degrees about z, then slide 1 + 0.5 along the turned x: (0, 1.5, 1.25).
    assert np.allclose(tool[:3, 3], [0.0, 1.5, 1.25])


@pytest.mark.parametrize('text, base, tip, fragment', [
    ('<robot><link name="a"', 'a', 'b', 'malformed URDF XML'),
    ('<model/>', 'a', 'b', 'root element must be <robot>'),
    (SMALL, 'a', 'nowhere', "tip_link 'nowhere' is not a link"),
    (SMALL, 'nowhere', 'd', "base_link 'nowhere' is not a link"),
    (SMALL, 'c', 'b', "does not descend from base_link 'c'"),
    (SMALL, 'c', 'd', 'no movable joint'),
    (SMALL.replace('lower="-1" upper="1"', 'lower="1" upper="-1"'), 'a', 'd',
     'lower limit 1.0 above upper limit -1.0'),
    (SMALL.replace('<limit lower="0" upper="0.5"/>', ''), 'a', 'd',
     "prismatic joint 'j2' has no <limit>"),
    (SMALL.replace('xyz="0 0 1"', 'xyz="0 nan 1"'), 'a', 'd', "origin xyz of joint 'j1'"),
    (SMALL.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'), 'a', 'd', 'zero axis'),
    (SMALL.replace('type="prismatic"', 'type="floating"'), 'a', 'd', "type 'floating'"),
])
def test_malformed_urdfs_name_the_problem(text, base, tip, fragment):
    with pytest.raises(URDFError, match=fragment):
        chain_from_urdf(text, base, tip)


def test_missing_file_is_a_urdf_error(tmp_path):
    with pytest.raises(URDFError, match='cannot read URDF file'):
        chain_from_urdf_file(tmp_path / 'missing.urdf', 'a', 'b')
