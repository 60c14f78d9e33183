"""
Forward kinematics and the analytic Jacobian, single or batched, in one forward pass.

The lecture (Erleben 2009, eq. 17-25) writes column i of the Jacobian as
``A_i (dT_i / dtheta_i) B_i [e]_n`` with prefix products ``A_{i+1} = A_i T_i`` and
suffix products ``B_i = T_i B_{i+1}``. For a revolute joint, ``dT_i / dtheta_i`` is
``T_i`` times the axis' cross-product matrix ``K_i``, and ``B_{i+1} [e]_n`` is the tool
point seen from joint frame i, ``s_i = R_i^T (e - o_i)``. So the column is
``R_i (a_i x s_i)``, which equals ``z_i x (e - o_i)``; for a prismatic joint it is
``z_i = R_i a_i``. The prefix products give every ``R_i`` and ``o_i``, and ``s_i`` follows
from the tool point without a second pass: the whole Jacobian costs O(n).

Every function takes joint positions of shape (..., dof) and returns arrays with the same
leading batch dimensions.
"""

import numpy as np

__all__ = ['forward_kinematics', 'jacobian', 'joint_frames', 'kinematics']


def joint_frames(chain, positions):
    """
    Return the world frame of every joint and the tool frame.

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (frames, tool): (..., dof, 4, 4) joint frames after each joint's motion, and
        (..., 4, 4) tool frames, all in the chain's base frame
    """
    q = np.asarray(positions, dtype=float)
    lead = q.shape[:-1]
    frames, tool = _frames(chain, q.reshape(-1, chain.dof))
    return frames.reshape(lead + frames.shape[1:]), tool.reshape(lead + (4, 4))


def _frames(chain, q):
    """Return (count, dof, 4, 4) joint frames and (count, 4, 4) tool frames of (count, dof) q."""
    count, dof = q.shape
    # exp(i q) holds (cos q, sin q) side by side: one call instead of two.
    trig = np.exp(q * 1j).view(np.float64).reshape(count, dof, 1, 2)
    local = (trig @ chain.local_trig).reshape(count, dof, 4, 4)
    local += chain.local_constant
    if chain.has_prismatic:
        local += q[:, :, None, None] * chain.local_slide
    frames = local
    for index in range(1, dof):
        np.matmul(frames[:, index - 1], local[:, index], out=frames[:, index])
    return frames, frames[:, -1] @ chain.tool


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
    q = np.asarray(positions, dtype=float)
    lead = q.shape[:-1]
    tool, columns = tool_and_jacobian_columns(chain, q.reshape(-1, chain.dof))
    return tool.reshape(lead + (4, 4)), np.swapaxes(columns, -1, -2).reshape(lead + (6, chain.dof))


def jacobian(chain, positions):
    """
    Return the geometric Jacobian (rows: linear [m], then angular [rad]).

    :param chain: ``Chain``
    :param positions: (..., dof) joint positions in [rad] or [m]
    :return: (..., 6, dof) Jacobians in the base frame
    """
    return kinematics(chain, positions)[1]


def tool_and_jacobian_columns(chain, q, angular_weight=1.0):
    """
    Return the tool frames and the Jacobians stored column by column.

    The solver works on this layout directly, since J^T is what it multiplies by.

    :param chain: ``Chain``
    :param q: (count, dof) joint positions
    :param angular_weight: factor on the angular rows, the solver's orientation weight
    :return: (tool, columns): (count, 4, 4) tool frames and (count, dof, 6) Jacobian
        columns, each column (linear x, y, z, angular x, y, z)
    """
    frames, tool = _frames(chain, q)
    rotations = frames[..., :3, :3]
    lever = tool[:, None, None, :3, 3] - frames[..., None, :3, 3]
    # Row vectors: s_i^T = (e - o_i)^T R_i, then (a_i x s_i)^T = s_i^T K_i^T, then both
    # it and a_i^T are turned into the base frame by one product with R_i^T.
    local = np.empty(lever.shape[:2] + (2, 3))
    np.matmul(lever @ rotations, chain.axis_cross_t, out=local[:, :, :1])
    if chain.has_prismatic:
        local[:, :, :1] += chain.linear_axis
    local[:, :, 1] = chain.angular_axis if angular_weight == 1.0 else \
        angular_weight * chain.angular_axis
    columns = local @ np.swapaxes(rotations, -1, -2)
    return tool, columns.reshape(len(q), chain.dof, 6)
