"""Fuse every RGB-D frame of a capture into one closed surface in the pre-interaction configuration.

1. Each frame's object pixels are split into static and moving-part pixels, and the moving part
   is mapped back to its pre-interaction pose with the estimated joint (the joint state at a view
   is read from the end-effector path while the gripper held the part).
2. The pixels are integrated into an Open3D ``VoxelBlockGrid`` TSDF; static pixels with the
   camera pose, part pixels with the camera pose composed with the part's inverse motion; each
   frame weighted by the inverse variance of the sensor's noise at each voxel's depth.
3. Space carving: every depth pixel, robot and floor included, proves the space in front of it
   empty. Inside the object's observed extent (an upright box fitted to the observed points),
   space no view saw empty is occupied: the back and the bottom that no camera saw close the
   surface.
4. Marching cubes on the padded field gives a closed, consistently wound mesh; ``split`` cuts it
   into per-part meshes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, cKDTree

from siam.artifacts import Reconstruction
from siam.camera import backproject, floor_heights, observed_depth, project_pixels
from siam.config_check import check_config
from siam.errors import EstimationError
from siam.geometry import apply, joint_transform, median_spacing
from siam.reconstruct import splat
from siam.reconstruct.colour import part_label_image, vertex_colours
from siam.reconstruct.meshing import drop_unseen, hollow, mesh_from_field
from siam.reconstruct.split import split_parts
from siam.registration import grasp_interval, position_at
from siam.types import Capture, DepthCut, JointEstimate, JointType, RGBDFrame

STATIC = 0
"""Label of the static base in every per-point and per-voxel labelling here."""


@dataclass(frozen=True)
class ReconstructConfig:
    """TSDF fusion, carving and meshing parameters (metres unless stated)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"max_voxels", "mesh_vote_neighbours", "min_voxel",
                                                    "depth_sigma_0", "outlier_neighbours", "splat_iterations", "splat_stride",
                                                    "splat_surfels", "trunc_voxels"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"min_component_share", "min_evidence_share"})

    min_voxel: float = 0.004
    """Finest voxel; larger objects get larger voxels so the grid stays within max_voxels."""
    max_voxels: int = 2_000_000
    """Voxel budget of the dense grid (time and memory grow with it)."""
    trunc_voxels: float = 4.0
    """TSDF truncation, in voxels."""
    carve_margin: float = 0.008
    """A voxel is seen empty only when it lies this far in front of the measured depth."""
    carve_margin_per_m2: float = 0.0045
    """Extra carving margin growing with depth squared (3x a structured-light sensor's sigma)."""
    extent_margin: float = 0.002
    """The occupied extent reaches this far beyond the observed points."""
    outlier_neighbours: int = 8
    """The neighbour (by rank) whose distance decides whether a point is a stray."""
    outlier_factor: float = 3.0
    """Points whose outlier_neighbours-th neighbour is farther than outlier_factor times the
    median such distance are strays (depth edges) and do not shape the extent."""
    frame_margin: float = 0.03
    """View points up to this far outside the pre/post extent still count as the object."""
    gripper_radius: float = 0.07
    """View points this close to the end effector are the gripper, not the object."""
    near: float = 0.015
    """A view point within this of a pre-interaction surface is explained by that surface."""
    part_thickness: float = 0.03
    """Space this close to a moving part's pre-interaction surface is carved only by frames taken
    before the part moved (rays that later pass through its old place do not prove it empty)."""
    use_views: bool = True
    """Fuse the views taken along the interaction (off: pre and post only)."""
    looks: int = 4
    """Fuse at most this many of the capture's looks round the untouched object (``Capture.looks``)
    as frames of the pre configuration, those looking most unlike the pre frame and each other
    first (0: none). A look's points count as the object where they lie behind what the pre frame
    saw of it, inside its silhouette (``look_silhouette_px`` wider) and at most the object's
    seen height or width behind it."""
    look_silhouette_px: int = 4
    """The pre frame's object silhouette is widened by this many pixels to cut the looks."""
    height_map: bool = True
    """Unseen space is occupied only below an observed surface of its column (the top of a
    cabinet, a pot's lid): the space behind a door frame or beside a round pot stays empty."""
    wall_thickness: float | None = 0.02
    """Hollow-shell prior: cabinets, safes, ovens, pots are panels round an empty inside, so
    unseen space deeper than this behind the surface is empty (None: solid)."""
    evidence_walls: bool = True
    """The hollow-shell walls stand only behind the surfaces there is evidence for (the observed
    surface, the extent's faces), not where carving stopped in mid-air (off: behind every
    boundary of the unseen space, as before 2026-12-21)."""
    mirror_free: bool = False
    """Unseen space inside the extent whose mirror image across the extent's left-right mid-plane
    was seen empty before anything moved is empty too (off by default: where the extent is not
    centred on the object it empties a real wall; docs/benchmarks.md)."""
    seal_voxels: int = 3
    """Openings narrower than about twice this many voxels do not connect a cavity to the outside."""
    min_cavity_m3: float = 2e-4
    """Closed pockets of seen free space smaller than this (about 6 cm across) are filled as noise."""
    mesh_vote_neighbours: int = 50
    """Mesh vertices each part-proposal point votes for (the paper's 50)."""
    post_voters: int = 0
    """Points of the post frame, labelled by the motion that explains them and mapped back, that
    vote on the mesh's parts beside the proposal points (0, the default: the proposal points
    alone; 4000 was measured, docs/benchmarks.md: better moving parts at real size, one tabletop
    table's drawer broken)."""
    part_reach: float = 0.04
    """A moving part extends at most this far behind its observed surface (doors and lids are
    slabs; a drawer reaches further only by the prismatic sweep)."""
    prismatic_sweep: bool = True
    """A prismatic part sliding sideways (a drawer: axis within 45 degrees of horizontal) owns the
    unseen inside behind its front, swept against its axis to one wall short of the back (drawers
    run nearly the carcass's depth). A part lifting off upwards (a pot's lid) is not swept."""
    min_component_share: float = 0.02
    """Mesh pieces smaller than this share of a part's largest piece (by volume) are dropped."""
    min_evidence_share: float = 0.02
    """Solids with less than this share of their surface where a frame measured it are dropped:
    unseen space that no observation touches (rays that ran out of range) is not object."""
    noise_weights: bool = True
    """Each frame's TSDF counts by the inverse variance of the sensor's noise at the voxel's depth
    in that frame (off: every frame alike, as before 2026-12-24)."""
    depth_sigma_0: float = 0.0005
    """The sensor's depth noise at zero range (m), with ``carve_margin_per_m2 / 3`` per m^2 the
    noise model of the weights."""
    colour: bool = True
    """Colour the part meshes from the frames' RGB (``siam.reconstruct.colour``); off: no colours."""
    splat: bool = False
    """The Gaussian-splatting stage (``siam.reconstruct.splat``): planar Gaussians fitted to every
    frame, their depth fused again in place of the measurements it agrees with, their colours
    baked into the meshes (off by default: see docs/benchmarks.md for what it gained and cost)."""
    splat_iterations: int = 200
    """Optimisation steps of the splatting stage (one frame each)."""
    splat_surfels: int = 30_000
    """Planar Gaussians of the splatting stage, at most."""
    splat_stride: int = 2
    """The splatting stage fits every this-many-th pixel of each frame (rows and columns)."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class _Box:
    """Upright box: ``R`` columns are its axes in the world, ``lo``/``hi`` bounds in those axes."""

    R: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def local(self, points: np.ndarray) -> np.ndarray:
        return points @ self.R

    def contains(self, points: np.ndarray, pad: float = 0.0) -> np.ndarray:
        q = self.local(points)
        return np.all((q >= self.lo - pad) & (q <= self.hi + pad), axis=1)

    def corners(self) -> np.ndarray:
        c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
        return (self.lo + c * (self.hi - self.lo)) @ self.R.T


def _upright_box(points: np.ndarray, floor_z: float, toward: np.ndarray, margin: float,
                 more: np.ndarray | None = None) -> _Box:
    """Smallest-footprint upright box around ``points`` resting on the floor, its x axis the side
    facing ``toward`` (the camera), grown to take ``more`` points in without turning for them (a
    cabinet's front and one side, seen together, form an L, which a box along its diagonal fits
    as tightly as one along its legs)."""
    xy = points[:, :2]
    hull = xy[ConvexHull(xy).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    best = None
    for a in np.unique(np.round(np.arctan2(edges[:, 1], edges[:, 0]) % (np.pi / 2), 6)):
        c, s = np.cos(a), np.sin(a)
        q = hull @ np.array([[c, -s], [s, c]])
        area = np.prod(q.max(axis=0) - q.min(axis=0))
        if best is None or area < best[0]:
            best = (area, a)
    a = best[1]
    axes = [np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])]
    centre = xy.mean(axis=0)
    view = toward[:2] - centre
    candidates = axes + [-axes[0], -axes[1]]
    x = max(candidates, key=lambda d: float(d @ view))
    R = np.eye(3)
    R[:2, 0] = x
    R[:2, 1] = [-x[1], x[0]]
    q = points @ R if more is None else np.vstack([points, more]) @ R
    lo, hi = q.min(axis=0) - margin, q.max(axis=0) + margin
    lo[2] = floor_z
    return _Box(R, lo, hi)


def _motion_ratios(capture: Capture, joint: JointEstimate, times: list[float], notes: list[str]) -> list[float | None]:
    """Share of the observed motion reached at each time, from the end-effector path while the
    gripper was closed (None: unknown, the frame is not fused)."""
    tr = capture.trajectory
    held = grasp_interval(tr)
    if held is None:
        notes.append("the gripper never closed in the trajectory: views during the interaction are not fused")
        return [None] * len(times)
    t0, t1 = tr.t[held[0]], tr.t[held[1]]

    def progress(t: float) -> float:
        p0, p = position_at(tr, t0), position_at(tr, t)
        if joint.type is JointType.PRISMATIC:
            return float((p - p0) @ joint.axis)
        r0 = (p0 - joint.origin) - ((p0 - joint.origin) @ joint.axis) * joint.axis
        r = (p - joint.origin) - ((p - joint.origin) @ joint.axis) * joint.axis
        return float(np.arctan2(np.cross(r0, r) @ joint.axis, r0 @ r))

    full = progress(t1)
    consistent = joint.delta > 0 and 0.25 * joint.delta <= full <= 4.0 * joint.delta
    if not consistent:
        notes.append(f"the end-effector path moved the part by {full:.4f} while the joint moved {joint.delta:.4f}: "
                     "views taken while the gripper held the part are not fused")
    out: list[float | None] = []
    for t in times:
        if t <= t0:
            out.append(0.0)
        elif t >= t1:
            out.append(1.0)
        else:
            out.append(float(np.clip(progress(t) / full, 0.0, 1.0)) if consistent else None)
    return out


@dataclass
class _Frame:
    name: str
    frame: RGBDFrame
    motions: dict[int, np.ndarray]  # moving part -> pre -> frame world motion
    moved: bool  # some part is away from its pre pose
    points: np.ndarray | None = None  # object points, world at the frame's time
    pix: np.ndarray | None = None
    labels: np.ndarray | None = None


def _cut_points(frame: RGBDFrame, cut: DepthCut) -> tuple[np.ndarray, np.ndarray]:
    """A frame's points (world) and their pixels that the depth cut keeps (range, floor, flying pixels)."""
    world, pix = backproject(frame, cut.flying_rel)
    keep = cut.keep(frame.depth.ravel()[pix], floor_heights(world, cut.floor_z))
    return world[keep], pix[keep]


