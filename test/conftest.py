"""Shared fixtures: the test chains, built from files next to this one."""

from pathlib import Path

import numpy as np
import pytest

from ik_node.core import chain_from_urdf_file, link_vector_chain, planar_chain

ROBOTS = Path(__file__).resolve().parent.parent / 'robots'
PANDA_URDF = ROBOTS / 'panda.urdf'
UR5_URDF = ROBOTS / 'ur5_robot.urdf'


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


PLANAR_CHAINS = ('planar2', 'planar3', 'planar10', 'vectors3')
SPATIAL_CHAINS = ('panda', 'ur5')
ALL_CHAINS = PLANAR_CHAINS + SPATIAL_CHAINS


@pytest.fixture(params=ALL_CHAINS)
def any_chain(request):
    """Each test chain in turn."""
    return build_chain(request.param)


@pytest.fixture
def rng():
    """A generator with a fixed seed, so every random case is reproducible."""
    return np.random.default_rng(20091)
