"""Small rigid-motion helpers shared by stages and evaluation."""

from __future__ import annotations

import numpy as np

from siam.types import JointType


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` (rad) about ``axis`` (Rodrigues; the axis is normalised)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def joint_transform(joint_type: JointType, axis: np.ndarray, origin: np.ndarray | None, delta: float) -> np.ndarray:
    """World-frame 4x4 motion of a part whose joint changes by ``delta`` (rad or m)."""
    T = np.eye(4)
    if joint_type is JointType.REVOLUTE:
        R = rotation_about(axis, delta)
        T[:3, :3] = R
        T[:3, 3] = origin - R @ origin
    else:
        T[:3, 3] = np.asarray(axis, float) / np.linalg.norm(axis) * delta
    return T


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (N x 3) moved by the 4x4 transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]