def _object_points(f: _Frame, box: _Box, pad: float, cut: DepthCut, gripper: np.ndarray | None,
                   radius: float) -> tuple[np.ndarray, np.ndarray]:
    world, pix = _cut_points(f.frame, cut)
    keep = box.contains(world, pad)
    if gripper is not None:
        keep &= np.linalg.norm(world - gripper, axis=1) > radius
    return world[keep], pix[keep]


def _segment(f: _Frame, refs: dict[int, cKDTree], pre: RGBDFrame, cfg: ReconstructConfig,
             turned: frozenset[int] = frozenset(), reach: float = 0.0) -> np.ndarray:
    """Label each point of a frame taken after the motion: the static base or the moving part
    whose pre-interaction surface explains it after undoing the part's motion; -1 for points
    nothing can explain.

    A candidate is ruled out where the pre-interaction camera saw through its position. A point
    no surface explains (newly revealed) is static when the pre camera saw something in front of
    it (the inside the motion revealed); where it read nothing there (a far floor beyond the
    sensor's range behind an opened lid), a part that turned (``turned``: its labels) whose
    surface lies within a part's thickness of it, else static; where it saw past it, the
    allowed part nearest it. Of the points behind what the pre frame saw, one that a part's inverse
    motion carries onto the pre surface within ``reach`` (m) of that part's own pre points takes
    that part instead of static (``_carried_onto_the_pre_surface``; 0: none).
    """
    x = f.points
    n = len(x)
    labels = [STATIC] + list(f.motions)
    back = [x if lab == STATIC else apply(np.linalg.inv(f.motions[lab]), x) for lab in labels]
    # Ruled out where the pre camera saw past the point by more than its noise at that range (the
    # carving margin): at 2.3 m a wall revealed beside an opened door reads 1.5-3 cm behind where
    # the pre frame saw it, which a fixed 1.5 cm took for "seen past".
    seen, z = observed_depth(pre, x, np.linalg.inv(pre.T_world_cam))  # standing still: read once for two tests
    allowed = np.stack([~_past_reading(seen, z, cfg)] + [~_seen_past(pre, y, cfg) for y in back[1:]], axis=1)
    cost = np.full((n, len(labels)), np.inf)
    for i, lab in enumerate(labels):
        if lab in refs:
            cost[:, i] = np.where(allowed[:, i], refs[lab].query(back[i], distance_upper_bound=cfg.near)[0], np.inf)
    out = np.where(np.isfinite(cost.min(axis=1)), np.asarray(labels)[np.argmin(cost, axis=1)], -1)
    behind = (out < 0) & allowed[:, 0] & (seen > 0)  # the pre frame saw something in front of it
    _carried_onto_the_pre_surface(out, behind, back, labels, allowed, refs, cfg, reach)
    out[(out < 0) & behind] = STATIC
    rest = (out < 0) & allowed.any(axis=1)
    if rest.any():
        # Newly revealed where the pre frame cannot say it is static: the allowed part nearest;
        # where it could be static but the pre frame read nothing there, a part that turned when
        # its surface lies within a part's thickness (a lid's underside, 2 cm under its top),
        # else static. (Drawers keep the earlier rule: their revealed sides, given to them,
        # made two real-size table drawers 5-9 mm worse; docs/benchmarks.md.)
        d = np.full((int(rest.sum()), len(labels)), np.inf)
        for i, lab in enumerate(labels):
            if lab in refs:
                d[:, i] = np.where(allowed[rest, i], refs[lab].query(back[i][rest])[0], np.inf)
        nearest = np.asarray(labels)[np.argmin(d, axis=1)]
        own_side = np.isin(nearest, list(turned)) & (d.min(axis=1) <= cfg.part_thickness)
        out[rest] = np.where(allowed[rest, 0] & ~own_side, STATIC, nearest)
    return out


