"""The paper's Gaussian-splatting stage: planar (2D) Gaussians fitted to every RGB-D frame.

Surfels (2D Gaussians: a centre, two tangent axes and their scales, an opacity and a colour) start
on the fused surface's seen vertices, each belonging to one part. A frame is rendered with every
moving part's surfels carried to that frame's configuration by the estimated joint, as 2DGS does:
each pixel's ray meets each surfel's plane, the Gaussian's value there (with a screen filter of
0.7 pixel, so no surfel falls between pixels) is its opacity, and the surfels are composited front to
back. The losses, on each frame's object pixels: colour (L1), depth (L1 in units of the sensor's
noise at that range, so near views count more), coverage, and the normal each surfel gives
against the normal of the rendered depth (2DGS's normal consistency); on the other pixels, no
surface in front of what the frame measured (free space). Pure PyTorch on the CPU; one frame per
step, on every ``stride``-th pixel.

The fitted surfels then render each frame's depth at full resolution; where it lies within the
noise of what was measured, it replaces the measurement for the TSDF fusion (``fusion``), and the
surfels' colours are baked into the part meshes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

SCREEN_FILTER_PX = 0.7
"""Standard deviation (pixels of the rendered grid) of the screen-space filter (2DGS's sqrt(2)/2)."""
MIN_ALPHA = 1.0 / 255.0
"""Surfel-pixel pairs below this opacity are not composited."""


@dataclass(frozen=True)
class SplatView:
    """One frame as the splatting stage sees it."""

    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32 metres, 0 = no reading
    labels: np.ndarray  # H x W int: the object pixel's part, -1 elsewhere (not object, or unexplained)
    K: np.ndarray  # fx, fy, cx, cy
    T_cam_world: np.ndarray  # 4 x 4
    motions: dict[int, np.ndarray]  # part -> 4 x 4 world motion from the pre configuration to this frame


@dataclass(frozen=True)
class SplatSettings:
    """The stage's settings (``ReconstructConfig.splat_*`` sets the first three)."""

    iterations: int = 200
    surfels: int = 30_000
    stride: int = 2
    noise_sigma_m: float = 0.002
    """Depth noise at zero range (m) ..."""
    noise_sigma_per_m2: float = 0.0015
    """... plus this times depth squared (a structured-light sensor's noise)."""
    seed: int = 0


@dataclass
class Surfels:
    """The fitted surfels (numpy, pre-interaction configuration, world frame)."""

    means: np.ndarray  # N x 3
    axes: np.ndarray  # N x 3 x 3, columns: tangent u, tangent v, normal
    scales: np.ndarray  # N x 2 (m)
    opacity: np.ndarray  # N
    colours: np.ndarray  # N x 3 in 0..1
    parts: np.ndarray  # N int


def noise_sigma(depth, s: SplatSettings):
    """The sensor's depth noise (m) at ``depth`` (numpy or torch)."""
    return s.noise_sigma_m + s.noise_sigma_per_m2 * depth**2


def initial_surfels(meshes: dict[int, object], colours: dict[int, np.ndarray], seen: dict[int, np.ndarray],
                    voxel: float, s: SplatSettings) -> Surfels:
    """Surfels on the seen vertices of each part's mesh (up to ``s.surfels`` in all, shared by
    vertex count), oriented by the vertex normals, sized to their spacing."""
    rng = np.random.default_rng(s.seed)
    total = sum(int(m.sum()) for m in seen.values())
    keep_share = min(1.0, s.surfels / max(total, 1))
    means, normals, cols, parts = [], [], [], []
    for k, mesh in meshes.items():
        idx = np.flatnonzero(seen.get(k, np.zeros(0, bool)))
        if keep_share < 1.0:
            idx = rng.choice(idx, size=int(round(len(idx) * keep_share)), replace=False)
        means.append(np.asarray(mesh.vertices)[idx])
        normals.append(np.asarray(mesh.vertex_normals)[idx])
        cols.append(colours[k][idx] / 255.0 if k in colours else np.full((len(idx), 3), 0.5))
        parts.append(np.full(len(idx), k))
    means = np.vstack(means) if means else np.zeros((0, 3))
    if not len(means):
        return Surfels(means=means, axes=np.zeros((0, 3, 3)), scales=np.zeros((0, 2)), opacity=np.zeros(0),
                       colours=np.zeros((0, 3)), parts=np.zeros(0, int))
    spacing = cKDTree(means).query(means, k=4)[0][:, 1:].mean(axis=1) if len(means) > 4 else np.full(len(means), voxel)
    sigma = np.clip(0.6 * spacing, 0.5 * voxel, 3.0 * voxel)
    return Surfels(means=means, axes=tangent_frames(np.vstack(normals)), scales=np.stack([sigma, sigma], axis=1),
                   opacity=np.full(len(means), 0.9), colours=np.vstack(cols), parts=np.concatenate(parts))


def tangent_frames(normals: np.ndarray) -> np.ndarray:
    """N x 3 x 3 rotations whose third column is each unit normal."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(n[:, [2]]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.stack([u, np.cross(n, u), n], axis=2)


def _quaternions(R: np.ndarray) -> np.ndarray:
    """N x 4 (w, x, y, z) unit quaternions of N rotations."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(R).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def _rotations(q):
    """N x 3 x 3 rotations of N (w, x, y, z) quaternions (torch; normalised here)."""
    import torch

    q = q / q.norm(dim=1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], dim=1).reshape(-1, 3, 3)


