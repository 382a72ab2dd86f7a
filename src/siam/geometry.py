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


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares rigid 4x4 transform taking ``src`` onto ``dst`` (N x 3 each; Kabsch, no scale)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (N x 3) moved by the 4x4 transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]
