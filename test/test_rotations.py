"""Rotation helpers: round trips and the log map, half turns included."""

import math

from ik_node.core import matrix_to_quaternion, quaternion_to_matrix, rotation_error
from ik_node.core.rotations import axis_angle_to_matrix, rpy_to_matrix
import numpy as np


def _random_quaternions(rng, count):
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quaternion_round_trip(rng):
    quaternions = _random_quaternions(rng, 500)
    back = matrix_to_quaternion(quaternion_to_matrix(quaternions))
    # q and -q are the same rotation; compare up to sign.
    assert np.allclose(np.abs(np.sum(back * quaternions, axis=1)), 1.0, atol=1e-12)


def test_quaternion_of_known_rotations():
    assert np.allclose(matrix_to_quaternion(np.eye(3)), [0, 0, 0, 1])
    half_turn_x = np.diag([1.0, -1.0, -1.0])
    assert np.allclose(np.abs(matrix_to_quaternion(half_turn_x)), [1, 0, 0, 0])
    quarter_z = rpy_to_matrix(0.0, 0.0, math.pi / 2)
    assert np.allclose(matrix_to_quaternion(quarter_z), [0, 0, math.sin(math.pi / 4),
                                                         math.cos(math.pi / 4)])


def test_rpy_is_z_then_y_then_x():
    roll, pitch, yaw = 0.1, -0.4, 2.0
    expected = (axis_angle_to_matrix(np.array([0, 0, 1.0]), yaw)
                @ axis_angle_to_matrix(np.array([0, 1.0, 0]), pitch)
                @ axis_angle_to_matrix(np.array([1.0, 0, 0]), roll))
    assert np.allclose(rpy_to_matrix(roll, pitch, yaw), expected)


def test_rotation_error_recovers_axis_and_angle(rng):
    base = quaternion_to_matrix(_random_quaternions(rng, 200))
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, math.pi - 1e-3, size=200)
    goals = np.array([axis_angle_to_matrix(a, t) for a, t in zip(axes, angles)]) @ base
    assert np.allclose(rotation_error(base, goals), axes * angles[:, None], atol=1e-9)


def test_rotation_error_is_pi_at_a_half_turn():
    for axis in np.eye(3):
        vector = rotation_error(np.eye(3)[None], axis_angle_to_matrix(axis, math.pi)[None])[0]
        assert np.linalg.norm(vector) == np.float64(math.pi) or abs(
            np.linalg.norm(vector) - math.pi) < 1e-9
        assert abs(abs(vector @ axis) - math.pi) < 1e-9


def test_rotation_error_is_zero_for_equal_rotations(rng):
    rotations = quaternion_to_matrix(_random_quaternions(rng, 50))
    assert np.abs(rotation_error(rotations, rotations)).max() < 1e-12
