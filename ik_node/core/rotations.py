"""
Rotation helpers shared by the chain builders, the solver and the message conversions.

Quaternions are (x, y, z, w), as in geometry_msgs. Every function accepts leading batch
dimensions.
"""

import numpy as np

# Maps a row-major flattened 3x3 matrix M to ((M - M^T) / 2 as a vector, trace(M) / 2).
_LOG_PARTS = np.zeros((9, 4))
_LOG_PARTS[[7, 2, 3], [0, 1, 2]] = 0.5
_LOG_PARTS[[5, 6, 1], [0, 1, 2]] = -0.5
_LOG_PARTS[[0, 4, 8], 3] = 0.5

__all__ = ['matrix_to_quaternion', 'quaternion_to_matrix', 'rotation_error', 'rpy_to_matrix']


def rpy_to_matrix(roll, pitch, yaw):
    """
    Return the rotation Rz(yaw) Ry(pitch) Rx(roll), the URDF convention.

    :param roll: rotation about x in [rad]
    :param pitch: rotation about y in [rad]
    :param yaw: rotation about z in [rad]
    :return: (3, 3) rotation matrix
    """
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def axis_angle_to_matrix(axis, angle):
    """
    Return the rotation by ``angle`` about the unit ``axis`` (Rodrigues' formula).

    :param axis: (3,) unit axis
    :param angle: angle in [rad]
    :return: (3, 3) rotation matrix
    """
    k = skew(axis)
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def skew(vector):
    """
    Return the (3, 3) cross-product matrix of a (3,) vector.

    :param vector: (3,) vector
    :return: (3, 3) matrix K with K @ v == vector x v
    """
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quaternion_to_matrix(quaternion):
    """
    Convert unit quaternions (x, y, z, w) to rotation matrices.

    :param quaternion: (..., 4) unit quaternions
    :return: (..., 3, 3) rotation matrices
    """
    q = np.asarray(quaternion, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    matrix = np.empty(q.shape[:-1] + (3, 3))
    matrix[..., 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    matrix[..., 0, 1] = 2.0 * (x * y - z * w)
    matrix[..., 0, 2] = 2.0 * (x * z + y * w)
    matrix[..., 1, 0] = 2.0 * (x * y + z * w)
    matrix[..., 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    matrix[..., 1, 2] = 2.0 * (y * z - x * w)
    matrix[..., 2, 0] = 2.0 * (x * z - y * w)
    matrix[..., 2, 1] = 2.0 * (y * z + x * w)
    matrix[..., 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return matrix


def matrix_to_quaternion(matrix):
    """
    Convert rotation matrices to unit quaternions (x, y, z, w) with w >= 0.

    Uses the largest of the four candidate denominators (Shepperd's method), so it is
    accurate for every rotation, 180 degrees included.

    :param matrix: (..., 3, 3) rotation matrices
    :return: (..., 4) unit quaternions
    """
    m = np.asarray(matrix, dtype=float)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four estimates of 4 * component**2; pick the largest for stability.
    candidates = np.stack([
        1.0 + 2.0 * m[..., 0, 0] - trace,
        1.0 + 2.0 * m[..., 1, 1] - trace,
        1.0 + 2.0 * m[..., 2, 2] - trace,
        1.0 + trace,
    ], axis=-1)
    best = np.argmax(candidates, axis=-1)
    r = np.sqrt(np.maximum(np.take_along_axis(candidates, best[..., None], -1)[..., 0], 1e-300))
    d21, d02, d10 = (m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                     m[..., 1, 0] - m[..., 0, 1])
    s01, s02, s12 = (m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0],
                     m[..., 1, 2] + m[..., 2, 1])
    options = np.stack([
        np.stack([r * r, s01, s02, d21], axis=-1),
        np.stack([s01, r * r, s12, d02], axis=-1),
        np.stack([s02, s12, r * r, d10], axis=-1),
        np.stack([d21, d02, d10, r * r], axis=-1),
    ], axis=-2)
    chosen = np.take_along_axis(options, best[..., None, None], -2)[..., 0, :]
    quaternion = chosen / (2.0 * r[..., None])
    quaternion *= np.where(quaternion[..., 3:] < 0.0, -1.0, 1.0)
    return quaternion / np.linalg.norm(quaternion, axis=-1, keepdims=True)


def rotation_error(current, goal):
    """
    Return the rotation vector that turns ``current`` into ``goal``, in the base frame.

    :param current: (..., 3, 3) current rotations
    :param goal: (..., 3, 3) goal rotations
    :return: (..., 3) rotation vectors in [rad]; see ``rotation_error_and_angle``
    """
    return rotation_error_and_angle(current, goal)[0]


def rotation_error_and_angle(current, goal):
    """
    Return the rotation vector that turns ``current`` into ``goal``, in the base frame.

    This is log(goal @ current^T): its direction is the axis, its norm the angle in
    [0, pi]. It stays well defined at 180 degrees, where the skew-part formula used by
    many solvers vanishes and leaves a spurious stationary point.

    :param current: (..., 3, 3) current rotations
    :param goal: (..., 3, 3) goal rotations
    :return: ((..., 3) rotation vectors, (...) their angles), both in [rad]
    """
    delta = goal @ np.swapaxes(current, -1, -2)
    # One product gives the skew part (delta - delta^T) / 2 and (trace - 1) / 2.
    parts = delta.reshape(delta.shape[:-2] + (9,)) @ _LOG_PARTS
    skew_part = parts[..., :3]
    sine = np.sqrt((skew_part[..., None, :] @ skew_part[..., :, None])[..., 0, 0])
    cosine = parts[..., 3] - 0.5
    angle = np.arctan2(sine, cosine)
    # Where sin(angle) is 0 the skew part is 0 too, so any finite scale gives 0 there.
    vector = skew_part * (angle / np.maximum(sine, 1e-300))[..., None]
    near_half_turn = (sine < 1e-6) & (cosine < 0.0)
    if np.count_nonzero(near_half_turn):
        # At 180 degrees, delta + I = 2 a a^T: take its largest column as the axis.
        symmetric = delta[near_half_turn] + np.eye(3)
        column = np.argmax(np.linalg.norm(symmetric, axis=-2), axis=-1)
        axis = np.take_along_axis(symmetric, column[:, None, None], -1)[..., 0]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        vector[near_half_turn] = axis * angle[near_half_turn][:, None]
    return vector, angle
