"""Ground truth derived for evaluation: true scene flow, true part instances, joint transforms."""

from __future__ import annotations

import numpy as np

from siam.geometry import apply, joint_transform
from siam.types import GroundTruth, GTJoint, JointType

MIN_INSTANCE_POINTS = 20
"""A movable part counts as a ground-truth instance when this many cloud points lie on it."""


def _gt_joint_transform(j: GTJoint) -> np.ndarray:
    return joint_transform(j.type, j.axis, j.origin, j.delta)


def part_transforms(gt: GroundTruth) -> dict[int, np.ndarray]:
    """Pre → post world motion of every part (identity for parts that did not move).

    A part below a moved part in the kinematic tree moves with it.
    """
    joints = {j.part: j for j in gt.joints}
    cache: dict[int, np.ndarray] = {0: np.eye(4)}

    def motion(part: int) -> np.ndarray:
        if part not in cache:
            j = joints[part]
            cache[part] = motion(j.parent_part) @ _gt_joint_transform(j)
        return cache[part]

    return {p.id: motion(p.id) for p in gt.parts}


def true_flow(points: np.ndarray, labels: np.ndarray, gt: GroundTruth) -> np.ndarray:
    """Scene flow of ``points`` (N x 3, world, pre state) carrying ground-truth part ``labels``."""
    flow = np.zeros_like(points, dtype=np.float64)
    for part, T in part_transforms(gt).items():
        m = labels == part
        if m.any() and not np.allclose(T, np.eye(4)):
            flow[m] = apply(T, points[m]) - points[m]
    return flow


def true_instances(labels: np.ndarray, gt: GroundTruth, min_points: int = MIN_INSTANCE_POINTS) -> list[tuple[int, np.ndarray, JointType]]:
    """``(part id, mask, joint type)`` of every movable part with at least ``min_points`` points."""
    out = []
    for j in gt.joints:
        m = labels == j.part
        if m.sum() >= min_points:
            out.append((j.part, m, j.type))
    return out
