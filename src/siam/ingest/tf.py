"""A tf buffer: the tree of parent -> child transforms a ROS robot publishes on ``/tf`` and
``/tf_static``, queried at a time.

Static edges hold one transform; dynamic edges hold samples in time order and are interpolated
between the two samples around the query time (translation linearly, rotation by slerp), as tf2
does. A query before an edge's first sample or after its last, by more than ``tolerance_ns``, is
an error naming the edge: tf2 refuses to extrapolate too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from siam.errors import InvalidInputError

TF_MESSAGE = "tf2_msgs/msg/TFMessage"


def ros_typestore(ros: int):
    """The message types of ROS 1 (Noetic) or ROS 2 (Humble), with tf2_msgs/TFMessage, which
    rosbags' stores lack."""
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE))
    return store


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``q`` (..., 4) in (x, y, z, w) order (ROS's)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, stable for all angles)."""
    m = np.asarray(R, dtype=np.float64)
    trace = np.trace(m)
    i = int(np.argmax([trace, m[0, 0], m[1, 1], m[2, 2]]))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions ``q0`` and ``q1`` (N x 4) at ``s`` (N) in [0, 1]."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)  # the shorter arc: q and -q are the same rotation
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    near = theta < 1e-9
    sin = np.where(near, 1.0, np.sin(theta))
    w0 = np.where(near, 1.0 - s, np.sin((1.0 - s) * theta) / sin)
    w1 = np.where(near, s, np.sin(s * theta) / sin)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def pose_matrices(translations: np.ndarray, quats_xyzw: np.ndarray) -> np.ndarray:
    """4x4 poses (N x 4 x 4) from translations (N x 3) and quaternions (N x 4, x y z w)."""
    T = np.tile(np.eye(4), (len(translations), 1, 1))
    T[:, :3, :3] = quat_to_matrix(quats_xyzw)
    T[:, :3, 3] = translations
    return T


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)  # ns, non-decreasing
    translations: list[np.ndarray] = field(default_factory=list)
    quats: list[np.ndarray] = field(default_factory=list)  # x y z w
    repeated: int = 0  # samples at a stamp already held, ignored (as tf2 ignores them)


