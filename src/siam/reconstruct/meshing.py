"""From a signed field to closed meshes: the hollow-shell prior and watertight marching cubes."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def hollow(field: np.ndarray, measured: np.ndarray, voxel: float, wall_thickness: float | None,
           trunc_voxels: float, outside: np.ndarray | None = None) -> np.ndarray:
    """The hollow-shell prior: unseen space deeper than ``wall_thickness`` (m; None: solid) behind
    the surface of ``field < 0`` is empty (measured voxels keep their value); the field ramps
    over ``trunc_voxels`` voxels.

    With ``outside`` (voxels beyond the object's extent), depth counts only from the surfaces
    there is evidence for: the observed surface (a measured voxel on the empty side) and the
    extent's faces. Where carving stopped in mid-air (the inside of a cabinet seen through its
    opening, up to where the opening's edge hides it) no wall is made: that boundary is only where
    the rays ended."""
    if wall_thickness is None:
        return field
    solid = field < 0
    if outside is None:
        depth_in = ndimage.distance_transform_edt(solid) * voxel
    else:
        anchor = ~solid & (measured | outside)
        depth_in = ndimage.distance_transform_edt(~anchor) * voxel
    inner = np.clip((depth_in - wall_thickness) / (trunc_voxels * voxel), -1.0, 1.0).astype(np.float32)
    out = field.copy()
    out[~measured] = np.maximum(field[~measured], inner[~measured])
    return out


def drop_unseen(field: np.ndarray, measured: np.ndarray, min_share: float) -> np.ndarray:
    """``field`` without the solids (connected ``field < 0``) no frame saw: under ``min_share`` of
    their surface voxels measured, a solid is unseen space the hollow-shell walls closed (behind a
    refrigerator, where the rays ran out of range), not the object. The solid with the most
    measured surface always stays."""
    if min_share <= 0:
        return field
    solid = field < 0
    labels, n = ndimage.label(solid)
    if n <= 1:
        return field
    surface = solid & ~ndimage.binary_erosion(solid)
    index = np.arange(1, n + 1)
    total = ndimage.sum_labels(surface, labels, index)
    seen = ndimage.sum_labels(surface & measured, labels, index)
    keep = seen >= min_share * np.maximum(total, 1)
    keep[int(np.argmax(seen))] = True
    if keep.all():
        return field
    out = field.copy()
    out[solid & ~np.concatenate([[True], keep])[labels]] = 1.0
    return out


def mesh_from_field(field: np.ndarray, origin: np.ndarray, voxel: float):
    """Closed, outward-wound triangle mesh of ``field < 0`` (marching cubes on a padded copy)."""
    import trimesh
    from skimage.measure import marching_cubes

    padded = np.pad(field, 1, constant_values=1.0)
    padded[np.abs(padded) < 1e-6] = 1e-6  # no vertex exactly on the level: MC would emit degenerate faces
    verts, faces, _, _ = marching_cubes(padded, level=0.0, spacing=(voxel, voxel, voxel))
    # No vertex merging: two MC vertices at one position (where two sheets of surface touch) are
    # distinct vertices of a closed surface; merging them makes edges with four faces.
    mesh = trimesh.Trimesh(verts + origin - voxel, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh
