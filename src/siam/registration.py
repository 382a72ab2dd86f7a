"""Rigid registration shared by the stages: trimmed ICP, and what the grasp says about a motion.

A rigid grasp holds one point of the part: the end effector's path while the gripper is closed is
that point's path, so the part's motion must carry where the gripper took it onto where it let go
(:func:`grasp_anchor`, :func:`pin_to_grasp`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from siam.geometry import apply, kabsch, voxel_downsample
from siam.types import EETrajectory


def trimmed_icp(src: np.ndarray, tree: cKDTree, target: np.ndarray, T0: np.ndarray, iterations: int, trim: float) -> np.ndarray:
    """Point-to-point ICP that fits only the ``trim`` fraction of closest correspondences."""
    T = T0.copy()
    k = max(3, int(trim * len(src)))
    for _ in range(iterations):
        moved = apply(T, src)
        d, j = tree.query(moved, workers=-1)
        keep = np.argpartition(d, k - 1)[:k]
        T_step = kabsch(moved[keep], target[j[keep]])
        T = T_step @ T
        if np.linalg.norm(T_step[:3, 3]) < 1e-5 and np.arccos(np.clip((np.trace(T_step[:3, :3]) - 1) / 2, -1, 1)) < 1e-5:
            break
    return T


def closed_rows(trajectory: EETrajectory | None) -> np.ndarray:
    """Indices of the trajectory rows with the gripper closed (none without a trajectory)."""
    if trajectory is None:
        return np.zeros(0, np.int64)
    return np.nonzero(trajectory.gripper > 0.5)[0]


def grasp_interval(trajectory: EETrajectory | None) -> tuple[int, int] | None:
    """First and last trajectory rows of the last time the gripper closed (the attempt the post
    frame shows; earlier attempts moved nothing); None when it closed on fewer than three rows,
    or there is no trajectory."""
    idx = closed_rows(trajectory)
    if len(idx) == 0:
        return None
    breaks = np.nonzero(np.diff(idx) > 1)[0]
    start = idx[breaks[-1] + 1] if len(breaks) else idx[0]
    last = idx[idx >= start]
    return (int(last[0]), int(last[-1])) if len(last) >= 3 else None


def position_at(trajectory: EETrajectory, t: float) -> np.ndarray:
    """End-effector position at time ``t`` (s), linearly interpolated between rows."""
    return np.array([np.interp(t, trajectory.t, trajectory.positions[:, i]) for i in range(3)])


def grasp_path(trajectory: EETrajectory | None) -> np.ndarray | None:
    """End-effector positions while the gripper was closed on the part (None when never)."""
    held = grasp_interval(trajectory)
    return None if held is None else trajectory.positions[held[0]: held[1] + 1]


def grasp_anchor(trajectory: EETrajectory | None) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the gripper took the part and where it let go (end-effector positions): a rigid
    grasp means the part's motion carries the first onto the second."""
    path = grasp_path(trajectory)
    return None if path is None else (path[0], path[-1])


def pin_to_grasp(T: np.ndarray, anchor: tuple[np.ndarray, np.ndarray] | None, tolerance: float,
                 limit: float = np.inf) -> np.ndarray:
    """``T`` shifted to carry the grasped point exactly where the gripper let go, when it misses
    by more than ``tolerance`` and at most ``limit`` (m; a larger miss means the grasp slipped or
    held another part, and the surfaces are trusted instead); else ``T`` itself.

    Two views of a part can share no surface: a box lid shows its top before it opens and its
    underside after, and a surface fit lays the one onto the other, a lid's thickness off. The
    rotation of such a fit is right (the faces are parallel), its translation is not, and the
    held point says by how much.
    """
    if anchor is None or tolerance <= 0:
        return T
    miss = anchor[1] - apply(T, anchor[0][None])[0]
    if not tolerance < np.linalg.norm(miss) <= limit:
        return T
    out = T.copy()
    out[:3, 3] += miss
    return out


def pca_normals(points: np.ndarray, tree: cKDTree, k: int = 10, eye: np.ndarray | None = None) -> np.ndarray:
    """Unit normals from the covariance of each point's ``k`` nearest neighbours (at most the
    cloud's size) in the cloud ``tree`` holds (``points`` themselves, or points of that cloud):
    unoriented, or turned towards ``eye`` (a camera position that saw them) when given."""
    cloud = tree.data
    if not len(points):
        return np.zeros((0, 3))
    _, idx = tree.query(points, k=min(k, len(cloud)))
    nb = cloud[idx] - cloud[idx].mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    normals = vecs[:, :, 0]
    if eye is not None:
        normals = np.where((np.einsum("ij,ij->i", normals, eye - points) < 0)[:, None], -normals, normals)
    return normals


def _plane_step(p: np.ndarray, q: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The linearised point-to-plane step (a rigid transform) for pairs ``p -> q`` with normals
    ``n``, and the 6x6 normal matrix of the fit (rotation first, its columns over the points' RMS
    radius, so that both halves are in metres)."""
    A = np.hstack([np.cross(p, n), n])
    radius = max(float(np.sqrt((p ** 2).sum(axis=1).mean())), 1e-6)
    scaled = A * np.r_[np.full(3, 1.0 / radius), np.ones(3)]
    H = A.T @ A
    x = np.linalg.solve(H + 1e-12 * np.eye(6), A.T @ np.einsum("ij,ij->i", q - p, n))
    wx, wy, wz = x[:3]
    U, _, Vt = np.linalg.svd(np.array([[1, -wz, wy], [wz, 1, -wx], [-wy, wx, 1]]))
    step = np.eye(4)
    step[:3, :3] = U @ Vt
    step[:3, 3] = x[3:]
    return step, scaled.T @ scaled


def align_static(src: np.ndarray, dst: np.ndarray, max_dist: float = 0.02, voxel: float = 0.01,
                 iterations: int = 25) -> tuple[np.ndarray, float, float]:
    """The small rigid correction that lays the scene ``src`` onto the scene ``dst`` (world
    points of two views from about the same pose), fitted point-to-plane to the pairs closer than
    ``max_dist``, so that what moved by more (a part) does not pull it; the share of ``src``
    points it fits; and how well the pairs constrain it (the smallest over the largest eigenvalue
    of the fit's normal matrix, about the points' centre: near 0 when the scene can slide, such as
    a floor alone). The static scene (floor, walls, the object's body) decides it."""
    centre = src.mean(axis=0)
    src, dst = src - centre, dst - centre
    src, dst = src[voxel_downsample(src, voxel, np.zeros(3))], dst[voxel_downsample(dst, voxel, np.zeros(3))]
    tree = cKDTree(dst)
    normals = pca_normals(dst, tree)
    T, share, conditioning = np.eye(4), 0.0, 0.0
    for i in range(iterations):
        moved = apply(T, src)
        gate = max_dist * (1.0 if i < iterations // 2 else 0.5)
        d, j = tree.query(moved, distance_upper_bound=gate)
        keep = d < gate
        share = float(keep.mean())
        if keep.sum() < 50:
            conditioning = 0.0
            break
        step, H = _plane_step(moved[keep], dst[j[keep]], normals[j[keep]])
        eig = np.linalg.eigvalsh(H / keep.sum())
        conditioning = float(eig[0] / max(eig[-1], 1e-18))
        T = step @ T
        if np.linalg.norm(step[:3, 3]) < 1e-6 and np.abs(step[:3, :3] - np.eye(3)).max() < 1e-7:
            break
    shift = np.eye(4)
    shift[:3, 3] = centre
    return shift @ T @ np.linalg.inv(shift), share, conditioning
