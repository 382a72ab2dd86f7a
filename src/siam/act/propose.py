"""Grasp proposals from the pre-interaction view: learned (the interaction prior), heuristic
(geometry only) or random; ranked, each with a contact point, an approach along the local surface
normal, a pre-grasp stand-off checked free against the observed cloud, and a first action
direction.

Only the object cloud cut out of the pre frame and the camera pose come in; no ground truth, no
simulator. A real robot's frame gives the same proposals as the simulator's.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from scipy.spatial import cKDTree

from siam.act.prior import PRIOR_CLASSES, Prior, estimate_normals
from siam.config_check import check_config
from siam.errors import InvalidInputError, NothingLikelyMovableError, NotVisibleError
from siam.geometry import fit_plane, median_spacing, motion_primitive, pair_components
from siam.types import GraspProposal, GraspSource, PointCloud

DEFAULT_PRIOR_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "prior.pt"
METHODS = ("learned", "heuristic", "random")
Method = Literal["learned", "heuristic", "random"]
BOUNDARY_NEIGHBOURS = 8
_SOURCE = {"learned": GraspSource.LEARNED, "heuristic": GraspSource.HEURISTIC, "random": GraspSource.RANDOM}


@dataclass(frozen=True)
class ProposeConfig:
    """How grasp candidates are chosen from the pre-interaction view."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"clearance_m", "min_height_m", "nms_m", "pregrasp_m", "rigid_link",
                                                    "rigid_plane_m", "rigid_radius_m", "top_k"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"min_movable", "nms_share"})

    weights: Path = DEFAULT_PRIOR_WEIGHTS
    """Interaction-prior weights (``siam train prior``)."""
    top_k: int = 5
    """Candidates returned, best first (the robot tries them in order)."""
    min_movable: float = 0.5
    """Only points that face the camera with at least this movable-part probability are grasp
    candidates; with none, the view shows nothing to act on (the robot looks from another side)."""
    facing_cos: float = 0.3
    """A point faces the camera when its normal is within 72 degrees of the view ray."""
    nms_m: float = 0.08
    """Candidates lie at least this far apart (m) ..."""
    nms_share: float = 0.12
    """... or this share of the cloud's diagonal, whichever is larger."""
    pregrasp_m: float = 0.10
    """Stand-off of the pre-grasp pose along the normal (m), which must be free of observed points."""
    clearance_m: float = 0.025
    """Free radius around the approach segment (m): the fingers' half-width."""
    floor_z: float = 0.0
    """Height of the floor in the world frame (m)."""
    min_height_m: float = 0.05
    """Contacts nearer the floor than this leave the fingers no room (m); the floor itself is cut
    out of the cloud, so the free-approach check cannot see it."""
    rigid_radius_m: float = 3.0
    """A grasp the robot found rigid (held, and it moved neither way) rules out the face it was
    on, as far as it runs on connected (within this radius, m): the points whose normals agree
    with the face's ..."""
    rigid_plane_m: float = 0.02
    """... that lie within this distance of its plane (m) ..."""
    rigid_link: float = 2.5
    """... and that are linked to the grasp through such points no farther apart than this many
    times the cloud's median point spacing."""
    other_views_m: float = 0.0
    """With earlier views of the same object (a robot that looked from several sides), a point's
    movable-part probability is the mean of its own and those the earlier views gave the nearest
    point they saw within this distance (m) on a surface turned the same way (normals within 60
    degrees): seen from behind, a cabinet's top looks like a box's lid, and from the front it
    does not. 0 (the default): each view alone, as ``siam propose`` sees a capture's pre frame."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class ViewOpinion:
    """What the learned prior made of one view: the points of its object cloud that faced the
    camera (world frame), their normals (towards that camera) and movable-part probabilities."""

    points: np.ndarray  # N x 3 (m)
    normals: np.ndarray  # N x 3, unit
    movable: np.ndarray  # N, probability


@dataclass(frozen=True)
class Candidate:
    """One ranked grasp candidate, world frame."""

    point: np.ndarray  # 3, contact point (m)
    normal: np.ndarray  # 3, unit surface normal towards the camera
    direction: np.ndarray  # 3, unit first action direction
    score: float
    movable: float  # movable-part probability (1 for the baselines, which do not estimate it)
    joint_type: str  # the prior's joint type at the point ("unknown" for the baselines)
    pregrasp: np.ndarray  # 3, the stand-off the gripper comes in from (m)

    @property
    def primitive(self) -> str:
        """pull, push (into the surface) or lift (mostly up), as the robot will execute it."""
        return motion_primitive(self.direction, -self.normal)

    def grasp(self, source: GraspSource) -> GraspProposal:
        return GraspProposal(point=self.point.copy(), approach=-self.normal, pull=self.direction.copy(),
                             source=source, score=float(self.score))

    def to_json(self, rank: int) -> dict:
        return {"rank": rank, "point": self.point.round(5).tolist(), "approach": (-self.normal).round(5).tolist(),
                "pregrasp_point": self.pregrasp.round(5).tolist(), "direction": self.direction.round(5).tolist(), "primitive": self.primitive,
                "score": round(float(self.score), 5), "movable": round(float(self.movable), 5),
                "joint_type": self.joint_type}


class Proposer:
    """Proposes ranked grasp candidates from an object cloud; the learned prior loads once."""

    def __init__(self, method: Method, cfg: ProposeConfig = ProposeConfig()) -> None:
        if method not in METHODS:
            raise InvalidInputError(f"grasp: expected one of {', '.join(METHODS)}, got {method!r}")
        self.method, self.cfg = method, cfg
        self.prior = Prior.load(cfg.weights) if method == "learned" else None

    @property
    def source(self) -> GraspSource:
        return _SOURCE[self.method]

    def with_config(self, **changes) -> Proposer:
        """The same proposer (its prior loaded once) with some settings changed."""
        other = copy.copy(self)
        other.cfg = replace(self.cfg, **changes)
        return other

    def candidates(self, sampled: PointCloud, dense: PointCloud, T_world_cam: np.ndarray,
                   rng: np.random.Generator | None = None, rigid: tuple[np.ndarray, ...] = (),
                   others: tuple[ViewOpinion, ...] = ()) -> list[Candidate]:
        """The ranked candidates (at most ``top_k``), none on a face that ``rigid`` (world points
        where the robot held the object and it moved neither way) found static, nor within the
        suppression radius of such a point (the next try is another place, as the candidates of
        one proposal are: a handle's other face beside a rigid grasp on it is the same body).
        ``others``: what the prior made of earlier views of the object (``opinion``), averaged in
        (``other_views_m``; the learned proposer only).

        Raises:
            NotVisibleError: nothing in view to act on (the prior sees no movable part), or no
                candidate has a free approach.
        """
        points = sampled.points
        if len(points) < 20:
            raise InvalidInputError(f"propose: the object cloud has {len(points)} points; expected at least 20")
        eye, normals, facing = self._seen_from(points, T_world_cam)
        scored = {"learned": partial(self._learned, others=others), "heuristic": _heuristic, "random": _random}[self.method]
        score, direction, movable, jtype = scored(sampled, normals, facing, eye, self.cfg, rng)
        radius = self._suppression_radius(points)
        ruled_out = rigid_faces(points, normals, rigid, self.cfg) | _near_any(points, rigid, radius)
        if ruled_out.any() and not (score[facing & ~ruled_out] > 0).any():
            raise NotVisibleError(f"{self.method} proposer: every candidate in view lies on a face already found rigid "
                                  f"({len(rigid)} grasp{'s' if len(rigid) != 1 else ''} held it and it moved neither way)")
        score = np.where(ruled_out, 0.0, score)
        return self._select(points, normals, facing, score, direction, movable, jtype, dense.points, radius)

    def proposals(self, sampled: PointCloud, dense: PointCloud, T_world_cam: np.ndarray,
                  rng: np.random.Generator | None = None, rigid: tuple[np.ndarray, ...] = (),
                  others: tuple[ViewOpinion, ...] = ()) -> list[GraspProposal]:
        return [c.grasp(self.source) for c in self.candidates(sampled, dense, T_world_cam, rng, rigid, others)]

    def opinion(self, sampled: PointCloud, T_world_cam: np.ndarray) -> ViewOpinion | None:
        """What the learned prior makes of this view, for later views to average in (None for the
        heuristic and random proposers, which estimate no probability)."""
        if self.prior is None or len(sampled.points) < 20:
            return None
        eye, normals, facing = self._seen_from(sampled.points, T_world_cam)
        out = self._predict(sampled, normals, eye)
        return ViewOpinion(sampled.points[facing].copy(), normals[facing], out.movable[facing])

    def _seen_from(self, points: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(camera position, normals turned towards it, mask of the points facing it)."""
        eye = np.asarray(T_world_cam, float)[:3, 3]
        normals = estimate_normals(points, eye)
        return eye, normals, _facing_mask(points, normals, eye, self.cfg.facing_cos)

    def _predict(self, cloud: PointCloud, normals: np.ndarray, eye: np.ndarray):
        colors = cloud.colors if cloud.colors is not None else np.full_like(cloud.points, 0.5)
        return self.prior.predict(cloud.points, colors, normals, eye, self.cfg.floor_z)

    def _learned(self, cloud: PointCloud, normals, facing, eye, cfg: ProposeConfig, rng, others=()):
        out = self._predict(cloud, normals, eye)
        best = float(out.movable[facing].max()) if facing.any() else 0.0
        if best < cfg.min_movable:
            raise NothingLikelyMovableError(
                f"the interaction prior sees no movable part in view: the highest movable-part probability of a "
                f"point facing the camera is {best:.2f} (at least {cfg.min_movable:.2f} needed)", best)
        names = np.array(PRIOR_CLASSES)[out.joint_type.argmax(axis=1)]
        # The least movable of each point's neighbours: a point near a part's edge, where the
        # 2,048 points lie centimetres apart, may belong to the frame beside it.
        _, nb = cKDTree(cloud.points).query(cloud.points, k=min(BOUNDARY_NEIGHBOURS, len(cloud.points)))
        inner = out.movable[nb].min(axis=1)
        if others and cfg.other_views_m > 0:
            inner = mean_over_views(cloud.points, normals, inner, others, cfg.other_views_m)
        surest = float(inner[facing].max()) if facing.any() else 0.0
        if surest < cfg.min_movable:  # likely points, but each beside unlikely ones: as unsure as none
            views = f", averaged with {len(others)} earlier view{'s' if len(others) != 1 else ''}" if others else ""
            raise NothingLikelyMovableError(
                f"the interaction prior sees no movable part in view: no point facing the camera whose "
                f"{BOUNDARY_NEIGHBOURS} nearest points all reach a movable-part probability of {cfg.min_movable:.2f}"
                f"{views} (the surest neighbourhood reaches {surest:.2f}, the surest point {best:.2f})", surest)
        score = np.where(inner >= cfg.min_movable, inner * out.grasp, 0.0)
        return score, out.direction, out.movable, names

    def _suppression_radius(self, points: np.ndarray) -> float:
        """How far apart (m) two candidates must lie to be two places to try."""
        return max(self.cfg.nms_m, self.cfg.nms_share * float(np.linalg.norm(np.ptp(points, axis=0))))

    def _select(self, points, normals, facing, score, direction, movable, jtype, dense: np.ndarray,
                radius: float) -> list[Candidate]:
        """Best first, at least ``radius`` apart, with a free approach."""
        tree = cKDTree(dense)
        low = points[:, 2] < self.cfg.floor_z + self.cfg.min_height_m
        order = [i for i in np.argsort(-score, kind="stable") if facing[i] and score[i] > 0 and not low[i]]
        if not order:
            raise NotVisibleError(f"{self.method} proposer: no point facing the camera, {self.cfg.min_height_m * 100:.0f} cm "
                                  f"or more above the floor, scores as a grasp")
        chosen: list[Candidate] = []
        for i in order:
            if len(chosen) == self.cfg.top_k:
                break
            if any(np.linalg.norm(points[i] - c.point) < radius for c in chosen):
                continue
            if not _approach_free(points[i], normals[i], tree, self.cfg):
                continue
            chosen.append(Candidate(points[i].copy(), normals[i].copy(), _unit(direction[i]), float(score[i]),
                                    float(movable[i]), str(jtype[i]), points[i] + self.cfg.pregrasp_m * normals[i]))
        if not chosen:
            raise NotVisibleError(f"{self.method} proposer: no candidate grasp facing the camera has a free approach "
                                  f"({len(order)} scored points, {self.cfg.clearance_m * 100:.1f} cm clearance over "
                                  f"{self.cfg.pregrasp_m * 100:.0f} cm)")
        return chosen


SAME_SURFACE_COS = 0.5  # two views' points are on one surface when their normals are within 60 degrees


def mean_over_views(points: np.ndarray, normals: np.ndarray, movable: np.ndarray, others: tuple[ViewOpinion, ...],
                    radius: float) -> np.ndarray:
    """Each point's ``movable`` averaged with the probabilities ``others`` gave the nearest point
    they saw within ``radius`` (m) whose normal agrees with its own (``SAME_SURFACE_COS``); a
    point no other view saw keeps its own."""
    total, count = movable.astype(np.float64).copy(), np.ones(len(points))
    for view in others:
        if not len(view.points):
            continue
        gap, j = cKDTree(view.points).query(points, distance_upper_bound=radius)
        seen = gap < np.inf
        idx = np.nonzero(seen)[0]
        agree = np.einsum("ni,ni->n", normals[idx], view.normals[j[idx]]) > SAME_SURFACE_COS
        idx = idx[agree]
        total[idx] += view.movable[j[idx]]
        count[idx] += 1
    return total / count


def _facing_mask(points: np.ndarray, normals: np.ndarray, eye: np.ndarray, facing_cos: float) -> np.ndarray:
    """The points whose normal is within ``arccos(facing_cos)`` of the ray to ``eye``."""
    to_eye = eye[None] - points
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True).clip(1e-9)
    return np.einsum("ni,ni->n", normals, to_eye) > facing_cos


