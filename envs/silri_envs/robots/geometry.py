"""Quaternion arithmetic for end-effector rotation increments (x, y, z, w order, as franky uses)."""

import numpy as np


def quaternion_multiply(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """:return: The rotation ``first ∘ second`` (apply ``second``, then ``first``)"""
    x1, y1, z1, w1 = first
    x2, y2, z2, w2 = second
    return np.array(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ]
    )


def rotation_vector_to_quaternion(rotation_vector: np.ndarray) -> np.ndarray:
    """:return: The quaternion of a rotation by ``‖v‖`` radians about ``v``"""
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = np.asarray(rotation_vector) / angle
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def quaternion_to_rotation_vector(quaternion: np.ndarray) -> np.ndarray:
    """:return: The rotation vector (axis × angle, angle in [0, π]) of a unit quaternion"""
    quaternion = np.asarray(quaternion, dtype=np.float64)
    if quaternion[3] < 0:  # q and −q are the same rotation; take the short way
        quaternion = -quaternion
    sine = float(np.linalg.norm(quaternion[:3]))
    if sine < 1e-12:
        return np.zeros(3)
    return quaternion[:3] / sine * 2 * np.arctan2(sine, quaternion[3])


def quaternion_conjugate(quaternion: np.ndarray) -> np.ndarray:
    return np.array([-quaternion[0], -quaternion[1], -quaternion[2], quaternion[3]])


def compose_rotation(orientation: np.ndarray, rotation_vector: np.ndarray) -> np.ndarray:
    """
    :param orientation: Current orientation (unit quaternion)
    :param rotation_vector: Increment in the base frame (radians)
    :return: The orientation after the increment
    """
    result = quaternion_multiply(rotation_vector_to_quaternion(rotation_vector), orientation)
    return result / np.linalg.norm(result)


def limit_rotation(orientation: np.ndarray, reference: np.ndarray, limit: float) -> np.ndarray:
    """
    :param orientation: A target orientation
    :param reference: The orientation it must stay near (the home orientation)
    :param limit: Largest allowed rotation angle from ``reference`` (radians)
    :return: ``orientation``, or the orientation at angle ``limit`` on the way to it
    """
    offset = quaternion_to_rotation_vector(quaternion_multiply(orientation, quaternion_conjugate(reference)))
    angle = float(np.linalg.norm(offset))
    if angle <= limit:
        return orientation
    return compose_rotation(reference, offset * (limit / angle))
