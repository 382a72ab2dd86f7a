"""Grouping moving proposals into parts: proposals that move by one joint are one part."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from siam.geometry import axis_angle_error_deg, fit_plane, line_distance, median_spacing, pair_components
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
SIBLING_FACE_M = 0.015
"""A still proposal's size is that of its points this close (m) to the moved front's plane: the
network's proposal often takes a strip of the carcass or plinth behind it along."""
TWIN_MARGIN_M = 0.01
"""A front like the moved one takes unclaimed points of its face this far (m) beyond its robust
outline (2nd to 98th percentile)."""
TWIN_LINK = 2.5
"""Unclaimed points of the moved front's plane this many median point spacings apart are one
stretch of it."""
TWIN_FILL = 0.6
"""An unclaimed stretch is a front like the moved one only when it holds at least this share of
the points the moved front's density puts in its outline."""
SEAM_BAND_M = 0.01
"""The dense cloud's points this close (m) to the moved front's plane are a still proposal's face."""
SEAM_REACH_M = 0.03
"""A dense point belongs to the proposal of its nearest cloud point when this close to it (m)."""
SEAM_BIN_M = 0.004
"""Bins (m) of a face's point count across the row."""
SEAM_SHARE = 0.25
"""A seam: a run of bins each holding less than this share of the face's median bin."""
SEAM_MIN_PIECE = 0.4
"""Pieces a seam leaves are at least this share of the moved front's smaller side."""
FRONT_MAX_UP = 0.7
"""A moved part whose face looks up or down more than this (|normal . z|) is a lid, not a front
in a row."""


def sibling_fronts(proposals: PartProposals, network_semantic: list[JointType], moving: np.ndarray,
                   joints: dict[int, JointEstimate], points: np.ndarray,
                   dense: np.ndarray | None = None) -> tuple[PartProposals, list[JointType], np.ndarray]:
    """Still proposals that are fronts like a moved one: split into them, each of its joint type.

    Fronts side by side in a row are mostly alike: a bank of drawers, a row of doors. The network,
    without motion to go by, takes flush neighbours as one proposal and guesses their type. A
    still proposal on the moved front's plane whose height matches the moved front's and whose
    width is ``k`` times the moved front's is ``k`` fronts like it, split into ``k`` equal slices
    along the row, of the moved part's joint type; one front stacked above or below it of its
    size is one like it too (a taller one is not a stack of them: a door under a drawer). Before
    that, a still proposal on the plane is cut at its seams across the row: where the ``dense``
    cloud (the pre observation before sampling) sees through its face in a gap between flush
    fronts (see :func:`_seam_pieces`); each piece is then a front like the moved one, or split
    into them, or keeps the network's semantic. The moved front is the moved proposal's points
    on its dominant plane; a lid (a face looking up) has no row. A front like the moved one
    scores as the moved proposal did when the network scored it lower (the robot moved its
    twin) and takes the points of its face no proposal holds (:func:`_complete_twins`); a front
    like it that no proposal holds at all becomes one (:func:`_unclaimed_twins`). The pieces are
    appended after the proposals (a split proposal keeps its first piece in its place), so moving
    proposals keep their indices.

    Returns:
        the proposals, their network semantic and their moving flags.
    """
    masks, semantic, scores = list(proposals.masks), list(proposals.semantic), list(proposals.scores)
    net, flags = list(network_semantic), list(moving)
    done: set[int] = set()
    twins: list[tuple[int, tuple]] = []
    fronts: list[tuple[int, tuple]] = []
    owner = None if dense is None else _nearest_within(points, dense, SEAM_REACH_M)
    for m in [k for k in joints if moving[k] and proposals.masks[k].sum() >= SIBLING_MIN_POINTS]:
        front = _front_frame(points[proposals.masks[m]])
        if front is None:
            continue
        fronts.append((m, front))
        for k in [k for k in range(len(proposals.scores)) if not moving[k] and k not in done]:
            pieces = _fronts_in(points, dense, owner, masks[k], semantic[k], front, joints[m].type)
            if pieces is None:
                continue
            done.add(k)
            own, twin = scores[k], proposals.scores[m]
            (masks[k], semantic[k], like), rest = pieces[0], pieces[1:]
            scores[k] = max(own, twin) if like else own
            twins += [(k, front)] if like else []
            for piece, kind, like in rest:
                twins += [(len(masks), front)] if like else []
                masks.append(piece), semantic.append(kind), scores.append(max(own, twin) if like else own)
                net.append(net[k]), flags.append(False)
    _complete_twins(points, masks, twins)
    for m, front in fronts:
        for piece in _unclaimed_twins(points, masks, front):
            masks.append(piece), semantic.append(joints[m].type), scores.append(float(proposals.scores[m]))
            net.append(joints[m].type), flags.append(False)
    if len(masks) == len(proposals.scores) and semantic == list(proposals.semantic) and \
            np.array_equal(scores, proposals.scores) and np.array_equal(np.stack(masks), proposals.masks):
        return proposals, network_semantic, moving
    return PartProposals(np.stack(masks), semantic, np.asarray(scores, float)), net, np.asarray(flags, bool)


