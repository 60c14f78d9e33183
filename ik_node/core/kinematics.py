"""
Forward kinematics and the geometric Jacobian, single or batched, from the compiled kernel.

These are the kernel's own FK and Jacobian (``kernel.forward_kinematics``,
``kernel.jacobian``), the ones the solver iterates with, behind a numpy interface:
every function takes joint positions of shape (..., dof) and returns arrays with the
same leading batch dimensions.
"""

from ik_node.core import kernel
from ik_node.core.errors import GoalError
import numpy as np

__all__ = ['forward_kinematics', 'jacobian', 'joint_frames', 'kinematics']


def _rows(chain, positions):
    q = np.asarray(positions, dtype=float)
    if q.ndim == 0 or q.shape[-1] != chain.dof:
        raise GoalError(f'joint positions must have {chain.dof} values per row, got shape '
                        f'{q.shape}')
    return q.shape[:-1], np.ascontiguousarray(q.reshape(-1, chain.dof))


def joint_frames(chain, positions):
    """
    Return the world frame of every joint and the tool frame.

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (frames, tool): (..., dof, 4, 4) joint frames after each joint's motion, and
        (..., 4, 4) tool frames, all in the chain's base frame
    """
    lead, q = _rows(chain, positions)
    frames = np.empty((len(q), chain.dof, 4, 4))
    tips = np.empty((len(q), 4, 4))
    kernel.chain_frames(*chain.kernel_arrays, q, frames, tips)
    return frames.reshape(lead + frames.shape[1:]), tips.reshape(lead + (4, 4))


def forward_kinematics(chain, positions):
    """
    Return the tool frame for joint positions (eq. 2-4 of the lecture).

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (..., 4, 4) homogeneous tool transforms in the base frame
    """
    return joint_frames(chain, positions)[1]


def kinematics(chain, positions):
    """
    Return the tool frame and the geometric Jacobian from one forward pass.

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (tool, jacobian): (..., 4, 4) tool transforms and (..., 6, dof) Jacobians
        whose rows are d(position) [m] then d(orientation) [rad] in the base frame, per
        unit of joint motion
    """
    lead, q = _rows(chain, positions)
    tips = np.empty((len(q), 4, 4))
    jacobians = np.empty((len(q), 6, chain.dof))
    kernel.chain_kinematics(*chain.kernel_arrays, q, tips, jacobians)
    return tips.reshape(lead + (4, 4)), jacobians.reshape(lead + (6, chain.dof))


def jacobian(chain, positions):
    """
    Return the geometric Jacobian (rows: linear [m], then angular [rad]).

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (..., 6, dof) Jacobians in the base frame
    """
    return kinematics(chain, positions)[1]