CARRIED_SPACINGS = 3.0
"""A frame's point carried onto the pre surface this many sampled-point spacings from a part's own
pre points may be that part (the pre labels come from the nearest sampled point)."""


def _carried_onto_the_pre_surface(out: np.ndarray, behind: np.ndarray, back: list[np.ndarray], labels: list[int],
                                  allowed: np.ndarray, refs: dict[int, cKDTree], cfg: ReconstructConfig,
                                  reach: float) -> None:
    """Label (in place) the points ``behind`` what the pre frame saw that no surface of their own
    label explains (``out`` -1, else static as the inside the motion revealed) that a
    part's inverse motion carries onto the pre-interaction surface (whatever that surface's label)
    within ``reach`` (m) of the part's own pre points: that part. The labels of the pre cloud come
    from 2,048 points centimetres apart, so a door's edge may read static; pushed away from the
    camera, that edge then stands behind what the pre frame saw and was taken for the inside the
    motion revealed. Farther from the part, a carried point is more likely the revealed inside
    (a refrigerator's, turned back onto its front by the door's inverse motion)."""
    rest = np.nonzero((out < 0) & behind)[0]
    if not len(rest) or len(labels) < 2 or reach <= 0:
        return
    gap = np.full((len(rest), len(labels)), np.inf)
    for i in range(1, len(labels)):
        if labels[i] not in refs:
            continue
        near = np.min([tree.query(back[i][rest], distance_upper_bound=cfg.near)[0] for tree in refs.values()], axis=0)
        own = refs[labels[i]].query(back[i][rest], distance_upper_bound=reach)[0] < np.inf
        gap[:, i] = np.where(allowed[rest, i] & own, near, np.inf)
    carried = np.isfinite(gap.min(axis=1))
    out[rest[carried]] = np.asarray(labels)[np.argmin(gap[carried], axis=1)]


def _seen_past(frame: RGBDFrame, where: np.ndarray, cfg: ReconstructConfig) -> np.ndarray:
    """Which points the frame's camera saw past (a depth reading beyond them by the carve margin)."""
    return _past_reading(*observed_depth(frame, where, np.linalg.inv(frame.T_world_cam)), cfg)


def _past_reading(seen: np.ndarray, z: np.ndarray, cfg: ReconstructConfig) -> np.ndarray:
    """Which points, at camera depth ``z``, lie in front of their pixel's reading ``seen`` (0: none)
    by more than the carve margin."""
    return (seen > 0) & (z < seen - _carve_margin(seen, cfg))


def _carve_margin(seen: np.ndarray, cfg: ReconstructConfig) -> np.ndarray:
    """How far (m) in front of a depth reading a point must lie to count as seen past: the
    sensor's noise at that range."""
    return cfg.carve_margin + cfg.carve_margin_per_m2 * seen ** 2


