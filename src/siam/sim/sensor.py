"""A realistic active-stereo depth camera (RealSense D435-like) and camera-pose error.

The structured model in :mod:`siam.sim.render` adds noise to a perfect depth image. This one
follows how a stereo depth camera makes its image, so that its failures look like a real one's:

- depth comes from disparity ``d = f b / z`` (``b``: the stereo baseline), measured with a
  sub-pixel error that is correlated over the matching window and then quantised, so the depth
  error grows with the square of depth and comes in steps;
- the right imager does not see what a nearer surface hides from it: an invalid shadow band
  left of every foreground edge, as wide as the disparity jump;
- pixels on a depth edge mix foreground and background ("flying pixels") or are lost;
- dark (little texture and IR return), grazing, and saturated surfaces facing the camera (the
  projector's specular reflection) give no depth, and a few textureless patches are holes;
- the depth is registered to colour through a calibration a pixel off: the colour image is
  shifted against depth and labels (which stay with the geometry) by a per-capture offset.

:class:`PoseErrorConfig` models the camera pose a robot reports: a hand-eye calibration error,
constant over a capture, and a per-frame repeatability error of the arm (and base).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from siam.config_check import check_config
from siam.types import CameraIntrinsics


@dataclass(frozen=True)
class RealisticDepthConfig:
    """A D435-like active-stereo depth camera (``--noise realistic``; ``--realistic.*``)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"baseline_m", "subpixel_px", "max_depth_m"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"flying_share", "edge_dropout", "dark_luma", "dark_dropout",
                                                  "saturated_luma"})

    baseline_m: float = 0.050
    """Stereo baseline (m; the D435's is 50 mm)."""
    sigma_disparity_px: float = 0.08
    """Disparity error, RMS (pixels; about the D435's sub-pixel accuracy on a textured surface)."""
    correlation_px: float = 1.5
    """The disparity error is correlated over about this many pixels (the matching window)."""
    subpixel_px: float = 1 / 32
    """Disparity is quantised to this step (pixels; 5 fractional bits)."""
    min_depth_m: float = 0.2
    """Nearer surfaces give no depth (m)."""
    max_depth_m: float = 3.0
    """Farther surfaces give no depth (m)."""
    edge_jump_rel: float = 0.03
    """A step to a neighbour larger than this share of the depth is a depth edge."""
    flying_share: float = 0.5
    """Share of edge pixels that mix foreground and background depth (flying pixels)."""
    edge_dropout: float = 0.3
    """Share of the other edge pixels that are lost."""
    dark_luma: float = 0.08
    """Below this luminance (0-1) a surface returns too little to match; the dropout grows linearly
    to ``dark_dropout`` at black."""
    dark_dropout: float = 0.9
    """Dropout probability of a black pixel."""
    saturated_luma: float = 0.97
    """At or above this luminance, on a surface facing the camera within ``specular_deg``, a pixel
    is the projector's specular reflection: no depth (a white surface seen obliquely is read)."""
    specular_deg: float = 12.0
    """The cone about the view ray within which a saturated surface reflects the projector."""
    grazing_deg: float = 80.0
    """Surfaces seen more obliquely than this (angle between the view ray and the normal) give no depth."""
    n_holes_max: int = 3
    """At most this many textureless holes per image."""
    hole_radius_px: tuple[int, int] = (3, 10)
    """Range of a textureless hole's radius (pixels)."""
    misregistration_px: float = 1.0
    """The colour image is off its depth by up to this many pixels in x and in y (per capture)."""

    def __post_init__(self) -> None:
        extra = [] if self.min_depth_m < self.max_depth_m else \
            [f"--min-depth-m: expected below --max-depth-m ({self.max_depth_m}), got {self.min_depth_m}"]
        check_config(self, extra)


