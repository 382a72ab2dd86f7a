"""Which of the ground-truth surface any frame of a capture saw, and the Chamfer distance of what
was seen apart from what was not.

A surface sample (pre configuration) was seen by a frame when, moved to the frame's joint states,
it lies in front of the camera inside the image, faces the camera (on a mesh whose faces are
consistently wound), the frame's ground-truth label at its pixel is its own part, and the frame's
depth there is within ``SEEN_TOLERANCE`` of its own. A frame whose joint states the capture does
not record (views of captures written before they were) is left out, and the result says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from siam.camera import project_pixels
from siam.evaluate.metrics import distances_to_mesh
from siam.geometry import apply, joint_transform
from siam.types import GroundTruth, RGBDFrame

SEEN_TOLERANCE_M = 0.01
"""Depth agreement for a sample to count as seen (m), plus ``SEEN_TOLERANCE_Z2`` x depth²."""
SEEN_TOLERANCE_Z2 = 0.005
"""Depth-squared growth of the tolerance (per m), for the noise of a depth sensor at range."""


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the ground-truth surface (pre configuration, world frame)."""

    points: np.ndarray  # N x 3, metres
    normals: np.ndarray  # N x 3, unit; meaningful only where ``oriented``
    part: np.ndarray  # N, ground-truth part id
    oriented: np.ndarray  # N, bool: the sample's mesh is consistently wound (its normals point out)


def sample_surface(meshes: dict[int, object], n: int, seed: int) -> SurfaceSamples:
    """``n`` area-weighted samples of the union of the part ``meshes``, each with its part."""
    import trimesh

    ids = list(meshes)  # in their order: the samples of the whole are those of the earlier Chamfer
    whole = trimesh.util.concatenate([meshes[i] for i in ids])
    points, faces = trimesh.sample.sample_surface(whole, n, seed=seed)
    counts = np.array([len(meshes[i].faces) for i in ids])
    owner = np.repeat(np.array(ids), counts)[faces]
    wound = {i: bool(meshes[i].is_winding_consistent and meshes[i].is_watertight) for i in ids}
    return SurfaceSamples(points, whole.face_normals[faces], owner, np.array([wound[int(i)] for i in owner], bool))


def frames_with_states(gt: GroundTruth, pre: RGBDFrame, post: RGBDFrame, views: list[RGBDFrame],
                       looks: list[RGBDFrame] = ()) -> tuple[list[tuple[RGBDFrame, dict[int, float]]], int]:
    """The frames whose joint states are known, with them (the looks round the untouched object
    included: they are frames of the capture); and how many views and looks were left out."""
    known = [(pre, gt.states_of("pre")), (post, gt.states_of("post"))]
    left = 0
    for kind, listed in (("view", views), ("look", looks)):
        for i, frame in enumerate(listed):
            states = gt.states_of(kind, i)
            if states is None:
                left += 1
            else:
                known.append((frame, states))
    return [(f, s) for f, s in known if f.labels is not None], left


def part_motions(gt: GroundTruth, states: dict[int, float]) -> dict[int, np.ndarray]:
    """Each part's world motion from the pre configuration to ``states`` (4x4; parents first)."""
    joint = {j.part: j for j in gt.joints}
    motions: dict[int, np.ndarray] = {}

    def motion(part: int) -> np.ndarray:
        if part not in motions:
            j = joint.get(part)
            if j is None:
                motions[part] = np.eye(4)
            else:
                own = joint_transform(j.type, j.axis, j.origin, states.get(part, j.state_before) - j.state_before)
                motions[part] = motion(j.parent_part) @ own
        return motions[part]

    for p in gt.parts:
        motion(p.id)
    return motions


def seen_mask(samples: SurfaceSamples, gt: GroundTruth, frames: list[tuple[RGBDFrame, dict[int, float]]]) -> np.ndarray:
    """N bools: the sample was seen by at least one of ``frames``."""
    seen = np.zeros(len(samples.points), bool)
    for frame, states in frames:
        motions = part_motions(gt, states)
        points, normals = samples.points.copy(), samples.normals.copy()
        for part, T in motions.items():
            sel = samples.part == part
            points[sel] = apply(T, samples.points[sel])
            normals[sel] = samples.normals[sel] @ T[:3, :3].T
        seen |= _seen_in(frame, points, normals, samples)
    return seen


