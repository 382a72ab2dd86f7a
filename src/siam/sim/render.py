"""Offscreen RGB, depth and part-label rendering from the wrist camera, and the depth noise model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np
from scipy import ndimage

from siam.camera import opengl_to_opencv
from siam.capture import as_stored_depth
from siam.config_check import check_config
from siam.errors import SiamError
from siam.sim.scene import Scene
from siam.sim.sensor import PoseError, RealisticSensor, random_holes
from siam.types import CameraIntrinsics, RGBDFrame

MAX_DEPTH_M = 3.0  # beyond the sensor's range: invalid


@dataclass(frozen=True)
class DepthNoiseConfig:
    """A structured-light depth model: axial noise growing with depth squared, dropout at depth
    edges, and holes."""

    sigma_0: float = 0.0005
    """Axial noise at zero range (m)."""
    sigma_z2: float = 0.0015
    """Axial noise growth (m per m^2): sigma = sigma_0 + sigma_z2 * z^2."""
    edge_jump: float = 0.02
    """A depth step larger than this (m) is an edge."""
    edge_dropout: float = 0.5
    """Probability that an edge pixel is lost."""
    n_holes_max: int = 4
    """At most this many holes (missing depth) per image."""
    hole_radius_px: tuple[int, int] = (3, 12)
    """Range of a hole's radius (pixels)."""

    SHARES: ClassVar[frozenset[str]] = frozenset({"edge_dropout"})

    def __post_init__(self) -> None:
        check_config(self)

    def apply(self, depth: np.ndarray, rgb: np.ndarray, K: CameraIntrinsics,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The noisy depth and the (unchanged) colour, as :class:`RealisticSensor` gives them."""
        return apply_depth_noise(depth, rng, self), rgb

    def describe(self) -> dict:
        return {"model": "structured"}


Sensor = DepthNoiseConfig | RealisticSensor
"""A depth model: ``apply(depth, rgb, K, rng) -> (depth, rgb)``."""


def apply_depth_noise(depth: np.ndarray, rng: np.random.Generator, cfg: DepthNoiseConfig) -> np.ndarray:
    """Noisy copy of ``depth`` (float32 metres, 0 = invalid); the input is left untouched."""
    valid = depth > 0
    noisy = depth + rng.normal(0.0, 1.0, depth.shape).astype(np.float32) * (cfg.sigma_0 + cfg.sigma_z2 * depth**2)
    # Edges: the largest depth jump to a 4-neighbour.
    jump = np.zeros_like(depth)
    for axis in (0, 1):
        d = np.abs(np.diff(depth, axis=axis))
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        jump = np.maximum(jump, np.pad(d, pad))
        pad[axis] = (1, 0)
        jump = np.maximum(jump, np.pad(d, pad))
    drop = (jump > cfg.edge_jump) & (rng.random(depth.shape) < cfg.edge_dropout)
    holes = random_holes(depth.shape, rng, cfg.n_holes_max, cfg.hole_radius_px)
    holes = ndimage.binary_dilation(holes & valid, iterations=1)
    noisy[~valid | drop | holes | (noisy > MAX_DEPTH_M)] = 0.0
    return np.clip(noisy, 0.0, None).astype(np.float32)


class FrameRenderer:
    """Renders :class:`RGBDFrame` s from the wrist camera of a :class:`Scene`."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        K = scene.K
        try:
            self._renderer = mujoco.Renderer(scene.model, K.height, K.width)
        except Exception as exc:  # MuJoCo raises FatalError or RuntimeError when no GL context exists
            import os

            raise SiamError(
                f"offscreen rendering failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')}: {exc}. "
                "Install the EGL/OSMesa libraries (make setup prints the apt command)."
            ) from exc
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._option.sitegroup[:] = 0
        self._option.flags[mujoco.mjtVisFlag.mjVIS_LIGHT] = 0

    def _update(self) -> None:
        self._renderer.update_scene(self.scene.data, camera=self.scene.arm.camera, scene_option=self._option)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    def camera_pose(self) -> np.ndarray:
        """``T_world_cam`` of the wrist camera now, OpenCV axes."""
        d, cam = self.scene.data, self.scene.arm.camera
        T = np.eye(4)
        T[:3, :3] = d.cam_xmat[cam].reshape(3, 3)
        T[:3, 3] = d.cam_xpos[cam]
        return opengl_to_opencv(T)

    def depth(self) -> np.ndarray:
        """The exact depth image now (m, 0 beyond the sensor's range): what the robot compares
        between two looks to see whether anything still moves."""
        self._renderer.enable_depth_rendering()
        self._update()
        depth = self._renderer.render().astype(np.float32)
        self._renderer.disable_depth_rendering()
        depth[(depth > MAX_DEPTH_M) | ~np.isfinite(depth)] = 0.0
        return depth

    def render(self, t: float, rng: np.random.Generator | None, noise: Sensor | None,
               pose: PoseError | None = None) -> RGBDFrame:
        """RGB, depth (through the sensor model ``noise``; exact when None), ground-truth labels
        (robot and floor -1; they stay with the geometry) and the camera pose (as the robot reports
        it, with ``pose`` error; exact when None) at the current state."""
        self._update()
        rgb = self._renderer.render().copy()
        self._renderer.enable_depth_rendering()
        self._update()
        depth = self._renderer.render().astype(np.float32)
        self._renderer.disable_depth_rendering()
        self._renderer.enable_segmentation_rendering()
        self._update()
        seg = self._renderer.render()
        self._renderer.disable_segmentation_rendering()
        depth[(depth > MAX_DEPTH_M) | ~np.isfinite(depth)] = 0.0
        if (noise is not None or pose is not None) and rng is None:
            raise ValueError("render: a random generator is needed when depth noise or pose error is on")
        if noise is not None:
            depth, rgb = noise.apply(depth, rgb, self.scene.K, rng)
        depth = as_stored_depth(depth)  # what the capture will hold: the robot acts on the same
        T_world_cam = self.camera_pose() if pose is None else pose.reported(self.camera_pose(), rng)
        labels = np.full(depth.shape, -1, dtype=np.int32)
        is_geom = (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & (seg[..., 0] >= 0)
        geom_part = self.scene.body_part[self.scene.model.geom_bodyid]
        labels[is_geom] = geom_part[seg[..., 0][is_geom]]
        return RGBDFrame(rgb=rgb, depth=depth, T_world_cam=T_world_cam, K=self.scene.K, t=float(t), labels=labels)

    def close(self) -> None:
        self._renderer.close()
