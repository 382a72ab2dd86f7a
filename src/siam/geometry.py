"""Small rigid-motion helpers shared by stages and evaluation."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from siam.errors import ContractError
from siam.types import JointType

PARALLEL_TOLERANCE = 1e-8  # |d1 x d2| of unit directions (the sine of their angle) below this: parallel


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix by ``angle`` (rad) about ``axis`` (Rodrigues; the axis is normalised)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def joint_transform(joint_type: JointType, axis: np.ndarray, origin: np.ndarray | None, delta: float) -> np.ndarray:
    """World-frame 4x4 motion of a part whose joint changes by ``delta`` (rad or m)."""
    T = np.eye(4)
    if joint_type is JointType.REVOLUTE:
        R = rotation_about(axis, delta)
        T[:3, :3] = R
        T[:3, 3] = origin - R @ origin
    else:
        T[:3, 3] = np.asarray(axis, float) / np.linalg.norm(axis) * delta
    return T


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares rigid 4x4 transform taking ``src`` onto ``dst`` (N x 3 each; Kabsch, no scale)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (N x 3) moved by the 4x4 transform ``T``."""
    return points @ T[:3, :3].T + T[:3, 3]


def screw_path(T: np.ndarray, point: np.ndarray, n: int = 1024) -> np.ndarray:
    """The ``n`` positions (n x 3) of ``point`` along the screw motion from the identity to ``T``:
    the path a part on one joint carries it along (an arc about a hinge, a line along a slide)."""
    fractions = np.linspace(0.0, 1.0, n)
    R, t = T[:3, :3], T[:3, 3]
    axis = rotation_axis(R)
    if axis is None:
        return point + fractions[:, None] * t
    angle = float(np.radians(rotation_angle_deg(R)))
    along = (t @ axis) * axis
    centre = screw_centre(T, axis)
    r = point - centre  # Rodrigues' formula for every fraction of the angle at once
    c, s = np.cos(fractions * angle)[:, None], np.sin(fractions * angle)[:, None]
    rotated = c * r + s * np.cross(axis, r) + (1 - c) * (axis @ r) * axis
    return rotated + centre + fractions[:, None] * along


def rotation_axis(R: np.ndarray) -> np.ndarray | None:
    """The unit axis of the rotation ``R`` (None when it turns less than a micro-radian)."""
    angle = float(np.radians(rotation_angle_deg(R)))
    if angle < 1e-6:
        return None
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return unit_vector("rotation axis", skew) if angle < np.pi - 1e-3 else _axis_near_half_turn(R)


def screw_centre(T: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A point on the screw axis of ``T``, whose rotation turns about the unit ``axis``."""
    t = T[:3, 3]
    return np.linalg.lstsq(np.eye(3) - T[:3, :3], t - (t @ axis) * axis, rcond=None)[0]


def one_joint_motion(T: np.ndarray, min_rotation_deg: float) -> np.ndarray:
    """The motion nearest ``T`` that one joint can make: a turn about a fixed axis (``T``'s screw
    without its slide along the axis) when ``T`` turns at least ``min_rotation_deg``, otherwise
    ``T``'s translation alone."""
    R, t = T[:3, :3], T[:3, 3]
    axis = rotation_axis(R) if rotation_angle_deg(R) >= min_rotation_deg else None
    out = np.eye(4)
    if axis is None:
        out[:3, 3] = t
        return out
    out[:3, :3], out[:3, 3] = R, t - (t @ axis) * axis
    return out


def _axis_near_half_turn(R: np.ndarray) -> np.ndarray:
    """The rotation axis of ``R`` when its angle is near 180° (the antisymmetric part vanishes)."""
    vals, vecs = np.linalg.eigh((R + R.T) / 2)
    return vecs[:, int(np.argmax(vals))]


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane of N x 3 ``points``: (centre, 3 x 3 rows: two in-plane axes, then the
    normal; RMS distance of the points from the plane)."""
    centre = points.mean(axis=0)
    _, sv, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, vt, float(sv[2] / np.sqrt(len(points)))


def pair_components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Component label (0, 1, ...) of each of ``n`` nodes of the undirected graph whose edges are
    the pairs ``(i[k], j[k])``."""
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def median_spacing(points: np.ndarray, tree: cKDTree | None = None) -> float:
    """The median distance (m) from each of ``points`` to its nearest other point; ``tree`` is
    their KD-tree when the caller has one."""
    tree = cKDTree(points) if tree is None else tree
    return float(np.median(tree.query(points, k=2)[0][:, 1]))


def unit_vector(name: str, v: np.ndarray) -> np.ndarray:
    """``v`` as a unit float64 3-vector; a zero or non-finite vector has no direction."""
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,):
        raise ContractError(f"{name}: expected a 3-vector, got shape {v.shape}")
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm == 0.0:
        raise ContractError(f"{name}: expected a finite non-zero direction, got {v.tolist()}")
    return v / norm


def axis_angle_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two directions (any length), ``min(θ, 180° − θ)`` in degrees.

    Args:
        a: 3-vector, need not be unit.
        b: 3-vector, need not be unit.

    Returns:
        The sign-invariant angle in [0, 90] degrees.
    """
    # Normalised dot products of near-parallel vectors can leave [-1, 1] by a rounding error.
    cosine = np.clip(unit_vector("a", a) @ unit_vector("b", b), -1.0, 1.0)
    theta = float(np.degrees(np.arccos(cosine)))
    return min(theta, 180.0 - theta)


def line_distance(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> float:
    """Distance in metres between the lines ``p1 + t d1`` and ``p2 + s d2``.

    Args:
        p1: a point on line 1 (3, metres).
        d1: direction of line 1 (3, need not be unit).
        p2: a point on line 2 (3, metres).
        d2: direction of line 2 (3, need not be unit).

    Returns:
        The distance between the closest points; for parallel lines, the distance of ``p2`` from
        line 1.
    """
    d1, d2 = unit_vector("d1", d1), unit_vector("d2", d2)
    offset = np.asarray(p2, dtype=np.float64) - np.asarray(p1, dtype=np.float64)
    normal = np.cross(d1, d2)
    sine = float(np.linalg.norm(normal))
    if sine < PARALLEL_TOLERANCE:
        # Parallel: the component of the offset perpendicular to line 1.
        return float(np.linalg.norm(np.cross(offset, d1)))
    # Skew or intersecting: the offset projected onto the common normal.
    return float(abs(offset @ normal) / sine)


def motion_primitive(direction: np.ndarray, approach: np.ndarray) -> str:
    """What a motion from a grasp is, from its direction: ``push`` (into the surface the gripper
    approached), ``lift`` (mostly up), else ``pull``."""
    d = np.asarray(direction, float) / max(float(np.linalg.norm(direction)), 1e-12)
    a = np.asarray(approach, float) / max(float(np.linalg.norm(approach)), 1e-12)
    if d @ a > 0.5:
        return "push"
    return "lift" if d[2] > 0.7 else "pull"


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Rotation angle (degrees) of rotation matrices ``R`` (..., 3, 3)."""
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)))


def voxel_downsample(points: np.ndarray, voxel: float, origin: np.ndarray | None = None) -> np.ndarray:
    """Indices of one measured point per occupied voxel (the first), so attributes stay exact; the
    grid starts at ``origin`` (default: the points' lower corner)."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    origin = points.min(axis=0) if origin is None else np.asarray(origin, float)
    keys = np.floor((points - origin) / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, first = np.unique(flat, return_index=True)
    return np.sort(first)