def _voxel_index(points: np.ndarray, lo_idx: np.ndarray, shape: tuple, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid index of the voxel nearest each point (grid point i sits at ``(lo_idx + i) * voxel``),
    and which points fall inside the grid; ``shape`` may cover the first axes only."""
    n = len(shape)
    ijk = np.round(points[:, :n] / voxel).astype(np.int64) - lo_idx[:n]
    return ijk, np.all((ijk >= 0) & (ijk < np.array(shape)), axis=1)


def _below_observed(points: np.ndarray, grid: np.ndarray, lo_idx: np.ndarray, shape: tuple, voxel: float) -> np.ndarray:
    """Grid voxels at or below the highest observed point of their column (gaps of a few voxels
    in the height map closed)."""
    ij, ok = _voxel_index(points, lo_idx, shape[:2], voxel)
    top = np.full(shape[:2], -np.inf)
    np.maximum.at(top, tuple(ij[ok].T), points[ok, 2])
    floor = np.where(np.isfinite(top), top, -1e9)
    floor = ndimage.grey_closing(ndimage.grey_dilation(floor, size=3), size=5)
    return grid[:, 2] <= floor.repeat(shape[2]) + voxel


def reconstruct(capture: Capture, points: np.ndarray, point_labels: np.ndarray, joints: dict[int, JointEstimate],
                cut: DepthCut, cfg: ReconstructConfig = ReconstructConfig(),
                post_points: np.ndarray | None = None) -> Reconstruction:
    """Closed whole-object and per-part meshes of one capture.

    Args:
        capture: the capture (pre, post, views, trajectory).
        points: N x 3 sampled pre-interaction cloud (world) the proposals were made on.
        point_labels: N part labels of ``points``: 0 static, k a moving part (``part_labels``).
        joints: moving part -> its estimated joint (world frame).
        cut: which depth readings are object (the cut perception made).
        post_points: the post-interaction object cloud (world); the surfaces in it that the
            motion revealed bound the object too, a wall's thickness behind them (an oven's
            back wall, seen through its opened door, lies 0.6 m behind anything the pre frame
            saw; None: the pre cloud alone bounds the object).

    Raises:
        EstimationError: nothing to reconstruct (no occupied voxel).
    """
    recon, frames, seen = _fuse(capture, points, point_labels, joints, cut, cfg, post_points)
    if not cfg.splat:
        return recon
    return _splat_refined(recon, frames, seen, capture, (points, point_labels, joints, cut, cfg, post_points))


def _fuse(capture: Capture, points: np.ndarray, point_labels: np.ndarray, joints: dict[int, JointEstimate],
          cut: DepthCut, cfg: ReconstructConfig, post_points: np.ndarray | None
          ) -> tuple[Reconstruction, list[_Frame], dict[int, np.ndarray]]:
    """:func:`reconstruct` without the splatting stage, the frames it fused (segmented by part),
    and which vertices of each part mesh a frame saw."""
    timing: dict[str, float] = {}
    notes: list[str] = []
    t = time.perf_counter()
    moving = {k: j for k, j in joints.items() if np.any(point_labels == k)}
    frames = _frames_in_motion(capture, points, point_labels, moving, cfg, notes)
    pre_box = _upright_box(points, cut.floor_z, capture.pre.T_world_cam[:3, 3], cfg.extent_margin)
    moved_in_post = [(frames[1].motions[k], points[point_labels == k]) for k in moving]
    revealed, behind = _revealed_walls(post_points, capture.pre, capture.post, pre_box, cfg, moved_in_post)
    # Frames are cut to a box round both object clouds (an opened door stands outside the pre
    # cloud's box) and the revealed walls.
    clouds = [points] if post_points is None else [points, post_points]
    turned = frozenset(k for k, j in moving.items() if j.type is JointType.REVOLUTE)
    pre_pts, pre_labels = _segment_frames(frames, capture, points, point_labels, cut, cfg,
                                          np.vstack([*clouds, revealed, behind]), turned)
    timing["segment_frames"] = time.perf_counter() - t

    t = time.perf_counter()
    g = _extent_grid(frames, moving, capture.pre, cut, cfg, behind)
    timing["grid"] = time.perf_counter() - t
    free, not_static, still, observed_tsdf = _carve_and_fuse(frames, g, capture.pre, pre_pts, pre_labels, turned,
                                                             cut, cfg, timing)

    t = time.perf_counter()
    field, measured = _field(g, free, still, observed_tsdf, cut, cfg)
    outside = ~g.inside.reshape(g.shape) if cfg.evidence_walls else None
    solid = mesh_from_field(field, g.origin, g.voxel)  # the surface the proposal points vote on
    timing["mesh"] = time.perf_counter() - t

    t = time.perf_counter()

    def seen_empty(part: int, where: np.ndarray) -> np.ndarray:
        """A frame taken after the part moved saw past where its motion carried these points."""
        out = np.zeros(len(where), bool)
        for f in frames:
            if f.moved:
                out |= _seen_past(f.frame, apply(f.motions[part], where), cfg)
        return out

    vp, vl = _post_voters(frames, cfg.post_voters, cfg)
    voters, voter_labels = np.vstack([points, vp]), np.concatenate([point_labels, vl])
    parts, unclaimed = split_parts(field, measured, g.origin, g.voxel, solid, voters, voter_labels, moving, cfg,
                                   seen_empty, outside, not_static.reshape(g.shape))
    shell = hollow(np.where(unclaimed, 1.0, field), measured, g.voxel, cfg.wall_thickness, cfg.trunc_voxels, outside)
    whole = mesh_from_field(drop_unseen(shell, measured, cfg.min_evidence_share), g.origin, g.voxel)
    timing["split"] = time.perf_counter() - t

    t = time.perf_counter()
    colours, seen = _colours(parts, frames, g.voxel, cfg, notes) if cfg.colour else ({}, {})
    timing["colour"] = time.perf_counter() - t

    box = g.box
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = box.R
    centre = (box.lo + box.hi) / 2
    T_world_base[:3, 3] = box.R @ np.array([centre[0], centre[1], box.lo[2]])
    recon = Reconstruction(whole=whole, parts=parts, T_world_base=T_world_base, extent=box.hi - box.lo, voxel=g.voxel,
                           frames=[f.name for f in frames], notes=notes, timing_s=timing, colours=colours)
    return recon, frames, seen


def _post_voters(frames: list[_Frame], n: int, cfg: ReconstructConfig) -> tuple[np.ndarray, np.ndarray]:
    """About ``n`` points of the post frame (every k-th), each labelled by the surface that
    explains it after undoing each part's motion (``_segment``, at the frame's full pixel density)
    and mapped back to the pre configuration, where the pre frame saw a surface there too (not
    what the motion revealed: the carcass face behind a pulled front lies where the front's back
    was). They vote on the mesh's vertices beside the 2,048 proposal points, whose spacing (2-3 cm
    at real size) let a part's label bleed past its front's edges. None when ``n`` is 0 or
    nothing moved."""
    post = next((f for f in frames if f.name == "post"), None)
    if n <= 0 or post is None or not post.moved:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    keep = post.labels >= 0
    pts, labs = post.points[keep], post.labels[keep]
    back = pts.copy()
    for k, M in post.motions.items():
        mine = labs == k
        back[mine] = apply(np.linalg.inv(M), pts[mine])
    pre = frames[0].frame
    seen, z = observed_depth(pre, back, np.linalg.inv(pre.T_world_cam))
    alike = (seen > 0) & (np.abs(z - seen) <= _carve_margin(seen, cfg))
    back, labs = back[alike], labs[alike]
    step = max(1, len(back) // n)
    return back[::step], labs[::step]


def _splat_refined(first: Reconstruction, frames: list[_Frame], seen: dict[int, np.ndarray], capture: Capture,
                   inputs: tuple) -> Reconstruction:
    """The splatting stage on a first reconstruction: planar Gaussians from its seen surface fitted
    to its frames, the frames' depth replaced where the Gaussians' agrees with it, fused again,
    and the meshes coloured by the Gaussians where one lies near."""
    points, point_labels, joints, cut, cfg, post_points = inputs
    t = time.perf_counter()
    # The noise the carving margin allows for (a third of it), as the stage was measured with.
    s = splat.SplatSettings(iterations=cfg.splat_iterations, surfels=cfg.splat_surfels, stride=cfg.splat_stride,
                            noise_sigma_m=cfg.carve_margin / 3, noise_sigma_per_m2=cfg.carve_margin_per_m2 / 3)
    views = [_splat_view(f) for f in frames]
    if not seen:  # colours off: every vertex may carry a Gaussian
        seen = {k: np.ones(len(m.vertices), bool) for k, m in first.parts.items()}
    start = splat.initial_surfels(first.parts, first.colours, seen, first.voxel, s)
    if len(start.means) < 4:
        return replace(first, notes=first.notes + ["splatting: skipped, no frame saw the fused surface"])
    fitted, losses = splat.fit(start, views, first.voxel, s)
    depths, shares = {}, []
    for f, v in zip(frames, views):
        depths[f.name], share = splat.refined_depth(fitted, v, s)
        shares.append(share)
    fit_s = time.perf_counter() - t
    recon, _, _ = _fuse(_with_depths(capture, depths), points, point_labels, joints, cut, replace(cfg, splat=False),
                        post_points)
    colours = dict(recon.colours)
    for k, mesh in recon.parts.items():
        if k in colours:
            baked, near = splat.baked_colours(fitted, k, np.asarray(mesh.vertices), 2 * recon.voxel)
            colours[k] = np.where(near[:, None], baked, colours[k])
    notes = recon.notes + [f"splatting: {len(fitted.means)} planar Gaussians, {s.iterations} steps, loss "
                           f"{losses[0]:.4f} -> {np.mean(losses[-10:]):.4f}; the frames' object depth replaced on "
                           f"{100 * np.mean(shares):.0f}% of their object pixels"]
    return replace(recon, colours=colours, notes=notes,
                   timing_s={f"first_{k}": v for k, v in first.timing_s.items()} | recon.timing_s | {"splat": fit_s})


def _splat_view(f: _Frame) -> splat.SplatView:
    K = f.frame.K
    return splat.SplatView(rgb=f.frame.rgb, depth=f.frame.depth, labels=part_label_image(f.frame, f.pix, f.labels),
                           K=np.array([K.fx, K.fy, K.cx, K.cy]), T_cam_world=np.linalg.inv(f.frame.T_world_cam),
                           motions=f.motions)


def _view_name(i: int) -> str:
    """The name of the capture's i-th view among the fused frames."""
    return f"view {i:03d}"