def _complete_twins(points: np.ndarray, masks: list[np.ndarray], twins: list[tuple[int, tuple]]) -> None:
    """Each front like the moved one (``masks[i]`` for ``(i, front)`` in ``twins``) takes the points
    no proposal holds on its face: on the moved front's plane, inside its outline and
    ``TWIN_MARGIN_M`` beyond (the network often leaves part of a front to none)."""
    for i, front in twins:
        centre, normal, row, column = front[:4]
        claimed = np.any(masks, axis=0)
        on_face = np.abs((points - centre) @ normal) < SIBLING_FACE_M
        if not (masks[i] & on_face).any():
            continue
        inside = on_face.copy()
        for axis in (row, column):
            lo, hi = _extent(points[masks[i] & on_face] @ axis)
            inside &= (points @ axis >= lo - TWIN_MARGIN_M) & (points @ axis <= hi + TWIN_MARGIN_M)
        masks[i] = masks[i] | (inside & ~claimed)


def _unclaimed_twins(points: np.ndarray, masks: list[np.ndarray], front) -> list[np.ndarray]:
    """Fronts like the moved one among the points no proposal holds: each connected stretch of
    them on the moved front's plane (linked through steps of ``TWIN_LINK`` median point spacings)
    that is one front like it, or a row of them (:func:`_as_siblings`), as densely covered
    (:func:`_filled`); the network left a whole front to no proposal."""
    centre, normal = front[0], front[1]
    free = ~np.any(masks, axis=0) & (np.abs((points - centre) @ normal) < SIBLING_FACE_M)
    idx = np.flatnonzero(free)
    if len(idx) < SIBLING_MIN_POINTS:
        return []
    pairs = cKDTree(points[idx]).query_pairs(TWIN_LINK * median_spacing(points), output_type="ndarray")
    label = pair_components(len(idx), pairs[:, 0], pairs[:, 1])
    found = []
    for c in np.unique(label):
        mask = np.zeros(len(points), bool)
        mask[idx[label == c]] = True
        found += [piece for piece in _as_siblings(points, mask, front) or [] if _filled(points, piece, front)]
    return found


def _filled(points: np.ndarray, piece: np.ndarray, front) -> bool:
    """Whether ``piece`` covers its outline as densely as the moved front covers its own, within
    ``TWIN_FILL`` (a strip of wall round a door has a door's outline, not its points)."""
    row, column, density = front[2], front[3], front[6]
    if not piece.any():
        return False
    (a0, a1), (b0, b1) = _extent(points[piece] @ row), _extent(points[piece] @ column)
    return piece.sum() >= TWIN_FILL * density * (a1 - a0) * (b1 - b0)


def _nearest_within(points: np.ndarray, dense: np.ndarray, reach: float) -> np.ndarray:
    """Index of each dense point's nearest cloud point; ``len(points)`` when none is within
    ``reach``."""
    return cKDTree(points).query(dense, distance_upper_bound=reach)[1]


def _fronts_in(points, dense, owner, mask, kind, front,
               moved_kind) -> list[tuple[np.ndarray, JointType, bool]] | None:
    """The fronts (mask, joint type, whether like the moved one) a still proposal holds: cut at
    its seams, each piece a front like the moved one (or several, :func:`_as_siblings`) of the
    moved part's type, else of the proposal's own; None when it is not on the moved front's
    plane or holds neither. A cut stands only when it leaves a front like the moved one and no
    piece under ``SIBLING_MIN_POINTS``: a wall or an apron with a gap in it stays one proposal."""
    if not _on_plane(points, mask, front):
        return None
    cut = [mask] if dense is None else _seam_pieces(points, dense, owner, mask, front)
    likes = [_as_siblings(points, piece, front) for piece in cut]
    if len(cut) > 1 and (all(like is None for like in likes) or min(p.sum() for p in cut) < SIBLING_MIN_POINTS):
        cut, likes = [mask], [_as_siblings(points, mask, front)]
    if len(cut) == 1 and likes[0] is None:
        return None
    return [front_kind for piece, like in zip(cut, likes)
            for front_kind in ([(p, moved_kind, True) for p in like] if like is not None else [(piece, kind, False)])]


