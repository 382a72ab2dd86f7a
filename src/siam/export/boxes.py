"""Collision as boxes: each link's solid voxelised in the base frame and merged into boxes.

Boxes are convex, lie inside the link's solid (to a voxel), and are fast to make. The base's
voxels exclude every movable part's swept volume over its joint limits (grown by a voxel), so a
drawer slides into its carcass and a door swings clear by construction; the parts' boxes (of
their filled outline) are shrunk by a quarter voxel on every side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage

from siam.geometry import apply, joint_transform
from siam.raycast import mesh_scene
from siam.types import JointType


@dataclass(frozen=True)
class MovingLink:
    """A movable link for the collision build, all in the base frame."""

    name: str
    mesh: trimesh.Trimesh  # base frame, joint at 0
    joint_type: JointType
    axis: np.ndarray  # base frame, unit
    origin: np.ndarray  # a point on the axis, base frame
    limits: tuple[float, float]


def occupancy(mesh: trimesh.Trimesh, centres: np.ndarray) -> np.ndarray:
    """Which points lie inside the closed ``mesh`` (ray parity, Open3D/Embree)."""
    import open3d.core as o3c

    return mesh_scene([mesh]).compute_occupancy(o3c.Tensor(centres.astype(np.float32))).numpy().astype(bool)


def merge_boxes(filled: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Greedy cover of a boolean grid by disjoint boxes: (first, last) index triples, inclusive."""
    left = filled.copy()
    nx, ny, nz = left.shape
    boxes = []
    for i, j, k in np.argwhere(filled):
        if not left[i, j, k]:
            continue
        k2 = k
        while k2 + 1 < nz and left[i, j, k2 + 1]:
            k2 += 1
        j2 = j
        while j2 + 1 < ny and left[i, j2 + 1, k:k2 + 1].all():
            j2 += 1
        i2 = i
        while i2 + 1 < nx and left[i2 + 1, j:j2 + 1, k:k2 + 1].all():
            i2 += 1
        left[i:i2 + 1, j:j2 + 1, k:k2 + 1] = False
        boxes.append((np.array([i, j, k]), np.array([i2, j2, k2])))
    return boxes


def _swept(link: MovingLink, centres: np.ndarray, index, shape: tuple, pitch: float) -> np.ndarray:
    """Grid cells the link passes through between its limits."""
    inside = centres[occupancy(link.mesh, centres)]
    out = np.zeros(shape, bool)
    if not len(inside):
        return out
    lo, hi = link.limits
    if link.joint_type is JointType.REVOLUTE:
        radius = float(np.max(np.linalg.norm(np.cross(inside - link.origin, link.axis), axis=1)))
        travel = radius * (hi - lo)
    else:
        travel = hi - lo
    steps = int(np.clip(np.ceil(travel / (0.5 * pitch)), 1, 400))
    for q in np.linspace(lo, hi, steps + 1):
        ijk = index(apply(joint_transform(link.joint_type, link.axis, link.origin, q), inside))
        ok = np.all((ijk >= 0) & (ijk < np.array(shape)), axis=1)
        out[tuple(ijk[ok].T)] = True
    return out


def box_collisions(base: trimesh.Trimesh, links: list[MovingLink], pitch: float, max_pieces: int,
                   max_cells: int = 3_000_000) -> tuple[dict[str, list[trimesh.Trimesh]], list[str]]:
    """Box collision pieces (base frame) of the base and every moving link, and notes."""
    meshes = [base] + [link.mesh for link in links]
    lo = np.min([m.bounds[0] for m in meshes], axis=0) - pitch
    hi = np.max([m.bounds[1] for m in meshes], axis=0) + pitch
    pitch = max(pitch, float(np.prod(hi - lo) / max_cells) ** (1 / 3))
    shape = tuple(np.ceil((hi - lo) / pitch).astype(int))
    axes = [lo[i] + pitch * (np.arange(shape[i]) + 0.5) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    def index(points: np.ndarray) -> np.ndarray:
        return np.floor((points - lo) / pitch).astype(np.int64)

    notes, skipped = [], set()

    def inside(name: str, mesh: trimesh.Trimesh) -> np.ndarray:
        if not mesh.is_volume:
            notes.append(f"{name}: not a closed volume: no collision boxes")
            skipped.add(name)
            return np.zeros(shape, bool)
        return occupancy(mesh, centres).reshape(shape)

    solid = {"base": inside("base", base)}
    keep_out = np.zeros(shape, bool)
    for link in links:
        # A part collides as its filled outline: its hollow is a guess, and boxes of a shell are many.
        solid[link.name] = ndimage.binary_fill_holes(inside(link.name, link.mesh))
        if solid[link.name].any():
            keep_out |= _swept(link, centres, index, shape, pitch) | solid[link.name]
    if links:
        solid["base"] &= ~ndimage.binary_dilation(keep_out, structure=ndimage.generate_binary_structure(3, 3))
    pieces: dict[str, list[trimesh.Trimesh]] = {}
    for name, filled in solid.items():
        boxes = merge_boxes(filled)
        if len(boxes) > max_pieces:
            boxes.sort(key=lambda b: -np.prod(b[1] - b[0] + 1))
            dropped = sum(np.prod(b[1] - b[0] + 1) for b in boxes[max_pieces:]) / max(filled.sum(), 1)
            notes.append(f"{name}: {len(boxes)} boxes, the {max_pieces} largest kept ({100 * dropped:.1f}% of its "
                         "voxels have no collision)")
            boxes = boxes[:max_pieces]
        shrink = 0.25 * pitch if name != "base" else 0.0
        pieces[name] = [trimesh.creation.box(bounds=[lo + a * pitch + shrink, lo + (b + 1) * pitch - shrink])
                        for a, b in boxes]
        if not pieces[name] and name not in skipped:
            notes.append(f"{name}: thinner than a {1000 * pitch:.0f} mm voxel everywhere: no collision boxes")
    return pieces, notes
