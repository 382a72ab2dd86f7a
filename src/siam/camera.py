"""Pinhole camera helpers shared by stages: back-projection, projection to pixels, and what a
frame's depth image says along a point's ray."""

from __future__ import annotations

import numpy as np

from siam.errors import InvalidInputError
from siam.types import RGBDFrame


def opengl_to_opencv(T_world_camgl: np.ndarray) -> np.ndarray:
    """The one place MuJoCo's OpenGL camera axes (x right, y up, -z forward) become OpenCV's
    (x right, y down, z forward); the conversion is its own inverse."""
    return T_world_camgl @ np.diag([1.0, -1.0, -1.0, 1.0])


def project_pixels(frame: RGBDFrame, points: np.ndarray, T_cam_world: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Integer pixel (u, v) of each point in ``frame``'s image, whether it is in front of the
    camera and inside the image (u, v are 0 where not), and the point's own depth in that camera
    (``T_cam_world``: the camera's inverse pose, given when it is already known or when the points
    live in a moved part's frame)."""
    if T_cam_world is None:
        T_cam_world = np.linalg.inv(frame.T_world_cam)
    cam = points @ T_cam_world[:3, :3].T.astype(points.dtype) + T_cam_world[:3, 3].astype(points.dtype)
    K = frame.K
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(cam[:, 0] / z * K.fx + K.cx)
        v = np.round(cam[:, 1] / z * K.fy + K.cy)
    ok = (z > 0) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    return np.where(ok, u, 0).astype(int), np.where(ok, v, 0).astype(int), ok, z


def observed_depth(frame: RGBDFrame, points: np.ndarray, T_cam_world: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Depth the camera of ``frame`` saw along each point's ray (0 = no reading or out of view),
    and the point's own depth in that camera (``T_cam_world`` as :func:`project_pixels`)."""
    u, v, ok, z = project_pixels(frame, points, T_cam_world)
    seen = np.zeros(len(points))
    seen[ok] = frame.depth[v[ok], u[ok]]
    return seen, z


def depth_window(frame: RGBDFrame, point: np.ndarray, radius_px: int) -> tuple[np.ndarray | None, float]:
    """The valid depth readings within ``radius_px`` pixels of where ``point`` (world) projects in
    ``frame``, and the point's own depth; None when it projects behind the camera or outside
    the image."""
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    x, y, z = T_cam_world[:3, :3] @ np.asarray(point, float) + T_cam_world[:3, 3]
    K = frame.K
    if not z > 0:
        return None, float(z)
    u, v = x / z * K.fx + K.cx, y / z * K.fy + K.cy
    if not (0 <= u < K.width and 0 <= v < K.height):
        return None, float(z)
    u0, v0 = int(round(u)), int(round(v))
    patch = frame.depth[max(0, v0 - radius_px): v0 + radius_px + 1, max(0, u0 - radius_px): u0 + radius_px + 1]
    return patch[patch > 0].astype(np.float64), float(z)


STEEPEST_SURFACE_DEG = 80.0
"""A surface this oblique to the view ray still counts as one (:func:`supported_pixels`)."""


def supported_pixels(depth: np.ndarray, rel: float, fx: float | None = None, min_support: int = 3) -> np.ndarray:
    """Valid depth pixels with at least ``min_support`` of their 8 neighbours within ``rel`` of
    their depth (or, with the focal length ``fx`` in pixels, within the step between neighbours of
    a surface ``STEEPEST_SURFACE_DEG`` oblique, where larger: at a low resolution a pixel spans
    more): a surface. A flying pixel (a depth edge's mix of foreground and background) and a
    speckle agree with few neighbours, and are left out."""
    h, w = depth.shape
    padded = np.pad(depth, 1)
    support = np.zeros(depth.shape, np.int8)
    steep = 0.0 if fx is None else np.tan(np.radians(STEEPEST_SURFACE_DEG)) / fx
    tol = max(rel, steep) * depth
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                nb = padded[1 + dy: 1 + dy + h, 1 + dx: 1 + dx + w]
                support += (nb > 0) & (np.abs(nb - depth) <= tol)
    return (depth > 0) & (support >= min_support)


def backproject(frame: RGBDFrame, flying_rel: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World points of every valid depth pixel (with ``flying_rel`` > 0: of every
    :func:`supported_pixels` one), and their flat pixel indices.

    Raises:
        InvalidInputError: depth holds NaN, inf or negative values.
    """
    depth = frame.depth
    bad = ~np.isfinite(depth) | (depth < 0)
    if bad.any():
        raise InvalidInputError(f"depth: expected finite metres >= 0, got {int(bad.sum())} NaN/inf/negative pixels")
    K = frame.K
    v, u = np.nonzero(supported_pixels(depth, flying_rel, frame.K.fx) if flying_rel > 0 else depth > 0)
    z = depth[v, u].astype(np.float64)
    cam = np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], axis=1)
    world = cam @ frame.T_world_cam[:3, :3].T + frame.T_world_cam[:3, 3]
    return world, v * K.width + u


DEPTH_NOISE_REFERENCE_Z2 = 0.002
"""The depth noise (sigma / depth^2, m per m^2) the default depth-squared tolerances were set for
(the structured sensor model: sigma = 0.5 mm + 1.5 mm x depth^2)."""


def depth_noise_level(a: RGBDFrame, b: RGBDFrame, min_depth: float = 0.5, changed_m: float = 0.1) -> float | None:
    """The depth sensor's noise in two frames from one camera pose, as ``sigma / depth**2`` (m
    per m^2): a robust spread (median absolute difference, for Gaussian noise) of the readings
    of pixels both measured, relative to depth squared. Pixels more than ``changed_m`` apart
    changed (a part moved) and do not count; None with under 1,000 pixels to judge from."""
    both = (a.depth > min_depth) & (b.depth > min_depth)
    z, d = a.depth[both], np.abs(a.depth[both] - b.depth[both])
    same = d < changed_m
    if same.sum() < 1000:
        return None
    return float(np.median(d[same] / z[same] ** 2) * 1.4826 / np.sqrt(2.0))


FLOOR_BAND_M = 0.06
"""Readings within this of the floor height are fitted as the floor plane (:func:`floor_heights`)."""
FLOOR_MAX_TILT_DEG = 2.0
"""A fitted floor tilted more than this from level is not the floor: heights stay world z."""


def floor_heights(world: np.ndarray, floor_z: float, band: float = FLOOR_BAND_M) -> np.ndarray:
    """Each world point's height above the floor the frame itself shows, plus ``floor_z``: the
    plane fitted (least squares, trimmed three times to the readings within 3 robust spreads) to
    the readings within ``band`` of ``floor_z``. A camera pose a few tenths of a degree off (a
    robot's hand-eye calibration) tilts the world's floor by centimetres at a few metres; the
    frame's own floor does not tilt. World z where under 500 readings are near the floor, or the
    fit is tilted beyond ``FLOOR_MAX_TILT_DEG`` or lies more than ``band`` / 2 from ``floor_z``."""
    near = np.abs(world[:, 2] - floor_z) < band
    if near.sum() < 500:
        return world[:, 2]
    pts = world[near]
    A = np.c_[pts[:, :2], np.ones(len(pts))]
    keep = np.ones(len(pts), bool)
    for _ in range(3):
        coef = np.linalg.lstsq(A[keep], pts[keep, 2], rcond=None)[0]
        r = pts[:, 2] - A @ coef
        keep = np.abs(r) < max(3 * 1.4826 * np.median(np.abs(r[keep])), 1e-4)
    tilt = np.degrees(np.arctan(np.hypot(coef[0], coef[1])))
    centre = np.r_[world[near, :2].mean(axis=0), 1.0] @ coef
    if tilt > FLOOR_MAX_TILT_DEG or abs(centre - floor_z) > band / 2:
        return world[:, 2]
    return world[:, 2] - (world[:, :2] @ coef[:2] + coef[2]) + floor_z