def _on_plane(points: np.ndarray, mask: np.ndarray, front) -> bool:
    """Whether the proposal ``mask`` is big enough and lies on the moved front's plane."""
    centre, normal = front[0], front[1]
    if mask.sum() < SIBLING_MIN_POINTS:
        return False
    own_centre, own_axes, _ = fit_plane(points[mask])
    return abs(own_axes[2] @ normal) >= np.cos(np.radians(SIBLING_NORMAL_DEG)) and \
        abs((own_centre - centre) @ normal) <= SIBLING_PLANE_M


def _seam_pieces(points: np.ndarray, dense: np.ndarray, owner: np.ndarray, mask: np.ndarray, front) -> list[np.ndarray]:
    """``mask`` cut at its seams across the row: runs where its face, in the dense cloud, holds
    almost no point (a gap between flush fronts, seen through), leaving pieces of at least
    ``SEAM_MIN_PIECE`` of the moved front's smaller side. Seams along the row are not looked
    for: the lower front's top edge fills a horizontal gap seen from above, and a handle's
    shadow across a narrow front is such a run."""
    centre, normal, row, width, height = front[0], front[1], front[2], front[4], front[5]
    mine = np.append(mask, False)[owner] & (np.abs((dense - centre) @ normal) < SEAM_BAND_M)
    if mine.sum() < SIBLING_MIN_POINTS:
        return [mask]
    cuts = _seams(dense[mine] @ row, SEAM_MIN_PIECE * min(width, height))
    if not cuts:
        return [mask]
    slot = np.searchsorted(cuts, points @ row)
    return [piece for piece in (mask & (slot == j) for j in range(len(cuts) + 1)) if piece.any()]


def _seams(t: np.ndarray, min_piece: float) -> list[float]:
    """Middles of the runs of near-empty bins of 1-D coordinates ``t`` that leave at least
    ``min_piece`` on either side (see :func:`_seam_pieces`)."""
    lo, hi = _extent(t)
    counts, edges = np.histogram(t, bins=np.arange(lo, hi + SEAM_BIN_M, SEAM_BIN_M))
    if not (counts > 0).any():
        return []
    low = np.concatenate([[False], counts < SEAM_SHARE * np.median(counts[counts > 0]), [False]])
    starts, ends = np.flatnonzero(low[1:] & ~low[:-1]), np.flatnonzero(~low[1:] & low[:-1])
    cuts, last = [], lo
    for middle in 0.5 * (edges[starts] + edges[ends]):
        if middle - last >= min_piece and hi - middle >= min_piece:
            cuts.append(float(middle))
            last = middle
    return cuts


def _extent(t: np.ndarray) -> tuple[float, float]:
    """A robust extent of 1-D coordinates (2nd to 98th percentile)."""
    lo, hi = np.percentile(t, [2.0, 98.0])
    return float(lo), float(hi)


def _front_frame(part: np.ndarray) -> tuple | None:
    """(centre, normal, row axis, column axis, width, height, points per m² of its face) of a
    moved part's front; None for a lid."""
    centre, axes, _ = fit_plane(part)
    normal = axes[2]
    if abs(normal[2]) > FRONT_MAX_UP:
        return None
    row = np.cross(normal, [0.0, 0.0, 1.0])
    row /= np.linalg.norm(row)
    column = np.cross(row, normal)
    off_plane = np.abs((part - centre) @ normal)
    face = part[off_plane < SIBLING_PLANE_M]
    if len(face) < SIBLING_MIN_POINTS:
        return None
    (a0, a1), (b0, b1) = _extent(face @ row), _extent(face @ column)
    if min(a1 - a0, b1 - b0) <= 0:
        return None
    density = np.sum(off_plane < SIBLING_FACE_M) / ((a1 - a0) * (b1 - b0))
    return centre, normal, row, column, a1 - a0, b1 - b0, float(density)


def _as_siblings(points: np.ndarray, mask: np.ndarray, front) -> list[np.ndarray] | None:
    """``mask`` split into the fronts like ``front`` it holds (see :func:`sibling_fronts`); None
    when it is no such front."""
    centre, normal, row, column, width, height = front[:6]
    if not _on_plane(points, mask, front):
        return None
    own = points[mask]
    own = own[np.abs((own - centre) @ normal) < SIBLING_FACE_M]  # not the carcass it took along
    if len(own) < SIBLING_MIN_POINTS:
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
