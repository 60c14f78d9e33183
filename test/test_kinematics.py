"""Forward kinematics against hand-computed poses; Jacobians against finite differences."""

import math

from conftest import ALL_CHAINS, build_chain
from ik_node.core import (chain_from_urdf, forward_kinematics, jacobian, joint_frames,
                          kinematics, planar_chain)
from ik_node.core.rotations import skew
import numpy as np
import pytest
from test_urdf import SMALL


@pytest.mark.parametrize('angles, expected', [
    ([0.0, 0.0, 0.0], [3.0, 0.0]),
    ([math.pi / 2, 0.0, 0.0], [0.0, 3.0]),
    ([0.0, math.pi / 2, 0.0], [1.0, 2.0]),
    ([0.0, 0.0, math.pi], [1.0, 0.0]),
    ([math.pi / 2, -math.pi / 2, -math.pi / 2], [1.0, 0.0]),
])
def test_planar_three_link_poses_by_hand(angles, expected):
    tool = forward_kinematics(planar_chain([1.0, 1.0, 1.0]), angles)
    assert np.allclose(tool[:2, 3], expected, atol=1e-12)
    assert tool[2, 3] == 0.0
    heading = sum(angles)
    assert np.allclose(tool[:2, 0], [math.cos(heading), math.sin(heading)], atol=1e-12)


def test_general_planar_pose_by_hand():
    chain = planar_chain([2.0, 1.0])
    a, b = 0.3, -1.1
    tool = forward_kinematics(chain, [a, b])
    expected = [2 * math.cos(a) + math.cos(a + b), 2 * math.sin(a) + math.sin(a + b)]
    assert np.allclose(tool[:2, 3], expected, atol=1e-12)


def test_batched_fk_equals_one_at_a_time(any_chain, rng):
    q = any_chain.random_configurations(rng, 20).reshape(4, 5, any_chain.dof)
    batched = forward_kinematics(any_chain, q)
    assert batched.shape == (4, 5, 4, 4)
    for index in np.ndindex(4, 5):
        assert np.allclose(batched[index], forward_kinematics(any_chain, q[index]), atol=1e-14)


def _central_difference(chain, q, step=1e-6):
    columns = []
    for index in range(chain.dof):
        offset = np.zeros(chain.dof)
        offset[index] = step
        plus, minus = forward_kinematics(chain, q + offset), forward_kinematics(chain, q - offset)
        linear = (plus[:3, 3] - minus[:3, 3]) / (2 * step)
        # d R / dq R^T = [omega]x: read the angular velocity off its skew part.
        rate = (plus[:3, :3] - minus[:3, :3]) / (2 * step) @ forward_kinematics(chain, q)[:3, :3].T
        angular = 0.5 * np.array([rate[2, 1] - rate[1, 2], rate[0, 2] - rate[2, 0],
                                  rate[1, 0] - rate[0, 1]])
        columns.append(np.concatenate([linear, angular]))
    return np.array(columns).T


@pytest.mark.parametrize('name', ALL_CHAINS + ('prismatic',))
def test_jacobian_matches_central_differences(name, rng):
    chain = chain_from_urdf(SMALL, 'a', 'd') if name == 'prismatic' else build_chain(name)
    for q in chain.random_configurations(rng, 10):
        analytic = jacobian(chain, q)
        assert analytic.shape == (6, chain.dof)
        assert np.abs(analytic - _central_difference(chain, q)).max() < 1e-6


def test_jacobian_equals_the_lectures_prefix_suffix_products(rng):
    """Column i = A_i (dT_i / dtheta_i) B_i [e]_n, written out literally (eq. 17-25)."""
    chain = build_chain('panda')
    q = chain.random_configurations(rng, 1)[0]
    locals_ = []
    for joint, angle in zip(chain.joints, q):
        k = np.zeros((4, 4))
        k[:3, :3] = skew(joint.axis)
        motion = np.eye(4)
        motion[:3, :3] = np.eye(3) + math.sin(angle) * skew(joint.axis) + (
            1 - math.cos(angle)) * skew(joint.axis) @ skew(joint.axis)
        locals_.append((joint.origin @ motion, joint.origin @ motion @ k))
    tool_point = chain.tool @ np.array([0.0, 0.0, 0.0, 1.0])
    prefix = [np.eye(4)]
    for transform, _ in locals_:
        prefix.append(prefix[-1] @ transform)
    suffix = [np.eye(4)]
    for transform, _ in reversed(locals_):
        suffix.insert(0, transform @ suffix[0])
    columns = [prefix[i] @ locals_[i][1] @ suffix[i + 1] @ tool_point for i in range(chain.dof)]
    assert np.allclose(np.array(columns)[:, :3].T, jacobian(chain, q)[:3], atol=1e-12)


def test_singular_stretched_arm_has_a_rank_deficient_jacobian():
    chain = planar_chain([1.0, 1.0, 1.0])
    _, jac = kinematics(chain, np.zeros(3))
    assert np.all(np.isfinite(jac))
    assert np.linalg.matrix_rank(jac[:2]) == 1


def test_joint_frames_put_each_joint_at_its_origin():
    frames, tool = joint_frames(planar_chain([1.0, 2.0]), [math.pi / 2, 0.0])
    assert np.allclose(frames[1][:3, 3], [0.0, 1.0, 0.0], atol=1e-12)
    assert np.allclose(tool[:3, 3], [0.0, 3.0, 0.0], atol=1e-12)