class _Params:
    """The optimised tensors of a set of surfels."""

    def __init__(self, sf: Surfels):
        import torch

        def leaf(a):
            return torch.tensor(np.asarray(a), dtype=torch.float32, requires_grad=True)

        self.means = leaf(sf.means)
        self.quats = leaf(_quaternions(sf.axes))
        self.log_scales = leaf(np.log(sf.scales))
        self.opacity_logit = leaf(np.log(sf.opacity / (1 - sf.opacity)))
        self.colour_logit = leaf(np.log(np.clip(sf.colours, 0.02, 0.98) / (1 - np.clip(sf.colours, 0.02, 0.98))))
        self.parts = sf.parts

    def groups(self, voxel: float) -> list[dict]:
        return [{"params": [self.means], "lr": 0.05 * voxel}, {"params": [self.quats], "lr": 0.005},
                {"params": [self.log_scales], "lr": 0.01}, {"params": [self.opacity_logit], "lr": 0.05},
                {"params": [self.colour_logit], "lr": 0.05}]

    def surfels(self) -> Surfels:
        import torch

        with torch.no_grad():
            return Surfels(means=self.means.numpy().astype(np.float64),
                           axes=_rotations(self.quats).numpy().astype(np.float64),
                           scales=self.log_scales.exp().numpy().astype(np.float64),
                           opacity=torch.sigmoid(self.opacity_logit).numpy().astype(np.float64),
                           colours=torch.sigmoid(self.colour_logit).numpy().astype(np.float64), parts=self.parts)


def _posed(p: _Params, view: SplatView):
    """Centres (N x 3) and axes (N x 3 x 3) of the surfels in ``view``'s camera frame, each part
    carried by its motion at the view."""
    import torch

    labels = sorted(set(np.unique(p.parts).tolist()))
    motions = np.stack([view.T_cam_world @ view.motions.get(k, np.eye(4)) for k in labels])
    index = torch.as_tensor(np.searchsorted(labels, p.parts))
    M = torch.as_tensor(motions, dtype=torch.float32)[index]
    R = M[:, :3, :3] @ _rotations(p.quats)
    centres = (M[:, :3, :3] @ p.means.unsqueeze(2)).squeeze(2) + M[:, :3, 3]
    return centres, R


