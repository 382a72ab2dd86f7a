"""Scene flow from the pre- to the post-interaction cloud: a training-free, rigid-motion-aware fit.

One interaction moves one part rigidly and leaves the rest still. So the flow is piecewise rigid,
and instead of regressing a free 3D vector per point (the paper's DiffFlow3D, whose weights we
cannot download) we estimate the one rigid motion and which points follow it:

1. *Evidence of change is free space*: dense pre points that the post camera now sees past (they
   left), and post points that the pre camera saw past (they arrived). Points merely hidden
   behind something prove nothing.
2. *Motion hypotheses*: the grasp point's path while the gripper was closed (its displacement,
   and the rotation about the circle it swept; a real robot records the same path) and the
   centroid shift between the changed sets. Each is kept as is and refined by trimmed ICP.
3. *Score*: the share of left points the motion carries onto observed post surface, and of
   arrived points its inverse carries back onto pre surface (explained 1, hidden 1/2, seen
   through 0), times a Gaussian of how far the motion carries the grasped point from where the
   gripper took it. Two views alone can be ambiguous (a lid whose outer face turns edge-on);
   the held grasp point is not.
4. *Assignment*: each sampled point follows the motion or stands still, whichever the post frame
   supports; ties are voted by decided neighbours. Then one ICP refinement on the whole moving
   part, kept only if it scores at least as well, and a final assignment.
5. *Grasp pin*: when the motion still carries the grasped point 5-25 mm from where the gripper
   let go (a box lid's top face fitted onto its underside), its translation is corrected by that
   miss; the surfaces' rotation stands.

Measured against a neural-scene-flow-prior fit on simulated captures (docs/benchmarks.md), this
is 5-100x more accurate on moving points at about a hundredth of the time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import ClassVar

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from siam.camera import observed_depth
from siam.config_check import check_config
from siam.geometry import (
    apply,
    joint_transform,
    median_spacing,
    one_joint_motion,
    pair_components,
    rotation_angle_deg,
    rotation_axis,
    screw_centre,
    screw_path,
)
from siam.perceive.cloud import ObjectCloud
from siam.registration import grasp_path, pca_normals, pin_to_grasp, trimmed_icp
from siam.types import EETrajectory, JointType, RGBDFrame, SceneFlow, SolverStatus, unit


@dataclass(frozen=True)
class FlowConfig:
    """Rigid-motion-aware scene flow."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"grasp_tolerance", "icp_trim", "max_icp_points", "static_threshold",
                                                    "tie_link_spacings", "tie_step_m", "tie_surface_deg", "vote_neighbours"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"coupled_same_body_share", "held_point_fallback", "icp_trim",
                                                    "tie_component_share"})

    static_threshold: float = 0.008
    """A pre point with a post point this close (m) has not changed."""
    static_threshold_z2: float = 0.0
    """Added to ``static_threshold`` per m^2 of the point's depth, for a sensor whose error grows
    with the square of depth; noise-aware modelling (``siam model --noise-aware``) sets it from
    the noise it measures when that is above the reference."""
    min_changed_points: int = 40
    """Fewer changed dense points than this means nothing moved."""
    icp_iterations: int = 40
    """Iterations of trimmed ICP per hypothesis."""
    icp_trim: float = 0.7
    """Fraction of closest correspondences each ICP step fits."""
    max_icp_points: int = 3000
    """Changed pre points used by ICP (random subset when more)."""
    vote_neighbours: int = 8
    """Decided neighbours that vote on a point neither hypothesis explains better."""
    tie_radius: float = 0.025
    """Radius (m) of the vote on points that both standing still and the motion explain."""
    tie_spacings: float = 0.0
    """... widened to this many median point spacings of the sampled cloud (0: not widened).
    Noise-aware modelling sets it to 3 where the depth noise is above the reference: the wider
    evidence tolerance then leaves more points undecided (near a hinge, along a sliding drawer),
    and the 2,048 points of a full-size object lie 2-5 cm apart, where 2.5 cm finds no decided
    neighbour. With exact or lightly noisy depth, undecided points are a plane the motion maps
    onto itself (a carcass a drawer slides along), which a wide vote would wrongly move."""
    tie_component_share: float = 0.8
    """A smooth piece of points both hypotheses explain moves as a whole when at least this share
    of the decided points round it moved (1: point by point only) ..."""
    tie_link_spacings: float = 2.0
    """... its points linked within this many median point spacings ..."""
    tie_surface_deg: float = 15.0
    """... whose normals agree within this (degrees) ..."""
    tie_step_m: float = 0.003
    """... and with no step along the normal over this (m): a drawer's bottom 5 mm above its
    carcass's floor is another piece."""
    use_trajectory: bool = True
    """Seed the motion from the end-effector path while the gripper was closed."""
    grasp_tolerance: float = 0.025
    """How far (m) a motion may carry the grasped point from where the gripper took it."""
    icp_seed: int = 0
    """Seed of the ICP point subsets."""
    coupled_motion: bool = True
    """Look for a second part that moved by a motion of its own (a double door whose second
    leaf follows the first, one handle opening both) in the change the first motion leaves
    unexplained (off: one moving part)."""
    coupled_min_support: float = 0.85
    """... accepted when it explains that change at least this well (the score of the module
    docstring, without the grasp terms: nobody held it) ..."""
    coupled_min_points: int = 20
    """... and moves at least this many sampled points that the first motion does not."""
    coupled_min_rotation_deg: float = 4.0
    """... a turn about a fixed axis when it turns at least this much, otherwise a slide."""
    coupled_hinge_m: float = 0.04
    """... and a turn's axis passes within this (m) of the part's changed points, beyond the band
    next to the axis whose points move less than the flow's evidence tolerance and so show no
    change (nobody held the part: a turn about a line shifted along a door's own face explains
    its change as well, but a hinge lies on its part)."""
    coupled_distinct_m: float = 0.03
    """... and carries its points, by the median, at least this far (m) from where the first
    motion would: otherwise it is the first part's own motion again."""
    coupled_same_body_share: float = 0.1
    """... and lands under this share of the first part's points on the post surface, of those away
    from its own (a refit of the first part's own motion landed a fifth of a lid's, all of them
    counted; a door turning the other way, 2-3%, and 10% with the strip at the leaves' seam)."""
    coupled_clearance_m: float = 0.03
    """Change within this of the first moving part (before or after its motion) is its own."""
    held_point_fallback: float = 0.25
    """When the best motion explains the change less well than this (the score: a motion that
    hides all it moves scores 0.5, so below a quarter most of the evidence contradicts it), the
    fits to the changed points that missed the held point by more than ``grasp_tolerance`` are
    tried again, each set to carry it where the gripper let go, and the best is taken when it
    scores at least 0.5; a door held 3 cm from its hinge drew a 2 cm path, too short to show its
    arc, and its turn, which the surfaces showed, missed the held point (0.15 without; 0.998
    with). Not sooner: a box lid's right turn, at 0.499, gave way to such a fit at 0.503 and its
    axis went 0.04 -> 0.48 degrees off, and on a synthetic door such fits beat part refinements
    with the better axis. Not below 0.5: where nothing moved and the gripper held the static
    base, such fits to the noise scored 0.31-0.50 and made up a 19-degree joint on a
    refrigerator."""
    grasp_pin: float = 0.005
    """When the motion carries the grasped point farther than this (m), but no farther than
    ``grasp_tolerance``, from where the gripper let go, it is shifted to carry it there exactly
    (the held point followed the part to within 1-3 mm in simulation, while views before and
    after need not share a surface). 0: never."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class FlowEstimate:
    """Scene flow on the sampled pre cloud, and the rigid motion it came from."""

    flow: SceneFlow
    moving: np.ndarray  # N bool: the point follows the estimated motion
    T_motion: np.ndarray  # 4 x 4 world-frame motion of the moving points, pre -> post
    n_changed: int  # dense pre points the post camera sees past (they left)
    support: float  # score of T_motion in [0, 1] (see the module docstring)
    hypothesis: str  # which initial guess won
    status: SolverStatus
    changed_centroid: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where change was seen
    n_arrived: int = 0  # dense post points the pre camera saw past (they arrived)
    coupled: np.ndarray | None = None  # 4 x 4 motion of a second part that moved too (None: none)
    motion_of: np.ndarray | None = None  # N int: which motion each point follows (0 none, 1 T_motion, 2 coupled)


ARC_TILTS_DEG = np.arange(-15.0, 15.1, 1.5)
"""Axis tilts about the held point's chord (from the plane fitted to its path) the tilted
grasp-rotation hypothesis tries: the fitted plane was up to 14 degrees off on tabletop doors and
flaps, 1-3 degrees on full-size ones (a larger tilt range let wrong axes score best on small
turns)."""


def _circle_rotation(path: np.ndarray, score=None) -> np.ndarray | None:
    """Rotation that carries the path's start to its end about the circle the path sweeps.

    Without ``score``: about the normal of the plane fitted to the path. That plane is ill-defined
    on a short arc: the hand strays 3-6 mm off it while the arc bows 5-10 mm from its chord, and
    the fitted axis tilts up to 14 degrees. A rotation's axis is square to the chord from start to
    end: with ``score`` (a motion's score), every axis tilted by ``ARC_TILTS_DEG`` about the
    chord from the plane's (made square to the chord) is tried, each with the circle fitted in
    the plane square to it. The guess is the middle of the best scored tilts
    (:func:`_plateau_centre`), or None when those score no better than the plane's own axis
    (``ARC_CLEARLY_BETTER``).
    """
    chord = path[-1] - path[0]
    if np.linalg.norm(chord) < 0.005:
        return None
    u = unit(chord)
    if np.max(np.linalg.norm(np.cross(path - path[0], u), axis=1)) < 0.002:
        return None  # a straight path: no rotation to read
    plane = np.linalg.svd(path - path.mean(axis=0))[2][2]
    if score is None:
        return _rotation_about_fitted_circle(path, plane)
    normal = unit(plane - (plane @ u) * u)

    def about(tilt: float) -> np.ndarray:
        axis = np.cos(np.radians(tilt)) * normal + np.sin(np.radians(tilt)) * np.cross(u, normal)
        return _rotation_about_fitted_circle(path, axis)

    scores = np.array([score(about(t)) for t in ARC_TILTS_DEG])
    if scores[np.argmin(np.abs(ARC_TILTS_DEG))] >= scores.max() - ARC_CLEARLY_BETTER:
        return None  # the score does not resolve the tilt better than the path's own plane
    return about(_plateau_centre(ARC_TILTS_DEG, scores))


ARC_CLEARLY_BETTER = 0.03
"""A tilted axis is tried only when it scores this much better than the path plane's: differences
of a few hundredths come from noise in the score and the tilt it picked was 1-4 degrees worse on
full-size lids and safes, whose long arcs fix the plane well; on tabletop doors and flaps the
plane's axis scored 0.05-0.35 below the best."""


ARC_PLATEAU = 0.01
"""Tilts scoring within this of the best, next to it, explain the change alike (a tolerance band,
about 3 degrees wide on either side of the true axis): the middle of them is the guess."""


def _plateau_centre(values: np.ndarray, scores: np.ndarray) -> float:
    """The middle of the run of ``values`` around the best scored one whose scores lie within
    ``ARC_PLATEAU`` of the best."""
    best = int(np.argmax(scores))
    near = scores >= scores[best] - ARC_PLATEAU
    lo = hi = best
    while lo > 0 and near[lo - 1]:
        lo -= 1
    while hi < len(values) - 1 and near[hi + 1]:
        hi += 1
    return float((values[lo] + values[hi]) / 2)


def _rotation_about_fitted_circle(path: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The rotation about ``axis`` (unit) through the centre of the circle fitted to the path
    projected on the plane square to it, carrying the path's start to its end."""
    c = path.mean(axis=0)
    e1 = unit(np.cross(axis, [1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.cross(axis, [0.0, 1.0, 0.0]))
    e2 = np.cross(axis, e1)
    uv = np.stack([(path - c) @ e1, (path - c) @ e2], axis=1)
    # Algebraic circle fit: u^2 + v^2 = 2 a u + 2 b v + r^2 - a^2 - b^2.
    A = np.column_stack([2 * uv, np.ones(len(uv))])
    (a, b, _), *_ = np.linalg.lstsq(A, (uv ** 2).sum(axis=1), rcond=None)
    center = c + a * e1 + b * e2
    r0, r1 = path[0] - center, path[-1] - center
    angle = np.arctan2(np.dot(np.cross(r0, r1), axis), np.dot(r0, r1))
    return joint_transform(JointType.REVOLUTE, axis, center, float(angle))


EXPLAINED, HIDDEN, CONTRADICTED = 0, 1, 2
PIECE_NORMAL_NEIGHBOURS = 16


def _evidence(points: np.ndarray, frame: RGBDFrame, tree: cKDTree, cfg: FlowConfig) -> np.ndarray:
    """Per point, what ``frame`` says about a surface there: EXPLAINED (a measured point is
    within the tolerance), HIDDEN (no reading, or something nearer the camera covers it) or
    CONTRADICTED (the camera saw past it, so nothing is there). The tolerance is
    ``static_threshold`` plus ``static_threshold_z2`` times the point's depth squared."""
    seen, z = observed_depth(frame, points)
    tol = _tolerance_at(z, cfg)
    d, _ = tree.query(points, distance_upper_bound=float(tol.max(initial=cfg.static_threshold)), workers=-1)
    out = np.full(len(points), HIDDEN, dtype=np.int8)
    out[(seen > z + tol)] = CONTRADICTED
    out[d <= tol] = EXPLAINED
    return out


def _assign(P: np.ndarray, T: np.ndarray, post_frame: RGBDFrame, tree_post: cKDTree, cfg: FlowConfig) -> np.ndarray:
    """Which points follow ``T``: the hypothesis ("still" or "moved by T") the post frame supports
    better. Points hidden either way follow the vote of their nearest decided neighbours; points
    both explain (a plane the motion maps onto itself, a hinge) are settled by :func:`_settle_ties`."""
    still = _evidence(P, post_frame, tree_post, cfg)
    moved = _evidence(apply(T, P), post_frame, tree_post, cfg)
    moving = moved < still
    sure = np.nonzero(moved != still)[0]
    if len(sure) < cfg.vote_neighbours:
        return moving
    sure_tree = cKDTree(P[sure])
    hidden = np.nonzero((moved == still) & (still != EXPLAINED))[0]
    if len(hidden):
        _, nn = sure_tree.query(P[hidden], k=cfg.vote_neighbours)
        moving[hidden] = moving[sure][nn].mean(axis=1) > 0.5
    both = np.nonzero((moved == still) & (still == EXPLAINED))[0]
    if len(both):
        shift = np.linalg.norm(apply(T, P[both]) - P[both], axis=1)
        moving[both] = _settle_ties(P, both, shift, moving[sure], sure_tree, cfg)
    return moving


def _settle_ties(P: np.ndarray, both: np.ndarray, shift: np.ndarray, sure_moving: np.ndarray, sure_tree: cKDTree,
                 cfg: FlowConfig) -> np.ndarray:
    """Whether each of the ``both`` points (explained standing still and moved alike) moved: when
    most decided points within ``tie_radius`` (or ``tie_spacings`` point spacings) of it moved.

    A surface the motion maps onto itself shows its motion only at its rim (a drawer's bottom seen
    from above, a panel sliding in its own plane: only its edges leave or arrive), and its inside
    lies farther than that from any decided point. So each smooth piece of such points (linked
    within ``tie_link_spacings`` point spacings, along one surface: normals within
    ``tie_surface_deg`` and no step over ``tie_step_m``) moves as a whole when at least
    ``tie_component_share`` of the decided points round it moved, and when the motion carries
    it, by the median of ``shift`` (m), farther than ``static_threshold``: a piece both explain
    because it barely moves (the strip along a lid's hinge) is no sliding surface."""
    tree = cKDTree(P)
    spacing = median_spacing(P, tree)
    radius = max(cfg.tie_radius, cfg.tie_spacings * spacing)
    d, nn = sure_tree.query(P[both], k=cfg.vote_neighbours, distance_upper_bound=radius)
    close = np.isfinite(d)
    votes = np.where(close, sure_moving[np.minimum(nn, len(sure_moving) - 1)], False).sum(axis=1)
    n_close = close.sum(axis=1)
    out = (n_close >= 3) & (votes > n_close / 2)
    if cfg.tie_component_share >= 1.0 or len(both) < 2:
        return out
    pieces = _surface_pieces(P, tree, both, cfg.tie_link_spacings * spacing, cfg)
    rim = np.bincount(pieces, weights=n_close)
    rim_moving = np.bincount(pieces, weights=votes) / np.maximum(rim, 1)
    slides = np.array([np.median(shift[pieces == k]) > cfg.static_threshold for k in range(pieces.max() + 1)])
    return out | ((rim >= 3) & (rim_moving >= cfg.tie_component_share) & slides)[pieces]


def _surface_pieces(P: np.ndarray, tree: cKDTree, idx: np.ndarray, link: float, cfg: FlowConfig) -> np.ndarray:
    """Piece label of each point ``P[idx]``: two of them are linked when within ``link`` (m) on one
    smooth surface (normals from all of ``P``; ``tree`` its KD-tree)."""
    normals = pca_normals(P[idx], tree, PIECE_NORMAL_NEIGHBOURS)
    Q = P[idx]
    pairs = cKDTree(Q).query_pairs(link, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    along = np.abs(np.einsum("ij,ij->i", normals[i], normals[j])) > np.cos(np.radians(cfg.tie_surface_deg))
    flush = np.abs(np.einsum("ij,ij->i", Q[j] - Q[i], normals[i])) < cfg.tie_step_m
    keep = along & flush
    return pair_components(len(Q), i[keep], j[keep])


def estimate_flow(pre: ObjectCloud, post: ObjectCloud, pre_frame: RGBDFrame, post_frame: RGBDFrame,
                  trajectory: EETrajectory | None = None, cfg: FlowConfig = FlowConfig()) -> FlowEstimate:
    """Scene flow of the sampled ``pre`` cloud towards the ``post`` cloud.

    Args:
        pre, post: object clouds cut from ``pre_frame`` and ``post_frame``.
        trajectory: the end-effector path, for motion hypotheses (optional).

    Returns:
        A :class:`FlowEstimate`; its status is ``FAILED`` with zero flow when fewer than
        ``cfg.min_changed_points`` points changed (the caller decides whether that is an error).
    """
    rng = np.random.default_rng(cfg.icp_seed)
    P = pre.sampled.points
    pre_dense, post_dense = pre.dense.points, post.dense.points
    tree_post, tree_pre = cKDTree(post_dense), cKDTree(pre_dense)
    # Evidence of motion is free space: the post camera sees past a pre point (it left), or the
    # pre camera saw past a post point (it arrived). Points merely hidden prove nothing.
    left = pre_dense[_evidence(pre_dense, post_frame, tree_post, cfg) == CONTRADICTED]
    arrived = post_dense[_evidence(post_dense, pre_frame, tree_pre, cfg) == CONTRADICTED]
    centroid = left.mean(axis=0) if len(left) else np.zeros(3)
    zero = SceneFlow(points=P, flow=np.zeros_like(P))
    if max(len(left), len(arrived)) < cfg.min_changed_points:
        return FlowEstimate(zero, np.zeros(len(P), bool), np.eye(4), len(left), 0.0, "none",
                            SolverStatus.FAILED, centroid, len(arrived))
    # A part moving straight towards the camera leaves nothing behind that the post camera sees
    # past (only points arrive), one moving straight away brings nothing new: one side suffices,
    # registered the other way when the part left nothing.
    reverse = len(left) < cfg.min_changed_points
    src = arrived if reverse else left
    if len(src) > cfg.max_icp_points:
        src = src[rng.choice(len(src), cfg.max_icp_points, replace=False)]

    path = grasp_path(trajectory) if cfg.use_trajectory else None
    # Score both ways: the motion must carry what left onto the post cloud and bring what arrived
    # back onto the pre cloud; a fit sliding the left points along a surface fails the second.
    other = left if reverse else arrived
    back = other if len(other) <= cfg.max_icp_points else other[rng.choice(len(other), cfg.max_icp_points, replace=False)]
    fwd, bwd = (back, src) if reverse else (src, back)
    score = _MotionScore(fwd, bwd, pre_frame, post_frame, tree_pre, tree_post, path, cfg)
    hypotheses = _hypotheses(left, arrived, path, tree_pre, tree_post, pre_dense, post_dense, cfg.min_changed_points,
                             score)
    fits, icp_fits = _fitted_hypotheses(hypotheses, src, reverse, tree_pre, tree_post, pre_dense, post_dense, score,
                                        cfg)
    refine = partial(_refine_on_part, P, pre_dense, post_dense, tree_post, post_frame, score=score, rng=rng, cfg=cfg)
    T, support, name, moving = _best_refined(fits, icp_fits, refine, score, cfg)
    T_pinned = pin_to_grasp(T, None if path is None else (path[0], path[-1]), cfg.grasp_pin, cfg.grasp_tolerance)
    if T_pinned is not T:
        T, name = T_pinned, f"{name} + grasp pin"
        moving = _assign(P, T, post_frame, tree_post, cfg)
    flow = np.where(moving[:, None], apply(T, P) - P, 0.0)
    coupled = _coupled_motion(P, moving, T, left, arrived, pre, post, pre_frame, post_frame, rng, cfg) \
        if cfg.coupled_motion else None
    motion_of = moving.astype(np.int64)
    if coupled is not None:
        T2, support2, follows = coupled
        flow = np.where(follows[:, None], apply(T2, P) - P, flow)
        motion_of[follows] = 2
        name = f"{name}; a second part moved too (support {support2:.2f})"
    return FlowEstimate(SceneFlow(points=P, flow=flow), motion_of > 0, T, len(left), float(support), name,
                        SolverStatus.CONVERGED, centroid, len(arrived),
                        coupled=None if coupled is None else coupled[0], motion_of=motion_of)


TILTED = "grasp rotation, tilted"


def _best_refined(fits: list, icp_fits: list, refine, score, cfg: FlowConfig) -> tuple[np.ndarray, float, str, np.ndarray]:
    """The best fit refined on the part (``refine``): (motion, score, name, moving points). When it
    explains the change less than ``held_point_fallback``, the ICP fits (``icp_fits``: (name,
    motion)) that missed the held point are scored set to carry it (:func:`_pinned_to_held_point`)."""
    best = refine(fits[0][2], fits[0][0], fits[0][1])
    if fits[0][1].startswith(TILTED):
        # The tilt was read from the score: the path plane's own hypothesis, refined on the part as
        # well, may still explain the change better (a small turn, whose arc barely bows).
        plain = next(f for f in fits if not f[1].startswith(TILTED))
        best = max(best, refine(plain[2], plain[0], plain[1]), key=lambda r: r[1])  # the first of equals
    pinned = _pinned_to_held_point(icp_fits, score, cfg) if best[1] < cfg.held_point_fallback else []
    if pinned and pinned[0][0] >= _MotionScore.CREDIT[HIDDEN]:
        # Nothing explains the change: a fit to the surfaces that got the turn right but missed
        # the held point may, set to carry it where it went, when it then explains it at least as
        # well as a motion that hid all it moved (not noise round a static base the gripper held).
        best = max(best, refine(pinned[0][2], pinned[0][0], pinned[0][1]), key=lambda r: r[1])
    return best


def _fitted_hypotheses(hypotheses: dict[str, np.ndarray], src: np.ndarray, reverse: bool, tree_pre: cKDTree,
                       tree_post: cKDTree, pre_dense: np.ndarray, post_dense: np.ndarray, score,
                       cfg: FlowConfig) -> tuple[list[tuple[float, str, np.ndarray]], list[tuple[str, np.ndarray]]]:
    """(score, name, motion) of each hypothesis, as guessed or refined by ICP (``src``: the changed
    points, of the post cloud when ``reverse``), whichever scores better, best first (ties: in
    the order of ``hypotheses``); and (name, motion) of each one refined by ICP."""
    fits, icp_fits = [], []
    for name, T0 in hypotheses.items():
        if reverse:
            T_icp = np.linalg.inv(trimmed_icp(src, tree_pre, pre_dense, np.linalg.inv(T0), cfg.icp_iterations,
                                              cfg.icp_trim))
        else:
            T_icp = trimmed_icp(src, tree_post, post_dense, T0, cfg.icp_iterations, cfg.icp_trim)
        # ICP on a partial, partly hidden set can drift from a good start: keep whichever is better.
        s0, s1 = score(T0), score(T_icp)
        fits.append((s0, name, T0) if s0 >= s1 else (s1, f"{name} + ICP", T_icp))
        icp_fits.append((name, T_icp))
    return sorted(fits, key=lambda f: -f[0]), icp_fits


def _pinned_to_held_point(icp_fits: list[tuple[str, np.ndarray]], score, cfg: FlowConfig
                          ) -> list[tuple[float, str, np.ndarray]]:
    """(score, name, motion), best first, of the ICP fits that miss the held point by more than
    ``grasp_tolerance``, each with its translation set to carry it from where the gripper took
    the part to where it let go (a nearer miss the motion score's grasp terms judge as it is). A
    fit to the surfaces can get a door's turn right and its hinge wrong: a door grasped 3 cm from
    its hinge held a 2 cm path, too short to show its arc, and the turn the surfaces showed
    missed it."""
    path = score.path
    if path is None:
        return []
    pinned = []
    for name, T in icp_fits:
        held = pin_to_grasp(T, (path[0], path[-1]), cfg.grasp_tolerance)
        if held is not T:
            pinned.append((score(held), f"{name} + ICP + held point", held))
    return sorted(pinned, key=lambda f: -f[0])


def _coupled_motion(P: np.ndarray, moving: np.ndarray, T: np.ndarray, left: np.ndarray, arrived: np.ndarray,
                    pre: ObjectCloud, post: ObjectCloud, pre_frame: RGBDFrame, post_frame: RGBDFrame,
                    rng: np.random.Generator, cfg: FlowConfig) -> tuple[np.ndarray, float, np.ndarray] | None:
    """(motion, score, sampled points that follow it) of a second part that moved, or None.

    The change the first motion ``T`` leaves unexplained is registered like the first: seeds
    (:func:`_coupled_seeds`), each refined by ICP and taken as the nearest one-joint motion,
    scored both ways on that change and on the part's changed points. Nobody held this part, so
    no grasp path seeds or judges it; both sides of the change must be seen, and a turn's axis
    must pass by the part (a turn about a line shifted along a door's own face explains the
    change as well)."""
    trees = cKDTree(pre.dense.points), cKDTree(post.dense.points)
    by_first = _evidence(apply(T, P), post_frame, trees[1], cfg)
    own = moving & (by_first == EXPLAINED)  # the first part's points its motion lands on surface
    change = _unexplained_change(P[own], T, left, arrived, pre_frame, post_frame, trees, cfg) if own.any() else None
    if change is None:
        return None
    rest_left, rest_arrived = change
    sub = [a if len(a) <= cfg.max_icp_points else a[rng.choice(len(a), cfg.max_icp_points, replace=False)]
           for a in (rest_left, rest_arrived)]
    region = P[~own & (cKDTree(rest_left).query(P)[0] < cfg.coupled_clearance_m)
               & (_evidence(P, post_frame, trees[1], cfg) != EXPLAINED)]
    score = _MotionScore(np.vstack([sub[0], region]), sub[1], pre_frame, post_frame, *trees, None, cfg)
    seeds = _coupled_seeds(T, rest_left, rest_arrived, region)
    fits = [trimmed_icp(sub[0], trees[1], post.dense.points, T0, cfg.icp_iterations, cfg.icp_trim) for T0 in seeds]
    candidates = [one_joint_motion(c, cfg.coupled_min_rotation_deg) for c in seeds + fits]
    on_part = partial(_hinge_on_part, region=region, tolerance=_evidence_tolerance(region, pre_frame, cfg), cfg=cfg)
    candidates = [c for c in candidates if on_part(c)]
    if not candidates:
        return None
    support, T2 = max(((score(c), c) for c in candidates), key=lambda sc: sc[0])
    if support < cfg.coupled_min_support:
        return None
    T_ref = _refine_on_part(P, pre.dense.points, post.dense.points, trees[1], post_frame, T2, support, "", score, rng,
                            cfg, among=~own)[0]
    T_ref = one_joint_motion(T_ref, cfg.coupled_min_rotation_deg)
    s_ref = score(T_ref) if on_part(T_ref) else -1.0
    if s_ref >= support:
        T2, support = T_ref, s_ref
    follows = _followers(P, moving, own, T2, post_frame, trees[1], cfg)
    if follows.sum() < cfg.coupled_min_points:
        return None
    # A second motion that carries its points where the first one would, or that carries the
    # first part's own points onto the post surface too, is the first part's (the change its fit
    # left unexplained at the far side of a lid), not another part.
    apart = np.median(np.linalg.norm(apply(T2, P[follows]) - apply(T, P[follows]), axis=1))
    if apart < cfg.coupled_distinct_m or _same_body_share(T2, P[own], P[follows], post_frame, trees[1], cfg) \
            >= cfg.coupled_same_body_share:
        return None
    return T2, support, follows


def _same_body_share(T2: np.ndarray, own: np.ndarray, follows: np.ndarray, post_frame: RGBDFrame, tree_post: cKDTree,
                     cfg: FlowConfig) -> float:
    """The share of the first part's points ``own`` that the second motion ``T2`` lands on the post
    surface too, of those farther than ``coupled_clearance_m`` from the points following ``T2``:
    at the seam of a double door, a strip of either leaf may be taken for the other's (a tenth of
    the pulled leaf's points, landed by the other leaf's turn)."""
    apart = own[cKDTree(follows).query(own)[0] > cfg.coupled_clearance_m]
    return float(np.mean(_evidence(apply(T2, apart), post_frame, tree_post, cfg) == EXPLAINED)) if len(apart) else 0.0


def _unexplained_change(own: np.ndarray, T: np.ndarray, left: np.ndarray, arrived: np.ndarray, pre_frame: RGBDFrame,
                        post_frame: RGBDFrame, trees: tuple[cKDTree, cKDTree], cfg: FlowConfig
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """(what left, what arrived) that the first motion ``T`` does not explain: neither near the
    first part (``own``: its points, before and after ``T``) nor carried by ``T`` (or its inverse)
    onto the other frame's surface; None when either side is too small."""
    far_l = cKDTree(own).query(left)[0] > cfg.coupled_clearance_m
    rest_left = left[far_l & (_evidence(apply(T, left), post_frame, trees[1], cfg) != EXPLAINED)]
    far_a = cKDTree(apply(T, own)).query(arrived)[0] > cfg.coupled_clearance_m
    rest_arrived = arrived[far_a & (_evidence(apply(np.linalg.inv(T), arrived), pre_frame, trees[0], cfg) != EXPLAINED)]
    if min(len(rest_left), len(rest_arrived)) < cfg.min_changed_points:
        return None
    return rest_left, rest_arrived


def _followers(P: np.ndarray, moving: np.ndarray, own: np.ndarray, T2: np.ndarray, post_frame: RGBDFrame,
               tree_post: cKDTree, cfg: FlowConfig) -> np.ndarray:
    """The sampled points that follow the second motion ``T2``: those the post frame supports it
    for among the points the first motion does not move, and, of the first motion's points that
    it lands nowhere (``moving`` but not ``own``: a point of the second part that the first
    motion carries out of sight counted as following it, hidden beats seen past), those that lie
    nearer the second part than the first."""
    follows = _assign(P, T2, post_frame, tree_post, cfg) & ~moving
    unsure = np.flatnonzero(moving & ~own & ~follows)
    if len(unsure) and follows.any():
        nearer = cKDTree(P[follows]).query(P[unsure])[0] < cKDTree(P[own]).query(P[unsure])[0]
        follows[unsure[nearer]] = True
    return follows


def _hypotheses(left: np.ndarray, arrived: np.ndarray, path: np.ndarray | None, tree_pre: cKDTree,
                tree_post: cKDTree, pre_dense: np.ndarray, post_dense: np.ndarray,
                min_points: int, score=None) -> dict[str, np.ndarray]:
    """Initial motions: the shift between what left and what arrived (when one side is too small,
    between that side and the nearest surface of the other cloud), and, while the gripper held the
    part, its path's translation and the rotation of the circle it followed: about the axis of the
    plane fitted to the path, and, with ``score``, about the axis square to its chord that
    explains the change best (:func:`_circle_rotation`)."""
    T = np.eye(4)
    if len(left) >= min_points and len(arrived) >= min_points:
        T[:3, 3] = arrived.mean(axis=0) - left.mean(axis=0)
    elif len(left) >= min_points:
        T[:3, 3] = post_dense[tree_post.query(left)[1]].mean(axis=0) - left.mean(axis=0)
    else:
        T[:3, 3] = arrived.mean(axis=0) - pre_dense[tree_pre.query(arrived)[1]].mean(axis=0)
    hypotheses = {"centroid shift": T}
    if path is not None:
        T = np.eye(4)
        T[:3, 3] = path[-1] - path[0]
        hypotheses["grasp translation"] = T
        R = _circle_rotation(path)
        if R is not None:
            hypotheses["grasp rotation"] = R
            tilted = None if score is None else _circle_rotation(path, score)
            if tilted is not None:
                hypotheses[TILTED] = tilted
    return hypotheses


class _MotionScore:
    """How well a motion explains the change, in [0, 1]: what left must land on surfaces the post
    camera saw, what arrived must go back onto surfaces the pre camera saw. A moved surface may
    turn away from the camera, so hidden is no evidence against the motion; a point the camera
    sees past is. Explained 1, hidden 1/2, contradicted 0. A point the motion turns to face away
    from the camera is hidden, never explained: the surface seen there is another one (a door's
    inner face, which a fit laying its front face onto it would otherwise explain better than
    the door's true turn, which hides the front)."""

    CREDIT = np.array([1.0, 0.5, 0.0])

    def __init__(self, src, back, pre_frame, post_frame, tree_pre, tree_post, path, cfg: FlowConfig) -> None:
        self.src, self.back, self.pre_frame, self.post_frame = src, back, pre_frame, post_frame
        self.tree_pre, self.tree_post, self.path, self.cfg = tree_pre, tree_post, path, cfg
        # Normals from the neighbours in the cloud that saw them, turned towards its camera.
        self.src_normals = pca_normals(src, tree_pre, NORMAL_NEIGHBOURS, pre_frame.T_world_cam[:3, 3])
        self.back_normals = pca_normals(back, tree_post, NORMAL_NEIGHBOURS, post_frame.T_world_cam[:3, 3])

    def __call__(self, T: np.ndarray) -> float:
        inv = np.linalg.inv(T)
        fwd = self._evidence(T, self.src, self.src_normals, self.post_frame, self.tree_post)
        bwd = self._evidence(inv, self.back, self.back_normals, self.pre_frame, self.tree_pre)
        if fwd is not None and bwd is not None:
            s = float((self.CREDIT[fwd].mean() + self.CREDIT[bwd].mean()) / 2)
        else:  # one side changed only: its evidence alone
            s = float(self.CREDIT[fwd if fwd is not None else bwd].mean())
        if self.path is not None:
            # The gripper held the part: the motion must carry the grasped point along with it,
            # to where it let go and along the way it went (an arc is no slide, though both
            # end where the gripper did). Two views alone can be ambiguous (a lid whose outer
            # face turns edge-on, a lid lifted along its own arc fitted as a shift).
            miss = float(np.linalg.norm(apply(T, self.path[:1])[0] - self.path[-1]))
            off = path_deviation(self.path, T)
            s *= float(np.exp(-0.5 * (miss ** 2 + off ** 2) / self.cfg.grasp_tolerance ** 2))
        return s

    def _evidence(self, T: np.ndarray, points: np.ndarray, normals: np.ndarray, frame: RGBDFrame,
                  tree: cKDTree) -> np.ndarray | None:
        if not len(points):
            return None
        moved = apply(T, points)
        out = _evidence(moved, frame, tree, self.cfg)
        to_eye = frame.T_world_cam[:3, 3] - moved
        away = np.einsum("ij,ij->i", normals @ T[:3, :3].T, to_eye) < -BACK_FACING_COS * np.linalg.norm(to_eye, axis=1)
        out[(out == EXPLAINED) & away] = HIDDEN
        return out


BACK_FACING_COS = 0.2
"""A moved point faces away from a camera when its normal is more than 101 degrees off the ray
to it (a surface seen edge-on keeps noisy normals of either sign)."""
NORMAL_NEIGHBOURS = 10


def path_deviation(path: np.ndarray, T: np.ndarray, share: float = 90.0) -> float:
    """How far (m) the held point's recorded ``path`` strays from the path the one-joint motion
    ``T`` would carry its start along: the ``share`` percentile over the recorded positions of
    the distance to the nearest point of that screw path."""
    if len(path) < 3:
        return 0.0
    expected = screw_path(T, path[0])
    distance, _ = cKDTree(expected).query(path)
    return float(np.percentile(distance, share))


def _hinge_gap(T: np.ndarray, region: np.ndarray) -> float:
    """How far (m) the axis a turn ``T`` is made about passes from the nearest of the part's
    points ``region`` (0 for a slide, or without points): a hinge lies on its part."""
    axis = rotation_axis(T[:3, :3])
    if axis is None or not len(region):
        return 0.0
    centre = screw_centre(T, axis)
    off = region - centre
    return float(np.min(np.linalg.norm(off - np.outer(off @ axis, axis), axis=1)))


def _evidence_tolerance(points: np.ndarray, frame: RGBDFrame, cfg: FlowConfig) -> float:
    """The flow's evidence tolerance (m) at the median depth of ``points`` in ``frame``'s camera:
    a surface that moved less shows no change (``static_threshold`` alone for no points)."""
    if not len(points):
        return cfg.static_threshold
    return float(_tolerance_at(np.median(np.clip(observed_depth(frame, points)[1], 0.0, None)), cfg))


def _tolerance_at(z, cfg: FlowConfig):
    """The evidence tolerance (m) at camera depth ``z`` (m): ``static_threshold`` plus
    ``static_threshold_z2`` times its square."""
    return cfg.static_threshold + cfg.static_threshold_z2 * np.clip(z, 0.0, None) ** 2


def _hinge_on_part(T: np.ndarray, region: np.ndarray, tolerance: float, cfg: FlowConfig) -> bool:
    """Whether a turn ``T``'s axis could be the hinge of the part whose changed points are
    ``region``: it passes within ``coupled_hinge_m`` of them, beyond the band next to it where a
    point moves less than ``tolerance`` (m) and so shows no change (a double door's leaf turned
    27 degrees changes nothing within 3 cm of its hinge at a 1.3 m depth)."""
    angle = float(np.radians(rotation_angle_deg(T[:3, :3])))
    still = tolerance / (2 * np.sin(angle / 2)) if angle > 1e-9 else 0.0
    return _hinge_gap(T, region) <= cfg.coupled_hinge_m + still


def _coupled_seeds(T: np.ndarray, rest_left: np.ndarray, rest_arrived: np.ndarray, region: np.ndarray) -> list[np.ndarray]:
    """First guesses of a second part's motion: the shift between what left and what arrived, and
    the first part's turn and its mirror (coupled parts turn alike or opposite), about the
    change's own centre and about each edge of the part (a hinge lies on its part's edge: the
    corners of the part's outline seen along the axis)."""
    c_left, c_arrived = rest_left.mean(axis=0), rest_arrived.mean(axis=0)
    seeds = []
    for R in (np.eye(3), T[:3, :3], T[:3, :3].T):
        T0 = np.eye(4)
        T0[:3, :3], T0[:3, 3] = R, c_arrived - R @ c_left
        seeds.append(T0)
    for R in (T[:3, :3], T[:3, :3].T) if len(region) >= 4 else ():
        axis = rotation_axis(R)
        if axis is None:
            continue
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        flat = np.stack([region @ e1, region @ np.cross(axis, e1)], axis=1)
        try:
            corners = region[ConvexHull(flat).vertices]
        except QhullError:
            continue
        for v in corners:
            T0 = np.eye(4)
            T0[:3, :3], T0[:3, 3] = R, v - R @ v
            seeds.append(T0)
    return seeds


def _refine_on_part(P, pre_dense, post_dense, tree_post, post_frame, T, support, name, score, rng,
                    cfg: FlowConfig, among: np.ndarray | None = None) -> tuple[np.ndarray, float, str, np.ndarray]:
    """Refine the motion on the whole moving part (the changed points alone miss what slid along
    itself; ``among``: of these sampled points only), keeping the refinement only when it
    explains the changes at least as well; the motion, its score and name, and the points it
    moves."""
    def assign(T: np.ndarray) -> np.ndarray:
        moving = _assign(P, T, post_frame, tree_post, cfg)
        return moving if among is None else moving & among

    moving = assign(T)
    near = cKDTree(P).query(pre_dense)[1]
    part = pre_dense[moving[near]]
    if len(part) >= cfg.min_changed_points:
        if len(part) > cfg.max_icp_points:
            part = part[rng.choice(len(part), cfg.max_icp_points, replace=False)]
        T_ref = trimmed_icp(part, tree_post, post_dense, T, cfg.icp_iterations, cfg.icp_trim)
        s_ref = score(T_ref)
        if s_ref >= support:
            T, support, name = T_ref, s_ref, f"{name} + part refinement"
            moving = assign(T)
    return T, support, name, moving
