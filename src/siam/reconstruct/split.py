"""Cut the fused mesh into per-part meshes, as in the paper: every point of a part proposal lets
its 50 nearest mesh vertices vote, each vertex takes the majority label; then every voxel of the
solid takes the label of the nearest vertex (with a per-joint-type prior on how deep a part
reaches, and only where the frames taken after the motion allow it) and each part is meshed on
its own, so each part mesh is closed by construction."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from siam.reconstruct.meshing import drop_unseen, hollow, mesh_from_field
from siam.types import JointEstimate, JointType

STATIC = 0
DRAWER_MAX_SIN_TILT = np.sqrt(0.5)  # a prismatic axis within 45 degrees of horizontal slides like a drawer


def _tree(points: np.ndarray) -> cKDTree:
    # Marching-cubes vertices sit on grid lines; the median-balanced build is slow on them.
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def vertex_labels(vertices: np.ndarray, points: np.ndarray, point_labels: np.ndarray, labels: list[int],
                  neighbours: int, reach: float) -> np.ndarray:
    """Majority vote of the proposal points over their ``neighbours`` nearest vertices; vertices
    no point voted for take the label of the nearest vertex that got votes within ``reach``, else
    they are static (the unseen back of an object)."""
    k = min(neighbours, len(vertices))
    _, nn = _tree(vertices).query(points, k=k, workers=-1)
    nn = nn.reshape(len(points), k)
    votes = np.zeros((len(vertices), len(labels)), np.int64)
    for i, lab in enumerate(labels):
        votes[:, i] = np.bincount(nn[point_labels == lab].ravel(), minlength=len(vertices))
    out = np.asarray(labels)[votes.argmax(axis=1)]
    voted = votes.sum(axis=1) > 0
    if (~voted).any() and voted.any():
        d, j = _tree(vertices[voted]).query(vertices[~voted], workers=-1)
        out[~voted] = np.where(d <= reach, out[voted][j], STATIC)
    return out


def voxel_labels(coords: np.ndarray, vertices: np.ndarray, vlabels: np.ndarray, moving: dict[int, JointEstimate],
                 cfg, seen_empty: Callable[[int, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Label of each voxel centre: the part of the nearest vertex; a moving part reaches at most
    ``cfg.part_reach`` behind its surface, and never to a voxel that ``seen_empty(part, coords)``
    says a frame saw past where the part's motion carried it (the wall under a lid's front edge)."""
    labels = [STATIC] + sorted(moving)
    dist = np.full((len(coords), len(labels)), np.inf)
    for i, lab in enumerate(labels):
        v = vertices[vlabels == lab]
        if len(v) == 0:
            continue
        d, _ = _tree(v).query(coords, workers=-1)
        if lab != STATIC:
            d[d > cfg.part_reach] = np.inf
            if seen_empty is not None:
                near = np.flatnonzero(np.isfinite(d))
                d[near[seen_empty(lab, coords[near])]] = np.inf
        dist[:, i] = d
    return np.asarray(labels)[np.argmin(dist, axis=1)]


def _swept(own: np.ndarray, axis: np.ndarray, origin: np.ndarray, voxel: float, reach: float) -> np.ndarray:
    """Voxels behind ``own`` against ``axis`` (up to ``reach``): the prism a drawer front heads."""
    ijk = np.argwhere(own)
    pts = origin + ijk * voxel
    a = axis / np.linalg.norm(axis)
    # One seed per cell of the cross-section: the voxel furthest back along the axis.
    e1 = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    cells = np.round(np.stack([pts @ e1, pts @ e2], axis=1) / (0.5 * voxel)).astype(np.int64)
    along = pts @ a
    order = np.lexsort((along, cells[:, 1], cells[:, 0]))
    first = np.ones(len(order), bool)
    first[1:] = np.any(np.diff(cells[order], axis=0) != 0, axis=1)
    seeds = pts[order[first]]
    steps = np.arange(1, int(reach / (0.5 * voxel)) + 1) * 0.5 * voxel
    swept = (seeds[:, None, :] - steps[None, :, None] * a).reshape(-1, 3)
    idx = np.round((swept - origin) / voxel).astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.array(own.shape)), axis=1)
    out = np.zeros(own.shape, bool)
    out[tuple(idx[ok].T)] = True
    return out