def _pairs(centres, scales, K: np.ndarray, shape: tuple[int, int], stride: int, reach: int):
    """(surfel, pixel) pairs of the rendered grid each surfel may cover: within three of its
    standard deviations (at most ``reach`` grid pixels) of its projected centre."""
    import torch

    fx, fy, cx, cy = K
    h, w = shape
    with torch.no_grad():
        z = centres[:, 2]
        front = z > 0.05
        zs = torch.where(front, z, torch.ones_like(z))
        gx = ((centres[:, 0] / zs * fx + cx) - stride // 2) / stride
        gy = ((centres[:, 1] / zs * fy + cy) - stride // 2) / stride
        radius = (3.0 * scales.max(dim=1).values * fx / zs / stride).clamp(1.0, float(reach))
        offsets = torch.arange(-reach, reach + 1)
        oy, ox = torch.meshgrid(offsets, offsets, indexing="ij")
        ox, oy = ox.reshape(1, -1), oy.reshape(1, -1)
        px = gx.round().long().unsqueeze(1) + ox
        py = gy.round().long().unsqueeze(1) + oy
        ok = front.unsqueeze(1) & (px >= 0) & (px < w) & (py >= 0) & (py < h)
        ok &= (ox**2 + oy**2).float() <= (radius.unsqueeze(1) + 0.5) ** 2
        surfel = torch.arange(len(centres)).unsqueeze(1).expand_as(px)[ok]
        return surfel, py[ok] * w + px[ok], gx, gy


def render(p: _Params, view: SplatView, stride: int, reach: int = 3) -> dict:
    """Colour, depth (z), opacity and normal of every ``stride``-th pixel of ``view`` (flat,
    row-major over the H/stride x W/stride grid), differentiable in ``p``."""
    import torch

    h, w = -(-view.depth.shape[0] // stride), -(-view.depth.shape[1] // stride)
    centres, R = _posed(p, view)
    scales = p.log_scales.exp()
    surfel, pixel, gx, gy = _pairs(centres, scales.detach(), view.K, (h, w), stride, reach)
    fx, fy, cx, cy = view.K
    u = (pixel % w).float() * stride + stride // 2
    v = (pixel // w).float() * stride + stride // 2
    ray = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], dim=1)
    c, Rs = centres[surfel], R[surfel]
    normal = Rs[:, :, 2]
    facing = (normal * ray).sum(1)
    ok = facing.detach().abs() > 1e-3
    t = (normal * c).sum(1) / torch.where(ok, facing, torch.ones_like(facing))
    local = t.unsqueeze(1) * ray - c
    a = (local * Rs[:, :, 0]).sum(1) / scales[surfel, 0]
    b = (local * Rs[:, :, 1]).sum(1) / scales[surfel, 1]
    screen = ((pixel % w).float() - gx[surfel]) ** 2 + ((pixel // w).float() - gy[surfel]) ** 2
    g = torch.maximum(torch.exp(-0.5 * (a * a + b * b)), torch.exp(-0.5 * screen / SCREEN_FILTER_PX**2))
    alpha = (torch.sigmoid(p.opacity_logit)[surfel] * g).clamp(max=0.99)
    keep = ok & (t.detach() > 0.05) & (alpha.detach() > MIN_ALPHA)
    oriented = torch.where((facing > 0).unsqueeze(1), -normal, normal)
    return _composite(pixel[keep], t[keep], alpha[keep], torch.sigmoid(p.colour_logit)[surfel[keep]],
                      oriented[keep], h * w)


def _composite(pixel, t, alpha, colour, normal, n_pixels: int) -> dict:
    """Front-to-back alpha compositing of (surfel, pixel) pairs, per pixel."""
    import torch

    order = torch.argsort(pixel.double() * 1000.0 + t.detach().double().clamp(max=999.0))
    pixel, t, alpha, colour, normal = pixel[order], t[order], alpha[order], colour[order], normal[order]
    start = torch.ones_like(pixel, dtype=torch.bool)
    start[1:] = pixel[1:] != pixel[:-1]
    first = torch.cummax(torch.where(start, torch.arange(len(pixel)), torch.zeros_like(pixel)), 0).values
    log_keep = torch.log1p(-alpha)
    inclusive = torch.cumsum(log_keep, 0)
    before = inclusive - log_keep - (inclusive[first] - log_keep[first])
    weight = alpha * torch.exp(before)

    def gather(values):
        shape = (n_pixels,) + tuple(values.shape[1:])
        return torch.zeros(shape, dtype=values.dtype).index_add_(0, pixel, weight.reshape(-1, *[1] * (values.dim() - 1)) * values)

    return {"rgb": gather(colour), "z": gather(t), "acc": gather(torch.ones_like(t)), "normal": gather(normal)}


def _targets(view: SplatView, stride: int, s: SplatSettings) -> dict:
    """The view's measurements on the rendered grid (every ``stride``-th pixel, flat)."""
    import torch

    o = stride // 2
    depth = view.depth[o::stride, o::stride]
    labels = view.labels[o::stride, o::stride]
    return {"rgb": torch.as_tensor(view.rgb[o::stride, o::stride].reshape(-1, 3) / 255.0, dtype=torch.float32),
            "z": torch.as_tensor(depth.ravel(), dtype=torch.float32),
            "object": torch.as_tensor((labels.ravel() >= 0) & (depth.ravel() > 0)),
            "sigma": torch.as_tensor(noise_sigma(depth.ravel(), s), dtype=torch.float32),
            "shape": depth.shape}


def _loss(out: dict, tg: dict, view: SplatView, stride: int):
    """The stage's loss for one view (see the module's docstring)."""

    obj, acc = tg["object"], out["acc"]
    covered = obj & (acc.detach() > 0.5)
    z = out["z"] / acc.clamp_min(1e-6)
    colour = (out["rgb"][obj] - tg["rgb"][obj] * acc[obj].unsqueeze(1)).abs().mean() if obj.any() else acc.sum() * 0
    depth = ((z[covered] - tg["z"][covered]).abs() / tg["sigma"][covered]).clamp(max=5.0).mean() if covered.any() else acc.sum() * 0
    coverage = (1 - acc[obj]).clamp_min(0).mean() if obj.any() else acc.sum() * 0
    measured = (tg["z"] > 0) & ~obj
    in_front = measured & (z.detach() < tg["z"] - 3 * tg["sigma"])
    free = acc[in_front].sum() / max(int(measured.sum()), 1)
    return colour + 0.1 * depth + 0.1 * coverage + 0.1 * free + 0.05 * _normal_consistency(out, z, tg, view, stride)


def _normal_consistency(out: dict, z, tg: dict, view: SplatView, stride: int):
    """Mean 1 - |n_surfels . n_depth| over covered object pixels whose four neighbours are covered
    too (n_depth from the rendered depth's central differences)."""
    import torch

    h, w = tg["shape"]
    fx, fy, cx, cy = view.K
    o = stride // 2
    v, u = torch.meshgrid(torch.arange(h) * stride + o, torch.arange(w) * stride + o, indexing="ij")
    zz = z.reshape(h, w)
    P = torch.stack([(u - cx) / fx * zz, (v - cy) / fy * zz, zz], dim=2)
    dx, dy = P[1:-1, 2:] - P[1:-1, :-2], P[2:, 1:-1] - P[:-2, 1:-1]
    n = torch.linalg.cross(dx, dy, dim=2)
    n = n / n.norm(dim=2, keepdim=True).clamp_min(1e-9)
    covered = (tg["object"] & (out["acc"].detach() > 0.5)).reshape(h, w)
    ok = covered[1:-1, 1:-1] & covered[1:-1, 2:] & covered[1:-1, :-2] & covered[2:, 1:-1] & covered[:-2, 1:-1]
    if not ok.any():
        return z.sum() * 0
    ns = out["normal"].reshape(h, w, 3)[1:-1, 1:-1]
    ns = ns / ns.norm(dim=2, keepdim=True).clamp_min(1e-9)
    return (1 - (ns[ok] * n[ok]).sum(1).abs()).mean()


def fit(surfels: Surfels, views: list[SplatView], voxel: float, s: SplatSettings) -> tuple[Surfels, list[float]]:
    """The surfels optimised against ``views`` (Adam, one view per step, views in a seeded shuffled
    order), and the loss of each step."""
    import torch

    torch.manual_seed(s.seed)
    rng = np.random.default_rng(s.seed)
    p = _Params(surfels)
    opt = torch.optim.Adam(p.groups(voxel))
    targets = [_targets(v, s.stride, s) for v in views]
    order: list[int] = []
    losses = []
    for _ in range(s.iterations):
        if not order:
            order = rng.permutation(len(views)).tolist()
        i = order.pop()
        opt.zero_grad()
        loss = _loss(render(p, views[i], s.stride), targets[i], views[i], s.stride)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return p.surfels(), losses


def rendered_depth(surfels: Surfels, view: SplatView, min_acc: float = 0.5) -> np.ndarray:
    """The surfels' depth at every pixel of ``view`` (0 where they cover under ``min_acc``)."""
    import torch

    p = _Params(surfels)
    with torch.no_grad():
        out = render(p, view, 1, reach=6)
    acc = out["acc"].numpy()
    z = np.where(acc >= min_acc, out["z"].numpy() / np.maximum(acc, 1e-6), 0.0)
    return z.reshape(view.depth.shape).astype(np.float32)


def refined_depth(surfels: Surfels, view: SplatView, s: SplatSettings) -> tuple[np.ndarray, float]:
    """``view``'s depth with its object pixels replaced by the surfels' depth where that lies within
    three noise sigmas of the measurement, and the share of object pixels replaced."""
    z = rendered_depth(surfels, view)
    obj = (view.labels >= 0) & (view.depth > 0)
    close = obj & (z > 0) & (np.abs(z - view.depth) <= 3 * noise_sigma(view.depth, s))
    out = np.where(close, z, view.depth).astype(np.float32)
    return out, float(close.sum() / max(int(obj.sum()), 1))


def baked_colours(surfels: Surfels, part: int, vertices: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """(V x 3 uint8 colours, V bools: a surfel of ``part`` within ``reach``) of a part mesh's
    vertices: the colours of the nearest four surfels of the part, weighted by their Gaussians."""
    mine = surfels.parts == part
    out = np.zeros((len(vertices), 3), np.uint8)
    if mine.sum() < 4:
        return out, np.zeros(len(vertices), bool)
    d, idx = cKDTree(surfels.means[mine]).query(vertices, k=4)
    sigma = surfels.scales[mine].max(axis=1)[idx]
    w = np.exp(-0.5 * (d / sigma) ** 2) * surfels.opacity[mine][idx] + 1e-12
    rgb = (w[..., None] * surfels.colours[mine][idx]).sum(axis=1) / w.sum(axis=1, keepdims=True)
    out[:] = np.clip(np.round(rgb * 255), 0, 255).astype(np.uint8)
    return out, d[:, 0] <= reach
