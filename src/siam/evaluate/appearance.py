"""How the exported model looks against what the camera saw: the URDF rendered in MuJoCo (with
its colours, ``siam.mjcf``) from the capture's camera poses at the model's joint states, against
the captured RGB on the object's pixels (PSNR and SSIM).

The model is rendered unlit (each texture shown as baked, no light added), because its colours
are the observed, already lit colours. The object's pixels are those the ground-truth labels give
the object (the robot and the background excluded); where the model is missing there, its
background counts against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter

from siam.camera import opengl_to_opencv
from siam.evaluate.scores import AppearanceScores, FrameAppearance
from siam.mjcf import mujoco_spec
from siam.types import RGBDFrame

SSIM_SIGMA_PX = 1.5
"""Gaussian window of the SSIM statistics (the usual 11 x 11, sigma 1.5)."""


@dataclass(frozen=True)
class ExportedModel:
    """What the appearance score needs of an exported model."""

    urdf: Path
    T_world_base: np.ndarray
    """Where the URDF's base link stands in the capture's world."""
    post_states: dict[str, float]
    """URDF joint name -> its observed motion, the state of the post frame."""


def psnr_db(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Peak signal-to-noise ratio (dB) of two uint8 RGB images on the ``mask`` pixels."""
    mse = float(np.mean((a[mask].astype(np.float64) - b[mask].astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Mean structural similarity of two uint8 RGB images (on their luminance) over ``mask``."""
    grey = np.array([0.299, 0.587, 0.114])
    x, y = a.astype(np.float64) @ grey, b.astype(np.float64) @ grey
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2

    def blur(img: np.ndarray) -> np.ndarray:
        return gaussian_filter(img, SSIM_SIGMA_PX, truncate=3.5)

    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    return float(s[mask].mean())


class ModelRenderer:
    """Offscreen MuJoCo renders of an exported URDF, placed at ``T_world_base`` in the world."""

    def __init__(self, urdf: Path, T_world_base: np.ndarray, width: int, height: int, fovy_deg: float) -> None:
        import mujoco

        self._mj = mujoco
        urdf = Path(urdf)
        spec = mujoco_spec(urdf.read_text(), lambda name: urdf.parent / name)
        for geom in spec.geoms:
            if "_collision_" in geom.meshname:
                geom.group = 3  # not drawn
        for material in spec.materials:
            material.emission, material.specular, material.shininess = 1.0, 0.0, 0.0
        spec.visual.headlight.active = 0
        spec.visual.headlight.ambient = [0.0, 0.0, 0.0]
        spec.visual.headlight.diffuse = [0.0, 0.0, 0.0]
        spec.visual.headlight.specular = [0.0, 0.0, 0.0]
        spec.worldbody.add_camera(name="capture", fovy=fovy_deg)
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        self.T_base_world = np.linalg.inv(np.asarray(T_world_base, float))
        self._renderer = mujoco.Renderer(self.m, height, width)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        self._option.flags[mujoco.mjtVisFlag.mjVIS_LIGHT] = 0

    def render(self, T_world_cam: np.ndarray, joint_states: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """(H x W x 3 uint8 RGB, H x W bool: the model covers the pixel) from the OpenCV camera
        ``T_world_cam`` with the named joints at ``joint_states`` (the others at 0)."""
        mj, m, d = self._mj, self.m, self.d
        mj.mj_resetData(m, d)
        for name, q in joint_states.items():
            d.qpos[m.jnt_qposadr[m.joint(name).id]] = q
        T = opengl_to_opencv(self.T_base_world @ np.asarray(T_world_cam, float))  # to OpenGL axes
        cam = m.camera("capture").id
        m.cam_pos[cam] = T[:3, 3]
        quat = np.zeros(4)
        mj.mju_mat2Quat(quat, T[:3, :3].ravel())
        m.cam_quat[cam] = quat
        mj.mj_forward(m, d)
        scene_flags = mj.mjtRndFlag
        self._renderer.update_scene(d, camera=cam, scene_option=self._option)
        for flag in (scene_flags.mjRND_SHADOW, scene_flags.mjRND_REFLECTION, scene_flags.mjRND_SKYBOX):
            self._renderer.scene.flags[flag] = 0
        rgb = self._renderer.render().copy()
        self._renderer.enable_segmentation_rendering()
        self._renderer.update_scene(d, camera=cam, scene_option=self._option)
        seg = self._renderer.render()
        self._renderer.disable_segmentation_rendering()
        return rgb, seg[..., 0] >= 0

    def close(self) -> None:
        self._renderer.close()


@dataclass(frozen=True)
class ModelRenders:
    """The model rendered from the pre camera at the pre state (every joint 0) and from the post
    camera at the observed motion: (H x W x 3 uint8 RGB, H x W bool covered) each."""

    pre: tuple[np.ndarray, np.ndarray]
    post: tuple[np.ndarray, np.ndarray]


def render_model(model: ExportedModel, pre: RGBDFrame, post: RGBDFrame) -> ModelRenders:
    """Both renders, from one renderer (the model is compiled once)."""
    K = pre.K
    renderer = ModelRenderer(model.urdf, model.T_world_base, K.width, K.height, fovy_deg(K))
    try:
        return ModelRenders(renderer.render(pre.T_world_cam, {}), renderer.render(post.T_world_cam, model.post_states))
    finally:
        renderer.close()


def fovy_deg(K) -> float:
    """The vertical field of view of intrinsics ``K`` (MuJoCo cameras take it; degrees)."""
    return float(np.degrees(2 * np.arctan(K.height / 2 / K.fy)))


def appearance(renders: ModelRenders, pre: RGBDFrame, post: RGBDFrame) -> AppearanceScores:
    """PSNR and SSIM of the renders against the pre and post RGB, on each frame's object pixels
    (ground-truth labels >= 0; a frame without labels or object pixels is not scored)."""
    out = []
    for name, frame, (rgb, covered) in (("pre", pre, renders.pre), ("post", post, renders.post)):
        if frame.labels is None or not (frame.labels >= 0).any():
            continue
        mask = frame.labels >= 0
        out.append(FrameAppearance(name, psnr_db(rgb, frame.rgb, mask), ssim(rgb, frame.rgb, mask),
                                   int(mask.sum()), float(covered[mask].mean())))
    return AppearanceScores(out)


def render_figure(renders: ModelRenders, pre: RGBDFrame, post: RGBDFrame, path: Path) -> Path:
    """``path`` (PNG): the captured pre and post RGB above the coloured model rendered in MuJoCo
    from the same cameras at the model's joint states."""
    from PIL import Image

    grid = np.vstack([np.hstack([pre.rgb, post.rgb]), np.hstack([renders.pre[0], renders.post[0]])])
    Image.fromarray(grid).save(path)
    return path
