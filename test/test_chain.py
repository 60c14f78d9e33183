"""Chain builders: the lecture's planar chains and their validation."""

import math

from ik_node.core import Chain, ChainError, Joint, link_vector_chain, planar_chain
import numpy as np
import pytest


def test_planar_chain_frames_follow_the_lecture():
    chain = planar_chain([1.0, 2.0, 3.0])
    assert chain.dof == 3
    assert chain.planar and chain.goal_size == 2
    assert chain.joint_names == ('joint1', 'joint2', 'joint3')
    # Joint i + 1 sits at the tip of link i, along x of frame i.
    assert np.allclose(chain.joints[0].origin, np.eye(4))
    assert np.allclose(chain.joints[1].origin[:3, 3], [1.0, 0.0, 0.0])
    assert np.allclose(chain.joints[2].origin[:3, 3], [2.0, 0.0, 0.0])
    assert np.allclose(chain.tool[:3, 3], [3.0, 0.0, 0.0])
    assert all(joint.joint_type == 'continuous' for joint in chain.joints)


def test_link_vectors_place_each_joint_at_the_previous_vector():
    chain = link_vector_chain([[1.0, 0.5], [0.0, 2.0]])
    assert np.allclose(chain.joints[1].origin[:3, 3], [1.0, 0.5, 0.0])
    assert np.allclose(chain.tool[:3, 3], [0.0, 2.0, 0.0])


def test_limits_names_and_middle_configuration():
    chain = planar_chain([1.0, 1.0], joint_names=['a', 'b'], lower=[-1.0, 0.0],
                         upper=[1.0, 2.0])
    assert chain.joint_names == ('a', 'b')
    assert np.allclose(chain.middle_configuration(), [0.0, 1.0])
    assert chain.within_limits([0.5, 1.5])
    assert not chain.within_limits([0.5, 2.5])


def test_random_configurations_stay_within_limits(rng):
    chain = planar_chain([1.0, 1.0], lower=[-0.1, 1.0], upper=[0.1, 1.5])
    samples = chain.random_configurations(rng, 1000)
    assert samples.shape == (1000, 2)
    assert chain.within_limits(samples).all()
    unlimited = planar_chain([1.0]).random_configurations(rng, 1000)
    assert np.all((unlimited >= -math.pi) & (unlimited < math.pi))


@pytest.mark.parametrize('lengths, fragment', [
    ([], 'empty'),
    ([1.0, float('nan')], 'finite'),
    ([1.0, -0.5], '>= 0'),
])
def test_bad_link_lengths_are_refused(lengths, fragment):
    with pytest.raises(ChainError, match=fragment):
        planar_chain(lengths)


def test_bad_names_and_limits_are_refused():
    with pytest.raises(ChainError, match='2 joint names'):
        planar_chain([1.0, 1.0], joint_names=['only_one'])
    with pytest.raises(ChainError, match='lower limit 1.0 above upper limit -1.0'):
        planar_chain([1.0], lower=[1.0], upper=[-1.0])
    with pytest.raises(ChainError, match='upper limits'):
        planar_chain([1.0, 1.0], lower=[0.0, 0.0], upper=[1.0])
    with pytest.raises(ChainError, match='not unique'):
        planar_chain([1.0, 1.0], joint_names=['a', 'a'])


def test_joint_validation_names_the_joint():
    good = {'origin': np.eye(4), 'axis': np.array([0.0, 0.0, 1.0])}
    with pytest.raises(ChainError, match='no movable joint'):
        Chain([])
    with pytest.raises(ChainError, match="'j' has type 'floating'"):
        Chain([Joint('j', 'floating', **good)])
    with pytest.raises(ChainError, match="'j' needs a unit axis"):
        Chain([Joint('j', 'revolute', np.eye(4), np.array([0.0, 0.0, 2.0]))])
    with pytest.raises(ChainError, match="origin of joint 'j'"):
        Chain([Joint('j', 'revolute', np.full((4, 4), np.nan), good['axis'])])