@dataclass(frozen=True)
class RealisticSensor:
    """One capture's camera: the settings and the colour-to-depth offset drawn for it."""

    cfg: RealisticDepthConfig
    offset_px: tuple[float, float]

    @classmethod
    def draw(cls, cfg: RealisticDepthConfig, rng: np.random.Generator) -> RealisticSensor:
        dx, dy = rng.uniform(-cfg.misregistration_px, cfg.misregistration_px, 2)
        return cls(cfg, (float(dx), float(dy)))

    def apply(self, depth: np.ndarray, rgb: np.ndarray, K: CameraIntrinsics,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The sensor's depth (float32 m, 0 = none) and colour for an exact ``depth`` and ``rgb``."""
        return realistic_depth(depth, rgb, K, rng, self.cfg), shift_image(rgb, self.offset_px)

    def describe(self) -> dict:
        return {"model": "realistic", "misregistration_px": list(self.offset_px)}


def shift_image(rgb: np.ndarray, offset_px: tuple[float, float]) -> np.ndarray:
    """``rgb`` moved by ``(dx, dy)`` pixels (bilinear, edges repeated)."""
    dx, dy = offset_px
    out = np.stack([ndimage.shift(rgb[..., c].astype(np.float32), (dy, dx), order=1, mode="nearest")
                    for c in range(rgb.shape[2])], axis=-1)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _correlated_noise(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance Gaussian noise, smoothed over ``sigma_px`` pixels."""
    white = rng.normal(0.0, 1.0, shape).astype(np.float32)
    if sigma_px <= 0:
        return white
    smooth = ndimage.gaussian_filter(white, sigma_px, mode="reflect")
    return smooth * np.float32(2.0 * np.sqrt(np.pi) * sigma_px)  # the std of smoothed white noise is 1/(2 sqrt(pi) s)


def _stereo_shadow(disparity: np.ndarray) -> np.ndarray:
    """Pixels the right imager cannot see: a nearer pixel further right lands left of them.

    A left-image pixel ``u`` with disparity ``d`` is at ``u - d`` in the right image; it is
    hidden when some ``u' > u`` lands at ``u' - d' < u - d`` (half a pixel of margin).
    """
    h, w = disparity.shape
    u = np.arange(w, dtype=np.float32)[None, :]
    right = np.where(disparity > 0, u - disparity, np.inf)
    suffix_min = np.minimum.accumulate(right[:, ::-1], axis=1)[:, ::-1]
    nearest_right = np.concatenate([suffix_min[:, 1:], np.full((h, 1), np.inf, np.float32)], axis=1)
    return (disparity > 0) & (right > nearest_right + 0.5)


def _edges(depth: np.ndarray, rel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge pixels (a step to a valid 8-neighbour above ``rel`` of the depth), and the nearest and
    farthest valid depth around each pixel."""
    valid = depth > 0
    near = ndimage.minimum_filter(np.where(valid, depth, np.inf), size=3, mode="nearest")
    far = ndimage.maximum_filter(np.where(valid, depth, 0.0), size=3, mode="nearest")
    edge = valid & ((far - depth > rel * depth) | (depth - near > rel * depth))
    return edge, near, far


def _normal_angle_deg(depth: np.ndarray, K: CameraIntrinsics) -> np.ndarray:
    """Angle between each pixel's view ray and the surface normal from the depth gradient (deg)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    z = depth.astype(np.float32)
    pts = np.stack([(u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z], axis=-1)
    du = np.gradient(pts, axis=1)
    dv = np.gradient(pts, axis=0)
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1) * np.linalg.norm(pts, axis=-1)
    cos = np.abs(np.einsum("hwc,hwc->hw", n, pts)) / np.maximum(norm, 1e-12)
    return np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))


def random_holes(shape: tuple[int, int], rng: np.random.Generator, n_max: int,
                 radius_px: tuple[int, int]) -> np.ndarray:
    """Up to ``n_max`` elliptical holes (radii in ``radius_px``) at random places: where a
    sensor finds nothing to match. Both depth models draw them this way."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    holes = np.zeros(shape, dtype=bool)
    for _ in range(int(rng.integers(0, n_max + 1))):
        cy, cx = rng.integers(0, h), rng.integers(0, w)
        ry, rx = rng.integers(*radius_px, size=2)
        holes |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1.0
    return holes


def _measured_depth(depth: np.ndarray, fb: float, rng: np.random.Generator, cfg: RealisticDepthConfig) -> np.ndarray:
    """Depth through a noisy, quantised disparity (0 where the exact depth is 0)."""
    valid = depth > 0
    disparity = np.where(valid, fb / np.where(valid, depth, 1.0), 0.0)
    noisy = disparity + cfg.sigma_disparity_px * _correlated_noise(depth.shape, cfg.correlation_px, rng)
    quantised = np.round(noisy / cfg.subpixel_px) * cfg.subpixel_px
    ok = valid & (quantised > 0)
    return np.where(ok, fb / np.where(ok, quantised, 1.0), 0.0).astype(np.float32)


def _luma(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0


def realistic_depth(depth: np.ndarray, rgb: np.ndarray, K: CameraIntrinsics, rng: np.random.Generator,
                    cfg: RealisticDepthConfig) -> np.ndarray:
    """What a D435-like camera measures of a scene whose exact depth is ``depth`` (float32 m,
    0 = nothing) and whose colour is ``rgb``; the inputs are left untouched."""
    fb = K.fx * cfg.baseline_m
    valid = (depth >= cfg.min_depth_m) & (depth <= cfg.max_depth_m)
    exact = np.where(valid, depth, 0.0).astype(np.float32)
    shadow = _stereo_shadow(np.where(valid, fb / np.where(valid, exact, 1.0), 0.0).astype(np.float32))
    edge, near, far = _edges(exact, cfg.edge_jump_rel)
    out = _measured_depth(exact, fb, rng, cfg)
    flying = edge & (rng.random(depth.shape) < cfg.flying_share)
    mix = rng.random(depth.shape).astype(np.float32)
    out[flying] = (mix * near + (1.0 - mix) * far)[flying]
    lost = edge & ~flying & (rng.random(depth.shape) < cfg.edge_dropout)
    luma = _luma(rgb)
    dark = rng.random(depth.shape) < cfg.dark_dropout * np.clip((cfg.dark_luma - luma) / cfg.dark_luma, 0.0, 1.0)
    angle = _normal_angle_deg(exact, K)
    grazing = ~edge & (angle > cfg.grazing_deg)  # an edge's own pixels fly or drop above
    specular = (luma >= cfg.saturated_luma) & (angle < cfg.specular_deg)
    bad = shadow | lost | dark | grazing | specular
    bad |= ndimage.binary_dilation(random_holes(depth.shape, rng, cfg.n_holes_max, cfg.hole_radius_px) & valid,
                                   iterations=1)
    out[~valid | bad | (out < cfg.min_depth_m) | (out > cfg.max_depth_m)] = 0.0
    return out


@dataclass(frozen=True)
class PoseErrorConfig:
    """The camera pose a robot reports (``--pose-error``; ``--pose.*``): RMS sizes of the errors."""

    hand_eye_mm: float = 3.0
    """Hand-eye calibration error (translation, RMS over the three axes together), constant over a capture."""
    hand_eye_deg: float = 0.3
    """Hand-eye calibration error (rotation, RMS), constant over a capture."""
    repeat_mm: float = 1.0
    """Per-frame repeatability of the arm and base (translation, RMS)."""
    repeat_deg: float = 0.1
    """Per-frame repeatability (rotation, RMS)."""

    def __post_init__(self) -> None:
        check_config(self)


def _small_transform(mm: float, deg: float, rng: np.random.Generator) -> np.ndarray:
    """A random rigid transform with RMS translation ``mm`` and RMS rotation ``deg``."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, np.radians(deg) / np.sqrt(3.0), 3)).as_matrix()
    T[:3, 3] = rng.normal(0.0, mm / 1000.0 / np.sqrt(3.0), 3)
    return T


@dataclass(frozen=True)
class PoseError:
    """One capture's pose error: the hand-eye error drawn for it, and the per-frame error's size."""

    cfg: PoseErrorConfig
    hand_eye: np.ndarray

    @classmethod
    def draw(cls, cfg: PoseErrorConfig, rng: np.random.Generator) -> PoseError:
        return cls(cfg, _small_transform(cfg.hand_eye_mm, cfg.hand_eye_deg, rng))

    def reported(self, T_world_cam: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The pose the robot reports for a camera truly at ``T_world_cam``."""
        return T_world_cam @ _small_transform(self.cfg.repeat_mm, self.cfg.repeat_deg, rng) @ self.hand_eye

    def describe(self) -> dict:
        he = self.hand_eye
        return {"hand_eye_translation_mm": float(np.linalg.norm(he[:3, 3]) * 1000),
                "hand_eye_rotation_deg": float(np.degrees(Rotation.from_matrix(he[:3, :3]).magnitude())),
                "repeat_mm": self.cfg.repeat_mm, "repeat_deg": self.cfg.repeat_deg}
