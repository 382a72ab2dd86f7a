"""The oracle grasp: reads ground truth to choose where to grasp and which way to pull.

For generated objects it grasps a handle; for external objects (no handle annotations) it picks a
visible point of a movable part on a face that opens towards the camera: far from a revolute
axis, or on the front face of a prismatic part. A later learned prior replaces it; captures say ``"grasp_source": "oracle"``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from siam.errors import NotVisibleError, UnknownNameError, UnreachableError
from siam.objects.asset import Asset, Handle
from siam.sim.scene import Scene
from siam.types import GraspProposal, GraspSource, RGBDFrame, unit

MIN_VISIBLE_PIXELS = 150
FACING_COS = 0.3
"""A surface point faces the camera when its normal is within 72 degrees of the view ray (a lid's
top seen from 30 degrees above is at 60)."""
MIN_LEVER_M = 0.05
"""A grasp on a hinged part at least this far from its axis."""


def opening_direction(scene: Scene, part: int, point: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit velocity of ``point`` when the part's joint opens, and the sign (+1 or -1) that opens it.

    The part opens towards the farther joint limit.
    """
    m, d = scene.model, scene.data
    j = scene.part_joint[part]
    q = scene.joint_state(part)
    lo, hi = (m.jnt_range[j] if m.jnt_limited[j] else (-np.pi, np.pi))
    sign = 1.0 if hi - q >= q - lo else -1.0
    axis = unit(d.xaxis[j])
    if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
        v = np.cross(axis, point - d.xanchor[j])
    else:
        v = axis
    return unit(sign * v), sign


def _visible_pixels(frame: RGBDFrame, part: int) -> np.ndarray:
    """World points of the pixels labelled ``part`` with valid depth."""
    ys, xs = np.nonzero((frame.labels == part) & (frame.depth > 0))
    z = frame.depth[ys, xs]
    K = frame.K
    cam = np.stack([(xs - K.cx) / K.fx * z, (ys - K.cy) / K.fy * z, z], axis=1)
    return cam @ frame.T_world_cam[:3, :3].T + frame.T_world_cam[:3, 3]


def _choose_part(scene: Scene, pre: RGBDFrame, candidates: list[int], part_name: str | None, rng) -> int:
    names = {p.name: p.id for p in scene.parts}
    if part_name is not None:
        if part_name not in names or names[part_name] not in scene.part_joint:
            movable = [scene.parts[p].name for p in scene.part_joint]
            raise UnknownNameError(f"part: expected one of the movable parts {movable}; got {part_name!r}")
        return names[part_name]
    visible = [p for p in candidates if int(((pre.labels == p) & (pre.depth > 0)).sum()) >= MIN_VISIBLE_PIXELS]
    if not visible:
        counts = {scene.parts[p].name: int((pre.labels == p).sum()) for p in scene.part_joint}
        raise NotVisibleError(f"no movable part is visible from the observation pose (pixels per part: {counts})")
    return int(visible[int(rng.integers(len(visible)))])


def handle_grasp(scene: Scene, asset: Asset, pre: RGBDFrame, rng: np.random.Generator,
                 part_name: str | None = None) -> GraspProposal:
    """Grasp a handle of a visible movable part of a generated object."""
    with_handles = [p for p in scene.part_joint if asset.link(scene.parts[p].name).handles]
    part = _choose_part(scene, pre, with_handles, part_name, rng)
    link = asset.link(scene.parts[part].name)
    if not link.handles:
        raise UnknownNameError(f"part {link.name!r} has no handle to grasp")
    handle: Handle = link.handles[int(rng.integers(len(link.handles)))]
    joint = asset.joint_of_child(link.name)
    body = scene.part_body[part]
    R = scene.data.xmat[body].reshape(3, 3)
    # Handles are stored in the object frame at rest; the link frame sits at the joint origin.
    local = np.asarray(handle.point) - np.asarray(joint.origin)
    point = scene.data.xpos[body] + R @ local
    normal = unit(R @ np.asarray(handle.normal))
    pull, _ = opening_direction(scene, part, point)
    return GraspProposal(point=point, approach=-normal, pull=pull, source=GraspSource.ORACLE, part=link.name)


FREE_EDGE_BAND_M = 0.04
"""A handle-less hinged part is grasped within this of its farthest visible point from the hinge."""
MAX_SURFACE_QUERIES = 4000
"""Visible pixels of a part matched to its surface (more exhaust trimesh's proximity query)."""


def surface_grasp(scene: Scene, pre: RGBDFrame, rng: np.random.Generator, part_name: str | None = None) -> GraspProposal:
    """Grasp a visible point of a movable part of an object without handle annotations."""
    part = _choose_part(scene, pre, list(scene.part_joint), part_name, rng)
    pts = _visible_pixels(pre, part)
    if len(pts) < 10:
        raise UnreachableError(f"part {scene.parts[part].name!r} shows only {len(pts)} pixels from the observation pose")
    mesh = scene.part_meshes()[part]
    if len(pts) > MAX_SURFACE_QUERIES:  # a part filling the view: every k-th pixel
        pts = pts[:: int(np.ceil(len(pts) / MAX_SURFACE_QUERIES))]
    closest, _, tri = mesh.nearest.on_surface(pts)
    normals = mesh.face_normals[tri]
    to_cam = unit(pre.T_world_cam[:3, 3] - closest.mean(axis=0))
    normals = normals * np.sign(normals @ to_cam + 1e-9)[:, None]  # face the camera
    m, d = scene.model, scene.data
    j = scene.part_joint[part]
    facing = normals @ to_cam > FACING_COS
    # A face the part opens towards the camera from (pulled, it comes into view; one pushed from
    # behind swings out of it): another side of the object may show one when this view does not.
    opens = np.array([opening_direction(scene, part, p)[0] @ n for p, n in zip(closest, normals)]) > 0.2
    if not (facing & opens).any():
        raise NotVisibleError(f"part {scene.parts[part].name!r}: no visible face of it opens towards the camera")
    if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
        axis, anchor = unit(d.xaxis[j]), d.xanchor[j]
        rel = closest - anchor
        dist = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
        ok = facing & opens
        # The free edge's middle: the farthest band from the hinge, halfway along it (its ends
        # meet the carcass round the part, where the fingers would close on both).
        edge = np.nonzero(ok & (dist >= dist[ok].max() - FREE_EDGE_BAND_M))[0]
        along = rel @ axis
        middle = (along[ok].min() + along[ok].max()) / 2
        i = int(edge[np.argmin(np.abs(along[edge] - middle))])
        if dist[i] < MIN_LEVER_M:  # a grasp at the hinge cannot turn the part, nor hold it still
            raise NotVisibleError(f"part {scene.parts[part].name!r}: the faces in view that open towards the camera lie "
                                  f"within {dist[i] * 100:.1f} cm of its hinge (at least {MIN_LEVER_M * 100:.0f} cm needed)")
    else:
        _, sign = opening_direction(scene, part, closest[0])
        front = (normals @ (sign * unit(d.xaxis[j]))) > 0.8
        cand = np.nonzero(front & facing)[0]
        if len(cand) == 0:
            cand = np.nonzero(facing & opens)[0]
        centre = closest[cand].mean(axis=0)
        i = int(cand[np.argmin(np.linalg.norm(closest[cand] - centre, axis=1))])
    pull, _ = opening_direction(scene, part, closest[i])
    return GraspProposal(point=closest[i], approach=-unit(normals[i]), pull=pull, source=GraspSource.ORACLE,
                         part=scene.parts[part].name)
