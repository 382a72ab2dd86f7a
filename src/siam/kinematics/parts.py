"""Grouping moving proposals into parts: proposals that move by one joint are one part."""

from __future__ import annotations

import numpy as np

from siam.geometry import axis_angle_error_deg, line_distance
from siam.types import JointEstimate, JointType, PartProposals


def same_motion(a: JointEstimate, b: JointEstimate, angle_deg: float = 3.0, distance: float = 0.02,
                relative_delta: float = 0.15) -> bool:
    """Two joint estimates describe one rigid motion (the same part, split into two proposals)."""
    if a.type is not b.type or axis_angle_error_deg(a.axis, b.axis) > angle_deg or float(a.axis @ b.axis) < 0:
        return False
    if abs(a.delta - b.delta) > relative_delta * max(a.delta, b.delta):
        return False
    return a.type is JointType.PRISMATIC or line_distance(a.origin, a.axis, b.origin, b.axis) <= distance


def part_labels(masks: np.ndarray, joints: dict[int, JointEstimate]) -> tuple[np.ndarray, dict[int, JointEstimate], dict[int, list[int]]]:
    """Per-point part label for reconstruction and export: 0 the static base, 1..P the moving parts.

    Moving proposals that move by the same joint are one part (segmentation may split a drawer
    front in two); the part keeps the joint of its largest proposal. Proposals that did not move
    belong to the base: no joint was observed for them.

    Args:
        masks: K x N proposal masks.
        joints: moving proposal index -> its estimated joint.

    Returns:
        labels (N), part id -> joint, part id -> the proposal indices it groups.
    """
    order = sorted(joints, key=lambda k: -int(masks[k].sum()))
    heads: dict[int, list[int]] = {}
    for k in order:
        home = next((h for h in heads if same_motion(joints[h], joints[k])), None)
        heads.setdefault(k if home is None else home, []).append(k)
    groups = {i + 1: members for i, members in enumerate(heads.values())}  # largest part first
    labels = np.zeros(masks.shape[1], np.int64)
    for part, members in groups.items():  # a point two parts claim goes to the larger
        for k in members:
            labels[masks[k] & (labels == 0)] = part
    return labels, {part: joints[members[0]] for part, members in groups.items()}, groups


def merge_groups(proposals: PartProposals, network_semantic: list[JointType], moving: np.ndarray,
                 joints: dict[int, JointEstimate], groups: dict[int, list[int]]) -> tuple[
                     PartProposals, list[JointType], np.ndarray, dict[int, JointEstimate], dict[int, int],
                     dict[int, list[int]]]:
    """One proposal per part: the proposals of a part (moving by one joint) become one, their
    union, scored by the best of them, at the place of the first.

    Returns:
        the proposals, their network semantic, moving flags and joints; the new index of every
        kept proposal (old -> new); the original proposals of each merged one (new -> old, only
        those merging two or more).
    """
    head = {min(members): sorted(members) for members in groups.values() if len(members) > 1}
    dropped = {k for members in head.values() for k in members[1:]}
    kept = [k for k in range(len(proposals.scores)) if k not in dropped]
    new = {old: i for i, old in enumerate(kept)}
    masks = np.stack([proposals.masks[head.get(k, [k])].any(axis=0) for k in kept]) if kept else proposals.masks
    scores = np.array([proposals.scores[head.get(k, [k])].max() for k in kept], float)
    merged = PartProposals(masks, [proposals.semantic[k] for k in kept], scores)
    return (merged, [network_semantic[k] for k in kept], moving[kept], {new[k]: e for k, e in joints.items() if k in new},
            new, {new[k]: members for k, members in head.items()})