def _with_depths(capture: Capture, depths: dict[str, np.ndarray]) -> Capture:
    """``capture`` with the depth images of the named frames ("pre", "post", "view 000", ...) replaced."""
    def frame(name: str, fr: RGBDFrame) -> RGBDFrame:
        return replace(fr, depth=depths[name]) if name in depths else fr

    views = [frame(_view_name(i), v) for i, v in enumerate(capture.views)]
    looks = [frame(f"{LOOK} {i:03d}", v) for i, v in enumerate(capture.looks)]
    return replace(capture, pre=frame("pre", capture.pre), post=frame("post", capture.post), views=views, looks=looks)


def _colours(parts: dict, frames: list[_Frame], voxel: float, cfg: ReconstructConfig, notes: list[str]
             ) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Per part, its mesh vertices' colours from the frames (the part's motion maps it into each),
    and which vertices a frame saw."""
    images = [part_label_image(f.frame, f.pix, f.labels) for f in frames]
    out, seen = {}, {}
    for k, mesh in parts.items():
        views = [(f.frame, f.motions.get(k, np.eye(4)), image) for f, image in zip(frames, images)]
        out[k], seen[k] = vertex_colours(np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals), k, views,
                                         2 * voxel, cfg.carve_margin_per_m2)
        if not seen[k].any():
            notes.append(f"part {k}: no frame saw its surface; it is coloured grey")
    return out, seen


def _frames_in_motion(capture: Capture, points: np.ndarray, point_labels: np.ndarray,
                      moving: dict[int, JointEstimate], cfg: ReconstructConfig, notes: list[str]) -> list[_Frame]:
    """The frames to fuse, each with the motion of every moving part at its time (a view whose
    share of the motion is unknown is left out)."""
    grasped = None
    if moving:
        g = capture.grasp.point
        grasped = min(moving, key=lambda k: float(np.min(np.linalg.norm(points[point_labels == k] - g, axis=1))))
    named = [("pre", capture.pre), ("post", capture.post)]
    if cfg.use_views:
        named += [(_view_name(i), v) for i, v in enumerate(capture.views)]
    if grasped is not None:
        ratios = [0.0, 1.0] + _motion_ratios(capture, moving[grasped], [fr.t for _, fr in named[2:]], notes)
    else:
        ratios = [0.0] * len(named)
    named += [(f"{LOOK} {i:03d}", capture.looks[i]) for i in _chosen_looks(capture, cfg.looks)]
    ratios += [0.0] * (len(named) - len(ratios))
    frames = []
    for (name, fr), r in zip(named, ratios):
        if r is None:
            continue
        motions = {k: joint_transform(j.type, j.axis, j.origin, j.delta * r) for k, j in moving.items()}
        frames.append(_Frame(name, fr, motions, moved=bool(moving) and r > 0))
    return frames


LOOK = "look"  # the fused frames' name of a look round the untouched object


def _chosen_looks(capture: Capture, n: int) -> list[int]:
    """Up to ``n`` of the capture's looks, in order of choice: each the one whose optical axis is
    farthest from those of the pre frame and the looks chosen before it."""
    axes = [capture.pre.T_world_cam[:3, 2]]
    left, chosen = list(range(len(capture.looks))), []
    while left and len(chosen) < n:
        best = max(left, key=lambda i: min(np.arccos(np.clip(capture.looks[i].T_world_cam[:3, 2] @ a, -1, 1))
                                           for a in axes))
        chosen.append(best)
        axes.append(capture.looks[best].T_world_cam[:3, 2])
        left.remove(best)
    return chosen


def _revealed_walls(post_points: np.ndarray | None, pre: RGBDFrame, post: RGBDFrame, pre_box: _Box,
                    cfg: ReconstructConfig, moved: list[tuple[np.ndarray, np.ndarray]] = ()
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The post points the motion revealed inside the object, and where the wall behind them ends.

    A post point the pre camera saw something in front of (an oven's back wall behind the closed
    door) is the object's inside, and a wall seen from the inside has a thickness behind it, along
    the post camera's ray: up to the face of ``pre_box`` (the box round the pre-interaction cloud),
    where the object's outside was already seen, and ``cfg.wall_thickness`` where the revealed
    surface lies beyond that box (no frame saw that wall's outside). A post point where the pre
    camera saw past (an opened lid standing in what was free space) or saw nothing is neither, and
    nor is one of a moved part (``moved``: each part's pre -> post motion and its pre points): a
    door pushed away from the camera stands behind where the pre frame saw it, and is no wall.
    """
    if post_points is None or not len(post_points):
        return np.zeros((0, 3)), np.zeros((0, 3))
    seen, z = observed_depth(pre, post_points, np.linalg.inv(pre.T_world_cam))
    revealed = post_points[(seen > 0) & (z > seen + _carve_margin(seen, cfg))]  # behind what the pre frame saw
    revealed = revealed[~_on_a_moved_part(revealed, moved)]
    ray = revealed - post.T_world_cam[:3, 3]
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
    depth = np.minimum(cfg.wall_thickness or 0.0, _exit_distance(pre_box, revealed, ray))
    return revealed, revealed + depth[:, None] * ray


MOVED_PART_SPACINGS = 2.0  # a post point mapped back this many point spacings from a part's pre points is not on it


