"""Grouping moving proposals into parts: proposals that move by one joint are one part."""

from __future__ import annotations

import numpy as np

from siam.geometry import axis_angle_error_deg, fit_plane, line_distance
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


SIBLING_SIZE_TOLERANCE = 0.2
"""A sibling front's size across the row (its height) within this share of the moved front's."""
SIBLING_MULTIPLE_TOLERANCE = 0.25
"""Its length along the row within this of a whole number of the moved front's width."""
SIBLING_PLANE_M = 0.03
"""Its centre within this (m) of the moved front's plane ..."""
SIBLING_NORMAL_DEG = 15.0
"""... its plane's normal within this (degrees) of the moved front's."""
SIBLING_MIN_POINTS = 20
"""Proposals smaller than this (points) are left alone."""
FRONT_MAX_UP = 0.7
"""A moved part whose face looks up or down more than this (|normal . z|) is a lid, not a front
in a row."""


def sibling_fronts(proposals: PartProposals, network_semantic: list[JointType], moving: np.ndarray,
                   joints: dict[int, JointEstimate], points: np.ndarray) -> tuple[PartProposals, list[JointType],
                                                                                  np.ndarray]:
    """Still proposals that are fronts like a moved one: split into them, each of its joint type.

    Fronts side by side in a row are mostly alike: a bank of drawers, a row of doors. The network,
    without motion to go by, takes flush neighbours as one proposal and guesses their type. A
    still proposal on the moved front's plane whose height matches the moved front's and whose
    width is ``k`` times the moved front's is ``k`` fronts like it, split into ``k`` equal slices
    along the row, of the moved part's joint type; one front stacked above or below it of its
    size is one like it too (a taller one is not a stack of them: a door under a drawer). The moved front is the moved proposal's points on its
    dominant plane; a lid (a face looking up) has no row. The pieces are appended after the
    proposals (a split proposal keeps its first piece in its place), so moving proposals keep
    their indices.

    Returns:
        the proposals, their network semantic and their moving flags.
    """
    masks, semantic, scores = list(proposals.masks), list(proposals.semantic), list(proposals.scores)
    net, flags = list(network_semantic), list(moving)
    done: set[int] = set()
    for m in [k for k in joints if moving[k] and proposals.masks[k].sum() >= SIBLING_MIN_POINTS]:
        front = _front_frame(points[proposals.masks[m]])
        if front is None:
            continue
        for k in [k for k in range(len(proposals.scores)) if not moving[k] and k not in done]:
            pieces = _as_siblings(points, masks[k], front)
            if pieces is None:
                continue
            done.add(k)
            masks[k], semantic[k] = pieces[0], joints[m].type
            for piece in pieces[1:]:
                masks.append(piece), semantic.append(joints[m].type), scores.append(scores[k])
                net.append(net[k]), flags.append(False)
    if len(masks) == len(proposals.scores) and semantic == list(proposals.semantic):
        return proposals, network_semantic, moving
    return PartProposals(np.stack(masks), semantic, np.asarray(scores, float)), net, np.asarray(flags, bool)


def _extent(t: np.ndarray) -> tuple[float, float]:
    """A robust extent of 1-D coordinates (2nd to 98th percentile)."""
    lo, hi = np.percentile(t, [2.0, 98.0])
    return float(lo), float(hi)


def _front_frame(part: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float] | None:
    """(centre, normal, row axis, column axis, width, height) of a moved part's front; None for
    a lid."""
    centre, axes, _ = fit_plane(part)
    normal = axes[2]
    if abs(normal[2]) > FRONT_MAX_UP:
        return None
    row = np.cross(normal, [0.0, 0.0, 1.0])
    row /= np.linalg.norm(row)
    column = np.cross(row, normal)
    face = part[np.abs((part - centre) @ normal) < SIBLING_PLANE_M]
    if len(face) < SIBLING_MIN_POINTS:
        return None
    (a0, a1), (b0, b1) = _extent(face @ row), _extent(face @ column)
    return (centre, normal, row, column, a1 - a0, b1 - b0) if min(a1 - a0, b1 - b0) > 0 else None


def _as_siblings(points: np.ndarray, mask: np.ndarray, front) -> list[np.ndarray] | None:
    """``mask`` split into the fronts like ``front`` it holds (see :func:`sibling_fronts`); None
    when it is no such front."""
    centre, normal, row, column, width, height = front
    if mask.sum() < SIBLING_MIN_POINTS:
        return None
    own = points[mask]
    own_centre, own_axes, _ = fit_plane(own)
    if abs(own_axes[2] @ normal) < np.cos(np.radians(SIBLING_NORMAL_DEG)) or \
            abs((own_centre - centre) @ normal) > SIBLING_PLANE_M:
        return None
    # Along a row any whole number of fronts; up a column only one front like it (a door under
    # a drawer of its width is common, and is no stack of drawers).
    for along, across, length, size, k_max in ((row, column, width, height, None), (column, row, height, width, 1)):
        (lo, hi), (c0, c1) = _extent(own @ along), _extent(own @ across)
        k = int(round((hi - lo) / length))
        if abs((c1 - c0) - size) > SIBLING_SIZE_TOLERANCE * size or k < 1 or (k_max is not None and k > k_max) or \
                abs((hi - lo) / length - k) > SIBLING_MULTIPLE_TOLERANCE:
            continue
        slot = np.clip(((points @ along - lo) / (hi - lo) * k).astype(int), 0, k - 1)
        return [mask & (slot == j) for j in range(k)]
    return None