class TfBuffer:
    """Parent -> child transforms (``T_parent_child``) of one recording, queried at times in ns."""

    def __init__(self, tolerance_ns: int) -> None:
        self.tolerance_ns = int(tolerance_ns)
        self._edges: dict[str, _Edge] = {}
        self._arrays: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def add(self, parent: str, child: str, stamp_ns: int, translation, quat_xyzw, static: bool, topic: str) -> None:
        """Add one sample of the edge ``parent -> child``.

        Raises:
            InvalidInputError: the child already has another parent, a static edge is also
                published as dynamic (or the reverse), or samples of the edge go back in time.
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.get(child)
        if edge is None:
            edge = self._edges[child] = _Edge(parent, static)
        if edge.parent != parent:
            raise InvalidInputError(f"{topic}: frame {child!r} has two parents, {edge.parent!r} and {parent!r}; "
                                    "a tf tree gives every frame one parent")
        if edge.static != static:
            raise InvalidInputError(f"{topic}: edge {parent!r} -> {child!r} is published both on /tf and /tf_static")
        if edge.stamps and not static and stamp_ns < edge.stamps[-1]:
            raise InvalidInputError(f"{topic}: stamps out of order: edge {parent!r} -> {child!r} has a sample at "
                                    f"{stamp_ns} ns after one at {edge.stamps[-1]} ns (expected non-decreasing)")
        if edge.stamps and (static or stamp_ns == edge.stamps[-1]):
            if static:  # a latched /tf_static is often recorded more than once: the latest holds
                edge.translations[-1], edge.quats[-1] = np.asarray(translation, float), np.asarray(quat_xyzw, float)
            else:
                edge.repeated += 1
            return
        edge.stamps.append(int(stamp_ns))
        edge.translations.append(np.asarray(translation, float))
        edge.quats.append(np.asarray(quat_xyzw, float))
        self._arrays.pop(child, None)

    @property
    def frames(self) -> list[str]:
        """Every frame named in the buffer, sorted."""
        return sorted(set(self._edges) | {e.parent for e in self._edges.values()})

    @property
    def repeated_samples(self) -> int:
        """Samples ignored because their edge already had one at that stamp."""
        return sum(e.repeated for e in self._edges.values())

    def _chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to the root of its tree."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
            if len(chain) > len(self._edges) + 1:
                raise InvalidInputError(f"/tf: the frames above {frame!r} form a loop: {' -> '.join(chain)}")
        return chain

    def time_range(self, target: str, source: str) -> tuple[int, int]:
        """The times (ns) at which ``T_target_source`` can be read: within every dynamic edge's
        samples on the path (plus the tolerance); all times when the path is static."""
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        path = up_source[: up_source.index(common)] + up_target[: up_target.index(common)] if common else []
        lo, hi = -(2**62), 2**62
        for child in path:
            edge = self._edges[child]
            if not edge.static:
                lo, hi = max(lo, edge.stamps[0] - self.tolerance_ns), min(hi, edge.stamps[-1] + self.tolerance_ns)
        return lo, hi

    def has_path(self, target: str, source: str) -> bool:
        return bool(set(self._chain(target)) & set(self._chain(source)))

    def _edge_at(self, child: str, times_ns: np.ndarray) -> np.ndarray:
        """``T_parent_child`` at each time (N x 4 x 4)."""
        edge = self._edges[child]
        if child not in self._arrays:
            self._arrays[child] = (np.asarray(edge.stamps, np.int64), np.stack(edge.translations), np.stack(edge.quats))
        stamps, trans, quats = self._arrays[child]
        if edge.static:
            return np.broadcast_to(pose_matrices(trans[:1], quats[:1]), (len(times_ns), 4, 4)).copy()
        lo, hi = stamps[0] - self.tolerance_ns, stamps[-1] + self.tolerance_ns
        bad = (times_ns < lo) | (times_ns > hi)
        if bad.any():
            t = int(times_ns[bad][0])
            raise InvalidInputError(
                f"/tf: edge {edge.parent!r} -> {child!r} has samples from {stamps[0]} to {stamps[-1]} ns; the query at "
                f"{t} ns lies {max(stamps[0] - t, t - stamps[-1]) / 1e9:.3f} s outside (tolerance "
                f"{self.tolerance_ns / 1e9:.3f} s)")
        t = np.clip(times_ns, stamps[0], stamps[-1])
        j = np.clip(np.searchsorted(stamps, t, side="right"), 1, len(stamps) - 1) if len(stamps) > 1 else None
        if j is None:
            return pose_matrices(np.repeat(trans, len(t), 0), np.repeat(quats, len(t), 0))
        t0, t1 = stamps[j - 1], stamps[j]
        s = np.clip((t - t0) / np.maximum(t1 - t0, 1), 0.0, 1.0)
        translations = trans[j - 1] + s[:, None] * (trans[j] - trans[j - 1])
        return pose_matrices(translations, slerp(quats[j - 1], quats[j], s))

    def lookup(self, target: str, source: str, times_ns) -> np.ndarray:
        """``T_target_source`` at each of ``times_ns`` (N x 4 x 4): where frame ``source`` is in ``target``.

        Raises:
            InvalidInputError: no chain of edges joins the two frames, or a dynamic edge on it
                has no samples near a query time.
        """
        times = np.atleast_1d(np.asarray(times_ns, dtype=np.int64))
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise InvalidInputError(f"/tf, /tf_static: no tf path from frame {source!r} to frame {target!r}; "
                                    f"the bag's frames are {', '.join(self.frames) or '(none)'}")
        T_common_source = self._compose(up_source[: up_source.index(common)], times)
        T_common_target = self._compose(up_target[: up_target.index(common)], times)
        return np.linalg.inv(T_common_target) @ T_common_source

    def _compose(self, children: list[str], times: np.ndarray) -> np.ndarray:
        """``T_top_first`` along a chain of child frames (each the child of the next)."""
        T = np.tile(np.eye(4), (len(times), 1, 1))
        for child in children:
            T = self._edge_at(child, times) @ T
        return T