def rigid_faces(points: np.ndarray, normals: np.ndarray, rigid: tuple[np.ndarray, ...], cfg: ProposeConfig) -> np.ndarray:
    """Mask of the points on a face the robot found rigid: for each rigid grasp point, the plane
    of the face it was on (``_face_plane``), and the points on that plane (within ``rigid_plane_m``,
    normals within 25 degrees) linked to the grasp through one another (``rigid_link`` spacings),
    within ``rigid_radius_m``, and the points of the plane beside them whose own normals tilted.
    A face is one body as far as it runs on: a box's top found rigid in
    one corner is rigid in the other (a 25 cm disc left the rest of a 60 cm top to the next two
    tries); a handle or a front proud of it, or across a step, is not on it. World frame, so a
    failure seen from one side rules the face out from every side that sees it; a rigid point
    farther than a few centimetres from this cloud is on a face out of view, and rules out nothing."""
    mask = np.zeros(len(points), bool)
    if not len(rigid) or len(points) < 2:
        return mask
    tree = cKDTree(points)
    link = cfg.rigid_link * median_spacing(points, tree)
    for p in rigid:
        gap, i = tree.query(np.asarray(p, float))
        if gap > 2 * cfg.rigid_plane_m + 0.03:  # that face is not in this view
            continue
        p0, n = _face_plane(points, normals, int(i))
        plane = (np.abs((points - p0) @ n) < cfg.rigid_plane_m) & (np.linalg.norm(points - p0, axis=1) < cfg.rigid_radius_m)
        on = plane & (normals @ n > np.cos(np.radians(25)))
        on[i] = True
        face = _linked(points, on, int(i), link)
        # A point of the face whose own normal tilted (16 neighbours across a seam or a hole) is
        # on it still: the points of the plane next to the face.
        mask |= face | (plane & _beside(points, face, link))
    return mask