def _seen_in(frame: RGBDFrame, points: np.ndarray, normals: np.ndarray, samples: SurfaceSamples) -> np.ndarray:
    u, v, ok, z = project_pixels(frame, points)
    depth = frame.depth[v, u]
    toward = frame.T_world_cam[:3, 3][None] - points
    facing = np.einsum("ni,ni->n", normals, toward) > 0
    ok &= (depth > 0) & (np.abs(depth - z) <= SEEN_TOLERANCE_M + SEEN_TOLERANCE_Z2 * z**2)
    ok &= frame.labels[v, u] == samples.part
    return ok & (facing | ~samples.oriented)


def split_chamfer(model: np.ndarray, truth: np.ndarray, seen: np.ndarray, diagonal: float
                  ) -> dict[str, tuple[float | None, float | None]]:
    """Chamfer distance of the visible (seen) and of the hidden ground-truth surface:
    ``{"visible": (mm, squared x1000 on unit diagonal), "hidden": (...)}``.

    Each side pairs the ground-truth samples of that side (their distance to the model) with the
    model samples whose nearest ground-truth sample is on that side (their distance to the truth),
    averaged both ways as :func:`siam.evaluate.metrics.chamfer_distance_mm` does; the squared
    variant sums the two ways as :func:`~siam.evaluate.metrics.chamfer_l2_unit_x1000` does.
    None where a side has no samples on either set.
    """
    to_model, _ = cKDTree(model).query(truth)
    to_truth, nearest = cKDTree(truth).query(model)
    model_side = seen[nearest]
    out = {}
    for name, t_sel, m_sel in (("visible", seen, model_side), ("hidden", ~seen, ~model_side)):
        if not t_sel.any() or not m_sel.any():
            out[name] = (None, None)
            continue
        a, b = to_model[t_sel], to_truth[m_sel]
        out[name] = (float((a.mean() + b.mean()) / 2 * 1000),
                     float((np.mean((a / diagonal) ** 2) + np.mean((b / diagonal) ** 2)) * 1000))
    return out


def split_surface_chamfer(model: np.ndarray, model_mesh: tuple[np.ndarray, np.ndarray], truth: np.ndarray,
                          truth_mesh: tuple[np.ndarray, np.ndarray], seen: np.ndarray) -> dict[str, float | None]:
    """The surface Chamfer (mm; :func:`siam.evaluate.metrics.surface_chamfer_mm`) of the visible
    and of the hidden ground-truth surface, and the visible side's two directions.

    Sides are split as :func:`split_chamfer` splits them (a model sample is on the side of its
    nearest ground-truth sample); the distances are to the other mesh's exact surface:
    ``{"visible", "hidden", "visible_truth_to_model", "visible_model_to_truth"}``, None where a
    side has no samples; and ``"all"``, both sides together (the unsplit surface Chamfer).
    """
    to_model = distances_to_mesh(truth, *model_mesh)
    to_truth = distances_to_mesh(model, *truth_mesh)
    model_side = seen[cKDTree(truth).query(model)[1]]
    out: dict[str, float | None] = {}
    for name, t_sel, m_sel in (("visible", seen, model_side), ("hidden", ~seen, ~model_side)):
        ok = t_sel.any() and m_sel.any()
        out[name] = float((to_model[t_sel].mean() + to_truth[m_sel].mean()) / 2 * 1000) if ok else None
    out["all"] = float((to_model.mean() + to_truth.mean()) / 2 * 1000)
    out["visible_truth_to_model"] = float(to_model[seen].mean() * 1000) if seen.any() else None
    out["visible_model_to_truth"] = float(to_truth[model_side].mean() * 1000) if model_side.any() else None
    return out
