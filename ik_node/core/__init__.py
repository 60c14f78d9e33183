"""
The Newton IK core of ik_node: numpy and the standard library only, no ROS.

Build a chain (``planar_chain``, ``link_vector_chain``, ``chain_from_urdf``), choose
``SolverSettings``, and solve with a ``Solver``::

    chain = planar_chain([1.0, 1.0, 1.0])
    result = Solver(chain, SolverSettings(method='lm')).solve([1.5, 1.0])
    result.converged, result.positions
"""

from ik_node.core.chain import Chain, Joint, link_vector_chain, planar_chain
from ik_node.core.errors import ChainError, GoalError, IKError, SettingsError, URDFError
from ik_node.core.kinematics import forward_kinematics, jacobian, joint_frames, kinematics
from ik_node.core.rotations import matrix_to_quaternion, quaternion_to_matrix, rotation_error
from ik_node.core.settings import METHODS, PREFERENCES, SolverSettings
from ik_node.core.solver import BatchResult, IKResult, REASONS, Solutions, Solver
from ik_node.core.urdf import chain_from_urdf, chain_from_urdf_file

__all__ = [
    'BatchResult', 'Chain', 'ChainError', 'GoalError', 'IKError', 'IKResult', 'Joint',
    'METHODS', 'PREFERENCES', 'REASONS', 'SettingsError', 'Solutions', 'Solver',
    'SolverSettings', 'URDFError',
    'chain_from_urdf', 'chain_from_urdf_file', 'forward_kinematics', 'jacobian',
    'joint_frames', 'kinematics', 'link_vector_chain', 'matrix_to_quaternion',
    'planar_chain', 'quaternion_to_matrix', 'rotation_error',
]
