"""Colour of the reconstructed surface, from the RGB of the frames that saw it.

Each mesh vertex (pre-interaction configuration) is carried into every fused frame by its part's
motion at that frame (a moving part's colour comes from the frames after the estimated joint maps
it back), projected, and takes that pixel's colour where the frame saw it there: the vertex faces
the camera, the measured depth agrees with the vertex's within ``depth_tolerance``, and the pixel
is an object pixel of the vertex's own part (so neither the gripper nor a neighbouring part lends
its colour). Frames are averaged with weight cos(view angle) / depth². A vertex no frame saw
takes the colour of the nearest seen vertex of its part (the back of a cabinet like its sides).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from siam.camera import project_pixels
from siam.geometry import apply
from siam.types import RGBDFrame

UNSEEN_GREY = np.array([128, 128, 128], np.uint8)
"""The colour of a part no frame saw at all."""


def part_label_image(frame: RGBDFrame, pix: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """H x W part label of each object pixel the reconstruction kept (-1 elsewhere)."""
    image = np.full(frame.depth.size, -1, np.int64)
    image[pix] = labels
    return image.reshape(frame.depth.shape)


def vertex_colours(vertices: np.ndarray, normals: np.ndarray, part: int,
                   frames: list[tuple[RGBDFrame, np.ndarray, np.ndarray]], depth_tolerance: float,
                   depth_tolerance_z2: float) -> tuple[np.ndarray, np.ndarray]:
    """(V x 3 uint8 colours, V bools: seen by some frame) of one part's mesh vertices.

    Args:
        vertices, normals: V x 3, world frame, pre-interaction configuration (normals outward).
        part: the part's label in the frames' label images.
        frames: (frame, the part's 4x4 world motion from pre to that frame, its label image).
        depth_tolerance: agreement of measured and vertex depth for a frame to count (m) ...
        depth_tolerance_z2: ... plus this times depth² (sensor noise at range).
    """
    total = np.zeros((len(vertices), 3))
    weight = np.zeros(len(vertices))
    for frame, motion, label_image in frames:
        w, rgb = _frame_colours(frame, apply(motion, vertices), normals @ motion[:3, :3].T, part, label_image,
                                depth_tolerance, depth_tolerance_z2)
        total += w[:, None] * rgb
        weight += w
    seen = weight > 0
    colours = np.tile(UNSEEN_GREY, (len(vertices), 1)).astype(np.float64)
    colours[seen] = total[seen] / weight[seen, None]
    if seen.any() and (~seen).any():
        _, nearest = cKDTree(vertices[seen]).query(vertices[~seen])
        colours[~seen] = colours[seen][nearest]
    return np.clip(np.round(colours), 0, 255).astype(np.uint8), seen


def _frame_colours(frame: RGBDFrame, points: np.ndarray, normals: np.ndarray, part: int, label_image: np.ndarray,
                   tol: float, tol_z2: float) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex: its weight in ``frame`` (0 where the frame did not see it) and the pixel colour."""
    u, v, ok, z = project_pixels(frame, points)
    zs = np.where(ok, z, 1.0)
    to_eye = frame.T_world_cam[:3, 3][None] - points
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True).clip(1e-9)
    cos = np.einsum("ni,ni->n", normals, to_eye)
    depth = frame.depth[v, u]
    ok &= (cos > 0.1) & (depth > 0) & (np.abs(depth - z) <= tol + tol_z2 * z**2) & (label_image[v, u] == part)
    weight = np.where(ok, cos / zs**2, 0.0)
    return weight, frame.rgb[v, u].astype(np.float64)
