"""Object point clouds from RGB-D frames: back-projection, floor and background removal, FPS.

The object is what stands on the floor in front of the camera: valid depth within range, above
the floor plane (world z = ``floor_z``), in the largest connected blob of occupied voxels. This
needs no ground truth, so a real robot's capture is cut out the same way; simulation labels only
ride along per point for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import ndimage

from siam.camera import backproject, floor_heights
from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import voxel_downsample
from siam.types import DepthCut, PointCloud, RGBDFrame


@dataclass(frozen=True)
class CloudConfig:
    """How an object cloud is cut out of a depth image."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"blob_voxel", "max_depth", "min_points", "n_points", "voxel"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"min_blob_share"})
    SIGNED: ClassVar[frozenset[str]] = frozenset({"floor_z"})

    n_points: int = 2048
    """Points kept by farthest-point sampling (the paper's 2,048)."""
    floor_z: float = 0.0
    """Height of the floor (or table top) in the world frame, metres."""
    floor_margin: float = 0.012
    """Points lower than floor_z + floor_margin (or the depth term, where larger) are floor, metres."""
    floor_margin_z2: float = 0.005
    """Far away the floor margin is this times depth squared (m per m^2; from 1.55 m on, 31 mm at
    2.5 m): a depth sensor's noise grows so, and the far floor reads higher."""
    min_depth: float = 0.15
    """Nearer points are the gripper, not the object, metres."""
    max_depth: float = 3.0
    """Farther points are background, metres (a full-size object is seen from up to 3 m)."""
    voxel: float = 0.004
    """Voxel size of the dense cloud that sampling starts from, metres."""
    blob_voxel: float = 0.03
    """Voxel size of the connectivity test that keeps the object's blobs, metres."""
    min_blob_share: float = 0.02
    """Blobs smaller than this share of the largest one are clutter."""
    min_points: int = 200
    """Fewer object points than this is an error (the object is not in view)."""
    flying_rel: float = 0.02
    """Depth pixels that fewer than 3 of their 8 neighbours agree with to this share of their depth
    are flying pixels or speckle and are left out (here and in fusion); 0 keeps every pixel."""

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def cut(self) -> DepthCut:
        """The depth range and floor that decide which readings are object, for other stages."""
        return DepthCut(self.min_depth, self.max_depth, self.floor_z, self.floor_margin, self.floor_margin_z2,
                        self.flying_rel)


def _object_blobs(points: np.ndarray, voxel: float, min_share: float) -> np.ndarray:
    """Mask of the points in the largest connected blob of occupied voxels, and in any blob at
    least ``min_share`` of its size (a part can be cut off from the rest by an occluding one).

    Voxels are dilated by one before labelling, so gaps under two voxels stay connected.
    """
    idx = np.floor((points - points.min(axis=0)) / voxel).astype(np.int64) + 1
    grid = np.zeros(idx.max(axis=0) + 2, dtype=bool)
    grid[tuple(idx.T)] = True
    grown = ndimage.binary_dilation(grid, structure=np.ones((3, 3, 3), dtype=bool))
    comp, n = ndimage.label(grown)
    if n <= 1:
        return np.ones(len(points), dtype=bool)
    point_comp = comp[tuple(idx.T)]
    sizes = np.bincount(point_comp, minlength=n + 1)
    sizes[0] = 0
    return sizes[point_comp] >= min_share * sizes.max()


def farthest_point_sample(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` farthest-point samples, starting from the point nearest the centroid.

    Every prefix of the result is itself a farthest-point sample, which the segmentation network
    uses for its coarser levels.
    """
    n = min(n, len(points))
    # Separate contiguous float32 coordinates: the loop is bound by memory traffic, not flops.
    x, y, z = (np.ascontiguousarray(points[:, k], dtype=np.float32) for k in range(3))
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    dist = np.full(len(points), np.inf, dtype=np.float32)
    d = np.empty_like(dist)
    t = np.empty_like(dist)
    for i in range(n):
        if i:
            chosen[i] = int(np.argmax(dist))
        c = chosen[i]
        np.subtract(x, x[c], out=d)
        np.multiply(d, d, out=d)
        np.subtract(y, y[c], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.subtract(z, z[c], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.minimum(dist, d, out=dist)
    return chosen


@dataclass(frozen=True)
class ObjectCloud:
    """A sampled object cloud and the dense cloud it was sampled from (both world frame)."""

    sampled: PointCloud
    dense: PointCloud


FINER_VOXELS = (1.0, 0.5, 0.25)
"""Shares of ``CloudConfig.voxel`` tried in turn: a small object (a 5 cm knob or faucet handle)
keeps too few points at the default voxel, and gets them at a finer one."""


def _dense_object(world: np.ndarray, pix: np.ndarray, cfg: CloudConfig, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The voxel-downsampled object blobs, at the coarsest voxel that leaves ``cfg.min_points``."""
    for share in FINER_VOXELS:
        keep = voxel_downsample(world, cfg.voxel * share)
        dense, dense_pix = world[keep], pix[keep]
        blob = _object_blobs(dense, cfg.blob_voxel, cfg.min_blob_share)
        if blob.sum() >= cfg.min_points:
            return dense[blob], dense_pix[blob]
    raise InvalidInputError(f"{what}: the largest object blob has {int(blob.sum())} points at a "
                            f"{1000 * cfg.voxel * FINER_VOXELS[-1]:.1f} mm voxel; expected at least {cfg.min_points}")


def object_cloud(frame: RGBDFrame, cfg: CloudConfig = CloudConfig(), what: str = "frame") -> ObjectCloud:
    """Cut the object out of one RGB-D frame and farthest-point sample it.

    Raises:
        InvalidInputError: bad depth values, or fewer than ``cfg.min_points`` object points.
    """
    try:
        world, pix = backproject(frame, cfg.flying_rel)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{what}: {exc}") from exc
    depth = frame.depth.ravel()[pix]
    keep = cfg.cut.keep(depth, floor_heights(world, cfg.floor_z))
    world, pix = world[keep], pix[keep]
    if len(world) < cfg.min_points:
        raise InvalidInputError(
            f"{what}: only {len(world)} object points between {cfg.min_depth} and {cfg.max_depth} m depth above the "
            f"floor (z > {cfg.floor_z + cfg.floor_margin:.3f} m); expected at least {cfg.min_points}. "
            "Is the object in view, and is floor_z right?"
        )
    world, pix = _dense_object(world, pix, cfg, what)
    colors = frame.rgb.reshape(-1, 3)[pix].astype(np.float64) / 255.0
    labels = None if frame.labels is None else frame.labels.ravel()[pix].astype(np.int64)
    dense = PointCloud(points=world, colors=colors, labels=labels)
    fps = farthest_point_sample(world, cfg.n_points)
    sampled = PointCloud(points=world[fps], colors=colors[fps], labels=None if labels is None else labels[fps])
    return ObjectCloud(sampled=sampled, dense=dense)