def _beside(points: np.ndarray, face: np.ndarray, link: float) -> np.ndarray:
    """Mask of the points within ``link`` of a point of ``face``."""
    if not face.any():
        return face
    return cKDTree(points[face]).query(points, distance_upper_bound=link)[0] < np.inf


FACE_FIT_M = 0.06  # the face a rigid grasp was on is the plane of its points this near


def _face_plane(points: np.ndarray, normals: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(point on, unit normal of) the face through cloud point ``i``: the plane fitted to the points
    within ``FACE_FIT_M`` of it whose normals agree with its own (within 25 degrees). One point's
    normal, from 16 neighbours, tilts 10 degrees or more near an edge, and its tangent plane then
    leaves the face by 2 cm within 12 cm."""
    n = normals[i]
    near = (np.linalg.norm(points - points[i], axis=1) < FACE_FIT_M) & (normals @ n > np.cos(np.radians(25)))
    if near.sum() < 5:
        return points[i], n
    centre, axes, _ = fit_plane(points[near])
    normal = axes[2] if axes[2] @ n >= 0 else -axes[2]
    return points[i] - ((points[i] - centre) @ normal) * normal, normal


def _linked(points: np.ndarray, on: np.ndarray, seed: int, link: float) -> np.ndarray:
    """Mask of the ``on`` points joined to ``seed`` (one of them) by steps of at most ``link``."""
    idx = np.nonzero(on)[0]
    pairs = cKDTree(points[idx]).query_pairs(link, output_type="ndarray")
    component = pair_components(len(idx), pairs[:, 0], pairs[:, 1])
    out = np.zeros(len(points), bool)
    out[idx[component == component[np.searchsorted(idx, seed)]]] = True
    return out


def _near_any(points: np.ndarray, centres: tuple[np.ndarray, ...], radius: float) -> np.ndarray:
    """Mask of the points within ``radius`` of any of ``centres``."""
    mask = np.zeros(len(points), bool)
    for c in centres:
        mask |= np.linalg.norm(points - np.asarray(c, float), axis=1) < radius
    return mask


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([0.0, 0.0, 1.0])


def _approach_free(point: np.ndarray, normal: np.ndarray, tree: cKDTree, cfg: ProposeConfig) -> bool:
    """No observed point within ``clearance_m`` of the stand-off segment (from 3 cm off the surface
    to the pre-grasp point): the fingers come in through free space."""
    start = 0.03 + cfg.clearance_m
    if cfg.pregrasp_m <= start:
        return True
    ts = np.arange(start, cfg.pregrasp_m + 1e-9, cfg.clearance_m / 2)
    samples = point[None] + ts[:, None] * normal[None]
    return not any(len(hits) for hits in tree.query_ball_point(samples, cfg.clearance_m))


def _front_plane(points: np.ndarray, normals: np.ndarray, facing: np.ndarray, rng: np.random.Generator, tol: float = 0.015, tries: int = 200
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(point on, unit normal of, inlier mask of) the object's front as the camera sees it: the
    largest plane among the facing points whose normals agree with it (RANSAC), or a plane parallel
    to it, 5 cm or more nearer the camera, with at least a third of its support (a wall behind a
    cabinet is larger than the cabinet's front)."""
    idx = np.nonzero(facing)[0]
    planes = []
    for _ in range(tries):
        a, b, c = points[rng.choice(idx, 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n = _unit(n)
        n = n if n @ normals[idx].mean(axis=0) >= 0 else -n
        inl = facing & (np.abs((points - a) @ n) < tol) & (np.abs(normals @ n) > 0.9)
        if inl.sum() >= 3:
            planes.append((a, n, inl))
    if not planes:
        return points[idx[0]], normals[idx[0]], np.zeros(len(points), bool)
    best = max(planes, key=lambda p: int(p[2].sum()))
    # A strong plane parallel to the largest and at least 5 cm in front of it is the front.
    ahead = [p for p in planes if p[2].sum() >= best[2].sum() / 3 and abs(p[1] @ best[1]) > 0.99
             and float(np.mean((points[p[2]] - best[0]) @ best[1])) > 0.05]
    return max(ahead, key=lambda p: int(p[2].sum())) if ahead else best


def _heuristic(cloud: PointCloud, normals, facing, eye, cfg: ProposeConfig, rng):
    """Geometry only: what protrudes 1-10 cm from the front plane (a handle, a knob) is grasped and
    pulled along the plane's normal; with nothing protruding, the front's points farthest from its
    centre (an edge to pinch)."""
    points = cloud.points
    if facing.sum() < 3:
        raise NotVisibleError(f"heuristic proposer: {int(facing.sum())} object points face the camera")
    p0, n, inliers = _front_plane(points, normals, facing, np.random.default_rng(0))
    height = (points - p0) @ n
    lateral = points - p0 - np.outer(height, n)
    centre = lateral[inliers].mean(axis=0) if inliers.any() else lateral.mean(axis=0)
    span = np.linalg.norm(lateral - centre, axis=1)
    near = span <= (span[inliers].max() if inliers.any() else span.max()) + 0.02
    protrude = facing & near & (height > 0.01) & (height < 0.10)
    score = np.where(protrude, 1.0 + height, 0.0) if protrude.any() else np.where(inliers, span / span.max(), 0.0)
    direction = np.repeat(n[None], len(points), axis=0)
    return score, direction, np.ones(len(points)), np.full(len(points), "unknown")


def _random(cloud: PointCloud, normals, facing, eye, cfg: ProposeConfig, rng):
    """A random visible object point, and a random direction off its surface."""
    if rng is None:
        raise InvalidInputError("random proposer: needs a random generator (seed)")
    n = len(cloud.points)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True).clip(1e-9)
    d *= np.where(np.einsum("ni,ni->n", d, normals) < 0, -1.0, 1.0)[:, None]  # off the surface, not into it
    return rng.random(n), d, np.ones(n), np.full(n, "unknown")
