"""Pictures of a capture: pre/post RGB, depth, part labels, views, the trajectory over the pre view."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from siam.raycast import camera_rays, mesh_scene
from siam.types import Capture, JointType, RGBDFrame  # noqa: E402


def project(frame: RGBDFrame, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (N x 2) of world points in ``frame`` and a mask of those in front of it."""
    T_cam_world = np.linalg.inv(frame.T_world_cam)
    cam = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    front = cam[:, 2] > 1e-3
    z = np.where(front, cam[:, 2], 1.0)
    uv = np.stack([frame.K.fx * cam[:, 0] / z + frame.K.cx, frame.K.fy * cam[:, 1] / z + frame.K.cy], axis=1)
    return uv, front


def _labels_rgb(labels: np.ndarray) -> np.ndarray:
    palette = plt.get_cmap("tab10")
    out = np.full(labels.shape + (3,), 0.15)
    for pid in np.unique(labels):
        if pid >= 0:
            out[labels == pid] = palette(int(pid) % 10)[:3]
    return out


def capture_figures(capture: Capture, folder: Path) -> dict[str, Path]:
    """Write the capture's pictures into ``folder``; returns name -> path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, frame, title in zip(axes, (capture.pre, capture.post), ("pre-interaction", "post-interaction")):
        ax.imshow(frame.rgb)
        ax.set_title(title)
        ax.axis("off")
    paths["rgb"] = _save(fig, folder / "rgb_pre_post.png")

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    valid = np.concatenate([capture.pre.depth[capture.pre.depth > 0], capture.post.depth[capture.post.depth > 0]])
    vmin, vmax = (np.percentile(valid, [1, 99]) if len(valid) else (0, 1))
    for ax, frame, title in zip(axes, (capture.pre, capture.post), ("pre depth (m)", "post depth (m)")):
        im = ax.imshow(np.where(frame.depth > 0, frame.depth, np.nan), cmap="viridis", vmin=vmin, vmax=vmax)
        ax.set_title(title)
        ax.axis("off")
    fig.colorbar(im, ax=axes, shrink=0.8)
    paths["depth"] = _save(fig, folder / "depth_pre_post.png")

    if capture.pre.labels is not None and capture.post.labels is not None:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
        for ax, frame, title in zip(axes, (capture.pre, capture.post), ("pre part labels", "post part labels")):
            ax.imshow(_labels_rgb(frame.labels))
            ax.set_title(title)
            ax.axis("off")
        paths["labels"] = _save(fig, folder / "labels_pre_post.png")

    if capture.views:
        n = len(capture.views)
        cols = min(4, n)
        rows = int(np.ceil(n / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
        for ax in axes.ravel():
            ax.axis("off")
        for ax, (i, frame) in zip(axes.ravel(), enumerate(capture.views)):
            ax.imshow(frame.rgb)
            ax.set_title(f"view {i}  t={frame.t:.1f}s", fontsize=8)
        paths["views"] = _save(fig, folder / "views.png")

    first = capture.pre  # the first view the robot took, with the whole object in sight
    tr = capture.trajectory
    uv, front = project(first, tr.positions)
    fig, ax = plt.subplots(figsize=(7, 5.4))
    ax.imshow(first.rgb)
    sc = ax.scatter(uv[front, 0], uv[front, 1], c=tr.t[front], s=4, cmap="plasma")
    g_uv, g_front = project(first, capture.grasp.point[None])
    if g_front[0]:
        ax.scatter(*g_uv[0], marker="x", s=80, c="cyan", label="grasp point")
        ax.legend(loc="lower right")
    ax.set_xlim(0, first.K.width)
    ax.set_ylim(first.K.height, 0)
    ax.set_title("end-effector trajectory over the pre-interaction view (colour = time, s)")
    ax.axis("off")
    fig.colorbar(sc, ax=ax, shrink=0.7)
    paths["trajectory"] = _save(fig, folder / "trajectory.png")
    return paths


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def _over_rgb(frame: RGBDFrame, title: str):
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.imshow(frame.rgb, alpha=0.55)
    ax.set_xlim(0, frame.K.width)
    ax.set_ylim(frame.K.height, 0)
    ax.set_title(title)
    ax.axis("off")
    return fig, ax


def model_figures(frame: RGBDFrame, points: np.ndarray, flow: np.ndarray, proposals, moving: np.ndarray,
                  joints: dict, folder: Path) -> dict[str, Path]:
    """Segmentation, scene flow and estimated axes drawn over the pre-interaction RGB view."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    uv, front = project(frame, points)
    palette = plt.get_cmap("tab10")

    fig, ax = _over_rgb(frame, "part proposals (grey: static; label: joint type, score; * moving)")
    owner = np.full(len(points), -1)
    order = np.argsort(proposals.scores)  # higher scores drawn last, so they win overlaps
    for k in order:
        owner[proposals.masks[k]] = k
    still = (owner < 0) & front
    ax.scatter(uv[still, 0], uv[still, 1], s=3, c="0.5")
    for k in order:
        m = (owner == k) & front
        if not m.any():
            continue
        colour = palette(int(k) % 10)
        ax.scatter(uv[m, 0], uv[m, 1], s=4, color=colour)
        c = uv[m].mean(axis=0)
        ax.text(c[0], c[1], f"{proposals.semantic[k].value[:3]} {proposals.scores[k]:.2f}{' *' if moving[k] else ''}",
                color="white", fontsize=9, bbox={"facecolor": colour, "alpha": 0.8, "pad": 2})
    paths["segmentation"] = _save(fig, folder / "segmentation.png")

    fig, ax = _over_rgb(frame, "scene flow, pre -> post (arrows on every moving point)")
    uv_end, front_end = project(frame, points + flow)
    m = (np.linalg.norm(flow, axis=1) > 1e-4) & front & front_end
    ax.scatter(uv[front & ~m, 0], uv[front & ~m, 1], s=2, c="0.6")
    d = uv_end[m] - uv[m]
    ax.quiver(uv[m, 0], uv[m, 1], d[:, 0], d[:, 1], np.linalg.norm(flow[m], axis=1), angles="xy", scale_units="xy",
              scale=1, width=0.002, cmap="viridis")
    paths["flow"] = _save(fig, folder / "flow.png")

    fig, ax = _over_rgb(frame, "estimated joints (red: revolute axis, blue: prismatic direction)")
    ax.scatter(uv[front, 0], uv[front, 1], s=2, c="0.6")
    for k, e in joints.items():
        part_pts = points[proposals.masks[k]]
        if e.type is JointType.REVOLUTE:
            along = (part_pts - e.origin) @ e.axis
            ends = e.origin + np.outer([along.min() - 0.05, along.max() + 0.05], e.axis)
            colour = "red"
        else:
            c = part_pts.mean(axis=0)
            ends = np.stack([c, c + e.axis * max(0.1, 2 * e.delta)])
            colour = "blue"
        e_uv, e_front = project(frame, ends)
        if e_front.all():
            ax.annotate("", xy=e_uv[1], xytext=e_uv[0], arrowprops={"arrowstyle": "->", "color": colour, "lw": 2.5})
            unit_name = "deg" if e.type is JointType.REVOLUTE else "m"
            value = np.degrees(e.delta) if e.type is JointType.REVOLUTE else e.delta
            ax.text(*e_uv[1], f"{e.type.value} {value:.3g} {unit_name}", color=colour, fontsize=10)
    paths["axes"] = _save(fig, folder / "axes.png")
    return paths