def _on_a_moved_part(post_points: np.ndarray, moved: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Which post points a moved part explains: carried back by the part's inverse motion, the
    point lands beside the part's own pre points (``MOVED_PART_SPACINGS`` of their spacing)."""
    out = np.zeros(len(post_points), bool)
    if not len(post_points):
        return out
    for motion, part_points in moved:
        if len(part_points) < 2:
            continue
        tree = cKDTree(part_points)
        spacing = median_spacing(part_points, tree)
        back = apply(np.linalg.inv(motion), post_points)
        out |= tree.query(back, distance_upper_bound=MOVED_PART_SPACINGS * spacing)[0] < np.inf
    return out


def _exit_distance(box: _Box, points: np.ndarray, ray: np.ndarray) -> np.ndarray:
    """How far each point travels along its unit ``ray`` before it leaves ``box`` (inf for a point
    outside the box: nothing bounds it there)."""
    q, d = box.local(points), box.local(ray)
    inside = box.contains(points)
    with np.errstate(divide="ignore", invalid="ignore"):
        to_face = np.where(d > 0, (box.hi - q) / d, np.where(d < 0, (box.lo - q) / d, np.inf))
    return np.where(inside, to_face.min(axis=1), np.inf)


def _segment_frames(frames: list[_Frame], capture: Capture, points: np.ndarray, point_labels: np.ndarray,
                    cut: DepthCut, cfg: ReconstructConfig, extent: np.ndarray,
                    turned: frozenset[int] = frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """Cut each frame's object points (within a margin of the box round ``extent``, the object
    clouds; a look's also behind the pre frame's object, ``_look_points``) and label them by part,
    against reference surfaces: the dense pre cloud, each point labelled like its nearest sampled
    point (returned); a look's point like the dense pre point within ``cfg.near`` of it, else static."""
    pre = capture.pre
    loose = _upright_box(extent, cut.floor_z, pre.T_world_cam[:3, 3], cfg.frame_margin)
    looks = [f for f in frames if f.name.startswith(LOOK)]
    for f in frames:
        gripper = None
        if capture.trajectory is not None and f.name.startswith("view"):
            gripper = position_at(capture.trajectory, f.frame.t)
        if not f.name.startswith(LOOK):
            f.points, f.pix = _object_points(f, loose, cfg.frame_margin, cut, gripper, cfg.gripper_radius)
    if looks:
        silhouette = _silhouette(frames[0], cfg.look_silhouette_px)
        for f in looks:
            f.points, f.pix = _look_points(f, frames[0], silhouette, loose, cut, cfg)
    sampled = cKDTree(points)
    for f in frames:
        if not f.moved and not f.name.startswith(LOOK):  # every part where it was: each like its nearest sampled point
            labels = point_labels[sampled.query(f.points, workers=-1)[1]]
            f.labels = np.where(np.isin(labels, list(f.motions)), labels, STATIC)
    pre_pts, pre_labels = frames[0].points, frames[0].labels
    if looks:  # a part where the pre frame saw it; what it did not see (a side, the back) is static
        dense = cKDTree(pre_pts)
        for f in looks:
            dist, idx = dense.query(f.points, distance_upper_bound=cfg.near, workers=-1)
            f.labels = np.where(np.isfinite(dist), pre_labels[np.minimum(idx, len(pre_labels) - 1)], STATIC)
    refs = {lab: cKDTree(pre_pts[pre_labels == lab]) for lab in np.unique(pre_labels)}
    reach = CARRIED_SPACINGS * median_spacing(points, sampled) if len(points) > 1 else 0.0
    for f in frames:
        if f.moved:
            f.labels = _segment(f, refs, pre, cfg, turned, reach)
    return pre_pts, pre_labels


def _silhouette(pre: _Frame, widen_px: int) -> np.ndarray:
    """The pre frame's object pixels (H x W bool), ``widen_px`` pixels wider."""
    mask = np.zeros(pre.frame.depth.size, bool)
    mask[pre.pix] = True
    return ndimage.binary_dilation(mask.reshape(pre.frame.depth.shape), iterations=max(widen_px, 1))


def _look_points(f: _Frame, pre: _Frame, silhouette: np.ndarray, loose: _Box, cut: DepthCut,
                 cfg: ReconstructConfig) -> tuple[np.ndarray, np.ndarray]:
    """A look's object points: those within the margin of ``loose`` (the box round the object
    clouds), and those behind what the pre frame saw of the object, inside its ``silhouette``
    (``_silhouette``), at most the larger of the box's height and width behind (a refrigerator
    seen from the front shows its depth only from the side). A point in front of the pre frame's
    reading is space that frame saw empty."""
    world, pix = _cut_points(f.frame, cut)
    near = loose.contains(world, cfg.frame_margin)
    u, v, inside, z = project_pixels(pre.frame, world)
    inside[inside] = silhouette[v[inside], u[inside]]
    seen = np.zeros(len(world))
    seen[inside] = pre.frame.depth[v[inside], u[inside]]
    inside &= seen > 0  # no reading there: nothing to lie behind
    depth = float(max(loose.hi[1] - loose.lo[1], loose.hi[2] - loose.lo[2]))
    behind = np.zeros(len(world), bool)
    behind[inside] = (z[inside] >= seen[inside] - _carve_margin(seen[inside], cfg)) & (z[inside] <= seen[inside] + depth)
    keep = near | (inside & behind)
    return world[keep], pix[keep]


@dataclass(frozen=True)
class _Grid:
    """The voxel grid round the observed extent."""

    box: _Box
    voxel: float
    lo_idx: np.ndarray
    shape: tuple
    origin: np.ndarray
    points: np.ndarray  # V x 3 voxel centres, world, C order of ``shape``
    inside: np.ndarray  # V bool: within the extent (and below an observed surface)


def _extent_grid(frames: list[_Frame], moving: dict[int, JointEstimate], pre: RGBDFrame, cut: DepthCut,
                 cfg: ReconstructConfig, behind: np.ndarray) -> _Grid:
    """The observed extent in the pre-interaction configuration (pre and post points, post part
    points mapped back, and ``behind``: where the walls the motion revealed end) and the grid
    round it."""
    post = frames[1]
    back = [frames[0].points, post.points[post.labels == STATIC], behind]
    back += [apply(np.linalg.inv(post.motions[k]), post.points[post.labels == k]) for k in moving]
    own = _surface_points(np.vstack(back), cfg)
    # Each look on its own: seen from farther or at a slant, its points lie sparser than the pre frame's.
    looks = [_surface_points(f.points, cfg) for f in frames if f.name.startswith(LOOK) and len(f.points)]
    looks = np.vstack(looks) if looks else None
    back = own if looks is None else np.vstack([own, looks])
    box = _upright_box(own, cut.floor_z, pre.T_world_cam[:3, 3], cfg.extent_margin, looks)
    corners = box.corners()
    volume = float(np.prod(box.hi - box.lo))
    # The grid is the world-axis box round the yawed extent (up to 2x its volume): 1.35^3 ~ 2.5.
    voxel = max(cfg.min_voxel, (volume / cfg.max_voxels) ** (1 / 3) * 1.35)
    lo_idx = np.floor(corners.min(axis=0) / voxel).astype(int) - 2
    hi_idx = np.ceil(corners.max(axis=0) / voxel).astype(int) + 2
    shape = tuple(hi_idx - lo_idx + 1)
    origin = lo_idx * voxel
    axes = [origin[i] + voxel * np.arange(shape[i], dtype=np.float32) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)
    inside = box.contains(grid, 0.0)
    if cfg.height_map:
        inside &= _below_observed(back, grid, lo_idx, shape, voxel)
    return _Grid(box, voxel, lo_idx, shape, origin, grid, inside)


def _surface_points(points: np.ndarray, cfg: ReconstructConfig) -> np.ndarray:
    """``points`` without the strays (depth edges, a mislabelled sliver), which must not stretch
    the extent: those with a surface around them, their ``cfg.outlier_neighbours``-th neighbour
    within ``cfg.outlier_factor`` times the median such distance."""
    if len(points) <= cfg.outlier_neighbours:
        return points
    spacing = cKDTree(points).query(points, k=cfg.outlier_neighbours + 1, workers=-1)[0][:, -1]
    return points[spacing <= cfg.outlier_factor * np.median(spacing)]


def _fuse_tsdf(frames: list[_Frame], g: _Grid, pre: RGBDFrame, cut: DepthCut, cfg: ReconstructConfig,
               protected: np.ndarray) -> np.ndarray:
    """TSDF fusion (Open3D VoxelBlockGrid) of every frame's parts, each in its pre pose: the
    measured TSDF per grid voxel, NaN where unobserved.

    A frame taken after a part moved sees free space where the part was (the box's inside under
    an opened lid): its static surfaces' free space does not count in ``protected`` voxels (V
    bool: near the old place of a part that turned, not carved; see :func:`_protected`), which
    the part still fills in the pre configuration."""
    import open3d.core as o3c

    K = o3c.Tensor(pre.K.matrix, o3c.float64)
    if cfg.noise_weights:
        (tsdf, weight), (tsdf_after, weight_after) = _noise_weighted(frames, g, K, cut, cfg)
    else:
        before, after = _voxel_blocks(g), _voxel_blocks(g)
        for f in frames:
            for lab in np.unique(f.labels[f.labels >= 0]):
                vbg = after if f.moved and lab == STATIC else before
                _integrate(vbg, f, int(lab), K, cut, cfg)
        tsdf, weight = _grid_tsdf(before, g)
        tsdf_after, weight_after = _grid_tsdf(after, g)
    weight_after[protected.reshape(g.shape) & (tsdf_after > 0)] = 0.0
    total = weight + weight_after
    observed_tsdf = np.full(g.shape, np.nan, np.float32)
    seen = total > 0
    observed_tsdf[seen] = (tsdf[seen] * weight[seen] + tsdf_after[seen] * weight_after[seen]) / total[seen]
    return observed_tsdf


def _noise_weighted(frames: list[_Frame], g: _Grid, K, cut: DepthCut, cfg: ReconstructConfig
                    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The TSDF and its weight on the grid, (before, after): the frames' static surfaces after a
    part moved apart. Each frame's part is integrated on its own and weighted per voxel by the
    inverse variance of the sensor's noise at that voxel's depth in the frame's camera (a view
    from 0.5 m counts about 5x one from 1.2 m), relative to the noise at 1 m.

    A moving part in a view taken while it moved is mapped back by the joint state read from the
    end-effector path, an error the sensor's noise does not include: it counts at most as a
    frame from 1 m (a drawer's tray seen from 0.2 m while it slid would otherwise outweigh every
    other frame and, a few millimetres off, cut the drawer's body in half)."""
    sums = [[np.zeros(g.shape, np.float32), np.zeros(g.shape, np.float32)] for _ in range(2)]
    reference = _noise_sigma(np.float32(1.0), cfg)
    for f in frames:
        for lab in np.unique(f.labels[f.labels >= 0]):
            cap = 1.0 if f.name.startswith("view") and f.moved and lab != STATIC else np.inf
            M = np.eye(4) if lab == STATIC else f.motions[int(lab)]
            where = apply(np.linalg.inv(M), f.points[f.labels == lab])
            # Sized to this part of the frame: a block of 8^3 voxels round each point and its
            # 26 neighbours (the truncation reaches half a block); the full budget is slow to allocate.
            b = np.floor(where / (8 * g.voxel)).astype(np.int64)
            blocks = np.unique((b[:, 0] * 1_000_003 + b[:, 1]) * 1_000_033 + b[:, 2]).size
            vbg = _voxel_blocks(g, 27 * blocks + 64)
            _integrate(vbg, f, int(lab), K, cut, cfg, where)
            T = np.linalg.inv(f.frame.T_world_cam) @ M
            tsdf, weight = _grid_tsdf(vbg, g, lambda x, T=T, cap=cap: np.minimum(
                cap, (reference / _noise_sigma(apply(T, x)[:, 2], cfg)) ** 2))
            side = sums[int(bool(f.moved and lab == STATIC))]
            side[0] += tsdf * weight
            side[1] += weight
    out = []
    for total, weight in sums:
        seen = weight > 0
        total[seen] /= weight[seen]
        out.append((total, weight))
    return out[0], out[1]


def _noise_sigma(z: np.ndarray, cfg: ReconstructConfig) -> np.ndarray:
    """The depth sensor's noise (m) at depth ``z``."""
    return cfg.depth_sigma_0 + cfg.carve_margin_per_m2 / 3 * np.maximum(z, 0.0) ** 2


def _carve_and_fuse(frames: list[_Frame], g: _Grid, pre: RGBDFrame, pre_pts: np.ndarray, pre_labels: np.ndarray,
                    turned: frozenset[int], cut: DepthCut, cfg: ReconstructConfig, timing: dict[str, float]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Space carving (free, not static, free before anything moved: V bool each; see
    :func:`_carve`) and the measured TSDF of the frames, the seconds of each in ``timing``."""
    t = time.perf_counter()
    protected = _protected(g, pre_pts, pre_labels, cfg)
    free, not_static, still = _carve(frames, g, protected, cfg)
    timing["carve"] = time.perf_counter() - t
    t = time.perf_counter()
    # A part that turned away (a lid, a door) leaves its old place to free space the frames after
    # see through; one that slid out still fills much of it with its own body, which the drawer
    # prior (split_parts) claims: measured free space there stays (a drawer's body kept).
    every_part_turned = set(np.unique(pre_labels[pre_labels != STATIC]).tolist()) <= turned
    swung = protected if every_part_turned else _protected(g, pre_pts, pre_labels, cfg, sorted(turned))
    observed_tsdf = _fuse_tsdf(frames, g, pre, cut, cfg, swung & ~free)
    timing["tsdf"] = time.perf_counter() - t
    return free, not_static, still, observed_tsdf


def _voxel_blocks(g: _Grid, block_count: int = 40000):
    import open3d as o3d
    import open3d.core as o3c

    return o3d.t.geometry.VoxelBlockGrid(attr_names=("tsdf", "weight"), attr_dtypes=(o3c.float32, o3c.float32),
                                         attr_channels=((1), (1)), voxel_size=g.voxel, block_resolution=8,
                                         block_count=block_count, device=o3c.Device("CPU:0"))


def _integrate(vbg, f: _Frame, lab: int, K, cut: DepthCut, cfg: ReconstructConfig,
               where: np.ndarray | None = None) -> None:
    """Integrate the pixels of part ``lab`` of frame ``f`` into ``vbg``, in the part's pre pose
    (``where``: the part's points of the frame in that pose, when the caller has them)."""
    import open3d as o3d
    import open3d.core as o3c

    depth = np.zeros(f.frame.depth.size, np.float32)
    mine = f.labels == lab
    depth[f.pix[mine]] = f.frame.depth.ravel()[f.pix[mine]]
    image = o3d.t.geometry.Image(o3c.Tensor(depth.reshape(f.frame.depth.shape)))
    M = np.eye(4) if lab == STATIC else f.motions[lab]
    extrinsic = o3c.Tensor(np.linalg.inv(f.frame.T_world_cam) @ M, o3c.float64)
    # Blocks from the points themselves (the depth-image overload strides over pixels and misses
    # small segments).
    if where is None:
        where = apply(np.linalg.inv(M), f.points[mine])
    cloud = o3d.t.geometry.PointCloud(o3c.Tensor(where.astype(np.float32)))
    blocks = vbg.compute_unique_block_coordinates(cloud, cfg.trunc_voxels)
    vbg.integrate(blocks, image, K, extrinsic, 1.0, cut.max_depth, cfg.trunc_voxels)


def _grid_tsdf(vbg, g: _Grid, scale=None) -> tuple[np.ndarray, np.ndarray]:
    """The TSDF and its weight on the grid (0 weight where ``vbg`` observed nothing; ``scale``:
    world voxel centres -> a factor for their weight)."""
    coords, idx = vbg.voxel_coordinates_and_flattened_indices()
    tsdf = vbg.attribute("tsdf").reshape((-1,))[idx].numpy()
    weight = vbg.attribute("weight").reshape((-1,))[idx].numpy()
    coords = coords.numpy()
    ijk, ok = _voxel_index(coords, g.lo_idx, g.shape, g.voxel)
    ok &= weight > 0
    if scale is not None:
        weight = weight.copy()
        weight[ok] *= scale(coords[ok]).astype(np.float32)
    out_tsdf, out_weight = np.zeros(g.shape, np.float32), np.zeros(g.shape, np.float32)
    out_tsdf[tuple(ijk[ok].T)] = tsdf[ok]
    out_weight[tuple(ijk[ok].T)] = weight[ok]
    return out_tsdf, out_weight


def _protected(g: _Grid, pre_pts: np.ndarray, pre_labels: np.ndarray, cfg: ReconstructConfig,
               parts: list[int] | None = None) -> np.ndarray:
    """Voxels (V bool) within ``cfg.part_thickness`` of a moving part's pre-interaction surface
    (of the ``parts`` given, by default of every one)."""
    seeds = np.zeros(g.shape, bool)
    sel = pre_labels != STATIC if parts is None else np.isin(pre_labels, parts)
    if not sel.any():
        return seeds.ravel()
    s_ijk, s_ok = _voxel_index(pre_pts[sel], g.lo_idx, g.shape, g.voxel)
    seeds[tuple(s_ijk[s_ok].T)] = True
    return (ndimage.distance_transform_edt(~seeds) * g.voxel <= cfg.part_thickness).ravel()


def _carve(frames: list[_Frame], g: _Grid, protected: np.ndarray,
           cfg: ReconstructConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Space carving: every depth pixel proves the space in front of it empty (V bool), which
    voxels cannot be static (V bool), and which the frames taken before anything moved saw
    empty (V bool: the pre configuration's own free space, without a drawer's vacated slot).

    Near a moving part's old place (``protected``, V bool) a frame taken after it moved proves a voxel empty only when
    it sees past both where the voxel is (no static surface there) and where each moving part's
    motion has carried it (no part surface either): the space a lid covered, seen from below
    once it opened. Seeing past where the voxel is, but not past where the motion carried it,
    proves only that it is not static: it is part (the lid's thickness) or empty (the box's
    inside under the lid), which the camera cannot tell when it sees the opened lid's top.
    """
    free = np.zeros(len(g.points), bool)
    not_static = np.zeros(len(g.points), bool)
    still = None
    for f in sorted(frames, key=lambda f: f.moved):  # those before the motion first
        if f.moved and still is None:
            still = free.copy()
        test = np.flatnonzero(~free & g.inside)
        empty = _seen_past(f.frame, g.points[test], cfg)
        if f.moved:
            near = protected[test]
            not_static[test[near & empty]] = True
            for M in f.motions.values():
                empty[near] &= _seen_past(f.frame, apply(M, g.points[test[near]]), cfg)
        free[test[empty]] = True
    return free, not_static & ~free, free.copy() if still is None else still


def _field(g: _Grid, free: np.ndarray, still: np.ndarray, observed_tsdf: np.ndarray, cut: DepthCut,
           cfg: ReconstructConfig) -> tuple[np.ndarray, np.ndarray]:
    """The signed field (< 0 inside) and where it was measured.

    Measured TSDF where observed; elsewhere occupied unless carved (or, with ``cfg.mirror_free``,
    unless its mirror image was seen empty before anything moved: ``still``), smoothed over a voxel so
    unseen faces come out flat rather than stair-stepped; cut to the extent box by its signed
    distance; the floor band (removed from the clouds) continues the column above it; small
    closed pockets filled.

    Raises:
        EstimationError: no voxel is occupied.
    """
    shape, voxel = g.shape, g.voxel
    occupied = g.inside & ~free
    if cfg.mirror_free:
        occupied &= ~_mirrored(g, still, occupied & np.isnan(observed_tsdf.ravel()))
    occupied = occupied.reshape(shape)
    band = int(np.ceil((cut.floor_margin + cfg.carve_margin) / voxel))
    floor_k = int(np.floor((cut.floor_z - g.origin[2]) / voxel))
    top = min(max(floor_k + band, 0), shape[2] - 1)
    occupied[:, :, max(floor_k, 0):top] = occupied[:, :, top:top + 1]
    field = ndimage.gaussian_filter(np.where(occupied, -1.0, 1.0).astype(np.float32), sigma=1.0)
    measured = ~np.isnan(observed_tsdf)
    field[measured] = observed_tsdf[measured]
    q = g.box.local(g.points)
    box_sdf = np.max(np.maximum(g.box.lo - q, q - g.box.hi), axis=1).reshape(shape)  # > 0 outside (inexact near edges)
    field = np.maximum(field, np.clip(box_sdf / (cfg.trunc_voxels * voxel), -1.0, 1.0))
    if not (field < 0).any():
        raise EstimationError("reconstruction: no occupied voxel; the object was not observed")
    _fill_small_pockets(field, voxel, cfg)
    return field, measured


def _mirrored(g: _Grid, free: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Which of the ``where`` voxels (V bool) have a free mirror image across the extent's vertical
    mid-plane between its left and right faces (V bool; ``free``: seen empty, V bool): furniture
    and appliances are mostly symmetric left to right, so space seen empty on one side (beside a
    pot, between a table's legs) is empty on the other side, where no ray reached. Only empty
    space is mirrored, never a surface. Not front to back: handles and knobs stand out of the
    fronts, the extent's front face lies in front of the carcass by their depth, and the free
    layer between them, mirrored, took the back panel away (`storage_1000001`, 27.9 -> 41.5 mm)."""
    out = np.zeros(len(free), bool)
    idx = np.flatnonzero(where)
    if not len(idx):
        return out
    q = g.box.local(g.points[idx])
    q[:, 1] = g.box.lo[1] + g.box.hi[1] - q[:, 1]
    ijk, ok = _voxel_index(q @ g.box.R.T, g.lo_idx, g.shape, g.voxel)
    hit = np.zeros(len(idx), bool)
    hit[ok] = (free & g.inside).reshape(g.shape)[tuple(ijk[ok].T)]
    out[idx] = hit
    return out


def _fill_small_pockets(field: np.ndarray, voxel: float, cfg: ReconstructConfig) -> None:
    """Empty pockets closed off from the outside (gaps narrower than about two voxels, between a
    drawer and its carcass, do not count as openings) are filled when small (in place)."""
    cross = ndimage.generate_binary_structure(3, 1)
    empty = field >= 0
    sealed = ndimage.binary_closing(~empty, structure=cross, iterations=cfg.seal_voxels, border_value=0)
    outside = ndimage.binary_fill_holes(sealed | ~empty) == 0  # empty space reachable past the seals
    outside = ndimage.binary_dilation(outside, structure=cross, iterations=cfg.seal_voxels, mask=empty)
    pockets, n_pockets = ndimage.label(empty & ~outside)
    if n_pockets:
        # Small pockets are noise; a large one is an inside some frame saw (a box's inside seen
        # past its opened lid, a drawer's inside): it stays empty.
        sizes = np.bincount(pockets.ravel())[1:] * voxel ** 3
        small = np.concatenate([[False], sizes < cfg.min_cavity_m3])
        field[small[pockets]] = -1.0