def _volume(mesh) -> float:
    """Signed volume of a closed triangle mesh (divergence theorem)."""
    v = mesh.vertices[mesh.faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _largest_pieces(mesh, share: float):
    import trimesh

    pieces = mesh.split(only_watertight=False)
    if len(pieces) <= 1:
        return mesh
    volumes = np.array([abs(_volume(p)) for p in pieces])
    keep = [p for p, v in zip(pieces, volumes) if v >= share * volumes.max()]
    return trimesh.util.concatenate(keep)


def split_parts(field: np.ndarray, measured: np.ndarray, origin: np.ndarray, voxel: float, whole, points: np.ndarray,
                point_labels: np.ndarray, moving: dict[int, JointEstimate], cfg,
                seen_empty: Callable[[int, np.ndarray], np.ndarray] | None = None,
                outside: np.ndarray | None = None, not_static: np.ndarray | None = None) -> tuple[dict[int, object], np.ndarray]:
    """Closed mesh per part (0 = static base, k = moving part) from the fused solid field
    (``measured``: voxels the TSDF observed; each part is hollowed on its own, its walls behind
    the observed surface, the extent's faces (``outside``, see ``meshing.hollow``) and the other
    parts; ``seen_empty``: see ``voxel_labels``), and the voxels no part owns: those of
    ``not_static`` (a frame after the motion saw past them) that no moving part claimed."""

    labels = [STATIC] + sorted(moving)
    vlab = vertex_labels(np.asarray(whole.vertices), points, point_labels, labels, cfg.mesh_vote_neighbours,
                         cfg.part_reach)
    # Voxels pick their part on a grid twice as coarse (8x fewer nearest-vertex queries).
    coarse = field[::2, ::2, ::2] < 0.999
    ijk = np.argwhere(coarse)
    lab = voxel_labels(origin + ijk * 2 * voxel, np.asarray(whole.vertices), vlab, moving, cfg, seen_empty)
    coarse_labels = np.full(coarse.shape, -1, np.int64)
    coarse_labels[tuple(ijk.T)] = lab
    label_grid = np.repeat(np.repeat(np.repeat(coarse_labels, 2, 0), 2, 1), 2, 2)[:field.shape[0], :field.shape[1], :field.shape[2]]
    drawers = {k: j for k, j in moving.items() if j.type is JointType.PRISMATIC and abs(j.axis[2]) < DRAWER_MAX_SIN_TILT}
    if cfg.prismatic_sweep and drawers:
        depth_in = ndimage.distance_transform_edt(field < 0) * voxel
        deep = (field < 0) & (depth_in > (cfg.wall_thickness or cfg.part_reach))
        reach = float(np.linalg.norm(np.array(field.shape) * voxel))
        for k, j in drawers.items():
            front = (label_grid == k) & ~deep
            label_grid[(label_grid == k) & deep] = STATIC
            label_grid[_swept(front, j.axis, origin, voxel, reach) & deep & (label_grid == STATIC)] = k
    unclaimed = np.zeros(field.shape, bool) if not_static is None else (label_grid == STATIC) & not_static
    label_grid[unclaimed] = -1
    parts = {}
    for p in labels:
        own = label_grid == p
        occupied = own & (field < 0)
        if not occupied.any():
            continue
        lo = np.maximum(np.argwhere(occupied).min(axis=0) - 2, 0)
        hi = np.minimum(np.argwhere(occupied).max(axis=0) + 3, field.shape)
        crop = tuple(slice(a, b) for a, b in zip(lo, hi))
        f = np.where(own[crop], field[crop], 1.0).astype(np.float32)
        if p != STATIC and seen_empty is not None:
            # Carve the part in its own frame: what a frame saw past where the part's motion
            # carried it is not part (a pulled-out drawer's open tray, seen from above).
            cells = np.argwhere(f < 0)
            f[tuple(cells[seen_empty(p, origin + (cells + lo) * voxel)].T)] = 1.0
        # Voids enclosed by the part are inside it (a closed drawer holds no observed cavity).
        filled = ndimage.binary_fill_holes(f < 0)
        f[filled & (f >= 0)] = -1.0
        evidence = None if outside is None else outside[crop] | (~own[crop] & ~unclaimed[crop] & (field[crop] < 0))
        shell = hollow(f, measured[crop], voxel, cfg.wall_thickness, cfg.trunc_voxels, evidence)
        mesh = mesh_from_field(drop_unseen(shell, measured[crop], cfg.min_evidence_share), origin + lo * voxel, voxel)
        parts[p] = _largest_pieces(mesh, cfg.min_component_share)
    return parts, unclaimed