def _raycast(meshes: list, T_world_cam: np.ndarray, K, scale: float = 0.5) -> np.ndarray:
    """Shaded render of ``meshes`` (one colour each) from a pinhole camera (OpenCV axes)."""
    import open3d.core as o3c

    scene = mesh_scene(meshes)
    W, H = int(K.width * scale), int(K.height * scale)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    origins, dirs = camera_rays(K, T_world_cam, u / scale, v / scale)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hit = scene.cast_rays(o3c.Tensor(np.hstack([origins, dirs]).astype(np.float32)))
    ids = hit["geometry_ids"].numpy().astype(np.int64)
    normals = hit["primitive_normals"].numpy()
    shade = 0.35 + 0.65 * np.abs(np.sum(normals * dirs, axis=1))
    palette = np.array([plt.get_cmap("tab10")(i)[:3] for i in range(10)])
    image = np.ones((len(ids), 3))
    ok = ids < len(meshes)
    image[ok] = palette[ids[ok] % 10] * shade[ok, None]
    image[ok & (ids == 0)] = 0.75 * shade[ok & (ids == 0), None]  # the base in grey
    return image.reshape(H, W, 3)


def mesh_figures(frame: RGBDFrame, parts: dict[str, object], folder: Path) -> dict[str, Path]:
    """Renders of the part meshes (base grey, one colour per moving part): from the capture's
    camera and from 60 degrees round the object."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = ["base"] + sorted(n for n in parts if n != "base")
    meshes = [parts[n] for n in names if n in parts]
    centre = np.vstack([m.vertices for m in meshes]).mean(axis=0)
    a = np.radians(60.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    around = np.eye(4)
    around[:3, :3] = R @ frame.T_world_cam[:3, :3]
    around[:3, 3] = centre + R @ (frame.T_world_cam[:3, 3] - centre)
    paths = {}
    for key, T in (("mesh_camera", frame.T_world_cam), ("mesh_around", around)):
        fig, ax = plt.subplots(figsize=(8, 6))
        ax.imshow(_raycast(meshes, T, frame.K))
        ax.set_title(f"reconstructed part meshes ({', '.join(names)}; base grey)")
        ax.axis("off")
        paths[key] = _save(fig, folder / f"{key}.png")
    return paths
